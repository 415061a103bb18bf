"""`jelly-forecast-node`: ensemble forecasts of the observed swarm, scored against what the
tank then did.

An adapter around ``twin.forecast`` and ``twin.scores``. Every ``forecast_period`` seconds of
tank time (the stamps of the observed frames), the latest observed frame, with headings and
turning rates from the tracks' last ``motion_window`` seconds (``twin.assimilation``), starts
an ensemble forecast ``forecast_horizon`` seconds ahead: ``forecast_members`` runs of the
calibrated twin and as many of the uncalibrated one, beside persistence (the frame itself).
Each ensemble runs in one worker process (spawned, one at a time, at lower priority), so this
node's executor and the simulation's time are never held back; a forecast due while the
worker is busy is skipped and counted. The first observed frame stamped at or after
t0 + horizon is the outcome: its metrics (the same function, tank and R_c as the members')
score the forecast.

Run::

    jelly-forecast-node --ros-args -p config_file:=config/fit_trex_sunbleak.yaml

Positions are in the twin's tank frame (that of /jelly/sim/agents, walls included).

Subscribes
    /jelly/observed/agents (PointCloud2, best effort; stamps = tank time), /jelly/fit
    (JointState of config-key estimates ``swimming.v0``, ``swimming.v0_lo``, ...; with
    ``follow_fit`` the values of model coefficients are applied to the calibrated twin for
    the next forecast; intervals and NaN are ignored).

Publishes
    /jelly/forecast/metrics (JointState, stamp t0 + horizon: ``<metric>``, ``_spread``,
    ``_lo``, ``_hi`` of the calibrated ensemble for R, hex, mean_nearest_distance, mean_cluster_size;
    t0, horizon, members, cluster_radius), /jelly/forecast/density (Image 32FC1, stamp
    t0 + horizon: the calibrated members' mean density [agents/m^2], NaN in walls),
    /jelly/forecast/skill (JointState, stamp t0 + horizon: ``scores.score_forecast`` and t0,
    horizon), /jelly/twin/events (String: "forecast issued ...", "forecast scored ...",
    "forecast failed ..."), /diagnostics (1 Hz wall time: frames received, malformed, empty;
    forecasts issued, published, scored, skipped, failed, dropped; pending; the worker's wall
    and CPU seconds of the last forecast).

Parameters
    ``config_file`` (the calibrated twin, a jelly-sim YAML; '' = the embedded defaults),
    ``baseline_config_file`` (its model coefficients make the uncalibrated twin, in the
    calibrated config's tank; '' = the embedded defaults'), both read-only;
    ``forecast_members`` (8), ``uncalibrated_members`` (0 = as many), ``forecast_horizon``
    [s] (30), ``forecast_period`` [s of tank time between forecast starts] (10),
    ``cluster_radius`` [m] (0 = the fit's rule on the t0 frame), ``seed`` (members: seed ..
    seed + M - 1), ``motion_window`` [s] (1), ``follow_fit`` (true), ``worker_niceness``
    (10, read-only). A frame that cannot be read is counted and skipped, a failed forecast
    logged and counted: neither stops the node. Stamps that go back (a replay looped) start
    the history again; forecasts waiting for their outcome are dropped.
"""

from __future__ import annotations

import math
import sys
from concurrent.futures import Future
from concurrent.futures.process import BrokenProcessPool
from dataclasses import dataclass
from typing import Any

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray
from rcl_interfaces.msg import ParameterType
from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from sensor_msgs.msg import Image, JointState, PointCloud2
from std_msgs.msg import String

from jelly_msgs_py import conversions as cv
from jelly_msgs_py import qos, reports, topics
from jelly_msgs_py.parameters import declare, descriptor
from jelly_msgs_py.processes import new_worker, stop_worker
from jelly_msgs_py.spin import spin_until_shutdown
from jelly_sim_node import params
from jelly_sim_node.ros.parameters import StartupError, is_live
from jelly_sim_node.twin.assimilation import ObservedMotion
from jelly_sim_node.twin.forecast import Forecast, ensemble_forecast, uncalibrated_config
from jelly_sim_node.twin.scores import SCORED, score_forecast

NODE_NAME = "jelly_forecast_node"
POLL_PERIOD = 0.05  # [s] of wall time between looks at the worker
INTERVAL_SUFFIXES = ("_lo", "_hi")


@dataclass
class _Job:
    """A forecast from its issue to its score."""

    t0: float
    horizon: float
    future: Future
    forecast: Forecast | None = None
    outcome: np.ndarray | None = None  # positions of the first frame at t0 + horizon or later
    outcome_time: float = math.nan

    @property
    def valid_at(self) -> float:
        return self.t0 + self.horizon


_S, _D, _I, _B = (ParameterType.PARAMETER_STRING, ParameterType.PARAMETER_DOUBLE,
                  ParameterType.PARAMETER_INTEGER, ParameterType.PARAMETER_BOOL)
#: (name, default, descriptor) of every parameter.
PARAMETERS = (
    ("config_file", "", descriptor(
        "the calibrated twin, a jelly-sim config YAML ('' = embedded defaults)",
        _S, read_only=True)),
    ("baseline_config_file", "", descriptor(
        "config whose model coefficients make the uncalibrated twin, in the "
        "calibrated config's tank ('' = embedded defaults)", _S, read_only=True)),
    ("forecast_members", 8, descriptor(
        "members of the calibrated ensemble", _I, 1, 1000, integer=True)),
    ("uncalibrated_members", 0, descriptor(
        "members of the uncalibrated ensemble (0 = forecast_members)", _I, 0,
        1000, integer=True)),
    ("forecast_horizon", 30.0, descriptor(
        "how far ahead a forecast runs [s]", _D, 1e-3, 1e6)),
    ("forecast_period", 10.0, descriptor(
        "tank time between forecast starts [s]", _D, 1e-3, 1e6)),
    ("cluster_radius", 0.0, descriptor(
        "R_c of the mean cluster size [m]; 0 = the fit's rule on the t0 frame", _D,
        0.0, 1e6)),
    ("seed", 0, descriptor(
        "members' seeds: seed .. seed + members - 1", _I, 0, 2**31 - 1,
        integer=True)),
    ("motion_window", 1.0, descriptor(
        "observed frames headings and turning rates are read from [s]", _D, 1e-3,
        1e3, read_only=True)),
    ("follow_fit", True, descriptor(
        f"apply the estimates on {topics.FIT} to the calibrated twin", _B,
        read_only=True)),
    ("worker_niceness", 10, descriptor(
        "niceness added to the forecast worker process", _I, 0, 19,
        integer=True, read_only=True)),
)


class ForecastNode(Node):
    """The forecast node (see module doc)."""

    def __init__(self, **kwargs: Any) -> None:
        super().__init__(NODE_NAME, **kwargs)
        declare(self, PARAMETERS)
        get = lambda name: self.get_parameter(name).value
        self.cfg = self._load("config_file")
        self.base = self._load("baseline_config_file")
        self.motion = ObservedMotion(float(get("motion_window")))
        self.table = params.parameter_table()

        self.jobs: list[_Job] = []
        self._next_due: float | None = None
        self._last_stamp = -math.inf
        self.counts = dict.fromkeys(
            ("frames_received", "frames_malformed", "frames_empty", "forecasts_issued",
             "forecasts_published", "forecasts_scored", "forecasts_skipped_busy",
             "forecasts_failed", "forecasts_dropped", "fit_updates", "fit_rejected"), 0)
        self.worker_wall_s = self.worker_cpu_s = math.nan
        self.last_error = ""
        self._executor = self._new_worker()

        self.pub_metrics = self._publisher(JointState, topics.FORECAST_METRICS)
        self.pub_density = self._publisher(Image, topics.FORECAST_DENSITY)
        self.pub_skill = self._publisher(JointState, topics.FORECAST_SKILL)
        self.pub_events = self._publisher(String, topics.TWIN_EVENTS)
        self.pub_diag = self._publisher(DiagnosticArray, topics.DIAGNOSTICS)
        self.create_subscription(PointCloud2, topics.OBSERVED_AGENTS, self._on_observed,
                                 qos.qos_for(topics.OBSERVED_AGENTS))
        if bool(get("follow_fit")):
            self.create_subscription(JointState, topics.FIT, self._on_fit,
                                     qos.qos_for(topics.FIT))
        steady = Clock(clock_type=ClockType.STEADY_TIME)
        self.create_timer(POLL_PERIOD, self._poll_worker, clock=steady)
        self.create_timer(1.0, self._publish_diagnostics, clock=steady)
        self.get_logger().info(
            f"forecasts of {topics.OBSERVED_AGENTS}: {get('forecast_members')} members "
            f"{get('forecast_horizon'):g} s ahead every {get('forecast_period'):g} s, "
            f"{self.cfg.tank.size:g} m tank ({self.cfg.tank.cells} cells)")

    # -- parameters -------------------------------------------------------------------------
    def _load(self, name: str) -> params.Config:
        path = self.get_parameter(name).value or None
        try:
            return params.load_config(path)
        except (params.ConfigError, OSError) as err:
            raise StartupError(f"{name} {path}: {err}") from None

    def _new_worker(self):
        return new_worker(int(self.get_parameter("worker_niceness").value))

    def _publisher(self, msg_type: Any, topic: str):
        return self.create_publisher(msg_type, topic, qos.qos_for(topic))

    # -- frames -----------------------------------------------------------------------------
    def _on_observed(self, msg: PointCloud2) -> None:
        c = self.counts
        c["frames_received"] += 1
        try:
            agents = cv.cloud_to_agents(msg)
        except ValueError as err:
            c["frames_malformed"] += 1
            self._error(f"{topics.OBSERVED_AGENTS}: {err}")
            return
        if not np.isfinite(agents.positions).all(axis=1).any():
            c["frames_empty"] += 1
            return
        t = cv.stamp_to_sec(msg.header.stamp)
        if t < self._last_stamp:  # a replay looped: a new history
            waiting = [j for j in self.jobs if j.outcome is None]
            c["forecasts_dropped"] += len(waiting)
            self.jobs = [j for j in self.jobs if j.outcome is not None]
            self._next_due = None
        self._last_stamp = t
        self.motion.add(t, agents.ids, agents.positions)
        for job in self.jobs:
            if job.outcome is None and t >= job.valid_at - 1e-9:
                job.outcome, job.outcome_time = agents.positions.copy(), t
        self._score_ready()
        if self._next_due is None:
            self._next_due = t + self.motion.window  # headings need the window's frames
        if t >= self._next_due - 1e-9:
            self._next_due = t + float(self.get_parameter("forecast_period").value)
            if any(not j.future.done() for j in self.jobs):
                c["forecasts_skipped_busy"] += 1
            else:
                self._issue(t, agents)

    def _issue(self, t0: float, agents: cv.AgentArrays) -> None:
        get = lambda name: self.get_parameter(name).value
        members = int(get("forecast_members"))
        uncalibrated = int(get("uncalibrated_members")) or members
        horizon = float(get("forecast_horizon"))
        motion = self.motion.motion(agents.ids)
        try:
            baseline = uncalibrated_config(self.cfg, self.base)
            future = self._executor.submit(
                ensemble_forecast, self.cfg, baseline, agents.positions, motion.theta,
                motion.turning_rate, horizon=horizon, members=members, seed=int(get("seed")),
                cluster_radius=float(get("cluster_radius")), t0=t0,
                uncalibrated_members=uncalibrated)
        except (params.ConfigError, ValueError, RuntimeError) as err:
            self._failed(t0, err)
            return
        self.jobs.append(_Job(t0, horizon, future))
        self.counts["forecasts_issued"] += 1
        n = int(np.isfinite(agents.positions).all(axis=1).sum())
        self._event(f"forecast issued at t0 = {t0:.3f} s for t = {t0 + horizon:.3f} s: "
                    f"{members} calibrated + {uncalibrated} uncalibrated members of {n} agents "
                    f"({int(np.isfinite(motion.theta).sum())} headings from motion)")

    # -- the worker -------------------------------------------------------------------------
    def _poll_worker(self) -> None:
        for job in [j for j in self.jobs if j.forecast is None and j.future.done()]:
            try:
                job.forecast = job.future.result()
            except Exception as err:  # noqa: BLE001 - whatever the worker raised is counted
                self.jobs.remove(job)
                self._failed(job.t0, err)
                continue
            self._publish_forecast(job.forecast)
        self._score_ready()

    def _publish_forecast(self, forecast: Forecast) -> None:
        stamp = cv.to_stamp(forecast.valid_at)
        self.pub_metrics.publish(reports.metrics_to_msg(forecast.published(), stamp=stamp))
        self.pub_density.publish(cv.grid_to_image(forecast.calibrated.mean_density,
                                                  stamp=stamp))
        self.counts["forecasts_published"] += 1
        self.worker_wall_s, self.worker_cpu_s = forecast.wall_seconds, forecast.cpu_seconds

    def _score_ready(self) -> None:
        for job in [j for j in self.jobs if j.forecast is not None and j.outcome is not None]:
            self.jobs.remove(job)
            f = job.forecast
            try:
                scores = score_forecast(f, f.metrics_of(job.outcome))
            except ValueError as err:
                self._failed(job.t0, err)
                continue
            self.pub_skill.publish(reports.metrics_to_msg(
                scores | {"t0": f.t0, "horizon": f.horizon}, stamp=cv.to_stamp(f.valid_at)))
            self.counts["forecasts_scored"] += 1
            self._event(f"forecast scored at t = {job.outcome_time:.3f} s (t0 = {f.t0:.3f} s, "
                        f"{f.horizon:g} s ahead): skill vs persistence "
                        f"{_skills(scores, 'persistence')}; vs uncalibrated "
                        f"{_skills(scores, 'uncalibrated')}")

    def _failed(self, t0: float, err: BaseException) -> None:
        self.counts["forecasts_failed"] += 1
        if isinstance(err, BrokenProcessPool):  # the worker died: the next forecast gets a new one
            stop_worker(self._executor)
            self._executor = self._new_worker()
        text = f"forecast failed at t0 = {t0:.3f} s: {type(err).__name__}: {err}"
        self._error(text)
        self._event(" ".join(text.split()))

    # -- the fit ----------------------------------------------------------------------------
    def _on_fit(self, msg: JointState) -> None:
        try:
            values = reports.msg_to_metrics(msg)
            updates = {k: v for k, v in values.items()
                       if k in self.table and is_live(k) and math.isfinite(v)}
            if updates:
                self.cfg = self.cfg.updated(updates)
                self.counts["fit_updates"] += 1
        except (ValueError, params.ConfigError) as err:
            self.counts["fit_rejected"] += 1
            self._error(f"{topics.FIT}: {err}")

    # -- reporting --------------------------------------------------------------------------
    def _event(self, line: str) -> None:
        self.pub_events.publish(reports.event_to_msg(line))

    def _error(self, text: str) -> None:
        self.last_error = text
        self.get_logger().warning(text)

    def _publish_diagnostics(self) -> None:
        c = self.counts
        level, message = "OK", f"{c['forecasts_scored']} forecasts scored"
        if c["forecasts_failed"] or c["frames_malformed"]:
            level, message = "WARN", f"{message}; last error: {self.last_error}"
        elif c["frames_received"] == 0:
            message = f"no frame received on {topics.OBSERVED_AGENTS} yet"
        values = {**c, "pending": len(self.jobs),
                  "worker_busy": any(not j.future.done() for j in self.jobs),
                  "worker_wall_s": self.worker_wall_s, "worker_cpu_s": self.worker_cpu_s,
                  "last_stamp": self._last_stamp if math.isfinite(self._last_stamp)
                  else math.nan,
                  "next_due": math.nan if self._next_due is None else self._next_due,
                  "swimming.v0": self.cfg.swimming.v0, "noise.d_theta": self.cfg.noise.d_theta,
                  "last_error": self.last_error}
        status = reports.diagnostic_status(f"{self.get_name()}: forecasts", level, message, values,
                                      hardware_id="jelly_twin")
        self.pub_diag.publish(reports.diagnostic_array([status], stamp=self.get_clock().now()))

def _skills(scores: dict[str, float], reference: str) -> str:
    return ", ".join(f"{m} {scores[f'{m}_skill_{reference}']:+.2f}" for m in SCORED)


def main(args: list[str] | None = None) -> int:
    return spin_until_shutdown(ForecastNode, args,
                               on_close=lambda node: stop_worker(node._executor),
                               parameters=lambda: PARAMETERS,
                               summary=__doc__.split("\n\n")[0])


if __name__ == "__main__":
    sys.exit(main())
