"""jelly_msgs_py.bags without ROS: a bag written and read back (rosbags for the CDR), the
complete chunks of a bag whose writer never closed it, one-line errors for bad bags; and
tracking.tracks_from_frames, the table the bridge builds from a bag's frames."""

from __future__ import annotations

import shutil

import numpy as np
import pytest

from jelly_analysis_node.tracking import QAReport, tracks_from_frames
from jelly_msgs_py import bags

STRING = "std_msgs/msg/String"


def cdr(text: str) -> bytes:
    store = bags.typestore()
    return bytes(store.serialize_cdr(store.types[STRING](data=text), STRING))


def write(path, n: int, flush_at: int | None = None, close: bool = True) -> bags.BagWriter:
    writer = bags.BagWriter(path)
    writer.add_topic("/jelly/a", STRING)
    writer.add_topic("/diagnostics", "diagnostic_msgs/msg/DiagnosticArray")
    for k in range(n):
        writer.write("/jelly/a", 10**8 * k, cdr(f"m{k}"))
        if k == flush_at:
            writer.flush()
    if close:
        writer.close()
    return writer


def texts(bag: bags.Bag) -> list[str]:
    store = bags.typestore()
    return [store.deserialize_cdr(m.data, m.type).data for m in bag.messages()]


def test_a_bag_reads_back_in_order_with_its_counts(tmp_path):
    write(tmp_path / "b", 25)
    bag = bags.Bag(tmp_path / "b")
    assert bag.complete and (tmp_path / "b" / bags.METADATA_FILE).exists()
    assert bag.topics["/jelly/a"] == (STRING, 25) and bag.topics["/diagnostics"].count == 0
    assert texts(bag) == [f"m{k}" for k in range(25)]
    assert [m.log_time for m in bag.messages(["/jelly/a"])] == [10**8 * k for k in range(25)]
    assert bags.recorded_by_default("/jelly/x/y") and bags.recorded_by_default("/clock")
    assert not bags.recorded_by_default("/rosout")


def test_an_unclosed_bag_keeps_the_messages_up_to_its_last_flush(tmp_path):
    writer = write(tmp_path / "b", 25, flush_at=9, close=False)
    shutil.copytree(tmp_path / "b", tmp_path / "killed")  # the files as a kill leaves them
    writer.close()
    bag = bags.Bag(tmp_path / "killed")
    assert not bag.complete and bag.topics["/jelly/a"].count == 10
    assert texts(bag) == [f"m{k}" for k in range(10)]


def test_bad_bags_are_one_line_errors(tmp_path):
    write(tmp_path / "b", 5)
    (tmp_path / "empty").mkdir()
    (tmp_path / "garbage").mkdir()
    (tmp_path / "garbage" / "garbage.mcap").write_bytes(b"not an mcap file" * 10)
    cut = tmp_path / "cut"
    shutil.copytree(tmp_path / "b", cut)
    (cut / "b.mcap").write_bytes((cut / "b.mcap").read_bytes()[:-100])
    for path, reason in ((tmp_path / "none", "no such bag"), (tmp_path / "empty", "not a bag"),
                         (tmp_path / "garbage", "not a readable bag"),
                         (cut, "cannot read the bag")):
        with pytest.raises(bags.BagError, match=reason) as err:
            bags.Bag(path)
        assert "\n" not in str(err.value) and str(path) in str(err.value)
    with pytest.raises(bags.BagError, match="no topic /jelly/b in the bag; it holds"):
        list(bags.Bag(tmp_path / "b").messages(["/jelly/b"]))
    with pytest.raises(bags.BagError, match="exists already"):
        bags.BagWriter(tmp_path / "b")
    with pytest.raises(bags.BagError, match="not a ROS 2 Jazzy message"):
        bags.BagWriter(tmp_path / "c").add_topic("/jelly/c", "my_msgs/msg/Thing")


def test_tracks_from_frames_keeps_ids_gaps_and_the_stamps():
    stamps = [2.0, 2.1, 2.2, 2.3]
    frames = [(np.array([3, 7]), np.array([[1.0, 1.0], [5.0, 5.0]])),
              (np.array([7]), np.array([[5.1, 5.0]])),  # id 3 unseen: a gap
              (np.array([3, 7]), np.array([[1.2, 1.0], [np.inf, 5.0]])),
              (np.array([3, 7, 7]), np.array([[1.3, 1.0], [5.3, 5.0], [9.0, 9.0]]))]
    tracks = tracks_from_frames("bag /t", "rosbag", stamps, frames, QAReport("bag", "rosbag"))
    assert tracks.ids.tolist() == [3, 7] and tracks.n_frames == 4
    assert tracks.fps == pytest.approx(10.0) and np.allclose(tracks.time, stamps)
    assert np.isnan(tracks.positions[1, 0]).all() and tracks.positions[3, 1].tolist() == [5.3, 5.0]
    assert tracks.qa.gaps == 2 and tracks.qa.inf_to_nan == 1 and tracks.qa.duplicate_rows == 1
    fixed = tracks_from_frames("bag /t", "rosbag", stamps, frames, QAReport("bag", "rosbag"),
                               fps=4.0)
    assert fixed.fps == 4.0 and np.allclose(fixed.time, np.arange(4) / 4.0)
