"""What `eha play` publishes and when (ROS-free): topic selection, QoS from the bag, the message schedule.

Messages are played in the recorded order (log time, ties in file order) and paced either by

    log    the recorded receive times (rosbag2's `ros2 bag play`): the run's timing as the recorder saw it
    stamp  the header stamps (sample times t_k): a lockstep recording then plays at the cylinder's own
           rate whatever speed the recorded graph ran at; messages without a header keep the pace of the
           message before them

divided by `rate`. Payloads are the recorded CDR bytes (never re-serialised), so header stamps and every
other byte reach the subscribers as recorded.

QoS per topic, from the profiles the recording's publishers offered (metadata.yaml / MCAP channel
metadata): the profile itself when they agree; otherwise rosbag2's rule for mixed publishers - best
effort if any was best effort, transient local only if all were, the largest depth. Without recorded
profiles the topic contract of eha_common.topics applies (sensors best effort, /clock best effort, the
observer flag and FTC source latched, the rest reliable) and the player says so.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import numpy.typing as npt

from eha_bringup.bag import cdr
from eha_bringup.bag.reader import Bag, BagDataError, QosInfo, RawTopic
from eha_common import topics

IntArray = npt.NDArray[np.int64]

DEFAULT_TOPICS: tuple[str, ...] = (topics.POSITION, *topics.PRESSURES, topics.COMMAND)
PACES = ("log", "stamp")
CLOCK_MODES = ("auto", "on", "off")
# Types whose first field is a builtin_interfaces/Time (std_msgs/Header first, or the Clock itself).
_LEADING_TIME = {
    cdr.JOINT_STATE,
    cdr.FLUID_PRESSURE,
    cdr.CLOCK,
    "diagnostic_msgs/msg/DiagnosticArray",
    "sensor_msgs/msg/Imu",
    "sensor_msgs/msg/Temperature",
    "geometry_msgs/msg/PoseStamped",
    "geometry_msgs/msg/TwistStamped",
    "geometry_msgs/msg/WrenchStamped",
}
_CONTRACT: dict[str, QosInfo] = {
    **{t: QosInfo("best_effort", "volatile", "keep_last", 5) for t in (topics.POSITION, *topics.PRESSURES)},
    topics.CLOCK: QosInfo("best_effort", "volatile", "keep_last", 1),
    topics.FAULT_FLAG: QosInfo("reliable", "transient_local", "keep_last", 1),
    topics.FEEDBACK_SOURCE: QosInfo("reliable", "transient_local", "keep_last", 1),
    topics.ISOLATED_SENSORS: QosInfo("reliable", "transient_local", "keep_last", 1),
}
_RELIABLE = QosInfo("reliable", "volatile", "keep_last", 100)


def resolve_qos(topic: str, offered: Sequence[QosInfo]) -> tuple[QosInfo, str | None]:
    """The publisher profile for `topic` (module docstring) and a note when it is not simply the recorded one.

    Profiles recorded from the graph's endpoint info carry no history / depth (UNKNOWN, 0: the middleware
    does not report them for other participants); those come from the eha topic contract then.
    """
    contract = _CONTRACT.get(topic, _RELIABLE)
    if not offered:
        return contract, f"{topic}: no offered QoS recorded; using the eha topic contract"
    note = None
    if len(set(offered)) == 1:
        chosen = offered[0]
    else:
        reliability = "best_effort" if any(q.reliability == "best_effort" for q in offered) else offered[0].reliability
        durability = "transient_local" if all(q.durability == "transient_local" for q in offered) else "volatile"
        history = "keep_all" if all(q.history == "keep_all" for q in offered) else "keep_last"
        chosen = QosInfo(reliability, durability, history, max(q.depth for q in offered))
        note = f"{topic}: {len(offered)} publishers offered different QoS; playing {chosen}"
    if chosen.history not in ("keep_last", "keep_all") or (chosen.history == "keep_last" and chosen.depth < 1):
        chosen = QosInfo(chosen.reliability, chosen.durability, contract.history, contract.depth)
    return chosen, note


@dataclass(frozen=True)
class PlayTopic:
    name: str
    msgtype: str
    qos: QosInfo
    count: int


@dataclass(frozen=True)
class Schedule:
    """Messages to publish in order: topic index, pacing time (ns) and header stamp (ns, -1 if none)."""

    topics: tuple[PlayTopic, ...]
    topic_index: npt.NDArray[np.int32]
    time_ns: IntArray
    stamp_ns: IntArray
    raw: tuple[RawTopic, ...]  # aligned with topics
    row: IntArray  # message index within its RawTopic
    notes: tuple[str, ...]
    pace: str

    def __len__(self) -> int:
        return int(self.time_ns.shape[0])

    @property
    def duration_s(self) -> float:
        return float(self.time_ns[-1] - self.time_ns[0]) / 1e9 if len(self) else 0.0

    def payload(self, i: int) -> bytes:
        return self.raw[int(self.topic_index[i])].payload(int(self.row[i]))


def _leading_stamps(raw: RawTopic) -> IntArray:
    out = np.full(len(raw), -1, dtype=np.int64)
    if raw.msgtype not in _LEADING_TIME:
        return out
    for idx, rows in raw.by_length():
        if rows.shape[1] < 12:
            continue
        t = np.ascontiguousarray(rows[:, 4:12]).view("<i4").reshape(-1, 2).astype(np.int64)
        le = rows[:, 1] == 1
        out[idx[le]] = t[le, 0] * cdr.NS_PER_S + (t[le, 1] & 0xFFFFFFFF)
    return out


def select_topics(bag: Bag, requested: Sequence[str] | None, clock: str) -> tuple[list[str], list[str]]:
    """Topics to play (in the bag) and notes; BagDataError for requested topics the bag lacks."""
    if clock not in CLOCK_MODES:
        raise BagDataError(f"clock mode must be one of {', '.join(CLOCK_MODES)}, got {clock!r}")
    present = ", ".join(sorted(bag.topics)) or "none"
    notes: list[str] = []
    if requested:
        names = [t if t.startswith("/") else "/" + t for t in requested]
        missing = [t for t in names if t not in bag.topics]
        if missing:
            raise BagDataError(f"bag '{bag.path}' has no topic {', '.join(missing)} (topics in the bag: {present})")
    else:
        names = [t for t in DEFAULT_TOPICS if t in bag.topics]
        if not names:
            raise BagDataError(
                f"bag '{bag.path}' has none of the sensor and command topics {', '.join(DEFAULT_TOPICS)}; "
                f"choose topics with --topics (topics in the bag: {present})"
            )
        absent = [t for t in DEFAULT_TOPICS if t not in bag.topics]
        if absent:
            notes.append(f"not in the bag (not played): {', '.join(absent)}")
        others = sorted(t for t in bag.topics if t not in names and t != topics.CLOCK)
        if others:
            notes.append(f"recorded but not played (add with --topics): {', '.join(others)}")
    if clock == "off":
        names = [t for t in names if t != topics.CLOCK]
    elif topics.CLOCK in bag.topics and topics.CLOCK not in names:
        names.append(topics.CLOCK)
    return names, notes


def build_schedule(
    bag: Bag, names: Sequence[str], pace: str = "log", start_s: float = 0.0, notes: Sequence[str] = ()
) -> Schedule:
    """Read the payloads of `names` and order them for playback (module docstring)."""
    if pace not in PACES:
        raise BagDataError(f"pace must be one of {', '.join(PACES)}, got {pace!r}")
    raw = bag.read_raw(names)
    play = [n for n in names if n in raw and len(raw[n])]
    all_notes = list(bag.notes) + list(notes)
    empty = [n for n in names if n not in play]
    if empty:
        all_notes.append(f"no readable message on {', '.join(empty)}")
    if not play:
        raise BagDataError(f"bag '{bag.path}': nothing to play on {', '.join(names)}")
    ptopics = []
    for n in play:
        qos, note = resolve_qos(n, bag.topics[n].offered_qos)
        if note:
            all_notes.append(note)
        ptopics.append(PlayTopic(n, raw[n].msgtype, qos, len(raw[n])))
    tidx = np.concatenate([np.full(len(raw[n]), i, dtype=np.int32) for i, n in enumerate(play)])
    log = np.concatenate([raw[n].log_time for n in play])
    order = np.concatenate([raw[n].order for n in play])
    stamp = np.concatenate([_leading_stamps(raw[n]) for n in play])
    row = np.concatenate([np.arange(len(raw[n]), dtype=np.int64) for n in play])
    perm = np.lexsort((order, log))
    tidx, log, stamp, row = tidx[perm], log[perm], stamp[perm], row[perm]
    if pace == "stamp":
        have = stamp >= 0
        if not have.any():
            raise BagDataError(f"bag '{bag.path}': no played message has a header stamp to pace by (use --pace log)")
        # Messages without a stamp keep the pace of the one before them (the first stamped one at the start).
        idx = np.maximum.accumulate(np.where(have, np.arange(stamp.size), -1))
        first = int(np.flatnonzero(have)[0])
        timing = np.where(idx >= 0, stamp[np.maximum(idx, 0)], stamp[first])
        timing = np.maximum.accumulate(timing)  # never go back in time within one pass
    else:
        timing = log
    if start_s > 0:
        keep = timing >= timing[0] + round(start_s * 1e9)
        tidx, timing, stamp, row = tidx[keep], timing[keep], stamp[keep], row[keep]
        if not keep.any():
            raise BagDataError(f"bag '{bag.path}' is shorter than --start {start_s} s")
    return Schedule(tuple(ptopics), tidx, timing, stamp, tuple(raw[n] for n in play), row, tuple(all_notes), pace)
