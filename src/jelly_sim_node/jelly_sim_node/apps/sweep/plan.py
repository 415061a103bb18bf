"""The resolved sweep: the base config with ``set`` and ``duration`` applied, the grid's
points, the seed of every task and the tasks themselves, from a validated sweep file.

Seeds: ``SeedSequence(entropy=sha256(name, quick flag, base config after ``set``),
spawn_key=(point index, run index))``, 63 bits (:func:`.tasks.task_seed`); they depend on the
sweep and the task alone, never on scheduling. Raising ``runs`` keeps the seeds (and results)
of the runs already done.
"""

from __future__ import annotations

import hashlib
import json
import math
import re
from dataclasses import dataclass
from functools import cached_property
from pathlib import Path
from typing import Any

import numpy as np
from pydantic import BaseModel, ConfigDict, Field

from jelly_sim_node import params
from jelly_sim_node.apps.sweep.spec import Analysis, Axis, SweepError, file_label, validate_file
from jelly_sim_node.apps.sweep.tasks import Task, format_value, task_seed


@dataclass(frozen=True)
class Point:
    """One point of the grid: a value (or label) per axis and the overrides they make."""

    index: int
    coords: tuple  # one value (or label) per axis
    overrides: dict[str, Any]  # {dotted key: value}, every axis applied
    label: str  # "eps_phi0=0.04, behaviour=all"

    @property
    def dirname(self) -> str:
        safe = re.sub(r"[^A-Za-z0-9.+-]+", "_", self.label.replace(", ", "__").replace("=", "-"))
        return f"p{self.index:03d}_{safe}"[:120]


class Sweep(BaseModel):
    """A validated sweep: the base config with ``set`` and ``duration`` applied, the axes and
    everything the tasks need; built by :func:`parse_sweep`."""

    model_config = ConfigDict(frozen=True)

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
    figures: dict[str, Any] = Field(default_factory=dict)
    notes: tuple[str, ...] = ()

    @property
    def shape(self) -> tuple[int, ...]:
        return tuple(len(a.values) for a in self.axes)

    @cached_property
    def entropy(self) -> int:
        """The sweep's identity for seeding: its name, the quick flag and the base config."""
        text = json.dumps({"name": self.name, "quick": self.quick,
                           "base": json.loads(self.base.to_json())}, sort_keys=True)
        return int.from_bytes(hashlib.sha256(text.encode()).digest()[:16], "little")

    def seed(self, point: int, run: int) -> int:
        """Seed of task (point, run): a pure function of the sweep and the task."""
        return task_seed(self.entropy, point, run)

    def points(self) -> list[Point]:
        points = []
        for index, combo in enumerate(np.ndindex(*self.shape) if self.axes else [()]):
            overrides: dict[str, Any] = {}
            coords, parts = [], []
            for axis, k in zip(self.axes, combo):
                coords.append(axis.values[k])
                overrides.update(axis.overrides[k])
                parts.append(f"{axis.name}={format_value(axis.values[k])}")
            points.append(Point(index, tuple(coords), overrides, ", ".join(parts) or "base"))
        return points

    def point_config(self, point: Point) -> params.Config:
        return self.base.updated(point.overrides) if point.overrides else self.base

    def tasks(self, out: str | Path) -> list[Task]:
        """Every (point, run), with its files under ``out/runs/<point>/``."""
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


def parse_sweep(data: dict[str, Any], *, source: str | Path | None = None, quick: bool = False,
                runs: int | None = None, duration: float | None = None,
                run_files: str | None = None) -> Sweep:
    """Validate a sweep mapping (a parsed sweep file) into a :class:`Sweep`.

    ``quick`` applies the file's ``quick:`` block; ``runs`` and ``duration`` override the
    result (command-line ``--runs``/``--duration``), ``run_files`` the keep/drop choice
    (see :func:`.spec.validate_file`). Every point's config is built and validated here, so
    a sweep that loads runs. Raises :class:`SweepError`."""
    source = Path(source) if source else None
    where = file_label(source)
    sweep_file = validate_file(data, source=source, quick=quick, runs=runs,
                               duration=duration, run_files=run_files)
    notes: list[str] = []
    dur = sweep_file.duration
    snapshots = sweep_file.snapshots
    late = [t for t in snapshots if t > dur]
    if late:
        notes.append(f"snapshots after the end of the run ({dur:g} s) dropped: "
                     f"{', '.join(format_value(t) for t in late)} s")
        snapshots = tuple(t for t in snapshots if t <= dur)
    analysis = sweep_file.analysis
    for wname, (t0, _) in (("csd_window", analysis.csd_window), *analysis.windows):
        if t0 > dur:
            notes.append(f"analysis window {wname} starts after the end of the run ({dur:g} s):"
                         f" its statistics will be undefined (NaN)")
    try:
        base = params.load_config(sweep_file.base)
    except params.ConfigError as err:
        raise SweepError(f"base {sweep_file.base}: {err}") from None
    try:
        base = base.updated({**sweep_file.fixed, "run.duration": dur})
    except params.ConfigError as err:
        raise SweepError(f"set: {err}") from None
    sweep = Sweep(name=sweep_file.name, source=source, base_path=sweep_file.base, base=base,
                  fixed=sweep_file.fixed, axes=sweep_file.grid, runs=sweep_file.runs,
                  duration=dur, analysis=analysis, snapshots=snapshots,
                  snapshot_at_tau=sweep_file.snapshot_at_tau, run_files=sweep_file.run_files,
                  quick=quick, description=sweep_file.description.strip(),
                  paper=sweep_file.paper, figures=sweep_file.figures, notes=tuple(notes))
    for point in sweep.points():  # every point must validate before anything runs
        try:
            sweep.point_config(point)
        except params.ConfigError as err:
            keys = ", ".join(f"grid.{a.name} = {format_value(v)}"
                             for a, v in zip(sweep.axes, point.coords))
            raise SweepError(f"{where}: point {point.index} ({keys}): {err}") from None
    return sweep


def load_sweep(path: str | Path, *, quick: bool = False, runs: int | None = None,
               duration: float | None = None, run_files: str | None = None) -> Sweep:
    """Read and validate a sweep file; see :func:`parse_sweep`."""
    path = Path(path)
    if not path.exists():
        raise SweepError(f"{path}: no such sweep file")
    try:
        data = params.read_yaml(path)
    except params.ConfigError as err:
        raise SweepError(str(err)) from None
    return parse_sweep(data, source=path.resolve(), quick=quick, runs=runs, duration=duration,
                       run_files=run_files)
