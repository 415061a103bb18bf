"""``jelly-sim sweep SWEEP.yaml --out DIR``: parameter sweeps on dask.distributed.

A sweep file names a base config, fixed overrides, a grid of values per swept key, the number
of runs M per point and the duration. Every (point, run) is one task: simulate the run to a
NetCDF run file, analyse it (:mod:`jelly_analysis_node.analyze`) and write its metrics file,
both as soon as the task finishes. At the end the results of every point are gathered into
``DIR/results.nc`` with dims (swept axes..., run, time) plus the window statistics, the
extremes and swarm snapshots, which ``jelly-sim figures`` draws.

Sweep file (YAML; paths relative to the sweep file)::

    name: exp1_eps_phi0            # identifies the sweep; part of every seed
    description: ...               # free text (optional)
    paper: "Fig. 5"                # what it reproduces (optional)
    base: ../config/grid1_quiescent.yaml
    set: {signaling.s_phi2: 0.17}  # fixed overrides of the base config (optional)
    grid:                          # axes of a full Cartesian product, in this order
      signaling.eps_phi0: [0.01, 0.04, 0.16, 0.64]   # a config key (dotted or leaf): values
      behaviour:                   # any other name: a named-variant axis, label -> overrides
        passive: {eps_phi0: 0.0, eps_u0: 0.0}
        all: {}
    runs: 16                       # M runs per point
    duration: 900                  # simulated seconds per run (run.duration)
    analysis:                      # all optional
      cluster_radius: 0.5          # R_c [m] (default by tank size: 0.5 m <= 60 m < 1 m)
      csd_window: [30, 200]        # window [s] of the CSD and mean cluster sizes
      windows: {onset: [0, 10]}    # further named CSD / cluster-size windows [s]
      density_window: null         # window [s] of the density map (null: whole run)
      extremes_window: null        # window [s] searched for R_min, Hex_max, Phi_max, tau*
      smoothing_window: 20         # Gaussian kernel [s]
      voronoi: true                # also the Delaunay (Voronoi) variants of R and Hex
      stride: 1                    # analyse every k-th frame (1: all, 0.5 s apart)
    snapshots: [300, 600]          # swarm snapshots kept per run [s] (the last frame always)
    snapshot_at_tau: true          # also the snapshot at the run's clustering time tau*_R
    run_files: keep                # keep | drop (delete each run file once analysed)
    figures: {...}                 # hints for `jelly-sim figures` (optional, free mapping)
    quick:                         # the --quick variant: any of runs, duration, grid, set,
      runs: 2                      # analysis, snapshots, snapshot_at_tau, run_files;
      duration: 60                 # replaces the keys it names (analysis is merged)

Unknown keys, bad values and configs that do not validate are rejected before anything runs,
with the key named. ``run.seed`` and ``run.duration`` cannot be swept or set (seeds derive
from the sweep, the duration is ``duration``).

Seeds: ``SeedSequence(entropy=sha256(name, quick flag, base config after ``set``),
spawn_key=(point index, run index))``, 63 bits; they depend on the sweep and the task alone,
never on scheduling. Raising ``runs`` keeps the seeds (and results) of the runs already done.

Output layout::

    DIR/sweep.json                          the resolved sweep and its task table (seeds)
    DIR/runs/p000_<label>/run_00.nc         run file (`jelly-sim run` layout)
    DIR/runs/p000_<label>/run_00.metrics.nc one run's metrics (`jelly-sim analyze` layout,
                                            plus raw cluster-size counts and snapshots)
    DIR/runs/p000_<label>/metrics.nc        the point's M runs as one ensemble (with
                                            --point-metrics)
    DIR/results.nc                          every point, dims (axes..., run, time, ...)
    DIR/failures.json                       tasks that failed, with their parameters

results.nc: one coordinate per axis (numbers, or labels for a variant axis; attributes
``key`` and ``kind``) before the dims of every variable of the `jelly-sim analyze` layout:
``q_run (axes, run, time)``, ``q_smooth (axes, time)``, the extremes ``R_min``, ``tau_R``, ...
``(axes)`` and per run ``R_min_run (axes, run)``, the window means ``*_window`` (and per run
``*_window_run``; ``*_window_<name>`` and ``csd_<name>`` for the named windows), ``csd``,
the time-resolved CSD ``csd_over_time (axes, csd_time, cluster_size)`` (runs averaged, time
bins of about duration / 200) with ``csd_time_samples (axes, csd_time)``, ``density``; swarm
snapshots ``snap_x``, ``snap_y``, ``snap_theta`` (axes, run, snapshot, agent) and
``snap_tracer``, ``snap_u``, ``snap_v`` (axes, run, snapshot, y, x) with ``snapshot_time``
and the labels ``t=300``, ..., ``tau_R``, ``final``; per point ``config`` (JSON) and
``point_label``; per task ``done``, ``task_seed``, ``wall_sim_s``, ``wall_analysis_s``.
A run that did not finish is NaN.

Resume: a task whose metrics file exists and matches its config, seed, snapshots and
per-frame analysis settings (R_c, stride, Voronoi, density window; with snapshot_at_tau also
the smoothing and the extremes window) is skipped; a run file that is complete and matches
is analysed again rather than re-run. The time windows are applied when the results are
gathered: change them and ``--aggregate-only``.
Files are written under temporary names and renamed when complete, so a killed task leaves
nothing that looks done. A failed task is reported with its parameters; the others go on.

Cluster: by default a LocalCluster on this machine (processes, one thread each, scheduler
and workers on 127.0.0.1, no dashboard); ``--scheduler ADDRESS`` uses an existing dask
scheduler instead. Tasks read configs from the task itself but write their files into DIR
on the worker, so workers of a remote cluster must share DIR's file system.
"""

from __future__ import annotations

import argparse
import copy
import difflib
import hashlib
import json
import math
import os
import re
import sys
import time as wallclock
import traceback
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from jelly_sim_node import __version__, params

SWEEP_KEYS = ("name", "description", "paper", "base", "set", "grid", "runs", "duration",
              "analysis", "snapshots", "snapshot_at_tau", "run_files", "figures", "quick")
QUICK_KEYS = ("runs", "duration", "grid", "set", "analysis", "snapshots", "snapshot_at_tau",
              "run_files", "description")
ANALYSIS_KEYS = ("cluster_radius", "csd_window", "windows", "density_window",
                 "extremes_window", "smoothing_window", "voronoi", "stride")
RESERVED_DIMS = ("run", "time", "cluster_size", "size_k", "x", "y", "agent", "snapshot",
                 "point", "csd_time")
#: Config keys a sweep may not touch: seeds derive from the sweep, duration is `duration`.
FORBIDDEN_KEYS = ("run.seed", "run.duration")
SEED_BITS = 63
#: No dashboard; the scheduler's small HTTP server (health routes) on a free loopback port
#: (dask would otherwise try 8787 first).
LOOPBACK_HTTP = {"scheduler_kwargs": {"dashboard_address": "127.0.0.1:0"}}
WORKER_ENV = {"NUMBA_NUM_THREADS": "1", "OMP_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1",
              "MKL_NUM_THREADS": "1"}


class SweepError(ValueError):
    """A sweep file or output folder that cannot be used; the message names the key."""


# -- the sweep file --------------------------------------------------------------------------------

@dataclass(frozen=True)
class Axis:
    """One swept axis: a config key with values, or named variants with their overrides."""

    name: str  # the dimension name in results.nc: the leaf of a config key, or the label
    key: str | None  # dotted config key, None for a variant axis
    values: tuple  # numbers / strings (config axis) or variant labels
    overrides: tuple[dict[str, Any], ...]  # per value: {dotted key: value}

    @property
    def is_variant(self) -> bool:
        return self.key is None

    def describe(self) -> str:
        shown = ", ".join(_fmt(v) for v in self.values)
        return f"{self.key or self.name}: [{shown}]"


@dataclass(frozen=True)
class Analysis:
    cluster_radius: float | None = None
    csd_window: tuple[float, float] = (30.0, 200.0)
    windows: tuple[tuple[str, tuple[float, float]], ...] = ()
    density_window: tuple[float, float] | None = None
    extremes_window: tuple[float, float] | None = None
    smoothing_window: float = 20.0
    voronoi: bool = True
    stride: int = 1

    def to_dict(self) -> dict[str, Any]:
        return {"cluster_radius": self.cluster_radius, "csd_window": list(self.csd_window),
                "windows": {k: list(v) for k, v in self.windows},
                "density_window": (list(self.density_window) if self.density_window
                                   else None),
                "extremes_window": (list(self.extremes_window) if self.extremes_window
                                    else None),
                "smoothing_window": self.smoothing_window, "voronoi": self.voronoi,
                "stride": self.stride}


@dataclass(frozen=True)
class Point:
    index: int
    coords: tuple  # one value (or label) per axis
    overrides: dict[str, Any]  # {dotted key: value}, every axis applied
    label: str  # "eps_phi0=0.04, behaviour=all"

    @property
    def dirname(self) -> str:
        safe = re.sub(r"[^A-Za-z0-9.+-]+", "_", self.label.replace(", ", "__").replace("=", "-"))
        return f"p{self.index:03d}_{safe}"[:120]


@dataclass(frozen=True, repr=False)
class Task:
    """One (point, run): everything a worker needs, as plain data."""

    sweep: str
    point: int
    run: int
    seed: int
    label: str
    params: dict[str, Any]  # axis name -> value, for reports
    config: str  # the full resolved config as JSON (seed and duration applied)
    run_file: str
    metrics_file: str
    analysis: dict[str, Any]
    snapshots: tuple[float, ...]
    snapshot_at_tau: bool
    run_files: str

    def describe(self) -> str:
        return f"point {self.point} ({self.label}) run {self.run} (seed {self.seed})"

    def __repr__(self) -> str:  # short: dask logs failed tasks with their arguments
        return f"Task({self.sweep}: {self.describe()})"


@dataclass
class Sweep:
    name: str
    source: Path | None
    base_path: Path
    base: params.Config  # base config with `set` and `duration` applied
    fixed: dict[str, Any]
    axes: tuple[Axis, ...]
    runs: int
    duration: float
    analysis: Analysis
    snapshots: tuple[float, ...]
    snapshot_at_tau: bool
    run_files: str
    quick: bool = False
    description: str = ""
    paper: str = ""
    figures: dict[str, Any] = field(default_factory=dict)
    notes: list[str] = field(default_factory=list)

    # -- derived -----------------------------------------------------------------------------
    @property
    def shape(self) -> tuple[int, ...]:
        return tuple(len(a.values) for a in self.axes)

    @property
    def entropy(self) -> int:
        """The sweep's identity for seeding: its name, the quick flag and the base config."""
        text = json.dumps({"name": self.name, "quick": self.quick,
                           "base": json.loads(self.base.to_json())}, sort_keys=True)
        return int.from_bytes(hashlib.sha256(text.encode()).digest()[:16], "little")

    def seed(self, point: int, run: int) -> int:
        """Seed of task (point, run): a pure function of the sweep and the task."""
        seq = np.random.SeedSequence(entropy=self.entropy, spawn_key=(int(point), int(run)))
        return int(seq.generate_state(1, np.uint64)[0] >> np.uint64(64 - SEED_BITS))

    def points(self) -> list[Point]:
        points = []
        for index, combo in enumerate(np.ndindex(*self.shape) if self.axes else [()]):
            overrides: dict[str, Any] = {}
            coords, parts = [], []
            for axis, k in zip(self.axes, combo):
                coords.append(axis.values[k])
                overrides.update(axis.overrides[k])
                parts.append(f"{axis.name}={_fmt(axis.values[k])}")
            points.append(Point(index, tuple(coords), overrides, ", ".join(parts) or "base"))
        return points

    def point_config(self, point: Point) -> params.Config:
        return self.base.updated(point.overrides) if point.overrides else self.base

    def tasks(self, out: str | Path) -> list[Task]:
        out = Path(out)
        tasks = []
        for point in self.points():
            cfg = self.point_config(point)
            folder = out / "runs" / point.dirname
            names = {axis.name: value for axis, value in zip(self.axes, point.coords)}
            for run in range(self.runs):
                seed = self.seed(point.index, run)
                tasks.append(Task(
                    sweep=self.name, point=point.index, run=run, seed=seed, label=point.label,
                    params=names, config=cfg.updated({"run.seed": seed}).to_json(),
                    run_file=str(folder / f"run_{run:02d}.nc"),
                    metrics_file=str(folder / f"run_{run:02d}.metrics.nc"),
                    analysis=self.analysis.to_dict(), snapshots=self.snapshots,
                    snapshot_at_tau=self.snapshot_at_tau, run_files=self.run_files))
        return tasks

    def to_dict(self) -> dict[str, Any]:
        return {
            "name": self.name, "description": self.description, "paper": self.paper,
            "source": str(self.source) if self.source else None,
            "base": str(self.base_path), "quick": self.quick, "set": self.fixed,
            "grid": [{"name": a.name, "key": a.key, "values": list(a.values),
                      "overrides": list(a.overrides)} for a in self.axes],
            "runs": self.runs, "duration": self.duration,
            "analysis": self.analysis.to_dict(), "snapshots": list(self.snapshots),
            "snapshot_at_tau": self.snapshot_at_tau, "run_files": self.run_files,
            "figures": self.figures, "entropy": str(self.entropy),
        }

    def summary(self) -> str:
        head = (f"sweep {self.name}{' (quick)' if self.quick else ''}: "
                f"{math.prod(self.shape)} point(s) x {self.runs} run(s) of "
                f"{self.duration:g} s on {self.base_path.name}")
        lines = [head]
        lines += [f"  {a.describe()}" for a in self.axes]
        lines += [f"  note: {n}" for n in self.notes]
        return "\n".join(lines)


def _fmt(value: Any) -> str:
    return f"{value:g}" if isinstance(value, float) else str(value)


def _where(source: Path | None) -> str:
    return str(source) if source else "sweep"


def _suggest(key: str, known: Sequence[str]) -> str:
    near = difflib.get_close_matches(str(key), list(known), n=1)
    return f" (did you mean '{near[0]}'?)" if near else ""


def _number(value: Any, where: str, *, positive: bool = False, integer: bool = False) -> Any:
    ok = isinstance(value, (int, float)) and not isinstance(value, bool)
    if integer:
        ok = isinstance(value, int) and not isinstance(value, bool)
    if not ok or (positive and value <= 0) or not math.isfinite(value):
        kind = "a positive " if positive else "a "
        raise SweepError(f"{where} = {value!r}: expected {kind}"
                         f"{'integer' if integer else 'number'}")
    return value


def _window(value: Any, where: str) -> tuple[float, float]:
    if (not isinstance(value, (list, tuple)) or len(value) != 2
            or not all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in value)):
        raise SweepError(f"{where} = {value!r}: expected [t0, t1] in seconds")
    t0, t1 = float(value[0]), float(value[1])
    if t1 < t0 or t0 < 0:
        raise SweepError(f"{where} = {value!r}: expected 0 <= t0 <= t1")
    return t0, t1


def _overrides(mapping: Any, where: str) -> dict[str, Any]:
    """{leaf or dotted key: value} -> {dotted key: value}, keys checked."""
    if mapping is None:
        return {}
    if not isinstance(mapping, dict):
        raise SweepError(f"{where}: expected a mapping of config keys to values, got "
                         f"{type(mapping).__name__}")
    out = {}
    for key, value in mapping.items():
        try:
            dotted = params.resolve_key(str(key))
        except params.ConfigError as err:
            raise SweepError(f"{where}.{key}: {err}") from None
        if dotted in FORBIDDEN_KEYS:
            raise SweepError(f"{where}.{key}: {dotted} cannot be set in a sweep (seeds derive "
                             f"from the sweep and the task; the duration is 'duration')")
        if dotted in out:
            raise SweepError(f"{where}: {dotted} is given twice")
        out[dotted] = value
    return out


def _parse_axes(grid: Any, where: str) -> tuple[Axis, ...]:
    if grid is None:
        return ()
    if not isinstance(grid, dict):
        raise SweepError(f"{where}: expected a mapping of axes (config key -> list of values, "
                         f"or name -> mapping of named variants)")
    axes: list[Axis] = []
    for name, spec in grid.items():
        name = str(name)
        at = f"{where}.{name}"
        try:
            key = params.resolve_key(name)
        except params.ConfigError as err:
            key, err_text = None, str(err)
        if key is not None:
            if key in FORBIDDEN_KEYS:
                raise SweepError(f"{at}: {key} cannot be swept (seeds derive from the sweep "
                                 f"and the task; the duration is 'duration')")
            if not isinstance(spec, (list, tuple)) or not spec:
                raise SweepError(f"{at}: expected a non-empty list of values, got {spec!r}")
            if any(isinstance(v, (dict, list)) and key != "tank.obstacles" for v in spec):
                raise SweepError(f"{at}: values must be scalars, got {spec!r}")
            if len({json.dumps(v, sort_keys=True) for v in spec}) != len(spec):
                raise SweepError(f"{at}: repeated values in {spec!r}")
            leaf = key.split(".")[1]
            axes.append(Axis(leaf, key, tuple(spec), tuple({key: v} for v in spec)))
        else:
            if not isinstance(spec, dict) or not spec or not all(
                    isinstance(v, dict) or v is None for v in spec.values()):
                raise SweepError(f"{at}: not a config key ({err_text.removeprefix('unknown config key ')}) "
                                 f"and not a mapping of named variants (label -> overrides)")
            if not re.fullmatch(r"[A-Za-z_][A-Za-z0-9_]*", name):
                raise SweepError(f"{at}: a variant axis name must be an identifier")
            labels = tuple(str(label) for label in spec)
            axes.append(Axis(name, None, labels, tuple(
                _overrides(spec[label], f"{at}.{label}") for label in spec)))
    names = [a.name for a in axes]
    for a in axes:
        if names.count(a.name) > 1:
            raise SweepError(f"{where}: axis '{a.name}' appears twice")
        if a.name in RESERVED_DIMS:
            raise SweepError(f"{where}.{a.name}: '{a.name}' is reserved for a results dimension")
    for i, a in enumerate(axes):  # one key is swept by one axis only
        keys_a = {k for o in a.overrides for k in o}
        for b in axes[i + 1:]:
            shared = keys_a & {k for o in b.overrides for k in o}
            if shared:
                raise SweepError(f"{where}: {', '.join(sorted(shared))} is set by both axis "
                                 f"'{a.name}' and axis '{b.name}'")
    return tuple(axes)


def _parse_analysis(spec: Any, where: str, base: Analysis | None = None) -> Analysis:
    current = base or Analysis()
    if spec is None:
        return current
    if not isinstance(spec, dict):
        raise SweepError(f"{where}: expected a mapping")
    values = dict(current.__dict__)
    for key, value in spec.items():
        at = f"{where}.{key}"
        if key not in ANALYSIS_KEYS:
            raise SweepError(f"{at}: unknown analysis key{_suggest(key, ANALYSIS_KEYS)} "
                             f"(known: {', '.join(ANALYSIS_KEYS)})")
        if key == "cluster_radius":
            values[key] = None if value is None else float(_number(value, at, positive=True))
        elif key in ("csd_window",):
            values[key] = _window(value, at)
        elif key in ("density_window", "extremes_window"):
            values[key] = None if value is None else _window(value, at)
        elif key == "windows":
            if value is None:
                value = {}
            if not isinstance(value, dict):
                raise SweepError(f"{at}: expected a mapping name -> [t0, t1]")
            for name in value:
                if not re.fullmatch(r"[A-Za-z][A-Za-z0-9_]*", str(name)):
                    raise SweepError(f"{at}.{name}: window names must be identifiers")
            values[key] = tuple((str(k), _window(v, f"{at}.{k}")) for k, v in value.items())
        elif key == "smoothing_window":
            values[key] = float(_number(value, at))
            if values[key] < 0:
                raise SweepError(f"{at} = {value!r}: expected a number >= 0")
        elif key == "voronoi":
            if not isinstance(value, bool):
                raise SweepError(f"{at} = {value!r}: expected true or false")
            values[key] = value
        elif key == "stride":
            values[key] = int(_number(value, at, positive=True, integer=True))
    return Analysis(**values)


def _parse_snapshots(value: Any, where: str) -> tuple[float, ...]:
    if value is None:
        return ()
    if not isinstance(value, (list, tuple)):
        raise SweepError(f"{where}: expected a list of times [s]")
    return tuple(float(_number(v, f"{where}[{k}]")) for k, v in enumerate(value))


def parse_sweep(data: dict[str, Any], *, source: str | Path | None = None, quick: bool = False,
                runs: int | None = None, duration: float | None = None,
                run_files: str | None = None) -> Sweep:
    """Validate a sweep mapping (a parsed sweep file) into a :class:`Sweep`.

    ``quick`` applies the file's ``quick:`` block; ``runs`` and ``duration`` override the
    result (command-line ``--runs``/``--duration``), ``run_files`` the keep/drop choice. Every point's config is built and
    validated here, so a sweep that loads runs. Raises :class:`SweepError`."""
    source = Path(source) if source else None
    where = _where(source)
    if not isinstance(data, dict):
        raise SweepError(f"{where}: expected a mapping of sweep keys, got {type(data).__name__}")
    for key in data:
        if key not in SWEEP_KEYS:
            raise SweepError(f"{where}: unknown key '{key}'{_suggest(key, SWEEP_KEYS)} "
                             f"(known: {', '.join(SWEEP_KEYS)})")
    for key in ("name", "base", "runs", "duration"):
        if key not in data:
            raise SweepError(f"{where}: missing required key '{key}'")
    data = copy.deepcopy(data)
    notes: list[str] = []
    if quick:
        block = data.get("quick")
        if not isinstance(block, dict):
            raise SweepError(f"{where}: --quick needs a 'quick:' block in the sweep file")
        for key, value in block.items():
            if key not in QUICK_KEYS:
                raise SweepError(f"{where}: quick.{key}: unknown key{_suggest(key, QUICK_KEYS)}"
                                 f" (known: {', '.join(QUICK_KEYS)})")
            if key == "analysis":
                merged = dict(data.get("analysis") or {})
                merged.update(value or {})
                data["analysis"] = merged
            else:
                data[key] = value
    elif "quick" in data and not isinstance(data["quick"], dict):
        raise SweepError(f"{where}: quick: expected a mapping of overrides")

    name = data["name"]
    if not isinstance(name, str) or not re.fullmatch(r"[A-Za-z0-9][A-Za-z0-9_.-]*", name):
        raise SweepError(f"{where}: name = {name!r}: expected letters, digits, '_', '-', '.'")
    base_rel = data["base"]
    if not isinstance(base_rel, str):
        raise SweepError(f"{where}: base = {base_rel!r}: expected a path to a config file")
    base_path = Path(base_rel)
    if not base_path.is_absolute() and source is not None:
        base_path = (source.parent / base_path).resolve()
    if not base_path.exists():
        raise SweepError(f"{where}: base = {base_rel!r}: no such config file ({base_path})")
    fixed = _overrides(data.get("set"), "set")
    axes = _parse_axes(data.get("grid"), "grid")
    for axis in axes:
        shared = set(fixed) & {k for o in axis.overrides for k in o}
        if shared:
            raise SweepError(f"set: {', '.join(sorted(shared))} is also swept by grid axis "
                             f"'{axis.name}'; set it in one place")
    n_runs = runs if runs is not None else data["runs"]
    n_runs = int(_number(n_runs, "runs", positive=True, integer=True))
    dur = duration if duration is not None else data["duration"]
    dur = float(_number(dur, "duration", positive=True))
    analysis = _parse_analysis(data.get("analysis"), "analysis")
    snapshots = _parse_snapshots(data.get("snapshots"), "snapshots")
    late = [t for t in snapshots if t > dur]
    if late:
        notes.append(f"snapshots after the end of the run ({dur:g} s) dropped: "
                     f"{', '.join(_fmt(t) for t in late)} s")
        snapshots = tuple(t for t in snapshots if t <= dur)
    for wname, (t0, _) in (("csd_window", analysis.csd_window), *analysis.windows):
        if t0 > dur:
            notes.append(f"analysis window {wname} starts after the end of the run ({dur:g} s):"
                         f" its statistics will be undefined (NaN)")
    at_tau = data.get("snapshot_at_tau", True)
    if not isinstance(at_tau, bool):
        raise SweepError(f"snapshot_at_tau = {at_tau!r}: expected true or false")
    run_files = run_files or data.get("run_files", "keep")
    if run_files not in ("keep", "drop"):
        raise SweepError(f"run_files = {run_files!r}: expected 'keep' or 'drop'")
    figures = data.get("figures") or {}
    if not isinstance(figures, dict):
        raise SweepError("figures: expected a mapping")
    for key in ("description", "paper"):
        if not isinstance(data.get(key, ""), str):
            raise SweepError(f"{key}: expected text")

    try:
        base = params.load(base_path)
    except params.ConfigError as err:
        raise SweepError(f"base {base_path}: {err}") from None
    try:
        base = base.updated({**fixed, "run.duration": dur})
    except params.ConfigError as err:
        raise SweepError(f"set: {err}") from None
    sweep = Sweep(name=name, source=source, base_path=base_path, base=base, fixed=fixed,
                  axes=axes, runs=n_runs, duration=dur, analysis=analysis, snapshots=snapshots,
                  snapshot_at_tau=at_tau, run_files=run_files, quick=quick,
                  description=str(data.get("description", "")).strip(),
                  paper=str(data.get("paper", "")), figures=figures, notes=notes)
    for point in sweep.points():  # every point must validate before anything runs
        try:
            sweep.point_config(point)
        except params.ConfigError as err:
            keys = ", ".join(f"grid.{a.name} = {_fmt(v)}" for a, v in zip(axes, point.coords))
            raise SweepError(f"{where}: point {point.index} ({keys}): {err}") from None
    return sweep


def load_sweep(path: str | Path, *, quick: bool = False, runs: int | None = None,
               duration: float | None = None, run_files: str | None = None) -> Sweep:
    """Read and validate a sweep file; see :func:`parse_sweep`."""
    path = Path(path)
    if not path.exists():
        raise SweepError(f"{path}: no such sweep file")
    try:
        data = yaml.safe_load(path.read_text())
    except yaml.YAMLError as exc:
        raise SweepError(f"{path}: not valid YAML: {exc}") from None
    return parse_sweep(data, source=path.resolve(), quick=quick, runs=runs, duration=duration,
                       run_files=run_files)


# -- one task (runs on a worker) ---------------------------------------------------------------------

#: The analysis settings that shape a task's per-frame series. The time windows (CSD, named,
#: extremes) and the smoothing are applied again when the results are gathered, so changing
#: them needs no task re-run
#: (``--aggregate-only``); the per-run metrics file keeps the values it was written with.
#: (the snapshot at tau*_R depends on the smoothing and the extremes window, so with
#: ``snapshot_at_tau`` these count too).
FRAME_ANALYSIS_KEYS = ("cluster_radius", "density_window", "stride", "voronoi")
TAU_ANALYSIS_KEYS = ("smoothing_window", "extremes_window")
_ANALYSIS_DEFAULTS = Analysis().to_dict()


def _frame_analysis(analysis: dict[str, Any], at_tau: bool) -> str:
    keys = FRAME_ANALYSIS_KEYS + (TAU_ANALYSIS_KEYS if at_tau else ())
    return json.dumps({k: analysis.get(k, _ANALYSIS_DEFAULTS[k]) for k in keys},
                      sort_keys=True)


def task_status(task: Task) -> str:
    """'done' (metrics file matches), 'analyse' (run file matches) or 'run'."""
    import netCDF4

    def attrs(path: str) -> dict[str, Any] | None:
        if not os.path.exists(path):
            return None
        try:
            with netCDF4.Dataset(path) as ds:
                return {k: ds.getncattr(k) for k in ds.ncattrs()}
        except OSError:
            return None

    m = attrs(task.metrics_file)
    if m is not None and m.get("task_config") == task.config and int(
            m.get("task_seed", -1)) == task.seed and m.get("task_snapshots") == json.dumps(
            [list(task.snapshots), task.snapshot_at_tau]):
        try:
            same = _frame_analysis(json.loads(m["task_analysis"]), task.snapshot_at_tau) \
                == _frame_analysis(task.analysis, task.snapshot_at_tau)
        except (KeyError, ValueError):
            same = False
        if same:
            return "done"  # whether or not the run file was kept
    r = attrs(task.run_file)
    if r is not None and r.get("config") == task.config and int(r.get("seed", -1)) == task.seed:
        return "analyse"
    return "run"


def run_task(task: Task) -> dict[str, Any]:
    """Simulate (unless a matching run file exists), analyse and write the task's files.

    Returns a small summary (timings and the run's extremes). Runs on a dask worker; all it
    needs is in ``task``."""
    for key, value in WORKER_ENV.items():
        os.environ.setdefault(key, value)
    from jelly_analysis_node import analyze as an
    from jelly_sim_node.apps.cli import run_to_file
    from jelly_sim_node.io.run_file import open_run, run_tank

    run_path, metrics_path = Path(task.run_file), Path(task.metrics_file)
    run_path.parent.mkdir(parents=True, exist_ok=True)
    status = task_status(task)
    if status == "done":
        return {"point": task.point, "run": task.run, "status": "skipped"}
    started = wallclock.perf_counter()
    sim_wall = 0.0
    if status == "run":
        cfg = params.from_dict(json.loads(task.config))
        partial = run_path.with_name(run_path.name + ".partial")
        run_to_file(cfg, partial, progress=False,
                    command=f"jelly-sim sweep {task.sweep}: {task.describe()}")
        os.replace(partial, run_path)
        sim_wall = wallclock.perf_counter() - started
    analysed = wallclock.perf_counter()
    a = task.analysis
    with open_run(run_path) as ds:
        cluster_radius = a["cluster_radius"]
        if cluster_radius is None:
            cluster_radius = an.default_cluster_radius(run_tank(ds, str(run_path))[0])
        view = ds.isel(time=slice(None, None, a["stride"])) if a["stride"] > 1 else ds
        density_window = tuple(a["density_window"]) if a["density_window"] else None
        series = an.analyze_run(view, source=str(run_path), cluster_radius=cluster_radius,
                                voronoi=a["voronoi"], density_window=density_window)
        extremes_window = tuple(a["extremes_window"]) if a.get("extremes_window") else None
        metrics = an.combine_runs([series], cluster_radius=cluster_radius,
                                  csd_window=tuple(a["csd_window"]),
                                  smoothing_window=a["smoothing_window"],
                                  density_window=density_window,
                                  extremes_window=extremes_window)
        times = list(task.snapshots)
        labels = [f"t={_fmt(t)}" for t in times]
        if task.snapshot_at_tau:
            tau = float(metrics["tau_R"])
            times.append(tau if math.isfinite(tau) else float(series.times[-1]))
            labels.append("tau_R")
        times.append(float(series.times[-1]))
        labels.append("final")
        snaps = _snapshots(ds, times, labels)
    analysis_wall = wallclock.perf_counter() - analysed
    metrics = metrics.assign(_raw_series(series)).merge(snaps)
    metrics.attrs.update({
        "task_sweep": task.sweep, "task_point": task.point, "task_run": task.run,
        "task_seed": task.seed, "task_label": task.label,
        "task_params": json.dumps(task.params), "task_config": task.config,
        "task_analysis": json.dumps(task.analysis, sort_keys=True),
        "task_snapshots": json.dumps([list(task.snapshots), task.snapshot_at_tau]),
        "density_frames": series.density_frames, "wall_sim_s": sim_wall,
        "wall_analysis_s": analysis_wall, "code_version": __version__,
    })
    tmp = metrics_path.with_name(metrics_path.name + ".partial")
    an.write_metrics(metrics, tmp)
    os.replace(tmp, metrics_path)
    if task.run_files == "drop":
        run_path.unlink(missing_ok=True)
    return {"point": task.point, "run": task.run, "status": status, "seed": task.seed,
            "wall_sim_s": sim_wall, "wall_analysis_s": analysis_wall,
            "wall_s": wallclock.perf_counter() - started,
            "R_min": float(metrics["R_min"]), "tau_R": float(metrics["tau_R"])}


def _raw_series(series) -> dict[str, Any]:
    """What combine_runs needs beyond the metrics file to rebuild the RunSeries exactly."""
    return {"size_counts": (("time", "size_k"), series.size_counts.astype(np.int32),
                            {"units": "1", "long_name": "clusters of size K (index K) per "
                                                        "frame"})}


def _snapshots(ds, times: Sequence[float], labels: Sequence[str]):
    import xarray as xr

    t = np.asarray(ds["time"].values, dtype=np.float64)
    idx = [int(np.argmin(np.abs(t - target))) for target in times]
    data = {"snapshot_time": (("snapshot",), t[idx], {"units": "s"})}
    for name in ("x", "y", "theta"):
        if name in ds.variables:
            data[f"snap_{name}"] = (("snapshot", "agent"),
                                    np.asarray(ds[name].isel(time=idx).values, np.float64),
                                    {"units": ds[name].attrs.get("units", "")})
    for name in ("tracer", "u", "v"):
        if name in ds.variables:
            data[f"snap_{name}"] = (("snapshot", "y", "x"),
                                    np.asarray(ds[name].isel(time=idx).values, np.float32),
                                    {"units": ds[name].attrs.get("units", "")})
    return xr.Dataset(data, coords={"snapshot": ("snapshot", np.array(labels, dtype=object))})


def read_task_file(metrics_path: str | Path) -> tuple[Any, Any, dict[str, Any]]:
    """A task's metrics file -> (RunSeries, snapshots Dataset, attributes).

    The :class:`~jelly_analysis_node.analyze.RunSeries` is rebuilt exactly as the task
    analysed it (per-frame series, raw cluster-size counts, density, tank), so runs combine
    as if analysed together. Read with netCDF4 directly (xarray's decoding of ~100 variables
    costs more than the data)."""
    import netCDF4
    import xarray as xr

    from jelly_analysis_node.analyze import RunSeries
    from jelly_analysis_node.statistics import SERIES, TankGeometry

    with netCDF4.Dataset(metrics_path) as nc:
        nc.set_auto_mask(False)
        attrs = {k: nc.getncattr(k) for k in nc.ncattrs()}

        def get(name):
            return np.asarray(nc[name][...])

        frames = nc.dimensions["time"].size
        series = {name: (get(f"{name}_run")[0].astype(np.float64) if f"{name}_run" in
                         nc.variables else np.full(frames, np.nan)) for name in SERIES}
        tank = TankGeometry(float(attrs["tank_size"]), get("solid").astype(bool))
        run = RunSeries(source=str(get("run_file")[0]), times=get("time").astype(np.float64),
                        series=series, size_counts=get("size_counts").astype(np.int32),
                        density=get("density_run")[0].astype(np.float64),
                        density_frames=int(attrs.get("density_frames", 0)), tank=tank,
                        seed=int(get("seed")[0]), code_version=str(attrs.get("code_versions", "")))
        snaps = {}
        for name, var in nc.variables.items():
            if name.startswith("snap") and name != "snapshot":
                snaps[name] = (var.dimensions, get(name), {"units": getattr(var, "units", "")})
        labels = np.array([str(v) for v in get("snapshot")], dtype=object)
    return run, xr.Dataset(snaps, coords={"snapshot": ("snapshot", labels)}), attrs


def load_run_series(metrics_path: str | Path):
    """The RunSeries a task analysed, rebuilt from its metrics file (see read_task_file)."""
    return read_task_file(metrics_path)[0]


# -- aggregation -------------------------------------------------------------------------------

def aggregate(sweep: Sweep, out: str | Path, log: Callable[[str], None] | None = None,
              point_files: bool = False) -> Path:
    """Gather every finished task into ``DIR/results.nc``.

    Runs are combined per point with :func:`jelly_analysis_node.analyze.combine_runs` from the
    series the tasks saved; missing runs are NaN (``done`` is False). ``point_files`` also
    writes each point's ensemble as ``DIR/runs/<point>/metrics.nc`` (the `jelly-sim analyze`
    layout, for `jelly-sim plot`). Returns the path of results.nc."""
    import xarray as xr

    from jelly_analysis_node import analyze as an
    from jelly_analysis_node import timeseries as ts

    out = Path(out).resolve()
    log = log or (lambda line: None)
    tasks = sweep.tasks(out)
    points = sweep.points()
    by_point: dict[int, list[Task]] = {}
    for t in tasks:
        by_point.setdefault(t.point, []).append(t)
    a = sweep.analysis
    point_sets: dict[int, xr.Dataset] = {}
    run_extra: dict[int, dict[str, np.ndarray]] = {}
    done = np.zeros((len(points), sweep.runs), dtype=bool)
    cluster_radius = a.cluster_radius
    for point in points:
        ready = [t for t in by_point[point.index] if task_status(t) == "done"]
        if not ready:
            continue
        loaded = [read_task_file(t.metrics_file) for t in ready]
        runs = [r for r, _, _ in loaded]
        attrs = [x for _, _, x in loaded]
        r_c = cluster_radius if cluster_radius is not None else an.default_cluster_radius(
            runs[0].tank.size)
        metrics = an.combine_runs(runs, cluster_radius=r_c, csd_window=a.csd_window,
                                  smoothing_window=a.smoothing_window,
                                  density_window=a.density_window,
                                  extremes_window=a.extremes_window)
        metrics = metrics.assign_coords(run=[t.run for t in ready])
        for t in ready:
            done[point.index, t.run] = True
        snap = xr.concat([sn for _, sn, _ in loaded], dim="run", join="outer").assign_coords(
            run=[t.run for t in ready])
        extra = {"wall_sim_s": np.array([float(x["wall_sim_s"]) for x in attrs]),
                 "wall_analysis_s": np.array([float(x["wall_analysis_s"]) for x in attrs])}
        # windowed statistics per run (error bars) and the extra named windows
        new: dict[str, tuple] = {}
        windows = (("csd_window", a.csd_window), *a.windows)
        for wname, window in windows:
            suffix = "" if wname == "csd_window" else f"_{wname}"
            for name in ("mean_cluster_size", "mean_cluster_size_per_agent",
                         "cluster_size_p95"):
                per = np.array([ts.windowed_mean(r.series[name], r.times, window)[0]
                                for r in runs])
                extra[f"{name}_window{suffix}_run"] = per
            if suffix:
                for name in ("mean_cluster_size", "mean_cluster_size_per_agent",
                             "cluster_size_p95"):
                    mean, std = ts.windowed_mean(
                        np.stack([_on_times(r, name, metrics) for r in runs]),
                        metrics["time"].values, window)
                    new[f"{name}_window{suffix}"] = ((), mean)
                    new[f"{name}_window{suffix}_std"] = ((), std)
                width = max(r.size_counts.shape[1] for r in runs)
                counts = np.zeros((len(runs), metrics.sizes["time"], width))
                for k, r in enumerate(runs):
                    place = np.searchsorted(metrics["time"].values, np.round(r.times, 6))
                    counts[k, place, :r.size_counts.shape[1]] = r.size_counts
                csd = ts.windowed_distribution(counts, metrics["time"].values, window)[1:]
                csd = np.concatenate([csd, np.zeros(max(0, metrics.sizes["cluster_size"]
                                                        - csd.size))])
                new[f"csd{suffix}"] = (
                    ("cluster_size",), csd[:metrics.sizes["cluster_size"]],
                    {"units": "1",
                     "long_name": f"rho_c(K) over {window[0]:g}-{window[1]:g} s and the runs"})
        new.update({k: (("run",), v) for k, v in extra.items()})
        metrics = metrics.assign(new)  # one merge: per-variable assignment is slow
        metrics = metrics.merge(snap.drop_vars([c for c in snap.coords if c not in (
            "run", "snapshot")], errors="ignore"), compat="override", join="outer")
        metrics.attrs.update({"point": point.index, "point_label": point.label,
                              "config": sweep.point_config(point).to_json(),
                              "sweep": sweep.name})
        if point_files:
            an.write_metrics(metrics, out / "runs" / point.dirname / "metrics.nc")
        point_sets[point.index] = metrics
        run_extra[point.index] = extra
    if not point_sets:
        raise SweepError(f"{out}: no finished task to aggregate")
    results = _stack(sweep, points, point_sets, done)
    path = out / "results.nc"
    tmp = path.with_name(path.name + ".partial")
    an.write_metrics(results, tmp)
    os.replace(tmp, path)
    log(f"wrote {path}: {int(done.sum())}/{done.size} runs over {len(points)} point(s)")
    return path


def _on_times(run, name: str, metrics) -> np.ndarray:
    out = np.full(metrics.sizes["time"], np.nan)
    place = np.searchsorted(metrics["time"].values, np.round(run.times, 6))
    out[place] = run.series[name]
    return out


def _stack(sweep: Sweep, points: list[Point], point_sets: dict, done: np.ndarray):
    """Point datasets -> one dataset with the axes as leading dims (missing = NaN)."""
    import xarray as xr

    shape = sweep.shape
    runs = np.arange(sweep.runs)
    sizes: dict[str, int] = {"run": sweep.runs}
    template: dict[str, tuple[tuple[str, ...], Any, dict]] = {}
    coord_sets: dict[str, Any] = {}
    for ds in point_sets.values():
        for dim, n in ds.sizes.items():
            if dim != "run":
                sizes[dim] = max(sizes.get(dim, 0), n)
        for name, var in ds.data_vars.items():
            template.setdefault(name, (var.dims, var.dtype, dict(var.attrs)))
        for c in ("time", "cluster_size", "x_centre", "y_centre", "snapshot", "csd_time"):
            if c in ds.coords and (c not in coord_sets or ds[c].size > coord_sets[c].size):
                coord_sets[c] = ds[c]
    axis_dims = tuple(a.name for a in sweep.axes)
    data = {}
    for name, (dims, dtype, attrs) in template.items():
        full_shape = shape + tuple(sizes[d] for d in dims)
        pad = 0.0 if name.startswith("csd") and "cluster_size" in dims else np.nan
        if dtype.kind in "OUS":
            arr = np.full(full_shape, "", dtype=object)
        else:
            arr = np.full(full_shape, np.nan, dtype=dtype if dtype.kind == "f" else np.float64)
        for point in points:
            ds = point_sets.get(point.index)
            if ds is None or name not in ds:
                continue
            var = ds[name]
            if "run" in dims:
                var = var.reindex(run=runs)
            target = np.unravel_index(point.index, shape) if shape else ()
            if dtype.kind not in "OUS":
                arr[target] = pad
            index = tuple(slice(0, var.sizes[d]) for d in dims)
            arr[target + index] = var.values
        data[name] = (axis_dims + dims, arr, attrs)
    configs = np.empty(shape, dtype=object)
    labels = np.empty(shape, dtype=object)
    for point in points:
        target = np.unravel_index(point.index, shape) if shape else ()
        configs[target] = sweep.point_config(point).to_json()
        labels[target] = point.label
    data["config"] = (axis_dims, configs, {"long_name": "resolved config of the point (JSON)"})
    data["point_label"] = (axis_dims, labels, {"long_name": "point label"})
    data["done"] = (axis_dims + ("run",), done.reshape(shape + (sweep.runs,)).astype(np.int8),
                    {"long_name": "1 if the run finished and is included"})
    seeds = np.array([[sweep.seed(p.index, r) for r in runs] for p in points], dtype=np.int64)
    data["task_seed"] = (axis_dims + ("run",), seeds.reshape(shape + (sweep.runs,)),
                         {"long_name": "seed of each (point, run)"})
    coords: dict[str, Any] = {"run": ("run", runs.astype(np.int32))}
    for axis in sweep.axes:
        values = np.array(axis.values, dtype=object if axis.is_variant else None)
        if values.dtype.kind in "OU":
            values = values.astype(object)
        coords[axis.name] = (axis.name, values, {
            "key": axis.key or "", "kind": "variant" if axis.is_variant else "config",
            "overrides": json.dumps(list(axis.overrides))})
    for name, c in coord_sets.items():
        values = c.values
        if name in ("time", "cluster_size", "snapshot", "csd_time") and values.size < sizes.get(
                c.dims[0], values.size):
            continue
        coords[name] = (c.dims[0], values, dict(c.attrs))
    if "cluster_size" in sizes and "cluster_size" not in coords:
        coords["cluster_size"] = ("cluster_size", np.arange(1, sizes["cluster_size"] + 1,
                                                            dtype=np.int32))
    first = next(iter(point_sets.values()))
    attrs = {k: v for k, v in first.attrs.items() if k not in (
        "point", "point_label", "config", "history")}
    attrs.update({
        "title": f"jelly-twin sweep {sweep.name}{' (quick)' if sweep.quick else ''}",
        "sweep": sweep.name, "sweep_description": sweep.description,
        "paper": sweep.paper, "quick": int(sweep.quick), "axes": json.dumps(list(axis_dims)),
        "sweep_json": json.dumps(sweep.to_dict()), "runs_per_point": sweep.runs,
        "duration": sweep.duration, "base_config": sweep.base.to_json(),
        "code_version": __version__,
        "created": wallclock.strftime("%Y-%m-%d %H:%M:%S"),
    })
    return xr.Dataset(data, coords, attrs)


# -- execution --------------------------------------------------------------------------------------

@dataclass
class SweepReport:
    total: int
    skipped: int
    completed: list[dict[str, Any]]
    failed: list[dict[str, Any]]
    results: Path | None
    wall_s: float

    @property
    def ok(self) -> bool:
        return not self.failed


def _client(scheduler: str | None, workers: int | None):
    """A dask Client: to ``scheduler``, or on a new loopback LocalCluster (closed by caller)."""
    from distributed import Client, LocalCluster

    if scheduler:
        return Client(scheduler, timeout="30s"), None
    for key, value in WORKER_ENV.items():  # inherited by the spawned worker processes too
        os.environ.setdefault(key, value)
    n = workers if workers else max(1, os.cpu_count() or 1)
    cluster = LocalCluster(n_workers=n, threads_per_worker=1, processes=True,
                           host="127.0.0.1", dashboard_address=None, env=dict(WORKER_ENV),
                           silence_logs=50, **LOOPBACK_HTTP)
    return Client(cluster), cluster


def _prepare_out(sweep: Sweep, out: Path, tasks: list[Task]) -> None:
    out.mkdir(parents=True, exist_ok=True)
    info = out / "sweep.json"
    if info.exists():
        try:
            previous = json.loads(info.read_text())
        except ValueError:
            previous = {}
        if previous.get("name") not in (None, sweep.name) or bool(
                previous.get("quick")) != sweep.quick:
            raise SweepError(
                f"{out} holds the sweep '{previous.get('name')}'"
                f"{' (quick)' if previous.get('quick') else ''}, not '{sweep.name}'"
                f"{' (quick)' if sweep.quick else ''}: choose another --out")
    table = [{"point": t.point, "run": t.run, "seed": t.seed, "params": t.params,
              "run_file": os.path.relpath(t.run_file, out),
              "metrics_file": os.path.relpath(t.metrics_file, out)} for t in tasks]
    tmp = info.with_name("sweep.json.partial")
    tmp.write_text(json.dumps({**sweep.to_dict(), "tasks": table}, indent=1) + "\n")
    os.replace(tmp, info)


def run_sweep(sweep: Sweep, out: str | Path, *, scheduler: str | None = None,
              workers: int | None = None, client=None, progress: bool = True,
              log: Callable[[str], None] | None = None,
              point_files: bool = False) -> SweepReport:
    """Run every unfinished task of ``sweep`` on dask and aggregate the results.

    Args:
        out: output folder (created; resumed if it holds this sweep).
        scheduler: address of an existing dask scheduler; default a new LocalCluster.
        workers: workers of the LocalCluster (default: the number of CPUs).
        client: an existing ``distributed.Client`` (overrides ``scheduler``).
        point_files: also write each point's ensemble metrics file (see :func:`aggregate`).
    Tasks run in any order; a failure is reported (``report.failed``, ``failures.json``)
    and the others go on."""
    from distributed import as_completed
    from tqdm import tqdm

    out = Path(out).resolve()  # workers may not share this process's working directory
    log = log or (lambda line: print(line, file=sys.stderr))
    started = wallclock.perf_counter()
    tasks = sweep.tasks(out)
    _prepare_out(sweep, out, tasks)
    for stale in out.glob("runs/*/*.partial"):  # left by a killed task: never looks done
        stale.unlink(missing_ok=True)
    todo = [t for t in tasks if task_status(t) != "done"]
    skipped = len(tasks) - len(todo)
    log(sweep.summary())
    log(f"{len(tasks)} task(s): {skipped} already done, {len(todo)} to run -> {out}")
    completed: list[dict[str, Any]] = []
    failed: list[dict[str, Any]] = []
    owned, own_client = None, client is None
    if todo:
        if client is None:
            client, owned = _client(scheduler, workers)
        try:
            futures = {}
            tag = hashlib.sha256(f"{sweep.entropy} {out}".encode()).hexdigest()[:10]
            for t in todo:  # keys unique per sweep and output folder
                key = f"jelly-{sweep.name}-{tag}-p{t.point}-r{t.run}"
                futures[client.submit(run_task, t, key=key, pure=False, retries=0)] = t
            bar = tqdm(total=len(todo), unit="task", desc=sweep.name, disable=not progress,
                       file=sys.stderr)
            try:
                for future in as_completed(futures):
                    t = futures[future]
                    if future.status == "finished":
                        completed.append(future.result())
                    else:
                        exc = future.exception()
                        tb = "".join(traceback.format_exception(
                            type(exc), exc, future.traceback())) if exc else ""
                        entry = {"point": t.point, "run": t.run, "seed": t.seed,
                                 "params": t.params, "error": f"{type(exc).__name__}: {exc}",
                                 "traceback": tb}
                        failed.append(entry)
                        bar.write(f"FAILED {t.describe()}: {entry['error']}", file=sys.stderr)
                    future.release()
                    bar.update(1)
            finally:
                bar.close()
        except KeyboardInterrupt:
            log(f"interrupted: {len(completed)} task(s) finished now, {skipped} before; run the"
                f" same command again to resume")
            raise
        finally:
            if own_client:
                client.close()
            if owned is not None:
                owned.close()
    failures = out / "failures.json"
    if failed:
        failures.write_text(json.dumps(failed, indent=1, default=str) + "\n")
        log(f"{len(failed)} task(s) failed (details in {failures}):")
        for f in failed:
            shown = ", ".join(f"{k}={_fmt(v)}" for k, v in f["params"].items())
            log(f"  point {f['point']} ({shown}) run {f['run']} seed {f['seed']}: {f['error']}")
    else:
        failures.unlink(missing_ok=True)
    results = None
    try:
        results = aggregate(sweep, out, log, point_files=point_files)
    except SweepError as err:
        log(f"no results: {err}")
    return SweepReport(len(tasks), skipped, completed, failed, results,
                       wallclock.perf_counter() - started)


# -- command line -------------------------------------------------------------------------------------

def cmd_sweep(args: argparse.Namespace) -> int:
    """``jelly-sim sweep``; returns the exit code (0 ok, 1 some task failed, 2 bad input)."""
    try:
        sweep = load_sweep(args.sweep, quick=args.quick, runs=args.runs, duration=args.duration,
                           run_files=args.run_files)
    except SweepError as err:
        print(f"jelly-sim sweep: {err}", file=sys.stderr)
        return 2
    out = Path(args.out)
    if args.dry_run:
        print(sweep.summary())
        for t in sweep.tasks(out):
            print(f"  p{t.point:03d} run {t.run:2d} seed {t.seed:20d}  {t.label}  "
                  f"[{task_status(t)}]")
        return 0
    try:
        if args.aggregate_only:
            aggregate(sweep, out, lambda line: print(line, file=sys.stderr),
                      point_files=args.point_metrics)
            return 0
        report = run_sweep(sweep, out, scheduler=args.scheduler, workers=args.workers,
                           progress=not args.no_progress, point_files=args.point_metrics)
    except SweepError as err:
        print(f"jelly-sim sweep: {err}", file=sys.stderr)
        return 2
    except KeyboardInterrupt:
        return 130
    print(f"{sweep.name}: {len(report.completed)} task(s) run, {report.skipped} skipped, "
          f"{len(report.failed)} failed in {report.wall_s:.1f} s"
          + (f"; results in {report.results}" if report.results else ""))
    return 0 if report.ok else 1


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("sweep", metavar="SWEEP.yaml", help="sweep file (see sweeps/)")
    p.add_argument("--out", required=True, metavar="DIR", help="output folder (resumable)")
    p.add_argument("--scheduler", metavar="ADDRESS", default=None,
                   help="address of an existing dask scheduler (default: a LocalCluster on "
                        "127.0.0.1)")
    p.add_argument("--workers", type=int, default=None, metavar="N",
                   help="LocalCluster workers, one thread each (default: the CPU count)")
    p.add_argument("--quick", action="store_true",
                   help="the sweep file's quick variant (fewer runs, shorter)")
    p.add_argument("--runs", type=int, default=None, metavar="M", help="override runs per point")
    p.add_argument("--duration", type=float, default=None, metavar="S",
                   help="override the simulated time per run [s]")
    p.add_argument("--run-files", choices=("keep", "drop"), default=None,
                   help="keep each run file, or delete it once analysed (default: the sweep "
                        "file's run_files)")
    p.add_argument("--dry-run", action="store_true",
                   help="print the tasks with their seeds and status, run nothing")
    p.add_argument("--aggregate-only", action="store_true",
                   help="rebuild results.nc from the finished tasks, run nothing")
    p.add_argument("--point-metrics", action="store_true",
                   help="also write each point's ensemble DIR/runs/<point>/metrics.nc "
                        "(`jelly-sim plot` reads it)")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")


def register_cli(subparsers) -> argparse.ArgumentParser:
    """Add the ``sweep`` subcommand to an argparse subparsers object (sets ``func``)."""
    p = subparsers.add_parser(
        "sweep", help="run a parameter sweep on dask (resumable) -> DIR/results.nc",
        description="Run every (point, run) of a sweep file as a dask task, write each run "
                    "and metrics file as it finishes, and gather DIR/results.nc.")
    add_arguments(p)
    p.set_defaults(func=cmd_sweep)
    return p


def main(argv: list[str] | None = None) -> int:
    """Stand-alone entry: ``python -m jelly_sim_node.apps.sweep SWEEP.yaml --out DIR``."""
    parser = argparse.ArgumentParser(prog="jelly-sim sweep", description=__doc__.split("\n")[0])
    add_arguments(parser)
    return cmd_sweep(parser.parse_args(argv))


if __name__ == "__main__":
    sys.exit(main())
