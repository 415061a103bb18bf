"""jelly-bridge-node over real DDS: every real tracking format of ../shared/data/tracking
(TRex, idtracker.ai, FastTrack, SLEAP) plus CSV and MOT is replayed frame by frame with the
file's values (calibrated where asked), the QA counts reach /diagnostics, broken files are an
ERROR status without a crash, and a live tracker topic is relayed and checked."""

from __future__ import annotations

import shutil
from pathlib import Path

import numpy as np
import pytest
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from geometry_msgs.msg import Pose, PoseArray
from ros_helpers import REPO, SHARED_TRACKING, NodeProcess, Probe
from sensor_msgs.msg import PointCloud2, PointField

from jelly_analysis_node.tracking import Calibration, load_tracks
from jelly_msgs_py import conversions as cv
from jelly_msgs_py import qos, reports, topics

STARTUP = 40.0
TREX = SHARED_TRACKING / "trex_sunbleak1024" / "window_fish0-39_frames0-1999"
IDT = SHARED_TRACKING / "idtrackerai_trajectorytools" / "test_trajectories_idtrackerai.npy"
FAST = SHARED_TRACKING / "fasttrack_zfj001" / "tracking.txt"
SLEAP = SHARED_TRACKING / "sleap_fly_courtship" / "predictions.analysis.h5"
TREX_CAL = REPO / "config" / "calibration_trex_demo.yaml"

pytestmark = pytest.mark.skipif(not SHARED_TRACKING.is_dir(),
                                reason=f"shared tracking data not at {SHARED_TRACKING}")

CSV_TEXT = """frame,id,x,y
0,0,10,10
0,1,20,20
1,0,11,10
1,1,inf,21
2,0,12,abc
2,1,22,22
3,0,13,10
3,0,13.5,10
3,1,nan,nan
4,0,14,10,5,6
4,1,24,24
5,0,15,10
5,1,25,25
"""
MOT_TEXT = """1,1,100,200,10,20,0.9,-1,-1,-1
1,2,300,400,10,20,0.8,-1,-1,-1
1,-1,50,50,5,5,0.3,-1,-1,-1
2,1,102,201,10,20,0.9,-1,-1,-1
2,2,301,402,10,20,0.8,-1,-1,-1
3,1,104,202,10,20,0.9,-1,-1,-1
3,2,302,404,10,20,0.8,-1,-1,-1
"""


def bridge_args(name: str, source: Path, *params: str) -> list[str]:
    return ["-r", f"__node:=bridge_{name}", "-r", f"{topics.OBSERVED_AGENTS}:=/test/{name}/agents",
            "-r", f"{topics.OBSERVED_POSES}:=/test/{name}/poses",
            "-p", f"source:={source}", "-p", "wait_for_subscribers:=1",
            *(a for p in params for a in ("-p", p))]


@pytest.fixture(scope="module")
def files(tmp_path_factory):
    d = tmp_path_factory.mktemp("tracking")
    (d / "tracks.csv").write_text(CSV_TEXT)
    (d / "tracks_mot.txt").write_text(MOT_TEXT)
    broken = d / "broken_trex"
    broken.mkdir()
    src = TREX / "reversals3m_1024_dotbot_20181025_105202.stitched_fish0.npz"
    data = src.read_bytes()
    (broken / src.name).write_bytes(data[: len(data) // 3])
    shutil.copy(TREX / "reversals3m_1024_dotbot_20181025_105202.stitched_fish1.npz", broken)
    return d


#: name -> (source, bridge parameters, load_tracks arguments for the expected values)
def cases(files: Path) -> dict[str, tuple]:
    return {
        "trex": (TREX, ["frame_step:=20", "replay_speed:=20.0",
                        f"calibration_file:={TREX_CAL}"],
                 {"calibration": TREX_CAL}, 20),
        "idtracker": (IDT, ["frame_step:=5", "replay_speed:=7.0"], {}, 5),
        "fasttrack": (FAST, ["frame_step:=2", "replay_speed:=3.0"], {}, 2),
        "sleap": (SLEAP, ["frame_step:=30", "replay_speed:=40.0", "fps:=30.0"],
                  {"fps": 30.0}, 30),
        "csv": (files / "tracks.csv", ["replay_speed:=4.0", "fps:=10.0"], {"fps": 10.0}, 1),
        "mot": (files / "tracks_mot.txt", ["replay_speed:=4.0", "fps:=10.0"],
                {"fps": 10.0}, 1),
    }


@pytest.fixture(scope="module")
def replay(files, ros_domains):
    """Every format replayed by its own bridge process, all in one domain."""
    domain = ros_domains.next()
    procs = []
    with Probe(domain) as probe:
        try:
            received = {}
            for name, (source, params, _, _) in cases(files).items():
                received[name] = probe.collect(PointCloud2, f"/test/{name}/agents",
                                               qos.SENSOR_QOS)
                procs.append(NodeProcess("jelly_analysis_node.ros.bridge_node", domain,
                                         bridge_args(name, source, *params)))
            for name, source in (("broken", files / "broken_trex"),
                                 ("missing", files / "no_such_file.npy")):
                procs.append(NodeProcess("jelly_analysis_node.ros.bridge_node", domain,
                                         bridge_args(name, source)))
            diag = probe.collect(DiagnosticArray, topics.DIAGNOSTICS, qos.DIAGNOSTICS_QOS)

            def finished() -> dict[str, DiagnosticStatus]:
                last = {}
                for _, m in diag:
                    for s in m.status:
                        last[s.name.split(":")[0]] = s
                return last

            def done() -> bool:
                last = finished()
                return all(f"bridge_{n}" in last for n in (*received, "broken", "missing")) and \
                    all(reports.diagnostic_values(last[f"bridge_{n}"]).get("finished") == "true"
                        for n in received)

            ok = probe.spin_until(done, STARTUP)
            assert ok, "\n\n".join(p.output()[-3000:] for p in procs)
            probe.spin_for(1.1)  # the diagnostics after the last frame
            yield received, finished(), procs
        finally:
            for p in procs:
                p.__exit__(None, None, None)


def level(status: DiagnosticStatus) -> int:
    return status.level[0] if isinstance(status.level, bytes) else int(status.level)


@pytest.mark.parametrize("name", ["trex", "idtracker", "fasttrack", "sleap", "csv", "mot"])
def test_each_format_is_replayed_with_the_files_values(replay, files, name):
    received, _, _ = replay
    source, _, load_args, step = cases(files)[name]
    tracks = load_tracks(source, **load_args)
    expected = tracks.positions[::step].astype(np.float32)  # (frames, ids, 2)
    times = (tracks.time if np.isfinite(tracks.time).all() else tracks.frames / 25.0)[::step]
    speed = {"trex": 20.0, "idtracker": 7.0, "fasttrack": 3.0, "sleap": 40.0, "csv": 4.0,
             "mot": 4.0}[name]
    msgs = [m for _, m in received[name]]
    assert len(msgs) >= max(2, len(expected) // 10), f"{len(msgs)} of {len(expected)} frames"
    matched = []
    for m in msgs:
        a = cv.cloud_to_array(m)
        assert m.width == tracks.n_ids and np.array_equal(a["id"], tracks.ids)
        got = np.stack([a["x"], a["y"]], axis=1)
        hits = [k for k in range(len(expected))
                if np.array_equal(got, expected[k], equal_nan=True)]
        assert hits, f"{name}: a message matches no frame of the file"
        assert np.isnan(a["theta"]).all() and np.isnan(a["bell_phase"]).all()
        matched.append((hits[0], m.header.stamp.sec * 10**9 + m.header.stamp.nanosec))
    ks = [k for k, _ in matched]
    assert ks == sorted(ks)  # in file order
    (k0, s0), (k1, s1) = matched[0], matched[-1]
    assert abs((s1 - s0) * 1e-9 * speed - (times[k1] - times[k0])) < 1e-6 * speed


@pytest.mark.parametrize("name", ["trex", "idtracker", "fasttrack", "sleap", "csv", "mot"])
def test_qa_counts_reach_diagnostics(replay, files, name):
    _, status, _ = replay
    source, _, load_args, _ = cases(files)[name]
    qa = load_tracks(source, **load_args).qa
    s = status[f"bridge_{name}"]
    values = reports.diagnostic_values(s)
    for key in ("frames", "ids", "observed_points", "missing_points", "gaps", "nan_in_file",
                "inf_to_nan", "partial_points", "malformed_rows", "duplicate_rows",
                "ignored_rows", "id_switches"):
        assert values[key] == str(qa.summary()[key]), key
    assert level(s) == (DiagnosticStatus.WARN[0] if qa.problems else DiagnosticStatus.OK[0])
    if name == "trex":
        assert values["outside_tank"] == str(qa.outside_tank) and values["calibration"] == \
            "scale_offset"
    if name == "csv":
        assert values["malformed_rows"] == "2" and values["duplicate_rows"] == "1"
        assert values["inf_to_nan"] == "1" and "tracks.csv:6" in values["malformed_examples"]
        assert "uncalibrated: positions in" in s.message  # on every status
    if name == "mot":
        assert values["ignored_rows"] == "1"
    if name == "fasttrack":
        assert "replayed at 25 fps" in values["notes"]


def test_unreadable_files_are_an_error_status_not_a_crash(replay):
    _, status, procs = replay
    for name in ("broken", "missing"):
        s = status[f"bridge_{name}"]
        assert level(s) == DiagnosticStatus.ERROR[0] and "cannot read" in s.message, s.message
    assert all(p.alive() for p in procs)


def test_live_tracker_points_and_poses_are_calibrated_counted_and_relayed(tmp_path, ros_domain):
    cal = tmp_path / "cal.yaml"
    cal.write_text("type: scale_offset\nscale: 0.01\noffset: [0.0, 3.0]\nflip_y: true\n"
                   "tank_size: 3.0\n")
    with NodeProcess("jelly_analysis_node.ros.bridge_node", ros_domain,
                     ["-p", f"calibration_file:={cal}"]) as proc, Probe(ros_domain) as probe:
        out = probe.collect(PointCloud2, topics.OBSERVED_AGENTS, qos.SENSOR_QOS)
        poses_out = probe.collect(PoseArray, topics.OBSERVED_POSES, qos.SENSOR_QOS)
        diag = probe.collect(DiagnosticArray, topics.DIAGNOSTICS, qos.DIAGNOSTICS_QOS)
        points = probe.publisher(PointCloud2, topics.TRACKER_POINTS, qos.SENSOR_QOS)
        poses = probe.publisher(PoseArray, topics.TRACKER_POSES, qos.SENSOR_QOS)
        assert probe.wait_for_subscribers(points, timeout=STARTUP), proc.output()
        assert probe.wait_for_subscribers(poses, timeout=STARTUP)
        px = np.array([[100.0, 100.0], [np.nan, 50.0], [np.inf, 20.0], [400.0, 150.0],
                       [150.0, 120.0]])
        ids = np.array([3, 5, 8, 9, 12])
        cloud = cv.agents_to_cloud(px, ids=ids, stamp=7.5)
        bad = PointCloud2(height=1, width=1, point_step=4, row_step=4)
        bad.fields = [PointField(name="x", offset=0, datatype=PointField.FLOAT32, count=1)]
        bad.data = bytes(4)
        pa = PoseArray(header=cv.make_header(8.0))
        pa.poses = [Pose() for _ in range(2)]
        pa.poses[0].position.x, pa.poses[0].position.y = 50.0, 60.0
        pa.poses[1].position.x, pa.poses[1].position.y = 250.0, 260.0
        # Until both relays have come back: the two output topics are matched and
        # delivered independently (best effort), so one may lag the other.
        assert probe.publish_until([(points, cloud), (points, bad), (poses, pa)],
                                   lambda: len({cv.stamp_to_sec(m.header.stamp)
                                                for _, m in out}) >= 2 and bool(poses_out))
        by_stamp = {cv.stamp_to_sec(m.header.stamp): m for _, m in out}
        a = cv.cloud_to_agents(by_stamp[7.5])
        with np.errstate(invalid="ignore"):  # inf * 0 in the matrix product
            want = Calibration.from_yaml(cal).apply(px.astype(np.float32).astype(np.float64))
        want[~np.isfinite(want).all(axis=1)] = np.nan
        np.testing.assert_array_equal(a.positions, want.astype(np.float32).astype(np.float64))
        np.testing.assert_array_equal(a.ids, ids)
        b = cv.cloud_to_agents(by_stamp[8.0])
        np.testing.assert_allclose(b.positions, [[0.5, 2.4], [2.5, 0.4]], rtol=1e-6)
        assert np.isnan(b.theta).all()  # live_heading false: a PoseArray yaw is no heading
        assert poses_out and all(np.isfinite(cv.posearray_to_agents(m).positions).all()
                                 for _, m in poses_out)

        def counted():
            for _, m in diag:
                v = reports.diagnostic_values(m.status[0])
                if int(v.get("malformed", 0)) >= 1 and int(v.get("inf_points", 0)) >= 1:
                    return v
            return None

        assert probe.spin_until(lambda: counted() is not None, 5.0)
        v = counted()
        assert int(v["nan_points"]) >= 1 and int(v["outside_tank"]) >= 1  # x = 4 m > 3 m
        assert "no field 'y'" in v["last_error"] and proc.alive()
