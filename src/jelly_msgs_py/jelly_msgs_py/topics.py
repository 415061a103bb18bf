"""Topic names, frame ids and the topic table of the jelly twin (ROS-free: plain strings).

Every node takes its topic names from here, so a rename happens in one place. Names are
absolute (``/jelly/...``); remap them with ROS remapping rules if you need namespaces.

Frame ``jelly_tank`` (``TANK_FRAME``): origin at the south-west corner of the tank, x east,
y north, z up, metres. The tank spans [0, size] x [0, size]. Every stamped message of the
twin is expressed in this frame.

Grid convention (tracer, flow, tank mask): numpy arrays are (ny, nx), row j = 0 is the
**south** row (cell centres at y = (j + 1/2) dx), column i = 0 the west column.
- ``nav_msgs/OccupancyGrid``: ``data`` is row-major starting at cell (0, 0) = the origin cell,
  rows along +y, so ``data[j * nx + i]`` is cell (j, i): exactly our array order.
- ``sensor_msgs/Image`` (32FC1 tracer, 32FC2 flow): Image row 0 = grid row 0 = **south**.
  Image viewers draw row 0 at the top, so a raw image view shows the tank with north
  *down*; flip vertically to view north-up. The Image carries no geometry: its cell edge
  and origin are those of the latched ``/jelly/tank`` OccupancyGrid (same nx, ny).

``TOPICS`` lists every topic with its type, QoS profile (names from ``jelly_msgs_py.qos``)
and nominal rate; ``markdown_table()`` renders it for the README.
"""

from __future__ import annotations

from typing import NamedTuple

TANK_FRAME = "jelly_tank"

CLOCK = "/clock"
SIM_AGENTS = "/jelly/sim/agents"
SIM_POSES = "/jelly/sim/poses"
SIM_TRACER = "/jelly/sim/tracer"
SIM_FLOW = "/jelly/sim/flow"
TANK = "/jelly/tank"
SIM_METRICS = "/jelly/sim/metrics"
OBSERVED_AGENTS = "/jelly/observed/agents"
OBSERVED_POSES = "/jelly/observed/poses"
OBSERVED_METRICS = "/jelly/observed/metrics"
COMPARISON = "/jelly/comparison"
FIT = "/jelly/fit"
FORECAST_METRICS = "/jelly/forecast/metrics"
FORECAST_DENSITY = "/jelly/forecast/density"
FORECAST_SKILL = "/jelly/forecast/skill"
TWIN_EVENTS = "/jelly/twin/events"
DIAGNOSTICS = "/diagnostics"
# Default inputs of the bridge node when it relays a live tracker (remap to the tracker's topic).
TRACKER_POSES = "/jelly/tracker/poses"
TRACKER_POINTS = "/jelly/tracker/points"


class TopicSpec(NamedTuple):
    name: str
    type: str  # ROS interface name, e.g. "sensor_msgs/msg/PointCloud2"
    qos: str  # name of a profile in jelly_msgs_py.qos
    rate: str  # nominal rate (the publishing node's parameter decides)
    publisher: str
    description: str


TOPICS: tuple[TopicSpec, ...] = (
    TopicSpec(CLOCK, "rosgraph_msgs/msg/Clock", "CLOCK_QOS",
              "every tick (clock_rate, 100 Hz wall) and before every publication",
              "jelly_sim_node", "simulation time (use_sim_time)"),
    TopicSpec(SIM_AGENTS, "sensor_msgs/msg/PointCloud2", "SENSOR_QOS", "10 Hz (sim time)",
              "jelly_sim_node", "agent state: fields x, y, z (0), theta, bell_phase (float32), id (uint32)"),
    TopicSpec(SIM_POSES, "geometry_msgs/msg/PoseArray", "SENSOR_QOS", "10 Hz (sim time)",
              "jelly_sim_node", "agent poses for viewers (yaw = theta), order = agents' order"),
    TopicSpec(SIM_TRACER, "sensor_msgs/msg/Image", "SENSOR_QOS", "2 Hz (sim time)",
              "jelly_sim_node", "tracer concentration, 32FC1, (ny, nx), row 0 = south"),
    TopicSpec(SIM_FLOW, "sensor_msgs/msg/Image", "SENSOR_QOS", "2 Hz (sim time)",
              "jelly_sim_node", "cell-centred flow (u, v) [m/s], 32FC2, row 0 = south"),
    TopicSpec(TANK, "nav_msgs/msg/OccupancyGrid", "LATCHED_QOS", "once (latched)",
              "jelly_sim_node", "tank geometry: 100 = wall/obstacle, 0 = fluid; info gives dx, origin"),
    TopicSpec(SIM_METRICS, "sensor_msgs/msg/JointState", "METRICS_QOS",
              "every analysed sim frame (10 Hz sim)", "jelly_analysis_node", "swarm metrics: name[] = metric names, position[] = values"),
    TopicSpec(OBSERVED_AGENTS, "sensor_msgs/msg/PointCloud2", "SENSOR_QOS",
              "tracking frame rate or as fast as possible", "jelly_bridge_node",
              "tracked real positions, same fields as /jelly/sim/agents (theta, bell_phase NaN if unknown)"),
    TopicSpec(OBSERVED_POSES, "geometry_msgs/msg/PoseArray", "SENSOR_QOS",
              "with /jelly/observed/agents", "jelly_bridge_node", "tracked positions for viewers"),
    TopicSpec(OBSERVED_METRICS, "sensor_msgs/msg/JointState", "METRICS_QOS",
              "every observed frame",
              "jelly_analysis_node", "metrics of the observed swarm (same names as sim)"),
    TopicSpec(COMPARISON, "sensor_msgs/msg/JointState", "METRICS_QOS", "1 Hz",
              "jelly_analysis_node", "sim vs observed: differences / distances by name"),
    TopicSpec(FIT, "sensor_msgs/msg/JointState", "METRICS_QOS", "every fit of the window",
              "jelly_fit_node", "kinematic estimates by config key (swimming.v0, ...), with "
              "<key>_lo / <key>_hi: the interval"),
    TopicSpec(FORECAST_METRICS, "sensor_msgs/msg/JointState", "METRICS_QOS",
              "every forecast (stamp = t0 + horizon)", "jelly_forecast_node",
              "ensemble forecast of R, hex, mean_nearest_distance, mean_cluster_size: <metric> "
              "(mean), <metric>_spread (sd), <metric>_lo/_hi (ensemble range); t0, horizon, "
              "members, cluster_radius"),
    TopicSpec(FORECAST_DENSITY, "sensor_msgs/msg/Image", "METRICS_QOS",
              "every forecast (stamp = t0 + horizon)", "jelly_forecast_node",
              "forecast density map (ensemble mean, agents per m^2), 32FC1 on the tank grid, "
              "NaN in walls"),
    TopicSpec(FORECAST_SKILL, "sensor_msgs/msg/JointState", "METRICS_QOS",
              "every scored forecast (stamp = t0 + horizon)", "jelly_forecast_node",
              "<metric>_crps, <metric>_crps_persistence, <metric>_crps_uncalibrated, "
              "<metric>_skill_persistence, <metric>_skill_uncalibrated (the metrics and "
              "density); t0, horizon"),
    TopicSpec(TWIN_EVENTS, "std_msgs/msg/String", "METRICS_QOS", "on each event",
              "jelly_sim_node, jelly_fit_node, jelly_forecast_node",
              "one line per twin event: sync, calibration, forecast issued, forecast scored"),
    TopicSpec(DIAGNOSTICS, "diagnostic_msgs/msg/DiagnosticArray", "DIAGNOSTICS_QOS", "1 Hz",
              "all nodes", "health and data-quality counts (gaps, inf, malformed rows, id switches)"),
    TopicSpec(TRACKER_POSES, "geometry_msgs/msg/PoseArray", "SENSOR_QOS", "tracker's rate",
              "external tracker", "live input of the bridge (subscribed best effort)"),
    TopicSpec(TRACKER_POINTS, "sensor_msgs/msg/PointCloud2", "SENSOR_QOS", "tracker's rate",
              "external tracker", "live input of the bridge: needs fields x, y; optional id"),
)


# Plain-text summary of the profiles defined in jelly_msgs_py.qos (kept ROS-free here).
QOS_SUMMARY = {
    "SENSOR_QOS": "best effort, volatile, keep last 5",
    "LATCHED_QOS": "reliable, transient local, keep last 1",
    "METRICS_QOS": "reliable, volatile, keep last 10",
    "CLOCK_QOS": "best effort, volatile, keep last 1",
    "DIAGNOSTICS_QOS": "reliable, volatile, keep last 10",
}


def markdown_table() -> str:
    """The topic table as Markdown (for the README)."""
    rows = ["| topic | type | QoS | rate | publisher | content |",
            "| --- | --- | --- | --- | --- | --- |"]
    rows += [f"| `{t.name}` | `{t.type}` | {t.qos} ({QOS_SUMMARY[t.qos]}) | {t.rate} "
             f"| {t.publisher} | {t.description} |" for t in TOPICS]
    return "\n".join(rows)
