"""The sweep file: its schema (pydantic, like :mod:`jelly_sim_node.params`) and its
validation, with the bad key named in every message (:func:`validate_file`). What the file
means, the points, seeds and tasks, is :mod:`.plan`.

Sweep file (YAML; paths relative to the sweep file)::

    name: exp1_eps_phi0            # identifies the sweep; part of every seed
    description: ...               # free text (optional)
    paper: "Fig. 6"                # what it reproduces (optional)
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

Validation messages continue the dotted key they are about: a validator of ``runs`` says
``" = 0: expected a positive integer"``, one of ``grid`` says ``".eps_phi0: repeated values
in [...]"``, and :func:`_format_errors` puts the key in front.
"""

from __future__ import annotations

import copy
import difflib
import json
import math
import re
from collections.abc import Sequence
from pathlib import Path
from typing import Annotated, Any

from pydantic import (
    BaseModel,
    ConfigDict,
    Field,
    PlainValidator,
    ValidationError,
    ValidationInfo,
    field_validator,
    model_validator,
)

from jelly_analysis_node import timeseries as ts
from jelly_sim_node import params
from jelly_sim_node.apps.sweep.tasks import format_value

#: Dimension names of results.nc that an axis may not take.
RESERVED_DIMS = ("run", "time", "cluster_size", "size_k", "x", "y", "agent", "snapshot",
                 "point", "csd_time")
#: Config keys a sweep may not touch: seeds derive from the sweep, duration is `duration`.
FORBIDDEN_KEYS = ("run.seed", "run.duration")
_FORBIDDEN_WHY = "(seeds derive from the sweep and the task; the duration is 'duration')"


class SweepError(ValueError):
    """A sweep file or output folder that cannot be used; the message names the key."""


# -- values ----------------------------------------------------------------------------------------

class _Invalid(ValueError):
    """A value that does not fit its key; the message continues the key (" = 0: expected a
    positive integer", ".eps_phi0: repeated values in [...]")."""


def _number(value: Any, *, positive: bool = False, integer: bool = False) -> Any:
    ok = isinstance(value, (int, float)) and not isinstance(value, bool)
    if integer:
        ok = isinstance(value, int) and not isinstance(value, bool)
    if not ok or (positive and value <= 0) or not math.isfinite(value):
        kind = "a positive " if positive else "a "
        raise _Invalid(f" = {value!r}: expected {kind}{'integer' if integer else 'number'}")
    return value


def _window(value: Any) -> tuple[float, float]:
    if (not isinstance(value, (list, tuple)) or len(value) != 2
            or not all(isinstance(v, (int, float)) and not isinstance(v, bool) for v in value)):
        raise _Invalid(f" = {value!r}: expected [t0, t1] in seconds")
    t0, t1 = float(value[0]), float(value[1])
    if t1 < t0 or t0 < 0:
        raise _Invalid(f" = {value!r}: expected 0 <= t0 <= t1")
    return t0, t1


def _optional_window(value: Any) -> tuple[float, float] | None:
    return None if value is None else _window(value)


def _named_windows(value: Any) -> tuple[tuple[str, tuple[float, float]], ...]:
    if value is None:
        return ()
    if not isinstance(value, dict):
        raise _Invalid(": expected a mapping name -> [t0, t1]")
    for name in value:
        if not re.fullmatch(r"[A-Za-z][A-Za-z0-9_]*", str(name)):
            raise _Invalid(f".{name}: window names must be identifiers")
    windows = []
    for name, window in value.items():
        try:
            windows.append((str(name), _window(window)))
        except _Invalid as err:
            raise _Invalid(f".{name}{err}") from None
    return tuple(windows)


def _non_negative(value: Any) -> float:
    if float(_number(value)) < 0:
        raise _Invalid(f" = {value!r}: expected a number >= 0")
    return float(value)


def _flag(value: Any) -> bool:
    if not isinstance(value, bool):
        raise _Invalid(f" = {value!r}: expected true or false")
    return value


def _text(value: Any) -> str:
    if not isinstance(value, str):
        raise _Invalid(": expected text")
    return value


def _name(value: Any) -> str:
    if not isinstance(value, str) or not re.fullmatch(r"[A-Za-z0-9][A-Za-z0-9_.-]*", value):
        raise _Invalid(f" = {value!r}: expected letters, digits, '_', '-', '.'")
    return value


def _run_files(value: Any) -> str:
    if value not in ("keep", "drop"):
        raise _Invalid(f" = {value!r}: expected 'keep' or 'drop'")
    return value


def _figures(value: Any) -> dict[str, Any]:
    value = value or {}
    if not isinstance(value, dict):
        raise _Invalid(": expected a mapping")
    return value


def _snapshots(value: Any) -> tuple[float, ...]:
    if value is None:
        return ()
    if not isinstance(value, (list, tuple)):
        raise _Invalid(": expected a list of times [s]")
    times = []
    for k, v in enumerate(value):
        try:
            times.append(float(_number(v)))
        except _Invalid as err:
            raise _Invalid(f"[{k}]{err}") from None
    return tuple(times)


def _overrides(mapping: Any) -> dict[str, Any]:
    """{leaf or dotted key: value} -> {dotted key: value}, keys checked."""
    if mapping is None:
        return {}
    if not isinstance(mapping, dict):
        raise _Invalid(f": expected a mapping of config keys to values, got "
                       f"{type(mapping).__name__}")
    out = {}
    for key, value in mapping.items():
        try:
            dotted = params.resolve_key(str(key))
        except params.ConfigError as err:
            raise _Invalid(f".{key}: {err}") from None
        if dotted in FORBIDDEN_KEYS:
            raise _Invalid(f".{key}: {dotted} cannot be set in a sweep {_FORBIDDEN_WHY}")
        if dotted in out:
            raise _Invalid(f": {dotted} is given twice")
        out[dotted] = value
    return out


PositiveInteger = Annotated[int, PlainValidator(
    lambda v: int(_number(v, positive=True, integer=True)))]
PositiveNumber = Annotated[float, PlainValidator(lambda v: float(_number(v, positive=True)))]
Window = Annotated[tuple[float, float], PlainValidator(_window)]
OptionalWindow = Annotated[tuple[float, float] | None, PlainValidator(_optional_window)]
Flag = Annotated[bool, PlainValidator(_flag)]
Text = Annotated[str, PlainValidator(_text)]
Overrides = Annotated[dict[str, Any], PlainValidator(_overrides)]


# -- the schema ------------------------------------------------------------------------------------

class _Block(BaseModel):
    model_config = ConfigDict(extra="forbid", frozen=True)


class Axis(_Block):
    """One swept axis: a config key with values, or named variants with their overrides."""

    name: str  # the dimension name in results.nc: the leaf of a config key, or the label
    key: str | None  # dotted config key, None for a variant axis
    values: tuple[Any, ...]  # numbers / strings (config axis) or variant labels
    overrides: tuple[dict[str, Any], ...]  # per value: {dotted key: value}

    @property
    def is_variant(self) -> bool:
        return self.key is None

    def describe(self) -> str:
        shown = ", ".join(format_value(v) for v in self.values)
        return f"{self.key or self.name}: [{shown}]"


def _config_axis(name: str, key: str, spec: Any) -> Axis:
    if key in FORBIDDEN_KEYS:
        raise _Invalid(f".{name}: {key} cannot be swept {_FORBIDDEN_WHY}")
    if not isinstance(spec, (list, tuple)) or not spec:
        raise _Invalid(f".{name}: expected a non-empty list of values, got {spec!r}")
    if any(isinstance(v, (dict, list)) and key != "tank.obstacles" for v in spec):
        raise _Invalid(f".{name}: values must be scalars, got {spec!r}")
    if len({json.dumps(v, sort_keys=True) for v in spec}) != len(spec):
        raise _Invalid(f".{name}: repeated values in {spec!r}")
    leaf = key.split(".")[1]
    return Axis(name=leaf, key=key, values=tuple(spec), overrides=tuple({key: v} for v in spec))


def _variant_axis(name: str, spec: Any, not_a_key: str) -> Axis:
    if not isinstance(spec, dict) or not spec or not all(
            isinstance(v, dict) or v is None for v in spec.values()):
        raise _Invalid(f".{name}: not a config key ({not_a_key}) and not a mapping of "
                       f"named variants (label -> overrides)")
    if not re.fullmatch(r"[A-Za-z_][A-Za-z0-9_]*", name):
        raise _Invalid(f".{name}: a variant axis name must be an identifier")
    overrides = []
    for label, changes in spec.items():
        try:
            overrides.append(_overrides(changes))
        except _Invalid as err:
            raise _Invalid(f".{name}.{label}{err}") from None
    return Axis(name=name, key=None, values=tuple(str(label) for label in spec),
                overrides=tuple(overrides))


def _axes(grid: Any) -> tuple[Axis, ...]:
    if grid is None:
        return ()
    if not isinstance(grid, dict):
        raise _Invalid(": expected a mapping of axes (config key -> list of values, or "
                       "name -> mapping of named variants)")
    axes: list[Axis] = []
    for name, spec in grid.items():
        name = str(name)
        try:
            key = params.resolve_key(name)
        except params.ConfigError as err:
            axes.append(_variant_axis(name, spec,
                                      str(err).removeprefix("unknown config key ")))
        else:
            axes.append(_config_axis(name, key, spec))
    names = [a.name for a in axes]
    for a in axes:
        if names.count(a.name) > 1:
            raise _Invalid(f": axis '{a.name}' appears twice")
        if a.name in RESERVED_DIMS:
            raise _Invalid(f".{a.name}: '{a.name}' is reserved for a results dimension")
    for i, a in enumerate(axes):  # one key is swept by one axis only
        keys_a = {k for o in a.overrides for k in o}
        for b in axes[i + 1:]:
            shared = keys_a & {k for o in b.overrides for k in o}
            if shared:
                raise _Invalid(f": {', '.join(sorted(shared))} is set by both axis "
                               f"'{a.name}' and axis '{b.name}'")
    return tuple(axes)


class Analysis(_Block):
    """How each run is analysed and the results gathered (the ``analysis:`` block)."""

    cluster_radius: Annotated[float | None, PlainValidator(
        lambda v: None if v is None else float(_number(v, positive=True)))] = None  # R_c [m]
    csd_window: Window = ts.CSD_WINDOW  # [s]
    windows: Annotated[tuple[tuple[str, tuple[float, float]], ...],
                       PlainValidator(_named_windows)] = ()  # further named windows [s]
    density_window: OptionalWindow = None  # [s]; None: the whole run
    extremes_window: OptionalWindow = None  # [s]; None: the whole run
    smoothing_window: Annotated[float, PlainValidator(_non_negative)] = ts.SMOOTHING_WINDOW
    voronoi: Flag = True
    stride: PositiveInteger = 1  # analyse every k-th frame

    def to_dict(self) -> dict[str, Any]:
        return {"cluster_radius": self.cluster_radius, "csd_window": list(self.csd_window),
                "windows": {k: list(v) for k, v in self.windows},
                "density_window": (list(self.density_window) if self.density_window
                                   else None),
                "extremes_window": (list(self.extremes_window) if self.extremes_window
                                    else None),
                "smoothing_window": self.smoothing_window, "voronoi": self.voronoi,
                "stride": self.stride}


class QuickBlock(_Block):
    """The ``quick:`` block: the keys it replaces under ``--quick`` (values checked then)."""

    runs: Any = None
    duration: Any = None
    grid: Any = None
    fixed: Any = Field(None, alias="set")
    analysis: Any = None  # merged into the file's analysis block
    snapshots: Any = None
    snapshot_at_tau: Any = None
    run_files: Any = None
    description: Any = None


class SweepFile(_Block):
    """A sweep file as written (after ``--quick`` and the command-line overrides)."""

    name: Annotated[str, PlainValidator(_name)]
    description: Text = ""
    paper: Text = ""
    base: Path  # the base config, relative to the sweep file
    fixed: Overrides = Field(default_factory=dict, alias="set")
    grid: Annotated[tuple[Axis, ...], PlainValidator(_axes)] = ()
    runs: PositiveInteger
    duration: PositiveNumber  # [s]
    analysis: Analysis = Analysis()
    snapshots: Annotated[tuple[float, ...], PlainValidator(_snapshots)] = ()  # [s]
    snapshot_at_tau: Flag = True
    run_files: Annotated[str, PlainValidator(_run_files)] = "keep"
    figures: Annotated[dict[str, Any], PlainValidator(_figures)] = Field(default_factory=dict)
    quick: QuickBlock | None = None

    @field_validator("base", mode="plain")
    @classmethod
    def _base_exists(cls, value: Any, info: ValidationInfo) -> Path:
        if not isinstance(value, str):
            raise _Invalid(f" = {value!r}: expected a path to a config file")
        path = Path(value)
        source = (info.context or {}).get("source")
        if not path.is_absolute() and source is not None:
            path = (source.parent / path).resolve()
        if not path.exists():
            raise _Invalid(f" = {value!r}: no such config file ({path})")
        return path

    @field_validator("analysis", mode="before")
    @classmethod
    def _analysis_mapping(cls, value: Any) -> Any:
        if value is None:
            return {}
        if not isinstance(value, dict):
            raise _Invalid(": expected a mapping")
        return value

    @field_validator("quick", mode="before")
    @classmethod
    def _quick_mapping(cls, value: Any) -> Any:
        if not isinstance(value, dict):
            raise _Invalid(": expected a mapping of overrides")
        return value

    @model_validator(mode="after")
    def _set_or_swept(self) -> SweepFile:
        for axis in self.grid:
            shared = set(self.fixed) & {k for o in axis.overrides for k in o}
            if shared:
                raise _Invalid(f"set: {', '.join(sorted(shared))} is also swept by grid "
                               f"axis '{axis.name}'; set it in one place")
        return self


def _keys(model: type[BaseModel]) -> tuple[str, ...]:
    return tuple(f.alias or name for name, f in model.model_fields.items())


SWEEP_KEYS = _keys(SweepFile)
QUICK_KEYS = _keys(QuickBlock)
ANALYSIS_KEYS = _keys(Analysis)
#: Keys whose errors name the sweep file too (those about the file as a whole).
_FILE_KEYS = ("name", "base", "quick")


def _suggest(key: str, known: Sequence[str]) -> str:
    near = difflib.get_close_matches(str(key), list(known), n=1)
    return f" (did you mean '{near[0]}'?)" if near else ""


def _format_errors(err: ValidationError, where: str, at: tuple[str, ...] = ()) -> str:
    """pydantic's errors as the sweep's messages, one line each, the key (below ``at``) in
    front."""
    lines = []
    for e in err.errors():
        loc = at + tuple(str(part) for part in e["loc"])
        if e["type"] == "extra_forbidden":
            block, key = loc[:-1], loc[-1]
            if block == ("analysis",):
                lines.append(f"analysis.{key}: unknown analysis key"
                             f"{_suggest(key, ANALYSIS_KEYS)} (known: {', '.join(ANALYSIS_KEYS)})")
            elif block == ("quick",):
                lines.append(f"{where}: quick.{key}: unknown key{_suggest(key, QUICK_KEYS)}"
                             f" (known: {', '.join(QUICK_KEYS)})")
            else:
                lines.append(f"{where}: unknown key '{key}'{_suggest(key, SWEEP_KEYS)} "
                             f"(known: {', '.join(SWEEP_KEYS)})")
        elif e["type"] == "missing":
            lines.append(f"{where}: missing required key '{'.'.join(loc)}'")
        else:
            cause = (e.get("ctx") or {}).get("error")
            text = str(cause) if cause is not None else f": {e['msg']}"
            prefix = f"{where}: " if loc and loc[0] in _FILE_KEYS else ""
            lines.append(f"{prefix}{'.'.join(loc)}{text}")
    return "\n".join(lines)


def _validated(model: type[BaseModel], data: dict[str, Any], where: str,
               context: dict[str, Any] | None = None, at: tuple[str, ...] = ()) -> Any:
    try:
        return model.model_validate(data, context=context)
    except ValidationError as err:
        raise SweepError(_format_errors(err, where, at)) from None


def _merged(analysis: Any, changes: Any) -> Any:
    """The file's analysis block updated by the quick block's; one that is not a mapping is
    left for the validation to name."""
    analysis, changes = analysis or {}, changes or {}
    if not isinstance(analysis, dict):
        return analysis
    if not isinstance(changes, dict):
        return changes
    return {**analysis, **changes}


def file_label(source: Path | None) -> str:
    """How messages name a sweep file: its path, or 'sweep' for a mapping from elsewhere."""
    return str(source) if source else "sweep"


def validate_file(data: Any, *, source: Path | None = None, quick: bool = False,
                  runs: int | None = None, duration: float | None = None,
                  run_files: str | None = None) -> SweepFile:
    """A parsed sweep file, validated, with ``quick`` applying its ``quick:`` block and
    ``runs``, ``duration`` and ``run_files`` (the command line's) replacing the file's.

    Relative ``base`` paths are taken from the folder of ``source``. Raises
    :class:`SweepError` naming every bad key."""
    where = file_label(source)
    if not isinstance(data, dict):
        raise SweepError(f"{where}: expected a mapping of sweep keys, got {type(data).__name__}")
    data = copy.deepcopy(data)
    if quick:
        block = data.get("quick")
        if not isinstance(block, dict):
            raise SweepError(f"{where}: --quick needs a 'quick:' block in the sweep file")
        _validated(QuickBlock, block, where, at=("quick",))  # names an unknown key
        for key, value in block.items():
            data[key] = _merged(data.get(key), value) if key == "analysis" else value
    for key, value in (("runs", runs), ("duration", duration)):
        if value is not None and key in data:  # a key missing from the file stays an error
            data[key] = value
    if run_files is not None:
        data["run_files"] = run_files
    return _validated(SweepFile, data, where, context={"source": source})
