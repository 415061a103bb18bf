"""`jelly-fit-node`: online calibration of the twin from the observed tracks. Every
``fit_period`` seconds of tank time, the kinematic fit of the last ``window`` seconds of
/jelly/observed/agents (the estimators of ``jelly-sim fit``) goes out on /jelly/fit; with
``auto_calibrate`` the estimates that the twin's current values contradict are set on the
simulator node's parameters.

Why in jelly_sim_node/ros: the estimates are the simulator's config keys (``swimming.v0``,
``noise.d_theta``, ...), and what the data do not identify keeps the value of the simulator's
base config, so the node needs the simulator's parameters; the analysis package, which must
not import the simulator, cannot hold it. The numerics are the twin library's
(`jelly_sim_node.twin.online_fit`, over `twin.fit.kinematics_fit`); this is the adapter.

Run beside the twin (the bridge replaying or relaying tracks, the sim node)::

    jelly-fit-node
    jelly-fit-node --ros-args -p auto_calibrate:=true -p window:=20.0
    jelly-fit-node --ros-args -p tank_size:=3.0     # tracks in tank metres, no /jelly/tank

Subscribes
    /jelly/observed/agents (PointCloud2, best effort: x, y and id, an identity per track;
    without ids the points' order is taken as one; the stamps are tank time, their median
    interval the frame rate), /jelly/tank (latched OccupancyGrid: the box of
    its fluid cells is the tank between its walls, and its south-west corner the origin of
    the tank metres the fit reads).

Publishes
    /jelly/fit (JointState, stamped with the window's newest frame: ``name[]`` = the config
    keys of the identified estimates, each followed by ``<key>_lo`` and ``<key>_hi``, its
    95 % interval), /jelly/twin/events (std_msgs/String: one line per calibration),
    /diagnostics (1 Hz wall time: the tank, N, the frames in the window and their frame
    rate, fits done, failed and skipped, what is identified and why the rest is not, the
    fit's quality, calibrations and the parameters they set or had refused, malformed and
    empty frames).

Parameters
    ``window`` [s] of tracks fitted (30), ``fit_period`` [s of tank time] between fits (10),
    ``min_frames`` in the window before the first fit (50), ``tank_size`` [m] between the
    walls (0: the fluid's extent on /jelly/tank; without /jelly/tank the frames are taken as
    tank metres), ``base_config_file`` (read-only; '' = the embedded grid-1 defaults: the
    values kept for what is not identified; give the sim node's ``config_file``),
    ``n_bootstrap`` (4; bootstrap replicates of the heading fit, the others take ten times
    as many), ``max_animals`` (100; tracks fitted at most, drawn at random), ``seed`` (0),
    ``auto_calibrate`` (false), ``target_node`` (read-only, '/jelly_sim_node'),
    ``calibrate_keys`` (read-only, comma-separated config keys auto_calibrate may set; '' =
    every estimated key; without ``bell.omega`` and ``swimming.jv`` the bell pulse is not
    fitted and V0 is that of the base's pulse), ``service_timeout`` [s] (5). All but the
    read-only ones apply from the next frame.

Calibration. After each fit, with ``auto_calibrate``: the target's current values of the
estimated keys (GetParameters), then SetParameters of those outside the estimate's interval
(`online_fit.moved_beyond`: a value the data do not contradict stays, so the noise between
windows does not churn the parameters). The target validates them as any update; a refusal
(with its reason), a timeout or parameter services that are not there are logged and
counted, and the next fit tries again.

Worker. The fit runs in a worker process (one, spawned), so the node keeps taking frames and
reporting while it runs; a fit that falls due while one runs is skipped and counted. A frame
that cannot be read is counted as malformed, one without a finite position as empty; neither
stops the node.
"""

from __future__ import annotations

import math
import sys
import time
from concurrent.futures import Future as PoolFuture
from concurrent.futures.process import BrokenProcessPool
from typing import Any, NamedTuple

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray
from nav_msgs.msg import OccupancyGrid
from rcl_interfaces.msg import ParameterType
from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from rclpy.parameter import Parameter, parameter_value_to_python
from rclpy.parameter_client import AsyncParameterClient
from rclpy.task import Future
from sensor_msgs.msg import JointState, PointCloud2
from std_msgs.msg import String

from jelly_msgs_py import conversions as cv
from jelly_msgs_py import qos, reports, topics
from jelly_msgs_py.parameters import declare, descriptor
from jelly_msgs_py.processes import new_worker, stop_worker
from jelly_msgs_py.spin import spin_until_shutdown
from jelly_sim_node import params
from jelly_sim_node.ros.parameters import StartupError
from jelly_sim_node.twin.fit.pipeline import MIN_FRAMES, MIN_SECONDS
from jelly_sim_node.twin.online_fit import (
    ObservedWindow,
    WindowFit,
    fit_window,
    fluid_box,
    moved_beyond,
)

NODE_NAME = "jelly_fit_node"
POLL = 0.1  # [s] of wall time between looks at the running fit and calibration
_S, _D, _I, _B = (ParameterType.PARAMETER_STRING, ParameterType.PARAMETER_DOUBLE,
                  ParameterType.PARAMETER_INTEGER, ParameterType.PARAMETER_BOOL)
#: (name, default, descriptor) of every parameter.
PARAMETERS = (
    ("window", 30.0, descriptor("seconds of tracks fitted [s]", _D, 1.0, 3600.0)),
    ("fit_period", 10.0, descriptor("tank time between fits [s]", _D, 0.1, 1e6)),
    ("min_frames", MIN_FRAMES, descriptor("frames in the window before a fit", _I, MIN_FRAMES,
                                          10_000_000, integer=True)),
    ("tank_size", 0.0, descriptor("the tank between its walls [m]; 0 = the fluid's extent "
                                  "on /jelly/tank", _D, 0.0, 1e6)),
    ("base_config_file", "", descriptor("jelly-sim config whose values are kept for what the "
                                        "data do not identify ('' = embedded defaults)", _S,
                                        read_only=True)),
    ("n_bootstrap", 4, descriptor("bootstrap replicates of the heading fit", _I, 2, 1000,
                                  integer=True)),
    ("max_animals", 100, descriptor("tracks fitted at most, drawn at random", _I, 2,
                                    1_000_000, integer=True)),
    ("seed", 0, descriptor("seed of the bootstraps and the draw of tracks", _I, 0, 2**31 - 1,
                           integer=True)),
    ("auto_calibrate", False, descriptor("set the estimates the target's values contradict "
                                         "on target_node", _B)),
    ("target_node", "/jelly_sim_node", descriptor("the simulator node calibrated", _S,
                                                  read_only=True)),
    ("calibrate_keys", "", descriptor("config keys auto_calibrate may set, comma-separated "
                                      "('' = every estimated key)", _S, read_only=True)),
    ("service_timeout", 5.0, descriptor("wait for a parameter service's answer [s]", _D, 0.1,
                                        600.0)),
)


class _Call(NamedTuple):
    """A parameter service call of a calibration: ``stage`` 'get' (the target's values of
    ``keys``) or 'set' (``moved``, from ``current``)."""

    stage: str
    future: Future
    deadline: float  # [s] monotonic
    fit: WindowFit
    stamp: float  # of the fitted window's newest frame
    keys: list[str]
    current: dict[str, float]
    moved: dict[str, float]


class FitNode(Node):
    """The fit node (see module doc)."""

    def __init__(self, **kwargs: Any) -> None:
        super().__init__(NODE_NAME, **kwargs)
        declare(self, PARAMETERS)
        path = self._p("base_config_file") or None
        try:
            self.base = params.load_config(path)
        except (params.ConfigError, OSError) as err:
            raise StartupError(f"base_config_file {path}: {err}") from None
        self.target = self._p("target_node")
        self.calibrate_keys = [k.strip() for k in self._p("calibrate_keys").split(",")
                               if k.strip()]
        unknown = sorted(set(self.calibrate_keys) - set(params.parameter_table()))
        if unknown:
            raise StartupError(f"calibrate_keys: {', '.join(unknown)} not config keys")
        # A twin that keeps its bell pulse needs the V0 of that pulse: fit the pulse only
        # when calibration may set it.
        self.fit_pulse = not self.calibrate_keys or bool(
            set(self.calibrate_keys) & {"bell.omega", "swimming.jv"})
        self.window = ObservedWindow(self._p("window"))
        self.fluid: tuple[tuple[float, float], float] | None = None  # corner, L of /jelly/tank
        self.tank_error = ""
        self.frames_received = self.malformed = self.empty = 0
        self.last_malformed = ""
        self.fits_done = self.fits_failed = self.fits_skipped = 0
        self.last_fit: WindowFit | None = None
        self.last_fit_error = ""
        self.calibrations = self.applied = self.rejected = self.calibration_failures = 0
        self.last_calibration = ""
        self._due = -math.inf  # stamp at which the last fit fell due
        self._fit: tuple[PoolFuture, float] | None = None  # the running fit, its stamp
        self._call: _Call | None = None
        self._pool = new_worker()

        self.pub_fit = self.create_publisher(JointState, topics.FIT, qos.qos_for(topics.FIT))
        self.pub_events = self.create_publisher(String, topics.TWIN_EVENTS,
                                                qos.qos_for(topics.TWIN_EVENTS))
        self.pub_diag = self.create_publisher(DiagnosticArray, topics.DIAGNOSTICS,
                                              qos.DIAGNOSTICS_QOS)
        self.create_subscription(PointCloud2, topics.OBSERVED_AGENTS, self._on_observed,
                                 qos.SENSOR_QOS)
        self.create_subscription(OccupancyGrid, topics.TANK, self._on_tank, qos.LATCHED_QOS)
        self.parameters = AsyncParameterClient(self, self.target)
        steady = Clock(clock_type=ClockType.STEADY_TIME)
        self.create_timer(POLL, self._poll, clock=steady)
        self.create_timer(1.0, self._publish_diagnostics, clock=steady)
        self.get_logger().info(
            f"fitting {self._p('window'):g} s windows of {topics.OBSERVED_AGENTS} every "
            f"{self._p('fit_period'):g} s; base {path or 'embedded defaults'}; "
            f"auto_calibrate {'on: ' + self.target if self._p('auto_calibrate') else 'off'}")

    def _p(self, name: str) -> Any:
        return self.get_parameter(name).value

    # -- input ------------------------------------------------------------------------------
    def _on_observed(self, msg: PointCloud2) -> None:
        self.frames_received += 1
        try:
            agents = cv.cloud_to_agents(msg)
        except (ValueError, TypeError) as err:
            self.malformed += 1
            self.last_malformed = str(err)
            return
        if not np.isfinite(agents.positions).all(axis=1).any():
            self.empty += 1
            return
        self.window.window = float(self._p("window"))
        self.window.add(cv.stamp_to_sec(msg.header.stamp), agents.ids, agents.positions)
        self._maybe_fit()

    def _on_tank(self, msg: OccupancyGrid) -> None:
        try:
            tank = cv.occupancy_to_tank(msg)
            self.fluid = fluid_box(tank.solid, tank.dx, tank.origin)
            self.tank_error = ""
        except ValueError as err:
            self.tank_error = f"{topics.TANK} unusable: {err}"
            self.get_logger().warning(self.tank_error)

    def _tank(self) -> tuple[tuple[float, float], float] | None:
        """(the origin of tank metres, the tank's inner size L) or None while unknown."""
        size = float(self._p("tank_size"))
        if size > 0:
            return (self.fluid[0] if self.fluid else (0.0, 0.0)), size
        return self.fluid

    # -- fitting ----------------------------------------------------------------------------
    def _maybe_fit(self) -> None:
        w, tank = self.window, self._tank()
        if w.newest < self._due:  # the window started again
            self._due = -math.inf
        if (tank is None or w.n_frames < self._p("min_frames") or w.span < MIN_SECONDS
                or w.newest - self._due < self._p("fit_period")):
            return
        self._due = w.newest
        if self._fit is not None:
            self.fits_skipped += 1
            return
        try:
            tracks = w.tracks(tank[0], source=topics.OBSERVED_AGENTS)
        except ValueError as err:
            self._fit_failed(str(err))
            return
        future = self._pool.submit(fit_window, tracks, tank[1], self.base,
                                   seed=self._p("seed"), n_bootstrap=self._p("n_bootstrap"),
                                   max_animals=self._p("max_animals"),
                                   fit_pulse=self.fit_pulse)
        self._fit = (future, w.newest)

    def _poll(self) -> None:
        if self._fit is not None and self._fit[0].done():
            (future, stamp), self._fit = self._fit, None
            self._fit_done(future, stamp)
        call = self._call
        if call is None:
            return
        if call.future.done():
            self._call = None
            try:
                response = call.future.result()
            except Exception as err:  # noqa: BLE001 - whatever the client raises is reported
                self._calibration_failed(call.stamp, f"{call.stage} parameters: {err}")
                return
            (self._on_current if call.stage == "get" else self._on_set)(call, response)
        elif time.monotonic() > call.deadline:
            call.future.cancel()
            self._call = None
            self._calibration_failed(call.stamp, f"no answer to {call.stage} parameters within "
                                                 f"{self._p('service_timeout'):g} s")

    def _fit_done(self, future: PoolFuture, stamp: float) -> None:
        try:
            fit = future.result()
        except BrokenProcessPool:
            self._pool = new_worker()
            self._fit_failed("the fit's worker process died (a new one is started)")
            return
        except Exception as err:  # noqa: BLE001 - the estimators' errors name the problem
            self._fit_failed(str(err) if isinstance(err, ValueError)
                             else f"{type(err).__name__}: {err}")
            return
        self.fits_done += 1
        self.last_fit, self.last_fit_error = fit, ""
        values: dict[str, float] = {}
        for key, e in fit.estimates.items():
            values.update({key: e.value, f"{key}_lo": e.low, f"{key}_hi": e.high})
        self.pub_fit.publish(reports.metrics_to_msg(values, stamp=stamp))
        found = ", ".join(f"{k} {e.value:.4g} ({e.low:.4g}..{e.high:.4g})"
                          for k, e in fit.estimates.items())
        self.get_logger().info(f"fit of {fit.span:.3g} s ({fit.fps:.3g} fps, N = "
                               f"{fit.animals}) in {fit.wall_time:.1f} s: {found or 'nothing'}")
        if self._p("auto_calibrate"):
            self._calibrate(fit, stamp)

    def _fit_failed(self, reason: str) -> None:
        self.fits_failed += 1
        self.last_fit_error = reason
        self.get_logger().warning(f"fit failed: {reason}")

    # -- calibration ------------------------------------------------------------------------
    def _calibrate(self, fit: WindowFit, stamp: float) -> None:
        keys = [k for k in fit.estimates if not self.calibrate_keys or k in self.calibrate_keys]
        if not keys:
            return
        if self._call is not None:
            self.get_logger().info("the last calibration is still waiting for its answer: "
                                   "none for this fit")
            return
        if not self.parameters.services_are_ready():
            self._calibration_failed(stamp, f"the parameter services of {self.target} are not "
                                            "available")
            return
        self._call = _Call("get", self.parameters.get_parameters(keys), self._deadline(), fit,
                           stamp, keys, {}, {})

    def _deadline(self) -> float:
        return time.monotonic() + float(self._p("service_timeout"))

    def _on_current(self, call: _Call, response: Any) -> None:
        if len(response.values) != len(call.keys):  # rclpy answers nothing if one is missing
            self._calibration_failed(call.stamp, f"{self.target} does not declare every "
                                                 f"estimated key ({', '.join(call.keys)})")
            return
        current = {}
        for key, value in zip(call.keys, response.values):
            v = parameter_value_to_python(value)
            if isinstance(v, (int, float)) and not isinstance(v, bool):
                current[key] = float(v)
        missing = [k for k in call.keys if k not in current]
        if missing:
            self.get_logger().warning(f"{self.target} has no number for {', '.join(missing)}: "
                                      "not calibrated")
        moved = moved_beyond(call.fit.estimates, current)
        if not moved:
            self.last_calibration = (f"at {call.stamp:.3f} s: the estimates hold the target's "
                                     "values")
            return
        update = [Parameter(k, Parameter.Type.DOUBLE, float(v)) for k, v in moved.items()]
        self._call = call._replace(stage="set", future=self.parameters.set_parameters(update),
                                   deadline=self._deadline(), current=current, moved=moved)

    def _on_set(self, call: _Call, response: Any) -> None:
        parts, refused = [], 0
        results = list(response.results)
        for k, (key, value) in enumerate(call.moved.items()):
            e = call.fit.estimates[key]
            change = (f"{key} {call.current[key]:.4g} -> {value:.4g} (interval "
                      f"{e.low:.4g}..{e.high:.4g})")
            if k < len(results) and results[k].successful:
                parts.append(f"{change} set")
            else:
                refused += 1
                reason = results[k].reason if k < len(results) else "no result"
                parts.append(f"{change} refused: {reason}")
        self.calibrations += 1
        self.applied += len(parts) - refused
        self.rejected += refused
        self._event(f"calibration of {self.target} at {call.stamp:.3f} s from "
                    f"{call.fit.span:.3g} s of tracks: " + "; ".join(parts), refused > 0)

    def _calibration_failed(self, stamp: float, reason: str) -> None:
        self.calibration_failures += 1
        self._event(f"calibration of {self.target} at {stamp:.3f} s failed: {reason}", True)

    def _event(self, line: str, warn: bool) -> None:
        self.last_calibration = line
        (self.get_logger().warning if warn else self.get_logger().info)(line)
        self.pub_events.publish(String(data=line))

    # -- diagnostics ------------------------------------------------------------------------
    def _publish_diagnostics(self) -> None:
        w, tank = self.window, self._tank()
        values: dict[str, Any] = {
            "tank_size": tank[1] if tank else "unknown",
            "tank_origin": f"{tank[0][0]:.6g}, {tank[0][1]:.6g}" if tank else "unknown",
            "frames_received": self.frames_received, "frames_in_window": w.n_frames,
            "window_span": w.span, "fps": w.fps, "malformed_frames": self.malformed,
            "empty_frames": self.empty, "window_restarts": w.restarts,
            "repeated_stamps": w.repeated, "duplicate_ids": w.duplicate_ids,
            "fits_done": self.fits_done, "fits_failed": self.fits_failed,
            "fits_skipped": self.fits_skipped, "fit_running": self._fit is not None,
            "calibrating": self._call is not None,
            "auto_calibrate": bool(self._p("auto_calibrate")), "target_node": self.target,
            "calibrate_keys": ", ".join(self.calibrate_keys) or "every estimated key",
            "calibrations": self.calibrations, "parameters_applied": self.applied,
            "parameters_rejected": self.rejected,
            "calibration_failures": self.calibration_failures,
        }
        for key, text in (("last_malformed", self.last_malformed),
                          ("last_fit_error", self.last_fit_error),
                          ("last_calibration", self.last_calibration),
                          ("tank_error", self.tank_error)):
            if text:
                values[key] = text
        fit = self.last_fit
        if fit is not None:
            values.update({"animals": fit.animals, "fitted_animals": fit.fitted_animals,
                           "fit_span": fit.span, "fit_wall_time": fit.wall_time,
                           **fit.quality()})
            values["identified_keys"] = ", ".join(fit.estimates)
            values["not_identified_keys"] = "; ".join(
                f"{k}: {why}" for k, why in fit.not_identified.items())
            values.update({f"estimate {k}": f"{e.value:.6g} ({e.low:.6g}..{e.high:.6g})"
                           for k, e in fit.estimates.items()})
        level = "WARN" if (self.malformed or self.last_fit_error or self.tank_error) else "OK"
        if tank is None:
            message = f"waiting for {topics.TANK} (or tank_size)"
        elif fit is None:
            message = (f"collecting: {w.n_frames} frames, {w.span:.3g} s of the "
                       f"{w.window:g} s window")
        else:
            message = (f"{self.fits_done} fits, the last of {fit.span:.3g} s: "
                       f"{len(fit.estimates)} keys identified, N = {fit.animals}")
        if self.last_fit_error:
            message += f"; last fit failed: {self.last_fit_error}"
        status = reports.diagnostic_status(f"{self.get_name()}: online fit", level, message, values,
                                      hardware_id="jelly_twin")
        self.pub_diag.publish(reports.diagnostic_array([status], stamp=self.get_clock().now()))


def main(args: list[str] | None = None) -> int:
    return spin_until_shutdown(FitNode, args, on_close=lambda node: stop_worker(node._pool),
                               parameters=lambda: PARAMETERS,
                               summary=__doc__.split("\n\n")[0])


if __name__ == "__main__":
    sys.exit(main())
