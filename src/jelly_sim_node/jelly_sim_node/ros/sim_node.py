"""`jelly-sim-node`: the simulation as a ROS 2 node, the physics half of the twin.

The node is an adapter: ROS parameters -> `params.Config` -> `Simulation` (the bridge is
``ros/parameters.py``); simulation state -> standard messages (``jelly_msgs_py.conversions``).
The publishers are callbacks of the simulation, each on its own sim-time schedule
(`Simulation.add_callback`); a steady-clock timer only paces `Simulation.run_until` so that
simulated time follows wall time times ``real_time_factor``.

Run::

    jelly-sim-node                                   # grid-1 quiescent defaults, real time
    jelly-sim-node --ros-args --params-file config/jelly_sim_node.yaml -p real_time_factor:=0.0
    jelly-sim-node --ros-args -p config_file:=config/grid2_sink.yaml -p tracer.gamma:=0.0019

Parameters
    Every model parameter of ``params.Config`` under its dotted name (``signaling.eps_phi0``,
    ``agents.n``, ...), with its unit, doc and range in the descriptor. Defaults: the embedded
    grid-1 values, or those of ``config_file`` (a ``jelly-sim`` YAML, read first); a
    ``--params-file`` in ROS form (``jelly_sim_node: ros__parameters: {agents: {n: 256}}``)
    overrides both. An integer given for a float parameter is accepted (node parameters
    too); a parameter the node does not declare stops it at start-up, naming the nearest
    names; ``jelly-sim-node --help`` lists every parameter with its default and range. Keys
    that ROS parameter files cannot hold as lists (``tank.obstacles``, ``flow.inlets``,
    ``flow.outlets``) are strings of YAML, e.g. ``"[{wall: west, start: 40, end: 50}]"``.

    Every update is validated as a whole config (``Config.updated``); an invalid one is
    rejected with the config error as the reason. Model coefficients (sections ``bell``,
    ``swimming``, ``repulsion``, ``noise``, ``counter_current``, ``turbulence``,
    ``signaling``, ``walls``, ``tracer``) apply live, at the next step. Structural keys (``agents.*``,
    ``tank.*``, ``run.*``, ``flow.*``, ``output.*``) are accepted and take effect at the next
    ``~/reset`` (listed as ``pending_reset`` on /diagnostics until then).

    Assimilation: ``sync_period`` (s of sim time, 0 = off) re-initialises the simulation
    from the latest observed frame that often (as ``~/reset_from_observed``), and
    ``motion_window`` (1 s) is how much of the recent observed frames the headings and
    turning rates come from (`twin.assimilation`). Each sync is a line on
    /jelly/twin/events.

    Node parameters: ``real_time_factor`` (1.0; 0 = as fast as possible), ``publish_rate``
    (agents and poses, Hz of sim time, 10), ``grid_rate`` (tracer and flow, Hz of sim time,
    2; both to the nearest whole number of steps), ``publish_poses`` (true), ``stop_time``
    (pause when /clock reaches it [s]; 0 = never), ``start_paused`` (false), ``clock_rate``
    (loop and /clock rate, Hz of wall time, 100, read-only), ``config_file`` (read-only).

Topics (``jelly_msgs_py.topics``; every stamp is sim time)
    /clock, /jelly/sim/agents (PointCloud2: x, y, z = 0, theta in (-pi, pi], bell_phase in
    [0, 2 pi), id), /jelly/sim/poses, /jelly/sim/tracer (Image 32FC1), /jelly/sim/flow (Image
    32FC2), /jelly/tank (OccupancyGrid, latched; again after each reset), /diagnostics.
    /jelly/twin/events (std_msgs/String: one line per sync, by ``sync_period`` or the
    service). Subscribes to
    /jelly/observed/agents (for syncs and ``~/reset_from_observed``; frames that cannot be
    read, or hold no finite position, are counted on /diagnostics).

    /clock never goes back: a reset starts a new episode (the simulation's own time restarts
    at 0) and the published time continues from where it was.

Services (``qos.SERVICE_QOS``: a burst of up to 100 calls is queued, each answered)
    ``~/reset`` (std_srvs/Trigger): a new episode with a fresh random state from ``run.seed``
    (pending structural changes applied). ``~/pause`` (std_srvs/SetBool): true pauses, false
    resumes. ``~/step`` (std_srvs/Trigger): while paused, exactly ``step_count`` steps (1)
    and paused again, /clock published after them. ``~/reset_from_observed`` (std_srvs/Trigger): a new episode whose agents start at
    the positions of the latest observed frame, headings from the message where it has them,
    else from the tracks' recent motion, and turning rates from that motion; lost tracks are
    skipped, agents in walls or outside the tank are moved to the nearest fluid cell centre,
    what the tracks do not tell is drawn from the model; ``agents.n`` becomes the number of
    agents observed.
"""

from __future__ import annotations

import math
import sys
import time
from typing import Any

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import PoseArray
from nav_msgs.msg import OccupancyGrid
from rcl_interfaces.msg import ParameterType, SetParametersResult
from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from rclpy.parameter import Parameter
from rosgraph_msgs.msg import Clock as ClockMsg
from sensor_msgs.msg import Image, PointCloud2
from std_msgs.msg import String
from std_srvs.srv import SetBool, Trigger

from jelly_msgs_py import conversions as cv
from jelly_msgs_py import qos, reports, topics
from jelly_msgs_py.parameters import StartupError, declare, descriptor
from jelly_msgs_py.spin import spin_until_shutdown
from jelly_sim_node import params
from jelly_sim_node.physics import model
from jelly_sim_node.ros.parameters import CONFIG_FILE, ModelParameters, is_live
from jelly_sim_node.simulation import IterationInterval, Simulation, SimulationError
from jelly_sim_node.twin.assimilation import ObservedMotion, state_from_observed, wrap_angle

NODE_NAME = "jelly_sim_node"
TICK_BUDGET = 0.05  # [s] of wall time per timer tick, so services stay responsive
MAX_LAG = 0.5  # [s] of wall time behind schedule before the schedule is re-anchored
_FLOAT_MAX = sys.float_info.max


_DBL, _BOOL, _INT = (ParameterType.PARAMETER_DOUBLE, ParameterType.PARAMETER_BOOL,
                     ParameterType.PARAMETER_INTEGER)
#: (name, default, descriptor) of the node's own parameters (the model's: `ModelParameters`).
NODE_PARAMETERS = (
    ("real_time_factor", 1.0, descriptor(
        "simulated seconds per wall second; 0 = as fast as possible", _DBL, 0.0, 1e6)),
    ("publish_rate", 10.0, descriptor(
        "agents and poses per second of simulated time [Hz]", _DBL, 0.001, 1000.0)),
    ("grid_rate", 2.0, descriptor(
        "tracer and flow images per second of simulated time [Hz]", _DBL, 0.001, 1000.0)),
    ("publish_poses", True, descriptor(
        "also publish /jelly/sim/poses (PoseArray for viewers, written from the arrays)", _BOOL)),
    ("stop_time", 0.0, descriptor(
        "pause when /clock reaches this time [s]; 0 = run on", _DBL, 0.0, _FLOAT_MAX)),
    ("start_paused", False, descriptor(
        "start paused (resume with ~/pause false)", _BOOL, read_only=True)),
    ("clock_rate", 100.0, descriptor(
        "timer and /clock rate [Hz of wall time]", _DBL, 1.0, 1000.0, read_only=True)),
    ("sync_period", 0.0, descriptor(
        "re-initialise from the latest observed frame every this many seconds of sim "
        "time [s]; 0 = never", _DBL, 0.0, _FLOAT_MAX)),
    ("step_count", 1, descriptor(
        "steps ~/step advances while paused", _INT, 1, 10**7, integer=True)),
    ("motion_window", 1.0, descriptor(
        "observed frames the headings and turning rates of a sync come from [s]", _DBL,
        0.01, 60.0, read_only=True)),
)


class SimNode(Node):
    """The simulation node (see module doc)."""

    def __init__(self, **kwargs: Any) -> None:
        super().__init__(NODE_NAME, **kwargs)
        self._model_parameters = ModelParameters()
        self.cfg = self._model_parameters.declare(self)
        self.pending_cfg = self.cfg
        self._declare_node_parameters()

        self.time_offset = 0.0  # /clock time at the start of the episode
        self.episodes = 1
        self.paused = bool(self.get_parameter("start_paused").value)
        self.stopped = False
        self.error = ""
        self._observed: cv.AgentArrays | None = None
        self._observed_stamp = math.nan
        self._motion = ObservedMotion(float(self.get_parameter("motion_window").value))
        self._observed_counts = {"observed_frames": 0, "observed_malformed": 0,
                                 "observed_empty": 0}
        self._syncs = self._sync_failures = 0
        self._last_sync = -math.inf  # /clock time of the last sync
        self._overruns = 0
        self._last_clock_wall = -math.inf
        self._last_clock_time = -math.inf
        self._publish_cost = (0, -1, 0.0)  # (episode, step, wall time [s]) of the last frame

        self.pub_clock = self.create_publisher(ClockMsg, topics.CLOCK, qos.CLOCK_QOS)
        self.pub_agents = self.create_publisher(PointCloud2, topics.SIM_AGENTS, qos.SENSOR_QOS)
        self.pub_poses = self.create_publisher(PoseArray, topics.SIM_POSES, qos.SENSOR_QOS)
        self.pub_tracer = self.create_publisher(Image, topics.SIM_TRACER, qos.SENSOR_QOS)
        self.pub_flow = self.create_publisher(Image, topics.SIM_FLOW, qos.SENSOR_QOS)
        self.pub_tank = self.create_publisher(OccupancyGrid, topics.TANK, qos.LATCHED_QOS)
        self.pub_diag = self.create_publisher(DiagnosticArray, topics.DIAGNOSTICS,
                                              qos.DIAGNOSTICS_QOS)
        self.pub_events = self.create_publisher(String, topics.TWIN_EVENTS, qos.METRICS_QOS)
        self.create_subscription(PointCloud2, topics.OBSERVED_AGENTS, self._on_observed,
                                 qos.SENSOR_QOS)
        self.create_service(Trigger, "~/reset", self._srv_reset, qos_profile=qos.SERVICE_QOS)
        self.create_service(SetBool, "~/pause", self._srv_pause, qos_profile=qos.SERVICE_QOS)
        self.create_service(Trigger, "~/step", self._srv_step, qos_profile=qos.SERVICE_QOS)
        self.create_service(Trigger, "~/reset_from_observed", self._srv_reset_from_observed,
                            qos_profile=qos.SERVICE_QOS)

        try:
            self.sim = Simulation(self.cfg)
        except params.ConfigError as err:  # e.g. more agents than the memory holds
            raise StartupError(str(err)) from None
        self._schedule_publishers()
        self._reanchor()
        self._stats_wall, self._stats_sim = time.monotonic(), self.clock_time
        self._achieved_rtf = math.nan

        steady = Clock(clock_type=ClockType.STEADY_TIME)
        clock_rate = float(self.get_parameter("clock_rate").value)
        self.create_timer(1.0 / clock_rate, self._tick, clock=steady)
        self.create_timer(1.0, self._publish_diagnostics, clock=steady)
        self.add_on_set_parameters_callback(self._validate_parameters)
        self.add_post_set_parameters_callback(self._apply_parameters)

        self._publish_tank()
        self.sim.run_until(0.0)  # the first frame (the publishers are due at t = 0)
        g = self.sim.grid
        self.get_logger().info(
            f"N = {self.sim.n_agents} agents in a {g.size:g} m tank ({g.cells} cells), "
            f"dt = {self.sim.dt:g} s, flow {self.cfg.flow.kind}, real-time factor "
            f"{self.rtf:g}{' (as fast as possible)' if self.rtf == 0 else ''}"
            f"{', paused' if self.paused else ''}")

    # -- parameters -------------------------------------------------------------------------
    def _declare_node_parameters(self) -> None:
        declare(self, NODE_PARAMETERS)
        self._read_node_parameters()

    def _read_node_parameters(self) -> None:
        get = lambda name: self.get_parameter(name).value
        self.rtf = float(get("real_time_factor"))
        self.publish_rate = float(get("publish_rate"))
        self.grid_rate = float(get("grid_rate"))
        self.publish_poses = bool(get("publish_poses"))
        self.stop_time = float(get("stop_time"))
        self.sync_period = float(get("sync_period"))

    def _validate_parameters(self, parameters: list[Parameter]) -> SetParametersResult:
        try:
            updates = self._model_parameters.updates(parameters)
            if updates:
                self.pending_cfg.updated(updates)
                live = {k: v for k, v in updates.items() if is_live(k)}
                if live:
                    self.cfg.updated(live)
        except (params.ConfigError, ValueError) as err:
            return SetParametersResult(successful=False, reason=str(err))
        return SetParametersResult(successful=True)

    def _apply_parameters(self, parameters: list[Parameter]) -> None:
        updates = self._model_parameters.updates(parameters)
        if updates:
            self.pending_cfg = self.pending_cfg.updated(updates)
            live = {k: v for k, v in updates.items() if is_live(k)}
            if live:
                cfg = self.cfg.updated(live)
                self.sim.update_config(cfg)
                self.cfg = cfg
            later = [k for k in sorted(updates) if not is_live(k) and k in self.pending_keys]
            if later:
                self.get_logger().info(f"{', '.join(later)} take effect at the next ~/reset")
        if any(p.name not in self._model_parameters for p in parameters):
            self._read_node_parameters()
            self._schedule_publishers()
            self._reanchor()

    @property
    def pending_keys(self) -> list[str]:
        running, pending = self.cfg.flat(), self.pending_cfg.flat()
        return sorted(k for k in pending if pending[k] != running[k])

    # -- the loop ---------------------------------------------------------------------------
    @property
    def clock_time(self) -> float:
        return self.time_offset + self.sim.time

    def _schedule_publishers(self) -> None:
        """The publishers as callbacks of the simulation, every whole number of steps nearest
        to their rates (grids first where both are due)."""
        every = lambda rate: IterationInterval(max(1, round(1.0 / (rate * self.sim.dt))))
        self.sim.add_callback(self._publish_grids, every(self.grid_rate), name="grids")
        self.sim.add_callback(self._publish_agents, every(self.publish_rate), name="agents")

    def _reanchor(self) -> None:
        """Re-anchor the real-time schedule at 'now'."""
        self._anchor_wall = time.monotonic()
        self._anchor_step = self.sim.step_count

    def _stop_step(self) -> int | None:
        if self.stop_time <= 0:
            return None
        return max(0, math.ceil((self.stop_time - self.time_offset) / self.sim.dt - 1e-9))

    def _tick(self) -> None:
        """Run the simulation on to where wall time says (as far as TICK_BUDGET allows at
        real_time_factor 0), or to stop_time; /clock at least every 0.1 s of wall time."""
        now = time.monotonic()
        if self.paused or self.stopped or self.error:
            if now - self._last_clock_wall > 0.1:
                self._publish_clock()
            return
        sim = self.sim
        start = sim.step_count
        end = math.inf
        if self.rtf > 0:
            target = self._anchor_step + int((now - self._anchor_wall) * self.rtf / sim.dt)
            if (target - start) * sim.dt / self.rtf > MAX_LAG:
                self._overruns += 1  # cannot keep up: drop the debt instead of racing it
                self._anchor_wall, self._anchor_step = now, start
                target = start + max(1, int(TICK_BUDGET * self.rtf / sim.dt))
            end = target
        stop = self._stop_step()
        if stop is not None:
            end = min(end, stop)
        try:
            if end > start:
                sim.run_until(end * sim.dt, wall_time_limit=TICK_BUDGET)
        except SimulationError as err:
            self.error = str(err)
            self.get_logger().error(f"simulation stopped: {err}")
        if stop is not None and sim.step_count >= stop and not self.error:
            self.stopped = True
            self.get_logger().info(f"stop_time {self.stop_time:g} s reached: paused")
        if sim.step_count != start or now - self._last_clock_wall > 0.1:
            self._publish_clock()
        self._sync_if_due()

    def _publish_grids(self, sim: Simulation) -> None:
        t0 = self._before_publishing()
        sim.check_finite()
        frame = sim.frame()
        stamp = cv.to_stamp(self.clock_time)
        self.pub_tracer.publish(cv.grid_to_image(frame.tracer, stamp=stamp))
        self.pub_flow.publish(cv.flow_to_image(frame.u, frame.v, stamp=stamp))
        self._published(t0)

    def _publish_agents(self, sim: Simulation) -> None:
        t0 = self._before_publishing()
        stamp = cv.to_stamp(self.clock_time)
        s = sim.state
        positions = s[model.X:model.Y + 1].T
        theta = wrap_angle(s[model.THETA])
        self.pub_agents.publish(cv.agents_to_cloud(
            positions, theta, np.mod(s[model.BELL], 2.0 * np.pi), stamp=stamp))
        if self.publish_poses:
            self.pub_poses.publish(cv.posearray_bytes(positions, theta, stamp=stamp))
        self._published(t0)

    def _before_publishing(self) -> float:
        """/clock first (once per sim time), then the wall time the publication starts at."""
        if self._last_clock_time != self.clock_time:
            self._publish_clock()
        return time.perf_counter()

    def _published(self, t0: float) -> None:
        """Add a publication's wall time to the frame's (`publish_cost_ms`)."""
        episode, step, cost = self._publish_cost
        here = (self.episodes, self.sim.step_count)
        cost = (cost if (episode, step) == here else 0.0) + time.perf_counter() - t0
        self._publish_cost = (*here, cost)

    def _publish_clock(self) -> None:
        self.pub_clock.publish(ClockMsg(clock=cv.to_stamp(self.clock_time)))
        self._last_clock_wall = time.monotonic()
        self._last_clock_time = self.clock_time

    def _publish_tank(self) -> None:
        g = self.sim.grid
        self.pub_tank.publish(cv.tank_to_occupancy(g.solid, g.dx, stamp=self.clock_time))

    # -- episodes ---------------------------------------------------------------------------
    def _new_episode(self, cfg: params.Config, state: np.ndarray | None = None) -> None:
        """Start a new episode with ``cfg`` (a new Simulation if anything structural
        changed or the flow is time-dependent), optionally from a given agent state."""
        start = self.clock_time
        same = cfg == self.sim.cfg and cfg.flow.kind in ("none", "uniform")
        if same:
            self.sim.reset(state)  # the publishers stay, due again at t = 0
        else:
            sim = Simulation(cfg)
            if state is not None:
                sim.reset(state)
            self.sim = sim
            self._schedule_publishers()
        self.time_offset = start  # only once the new episode exists: a refused one keeps the old
        self.cfg = self.pending_cfg = cfg
        self.episodes += 1
        self.stopped = False
        self.error = ""
        self._reanchor()
        self._publish_tank()
        self.sim.run_until(0.0)  # the episode's first frame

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
            self._reanchor()
            self.stopped = False
        response.success = True
        response.message = (f"{'paused' if self.paused else 'running'} at "
                            f"{self.clock_time:.3f} s")
        return response

    def _srv_step(self, request: Trigger.Request, response: Trigger.Response):
        """While paused: exactly ``step_count`` steps (publishers firing as they fall due),
        then paused again."""
        if not self.paused:
            response.success, response.message = False, "~/step needs the node paused"
            return response
        start = self.sim.step_count
        end = start + int(self.get_parameter("step_count").value)
        try:
            self.sim.run_until(end * self.sim.dt)
        except SimulationError as err:
            self.error = str(err)
            response.success, response.message = False, f"step failed: {err}"
            return response
        self._publish_clock()
        response.success = True
        response.message = (f"{self.sim.step_count - start} steps, clock at "
                            f"{self.clock_time:.6f} s")
        return response

    def _on_observed(self, msg: PointCloud2) -> None:
        counts = self._observed_counts
        counts["observed_frames"] += 1
        try:
            agents = cv.cloud_to_agents(msg)
        except (ValueError, TypeError, KeyError) as err:
            counts["observed_malformed"] += 1
            self.get_logger().warning(f"{topics.OBSERVED_AGENTS}: frame ignored: {err}",
                                      throttle_duration_sec=5.0)
            return
        if not np.isfinite(agents.positions).all(axis=1).any():
            counts["observed_empty"] += 1
            return
        stamp = cv.stamp_to_sec(msg.header.stamp)
        self._motion.add(stamp, agents.ids, agents.positions)
        self._observed, self._observed_stamp = agents, stamp

    def _sync_if_due(self) -> None:
        """Re-initialise from the latest observed frame when ``sync_period`` has passed."""
        if self.sync_period <= 0 or self.clock_time - self._last_sync < self.sync_period:
            return
        if self.paused or self.stopped or self.error or self._observed is None:
            return
        self._last_sync = self.clock_time
        ok, message = self._reset_from_observed("sync_period")
        if not ok:
            self.get_logger().warning(message, throttle_duration_sec=5.0)

    def _srv_reset_from_observed(self, request: Trigger.Request, response: Trigger.Response):
        response.success, response.message = self._reset_from_observed("~/reset_from_observed")
        if response.success:
            self.get_logger().info(response.message)
        return response

    def _reset_from_observed(self, cause: str) -> tuple[bool, str]:
        """A sync: a new episode from the latest observed frame (an event on success)."""
        if self._observed is None:
            self._sync_failures += 1
            return False, f"no frame received on {topics.OBSERVED_AGENTS} yet"
        try:
            state, note = self._state_from_observed(self._observed)
            cfg = self.pending_cfg.updated({"agents.n": int(state.shape[1])})
            self._new_episode(cfg, state)
            if int(self.get_parameter("agents.n").value) != cfg.agents.n:
                self.set_parameters([Parameter("agents.n", value=cfg.agents.n)])
        except (ValueError, params.ConfigError, SimulationError) as err:
            self._sync_failures += 1
            return False, f"reset_from_observed failed: {err}"
        self._syncs += 1
        message = (f"episode {self.episodes} from the observed frame stamped "
                   f"{self._observed_stamp:.3f} s: {note}; clock at {self.clock_time:.3f} s")
        self.pub_events.publish(reports.event_to_msg(
            f"sync at {self.clock_time:.2f} s ({cause}): {message}"))
        return True, message

    def _state_from_observed(self, a: cv.AgentArrays) -> tuple[np.ndarray, str]:
        motion = self._motion.motion(a.ids)
        theta = np.where(np.isfinite(a.theta), a.theta, motion.theta)
        rng = np.random.default_rng(self.pending_cfg.run.seed + self.episodes)
        return state_from_observed(a.positions, theta, motion.turning_rate, self.sim.grid,
                                   self.pending_cfg, rng, bell_phase=a.bell_phase)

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
            "syncs": self._syncs, "sync_failures": self._sync_failures,
            **self._observed_counts,
            "bell_closures": int(self.sim.counters[0]), "wall_resets": int(self.sim.counters[1]),
            "tracer_mean": float(tracer.mean()) if tracer.size else math.nan,
            "publish_cost_ms": 1e3 * self._publish_cost[2],
            "pending_reset": ", ".join(pending),
            # Subscriptions this node's publishers have matched: discovery is pairwise, so a
            # subscriber that others see may not hear this node yet (the twin demo waits).
            "agents_subscribers": self.pub_agents.get_subscription_count(),
            "tracer_subscribers": self.pub_tracer.get_subscription_count(),
        }
        status = reports.diagnostic_status(f"{self.get_name()}: simulation", level, message, values,
                                      hardware_id="jelly_twin")
        self.pub_diag.publish(reports.diagnostic_array([status], stamp=t))


def parameter_specs() -> list:
    """Every parameter of the node with the embedded defaults (for ``--help``)."""
    return [CONFIG_FILE, *ModelParameters().specs(), *NODE_PARAMETERS]


def main(args: list[str] | None = None) -> int:
    return spin_until_shutdown(SimNode, args, parameters=parameter_specs,
                               summary=__doc__.split("\n\n")[0])


if __name__ == "__main__":
    sys.exit(main())
