"""The analysis settings a user left unset, chosen to suit the data: the paper's values where
they fit (its 30 m grid-1 tank of 256 jellyfish, runs of 200 s and more), and a scaled choice,
with a warning saying which, where they would give NaN or a meaningless number:

- R_n and Hex_m need n and m neighbours: with fewer animals (5 tracked fish for R_6 and
  Hex_24) n and m become the animals seen per frame (median) minus one.
- R_c: the paper's 0.5 m is a quarter of its agents' spacing; in a lab tank (under
  ``SMALL_TANK`` = 10 m) that would join animals many body lengths apart, so R_c keeps the
  paper's fraction of the spacing, ``0.267 sqrt(area / N)``.
- A clip shorter than the cluster-size window (30-200 s) averages its CSD over its last 85 %
  (the paper's window starts 15 % into 200 s); the smoothing window (20 s) becomes a tenth of
  the clip and the normalisation span (first 5 s) a fifth, if those are shorter.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field

import numpy as np

from jelly_analysis_node import timeseries as ts
from jelly_analysis_node.statistics import M_NEAREST, N_NEAREST, default_cluster_radius
from jelly_analysis_node.statistics.clusters import GRID1_CLUSTER_RADIUS

SMALL_TANK = 10.0  # [m] tanks below this edge are lab tanks, not the paper's
#: The paper's grid 1: 256 agents in a 30 m tank, R_c = 0.5 m; R_c per agent spacing.
GRID1_SPACING = math.sqrt(30.0 ** 2 / 256)
CLUSTER_RADIUS_PER_SPACING = GRID1_CLUSTER_RADIUS / GRID1_SPACING
#: The smoothing window is at most a tenth of the clip, the normalisation span a fifth.
CLIP_FRACTIONS = {"smoothing_window": 10.0, "normalisation_span": 5.0}
CSD_WINDOW_START = ts.CSD_WINDOW[0] / ts.CSD_WINDOW[1]  # the window's start, as a fraction


@dataclass(frozen=True)
class DataShape:
    """What the defaults depend on: the tank edge [m], the animals seen per frame (median
    over the frames) and the span of the frame times [s]."""

    tank_size: float
    animals: int
    start: float
    end: float

    @classmethod
    def of(cls, tank_size: float, x: np.ndarray, times: np.ndarray) -> DataShape:
        """From (T, N) x positions (NaN for animals not seen) and (T,) times [s]."""
        seen = np.isfinite(np.asarray(x, dtype=np.float64)).sum(axis=1)
        return cls(float(tank_size), int(np.median(seen)) if seen.size else 0,
                   float(times[0]), float(times[-1]))

    @property
    def duration(self) -> float:
        return self.end - self.start


@dataclass
class AnalysisSettings:
    """Settings of the analysis; ``None`` = choose from the data (:meth:`resolved`)."""

    cluster_radius: float | None = None
    n_nearest: int | None = None
    m_nearest: int | None = None
    csd_window: tuple[float, float] | None = None
    smoothing_window: float | None = None
    normalisation_span: float | None = None
    warnings: list[str] = field(default_factory=list)

    def resolved(self, shape: DataShape) -> AnalysisSettings:
        """Every setting given, the unset ones chosen for ``shape``; a warning for each
        choice that is not the paper's value."""
        out = AnalysisSettings(**{k: v for k, v in vars(self).items() if k != "warnings"})
        warn = out.warnings.append
        neighbours = max(shape.animals - 1, 1)
        for name, paper, symbol in (("n_nearest", N_NEAREST, "R"), ("m_nearest", M_NEAREST,
                                                                     "Hex_")):
            if getattr(out, name) is None:
                value = min(paper, neighbours)
                if value < paper:
                    warn(f"{shape.animals} animals per frame: {symbol}{paper} needs {paper} "
                         f"neighbours, {symbol}{value} is used (set --{name[0]})")
                setattr(out, name, value)
        if out.cluster_radius is None:
            out.cluster_radius = default_cluster_radius(shape.tank_size)
            if shape.tank_size < SMALL_TANK and shape.animals > 0:
                spacing = shape.tank_size / math.sqrt(shape.animals)
                chosen = CLUSTER_RADIUS_PER_SPACING * spacing
                warn(f"{shape.tank_size:g} m tank, {shape.animals} animals: R_c = "
                     f"{out.cluster_radius:g} m would span {out.cluster_radius / spacing:.1f} "
                     f"spacings; R_c = {chosen:.3g} m keeps the paper's "
                     f"{CLUSTER_RADIUS_PER_SPACING:.3g} spacing (set --rc)")
                out.cluster_radius = chosen
        duration = shape.duration
        if out.csd_window is None:
            out.csd_window = ts.CSD_WINDOW
            if shape.end < ts.CSD_WINDOW[1]:
                out.csd_window = (shape.start + CSD_WINDOW_START * duration, shape.end)
                warn(f"the clip ({shape.start:g}-{shape.end:g} s) is shorter than the CSD "
                     f"window {ts.CSD_WINDOW[0]:g}-{ts.CSD_WINDOW[1]:g} s: "
                     f"{out.csd_window[0]:.3g}-{out.csd_window[1]:.3g} s is used (set "
                     f"--window)")
        for name, paper, option in (("smoothing_window", ts.SMOOTHING_WINDOW, "--smoothing"),
                                    ("normalisation_span", ts.NORMALISATION_SPAN,
                                     "--normalisation-span")):
            if getattr(out, name) is None:
                value = paper
                if duration > 0 and paper > duration / CLIP_FRACTIONS[name]:
                    value = duration / CLIP_FRACTIONS[name]
                    warn(f"the clip lasts {duration:.3g} s: {name.replace('_', ' ')} "
                         f"{value:.3g} s instead of {paper:g} s (set {option})")
                setattr(out, name, value)
        return out
