"""jelly_msgs_py: topics, QoS and lossless numpy <-> message conversions (wire round trips)."""

from __future__ import annotations

import importlib
import subprocess
import sys
import time

import numpy as np
import pytest
from builtin_interfaces.msg import Time
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from geometry_msgs.msg import Point, Pose, PoseArray, Quaternion
from nav_msgs.msg import OccupancyGrid
from rclpy.serialization import deserialize_message, serialize_message
from sensor_msgs.msg import Image, JointState, PointCloud2, PointField

from jelly_msgs_py import conversions as cv
from jelly_msgs_py import qos, reports, topics


def wire(msg):
    """Serialize to CDR bytes and back: what a subscriber receives."""
    return deserialize_message(serialize_message(msg), type(msg))


@pytest.fixture
def rng():
    return np.random.default_rng(42)


# ---------------------------------------------------------------- topics and QoS

def test_every_topic_has_a_profile_and_an_importable_type():
    names = [t.name for t in topics.TOPICS]
    assert len(names) == len(set(names))
    for t in topics.TOPICS:
        assert t.qos in qos.PROFILES and t.qos in topics.QOS_SUMMARY
        pkg, _, cls = t.type.split("/")
        assert hasattr(importlib.import_module(f"{pkg}.msg"), cls), t.type
        assert t.name.startswith("/")
    for required in ("/clock", "/jelly/sim/agents", "/jelly/sim/poses", "/jelly/sim/tracer",
                     "/jelly/sim/flow", "/jelly/tank", "/jelly/sim/metrics",
                     "/jelly/observed/agents", "/jelly/observed/metrics", "/jelly/comparison",
                     "/diagnostics"):
        assert required in names
    table = topics.markdown_table()
    assert all(f"`{n}`" in table for n in names)


def test_qos_profiles():
    from rclpy.qos import DurabilityPolicy, ReliabilityPolicy
    tank = qos.qos_for(topics.TANK)
    assert tank.durability == DurabilityPolicy.TRANSIENT_LOCAL
    assert tank.reliability == ReliabilityPolicy.RELIABLE and tank.depth == 1
    agents = qos.qos_for(topics.SIM_AGENTS)
    assert agents.reliability == ReliabilityPolicy.BEST_EFFORT
    assert agents.durability == DurabilityPolicy.VOLATILE
    assert qos.qos_for(topics.SIM_METRICS).reliability == ReliabilityPolicy.RELIABLE
    with pytest.raises(KeyError, match="not a topic"):
        qos.qos_for("/nope")


def test_package_import_is_ros_free():
    code = ("import sys, jelly_msgs_py; from jelly_msgs_py.topics import TANK; "
            "assert not {'rclpy', 'sensor_msgs'} & set(sys.modules); "
            "from jelly_msgs_py import conversions; assert 'sensor_msgs' in sys.modules")
    subprocess.run([sys.executable, "-c", code], check=True, timeout=60)


# ---------------------------------------------------------------- stamps and check_finite

def test_stamps():
    assert cv.to_stamp(None) == Time()
    assert cv.to_stamp(1.5) == Time(sec=1, nanosec=500_000_000)
    assert cv.to_stamp(3_000_000_007) == Time(sec=3, nanosec=7)
    assert cv.to_stamp(0.9999999999) == Time(sec=1, nanosec=0)  # carry
    assert cv.stamp_to_sec(cv.to_stamp(12.25)) == 12.25
    with pytest.raises(ValueError, match="negative"):
        cv.to_stamp(-1.0)
    with pytest.raises(ValueError, match="finite"):
        cv.to_stamp(float("nan"))


def test_an_event_is_one_line_of_text():
    line = "forecast issued at t0 = 1.000 s for t = 31.000 s"
    msg = deserialize_message(serialize_message(reports.event_to_msg(line)), type(reports.event_to_msg(line)))
    assert msg.data == line
    for bad in ("", "two\nlines", 3):
        with pytest.raises(ValueError, match="one non-empty line"):
            reports.event_to_msg(bad)


def test_check_finite_names_the_field():
    a = np.array([[0.0, 1.0], [np.nan, np.inf]])
    with pytest.raises(ValueError, match=r"agent x: 2 non-finite .*NaN: 1, inf: 1.*\(1, 0\)"):
        cv.check_finite(a, "agent x")
    assert cv.check_finite(np.arange(3), "ints").shape == (3,)
    assert np.array_equal(cv.check_finite([1.0, 2.0], "ok"), [1.0, 2.0])


# ---------------------------------------------------------------- agents: PointCloud2

def test_agents_cloud_round_trip_is_exact(rng):
    n = 1000
    pos = (rng.random((n, 2)) * 30).astype(np.float32)
    theta = rng.uniform(-np.pi, np.pi, n).astype(np.float32)
    phase = rng.uniform(0, 2 * np.pi, n).astype(np.float32)
    ids = rng.permutation(n).astype(np.uint32)
    ids[0] = 2**32 - 1
    msg = cv.agents_to_cloud(pos, theta, phase, ids, stamp=12.5, frame_id="jelly_tank")
    assert (msg.height, msg.width, msg.point_step, msg.row_step) == (1, n, 24, 24 * n)
    assert [f.name for f in msg.fields] == ["x", "y", "z", "theta", "bell_phase", "id"]
    assert msg.fields[5].datatype == PointField.UINT32 and msg.is_dense
    got = cv.cloud_to_agents(wire(msg))
    assert np.array_equal(got.positions, pos) and got.positions.dtype == np.float64
    assert np.array_equal(got.theta, theta) and np.array_equal(got.bell_phase, phase)
    assert np.array_equal(got.ids, ids) and got.ids.dtype == np.uint32
    rec = cv.cloud_to_array(wire(msg))
    assert rec.dtype == cv.AGENT_DTYPE and np.array_equal(rec["x"], pos[:, 0])
    assert (rec["z"] == 0).all()
    back = wire(msg)
    assert back.header.stamp == Time(sec=12, nanosec=500_000_000)
    assert back.header.frame_id == "jelly_tank"


def test_agents_cloud_float64_rounds_once_and_defaults(rng):
    pos = rng.random((5, 2)) * 30
    msg = cv.agents_to_cloud(pos)
    got = cv.cloud_to_agents(wire(msg))
    assert np.array_equal(got.positions, pos.astype(np.float32))
    assert np.isnan(got.theta).all() and np.isnan(got.bell_phase).all()
    assert np.array_equal(got.ids, np.arange(5))
    # a second trip is exact
    again = cv.cloud_to_agents(wire(cv.agents_to_cloud(got.positions, ids=got.ids)))
    assert np.array_equal(again.positions, got.positions)


def test_empty_cloud():
    msg = wire(cv.agents_to_cloud(np.zeros((0, 2))))
    got = cv.cloud_to_agents(msg)
    assert got.positions.shape == (0, 2) and got.ids.shape == (0,)


def test_cloud_nan_handling():
    pos = np.array([[1.0, 2.0], [np.nan, 3.0]], np.float32)
    msg = wire(cv.agents_to_cloud(pos))
    assert not msg.is_dense
    got = cv.cloud_to_agents(msg)  # passed through unchanged
    assert np.isnan(got.positions[1, 0]) and got.positions[1, 1] == 3.0
    with pytest.raises(ValueError, match="field 'x'.*1 non-finite"):
        cv.cloud_to_agents(msg, require_finite=True)


def test_cloud_from_foreign_layout():
    """A tracker's cloud: x, y, z, intensity, big endian, padded rows, height 2, no id."""
    h, w = 2, 3
    dt = np.dtype({"names": ["x", "y", "z", "intensity"], "formats": [">f8", ">f8", ">f4", ">u2"],
                   "offsets": [0, 8, 16, 20], "itemsize": 24})
    rec = np.zeros(h * w, dt)
    rec["x"] = np.arange(6) + 0.1
    rec["y"] = -np.arange(6) * 1e-9
    rows = rec.tobytes()
    pad = 8
    data = b"".join(rows[r * w * 24:(r + 1) * w * 24] + b"\xff" * pad for r in range(h))
    msg = PointCloud2(height=h, width=w, is_bigendian=True, point_step=24, row_step=w * 24 + pad,
                      is_dense=True)
    msg.fields = [PointField(name="x", offset=0, datatype=PointField.FLOAT64, count=1),
                  PointField(name="y", offset=8, datatype=PointField.FLOAT64, count=1),
                  PointField(name="z", offset=16, datatype=PointField.FLOAT32, count=1),
                  PointField(name="intensity", offset=20, datatype=PointField.UINT16, count=1)]
    msg.data = data
    got = cv.cloud_to_agents(wire(msg))
    assert np.array_equal(got.positions[:, 0], rec["x"])
    assert np.array_equal(got.positions[:, 1], rec["y"])
    assert np.array_equal(got.ids, np.arange(6)) and np.isnan(got.theta).all()


def test_cloud_errors():
    good = cv.agents_to_cloud(np.zeros((4, 2)))
    no_x = wire(good)
    no_x.fields = [f for f in no_x.fields if f.name != "x"]
    with pytest.raises(ValueError, match="no field 'x'"):
        cv.cloud_to_agents(no_x)
    short = wire(good)
    short.data = bytes(short.data)[:50]
    with pytest.raises(ValueError, match="data has 50 bytes"):
        cv.cloud_to_agents(short)
    with pytest.raises(ValueError, match="ids must be in"):
        cv.agents_to_cloud(np.zeros((2, 2)), ids=[-1, 0])
    with pytest.raises(ValueError, match="ids must be integers"):
        cv.agents_to_cloud(np.zeros((2, 2)), ids=[0.5, 1])
    with pytest.raises(ValueError, match=r"shape \(N, 2\)"):
        cv.agents_to_cloud(np.zeros((2, 3)))
    with pytest.raises(ValueError, match="theta must have shape"):
        cv.agents_to_cloud(np.zeros((2, 2)), theta=[1.0])


def test_cloud_is_vectorised(rng):
    n = 200_000
    pos = rng.random((n, 2)).astype(np.float32)
    t0 = time.perf_counter()
    got = cv.cloud_to_agents(wire(cv.agents_to_cloud(pos, pos[:, 0], pos[:, 1])))
    assert time.perf_counter() - t0 < 2.0  # per-point Python would take far longer
    assert np.array_equal(got.positions, pos)


# ---------------------------------------------------------------- agents: PoseArray

@pytest.mark.parametrize("frame_id", ["tank", "", "abc", "a_frame_of_eleven"])
def test_posearray_bytes_are_what_rclpy_serialises(rng, frame_id):
    """The bytes written from the arrays are rclpy's serialisation of the message built pose
    by pose, up to the padding's (unset) values: the same length and the same message (every
    string length, hence every alignment of the sequence)."""
    pos, theta = rng.random((7, 2)) * 30, rng.uniform(-np.pi, np.pi, 7)
    msg = PoseArray(header=cv.make_header(12.25, frame_id))
    msg.poses = [Pose(position=Point(x=x, y=y), orientation=Quaternion(z=np.sin(t / 2),
                                                                      w=np.cos(t / 2)))
                 for (x, y), t in zip(pos.tolist(), theta.tolist())]
    written = cv.posearray_bytes(pos, theta, stamp=12.25, frame_id=frame_id)
    assert len(written) == len(serialize_message(msg))
    assert deserialize_message(written, PoseArray) == msg
    empty = PoseArray(header=cv.make_header(None, frame_id))
    written = cv.posearray_bytes(np.zeros((0, 2)), frame_id=frame_id)
    assert len(written) == len(serialize_message(empty))
    assert deserialize_message(written, PoseArray) == empty


def test_posearray_round_trip(rng):
    pos = rng.random((50, 2)) * 30
    theta = rng.uniform(-np.pi, np.pi, 50)
    theta[3] = np.nan
    msg = deserialize_message(cv.posearray_bytes(pos, theta, stamp=2.0), PoseArray)
    assert isinstance(msg, PoseArray) and len(msg.poses) == 50
    assert msg.poses[3].orientation.w == 1.0  # unknown heading -> identity
    got = cv.posearray_to_agents(msg)
    assert np.array_equal(got.positions, pos)
    ok = np.isfinite(theta)
    assert np.allclose(got.theta[ok], theta[ok], atol=1e-12)
    assert got.theta[3] == 0.0 and np.array_equal(got.ids, np.arange(50))
    with pytest.raises(ValueError, match="PoseArray positions"):
        cv.posearray_bytes([[np.nan, 1.0]])
    assert cv.posearray_to_agents(PoseArray()).positions.shape == (0, 2)


# ---------------------------------------------------------------- grids: Image

def test_scalar_image_round_trip_and_row_order(rng):
    ny, nx = 7, 11
    field = rng.random((ny, nx))
    field[0, :] = -1.0  # the south row
    msg = wire(cv.grid_to_image(field, stamp=1.0))
    assert (msg.height, msg.width, msg.encoding, msg.step) == (ny, nx, "32FC1", 4 * nx)
    assert not msg.is_bigendian
    first_row = np.frombuffer(bytes(msg.data)[:4 * nx], "<f4")
    assert (first_row == -1.0).all()  # Image row 0 = grid row 0 = south
    got = cv.image_to_grid(msg)
    assert got.shape == (ny, nx) and got.dtype == np.float32
    assert np.array_equal(got, field.astype(np.float32))
    f32 = field.astype(np.float32)
    assert np.array_equal(cv.image_to_grid(wire(cv.grid_to_image(f32))), f32)


def test_flow_image_round_trip(rng):
    ny, nx = 5, 6
    u = rng.standard_normal((ny, nx)).astype(np.float32)
    v = rng.standard_normal((ny, nx)).astype(np.float32)
    msg = wire(cv.flow_to_image(u, v))
    assert (msg.encoding, msg.step) == ("32FC2", 8 * nx)
    px = np.frombuffer(bytes(msg.data), "<f4").reshape(ny, nx, 2)
    assert px[0, 0, 0] == u[0, 0] and px[0, 0, 1] == v[0, 0]  # channel 0 = u
    gu, gv = cv.image_to_flow(msg)
    assert np.array_equal(gu, u) and np.array_equal(gv, v)
    with pytest.raises(ValueError, match="mac_to_centres"):
        cv.flow_to_image(np.zeros((ny, nx + 1)), np.zeros((ny + 1, nx)))


def test_mac_to_centres():
    ny, nx = 3, 4
    u = np.tile(np.arange(nx + 1, dtype=float), (ny, 1))  # u = i on west faces
    v = np.tile(np.arange(ny + 1, dtype=float)[:, None], (1, nx))
    uc, vc = cv.mac_to_centres(u, v)
    assert np.array_equal(uc, np.tile(np.arange(nx) + 0.5, (ny, 1)))
    assert np.array_equal(vc, np.tile((np.arange(ny) + 0.5)[:, None], (1, nx)))
    with pytest.raises(ValueError, match="MAC faces"):
        cv.mac_to_centres(np.zeros((3, 4)), np.zeros((3, 4)))


def test_image_decoding_padding_endianness_and_errors():
    a = np.arange(6, dtype=">f4").reshape(2, 3)
    pad = 4
    data = b"".join(a[r].tobytes() + b"\x00" * pad for r in range(2))
    msg = Image(height=2, width=3, encoding="32FC1", is_bigendian=1, step=12 + pad)
    msg.data = data
    assert np.array_equal(cv.image_to_grid(wire(msg)), a.astype(np.float32))
    msg.encoding = "mono8"
    with pytest.raises(ValueError, match="encoding 'mono8'"):
        cv.image_to_grid(msg)
    bad = cv.grid_to_image(np.full((2, 2), np.nan))
    with pytest.raises(ValueError, match="non-finite"):
        cv.image_to_grid(bad, require_finite=True)
    short = cv.grid_to_image(np.zeros((4, 4)))
    short.data = bytes(short.data)[:10]
    with pytest.raises(ValueError, match="expected step"):
        cv.image_to_grid(short)
    with pytest.raises(ValueError, match="32FC2"):
        cv.image_to_flow(cv.grid_to_image(np.zeros((2, 2))))


# ---------------------------------------------------------------- tank: OccupancyGrid

def test_occupancy_round_trip():
    n, size = 41, 30.0
    dx = size / n
    solid = np.zeros((n, n), bool)
    solid[0, :] = solid[-1, :] = solid[:, 0] = solid[:, -1] = True
    solid[5:9, 20:23] = True  # obstacle, off-centre so row order matters
    msg = wire(cv.tank_to_occupancy(solid, dx, stamp=0.5))
    info = msg.info
    assert (info.width, info.height) == (n, n)
    assert info.resolution == np.float32(dx)
    assert (info.origin.position.x, info.origin.position.y, info.origin.orientation.w) == (0, 0, 1)
    data = np.asarray(msg.data, dtype=np.int8)
    j, i = 6, 21
    assert data[j * n + i] == 100 and data[1 * n + 1] == 0  # data[j*nx+i] = cell (j, i)
    tank = cv.occupancy_to_tank(msg)
    assert np.array_equal(tank.solid, solid)
    assert tank.dx == float(np.float32(dx)) and abs(tank.dx - dx) / dx < 6e-8
    assert tank.origin == (0.0, 0.0)
    assert abs(tank.size[0] - size) < 1e-5


def test_occupancy_non_square_unknown_and_errors():
    solid = np.zeros((3, 5), bool)
    solid[2, 4] = True
    msg = cv.tank_to_occupancy(solid, 0.25, origin=(-1.0, 2.0))
    data = np.asarray(msg.data, np.int8).copy()
    data[0] = -1
    msg.data = data.tobytes()
    t = cv.occupancy_to_tank(wire(msg))
    assert t.solid.shape == (3, 5) and t.solid[2, 4] and t.solid[0, 0]
    assert t.origin == (-1.0, 2.0)
    assert not cv.occupancy_to_tank(msg, unknown_is_solid=False).solid[0, 0]
    rotated = wire(msg)
    rotated.info.origin.orientation.z, rotated.info.origin.orientation.w = 0.7071, 0.7071
    with pytest.raises(ValueError, match="identity orientation"):
        cv.occupancy_to_tank(rotated)
    wrong = wire(msg)
    wrong.info.width = 4
    with pytest.raises(ValueError, match="expected width"):
        cv.occupancy_to_tank(wrong)
    with pytest.raises(ValueError, match="dx must be"):
        cv.tank_to_occupancy(solid, 0.0)


# ---------------------------------------------------------------- metrics: JointState

def test_metrics_round_trip():
    m = {"polarisation": 0.123456789012345, "n_agents": 256.0, "mean_speed": 1e-300,
         "undefined": float("nan"), "clusters": 3}
    msg = wire(reports.metrics_to_msg(m, stamp=10.0))
    assert isinstance(msg, JointState) and list(msg.name) == list(m)
    assert len(msg.velocity) == 0 and len(msg.effort) == 0
    assert msg.header.stamp == Time(sec=10)
    got = reports.msg_to_metrics(msg)
    assert list(got) == list(m)
    for k, v in m.items():
        assert (np.isnan(got[k]) and np.isnan(v)) or got[k] == v
    assert isinstance(got["clusters"], float)


def test_metrics_errors():
    with pytest.raises(ValueError, match="'speed'.*not a number"):
        reports.metrics_to_msg({"speed": "fast"})
    msg = reports.metrics_to_msg({"a": 1.0, "b": 2.0})
    msg.name = ["a", "a"]
    with pytest.raises(ValueError, match="duplicate names"):
        reports.msg_to_metrics(msg)
    msg.name = ["a"]
    with pytest.raises(ValueError, match="1 names but 2 values"):
        reports.msg_to_metrics(msg)


def test_diagnostics():
    st = reports.diagnostic_status("bridge", "WARN", "gaps", {"inf_to_nan": 17926, "fps": 40.04,
                                                          "ok": True})
    arr = wire(reports.diagnostic_array([st], stamp=1.0))
    assert isinstance(arr, DiagnosticArray) and arr.status[0].level == DiagnosticStatus.WARN
    assert reports.diagnostic_values(arr.status[0]) == {"inf_to_nan": "17926", "fps": "40.04",
                                                   "ok": "true"}
    assert reports.diagnostic_status("x", 2, "").level == DiagnosticStatus.ERROR
    with pytest.raises(ValueError, match="diagnostic level"):
        reports.diagnostic_status("x", "bad", "")


# ---------------------------------------------------------------- live: latched tank over loopback

def test_latched_tank_reaches_a_late_subscriber(monkeypatch):
    import rclpy
    from rclpy.context import Context
    from rclpy.executors import SingleThreadedExecutor

    monkeypatch.setenv("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    monkeypatch.setenv("ROS_DOMAIN_ID", "53")
    ctx = Context()
    rclpy.init(context=ctx)
    try:
        node = rclpy.create_node("test_jelly_msgs_latched", context=ctx)
        pub = node.create_publisher(OccupancyGrid, topics.TANK, qos.LATCHED_QOS)
        solid = np.eye(4, dtype=bool)
        pub.publish(cv.tank_to_occupancy(solid, 0.5))
        got = []
        node.create_subscription(OccupancyGrid, topics.TANK, got.append, qos.LATCHED_QOS)
        ex = SingleThreadedExecutor(context=ctx)
        ex.add_node(node)
        deadline = time.monotonic() + 10.0
        while not got and time.monotonic() < deadline:
            ex.spin_once(timeout_sec=0.05)
        ex.shutdown()
        node.destroy_node()
    finally:
        rclpy.shutdown(context=ctx)
    assert got, "latched OccupancyGrid not received"
    assert np.array_equal(cv.occupancy_to_tank(got[0]).solid, solid)
