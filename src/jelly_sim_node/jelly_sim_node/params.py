"""Every model parameter, typed, with units and ranges, validated on construction.

One parameter tree (`Config`) is the single source of truth: YAML files, `--set key=value`
on the command line and ROS parameters all map onto it by dotted name
(``signaling.eps_phi0``). The last part of each dotted key is the leaf name fixed by
MODEL.md and appears once in the tree, so a leaf alone (``eps_phi0``) also names a key.

Defaults are the paper's Table 1 on grid 1 (30 m tank, 41 cells, 256 agents).
"""

from __future__ import annotations

import difflib
import json
import math
import re
from pathlib import Path
from typing import Any, Literal

import numpy as np
import yaml
from pydantic import BaseModel, ConfigDict, Field, ValidationError, model_validator

# D_phi dt / dx^2 above this makes the explicit five-point tracer diffusion (tracer.transport)
# amplify its checkerboard mode: the tracer grows without bound and turns NaN within seconds.
MAX_DIFFUSION_NUMBER = 0.25
# Below this fluid fraction of the start box, the redraws of `model.initial_state` (100 per
# agent) leave some agents of a large swarm in solid cells: (1 - 0.25)^100 ~ 3e-13 per agent.
MIN_FREE_START_BOX = 0.25


class ConfigError(ValueError):
    """A config that cannot run: names the key, the value and what is allowed."""


def _p(default: Any, unit: str, doc: str, symbol: str = "", **bounds: Any) -> Any:
    """A parameter field: default, unit, description, paper symbol and bounds (ge/gt/le/lt)."""
    return Field(default, description=doc, json_schema_extra={"unit": unit, "symbol": symbol},
                 **bounds)


class _Section(BaseModel):
    # strict: 2.5 is not an int, "3" is not a float; forbid: unknown keys are errors; no float
    # anywhere in the tree (tuples and segments too) is inf or NaN.
    model_config = ConfigDict(extra="forbid", strict=True, frozen=True, validate_default=True,
                              allow_inf_nan=False)


class Agents(_Section):
    n: int = _p(256, "1", "number of agents", "N", ge=1, le=10_000_000)
    init_box: float = _p(28.0, "m", "edge of the centred square the agents start in", gt=0)


class Tank(_Section):
    size: float = _p(30.0, "m", "edge of the square tank (30 m grid 1, 90 m grid 2)", gt=0,
                     le=10_000)
    cells: int = _p(41, "1", "grid cells per side; the outer ring is solid wall", ge=5, le=2049)
    obstacles: tuple[tuple[float, float, float, float], ...] = _p(
        (), "m", "extra solid rectangles [x0, y0, x1, y1] inside the tank (x0 < x1, y0 < y1); "
        "cells whose centre lies inside are solid")

    @property
    def dx(self) -> float:
        return self.size / self.cells

    def solid(self) -> np.ndarray:
        """(cells, cells) bool, row = y: the outer ring of wall and the obstacles' cells."""
        n = self.cells
        solid = np.zeros((n, n), dtype=bool)
        solid[0, :] = solid[-1, :] = solid[:, 0] = solid[:, -1] = True
        centres = (np.arange(n) + 0.5) * self.dx
        for x0, y0, x1, y1 in self.obstacles:
            inside_x = (centres >= x0) & (centres <= x1)
            inside_y = (centres >= y0) & (centres <= y1)
            solid[np.ix_(inside_y, inside_x)] = True
        return solid

    @model_validator(mode="after")
    def _obstacles_in_the_tank(self) -> Tank:
        centres = (np.arange(self.cells) + 0.5) * self.dx
        for k, (x0, y0, x1, y1) in enumerate(self.obstacles):
            where = f"tank.obstacles[{k}] = [{x0:g}, {y0:g}, {x1:g}, {y1:g}]"
            if not (x0 < x1 and y0 < y1):
                raise ValueError(f"{where}: corners must be [x0, y0, x1, y1] with x0 < x1 and "
                                 "y0 < y1")
            if min(x0, y0) < 0 or max(x1, y1) > self.size:
                raise ValueError(f"{where} m reaches outside the tank [0, {self.size:g}] m")
            covered = (((centres >= x0) & (centres <= x1)).any()
                       and ((centres >= y0) & (centres <= y1)).any())
            if not covered:
                raise ValueError(f"{where} m holds no cell centre (dx = {self.dx:.4g} m): it "
                                 "would change nothing")
        return self


class Run(_Section):
    dt: float = _p(0.01, "s", "agent time step (stochastic Heun)", "dt", gt=0, le=1.0)
    duration: float = _p(300.0, "s", "simulated time", gt=0, le=1e7)
    seed: int = _p(1, "1", "random seed; a config and a seed give bit-identical output", ge=0)


class Bell(_Section):
    omega: float = _p(7.54, "rad/s", "bell pulsation frequency", "Omega", gt=0)


class Swimming(_Section):
    v0: float = _p(0.15, "m/s", "baseline swimming speed", "V_0", ge=0)
    v1: float = _p(0.5, "m/s", "saturated extra speed in a current", "V_1", ge=0)
    v2: float = _p(0.6, "m/s", "current speed of half saturation", "V_2", gt=0)
    jv: float = _p(1.0, "1", "pulse shape: large J_v stops the agent in each cycle", "J_v", ge=0)


class Repulsion(_Section):
    interaction_radius: float = _p(0.15, "m", "repulsion range", "R_i", gt=0)


class Noise(_Section):
    # MODEL.md: a positive damping rate; the paper's table lists the coefficient -5.
    lambda_theta: float = _p(5.0, "1/s", "Ornstein-Uhlenbeck damping rate of the heading noise",
                             "lambda_theta", gt=0)
    d_theta: float = _p(0.1, "rad^2/s^3", "heading-noise diffusion", "D_theta", ge=0)


class CounterCurrent(_Section):
    eps_u0: float = _p(0.16, "rad/s", "counter-current turning strength", "eps_U0", ge=0)
    s_u1: float = _p(400.0, "s/m", "steepness of the current response", "S_U1", gt=0)
    s_u2: float = _p(0.03, "m/s", "current-speed threshold", "S_U2", ge=0)


class Turbulence(_Section):
    eps_c0: float = _p(0.08, "rad/s", "turbulence-avoidance turning strength", "eps_C0", ge=0)
    s_c1: float = _p(400.0, "s/rad", "steepness of the vorticity response", "S_C1", gt=0)
    s_c2: float = _p(0.005, "rad/s", "vorticity threshold", "S_C2", ge=0)


class Signaling(_Section):
    eps_phi0: float = _p(0.16, "rad/s", "tracer turning strength", "eps_phi0", ge=0)
    s_phi1: float = _p(400.0, "1/phi_0", "steepness of the tracer response", "S_phi1", gt=0)
    s_phi2: float = _p(0.17, "phi_0", "tracer window: on for S_phi2 < phi < 1 - S_phi2",
                       "S_phi2", ge=0, le=0.5)


class Walls(_Section):
    # Appendix A turns agents away from walls at pi rad/s; the rate is a key so that a fit
    # to tracked animals can set it.
    turning_rate: float = _p(math.pi, "rad/s", "rate of the turn away from a wall within the "
                             "four nearest cell centres (pi in the paper)", "kappa", ge=0)


class Tracer(_Section):
    c_phi: float = _p(0.0083, "1", "mixing factor: tracer per bell closure (0.00031 grid 2)",
                      "C_phi", ge=0, le=1)
    r_s: float = _p(1.0, "m", "spreading radius of the deposition kernel (2 m grid 2)", "R_s", gt=0)
    deposit_cutoff: float = _p(1.0, "R_s", "a closure deposits on the fluid cells within this "
                               "many R_s (1 in the paper; 4 is a smoother source)", gt=0, le=16)
    d_phi: float = _p(0.01, "m^2/s", "tracer diffusivity", "D_phi", ge=0)
    gamma: float = _p(0.0, "1/s", "tracer decay rate (sink)", "Gamma", ge=0)


class Segment(_Section):
    """A stretch of the outer wall, in metres along it (west/east: y; south/north: x)."""

    wall: Literal["west", "east", "south", "north"]
    start: float = Field(ge=0)
    end: float = Field(gt=0)

    @model_validator(mode="after")
    def _ordered(self) -> Segment:
        if self.end <= self.start:
            raise ValueError(f"segment end {self.end} must exceed start {self.start}")
        return self


class Flow(_Section):
    kind: Literal["none", "uniform", "navier_stokes", "file"] = _p(
        "none", "", "none: quiescent; uniform: a prescribed current; navier_stokes: solve; "
        "file: a spun-up flow written by `jelly-sim flow`")
    uniform_velocity: tuple[float, float] = _p((0.0, 0.0), "m/s", "current for kind=uniform")
    file: str = _p("", "", "flow NetCDF for kind=file")
    rho: float = _p(1000.0, "kg/m^3", "water density", "rho_f", gt=0)
    mu: float = _p(2.0, "N s/m^2", "effective (eddy) viscosity", "mu", gt=0)
    inflow_speed: float = _p(0.1, "m/s", "normal speed at the inlets", ge=0)
    inlets: tuple[Segment, ...] = _p((), "m", "wall segments with prescribed inflow")
    outlets: tuple[Segment, ...] = _p((), "m", "wall segments with zero-gradient outflow")
    lid_speed: float = _p(0.0, "m/s", "tangential speed of the north wall (cavity validation)")
    cfl: float = _p(0.5, "1", "flow time step as a fraction of the stability limit", gt=0, le=1)
    spinup: float = _p(0.0, "s", "flow time solved before agents start", ge=0)


class Output(_Section):
    interval: float = _p(0.5, "s", "sampling interval of the output", gt=0, le=1e7)


class Config(_Section):
    agents: Agents = Agents()
    tank: Tank = Tank()
    run: Run = Run()
    bell: Bell = Bell()
    swimming: Swimming = Swimming()
    repulsion: Repulsion = Repulsion()
    noise: Noise = Noise()
    counter_current: CounterCurrent = CounterCurrent()
    turbulence: Turbulence = Turbulence()
    signaling: Signaling = Signaling()
    walls: Walls = Walls()
    tracer: Tracer = Tracer()
    flow: Flow = Flow()
    output: Output = Output()

    @model_validator(mode="after")
    def _consistent(self) -> Config:
        dx = self.tank.dx
        if self.agents.init_box > self.tank.size - 2 * dx:
            raise ValueError(
                f"agents.init_box = {self.agents.init_box} m does not fit inside the walls "
                f"(at most tank.size - 2 dx = {self.tank.size - 2 * dx:.4g} m)")
        free = _free_fraction_of_start_box(self.tank, self.agents.init_box)
        if free < MIN_FREE_START_BOX:
            raise ValueError(
                f"tank.obstacles leave {100 * free:.3g}% of the start box (agents.init_box = "
                f"{self.agents.init_box:g} m, centred) free, less than "
                f"{100 * MIN_FREE_START_BOX:g}%: the agents cannot be placed; move the "
                "obstacles or change agents.init_box")
        if self.bell.omega * self.run.dt >= math.pi:
            raise ValueError(
                f"bell.omega * run.dt = {self.bell.omega * self.run.dt:.3g} rad per step: at "
                "pi or more the bell cycle is not resolved; lower run.dt or bell.omega")
        max_speed = self.swimming.v0 + self.swimming.v1 + math.hypot(*self.flow.uniform_velocity)
        if max_speed * self.run.dt > dx:
            raise ValueError(
                f"(swimming.v0 + swimming.v1 + |flow.uniform_velocity|) * run.dt = "
                f"{max_speed * self.run.dt:.3g} m per step exceeds the cell edge dx = "
                f"{dx:.4g} m: agents would cross walls; lower the speeds or run.dt")
        if self.repulsion.interaction_radius > 0.5 * self.tank.size:
            raise ValueError(
                f"repulsion.interaction_radius = {self.repulsion.interaction_radius:g} m "
                f"exceeds half the tank (tank.size = {self.tank.size:g} m)")
        diffusion_number = self.tracer.d_phi * self.run.dt / dx**2
        if diffusion_number > MAX_DIFFUSION_NUMBER:
            raise ValueError(
                f"tracer.d_phi * run.dt / dx^2 = {diffusion_number:.3g} exceeds "
                f"{MAX_DIFFUSION_NUMBER}, the stability limit of the explicit tracer diffusion "
                f"(dx = tank.size / tank.cells = {dx:.4g} m): lower tracer.d_phi or run.dt, "
                "or use fewer tank.cells")
        if self.output.interval < self.run.dt:
            raise ValueError(f"output.interval = {self.output.interval} s is shorter than "
                             f"run.dt = {self.run.dt} s")
        if self.flow.kind == "file" and not self.flow.file:
            raise ValueError("flow.kind = 'file' needs flow.file")
        if self.flow.kind == "navier_stokes" and not (self.flow.inlets or self.flow.lid_speed):
            raise ValueError("flow.kind = 'navier_stokes' needs flow.inlets or flow.lid_speed")
        if self.flow.inlets and not self.flow.outlets:
            raise ValueError("flow.inlets need flow.outlets for the water to leave")
        for seg in (*self.flow.inlets, *self.flow.outlets):
            if seg.end > self.tank.size:
                raise ValueError(f"flow segment on {seg.wall} ends at {seg.end} m, "
                                 f"beyond tank.size = {self.tank.size} m")
        return self

    # -- dotted access -------------------------------------------------------------------
    def get(self, key: str) -> Any:
        section, leaf = resolve_key(key).split(".")
        return getattr(getattr(self, section), leaf)

    def flat(self) -> dict[str, Any]:
        """All parameters as ``{"section.leaf": value}`` (JSON-able values)."""
        data = self.model_dump(mode="json")
        return {f"{s}.{k}": v for s, sec in data.items() for k, v in sec.items()}

    def to_json(self) -> str:
        return json.dumps(self.model_dump(mode="json"), sort_keys=True)

    def updated(self, updates: dict[str, Any]) -> Config:
        """A new validated config with ``{"dotted.key" or "leaf": value}`` applied."""
        data = self.model_dump(mode="json")
        for key, value in updates.items():
            section, leaf = resolve_key(key).split(".")
            data[section][leaf] = value
        return from_dict(data)


def _free_fraction_of_start_box(tank: Tank, box: float) -> float:
    """The fraction of the centred start square of edge ``box`` that lies in fluid cells: the
    chance that a uniform draw (`model.initial_state`) lands in the fluid."""
    lo, hi = 0.5 * (tank.size - box), 0.5 * (tank.size + box)
    edges = np.arange(tank.cells + 1) * tank.dx
    overlap = np.clip(np.minimum(edges[1:], hi) - np.maximum(edges[:-1], lo), 0.0, None)
    area = np.outer(overlap, overlap)  # (y, x), as the solid mask
    return float(area[~tank.solid()].sum() / area.sum())


def parameter_table() -> dict[str, dict[str, Any]]:
    """Metadata of every leaf: ``{"section.leaf": {unit, symbol, doc, default, bounds}}``."""
    table: dict[str, dict[str, Any]] = {}
    for section, sec_field in Config.model_fields.items():
        for leaf, f in sec_field.annotation.model_fields.items():
            extra = f.json_schema_extra or {}
            bounds = {}
            for m in f.metadata:
                for b in ("ge", "gt", "le", "lt"):
                    if getattr(m, b, None) is not None:
                        bounds[b] = getattr(m, b)
            table[f"{section}.{leaf}"] = {
                "unit": extra.get("unit", ""), "symbol": extra.get("symbol", ""),
                "doc": f.description or "", "default": f.default, "bounds": bounds,
                "type": f.annotation,
            }
    return table


def _leaf_index() -> dict[str, str]:
    return {k.split(".")[1]: k for k in parameter_table()}


def resolve_key(key: str) -> str:
    """``eps_phi0`` or ``signaling.eps_phi0`` -> ``signaling.eps_phi0``; unknown keys raise."""
    table = parameter_table()
    if key in table:
        return key
    leaves = _leaf_index()
    if "." not in key and key in leaves:
        return leaves[key]
    near = difflib.get_close_matches(key, [*table, *leaves], n=3)
    hint = f"; did you mean {', '.join(near)}?" if near else ""
    raise ConfigError(f"unknown config key '{key}'{hint}")


def range_text(key: str) -> str:
    """``0 <= s_phi2 <= 0.5`` for a dotted key: its bounds around its leaf name."""
    b = parameter_table()[key]["bounds"]
    lo = f"{b['ge']} <=" if "ge" in b else (f"{b['gt']} <" if "gt" in b else "")
    hi = f"<= {b['le']}" if "le" in b else (f"< {b['lt']}" if "lt" in b else "")
    return " ".join(x for x in (lo, key.split(".")[1], hi) if x)


def describe_bounds(key: str) -> str:
    """`` (allowed: 0 <= s_phi2 <= 0.5 [phi_0], type float)`` for a dotted key ('' if unknown)."""
    meta = parameter_table().get(key)
    if not meta:
        return ""
    unit = f" [{meta['unit']}]" if meta["unit"] else ""
    return (f" (allowed: {range_text(key)}{unit}, "
            f"type {getattr(meta['type'], '__name__', meta['type'])})")


def to_yaml(cfg: Config) -> str:
    """The config as a YAML file that `load_config` reads back to the same config: every key
    with its value, and a comment with its unit, range and meaning."""
    table = parameter_table()
    lines = ["# jelly-twin config: every key, with [unit], allowed range and meaning."]
    for section, values in cfg.model_dump(mode="json").items():
        lines.append(f"{section}:")
        for leaf, value in values.items():
            meta = table[f"{section}.{leaf}"]
            unit = f"[{meta['unit']}] " if meta["unit"] and meta["unit"] != "1" else ""
            bounds = range_text(f"{section}.{leaf}")
            bounds = f"{bounds}; " if bounds != leaf else ""
            lines.append(f"  {leaf}: {json.dumps(value)}  # {unit}{bounds}{meta['doc']}")
    return "\n".join(lines) + "\n"


def _format_error(err: ValidationError) -> str:
    lines = []
    for e in err.errors():
        loc = ".".join(str(p) for p in e["loc"])
        if e["type"] == "extra_forbidden":
            section = str(e["loc"][0]) if len(e["loc"]) > 1 else ""
            known = (sorted(Config.model_fields[section].annotation.model_fields)
                     if section in Config.model_fields else sorted(Config.model_fields))
            near = difflib.get_close_matches(str(e["loc"][-1]), known, n=1)
            hint = f"; did you mean '{near[0]}'?" if near else ""
            lines.append(f"unknown config key '{loc}'{hint} (known here: {', '.join(known)})")
        elif not e["loc"]:
            lines.append(e["msg"].removeprefix("Value error, "))
        else:
            key = ".".join(str(p) for p in e["loc"][:2])
            lines.append(f"{loc} = {e.get('input')!r}: {e['msg']}{describe_bounds(key)}")
    return "invalid config:\n  " + "\n  ".join(lines)


def from_dict(data: dict[str, Any]) -> Config:
    """Validate a nested dict (a parsed YAML file). ROS parameter-file form is unwrapped."""
    data = _unwrap_ros(data or {})
    try:
        return Config.model_validate(_lists_to_tuples(data))
    except ValidationError as err:
        raise ConfigError(_format_error(err)) from None


class _Loader(yaml.SafeLoader):
    """YAML 1.1 as PyYAML reads it, but ``1e-4``, ``2e3`` and ``1.5e3`` (no dot or no
    exponent sign, YAML 1.2 and JSON floats) are numbers, not strings."""


_Loader.add_implicit_resolver(
    "tag:yaml.org,2002:float",
    re.compile(r"^[-+]?(?:[0-9][0-9_]*(?:\.[0-9_]*)?|\.[0-9_]+)[eE][-+]?[0-9]+$"),
    list("-+0123456789."))


def parse_yaml(text: str) -> Any:
    """YAML text -> Python values (`_Loader`); yaml.YAMLError if it is not YAML."""
    return yaml.load(text, Loader=_Loader)


def read_yaml(path: str | Path) -> Any:
    """The parsed YAML file ``path``; ConfigError (one line, naming the file) if it cannot be
    read or is not YAML."""
    try:
        return parse_yaml(Path(path).read_text(encoding="utf-8"))
    except FileNotFoundError:
        raise ConfigError(f"{path}: no such file") from None
    except IsADirectoryError:
        raise ConfigError(f"{path}: is a directory, not a YAML file") from None
    except OSError as exc:
        raise ConfigError(f"{path}: cannot read: {exc.strerror or exc}") from None
    except UnicodeDecodeError:
        raise ConfigError(f"{path}: not a YAML file (not UTF-8 text)") from None
    except yaml.YAMLError as exc:
        raise ConfigError(f"{path}: not valid YAML: {' '.join(str(exc).split())}") from None


def load_config(path: str | Path | None = None,
                overrides: dict[str, Any] | None = None) -> Config:
    """Load a YAML config (or the defaults when ``path`` is None) and apply ``overrides``;
    a flow file (``flow.kind: file``) must exist."""
    data: Any = {}
    if path is not None:
        data = read_yaml(path) or {}
        if not isinstance(data, dict):
            raise ConfigError(f"{path}: expected a mapping of sections, got {type(data).__name__}")
    cfg = from_dict(data)
    cfg = cfg.updated(overrides) if overrides else cfg
    if cfg.flow.kind == "file" and not Path(cfg.flow.file).is_file():
        raise ConfigError(f"flow.file = {cfg.flow.file!r}: no such file (write one with "
                          "`jelly-sim flow`)")
    return cfg


def parse_set(items: list[str]) -> dict[str, Any]:
    """``["signaling.eps_phi0=0.32", "n=512"]`` -> typed values (YAML scalars)."""
    out: dict[str, Any] = {}
    for item in items:
        if "=" not in item:
            raise ConfigError(f"--set '{item}': expected key=value")
        key, raw = item.split("=", 1)
        try:
            out[resolve_key(key.strip())] = parse_yaml(raw)
        except yaml.YAMLError as exc:
            raise ConfigError(f"--set '{item}': not a YAML value: "
                              f"{' '.join(str(exc).split())}") from None
    return out


def _unwrap_ros(data: dict[str, Any]) -> dict[str, Any]:
    # ROS parameter files: {node_name: {ros__parameters: {...}}}, with dotted or nested keys.
    if len(data) == 1:
        (inner,) = data.values()
        if isinstance(inner, dict) and "ros__parameters" in inner:
            params = inner["ros__parameters"]
            nested: dict[str, Any] = {}
            for key, value in params.items():
                if "." in key:
                    section, leaf = key.split(".", 1)
                    nested.setdefault(section, {})[leaf] = value
                else:
                    nested[key] = value
            return nested
    return data


def _lists_to_tuples(obj: Any) -> Any:
    if isinstance(obj, dict):
        return {k: _lists_to_tuples(v) for k, v in obj.items()}
    if isinstance(obj, list):
        return tuple(_lists_to_tuples(v) for v in obj)
    return obj
