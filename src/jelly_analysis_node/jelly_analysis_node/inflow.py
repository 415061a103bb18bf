"""Where the swarm sits in the inflow tank (experiment 3, paper Figs. 10-11), in numbers: the
library behind ``jelly-sim inflow``.

Per run file, over a time window (default 3600-7200 s, every ``stride``-th frame):

- ``near_outlet``, ``near_inlet``: the fraction of agents within ``near`` (default 5 m) of an
  outlet, of an inlet. The openings are the config's ``flow.outlets`` / ``flow.inlets``
  (``{wall, start, end}``, metres along the wall: x on the south and north walls, y on the
  west and east ones). As in the flow solver, an opening is the wall cells whose centre lies
  in [start, end] (corners excluded, cells whose fluid neighbour is an obstacle skipped); the
  water passes through their inner faces, so the distance is measured to those faces, on
  the wall's inner face (x = dx on the west wall, x = L - dx on the east, y = dx on the
  south, y = L - dx on the north).
- ``quiet_quarter``: the fraction in the upper-right quarter, x > L/2 and y > L/2 (L the
  tank edge, walls included): the paper's quiescent region.
- ``lower_right_quarter``: the fraction with x > L/2 and y < L/2, where the paper's passive
  agents are carried (its outlet lies in the lower right).
- persistent clusters: the time-averaged density over the window, on the tank's cells, is
  searched for peaks: cells above ``density_factor`` (default 5) times the tank's mean
  density N / A_fluid that are maxima of their 3 x 3 neighbourhood; peaks closer than
  ``separation`` (default 5 m) to a higher one are dropped. Every cell above the threshold
  belongs to its nearest peak; a cluster's centre is the density-weighted centroid of its
  cells, its ``share`` the fraction of the agents in them. Each centre's distance from the
  nearest turning-shock line (:func:`turning_shock`, on the window's mean flow, or on the
  frame nearest ``shock_time``: the paper's Fig. 10b is at 4800 s) is
  ``shock_distance`` (NaN where the flow has no shock).

Per fraction, a frame's value is over its agents with finite positions, and the run's is
the mean over the frames. Over runs (:func:`summarise`): the mean and sample standard
deviation of each fraction, and every cluster's shock distance pooled (median, range).
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import xarray as xr

from jelly_analysis_node import timeseries as ts
from jelly_analysis_node.run_files import (
    RunFileError,
    open_run,
    run_config,
    run_tank,
    run_times,
    run_variable,
)
from jelly_analysis_node.statistics.measures import density_map
from jelly_analysis_node.statistics.tank import TankGeometry

WINDOW = (3600.0, 7200.0)  # [s]
NEAR = 5.0  # [m]
DENSITY_FACTOR = 5.0  # threshold of a persistent cluster, in units of the mean density
SEPARATION = 5.0  # [m] peaks closer than this are one cluster
FRACTIONS = ("near_outlet", "near_inlet", "quiet_quarter", "lower_right_quarter")
FRAME_CHUNK = 256
WALLS = ("west", "east", "south", "north")


class InflowError(ValueError):
    """A run or an option the measurement cannot use (one line, naming the culprit)."""


# -- geometry --------------------------------------------------------------------------------------

def distance_to_segments(points: np.ndarray, start: np.ndarray, end: np.ndarray) -> np.ndarray:
    """(N,) distance [m] of each of the (N, 2) ``points`` to the nearest of the straight
    segments from ``start`` (S, 2) to ``end`` (S, 2); inf for no segment."""
    points = np.asarray(points, dtype=np.float64).reshape(-1, 2)
    start = np.asarray(start, dtype=np.float64).reshape(-1, 2)
    end = np.asarray(end, dtype=np.float64).reshape(-1, 2)
    if start.shape[0] == 0:
        return np.full(points.shape[0], np.inf)
    best = np.full(points.shape[0], np.inf)
    along = end - start
    length2 = np.maximum((along ** 2).sum(axis=1), 1e-300)
    for a, d, l2 in zip(start, along, length2):  # few segments, many points
        t = np.clip(((points - a) @ d) / l2, 0.0, 1.0)
        best = np.minimum(best, np.hypot(*(points - a - t[:, None] * d).T))
    return best


def polyline_segments(lines: list[np.ndarray]) -> tuple[np.ndarray, np.ndarray]:
    """The straight pieces of (P, 2) polylines as (start (S, 2), end (S, 2))."""
    pieces = [(line[:-1], line[1:]) for line in lines if len(line) >= 2]
    if not pieces:
        return np.empty((0, 2)), np.empty((0, 2))
    return np.vstack([a for a, _ in pieces]), np.vstack([b for _, b in pieces])


@dataclass(frozen=True)
class Opening:
    """An inlet or outlet: the config's segment and the inner faces of the wall cells it
    opens, ``faces`` (F, 2, 2) [m] (start and end point of each)."""

    kind: str  # "inlet" | "outlet"
    wall: str
    start: float
    end: float
    faces: np.ndarray = field(repr=False)

    def distance(self, points: np.ndarray) -> np.ndarray:
        return distance_to_segments(points, self.faces[:, 0], self.faces[:, 1])

    def describe(self) -> str:
        return f"{self.kind} {self.wall} {self.start:g}-{self.end:g} m"


def opening_faces(wall: str, start: float, end: float, tank: TankGeometry) -> np.ndarray:
    """(F, 2, 2) the inner faces [m] of the wall cells a segment opens, by the flow solver's
    rule (``jelly_sim_node.physics.grid.Grid.segment_cells``, restated so that the analysis
    needs no simulator; a test checks that the two agree)."""
    n, dx, size = tank.cells, tank.dx, tank.size
    centres = (np.arange(n) + 0.5) * dx
    cells = np.flatnonzero((centres >= start) & (centres <= end))
    cells = cells[(cells > 0) & (cells < n - 1)]
    faces = []
    for k in cells:
        low, high = k * dx, (k + 1) * dx
        if wall == "west" and not tank.solid[k, 1]:
            faces.append(((dx, low), (dx, high)))
        elif wall == "east" and not tank.solid[k, n - 2]:
            faces.append(((size - dx, low), (size - dx, high)))
        elif wall == "south" and not tank.solid[1, k]:
            faces.append(((low, dx), (high, dx)))
        elif wall == "north" and not tank.solid[n - 2, k]:
            faces.append(((low, size - dx), (high, size - dx)))
    return np.asarray(faces, dtype=np.float64).reshape(-1, 2, 2)


def openings(config: dict[str, Any], tank: TankGeometry, source: str = "run"
             ) -> list[Opening]:
    """The inlets and outlets of a run's config (``flow.inlets``, ``flow.outlets``)."""
    flow = config.get("flow") or {}
    found = []
    for kind in ("inlet", "outlet"):
        for k, seg in enumerate(flow.get(f"{kind}s") or ()):
            try:
                wall, start, end = str(seg["wall"]), float(seg["start"]), float(seg["end"])
            except (KeyError, TypeError, ValueError) as err:
                raise RunFileError(f"{source}: config flow.{kind}s[{k}] = {seg!r} is not a "
                                   f"{{wall, start, end}} segment") from err
            if wall not in WALLS:
                raise RunFileError(f"{source}: config flow.{kind}s[{k}].wall = {wall!r} "
                                   f"(expected one of {', '.join(WALLS)})")
            faces = opening_faces(wall, start, end, tank)
            if faces.shape[0] == 0:
                raise RunFileError(f"{source}: config flow.{kind}s[{k}] ({wall} "
                                   f"{start:g}-{end:g} m) opens no wall cell "
                                   f"(dx = {tank.dx:.4g} m)")
            found.append(Opening(kind, wall, start, end, faces))
    return found


# -- the turning shock -----------------------------------------------------------------------------

def turning_shock(x: np.ndarray, y: np.ndarray, u: np.ndarray, v: np.ndarray,
                  solid: np.ndarray, s_u2: float) -> list[np.ndarray]:
    """The turning shock (paper Fig. 10b, green line), defined operationally: the parts of
    the contour |U| = S_U2, the edge of the counter-current region |U| > S_U2, where the
    flow carries agents into that region, U . grad|U| > 0.

    ``x`` (nx,), ``y`` (ny,) cell centres [m], ``u``, ``v`` (ny, nx) [m/s]. The contour is
    matplotlib's (contourpy) on the cell-centre speeds with the walls masked; U . grad|U|
    (central differences, U = 0 in the walls) is interpolated bilinearly onto the contour's
    vertices and every contour line is cut into its runs of vertices where it is positive.
    Returns (P, 2) polylines [m], none if the contour is empty."""
    import contourpy
    from scipy.interpolate import RegularGridInterpolator

    u = np.where(solid, 0.0, u)
    v = np.where(solid, 0.0, v)
    speed = np.hypot(u, v)
    grad_y, grad_x = np.gradient(speed, y, x)
    inflow = np.where(solid, np.nan, u * grad_x + v * grad_y)
    lines = contourpy.contour_generator(x, y, np.ma.masked_where(solid, speed),
                                        line_type="Separate").lines(s_u2)
    at_vertices = RegularGridInterpolator((y, x), inflow, bounds_error=False, fill_value=np.nan)
    shock = []
    for line in lines:
        into = at_vertices(line[:, ::-1]) > 0
        closed = line.shape[0] > 2 and np.allclose(line[0], line[-1])
        if closed and into.all():
            shock.append(line)
            continue
        if closed and into[0]:  # start the loop at a vertex outside, so no run wraps around
            shift = int(np.argmin(into))
            line, into = np.roll(line[:-1], -shift, axis=0), np.roll(into[:-1], -shift)
            line, into = np.vstack([line, line[:1]]), np.append(into, into[0])
        edges = np.diff(np.concatenate([[0], into.astype(np.int8), [0]]))
        for start, stop in zip(np.flatnonzero(edges == 1), np.flatnonzero(edges == -1)):
            if stop - start >= 2:
                shock.append(line[start:stop])
    return shock


# -- persistent clusters ---------------------------------------------------------------------------

@dataclass(frozen=True)
class PersistentCluster:
    """A peak of the time-averaged density: centre [m], peak density [1/m^2], share of the
    agents in its cells, and its centre's distance from the nearest turning shock [m]."""

    x: float
    y: float
    peak_density: float
    share: float
    cells: int
    shock_distance: float = math.nan


def persistent_clusters(density: np.ndarray, tank: TankGeometry, threshold: float,
                        separation: float = SEPARATION) -> list[PersistentCluster]:
    """The peaks of a time-averaged density map (``density`` (ny, nx) [1/m^2]) above
    ``threshold`` [1/m^2], highest first (see the module's doc)."""
    from scipy.ndimage import maximum_filter

    fluid = ~tank.solid
    values = np.where(fluid & np.isfinite(density), density, -np.inf)
    above = values > threshold
    if not above.any():
        return []
    peaks = above & (values >= maximum_filter(values, size=3, mode="constant", cval=-np.inf))
    xc, yc = np.meshgrid(tank.x_centres, tank.y_centres)
    order = np.argsort(-values[peaks], kind="stable")
    candidates = np.column_stack([xc[peaks], yc[peaks]])[order]
    kept: list[np.ndarray] = []
    for point in candidates:
        if all(np.hypot(*(point - k)) >= separation for k in kept):
            kept.append(point)
    centres = np.asarray(kept)
    cells = np.column_stack([xc[above], yc[above]])
    owner = np.argmin(np.hypot(cells[:, None, 0] - centres[None, :, 0],
                               cells[:, None, 1] - centres[None, :, 1]), axis=1)
    weight = values[above]
    total = float(np.where(fluid & np.isfinite(density), density, 0.0).sum())
    found = []
    for k in range(centres.shape[0]):
        mine = owner == k
        w = weight[mine]
        found.append(PersistentCluster(
            x=float((w * cells[mine, 0]).sum() / w.sum()),
            y=float((w * cells[mine, 1]).sum() / w.sum()),
            peak_density=float(w.max()), share=float(w.sum() / total) if total > 0 else 0.0,
            cells=int(mine.sum())))
    return found


# -- one run ---------------------------------------------------------------------------------------

@dataclass
class RunPlaces:
    """The measures of one run over its window (see the module's doc)."""

    source: str
    window: tuple[float, float]  # asked for [s]
    first_time: float  # the frames used span first_time..last_time [s]
    last_time: float
    frames: int
    n_agents: float  # mean agents with finite positions per frame
    near_outlet: float
    near_inlet: float
    quiet_quarter: float
    lower_right_quarter: float
    mean_density: float  # N / A_fluid [1/m^2]
    threshold: float  # [1/m^2]
    shock_flow: str  # "mean over the window" or "frame at T s"
    clusters: list[PersistentCluster]
    shock: list[np.ndarray] = field(repr=False)
    openings: list[Opening] = field(repr=False)
    density: np.ndarray = field(repr=False)  # (ny, nx) [1/m^2]
    notes: list[str] = field(default_factory=list)

    def as_dict(self) -> dict[str, Any]:
        """Every number, JSON-ready (NaN as None)."""
        out = {k: _plain(getattr(self, k)) for k in (
            "source", "first_time", "last_time", "frames", "n_agents", *FRACTIONS,
            "mean_density", "threshold", "shock_flow", "notes")}
        out["window"] = list(self.window)
        out["openings"] = [o.describe() for o in self.openings]
        out["clusters"] = [{k: _plain(v) for k, v in vars(c).items()} for c in self.clusters]
        out["shock_lines"] = len(self.shock)
        return out


def _plain(value: Any) -> Any:
    if isinstance(value, (float, np.floating)):
        return float(value) if np.isfinite(value) else None
    if isinstance(value, np.integer):
        return int(value)
    return value


def measure_run(ds: xr.Dataset, *, source: str = "run", window: tuple[float, float] = WINDOW,
                near: float = NEAR, density_factor: float = DENSITY_FACTOR,
                separation: float = SEPARATION, shock_time: float | None = None,
                stride: int = 1) -> RunPlaces:
    """The inflow-tank measures of one run dataset (the run-file layout) over ``window``.

    Raises:
        RunFileError: a variable is missing or malformed (the message names it).
        InflowError: the window holds no frame, a bad option.
    """
    t0, t1 = (float(t) for t in window)
    if not t1 > t0:
        raise InflowError(f"window {t0:g}-{t1:g} s: its end must come after its start")
    for name, value in (("near", near), ("density_factor", density_factor),
                        ("separation", separation), ("stride", stride)):
        if not value > 0:
            raise InflowError(f"{name} = {value:g}: must be positive")
    times = run_times(ds, source)
    x = run_variable(ds, "x", source)
    y = run_variable(ds, "y", source)
    u = run_variable(ds, "u", source, " (no flow: the measures need the run's flow)")
    v = run_variable(ds, "v", source, " (no flow: the measures need the run's flow)")
    try:
        tank = TankGeometry(*run_tank(ds, source))
    except ValueError as err:  # no fluid cell, a size that is not positive
        raise RunFileError(f"{source}: {err}") from err
    if u.shape[1:] != tank.solid.shape or v.shape[1:] != tank.solid.shape:
        raise RunFileError(f"{source}: flow grid {u.shape[1:]} != 'solid' {tank.solid.shape}")
    config = run_config(ds, source)
    places = openings(config, tank, source)
    picked = np.flatnonzero(ts.in_window(times, (t0, t1)))[::int(stride)]
    if picked.size == 0:
        raise InflowError(f"{source}: the window {t0:g}-{t1:g} s holds no frame (the run "
                          f"spans {times[0]:g}-{times[-1]:g} s)")
    notes = []
    step = (times[-1] - times[0]) / (times.size - 1) * stride if times.size > 1 else 0.0
    if times[picked[0]] - t0 > step or t1 - times[picked[-1]] > step:
        notes.append(f"the run covers {times[picked[0]]:g}-{times[picked[-1]]:g} s of the "
                     f"window {t0:g}-{t1:g} s")
    outlets = [o for o in places if o.kind == "outlet"]
    inlets = [o for o in places if o.kind == "inlet"]
    for kind, group in (("outlet", outlets), ("inlet", inlets)):
        if not group:
            notes.append(f"the config has no {kind} (flow.{kind}s): its fraction is NaN")
    half = tank.size / 2
    sums = {name: 0.0 for name in FRACTIONS}
    counted = 0
    agents = 0
    density_sum = np.zeros(tank.solid.shape)
    flow_sum = np.zeros((2, *tank.solid.shape))
    for begin in range(0, picked.size, FRAME_CHUNK):
        last = picked[min(begin + FRAME_CHUNK, picked.size) - 1]
        chunk = slice(int(picked[begin]), int(last) + 1, int(stride))  # a slice reads fast
        xs = np.asarray(x[chunk].values, dtype=np.float64)
        ys = np.asarray(y[chunk].values, dtype=np.float64)
        if shock_time is None:
            flow_sum[0] += np.asarray(u[chunk].values, dtype=np.float64).sum(axis=0)
            flow_sum[1] += np.asarray(v[chunk].values, dtype=np.float64).sum(axis=0)
        for fx, fy in zip(xs, ys):
            valid = np.isfinite(fx) & np.isfinite(fy)
            n = int(valid.sum())
            if n == 0:
                continue
            points = np.column_stack([fx[valid], fy[valid]])
            counted += 1
            agents += n
            for name, group in (("near_outlet", outlets), ("near_inlet", inlets)):
                if group:
                    d = np.min([o.distance(points) for o in group], axis=0)
                    sums[name] += float((d <= near).sum()) / n
            right = points[:, 0] > half
            sums["quiet_quarter"] += float((right & (points[:, 1] > half)).sum()) / n
            sums["lower_right_quarter"] += float((right & (points[:, 1] < half)).sum()) / n
            density_sum += density_map(points, tank)
    if counted == 0:
        raise InflowError(f"{source}: no agent has a finite position in the window "
                          f"{t0:g}-{t1:g} s")
    fractions = {name: sums[name] / counted for name in FRACTIONS}
    fractions["near_outlet"] = fractions["near_outlet"] if outlets else math.nan
    fractions["near_inlet"] = fractions["near_inlet"] if inlets else math.nan
    density = density_sum / counted
    fluid_area = float((~tank.solid).sum()) * tank.dx ** 2
    mean_density = agents / counted / fluid_area
    threshold = density_factor * mean_density
    if shock_time is None:
        flow = flow_sum / picked.size
        shock_flow = f"mean over {times[picked[0]]:g}-{times[picked[-1]]:g} s"
    else:
        if not times[0] <= shock_time <= times[-1]:
            raise InflowError(f"{source}: shock time {shock_time:g} s lies outside the run "
                              f"({times[0]:g}-{times[-1]:g} s)")
        k = int(np.argmin(np.abs(times - shock_time)))
        flow = np.stack([np.asarray(u[k].values, np.float64), np.asarray(v[k].values,
                                                                        np.float64)])
        shock_flow = f"frame at {times[k]:g} s"
    try:
        s_u2 = float(config["counter_current"]["s_u2"])
    except (KeyError, TypeError, ValueError) as err:
        raise RunFileError(f"{source}: attribute 'config' has no counter_current.s_u2, the "
                           f"speed of the turning shock") from err
    flow = np.nan_to_num(flow)
    shock = turning_shock(tank.x_centres, tank.y_centres, flow[0], flow[1], tank.solid, s_u2)
    if not shock:
        notes.append(f"the flow ({shock_flow}) has no turning shock (|U| = S_U2 = {s_u2:g} "
                     f"m/s entered by the flow): shock distances are NaN")
    starts, ends = polyline_segments(shock)
    clusters = persistent_clusters(density, tank, threshold, separation)
    if shock:
        distances = distance_to_segments([(c.x, c.y) for c in clusters] or np.empty((0, 2)),
                                         starts, ends)
        clusters = [PersistentCluster(**{**vars(c), "shock_distance": float(d)})
                    for c, d in zip(clusters, distances)]
    return RunPlaces(source, (t0, t1), float(times[picked[0]]), float(times[picked[-1]]),
                     counted, agents / counted, fractions["near_outlet"],
                     fractions["near_inlet"], fractions["quiet_quarter"],
                     fractions["lower_right_quarter"], mean_density,
                     threshold, shock_flow, clusters, shock, places, density, notes)


def measure_file(path: str | Path, **options: Any) -> RunPlaces:
    """:func:`measure_run` of a run file (read lazily, chunk by chunk)."""
    ds = open_run(path)
    with ds:
        return measure_run(ds, source=str(path), **options)


# -- over runs -------------------------------------------------------------------------------------

def summarise(runs: list[RunPlaces]) -> dict[str, Any]:
    """An ensemble of runs: per fraction the mean, the sample standard deviation (NaN from
    one run) and the runs' values; the clusters per run; every cluster's shock distance
    pooled, with its median, range and count, and per run."""
    out: dict[str, Any] = {"runs": len(runs)}
    for name in FRACTIONS:
        values = np.array([getattr(r, name) for r in runs], dtype=np.float64)
        mean, spread, count = ts.ensemble(values[:, None])
        out[name] = {"mean": _plain(mean[0]), "sd": _plain(spread[0]),
                     "runs": int(count[0]), "per_run": [_plain(v) for v in values]}
    per_run = [[c.shock_distance for c in r.clusters] for r in runs]
    pooled = np.array([d for ds in per_run for d in ds], dtype=np.float64)
    finite = pooled[np.isfinite(pooled)]
    out["clusters_per_run"] = [len(r.clusters) for r in runs]
    out["shock_distance"] = {
        "median": _plain(np.median(finite)) if finite.size else None,
        "min": _plain(finite.min()) if finite.size else None,
        "max": _plain(finite.max()) if finite.size else None,
        "clusters": int(pooled.size), "with_shock": int(finite.size),
        "per_run": [[_plain(d) for d in ds] for ds in per_run]}
    return out
