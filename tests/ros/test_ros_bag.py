"""jelly-bag over real DDS: a recording of the running twin (sim, analysis, bridge) holds every
topic, readable by rosbags and by mcap-ros2-support with the same counts and sim-time log
times; played back into a fresh analysis node it gives the live metrics again; rerun's MCAP
import makes points, a grid and scalars of it; the bridge replays it like a tracking file; a
killed recorder's bag is still read; bad bags are one-line errors."""

from __future__ import annotations

import math
import re
import shutil
import subprocess
import sys
from collections import Counter
from pathlib import Path

import numpy as np
import pytest
from diagnostic_msgs.msg import DiagnosticArray
from nav_msgs.msg import OccupancyGrid
from rclpy.qos import QoSProfile, ReliabilityPolicy
from rclpy.serialization import deserialize_message
from ros_helpers import REPO, NodeProcess, Probe, ros_env
from sensor_msgs.msg import Image, JointState, PointCloud2

from jelly_analysis_node.ros.analysis_node import METRIC_NAMES
from jelly_analysis_node.ros.bag_record import message_class
from jelly_analysis_node.ros.bag_source import load_bag_tracks
from jelly_msgs_py import bags, qos, reports, topics
from jelly_msgs_py import conversions as cv

BAG_COMMAND = "jelly_analysis_node.ros.bag_command"
RERUN = Path(sys.executable).with_name("rerun")
TWIN_TOPICS = {topics.CLOCK, topics.DIAGNOSTICS, topics.TANK, topics.SIM_AGENTS,
               topics.SIM_POSES, topics.SIM_TRACER, topics.SIM_FLOW, topics.SIM_METRICS,
               topics.OBSERVED_AGENTS, topics.OBSERVED_POSES, topics.OBSERVED_METRICS,
               topics.COMPARISON}
REPLAYED = [topics.TANK, topics.SIM_AGENTS, topics.SIM_TRACER, topics.OBSERVED_AGENTS]
FRAMES = 60  # sim agent frames (10 Hz sim) the recording must hold before it is stopped


def recorder_counts(diag: list, name: str) -> dict[str, int]:
    """The latest per-topic message counts of recorder ``name`` on /diagnostics."""
    for _, msg in reversed(diag):
        for s in msg.status:
            if s.name.startswith(name + ":"):
                return {k.removeprefix("messages "): int(v)
                        for k, v in reports.diagnostic_values(s).items()
                        if k.startswith("messages /")}
    return {}


@pytest.fixture(scope="module")
def recording(ros_domains, tmp_path_factory):
    """The twin recorded twice: a bag closed by SIGINT and one whose recorder was killed."""
    domain = ros_domains.next()
    out = tmp_path_factory.mktemp("bags")
    closed, killed = out / "twin", out / "killed"
    with NodeProcess("jelly_sim_node.ros.sim_node", domain, ["-p", "real_time_factor:=2.0"]), \
            NodeProcess("jelly_analysis_node.ros.analysis_node", domain,
                        ["-p", "use_sim_time:=true"]), \
            NodeProcess("jelly_analysis_node.ros.bridge_node", domain,
                        ["-p", f"source:={REPO / 'data' / 'trex_demo'}", "-p",
                         "fit_tank_size:=30.0", "-p", "use_sim_time:=true"]), \
            NodeProcess(BAG_COMMAND, domain, args=["record", "--out", str(closed)]) as rec, \
            NodeProcess(BAG_COMMAND, domain, ["-r", "__node:=killed_recorder"],
                        args=["record", "--out", str(killed), "--flush-period", "0.5"]
                        ) as victim, Probe(domain) as probe:
        diag = probe.collect(DiagnosticArray, topics.DIAGNOSTICS, qos.DIAGNOSTICS_QOS)

        def enough(name: str) -> bool:
            c = recorder_counts(diag, name)
            return (c.get(topics.SIM_AGENTS, 0) >= FRAMES and c.get(topics.COMPARISON, 0) >= 2
                    and c.get(topics.OBSERVED_METRICS, 0) >= FRAMES // 2)

        ok = probe.spin_until(lambda: enough("jelly_bag_recorder") and enough("killed_recorder"),
                              90.0)
        assert ok, rec.output() + victim.output()
        victim.proc.kill()
        victim.proc.wait(5.0)
        assert rec.stop() == 0, rec.output()
    yield closed, killed


# ---------------------------------------------------------------- (a) the bag and its readers


def test_bag_holds_every_topic_with_the_same_counts_for_rosbags_and_mcap(recording):
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory
    from rosbags.rosbag2 import Reader

    closed, _ = recording
    store = bags.typestore()
    by_rosbags: Counter = Counter()
    agents = []  # (log time [ns], header stamp [ns]) of the sim agents
    with Reader(closed) as reader:
        metadata_counts = {c.topic: c.msgcount for c in reader.connections}
        for conn, log_time, raw in reader.messages():
            msg = store.deserialize_cdr(raw, conn.msgtype)  # every message decodes
            by_rosbags[conn.topic] += 1
            if conn.topic == topics.SIM_AGENTS:
                agents.append((log_time, _ns(msg.header.stamp)))
    assert TWIN_TOPICS <= set(by_rosbags), set(metadata_counts)
    assert dict(by_rosbags) == {t: n for t, n in metadata_counts.items() if n}

    by_mcap: Counter = Counter()
    with open(next(closed.glob("*.mcap")), "rb") as fh:
        reader = make_reader(fh, decoder_factories=[DecoderFactory()])
        for _, channel, _, decoded in reader.iter_decoded_messages():
            assert decoded is not None
            by_mcap[channel.topic] += 1
    assert by_mcap == by_rosbags

    # the twin's rates over the recorded sim time, and log times in sim time
    assert by_rosbags[topics.TANK] == 1
    stamps = np.array([s for _, s in agents]) * 1e-9
    assert np.all(np.diff(stamps) > 0)
    steps = np.round(np.diff(stamps) / 0.1)
    assert np.allclose(np.diff(stamps), 0.1 * steps, atol=1e-6)  # 10 Hz of sim time
    assert len(stamps) >= 0.9 * (steps.sum() + 1)  # at most a tenth lost (best effort)
    lag = np.array([(log - s) * 1e-9 for log, s in agents])
    # log time: the latest /clock at receipt (which can come just after the frame; on a
    # loaded machine the recorder takes frames some /clock ticks of 10 ms late)
    assert abs(np.median(lag)) <= 0.05 and np.abs(lag).max() < 1.0, lag
    assert by_rosbags[topics.SIM_TRACER] >= 0.8 * (stamps[-1] - stamps[0]) * 2  # 2 Hz sim


# ---------------------------------------------------------------- (b) replay into a fresh node


def _metrics_by_stamp(messages) -> dict[int, dict[str, float]]:
    return {_ns(msg.header.stamp): reports.msg_to_metrics(msg) for msg in messages}


def _same(a: float, b: float) -> bool:
    return (math.isnan(a) and math.isnan(b)) or a == b


def test_played_back_bag_gives_the_live_metrics_again(recording, ros_domain):
    closed, _ = recording
    bag = bags.Bag(closed)
    live = {s: _metrics_by_stamp(deserialize_message(m.data, JointState)
                                 for m in bag.messages([t]))
            for s, t in (("sim", topics.SIM_METRICS), ("observed", topics.OBSERVED_METRICS))}
    input_stamps = {s: set(_cloud_stamps(bag, t)) for s, t in (
        ("sim", topics.SIM_AGENTS), ("observed", topics.OBSERVED_AGENTS))}

    with NodeProcess("jelly_analysis_node.ros.analysis_node", ros_domain,
                     ["-p", "use_sim_time:=true"]) as node, \
            Probe(ros_domain) as probe:
        got = {"sim": probe.collect(JointState, topics.SIM_METRICS, qos.METRICS_QOS),
               "observed": probe.collect(JointState, topics.OBSERVED_METRICS, qos.METRICS_QOS)}
        # The node's first frames with a tank and a tracer take long enough (imports,
        # compilation) for the replay's first frames to be lost: a frame of each stream at
        # the stamp of the bag's first tracer, with it and the bag's tank, warms it up (a
        # later stamp would put the bag's frames before its last comparison).
        tank = next(bag.messages([topics.TANK])).data
        tracer = next(bag.messages([topics.SIM_TRACER])).data
        warm_stamp = deserialize_message(tracer, Image).header.stamp
        cloud = cv.agents_to_cloud(np.array([[5.0, 5.0], [6.0, 5.0], [20.0, 20.0]]),
                                   stamp=warm_stamp)
        probe.publisher(OccupancyGrid, topics.TANK, qos.LATCHED_QOS).publish(tank)
        warm = [(probe.publisher(Image, topics.SIM_TRACER, qos.SENSOR_QOS), tracer)] + [
            (probe.publisher(PointCloud2, t, qos.SENSOR_QOS), cloud)
            for t in (topics.SIM_AGENTS, topics.OBSERVED_AGENTS)]
        warmed = lambda: any(not math.isnan(reports.msg_to_metrics(m)["tracer_time"])
                             for _, m in got["sim"]) and got["observed"]
        assert probe.publish_until(warm, warmed, 60.0), node.output()
        for stream in got.values():
            stream.clear()
        with NodeProcess(BAG_COMMAND, ros_domain, args=[
                "play", str(closed), "--rate", "0.5", "--topics", *REPLAYED,
                "--wait-for-subscribers", str(len(REPLAYED))]) as player:
            assert probe.spin_until(lambda: not player.alive(), 120.0), player.output()
            assert player.stop() == 0, player.output()
        probe.spin_for(1.5)
        assert node.alive(), node.output()
    for stream in ("sim", "observed"):
        replayed = _metrics_by_stamp(m for _, m in got[stream])
        # frames whose input the recorder got and whose live metrics it got too; played at
        # half speed, a node on a loaded machine still drops some (best-effort clouds)
        common = sorted(input_stamps[stream] & set(live[stream]) - {_ns(warm_stamp)})
        assert len(set(common) & set(replayed)) >= 0.6 * len(common), (stream, len(replayed))
        # The same input: the frame and the tracer it was analysed with. The node takes the
        # latest tracer it has received, so which one depends on the order frames and
        # tracers arrive in (a loaded node falls behind on one topic): only frames analysed
        # with the same tracer are compared; the observed stream has none.
        same_input = [s for s in common if s in replayed and _same(
            replayed[s]["tracer_time"], live[stream][s]["tracer_time"])]
        if stream == "observed":
            assert len(same_input) == len(set(common) & set(replayed))
        assert len(same_input) >= FRAMES // 4, (stream, [
            (s, live[stream][s]["tracer_time"], replayed.get(s, {}).get("tracer_time"))
            for s in common if s not in same_input])
        differ = {s: {k: (replayed[s][k], live[stream][s][k]) for k in METRIC_NAMES
                      if not _same(replayed[s][k], live[stream][s][k])} for s in same_input}
        assert {s: d for s, d in differ.items() if d} == {}, stream


def _ns(stamp) -> int:
    return stamp.sec * 10**9 + stamp.nanosec


def _cloud_stamps(bag: bags.Bag, topic: str) -> list[int]:
    return [_ns(deserialize_message(m.data, PointCloud2).header.stamp)
            for m in bag.messages([topic])]


# ---------------------------------------------------------------- (c) rerun's MCAP import


@pytest.mark.skipif(not RERUN.exists(), reason="no rerun CLI beside this Python")
def test_rerun_imports_the_bag_as_points_a_grid_and_scalars(recording, tmp_path):
    closed, _ = recording
    rrd = tmp_path / "twin.rrd"
    run = subprocess.run([str(RERUN), "mcap", "convert", str(next(closed.glob("*.mcap"))),
                          "-o", str(rrd)], capture_output=True, text=True, timeout=120,
                         check=False)
    assert run.returncode == 0, run.stderr
    listing = subprocess.run([str(RERUN), "rrd", "print", str(rrd)], capture_output=True,
                             text=True, timeout=120, check=False)
    assert listing.returncode == 0, listing.stderr
    rows: Counter = Counter()  # (entity, component) -> rows
    for line in listing.stdout.splitlines():
        m = re.search(r"with (\d+) rows .* - (\S+) - data columns: \[(.*)\]", line)
        if m:
            for column in m.group(3).split():
                rows[m.group(2), column] += int(m.group(1))
    counts = bags.Bag(closed).topics
    for topic in (topics.SIM_AGENTS, topics.OBSERVED_AGENTS):  # every cloud a Points3D
        assert rows[topic, "Points3D:positions"] == counts[topic].count, topic
    assert rows[topics.TANK, "GridMap:data"] == 1
    # JointState metrics as scalar series, one row per message
    assert rows[topics.SIM_METRICS + "/position", "Scalars:scalars"] == \
        counts[topics.SIM_METRICS].count


# ---------------------------------------------------------------- the bridge and a killed bag


def test_bridge_replays_a_bag_like_a_tracking_file(recording, ros_domain):
    closed, _ = recording
    speed = 1.0
    recorded = []  # (stamp [s], agents) of the bag's observed clouds
    for m in bags.Bag(closed).messages([topics.OBSERVED_AGENTS]):
        msg = deserialize_message(m.data, PointCloud2)
        recorded.append((cv.stamp_to_sec(msg.header.stamp), cv.cloud_to_agents(msg)))
    key = lambda a: np.nan_to_num(a.positions, nan=-1e30).tobytes()
    frame_of = {key(a): k for k, (_, a) in enumerate(recorded)}
    deep = QoSProfile(depth=1000, reliability=ReliabilityPolicy.BEST_EFFORT)
    with Probe(ros_domain) as probe:
        clouds = probe.collect(PointCloud2, topics.OBSERVED_AGENTS, deep, transform=lambda m: (
            cv.stamp_to_sec(m.header.stamp), cv.cloud_to_agents(m)))
        with NodeProcess("jelly_analysis_node.ros.bridge_node", ros_domain, [
                "-p", f"source:={closed}", "-p", f"replay_speed:={speed}",
                "-p", "wait_for_subscribers:=1"]) as bridge:
            assert probe.spin_until(lambda: "replay finished" in bridge.output(), 60.0), \
                bridge.output()
            probe.spin_for(0.5)
            log = bridge.output()
    # every published frame is a recorded one (ids: the bag's, in order), in order, and
    # spaced as recorded over the replay speed
    published = [cloud for _, cloud in clouds]
    frames = [frame_of[key(a)] for _, a in published]
    assert all(np.array_equal(a.ids, recorded[0][1].ids) for _, a in published)
    assert frames == sorted(frames)
    assert len(frames) >= 0.9 * len(recorded) >= FRAMES // 2, (
        sorted(set(range(len(recorded))) - set(frames)), log[-800:])
    first_pub, first_rec = published[0][0], recorded[frames[0]][0]
    offsets = [(t - first_pub) * speed - (recorded[k][0] - first_rec)
               for (t, _), k in zip(published, frames)]
    assert np.abs(offsets).max() < 1e-6


def test_a_killed_recorder_leaves_a_readable_bag(recording):
    _, killed = recording
    assert not (killed / bags.METADATA_FILE).exists()  # it never closed the bag
    bag = bags.Bag(killed)
    assert not bag.complete and TWIN_TOPICS - {topics.COMPARISON} <= set(bag.topics)
    n = Counter()
    last = -1
    for m in bag.messages():
        deserialize_message(m.data, message_class(m.type))  # a known type that decodes
        assert m.log_time >= last
        last = m.log_time
        n[m.topic] += 1
    assert n == Counter({t: info.count for t, info in bag.topics.items() if info.count})
    assert n[topics.SIM_AGENTS] >= FRAMES // 2
    tracks = load_bag_tracks(killed, topics.SIM_AGENTS)
    assert tracks.n_frames == n[topics.SIM_AGENTS] and tracks.fps == pytest.approx(10.0)
    assert "unclosed" in " ".join(tracks.qa.notes)


# ---------------------------------------------------------------- bad input


def _run(*args: str, domain: int, timeout: float = 60.0) -> subprocess.CompletedProcess:
    return subprocess.run([sys.executable, "-m", BAG_COMMAND, *args], env=ros_env(domain),
                          capture_output=True, text=True, timeout=timeout, cwd=REPO,
                          check=False)


def test_bad_bags_and_topics_are_one_line_errors(recording, ros_domain, tmp_path):
    closed, _ = recording
    empty = tmp_path / "empty"
    empty.mkdir()
    corrupt = tmp_path / "corrupt"
    shutil.copytree(closed, corrupt)
    mcap = next(corrupt.glob("*.mcap"))
    mcap.write_bytes(mcap.read_bytes()[:-200])  # no footer, and metadata.yaml says closed
    cut = tmp_path / "cut"
    cut.mkdir()
    (cut / "cut.mcap").write_bytes(b"\x89MCAP0\r\n" + b"\x01\x05")
    cases = [(("play", str(tmp_path / "missing")), "no such bag"),
             (("play", str(empty)), "not a bag"),
             (("play", str(corrupt)), "cannot read the bag"),
             (("play", str(cut)), "not a readable bag"),
             (("play", str(closed), "--topics", "/jelly/nothing"), "no topic /jelly/nothing"),
             (("record", "--out", str(closed)), "exists already"),
             (("record", "--out", str(tmp_path / "x"), "--topics", "not a topic"),
              "not a topic name")]
    for args, reason in cases:
        run = _run(*args, domain=ros_domain)
        lines = run.stderr.strip().splitlines()
        assert run.returncode == 2 and len(lines) == 1 and reason in lines[0], (args, run.stderr)
    assert not (tmp_path / "x").exists()
