"""`jelly-sim-node`: the simulation as a ROS 2 node, the physics half of the twin.

The node is an adapter: ROS parameters -> `params.Config` -> `Simulation`; simulation state ->
standard messages (``jelly_msgs_py.conversions``). A steady-clock timer steps the simulation in
chunks so that simulated time follows wall time times ``real_time_factor``, and publishes on
sim-time boundaries.

Run::

    jelly-sim-node                                   # grid-1 quiescent defaults, real time
    jelly-sim-node --ros-args --params-file config/jelly_sim_node.yaml -p real_time_factor:=0.0
    jelly-sim-node --ros-args -p config_file:=config/grid2_sink.yaml -p tracer.gamma:=0.0019

Parameters
    Every model parameter of ``params.Config`` under its dotted name (``signaling.eps_phi0``,
    ``agents.n``, ...), with its unit, doc and range in the descriptor. Defaults: the embedded
    grid-1 values, or those of ``config_file`` (a ``jelly-sim`` YAML, read first); a
    ``--params-file`` in ROS form (``jelly_sim_node: ros__parameters: {agents: {n: 256}}``)
    overrides both. An integer given for a float parameter is accepted. Keys that ROS
    parameter files cannot hold as lists (``tank.obstacles``, ``flow.inlets``,
    ``flow.outlets``) are strings of YAML, e.g. ``"[{wall: west, start: 40, end: 50}]"``.

    Every update is validated as a whole config (``Config.updated``); an invalid one is
    rejected with the config error as the reason. Model coefficients (sections ``bell``,
    ``swimming``, ``repulsion``, ``noise``, ``counter_current``, ``turbulence``,
    ``signaling``, ``tracer``) apply live, at the next step. Structural keys (``agents.*``,
    ``tank.*``, ``run.*``, ``flow.*``, ``output.*``) are accepted and take effect at the next
    ``~/reset`` (listed as ``pending_reset`` on /diagnostics until then).

    Node parameters: ``real_time_factor`` (1.0; 0 = as fast as possible), ``publish_rate``
    (agents and poses, Hz of sim time, 10), ``grid_rate`` (tracer and flow, Hz of sim time,
    2), ``publish_poses`` (true), ``stop_time`` (pause when /clock reaches it [s]; 0 = never),
    ``start_paused`` (false), ``clock_rate`` (loop and /clock rate, Hz of wall time, 100,
    read-only), ``config_file`` (read-only).

Topics (``jelly_msgs_py.topics``; every stamp is sim time)
    /clock, /jelly/sim/agents (PointCloud2: x, y, theta in (-pi, pi], bell_phase in
    [0, 2 pi), id), /jelly/sim/poses, /jelly/sim/tracer (Image 32FC1), /jelly/sim/flow (Image
    32FC2), /jelly/tank (OccupancyGrid, latched; again after each reset), /diagnostics.
    Subscribes to /jelly/observed/agents (for ``~/reset_from_observed``).

    /clock never goes back: a reset starts a new episode (the simulation's own time restarts
    at 0) and the published time continues from where it was.

Services
    ``~/reset`` (std_srvs/Trigger): a new episode with a fresh random state from ``run.seed``
    (pending structural changes applied). ``~/pause`` (std_srvs/SetBool): true pauses, false
    resumes. ``~/reset_from_observed`` (std_srvs/Trigger): a new episode whose agents start at
    the positions (and headings, where known) of the latest observed frame; lost tracks are
    skipped, agents in walls or outside the tank are moved to the nearest fluid cell centre,
    unknown headings and bell phases are drawn at random; ``agents.n`` becomes the number of
    agents used.
"""

from __future__ import annotations

import json
import math
import sys
import time
import typing
from typing import Any

import numpy as np
import yaml
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import PoseArray
from nav_msgs.msg import OccupancyGrid
from rcl_interfaces.msg import (
    FloatingPointRange,
    IntegerRange,
    ParameterDescriptor,
    ParameterType,
    SetParametersResult,
)
from rclpy.clock import Clock, ClockType
from rclpy.exceptions import (
    InvalidParameterTypeException,
    InvalidParameterValueException,
    ParameterException,
)
from rclpy.node import Node
from rclpy.parameter import Parameter
from rosgraph_msgs.msg import Clock as ClockMsg
from sensor_msgs.msg import Image, PointCloud2
from std_srvs.srv import SetBool, Trigger

from jelly_msgs_py import conversions as cv
from jelly_msgs_py import qos, topics
from jelly_msgs_py.parameters import descriptor
from jelly_msgs_py.spin import spin_until_shutdown
from jelly_sim_node import params
from jelly_sim_node.physics import model
from jelly_sim_node.simulation import Simulation, SimulationError

NODE_NAME = "jelly_sim_node"
#: Sections whose keys apply to the running simulation; all others need ``~/reset``.
LIVE_SECTIONS = ("bell", "swimming", "repulsion", "noise", "counter_current", "turbulence",
                 "signaling", "tracer")
TICK_BUDGET = 0.05  # [s] of wall time per timer tick, so services stay responsive
MAX_LAG = 0.5  # [s] of wall time behind schedule before the schedule is re-anchored
_FLOAT_MAX = sys.float_info.max
_INT_MAX = 2**63 - 1


class StartupError(RuntimeError):
    """The node cannot start (invalid configuration); the message says why."""


def is_live(key: str) -> bool:
    """True if a change of ``key`` applies to the running simulation."""
    return key.split(".")[0] in LIVE_SECTIONS


# -- model parameters <-> ROS parameters -----------------------------------------------------

def _kind(annotation: Any) -> str:
    """'int', 'float', 'str', 'choice', 'pair' (2 floats) or 'yaml' for a config field."""
    if annotation is int:
        return "int"
    if annotation is float:
        return "float"
    if annotation is str:
        return "str"
    origin = typing.get_origin(annotation)
    if origin is typing.Literal:
        return "choice"
    if origin is tuple and typing.get_args(annotation) == (float, float):
        return "pair"
    return "yaml"


_ROS_TYPES = {"int": ParameterType.PARAMETER_INTEGER, "float": ParameterType.PARAMETER_DOUBLE,
              "str": ParameterType.PARAMETER_STRING, "choice": ParameterType.PARAMETER_STRING,
              "pair": ParameterType.PARAMETER_DOUBLE_ARRAY,
              "yaml": ParameterType.PARAMETER_STRING}


def to_ros_value(kind: str, value: Any) -> Any:
    """A config value (``Config.flat()`` form) as a ROS parameter value."""
    if kind == "int":
        return int(value)
    if kind == "float":
        return float(value)
    if kind == "pair":
        return [float(v) for v in value]
    if kind == "yaml":
        return json.dumps(value)
    return str(value)


def from_ros_value(kind: str, key: str, value: Any) -> Any:
    """A ROS parameter value as a config value; ValueError if a YAML string does not parse."""
    if kind == "pair":
        return [float(v) for v in value]
    if kind == "yaml":
        try:
            return yaml.safe_load(value) if value.strip() else []
        except yaml.YAMLError as exc:
            raise ValueError(f"{key} = {value!r}: not valid YAML ({exc})") from None
    return value


def model_descriptor(key: str, meta: dict[str, Any]) -> ParameterDescriptor:
    """Descriptor of one model parameter: doc, unit, symbol, when it applies, range."""
    kind = _kind(meta["type"])
    unit = f" [{meta['unit']}]" if meta["unit"] and meta["unit"] != "1" else ""
    symbol = f" ({meta['symbol']})" if meta["symbol"] else ""
    when = "applies live" if is_live(key) else "takes effect at ~/reset"
    d = ParameterDescriptor(name=key, type=_ROS_TYPES[kind],
                            description=f"{meta['doc']}{unit}{symbol}; {when}")
    b = meta["bounds"]
    constraints = []
    for name, op in (("ge", ">="), ("gt", ">"), ("le", "<="), ("lt", "<")):
        if name in b:
            constraints.append(f"{op} {b[name]}")
    if kind == "choice":
        constraints.append("one of " + ", ".join(map(str, typing.get_args(meta["type"]))))
    if kind == "yaml":
        constraints.append("a YAML/JSON list")
    d.additional_constraints = ", ".join(constraints)
    lo = b.get("ge", b.get("gt"))
    hi = b.get("le", b.get("lt"))
    if kind == "float" and (lo is not None or hi is not None):
        # ROS ranges are closed; an open bound (gt/lt) is enforced by the config check.
        d.floating_point_range = [FloatingPointRange(
            from_value=float(lo) if lo is not None else -_FLOAT_MAX,
            to_value=float(hi) if hi is not None else _FLOAT_MAX, step=0.0)]
    elif kind == "int" and (lo is not None or hi is not None):
        d.integer_range = [IntegerRange(
            from_value=int(b["ge"] if "ge" in b else b["gt"] + 1) if lo is not None else -_INT_MAX,
            to_value=int(b["le"] if "le" in b else b["lt"] - 1) if hi is not None else _INT_MAX,
            step=0)]
    return d


def wrap_angle(a: np.ndarray) -> np.ndarray:
    """Angles to (-pi, pi]."""
    return np.pi - np.mod(np.pi - a, 2.0 * np.pi)


# -- the node ---------------------------------------------------------------------------------

class SimNode(Node):
    """The simulation node (see module doc)."""

    def __init__(self, **kwargs: Any) -> None:
        super().__init__(NODE_NAME, **kwargs)
        self._table = params.parameter_table()
        self._kinds = {k: _kind(m["type"]) for k, m in self._table.items()}
        self.cfg = self._declare_model_parameters()
        self.pending_cfg = self.cfg
        self._declare_node_parameters()

        self.sim = Simulation(self.cfg)
        self.time_offset = 0.0  # /clock time at the start of the episode
        self.episodes = 1
        self.paused = bool(self.get_parameter("start_paused").value)
        self.stopped = False
        self.error = ""
        self._observed: PointCloud2 | None = None
        self._overruns = 0
        self._last_clock_wall = -math.inf
        self._stats_wall, self._stats_sim = time.monotonic(), self.clock_time
        self._achieved_rtf = math.nan
        self._last_publish_cost = 0.0
        self._reset_schedule()

        self.pub_clock = self.create_publisher(ClockMsg, topics.CLOCK, qos.CLOCK_QOS)
        self.pub_agents = self.create_publisher(PointCloud2, topics.SIM_AGENTS, qos.SENSOR_QOS)
        self.pub_poses = self.create_publisher(PoseArray, topics.SIM_POSES, qos.SENSOR_QOS)
        self.pub_tracer = self.create_publisher(Image, topics.SIM_TRACER, qos.SENSOR_QOS)
        self.pub_flow = self.create_publisher(Image, topics.SIM_FLOW, qos.SENSOR_QOS)
        self.pub_tank = self.create_publisher(OccupancyGrid, topics.TANK, qos.LATCHED_QOS)
        self.pub_diag = self.create_publisher(DiagnosticArray, topics.DIAGNOSTICS,
                                              qos.DIAGNOSTICS_QOS)
        self.create_subscription(PointCloud2, topics.OBSERVED_AGENTS, self._on_observed,
                                 qos.SENSOR_QOS)
        self.create_service(Trigger, "~/reset", self._srv_reset)
        self.create_service(SetBool, "~/pause", self._srv_pause)
        self.create_service(Trigger, "~/reset_from_observed", self._srv_reset_from_observed)

        steady = Clock(clock_type=ClockType.STEADY_TIME)
        clock_rate = float(self.get_parameter("clock_rate").value)
        self.create_timer(1.0 / clock_rate, self._tick, clock=steady)
        self.create_timer(1.0, self._publish_diagnostics, clock=steady)
        self.add_on_set_parameters_callback(self._validate_parameters)
        self.add_post_set_parameters_callback(self._apply_parameters)

        self._publish_tank()
        self._publish_due(force=True)
        g = self.sim.grid
        self.get_logger().info(
            f"N = {self.sim.n_agents} agents in a {g.size:g} m tank ({g.cells} cells), "
            f"dt = {self.sim.dt:g} s, flow {self.cfg.flow.kind}, real-time factor "
            f"{self.rtf:g}{' (as fast as possible)' if self.rtf == 0 else ''}"
            f"{', paused' if self.paused else ''}")

    # -- parameters -------------------------------------------------------------------------
    def _declare_model_parameters(self) -> params.Config:
        self.declare_parameter("config_file", "", descriptor(
            "jelly-sim config YAML read before the ROS parameters ('' = embedded grid-1 "
            "defaults)", ParameterType.PARAMETER_STRING, read_only=True))
        path = self.get_parameter("config_file").value or None
        try:
            base = params.load(path)
        except (params.ConfigError, OSError) as err:
            raise StartupError(f"config_file {path}: {err}") from None
        defaults = base.flat()
        values: dict[str, Any] = {}
        for key, meta in self._table.items():
            kind = self._kinds[key]
            override = self._parameter_overrides.get(key)
            if (kind == "float" and override is not None
                    and override.type_ == Parameter.Type.INTEGER):
                self._parameter_overrides[key] = Parameter(key, Parameter.Type.DOUBLE,
                                                           float(override.value))
            try:
                p = self.declare_parameter(key, to_ros_value(kind, defaults[key]),
                                           model_descriptor(key, meta))
            except (InvalidParameterTypeException, InvalidParameterValueException,
                    ParameterException) as err:
                raise StartupError(f"parameter {key}: {err}") from None
            values[key] = from_ros_value(kind, key, p.value)
        try:
            return base.updated(values)
        except (params.ConfigError, ValueError) as err:
            raise StartupError(str(err)) from None

    def _declare_node_parameters(self) -> None:
        dbl, boolean = ParameterType.PARAMETER_DOUBLE, ParameterType.PARAMETER_BOOL
        self.declare_parameter("real_time_factor", 1.0, descriptor(
            "simulated seconds per wall second; 0 = as fast as possible", dbl, 0.0, 1e6))
        self.declare_parameter("publish_rate", 10.0, descriptor(
            "agents and poses per second of simulated time [Hz]", dbl, 0.001, 1000.0))
        self.declare_parameter("grid_rate", 2.0, descriptor(
            "tracer and flow images per second of simulated time [Hz]", dbl, 0.001, 1000.0))
        self.declare_parameter("publish_poses", True, descriptor(
            "also publish /jelly/sim/poses (PoseArray, one object per agent)", boolean))
        self.declare_parameter("stop_time", 0.0, descriptor(
            "pause when /clock reaches this time [s]; 0 = run on", dbl, 0.0, _FLOAT_MAX))
        self.declare_parameter("start_paused", False, descriptor(
            "start paused (resume with ~/pause false)", boolean, read_only=True))
        self.declare_parameter("clock_rate", 100.0, descriptor(
            "timer and /clock rate [Hz of wall time]", dbl, 1.0, 1000.0, read_only=True))
        self._read_node_parameters()

    def _read_node_parameters(self) -> None:
        get = lambda name: self.get_parameter(name).value
        self.rtf = float(get("real_time_factor"))
        self.publish_rate = float(get("publish_rate"))
        self.grid_rate = float(get("grid_rate"))
        self.publish_poses = bool(get("publish_poses"))
        self.stop_time = float(get("stop_time"))

    def _model_updates(self, parameters: list[Parameter]) -> dict[str, Any]:
        return {p.name: from_ros_value(self._kinds[p.name], p.name, p.value)
                for p in parameters if p.name in self._table}

    def _validate_parameters(self, parameters: list[Parameter]) -> SetParametersResult:
        try:
            updates = self._model_updates(parameters)
            if updates:
                self.pending_cfg.updated(updates)
                live = {k: v for k, v in updates.items() if is_live(k)}
                if live:
                    self.cfg.updated(live)
        except (params.ConfigError, ValueError) as err:
            return SetParametersResult(successful=False, reason=str(err))
        return SetParametersResult(successful=True)

    def _apply_parameters(self, parameters: list[Parameter]) -> None:
        updates = self._model_updates(parameters)
        if updates:
            self.pending_cfg = self.pending_cfg.updated(updates)
            live = {k: v for k, v in updates.items() if is_live(k)}
            if live:
                self._apply_live(self.cfg.updated(live))
            later = [k for k in sorted(updates) if not is_live(k) and k in self.pending_keys]
            if later:
                self.get_logger().info(f"{', '.join(later)} take effect at the next ~/reset")
        if any(p.name not in self._table for p in parameters):
            self._read_node_parameters()
            self._reset_schedule()

    def _apply_live(self, cfg: params.Config) -> None:
        sim = self.sim
        if hasattr(sim, "update_config"):
            sim.update_config(cfg)
        else:  # until Simulation.update_config exists: the same steps, here
            from jelly_sim_node.physics.neighbors import NeighborList

            radius = cfg.repulsion.interaction_radius
            radius_changed = radius != sim.cfg.repulsion.interaction_radius
            sim.cfg = cfg
            sim.params = model.pack(cfg)
            sim.diffusion = model.diffusion(cfg)
            if radius_changed:  # the Verlet list and its cells are sized by R_i
                sim.neighbors = NeighborList.allocate(sim.n_agents, sim.grid.size, radius)
        self.cfg = cfg

    @property
    def pending_keys(self) -> list[str]:
        running, pending = self.cfg.flat(), self.pending_cfg.flat()
        return sorted(k for k in pending if pending[k] != running[k])

    # -- the loop ---------------------------------------------------------------------------
    @property
    def clock_time(self) -> float:
        return self.time_offset + self.sim.time

    def _steps_every(self, rate: float) -> int:
        return max(1, round(1.0 / (rate * self.sim.dt)))

    def _reset_schedule(self) -> None:
        """Re-anchor the real-time schedule and the publication boundaries at 'now'."""
        self._anchor_wall = time.monotonic()
        self._anchor_step = self.sim.step_count
        step = self.sim.step_count
        self._pub_every = self._steps_every(self.publish_rate)
        self._grid_every = self._steps_every(self.grid_rate)
        self._next_pub = (step // self._pub_every + 1) * self._pub_every
        self._next_grid = (step // self._grid_every + 1) * self._grid_every

    def _stop_step(self) -> int | None:
        if self.stop_time <= 0:
            return None
        return max(0, math.ceil((self.stop_time - self.time_offset) / self.sim.dt - 1e-9))

    def _tick(self) -> None:
        now = time.monotonic()
        if self.paused or self.stopped or self.error:
            if now - self._last_clock_wall > 0.1:
                self._publish_clock()
            return
        sim = self.sim
        target = None
        if self.rtf > 0:
            target = self._anchor_step + int((now - self._anchor_wall) * self.rtf / sim.dt)
            if (target - sim.step_count) * sim.dt / self.rtf > MAX_LAG:
                self._overruns += 1  # cannot keep up: drop the debt instead of racing it
                self._anchor_wall, self._anchor_step = now, sim.step_count
                target = sim.step_count + max(1, int(TICK_BUDGET * self.rtf / sim.dt))
        stop = self._stop_step()
        deadline = now + TICK_BUDGET
        stepped = False
        try:
            while True:
                step = sim.step_count
                if stop is not None and step >= stop:
                    self.stopped = True
                    self.get_logger().info(f"stop_time {self.stop_time:g} s reached: paused")
                    break
                if target is not None and step >= target:
                    break
                # The next publication boundaries always lie ahead of the current step.
                limit = min(x for x in (self._next_pub, self._next_grid, target, stop)
                            if x is not None)
                sim.advance(limit - step)
                stepped = True
                self._publish_due()
                if time.monotonic() >= deadline:
                    break
        except SimulationError as err:
            self.error = str(err)
            self.get_logger().error(f"simulation stopped: {err}")
        if stepped or now - self._last_clock_wall > 0.1:
            self._publish_clock()

    def _publish_due(self, force: bool = False) -> None:
        step = self.sim.step_count
        grids = force or step >= self._next_grid
        agents = force or step >= self._next_pub
        if not (grids or agents):
            return
        self._publish_clock()
        t0 = time.perf_counter()
        stamp = cv.to_stamp(self.clock_time)
        if grids:
            self.sim.check_finite()
            frame = self.sim.frame()
            self.pub_tracer.publish(cv.grid_to_image(frame.tracer, stamp=stamp))
            self.pub_flow.publish(cv.flow_to_image(frame.u, frame.v, stamp=stamp))
            self._next_grid = (step // self._grid_every + 1) * self._grid_every
        if agents:
            s = self.sim.state
            positions = s[model.X:model.Y + 1].T
            theta = wrap_angle(s[model.THETA])
            self.pub_agents.publish(cv.agents_to_cloud(
                positions, theta, np.mod(s[model.BELL], 2.0 * np.pi), stamp=stamp))
            if self.publish_poses:
                self.pub_poses.publish(cv.agents_to_posearray(positions, theta, stamp=stamp))
            self._next_pub = (step // self._pub_every + 1) * self._pub_every
        self._last_publish_cost = time.perf_counter() - t0

    def _publish_clock(self) -> None:
        self.pub_clock.publish(ClockMsg(clock=cv.to_stamp(self.clock_time)))
        self._last_clock_wall = time.monotonic()

    def _publish_tank(self) -> None:
        g = self.sim.grid
        self.pub_tank.publish(cv.tank_to_occupancy(g.solid, g.dx, stamp=self.clock_time))

    # -- episodes ---------------------------------------------------------------------------
    def _new_episode(self, cfg: params.Config, state: np.ndarray | None = None) -> None:
        """Start a new episode with ``cfg`` (a new Simulation if anything structural
        changed or the flow is time-dependent), optionally from a given agent state."""
        self.time_offset = self.clock_time
        same = cfg == self.sim.cfg and cfg.flow.kind in ("none", "uniform")
        if same:
            self.sim.reset(state)
        else:
            sim = Simulation(cfg)
            if state is not None:
                sim.reset(state)
            self.sim = sim
        self.cfg = self.pending_cfg = cfg
        self.episodes += 1
        self.stopped = False
        self.error = ""
        self._reset_schedule()
        self._publish_tank()
        self._publish_due(force=True)

    def _srv_reset(self, request: Trigger.Request, response: Trigger.Response):
        changed = self.pending_keys
        try:
            self._new_episode(self.pending_cfg)
        except (ValueError, SimulationError) as err:
            response.success, response.message = False, f"reset failed: {err}"
            return response
        response.success = True
        response.message = (f"episode {self.episodes}: {self.sim.n_agents} agents, seed "
                            f"{self.sim.seed}, clock at {self.clock_time:.3f} s"
                            + (f"; applied {', '.join(changed)}" if changed else ""))
        self.get_logger().info(response.message)
        return response

    def _srv_pause(self, request: SetBool.Request, response: SetBool.Response):
        was = self.paused
        self.paused = bool(request.data)
        if was and not self.paused:
            self._reset_schedule()
            self.stopped = False
        response.success = True
        response.message = (f"{'paused' if self.paused else 'running'} at "
                            f"{self.clock_time:.3f} s")
        return response

    def _on_observed(self, msg: PointCloud2) -> None:
        self._observed = msg

    def _srv_reset_from_observed(self, request: Trigger.Request, response: Trigger.Response):
        if self._observed is None:
            response.success = False
            response.message = f"no frame received on {topics.OBSERVED_AGENTS} yet"
            return response
        try:
            state, note = self._state_from_observed(self._observed)
            cfg = self.pending_cfg.updated({"agents.n": int(state.shape[1])})
            self._new_episode(cfg, state)
            if int(self.get_parameter("agents.n").value) != cfg.agents.n:
                self.set_parameters([Parameter("agents.n", value=cfg.agents.n)])
        except (ValueError, params.ConfigError, SimulationError) as err:
            response.success, response.message = False, f"reset_from_observed failed: {err}"
            return response
        response.success = True
        response.message = (f"episode {self.episodes} from the observed frame stamped "
                            f"{cv.stamp_to_sec(self._observed.header.stamp):.3f} s: {note}; "
                            f"clock at {self.clock_time:.3f} s")
        self.get_logger().info(response.message)
        return response

    def _state_from_observed(self, msg: PointCloud2) -> tuple[np.ndarray, str]:
        from scipy.spatial import cKDTree

        a = cv.cloud_to_agents(msg)
        ok = np.isfinite(a.positions).all(axis=1)
        if not ok.any():
            raise ValueError("the observed frame has no agent with a finite position")
        p = a.positions[ok].copy()
        g = self.sim.grid
        bad = g.in_solid(p[:, 0], p[:, 1])
        if bad.any():
            jj, ii = np.nonzero(g.fluid)
            centres = np.column_stack([g.x_centres[ii], g.y_centres[jj]])
            _, nearest = cKDTree(centres).query(p[bad])
            p[bad] = centres[nearest]
        n = p.shape[0]
        cfg = self.pending_cfg
        rng = np.random.default_rng(cfg.run.seed + self.episodes)
        theta, bell = a.theta[ok], a.bell_phase[ok]
        theta = np.where(np.isfinite(theta), theta, rng.uniform(-np.pi, np.pi, n))
        bell = np.where(np.isfinite(bell), bell, rng.uniform(0.0, 2.0 * np.pi, n))
        noise = rng.normal(0.0, math.sqrt(cfg.noise.d_theta / cfg.noise.lambda_theta), n)
        state = np.empty((model.N_VARS, n))
        state[model.X], state[model.Y] = p[:, 0], p[:, 1]
        state[model.THETA], state[model.NOISE], state[model.BELL] = theta, noise, bell
        note = (f"{n} agents ({int((~ok).sum())} lost tracks skipped, {int(bad.sum())} moved "
                f"out of walls, {int((~np.isfinite(a.theta[ok])).sum())} headings drawn)")
        return state, note

    # -- diagnostics ------------------------------------------------------------------------
    def _publish_diagnostics(self) -> None:
        now, t = time.monotonic(), self.clock_time
        if now > self._stats_wall:
            self._achieved_rtf = (t - self._stats_sim) / (now - self._stats_wall)
        self._stats_wall, self._stats_sim = now, t
        running = not (self.paused or self.stopped or self.error)
        level, message = "OK", "running"
        if self.error:
            level, message = "ERROR", self.error
        elif self.paused:
            message = "paused"
        elif self.stopped:
            message = f"stopped at stop_time {self.stop_time:g} s"
        elif self.rtf > 0 and self._achieved_rtf < 0.9 * self.rtf:
            level, message = "WARN", (f"behind real time: {self._achieved_rtf:.3g}x of "
                                      f"{self.rtf:g}x")
        pending = self.pending_keys
        if pending and level == "OK":
            level, message = "WARN", f"{message}; pending reset: {', '.join(pending)}"
        tracer = self.sim.tracer[self.sim.grid.fluid]
        values = {
            "sim_time": t, "episode_time": self.sim.time, "episode": self.episodes,
            "n_agents": self.sim.n_agents, "steps": self.sim.step_count,
            "real_time_factor": self.rtf,
            "achieved_real_time_factor": self._achieved_rtf if running else 0.0,
            "overruns": self._overruns, "paused": self.paused, "stopped": self.stopped,
            "bell_closures": int(self.sim.counters[0]), "wall_resets": int(self.sim.counters[1]),
            "tracer_mean": float(tracer.mean()) if tracer.size else math.nan,
            "publish_cost_ms": 1e3 * self._last_publish_cost,
            "pending_reset": ", ".join(pending),
            # Subscriptions this node's publishers have matched: discovery is pairwise, so a
            # subscriber that others see may not hear this node yet (the twin demo waits).
            "agents_subscribers": self.pub_agents.get_subscription_count(),
            "tracer_subscribers": self.pub_tracer.get_subscription_count(),
        }
        status = cv.diagnostic_status(f"{self.get_name()}: simulation", level, message, values,
                                      hardware_id="jelly_twin")
        self.pub_diag.publish(cv.diagnostic_array([status], stamp=t))


def main(args: list[str] | None = None) -> int:
    try:
        spin_until_shutdown(SimNode, args)
    except StartupError as err:
        print(f"jelly-sim-node: {err}", file=sys.stderr)
        return 2
    return 0

if __name__ == "__main__":
    sys.exit(main())
