"""A bag as the bridge's ``source``: one PointCloud2 or PoseArray topic of a rosbag2 bag (a
recording of the twin or of a tracker) read as `Tracks`, so it replays like a tracking file.

The topic: ``topic`` if given; else ``/jelly/observed/agents`` if the bag holds messages of
it, else its only PointCloud2 topic with messages, else its only such PoseArray topic. Each message is a frame at its header
stamp (its log time when the stamp is zero); ids are the cloud's ``id`` field (a PoseArray's
order). Positions are taken as tank metres, as the twin publishes them; a message that cannot
be decoded is a malformed row of the QA (with its index in the topic), never fatal.
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
from geometry_msgs.msg import PoseArray
from rclpy.serialization import deserialize_message
from sensor_msgs.msg import PointCloud2

from jelly_analysis_node.tracking import QAReport, RowIssue, Tracks, tracks_from_frames
from jelly_msgs_py import bags, topics
from jelly_msgs_py import conversions as cv

FORMAT = "rosbag"
_CLOUD, _POSES = "sensor_msgs/msg/PointCloud2", "geometry_msgs/msg/PoseArray"
_DECODE = {_CLOUD: (PointCloud2, cv.cloud_to_agents), _POSES: (PoseArray, cv.posearray_to_agents)}


def is_bag(source: Any) -> bool:
    """True for a rosbag2 folder (metadata.yaml or .mcap files) or an .mcap file."""
    if not isinstance(source, (str, Path)) or not str(source):
        return False
    p = Path(source)
    if p.is_dir():
        return (p / bags.METADATA_FILE).exists() or any(p.glob("*.mcap"))
    return p.suffix == ".mcap"


def agent_topic(bag: bags.Bag, topic: str = "") -> str:
    """The topic to read (module doc); BagError if it is missing, of another type, or not
    unique."""
    if topic:
        bag.check_topics([topic])
        if bag.topics[topic].type not in _DECODE:
            raise bags.BagError(bag.path, f"{topic} is a {bag.topics[topic].type}, not a "
                                "PointCloud2 or PoseArray")
        return topic
    observed = bag.topics.get(topics.OBSERVED_AGENTS)
    if observed is not None and observed.type == _CLOUD and observed.count:
        return topics.OBSERVED_AGENTS
    for msgtype in _DECODE:
        found = sorted(t for t, info in bag.topics.items() if info.type == msgtype and info.count)
        if len(found) == 1:
            return found[0]
        if found:
            raise bags.BagError(bag.path, f"several {msgtype.rsplit('/', 1)[1]} topics "
                                f"({', '.join(found)}); set bag_topic")
    raise bags.BagError(bag.path, "no PointCloud2 or PoseArray topic in the bag")


def load_bag_tracks(source: str | Path, topic: str = "", *, fps: float | None = None,
                    **options: Any) -> Tracks:
    """The agents of one topic of the bag ``source`` (module doc) as Tracks; ``options`` go
    to `tracks_from_frames` (jump_factor, jump_threshold). BagError for a bag that cannot
    be read, TrackingFileError for a topic without a frame."""
    bag = bags.Bag(source)
    name = agent_topic(bag, topic)
    msg_type, decode = _DECODE[bag.topics[name].type]
    qa = QAReport(source=f"{source} {name}", format=FORMAT)
    if not bag.complete:
        qa.notes.append("an unclosed bag (its recorder was stopped abruptly): its complete "
                        "chunks are read")
    stamps, frames = [], []
    for index, message in enumerate(bag.messages([name])):
        try:
            msg = deserialize_message(message.data, msg_type)
            agents = decode(msg)
        except Exception as err:  # noqa: BLE001 - any undecodable message is a counted row
            qa.add_rows("malformed", 1, [RowIssue(name, index, f"message {index}: {err}")])
            continue
        stamp = msg.header.stamp
        stamps.append(cv.stamp_to_sec(stamp) if stamp.sec or stamp.nanosec
                      else message.log_time * 1e-9)
        frames.append((agents.ids, np.asarray(agents.positions)))
    return tracks_from_frames(f"{source} {name}", FORMAT, stamps, frames, qa, fps=fps, **options)
