"""QoS of subscribers that match the publishers found on the live graph (recorder, topic echo / hz).

Best-effort publisher + reliable subscriber delivers nothing, and a transient-local subscriber of a
volatile publisher never matches, so a tool subscribes with the weakest policy among the publishers,
as rosbag2 does: RELIABLE only if every publisher is reliable, TRANSIENT_LOCAL only if every
publisher is transient local (then the tool also gets the latched samples).
"""

from __future__ import annotations

from collections.abc import Sequence
from typing import Any

from rclpy.duration import Infinite
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

NS_PER_S = 1_000_000_000


# Keep-last depth of a recorder's best-effort readings: 10 s of a 1 kHz topic. A best-effort sample the reader's
# history overwrites is gone (DDS repairs nothing, and Fast DDS reports no loss), so the history is the only
# buffer of a recorder that a loaded machine leaves seconds behind the loop.
RECORDING_DEPTH = 10_000


def matching_qos(publisher_profiles: Sequence[QoSProfile], depth: int = RECORDING_DEPTH) -> QoSProfile:
    """Keep-last subscriber profile compatible with every publisher profile given."""
    reliable = bool(publisher_profiles) and all(p.reliability == ReliabilityPolicy.RELIABLE for p in publisher_profiles)
    latched = bool(publisher_profiles) and all(
        p.durability == DurabilityPolicy.TRANSIENT_LOCAL for p in publisher_profiles
    )
    # Reliable topics are read keep-all: a keep-last reader drops the oldest unread samples when the
    # recorder falls behind; keep-all makes the writer hold them until the recorder has taken them.
    return QoSProfile(
        history=HistoryPolicy.KEEP_ALL if reliable else HistoryPolicy.KEEP_LAST,
        depth=depth,
        reliability=ReliabilityPolicy.RELIABLE if reliable else ReliabilityPolicy.BEST_EFFORT,
        durability=DurabilityPolicy.TRANSIENT_LOCAL if latched else DurabilityPolicy.VOLATILE,
    )


def _duration_ns(d: Any) -> int:
    ns = int(getattr(d, "nanoseconds", 0))
    return min(ns, int(Infinite.nanoseconds))


def to_rosbags_qos(profile: QoSProfile) -> Any:
    """rosbags.interfaces.Qos of an rclpy profile (offered_qos_profiles in the bag metadata).

    Durations split into sec / nsec as rosbag2 writes them (infinite = 9223372036 s 854775807 ns).
    """
    from rosbags.interfaces import Qos, QosDurability, QosHistory, QosLiveliness, QosReliability, QosTime

    def t(d: Any) -> QosTime:
        sec, nsec = divmod(_duration_ns(d), NS_PER_S)
        return QosTime(sec=sec, nsec=nsec)

    def enum(cls: Any, value: Any, unknown: str) -> Any:
        try:
            return cls(int(value))
        except ValueError:
            return cls[unknown]

    return Qos(
        history=enum(QosHistory, profile.history, "UNKNOWN"),
        depth=int(profile.depth),
        reliability=enum(QosReliability, profile.reliability, "UNKNOWN"),
        durability=enum(QosDurability, profile.durability, "UNKNOWN"),
        deadline=t(profile.deadline),
        lifespan=t(profile.lifespan),
        liveliness=enum(QosLiveliness, profile.liveliness, "UNKNOWN"),
        liveliness_lease_duration=t(profile.liveliness_lease_duration),
        avoid_ros_namespace_conventions=bool(profile.avoid_ros_namespace_conventions),
    )


def describe(profile: QoSProfile) -> str:
    """One-line human description ('reliable, transient_local, keep_last 1')."""
    hist = profile.history.name.lower()
    depth = f" {profile.depth}" if profile.history == HistoryPolicy.KEEP_LAST else ""
    return f"{profile.reliability.name.lower()}, {profile.durability.name.lower()}, {hist}{depth}"
