"""Synthetic tracks with known parameters, as a tracker delivers them: the ground truth of
every recovery test of the kinematic estimators.

`simulated` runs a config in-process (`jelly_sim_node.apps.fit.twin_runs.simulate_tracks`,
the fit's own twin runs) at a step that divides the frame interval (`frame_step`); `tracked`
adds what a tracker does to it: position noise, frames missing at random and ids switched
midway (`swap_ids`). Positions already NaN (frames a test drops on purpose) stay NaN.
`from_positions` makes a table of positions made otherwise."""

from __future__ import annotations

import dataclasses

import numpy as np

from jelly_analysis_node.tracking import QAReport, Tracks
from jelly_sim_node import load_config
from jelly_sim_node.apps.fit.twin_runs import frame_step, simulate_tracks

NOISE = 0.01  # m, per axis: the tracker noise
MISSING = 0.05  # fraction of (frame, id) points lost at random
SWITCHES = 3  # id switches per recording


def simulated(overrides: dict, fps: float, duration: float, *, seed: int = 3,
              skip: float = 0.0) -> Tracks:
    """Noise-free tracks of the default config (grid 1, still water) with ``overrides``,
    without tracer coupling (``signaling.eps_phi0`` = 0 unless overridden: the kinematics
    are an animal's own), recorded at ``fps`` for ``duration`` s; the frames before ``skip``
    s (a start's transient) left out."""
    cfg = load_config(None, {"run.dt": frame_step(fps), "run.seed": seed,
                             "signaling.eps_phi0": 0.0, **overrides})
    tracks = simulate_tracks(cfg, fps, duration, seed=seed, source="simulated")
    first = round(skip * fps)
    return dataclasses.replace(tracks, frames=tracks.frames[first:] - first,
                               time=tracks.time[first:] - tracks.time[first],
                               positions=tracks.positions[first:])


def from_positions(positions: np.ndarray, fps: float | None,
                   source: str = "synthetic") -> Tracks:
    """A `Tracks` table of ``positions`` (n_frames, n_ids, 2) [m] at ``fps`` (None: unknown),
    one id per column: for tracks made without the simulator."""
    frames = np.arange(positions.shape[0])
    time = frames / fps if fps else np.full(frames.shape, np.nan)
    return Tracks(frames=frames, time=time, ids=np.arange(positions.shape[1]),
                  positions=np.asarray(positions, dtype=np.float64), fps=fps, units="m",
                  format="synthetic", source=source, qa=QAReport(source, "synthetic"))


def swap_ids(positions: np.ndarray, frame: int, rng: np.random.Generator) -> tuple[int, int]:
    """Two ids observed at ``frame`` and the one before swap identities from there on, in
    place (a tracker's id switch); returns their columns."""
    seen = np.nonzero(np.isfinite(positions[frame - 1:frame + 1, :, 0]).all(axis=0))[0]
    a, b = rng.choice(seen, 2, replace=False)
    positions[frame:, [a, b]] = positions[frame:, [b, a]]
    return int(a), int(b)


def tracked(tracks: Tracks, *, noise: float = NOISE, missing: float = MISSING,
            switches: int = SWITCHES, seed: int = 0) -> Tracks:
    """``tracks`` as a tracker would deliver them: Gaussian position noise of ``noise`` m
    per axis, a fraction ``missing`` of the points lost at random, ``switches`` id switches
    at random frames of the middle half."""
    rng = np.random.default_rng(seed)
    pos = tracks.positions + rng.normal(0.0, noise, tracks.positions.shape)
    pos[rng.random(pos.shape[:2]) < missing] = np.nan
    n_frames = pos.shape[0]
    for _ in range(switches):
        swap_ids(pos, int(rng.integers(n_frames // 4, 3 * n_frames // 4)), rng)
    return dataclasses.replace(tracks, positions=pos, source=f"{tracks.source}, tracked")
