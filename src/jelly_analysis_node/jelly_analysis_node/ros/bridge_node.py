"""`jelly-bridge-node`: tracked real animals in, ``/jelly/observed/agents`` out, in the format
of ``/jelly/sim/agents`` (PointCloud2 x, y, z, theta, bell_phase, id; theta and bell_phase NaN
when unknown) and tank metres, plus ``/jelly/observed/poses`` for viewers.

An adapter around :mod:`.tracking` (the readers, their QA counts and the calibration). Two
sources:

- **A tracking file** (``source``: a TRex folder/glob/.npz, an idtracker.ai
  ``trajectories.npy``, a FastTrack ``tracking.txt``, a SLEAP analysis ``.h5``, a plain CSV
  ``frame,id,x,y``, a MOT-style text, or a rosbag2 bag (folder or ``.mcap``: its
  ``/jelly/observed/agents``, or ``bag_topic``, any PointCloud2/PoseArray topic; see
  :mod:`.bag_source`); ``format`` forces one), replayed at its frame rate
  times ``replay_speed`` on the node's clock (so with ``use_sim_time`` the replay follows the
  simulation's /clock), or as fast as possible (``replay_speed`` 0). Each message holds every
  identity of the recording in a fixed order, with NaN for the ones not seen in that frame:
  gaps stay visible. Stamps: the start of the replay plus the file time over
  ``replay_speed``; as fast as possible, the file time itself (frame / fps).
- **A live tracker** (``source`` empty): a PoseArray on ``/jelly/tracker/poses`` or a
  PointCloud2 (fields x, y, optional id) on ``/jelly/tracker/points`` (remap them to the
  tracker's topics), passed on with their stamps.

Calibration (tracker units to tank metres): ``calibration_file`` (YAML, see
``tracking.Calibration``: scale and offset with optional y flip, or a 3x3 homography); or,
for a recording of unknown scale, ``fit_tank_size`` > 0: a uniform scale and offset that fit
the recording's extent into the tank with ``fit_margin`` metres to spare (y flipped when
``fit_flip_y``, image coordinates). Without either, positions pass through unchanged (and
every /diagnostics status says so). A ``calibration_file`` that cannot be used is an ERROR
status and nothing is published until it can (it is read again every second).

Nothing is dropped silently and bad data never stops the node: NaN and inf points, points with
one coordinate missing, malformed rows (with line numbers), duplicate rows, ignored rows,
suspected id switches, points outside the tank and points in wall cells (once /jelly/tank is
known) are counted and reported on /diagnostics (1 Hz); inf becomes NaN on the wire, and so
does a point too large for its float32 (counted as ``float32_overflow``). A file
that cannot be read at all is an ERROR status with the reason, and the node keeps running.
Live messages that cannot be read are counted as malformed.

Bounded work and memory: a file whose table would exceed the readers' ``MAX_TABLE_BYTES`` is
refused (an ERROR status; so is one that runs out of memory); a live message with more than
``max_points`` points is dropped unread and counted (``oversized_messages``); the last
position of each live identity (for the id-switch count) is forgotten when the identity has
not been seen for ``live_id_timeout`` seconds of message stamps, and at most ``max_live_ids``
identities are kept (the longest unseen go first; counted as ``ids_expired``).

Parameters: ``source``, ``format``, ``bag_topic``, ``fps`` (0 = the file's; a file without one is replayed at
``default_fps`` with a warning), ``calibration_file``, ``fit_tank_size``, ``fit_margin``,
``fit_flip_y``, ``tank_size`` (for the outside count; 0 = the calibration's, else
/jelly/tank), ``replay_speed`` (1), ``loop`` (false), ``frame_step`` (publish every k-th frame,
1), ``wait_for_subscribers`` (start the replay 0.5 s after this many subscribers listen, 0),
``publish_poses`` (true), reader options ``trex_position``, ``fasttrack_part``,
``sleap_node``, ``mot_min_conf``, ``jump_factor``; live: ``live_heading`` (take the PoseArray
yaw as theta, false), ``live_jump_threshold`` [m per frame] (0 = ``jump_factor`` x the median
step seen so far), ``live_id_timeout`` [s] (5), ``max_live_ids`` (10000), ``max_points``
(100000).
"""

from __future__ import annotations

import sys
import time
import traceback
from collections import deque
from pathlib import Path
from typing import Any

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import PoseArray
from nav_msgs.msg import OccupancyGrid
from rcl_interfaces.msg import ParameterDescriptor, ParameterType
from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from sensor_msgs.msg import PointCloud2

from jelly_analysis_node.ros import bag_source
from jelly_analysis_node.tracking import (
    Calibration,
    CalibrationError,
    TrackingFileError,
    Tracks,
    count_outside,
    detect_format,
    load_tracks,
)
from jelly_msgs_py import conversions as cv
from jelly_msgs_py import qos, reports, topics
from jelly_msgs_py.parameters import declare, descriptor
from jelly_msgs_py.spin import spin_until_shutdown

NODE_NAME = "jelly_bridge_node"
TICK = 0.005  # [s] wall time between replay checks
MAX_BURST = 8  # frames published per tick when replaying on a clock before skipping ahead
FAST_BURST = 50  # frames per tick as fast as possible
# [s] wall time between the subscribers of wait_for_subscribers appearing and the first frame:
# discovery runs both ways, and a writer can match a reader before that reader has matched
# the writer; best-effort samples sent in between are lost (a short file could vanish whole).
SUBSCRIBER_SETTLE = 0.5


def _d(description: str, type_: int, lo: float | None = None, hi: float | None = None,
       integer: bool = False) -> ParameterDescriptor:
    # The bridge's parameters are read once, at start: read-only.
    return descriptor(description, type_, lo, hi, integer=integer, read_only=True)


_S, _D, _I, _B = (ParameterType.PARAMETER_STRING, ParameterType.PARAMETER_DOUBLE,
                  ParameterType.PARAMETER_INTEGER, ParameterType.PARAMETER_BOOL)
#: (name, default, descriptor) of every parameter (all read-only: set them at start-up).
PARAMETERS = (
    ("source", "", _d("tracking file/folder/glob or rosbag2 bag to replay; '' = live topics",
                      _S)),
    ("format", "", _d("trex, idtracker, fasttrack, sleap, csv, mot, rosbag; '' = detect",
                      _S)),
    ("bag_topic", "", _d("rosbag source: the PointCloud2/PoseArray topic; '' = "
                         "/jelly/observed/agents, else the bag's only one", _S)),
    ("fps", 0.0, _d("frame rate [Hz]; 0 = the file's", _D, 0.0, 1e6)),
    ("default_fps", 25.0, _d("frame rate assumed for files without one [Hz]", _D,
                             1e-6, 1e6)),
    ("calibration_file", "", _d("calibration YAML (tracker units -> tank m)", _S)),
    ("fit_tank_size", 0.0, _d("> 0: fit the recording's extent into a tank of this "
                              "edge [m] (uniform scale + offset)", _D, 0.0, 1e9)),
    ("fit_margin", 1.0, _d("free border kept by fit_tank_size [m]", _D, 0.0, 1e9)),
    ("fit_flip_y", True, _d("fit_tank_size: flip y (image coordinates)", _B)),
    ("tank_size", 0.0, _d("tank edge [m] for the outside count; 0 = calibration's, "
                          "else /jelly/tank", _D, 0.0, 1e9)),
    ("replay_speed", 1.0, _d("replay rate x the frame rate, on the node clock; 0 = as "
                             "fast as possible", _D, 0.0, 1e6)),
    ("loop", False, _d("start again at the end of the file", _B)),
    ("frame_step", 1, _d("publish every k-th frame", _I, 1, 1_000_000, integer=True)),
    ("wait_for_subscribers", 0, _d("start the replay 0.5 s after this many subscribers "
                                   "listen to /jelly/observed/agents", _I, 0, 1000,
                                   integer=True)),
    ("publish_poses", True, _d("also publish /jelly/observed/poses", _B)),
    ("trex_position", "auto", _d("TRex position keys: auto, wcentroid, head, "
                                 "pcentroid, centroid", _S)),
    ("fasttrack_part", "body", _d("FastTrack part: body, head, tail", _S)),
    ("sleap_node", "centroid", _d("SLEAP node name or 'centroid'", _S)),
    ("mot_min_conf", -1.0, _d("MOT: ignore rows below this confidence; < 0 = keep "
                              "all", _D, -1.0, 1e9)),
    ("jump_factor", 10.0, _d("id-switch heuristic: step > factor x median step", _D,
                             1e-6, 1e9)),
    ("live_heading", False, _d("live PoseArray: take the yaw as heading", _B)),
    ("live_jump_threshold", 0.0, _d("live id-switch threshold [m per frame]; 0 = "
                                    "jump_factor x median step", _D, 0.0, 1e9)),
    ("live_id_timeout", 5.0, _d("forget a live identity unseen this long [s of stamps]", _D,
                                1e-6, 1e9)),
    ("max_live_ids", 10000, _d("most live identities remembered", _I, 1, 10_000_000,
                               integer=True)),
    ("max_points", 100000, _d("live messages with more points are dropped, counted", _I, 1,
                              100_000_000, integer=True)),
)


class _LiveCounters:
    def __init__(self) -> None:
        self.messages = self.malformed = self.points = self.nan_points = self.inf_points = 0
        self.partial_points = self.duplicate_ids = self.id_switches = self.outside_tank = 0
        self.in_walls = self.held_back = self.oversized_messages = self.ids_expired = 0
        self.last_error = ""


class BridgeNode(Node):
    """The bridge node (see module doc)."""

    def __init__(self, **kwargs: Any) -> None:
        super().__init__(NODE_NAME, **kwargs)
        self.p = declare(self, PARAMETERS)

        self.pub_agents = self.create_publisher(PointCloud2, topics.OBSERVED_AGENTS,
                                                qos.SENSOR_QOS)
        self.pub_poses = self.create_publisher(PoseArray, topics.OBSERVED_POSES,
                                               qos.SENSOR_QOS)
        self.pub_diag = self.create_publisher(DiagnosticArray, topics.DIAGNOSTICS,
                                              qos.DIAGNOSTICS_QOS)
        self.create_subscription(OccupancyGrid, topics.TANK, self._on_tank, qos.LATCHED_QOS)

        self.error = ""
        self.calibration_error = ""
        self.float32_overflow = 0  # points too large for the wire's float32: sent as NaN
        self.notes: list[str] = []
        self.tracks: Tracks | None = None
        self.calibration: Calibration | None = None
        self.tank_geometry: cv.TankMap | None = None
        self.tank_size: float | None = self.p["tank_size"] or None
        self.in_walls: int | None = None
        self.live = _LiveCounters()
        # id -> (last position, stamp [s]), in the order last seen (oldest first)
        self._live_last: dict[int, tuple[np.ndarray, float]] = {}
        self._live_steps: deque[float] = deque(maxlen=2000)
        # replay state
        self.frame_index = 0
        self.frames_published = 0
        self.frames_late_skipped = 0
        self.loops = 0
        self.finished = False
        self._start_clock: int | None = None  # [ns] node clock at the replay's start
        self._subscribed_since: float | None = None  # [s] monotonic, wait_for_subscribers met
        self._loop_offset = 0.0

        steady = Clock(clock_type=ClockType.STEADY_TIME)
        if self._load_calibration() and self.p["source"]:
            self._load_file()
        if self.p["source"]:
            self.create_timer(TICK, self._guarded(self._tick), clock=steady)
        else:
            self.create_subscription(PoseArray, topics.TRACKER_POSES,
                                     self._guarded(lambda m: self._on_live(m, "poses")),
                                     qos.SENSOR_QOS)
            self.create_subscription(PointCloud2, topics.TRACKER_POINTS,
                                     self._guarded(lambda m: self._on_live(m, "points")),
                                     qos.SENSOR_QOS)
            self.get_logger().info(f"live: relaying {topics.TRACKER_POSES} and "
                                   f"{topics.TRACKER_POINTS} to {topics.OBSERVED_AGENTS}")
        self.create_timer(1.0, self._guarded(self._publish_diagnostics), clock=steady)

    def _guarded(self, fn):
        """Run a callback; an unexpected exception is reported, never fatal."""
        def wrapper(*args):
            try:
                fn(*args)
            except Exception as err:  # noqa: BLE001 - the node must keep running and report
                self.error = f"internal error: {type(err).__name__}: {err}"
                self.get_logger().error(f"{self.error}\n{traceback.format_exc()}")
        return wrapper

    # -- set-up -----------------------------------------------------------------------------
    def _load_calibration(self) -> bool:
        """Read ``calibration_file``; False (and nothing is published) while it cannot be
        used: the node tries again every second."""
        path = self.p["calibration_file"]
        if not path:
            return True
        try:
            self.calibration = Calibration.from_yaml(path)
        except CalibrationError as err:
            error = f"calibration: {err}; nothing is published until it is valid"
            if error != self.calibration_error:
                self.get_logger().error(error)
            self.calibration_error = error
            return False
        if self.calibration_error:
            self.get_logger().info(f"calibration {path} now valid")
        self.calibration_error = ""
        if self.tank_size is None and self.calibration.tank_size is not None:
            ts = self.calibration.tank_size
            self.tank_size = float(ts if np.ndim(ts) == 0 else max(ts))
        return True

    def _reader_options(self, fmt: str) -> dict[str, Any]:
        if fmt == "trex":
            return {"position": self.p["trex_position"]}
        if fmt == "fasttrack":
            return {"part": self.p["fasttrack_part"]}
        if fmt == "sleap":
            node = self.p["sleap_node"]
            return {"node": int(node) if node.isdigit() else node}
        if fmt == "mot" and self.p["mot_min_conf"] >= 0:
            return {"min_conf": self.p["mot_min_conf"]}
        return {}

    def _load_file(self) -> None:
        source = self.p["source"]
        try:
            fmt = self.p["format"] or (bag_source.FORMAT if bag_source.is_bag(source)
                                       else detect_format(source))
            if fmt == bag_source.FORMAT:
                tracks = bag_source.load_bag_tracks(source, self.p["bag_topic"],
                                                    fps=self.p["fps"] or None,
                                                    jump_factor=self.p["jump_factor"])
            else:
                tracks = load_tracks(source, fmt, fps=self.p["fps"] or None,
                                     jump_factor=self.p["jump_factor"],
                                     **self._reader_options(fmt))
            if self.p["fit_tank_size"] > 0:
                if self.calibration is not None:
                    self.notes.append("fit_tank_size given: calibration_file ignored")
                self.calibration = Calibration.fit_extent(
                    tracks, self.p["fit_tank_size"], margin=self.p["fit_margin"],
                    flip_y=self.p["fit_flip_y"],
                    description=f"fitted to a {self.p['fit_tank_size']:g} m tank")
                self.tank_size = self.tank_size or float(self.p["fit_tank_size"])
            if self.calibration is not None:
                tracks = tracks.calibrated(self.calibration, self.tank_size)
            elif self.tank_size is not None:
                tracks.qa.outside_tank = count_outside(tracks.positions, self.tank_size)
            self._fit_float32(tracks.positions)
        except (TrackingFileError, CalibrationError, ValueError, OSError, ImportError,
                MemoryError) as err:
            self.error = f"cannot read {source}: {err}"
            self.get_logger().error(self.error)
            return
        if tracks.n_ids and (tracks.ids.min() < 0 or tracks.ids.max() >= 2**32):
            self.error = f"{source}: ids outside [0, 2**32) cannot be published"
            self.get_logger().error(self.error)
            return
        self.tracks = tracks
        self._times = self._replay_times(tracks)
        self._indices = np.arange(0, tracks.n_frames, int(self.p["frame_step"]))
        self._ids = tracks.ids.astype(np.uint32)
        self.get_logger().info(
            f"{tracks.format} {source}: {tracks.n_frames} frames x {tracks.n_ids} ids at "
            f"{self._fps:g} fps, {tracks.qa.problems} problem rows/points (see /diagnostics)")

    def _replay_times(self, tracks: Tracks) -> np.ndarray:
        if tracks.fps is not None and np.isfinite(tracks.time).all():
            self._fps = float(tracks.fps)
            return np.asarray(tracks.time, dtype=np.float64)
        self._fps = float(self.p["default_fps"])
        self.notes.append(f"no frame rate in the file: replayed at {self._fps:g} fps "
                          "(set fps)")
        return tracks.frames.astype(np.float64) / self._fps

    def _on_tank(self, msg: OccupancyGrid) -> None:
        try:
            geo = cv.occupancy_to_tank(msg)
        except ValueError as err:
            self.notes.append(f"{topics.TANK} unreadable: {err}")
            return
        self.tank_geometry = geo
        if self.tank_size is None:
            self.tank_size = geo.edge
            if self.tracks is not None:
                self.tracks.qa.outside_tank = count_outside(self.tracks.positions,
                                                            self.tank_size)
        if self.tracks is not None:
            self.in_walls = int(self._in_walls(self.tracks.positions.reshape(-1, 2)).sum())

    def _in_walls(self, p: np.ndarray) -> np.ndarray:
        """(M,) True for finite points inside the tank that lie in a solid cell."""
        geo = self.tank_geometry
        if geo is None:
            return np.zeros(p.shape[0], dtype=bool)
        ny, nx = geo.solid.shape
        fin = np.isfinite(p).all(axis=1)
        i = np.floor((np.where(fin, p[:, 0], 0.0) - geo.origin[0]) / geo.dx).astype(np.int64)
        j = np.floor((np.where(fin, p[:, 1], 0.0) - geo.origin[1]) / geo.dx).astype(np.int64)
        inside = fin & (i >= 0) & (i < nx) & (j >= 0) & (j < ny)
        out = np.zeros(p.shape[0], dtype=bool)
        out[inside] = geo.solid[j[inside], i[inside]]
        return out

    # -- replay -----------------------------------------------------------------------------
    def _fit_float32(self, xy: np.ndarray) -> None:
        """Points (..., 2) too large for the wire's float32 become NaN, counted."""
        over = cv.float32_overflow(xy).any(axis=-1)
        self.float32_overflow += int(over.sum())
        xy[over] = np.nan

    def _publish_frame(self, k: int, stamp: float) -> None:
        """Frame ``k``; ``stamp`` in seconds (float) or nanoseconds (int)."""
        p = self.tracks.positions[k]
        self.pub_agents.publish(cv.agents_to_cloud(p, ids=self._ids, stamp=stamp))
        if self.p["publish_poses"]:
            ok = np.isfinite(p).all(axis=1)
            self.pub_poses.publish(cv.posearray_bytes(p[ok], stamp=stamp))
        self.frames_published += 1

    def _tick(self) -> None:
        if self.tracks is None or self.finished:
            return
        wanted = self.p["wait_for_subscribers"]
        if wanted > 0:
            if self.pub_agents.get_subscription_count() < wanted:
                self._subscribed_since = None
                return
            if self._subscribed_since is None:
                self._subscribed_since = time.monotonic()
            if time.monotonic() - self._subscribed_since < SUBSCRIBER_SETTLE:
                return
        idx, times, speed = self._indices, self._times, float(self.p["replay_speed"])
        if speed == 0:
            for _ in range(FAST_BURST):
                if not self._advance_index():
                    return
                k = idx[self.frame_index]
                self._publish_frame(k, self._loop_offset + times[k])
                self.frame_index += 1
            return
        now = self.get_clock().now().nanoseconds  # integer ns: exact stamps far from 0
        if now <= 0:
            return  # use_sim_time and no /clock yet
        t0 = times[idx[0]]
        if self._start_clock is None or now < self._start_clock:
            self._start_clock = now  # first tick, or the clock went back: start again
            self.frame_index, self._loop_offset = 0, 0.0
        due = []
        while True:
            if not self._advance_index():
                break
            k = idx[self.frame_index]
            at = self._start_clock + round((self._loop_offset + times[k] - t0) / speed * 1e9)
            if at > now:
                break
            due.append((k, at))
            self.frame_index += 1
        if len(due) > MAX_BURST:  # fell behind the clock: publish the newest, count the rest
            self.frames_late_skipped += len(due) - MAX_BURST
            due = due[-MAX_BURST:]
        for k, at in due:
            self._publish_frame(k, int(at))

    def _advance_index(self) -> bool:
        """False at the end of the file (or wraps around when looping)."""
        if self.frame_index < self._indices.size:
            return True
        if not self.p["loop"]:
            if not self.finished:
                self.finished = True
                self.get_logger().info(f"replay finished: {self.frames_published} frames")
            return False
        times = self._times
        span = times[self._indices[-1]] - times[self._indices[0]] + self.p["frame_step"] / \
            self._fps
        self._loop_offset += span
        self.frame_index = 0
        self.loops += 1
        return True

    # -- live -------------------------------------------------------------------------------
    def _on_live(self, msg: Any, kind: str) -> None:
        c = self.live
        c.messages += 1
        if self.calibration_error:
            c.held_back += 1
            return
        n = len(msg.poses) if kind == "poses" else msg.width * msg.height
        if n > self.p["max_points"]:
            c.oversized_messages += 1
            c.last_error = f"{kind}: {n} points > max_points {self.p['max_points']}; dropped"
            return
        try:
            if kind == "points":
                a = cv.cloud_to_agents(msg)
                theta = a.theta
            else:
                a = cv.posearray_to_agents(msg)
                theta = a.theta if self.p["live_heading"] else np.full(len(a.ids), np.nan)
        except ValueError as err:
            c.malformed += 1
            c.last_error = f"{kind}: {err}"
            return
        xy = np.array(a.positions, dtype=np.float64)
        fin = np.isfinite(xy)
        inf = np.isinf(xy).any(axis=1)
        c.points += xy.shape[0]
        c.inf_points += int(inf.sum())
        c.nan_points += int((np.isnan(xy).any(axis=1) & ~inf).sum())
        c.partial_points += int((fin.any(axis=1) & ~fin.all(axis=1)).sum())
        xy[~fin.all(axis=1)] = np.nan
        if self.calibration is not None:
            xy = self.calibration.apply(xy)
            xy[~np.isfinite(xy).all(axis=1)] = np.nan
        self._fit_float32(xy)
        ids = a.ids
        unique, first = np.unique(ids, return_index=True)
        if unique.size != ids.size:
            c.duplicate_ids += int(ids.size - unique.size)
        if self.tank_size is not None:
            ok = np.isfinite(xy).all(axis=1)
            c.outside_tank += int((ok & ((xy < 0) | (xy > self.tank_size)).any(axis=1)).sum())
        c.in_walls += int(self._in_walls(xy).sum())
        stamp = msg.header.stamp
        if stamp.sec == 0 and stamp.nanosec == 0:
            stamp = self.get_clock().now().to_msg()
        self._count_live_switches(ids[first], xy[first], stamp.sec + 1e-9 * stamp.nanosec)
        self.pub_agents.publish(cv.agents_to_cloud(xy, theta, None, ids, stamp=stamp))
        if self.p["publish_poses"]:
            ok = np.isfinite(xy).all(axis=1)
            th = theta[ok] if self.p["live_heading"] or kind == "points" else None
            self.pub_poses.publish(cv.posearray_bytes(xy[ok], th, stamp=stamp))

    def _count_live_switches(self, ids: np.ndarray, xy: np.ndarray, now: float) -> None:
        steps = []
        last_seen = self._live_last
        for ident, p in zip(ids.tolist(), xy):
            if not np.isfinite(p).all():
                continue
            last = last_seen.pop(ident, None)  # re-inserted last: the dict stays oldest first
            if last is not None:
                steps.append(float(np.hypot(*(p - last[0]))))
            last_seen[ident] = (p, now)
        self._expire_live_ids(now)
        if not steps:
            return
        threshold = self.p["live_jump_threshold"]
        if threshold <= 0 and len(self._live_steps) >= 20:
            moving = [s for s in self._live_steps if s > 0]
            threshold = self.p["jump_factor"] * float(np.median(moving)) if moving else 0.0
        if threshold > 0:
            self.live.id_switches += sum(s > threshold for s in steps)
        self._live_steps.extend(steps)

    def _expire_live_ids(self, now: float) -> None:
        """Forgets the identities unseen for live_id_timeout and those beyond max_live_ids."""
        last_seen, timeout = self._live_last, self.p["live_id_timeout"]
        while last_seen:
            oldest = next(iter(last_seen))
            if (last_seen[oldest][1] >= now - timeout
                    and len(last_seen) <= self.p["max_live_ids"]):
                break
            del last_seen[oldest]
            self.live.ids_expired += 1

    # -- diagnostics ------------------------------------------------------------------------
    def _publish_diagnostics(self) -> None:
        if self.calibration_error and self._load_calibration() and self.p["source"]:
            self._load_file()
        values: dict[str, Any] = {}
        if self.p["source"]:
            name = f"{self.get_name()}: {Path(self.p['source']).name or self.p['source']}"
            if self.tracks is not None:
                qa = self.tracks.qa
                values.update(qa.summary())
                values["in_wall_cells"] = "unknown (no /jelly/tank)" if self.in_walls is None \
                    else self.in_walls
                values.update({
                    "fps": self._fps, "frame_step": self.p["frame_step"],
                    "replay_speed": self.p["replay_speed"],
                    "frames_published": self.frames_published,
                    "frames_late_skipped": self.frames_late_skipped, "loops": self.loops,
                    "finished": self.finished,
                    "calibration": self.calibration.kind if self.calibration else "none",
                    "tank_size": self.tank_size if self.tank_size is not None else "unknown"})
                for title, ex in (("malformed", qa.malformed_examples),
                                  ("duplicate", qa.duplicate_examples),
                                  ("ignored", qa.ignored_examples)):
                    if ex:
                        values[f"{title}_examples"] = "; ".join(
                            f"{Path(e.file).name}:{e.line}: {e.reason}" for e in ex[:5])
                values["float32_overflow"] = self.float32_overflow
                problems = qa.problems + (self.in_walls or 0) + self.float32_overflow
                level = "WARN" if problems else "OK"
                message = (f"{'finished' if self.finished else 'replaying'}: "
                           f"{self.frames_published} frames published; {problems} problem "
                           f"points/rows, {qa.missing_points} missing points")
            else:
                level, message = "ERROR", self.error or "not loaded"
        else:
            name = f"{self.get_name()}: live"
            c = self.live
            values = {k: v for k, v in vars(c).items()}
            values["calibration"] = self.calibration.kind if self.calibration else "none"
            values["float32_overflow"] = self.float32_overflow
            values["live_ids"] = len(self._live_last)
            problems = (c.oversized_messages + c.malformed + c.inf_points + c.partial_points + c.duplicate_ids
                        + c.id_switches + c.outside_tank + c.in_walls + self.float32_overflow)
            level = "WARN" if problems else "OK"
            message = (f"{c.messages} messages relayed, {problems} problems, "
                       f"{c.nan_points} missing points")
            if c.messages == 0:
                message = "waiting for the tracker"
        notes = self.notes + (self.tracks.qa.notes if self.tracks is not None else [])
        if notes:
            values["notes"] = "; ".join(notes)
        if self.calibration is None and not self.calibration_error:
            units = self.tracks.units if self.tracks is not None else "tracker units"
            message += f"; uncalibrated: positions in {units}, not tank metres"
        if self.calibration_error or self.error:
            level = "ERROR"
            message = self.calibration_error or self.error
        status = reports.diagnostic_status(name, level, message, values, hardware_id="jelly_twin")
        self.pub_diag.publish(reports.diagnostic_array([status], stamp=self.get_clock().now()))


def main(args: list[str] | None = None) -> int:
    return spin_until_shutdown(BridgeNode, args, parameters=lambda: PARAMETERS,
                               summary=__doc__.split("\n\n")[0])

if __name__ == "__main__":
    sys.exit(main())
