"""QoS profiles of the jelly twin (see ``topics.TOPICS`` for which topic uses which).

- ``SENSOR_QOS``: streams (agents, poses, tracer, flow, observed agents). Best effort,
  volatile, keep last 5, the same as ``rclpy.qos.qos_profile_sensor_data``: a late or lost
  sample is replaced by the next one, and a slow viewer never backs up the simulation.
  A best-effort *subscription* also matches reliable publishers, so the bridge subscribes to
  live tracker topics with it.
- ``LATCHED_QOS``: static data (``/jelly/tank``). Reliable, transient local, keep last 1:
  a subscriber that joins later still gets the last message. Subscribers must use it too
  (a volatile subscriber does not receive the stored sample).
- ``METRICS_QOS``: metrics and comparison. Reliable, volatile, keep last 10: small,
  low-rate messages that the analysis should not lose.
- ``CLOCK_QOS``: ``/clock``. Best effort, keep last 1, as rclpy's TimeSource subscribes.
- ``DIAGNOSTICS_QOS``: ``/diagnostics``. Reliable, volatile, keep last 10 (like the
  system default used by diagnostic_updater and the aggregator).
- ``SERVICE_QOS``: the nodes' services and their clients. Reliable, volatile, keep last
  100: the default keeps 10, so of a burst of calls (50 ``~/reset`` at once) the rest
  were dropped unanswered and their callers waited forever.
"""

from __future__ import annotations

from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

from jelly_msgs_py import topics as _t


def _profile(reliability: ReliabilityPolicy, durability: DurabilityPolicy, depth: int) -> QoSProfile:
    return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=depth, reliability=reliability,
                      durability=durability)


SENSOR_QOS = _profile(ReliabilityPolicy.BEST_EFFORT, DurabilityPolicy.VOLATILE, 5)
LATCHED_QOS = _profile(ReliabilityPolicy.RELIABLE, DurabilityPolicy.TRANSIENT_LOCAL, 1)
METRICS_QOS = _profile(ReliabilityPolicy.RELIABLE, DurabilityPolicy.VOLATILE, 10)
CLOCK_QOS = _profile(ReliabilityPolicy.BEST_EFFORT, DurabilityPolicy.VOLATILE, 1)
DIAGNOSTICS_QOS = _profile(ReliabilityPolicy.RELIABLE, DurabilityPolicy.VOLATILE, 10)
SERVICE_QOS = _profile(ReliabilityPolicy.RELIABLE, DurabilityPolicy.VOLATILE, 100)

PROFILES: dict[str, QoSProfile] = {
    "SENSOR_QOS": SENSOR_QOS,
    "LATCHED_QOS": LATCHED_QOS,
    "METRICS_QOS": METRICS_QOS,
    "CLOCK_QOS": CLOCK_QOS,
    "DIAGNOSTICS_QOS": DIAGNOSTICS_QOS,
}


def qos_for(topic: str) -> QoSProfile:
    """The profile of one of the twin's topics (``topics.TOPICS``); KeyError if unknown."""
    for spec in _t.TOPICS:
        if spec.name == topic:
            return PROFILES[spec.qos]
    raise KeyError(f"{topic!r} is not a topic of the jelly twin (see jelly_msgs_py.topics.TOPICS)")
