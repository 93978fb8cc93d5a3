"""The QoS presets of the gamma_loc topics (DESIGN.md s.4), shared by nodes and tools.

``latched_qos``: reliable + transient local (images, dwell records, the map, goals, mission
state: a late subscriber gets the last message(s)); ``reliable_qos``: reliable, volatile (the
events stream); ``sensor_qos``: best effort, volatile (odometry subscriptions).
"""

from __future__ import annotations

from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy


def latched_qos(depth: int = 1) -> QoSProfile:
    """Reliable, transient local: late subscribers get the last message(s)."""
    return _reliable(depth, DurabilityPolicy.TRANSIENT_LOCAL)


def reliable_qos(depth: int = 100) -> QoSProfile:
    return _reliable(depth, DurabilityPolicy.VOLATILE)


def _reliable(depth: int, durability: DurabilityPolicy) -> QoSProfile:
    return QoSProfile(
        history=HistoryPolicy.KEEP_LAST,
        depth=depth,
        reliability=ReliabilityPolicy.RELIABLE,
        durability=durability,
    )


def sensor_qos(depth: int = 50) -> QoSProfile:
    """Best effort, volatile: for a stream where only the newest sample matters (odometry).
    A lost sample is not resent (a reliable writer would resend stale poses over a lossy link,
    ahead of fresh ones), and a best-effort subscription also matches the best-effort odometry
    publishers of most robot bases (a reliable one would not match them at all)."""
    return QoSProfile(
        history=HistoryPolicy.KEEP_LAST,
        depth=depth,
        reliability=ReliabilityPolicy.BEST_EFFORT,
        durability=DurabilityPolicy.VOLATILE,
    )
