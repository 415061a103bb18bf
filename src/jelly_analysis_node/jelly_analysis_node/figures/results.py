"""Sweep results for the figures: opening a ``results.nc``, reading its axes and the sweep
file's ``figures:`` hints, selecting points, and the texts that name them.

Selections that fall back (a value the sweep lacks) say so in a ``notes`` list the caller
passes; :class:`Drawing` carries one per panel.
"""

from __future__ import annotations

import json
from collections.abc import Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from jelly_analysis_node.figures.canvas import save_figure


class FigureError(ValueError):
    """Results that cannot be drawn (not a results file, an unknown panel ...)."""


def open_results(path: str | Path):
    """Load a results.nc (or the one inside a sweep folder) into memory."""
    import xarray as xr

    path = Path(path)
    if path.is_dir():
        path = path / "results.nc"
    if not path.exists():
        raise FigureError(f"{path}: no such results file (run `jelly-sim sweep` first)")
    try:
        with xr.open_dataset(path, decode_times=False) as ds:
            ds = ds.load()
    except (OSError, ValueError) as err:
        raise FigureError(f"{path}: not a readable results file ({err})") from err
    if "axes" not in ds.attrs or "done" not in ds:
        raise FigureError(f"{path}: not a sweep results file (no 'axes' attribute)")
    ds.attrs["_path"] = str(path)
    return ds


def axes_of(ds) -> list[str]:
    """The sweep's axes, in the order of the sweep file."""
    return list(json.loads(ds.attrs["axes"]))


def hints(ds) -> dict[str, Any]:
    """The sweep file's ``figures:`` block (empty if it has none)."""
    return dict(json.loads(ds.attrs.get("sweep_json", "{}")).get("figures") or {})


def numeric_axes(ds) -> list[str]:
    return [a for a in axes_of(ds) if ds[a].dtype.kind in "iuf"]


def _match(ds, axis: str, value: Any, strict: bool, notes: list[str] | None) -> int:
    """Index of ``value`` on ``axis``. A value the sweep lacks (e.g. in a quick variant)
    falls back to the nearest number or the first label, said in ``notes`` (or raises if
    ``strict``)."""
    notes = notes if notes is not None else []
    coords = ds[axis].values
    if coords.dtype.kind in "iuf":
        k = int(np.argmin(np.abs(coords.astype(float) - float(value))))
        if not np.isclose(float(coords[k]), float(value), rtol=1e-6, atol=1e-12):
            if strict:
                raise FigureError(f"figures: {axis} = {value} is not in the sweep "
                                  f"({', '.join(f'{v:g}' for v in coords)})")
            notes.append(f"{axis} = {value} not in the sweep, nearest {coords[k]:g} drawn")
        return k
    labels = [str(v) for v in coords]
    if str(value) not in labels:
        if strict:
            raise FigureError(f"figures: {axis} = {value} is not in the sweep "
                              f"({', '.join(labels)})")
        notes.append(f"{axis} = {value} not in the sweep, {labels[0]} drawn")
        return 0
    return labels.index(str(value))


def select(ds, selection: dict[str, Any] | None, strict: bool = False,
           notes: list[str] | None = None):
    """Fix some axes at given values: the nearest for numbers, the first label for an
    unknown label, each fall-back appended to ``notes`` (``strict``: raise instead)."""
    if not selection:
        return ds
    out = ds
    for axis, value in selection.items():
        if axis not in axes_of(ds):
            raise FigureError(f"figures: '{axis}' is not an axis of the sweep "
                              f"({', '.join(axes_of(ds)) or 'none'})")
        out = out.isel({axis: _match(ds, axis, value, strict, notes)})
    return out


def point_iter(ds, free: Sequence[str]):
    """Yield ({axis: value}, point dataset) over every combination of the ``free`` axes."""
    free = [a for a in free if a in ds.dims]
    if not free:
        yield {}, ds
        return
    shape = [ds.sizes[a] for a in free]
    for combo in np.ndindex(*shape):
        sub = ds.isel(dict(zip(free, combo)))
        yield {a: sub[a].item() for a in free}, sub


def point_config(sub) -> dict[str, Any]:
    """The parameter tree of one point (the JSON ``config`` variable)."""
    value = sub["config"].values
    return json.loads(value.item() if hasattr(value, "item") else str(value))


def fmt_value(axis: str, value: Any) -> str:
    return f"{axis} = {value:g}" if isinstance(value, (int, float)) else f"{axis} = {value}"


def label_of(coords: dict[str, Any]) -> str:
    return ", ".join(fmt_value(a, v) for a, v in coords.items())


SYMBOLS = {"eps_phi0": "eps_phi0 [rad/s]", "s_phi2": "S_phi2", "d_phi": "D_phi [m^2/s]",
           "gamma": "Gamma [1/s]", "eps_u0": "eps_U0 [rad/s]", "eps_c0": "eps_C0 [rad/s]"}


def axis_label(axis: str) -> str:
    """The paper's symbol (with units) of a sweep axis, else its name."""
    return SYMBOLS.get(axis, axis)


def sweep_title(ds) -> str:
    """The sweep's name, the runs per point (and how many are done) and the run length."""
    quick = " (quick run)" if int(ds.attrs.get("quick", 0)) else ""
    done = np.asarray(ds["done"].values)
    per_point = int(ds.sizes.get("run", 1))
    runs = f"M = {per_point} run(s) per point" + (
        "" if done.all() else f" ({int(done.sum())} of {done.size} runs done)")
    paper = f" - paper {ds.attrs['paper']}" if ds.attrs.get("paper") else ""
    return f"{ds.attrs.get('sweep', 'sweep')}{quick}{paper}: {runs}, " \
           f"{float(ds.attrs.get('duration', np.nan)):g} s per run"


def windows(ds) -> dict[str, tuple[float, float]]:
    """The sweep's averaging windows [s]: the CSD window ('clustering') and the named ones."""
    sweep = json.loads(ds.attrs.get("sweep_json", "{}"))
    window = np.atleast_1d(ds.attrs.get("csd_window", [np.nan, np.nan]))
    named = (sweep.get("analysis") or {}).get("windows") or {}
    return {"clustering": (float(window[0]), float(window[-1])),
            **{k: (float(v[0]), float(v[1])) for k, v in named.items()}}


def window_text(ds, which: str) -> str:
    w = windows(ds).get(which)
    return f"{w[0]:g}-{w[1]:g} s" if w else which


def figure3_selection(h: dict[str, Any], panel: str) -> dict[str, Any] | None:
    """Fig. 4 shows one point: ``figures.<panel>.select``, else the csd panel's."""
    return (h.get(panel) or {}).get("select", (h.get("csd") or {}).get("select"))


def figure3_point(ds, h: dict[str, Any], panel: str, notes: list[str] | None = None):
    """The point of :func:`figure3_selection` (the first remaining one if that leaves
    several): (point dataset, label)."""
    chosen = figure3_selection(h, panel)
    sub = select(ds, chosen, notes=notes)
    coords, sub = next(point_iter(sub, [a for a in axes_of(sub) if a in sub.dims]))
    return sub, label_of({**(chosen or {}), **coords})


def snapshot_of(ds, selection, time, panel: str, notes: list[str] | None = None):
    """The first point of ``selection``, its first finished run and the kept snapshot
    nearest ``time`` [s] (None: the last): (coords, point dataset, run, snapshot index)."""
    sub = select(ds, selection, notes=notes)
    coords, sub = next(point_iter(sub, [a for a in axes_of(sub) if a in sub.dims]))
    done = np.flatnonzero(np.asarray(sub["done"].values).ravel())
    if done.size == 0:
        raise FigureError(f"{panel}: no finished run at {label_of(coords) or 'the point'}")
    run = int(done[0])
    times = sub["snapshot_time"].values[run]
    wanted = float(times[-1] if time is None else time)
    k = int(np.nanargmin(np.abs(times - wanted)))
    if abs(times[k] - wanted) > 1.0 and notes is not None:
        notes.append(f"no snapshot at {wanted:g} s kept, the nearest ({times[k]:g} s) drawn")
    return coords, sub, run, k


@dataclass
class Drawing:
    """One panel being drawn: the results, the sweep file's hints, where the PNG goes
    (``out / <stem>_<panel>.png``), its resolution, and the fall-backs taken (``notes``)."""

    ds: Any
    hints: dict[str, Any]
    out: Path
    stem: str
    dpi: float
    notes: list[str] = field(default_factory=list)

    def select(self, selection: dict[str, Any] | None):
        return select(self.ds, selection, notes=self.notes)

    def save(self, fig, panel: str) -> list[Path]:
        return [save_figure(fig, self.out / f"{self.stem}_{panel}.png", self.dpi)]
