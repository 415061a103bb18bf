"""Rerun recordings of the jelly twin: one entity layout and blueprint for the live dashboard
(``jelly_analysis_node.ros.dashboard_node``, fed by ROS messages) and for batch runs
(`RrdWriter`, fed by `Simulation` frames through ``Simulation.run(writers=[...])``).

The scene is 3-D in the ROS convention (``RIGHT_HAND_Z_UP``): the tank frame ``jelly_tank``,
origin at the south-west corner, x east, y north, metres, seen from above. Rerun's 2-D views
draw y downwards, so a 3-D view is the way to show the tank north-up with true coordinates.
Every time-varying entity is logged on the ``sim_time`` timeline (a duration in seconds, the
stamps of the ROS messages).

Entities:

- ``/tank``: view coordinates (static).
- ``/tank/walls``: ``GridMap`` of the solid cells (dark grey, fluid transparent), static,
  logged again when the geometry changes. ``/tank/outline``: the tank edge.
- ``/tank/tracer``: ``GridMap`` heat map of phi, 8 bit: 0..``tracer_scale`` -> 0..255, Viridis.
- ``/tank/flow``: ``Arrows3D`` of the cell-centred flow (u, v) times ``flow_scale`` [s]
  (only cells where the flow is not zero).
- ``/tank/sim/agents``, ``/tank/observed/agents``: ``Points3D``; colour = cluster (the
  colours of :mod:`.palette`, as in the figures: clusters of two or more agents by label,
  cluster 0 the largest; single agents grey), ``class_ids`` = cluster label. Observed agents
  with unknown (NaN) positions are not drawn (the bridge reports them on /diagnostics).
  ``.../headings``: ``Arrows3D`` along theta (only where theta is known).
- ``/metrics/<name>/sim`` and ``/metrics/<name>/observed``: ``Scalars``, one plot per metric
  with both streams; ``/comparison/<name>``: sim-vs-observed values. NaN values are skipped.
- ``/metrics/<name>/forecast``: the ensemble forecast's mean at its valid time t0 + H, in the
  plot of the metric it forecasts, with ``.../forecast_lo`` and ``.../forecast_hi`` (the
  ensemble's range); ``/skill/<name>``: the scores and skills of scored forecasts.
- ``/events``: ``TextLog`` (resets, syncs, calibrations, forecasts, warnings).

Grid maps: rerun's ``GridMap`` puts the *last* image row at its translation (the lower-left
corner) and its first row at the top, as rerun's own ROS 2 ``OccupancyGrid`` importer shows
(it flips the rows of the message). Our arrays have row 0 = south, so they are flipped once
here. The walls and the tracer lie in one plane (z = 0) and ``draw_order`` puts the walls on
top: the viewer draws a grid map's transparent cells into the depth buffer too, so walls
lifted even 1 mm above the heat map hid all of it.

Serving: ``TwinLogger.open(serve=...)`` or ``(serve_web=...)`` hosts a rerun relay (gRPC) and,
with ``serve_web``, rerun's web viewer over HTTP, both on 127.0.0.1 only; the relay belongs to
a stream of its own that logs nothing (same recording id: viewers show one recording), so
that the recording can go to a file as well (a recording's own ``serve_relay`` replaces its
other sinks).
"""

from __future__ import annotations

import math
import urllib.parse
import uuid
from collections.abc import Iterable, Mapping
from pathlib import Path
from typing import Any, Self

import numpy as np
import rerun as rr
import rerun.blueprint as rrb

from jelly_analysis_node.statistics import (
    SERIES,
    SwarmStatistics,
    TankGeometry,
    cluster_labels,
    default_cluster_radius,
)
from jelly_analysis_node.viz.palette import STREAM_COLOURS, cluster_colours

TIMELINE = "sim_time"
APPLICATION_ID = "jelly_twin"
STREAMS = ("sim", "observed")
#: Suffixes of a forecast's published values (the rest of each name is the metric's).
FORECAST_BOUNDS = ("_lo", "_hi")
WALL_COLOUR = (60, 60, 60, 255)
#: Metrics given their own plot in the blueprint (the rest go into tabs).
MAIN_METRICS = ("R", "hex", "mean_cluster_size", "tracer_ratio")
#: Every metric the analysis publishes, so that the blueprint is complete from the start.
KNOWN_METRICS = (*MAIN_METRICS, *(k for k in SERIES if k not in MAIN_METRICS),
                 "mean_nearest_distance", "tracer_time")
AGENT_Z = 0.05  # [m] agents drawn just above the grid maps
#: The one address the relay and the web viewer listen on: this machine only.
BIND_ADDRESS = "127.0.0.1"
#: The web viewer's HTTP port unless one is given (rerun's default).
WEB_PORT = 9090


def blueprint(tank_size: float, metric_names: Iterable[str] = MAIN_METRICS) -> rrb.Blueprint:
    """Layout: simulation and observed tanks side by side (top-down), metric plots below."""
    size = float(tank_size)
    centre = [0.5 * size, 0.5 * size, 0.0]

    def tank_view(name: str, contents: list[str]) -> rrb.Spatial3DView:
        return rrb.Spatial3DView(
            name=name, origin="/tank", contents=contents,
            eye_controls=rrb.EyeControls3D(position=[0.5 * size, 0.5 * size, 1.6 * size],
                                           look_target=centre, eye_up=[0.0, 1.0, 0.0]),
            line_grid=False)

    sim_view = tank_view("Simulation", ["+ /tank/**", "- /tank/observed/**"])
    obs_view = tank_view("Observed", ["+ /tank/walls", "+ /tank/outline",
                                      "+ /tank/observed/**"])
    main = [rrb.TimeSeriesView(name=name, origin=f"/metrics/{name}") for name in MAIN_METRICS]
    main.append(rrb.TimeSeriesView(name="sim vs observed", origin="/comparison"))
    main.append(rrb.TimeSeriesView(name="forecast skill", origin="/skill"))
    others = [rrb.TimeSeriesView(name=name, origin=f"/metrics/{name}")
              for name in metric_names if name not in MAIN_METRICS]
    plots: list[Any] = [rrb.Grid(*main)]
    if others:
        plots.append(rrb.Tabs(*others, name="more metrics"))
    events = rrb.TextLogView(name="events", origin="/events")
    return rrb.Blueprint(
        rrb.Vertical(
            rrb.Horizontal(sim_view, obs_view, column_shares=[1, 1]),
            rrb.Horizontal(*plots, events, column_shares=[3, 2, 1][:len(plots) + 1]),
            row_shares=[3, 2]),
        collapse_panels=False)


#: Heading arrows drawn per stream and frame at most; beyond, every k-th agent has one (an
#: arrow costs the viewer several points, and 10^5 of them would slow the dashboard).
MAX_HEADINGS = 2000

class TwinLogger:
    """Logs the twin's state into a rerun ``RecordingStream`` (see module doc for entities).

    Args:
        recording: the stream (``TwinLogger.open`` creates one with sinks).
        tracer_scale: phi mapped to the top of the colour map (default 1, phi's upper bound).
        flow_scale: arrow length per speed [s] (default: 10 cell edges per m/s).
        cluster_radius: R_c [m] for the cluster colours when no labels are given
            (default :func:`~jelly_analysis_node.statistics.default_cluster_radius` of the
            tank size, as the analysis node).
    """

    def __init__(self, recording: rr.RecordingStream, *, tracer_scale: float = 1.0,
                 flow_scale: float | None = None, cluster_radius: float | None = None,
                 max_headings: int = MAX_HEADINGS) -> None:
        if not tracer_scale > 0:
            raise ValueError(f"tracer_scale must be positive, got {tracer_scale}")
        if max_headings < 0:
            raise ValueError(f"max_headings must be >= 0, got {max_headings}")
        self.max_headings = int(max_headings)
        self.rec = recording
        self.tracer_scale = float(tracer_scale)
        self.flow_scale = flow_scale
        self.cluster_radius = cluster_radius
        self.tank_size: float | None = None
        self.dx: float | None = None
        self._solid: np.ndarray | None = None
        self._geometry_key: tuple | None = None
        self._origin = (0.0, 0.0)
        self._series_named: set[str] = set()
        self._metric_names: list[str] = list(KNOWN_METRICS)
        self._blueprint_sent_for: tuple | None = None
        #: Where `open` serves the recording: the relay's gRPC URI, the web viewer's URL.
        self.relay_uri: str | None = None
        self.viewer_url: str | None = None
        self._relay_host: rr.RecordingStream | None = None
        self.rec.log("/tank", rr.ViewCoordinates.RIGHT_HAND_Z_UP, static=True)

    # -- construction with sinks ------------------------------------------------------------
    @classmethod
    def open(cls, *, save: str | Path | None = None, connect: str | None = None,
             serve: bool = False, serve_port: int | None = None, serve_web: bool = False,
             web_port: int | None = None, spawn: bool = False,
             application_id: str = APPLICATION_ID, recording_id: str | None = None,
             **kw: Any) -> TwinLogger:
        """A logger on a new recording with the requested sinks: ``save`` (an .rrd path),
        ``connect`` (a viewer's gRPC URL, "" for the default
        rerun+http://127.0.0.1:9876/proxy), ``serve`` (a relay viewers connect to, on
        ``serve_port``, default 9876 or a free port), ``serve_web`` (a relay on 9876 or a free
        port and the web viewer on ``web_port``, default `WEB_PORT`), ``spawn`` (start a local
        viewer). Without any sink the data stays buffered. `relay_uri` and `viewer_url` say
        where the served recording is. OSError if a port is taken."""
        recording_id = str(recording_id or uuid.uuid4())
        rec = rr.RecordingStream(application_id, recording_id=recording_id)
        sinks: list[Any] = []
        if save:
            Path(save).parent.mkdir(parents=True, exist_ok=True)
            sinks.append(rr.FileSink(str(save)))
        if connect is not None:
            sinks.append(rr.GrpcSink(connect) if connect else rr.GrpcSink())
        relay_host = relay_uri = viewer_url = None
        if serve or serve_web:
            relay_host = rr.RecordingStream(application_id, recording_id=recording_id,
                                            send_properties=False)
            try:
                relay_uri = relay_host.serve_relay(bind_ip=BIND_ADDRESS,
                                                   grpc_port=serve_port if serve else None)
                if serve_web:
                    port = WEB_PORT if web_port is None else int(web_port)
                    rr.serve_web_viewer(bind_ip=BIND_ADDRESS, web_port=port,
                                        open_browser=False)
                    viewer_url = (f"http://{BIND_ADDRESS}:{port}/"
                                  f"?url={urllib.parse.quote(relay_uri, safe='')}")
            except RuntimeError as err:  # rerun's error for a port in use
                relay_host.disconnect()
                raise OSError(str(err)) from None
            sinks.append(rr.GrpcSink(relay_uri))
        if sinks:
            rec.set_sinks(*sinks)
        if spawn:
            rec.spawn(connect=True)
        logger = cls(rec, **kw)
        logger._relay_host, logger.relay_uri, logger.viewer_url = relay_host, relay_uri, viewer_url
        return logger

    # -- geometry ---------------------------------------------------------------------------
    def log_tank(self, solid: np.ndarray, dx: float, origin: tuple[float, float] = (0.0, 0.0),
                 time: float | None = None) -> None:
        """Walls and outline of a (ny, nx) solid mask with cell edge ``dx`` [m] (static)."""
        solid = np.asarray(solid, dtype=bool)
        ny, nx = solid.shape
        key = (solid.tobytes(), solid.shape, float(dx), tuple(map(float, origin)))
        if self._geometry_key == key:
            return
        self._solid, self._geometry_key = solid, key
        self.dx = float(dx)
        self.tank_size = float(max(nx, ny) * dx)
        rgba = np.zeros((ny, nx, 4), dtype=np.uint8)
        rgba[solid] = WALL_COLOUR
        ox, oy = float(origin[0]), float(origin[1])
        self.rec.log("/tank/walls", rr.GridMap(
            data=np.flipud(rgba).tobytes(),
            format=rr.components.ImageFormat(width=nx, height=ny, color_model="RGBA",
                                             channel_datatype="U8"),
            cell_size=self.dx, translation=[ox, oy, 0.0], draw_order=2.0), static=True)
        w, h = nx * self.dx, ny * self.dx
        self.rec.log("/tank/outline", rr.LineStrips3D(
            [[[ox, oy, 0], [ox + w, oy, 0], [ox + w, oy + h, 0], [ox, oy + h, 0], [ox, oy, 0]]],
            colors=[(0, 0, 0)], radii=0.002 * max(w, h)), static=True)
        self._origin = (ox, oy)
        if time is not None:
            self.log_event(time, f"tank: {nx} x {ny} cells, dx = {self.dx:.4g} m, "
                                 f"{int(solid.sum())} solid")
        self._send_blueprint()

    def _send_blueprint(self) -> None:
        if self.tank_size is None:
            return
        key = (self.tank_size, tuple(self._metric_names))
        if key != self._blueprint_sent_for:
            self.rec.send_blueprint(blueprint(self.tank_size, self._metric_names))
            self._blueprint_sent_for = key

    def _cluster_radius(self) -> float:
        if self.cluster_radius is not None:
            return float(self.cluster_radius)
        return default_cluster_radius(self.tank_size or 30.0)

    def _radius(self) -> float:
        return 0.005 * (self.tank_size or 30.0)

    # -- fields -----------------------------------------------------------------------------
    def log_tracer(self, time: float, tracer: np.ndarray) -> None:
        """Heat map of phi (ny, nx), row 0 = south."""
        if self.dx is None:
            return  # geometry unknown yet: the heat map cannot be placed
        phi = np.nan_to_num(np.asarray(tracer, dtype=np.float64), nan=0.0)
        if self._solid is not None and self._solid.shape == phi.shape:
            phi = np.where(self._solid, 0.0, phi)
        level = np.rint(np.clip(phi / self.tracer_scale, 0.0, 1.0) * 255).astype(np.uint8)
        ny, nx = level.shape
        self._set_time(time)
        self.rec.log("/tank/tracer", rr.GridMap(
            data=np.flipud(level).tobytes(),
            format=rr.components.ImageFormat(width=nx, height=ny, color_model="L",
                                             channel_datatype="U8"),
            cell_size=self.dx, translation=[self._origin[0], self._origin[1], 0.0],
            colormap=rr.components.Colormap.Viridis, draw_order=1.0))

    def log_flow(self, time: float, u: np.ndarray, v: np.ndarray) -> None:
        """Arrows of the cell-centred flow u, v (ny, nx) [m/s]."""
        if self.dx is None:
            return
        u, v = np.asarray(u, dtype=np.float64), np.asarray(v, dtype=np.float64)
        jj, ii = np.nonzero(np.isfinite(u) & np.isfinite(v) & ((u != 0) | (v != 0)))
        scale = self.flow_scale if self.flow_scale is not None else 10.0 * self.dx
        origins = np.column_stack([self._origin[0] + (ii + 0.5) * self.dx,
                                   self._origin[1] + (jj + 0.5) * self.dx,
                                   np.full(ii.size, 0.02)])
        vectors = np.column_stack([u[jj, ii] * scale, v[jj, ii] * scale, np.zeros(ii.size)])
        self._set_time(time)
        self.rec.log("/tank/flow", rr.Arrows3D(origins=origins, vectors=vectors,
                                               colors=[(90, 90, 200)], radii=0.05 * self.dx))

    # -- agents -----------------------------------------------------------------------------
    def log_agents(self, stream: str, time: float, positions: np.ndarray,
                   theta: np.ndarray | None = None, ids: np.ndarray | None = None,
                   labels: np.ndarray | None = None) -> np.ndarray:
        """Agents of ``stream`` ("sim" or "observed"): positions (N, 2) [m], headings
        theta (N,) [rad] (NaN = unknown), ids (N,). Returns the cluster labels used."""
        if stream not in STREAMS:
            raise ValueError(f"stream must be one of {STREAMS}, got {stream!r}")
        p = np.asarray(positions, dtype=np.float64).reshape(-1, 2)
        if labels is None:
            labels = cluster_labels(p, self._cluster_radius())[0] if len(p) else \
                np.empty(0, np.int64)
        labels = np.asarray(labels, dtype=np.int64)
        ok = np.isfinite(p).all(axis=1)
        colours = cluster_colours(labels)[ok]
        if stream == "observed":  # observed agents keep their stream colour, tinted by cluster
            colours = ((colours.astype(np.uint16) + np.array(STREAM_COLOURS["observed"])) // 2
                       ).astype(np.uint8)
        xyz = np.column_stack([p[ok], np.full(int(ok.sum()), AGENT_Z)])
        radius = self._radius()
        self._set_time(time)
        self.rec.log(f"/tank/{stream}/agents", rr.Points3D(
            xyz, radii=radius, colors=colours, class_ids=np.maximum(labels[ok], 0)))
        th = None if theta is None else np.asarray(theta, dtype=np.float64)
        if th is not None and np.isfinite(th).any() and self.max_headings:
            head = ok & np.isfinite(th)
            known = np.flatnonzero(head)
            if known.size > self.max_headings:  # every k-th agent: the points stay whole
                head = np.zeros_like(head)
                head[known[::math.ceil(known.size / self.max_headings)]] = True
            length = 3.0 * radius
            vec = np.column_stack([np.cos(th[head]) * length, np.sin(th[head]) * length,
                                   np.zeros(int(head.sum()))])
            origins = np.column_stack([p[head], np.full(int(head.sum()), AGENT_Z)])
            self.rec.log(f"/tank/{stream}/headings", rr.Arrows3D(
                origins=origins, vectors=vec, radii=0.25 * radius,
                colors=[(30, 30, 30)]))
        return labels

    # -- metrics ----------------------------------------------------------------------------
    def log_metrics(self, stream: str, time: float, metrics: Mapping[str, float]) -> None:
        """One value per metric name, at ``/metrics/<name>/<stream>``."""
        if stream not in STREAMS:
            raise ValueError(f"stream must be one of {STREAMS}, got {stream!r}")
        new_names = [k for k in metrics if k not in self._metric_names]
        if new_names:
            self._metric_names.extend(new_names)
            self._send_blueprint()
        self._log_scalars(f"/metrics/{{}}/{stream}", time, metrics, STREAM_COLOURS[stream],
                          stream)

    def log_forecast(self, time: float, values: Mapping[str, float]) -> None:
        """An ensemble forecast valid at ``time``: each metric's mean (``<name>``) and range
        (``<name>_lo``, ``<name>_hi``) into the plot of that metric; other values (spreads,
        t0, horizon) are not drawn."""
        colour = STREAM_COLOURS["forecast"]
        means = {k: v for k, v in values.items() if k in self._metric_names}
        self._log_scalars("/metrics/{}/forecast", time, means, colour, "forecast")
        for bound in FORECAST_BOUNDS:
            self._log_scalars("/metrics/{}/forecast" + bound, time,
                              {k: values[k + bound] for k in means if k + bound in values},
                              colour, f"forecast {bound[1:]}")

    def log_skill(self, time: float, values: Mapping[str, float]) -> None:
        """Scores and skills of a forecast scored at ``time``, at ``/skill/<name>``."""
        self._log_scalars("/skill/{}", time, values, STREAM_COLOURS["forecast"], None)

    def log_comparison(self, time: float, values: Mapping[str, float]) -> None:
        """Sim-vs-observed values at ``/comparison/<name>``."""
        self._log_scalars("/comparison/{}", time, values, (80, 80, 80), None)

    def _log_scalars(self, pattern: str, time: float, values: Mapping[str, float],
                     color: tuple[int, int, int], label: str | None) -> None:
        self._set_time(time)
        for name, value in values.items():
            path = pattern.format(name)
            if path not in self._series_named:
                self.rec.log(path, rr.SeriesLines(colors=[color],
                                                  names=[label or name]), static=True)
                self._series_named.add(path)
            value = float(value)
            if math.isfinite(value):
                self.rec.log(path, rr.Scalars(value))

    def log_event(self, time: float, text: str, level: str = "INFO") -> None:
        self._set_time(time)
        self.rec.log("/events", rr.TextLog(text, level=level))

    # -- plumbing ---------------------------------------------------------------------------
    def _set_time(self, time: float) -> None:
        self.rec.set_time(TIMELINE, duration=float(time))

    def flush(self) -> None:
        self.rec.flush()

    def close(self) -> None:
        """Flush and close every sink (an .rrd file gets its footer) and a served relay."""
        self.rec.flush()
        self.rec.disconnect()
        if self._relay_host is not None:
            self._relay_host.disconnect()


def read_recording(path: str | Path) -> dict[str, list[tuple[int | None, dict[str, Any]]]]:
    """An .rrd file read back with rerun's own reader (``rerun.chunk.RrdReader``): for every
    entity path, its rows as (``sim_time`` in ns or None for static rows, {component: value})
    in file order. For tests and quick checks; the viewer is the way to look at a run."""
    import pyarrow as pa
    from rerun.chunk import RrdReader

    out: dict[str, list[tuple[int | None, dict[str, Any]]]] = {}
    for chunk in RrdReader(str(path)).stream():
        batch = chunk.to_record_batch()
        names = batch.schema.names
        times = (batch.column(TIMELINE).cast(pa.int64()).to_pylist() if TIMELINE in names
                 else [None] * batch.num_rows)
        data = [n for n in names if ":" in n]
        columns = {n: batch.column(n).to_pylist() for n in data}
        rows = out.setdefault(chunk.entity_path, [])
        for r in range(batch.num_rows):
            rows.append((times[r], {n: columns[n][r] for n in data}))
    return out


class RrdWriter:
    """Batch writer: ``Simulation.run(writers=[RrdWriter(path, sim)])`` records every output
    frame in the dashboard's layout (``jelly-sim run --rrd RUN.rrd``).

    With ``metrics`` (default) each frame's statistics (``SwarmStatistics`` of the analysis
    library, the same the analysis node computes) are logged as the ``sim`` stream and give
    the cluster colours.

    Args:
        path: the .rrd file (parents created).
        sim: the `Simulation` (for the tank geometry and the defaults).
        metrics: compute and log the swarm statistics of every frame.
        cluster_radius: R_c [m] (default
            :func:`~jelly_analysis_node.statistics.default_cluster_radius` of the tank size).
        connect: also stream to a viewer at this gRPC URL ("" = default URL).
    """

    def __init__(self, path: str | Path, sim: Any, *, metrics: bool = True,
                 cluster_radius: float | None = None, connect: str | None = None,
                 tracer_scale: float = 1.0) -> None:
        self.path = Path(path)
        grid = sim.grid
        if cluster_radius is None:
            cluster_radius = default_cluster_radius(grid.size)
        self.logger = TwinLogger.open(save=self.path, connect=connect,
                                      cluster_radius=cluster_radius, tracer_scale=tracer_scale)
        self.logger.log_tank(grid.solid, grid.dx, time=0.0)
        self.logger.log_event(0.0, f"batch run: N = {sim.n_agents}, seed = {sim.seed}, "
                                   f"config {sim.cfg.to_json()}")
        self.statistics = None
        if metrics:
            self.statistics = SwarmStatistics(TankGeometry(grid.size, grid.solid),
                                              cluster_radius=cluster_radius)
        self._flow_logged = False
        self.n = 0

    def write(self, frame: Any) -> None:
        positions = np.column_stack([frame.x, frame.y])
        labels = None
        if self.statistics is not None:
            m = self.statistics.compute(positions, frame.tracer)
            labels = m.cluster_labels
            values = m.scalars()
            values["mean_nearest_distance"] = m.mean_nearest_distance
            self.logger.log_metrics("sim", frame.time, values)
        self.logger.log_agents("sim", frame.time, positions, frame.theta, labels=labels)
        self.logger.log_tracer(frame.time, frame.tracer)
        moving = bool(np.any(frame.u) or np.any(frame.v))
        if moving or not self._flow_logged:
            self.logger.log_flow(frame.time, frame.u, frame.v)
            self._flow_logged = True
        self.n += 1

    def close(self) -> None:
        self.logger.close()

    def __enter__(self) -> Self:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()
