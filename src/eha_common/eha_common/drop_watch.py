"""Systematic input drops (ROS-free): a topic whose input is all dropped for one reason, and why.

The input guard (eha_common.input_guard) drops and counts samples per topic and reason: `foreign` (source
pinning), `malformed` (validator / CDR) and the stamp rules of eha_common.stamp_gate (`invalid`, `off_grid`,
`old`, `ahead`); it also counts the samples it delivers. One drop is an incident; *every* sample of a topic
dropped for the same reason is a misconfiguration (a lockstep node fed wall-clock stamps drops all of them as
`off_grid`, a node pinned to another source than the one publishing drops all of them as `foreign`), and the
node then sits waiting for an input it keeps discarding. `DropWatch` finds that case from the counters alone,
on the guard's timer (never per sample):

    over the last `window_s` (wall), a topic whose drops for one reason are >= `min_drops` and >= `share` of
    all its samples (delivered + dropped) is *systematic*; it stays so until a window in which the topic's
    samples are delivered again (a window without any sample keeps the state: no evidence either way).

`explain` turns (topic, reason, context) into one sentence naming the topic, the reason, the likely cause and
the fix; the guard puts it on /diagnostics (WARN) and in the log (docs/security.md "Systematic drops").

Hand-derived example (window 0.5 s, min_drops 5, share 0.9; the baseline of a judgement is the newest
snapshot at least `window_s` old, else the oldest kept):
    update(0.0, {"a": {"off_grid": 0}}, {"a": 0})     -> ([], [])  nothing received
    update(0.25, {"a": {"off_grid": 250}}, {"a": 0})  -> "a" systematic: off_grid, 250 of 250
    update(0.5, {"a": {"off_grid": 500}}, {"a": 0})   -> ([], [])  still systematic (500 of 500)
    update(1.0, {"a": {"off_grid": 500}}, {"a": 0})   -> ([], [])  silent since 0.5: the state is kept
    update(1.5, {"a": {"off_grid": 500}}, {"a": 250}) -> "a" cleared (250 delivered since 1.0)
"""

from __future__ import annotations

from collections import deque
from collections.abc import Mapping
from dataclasses import dataclass, field

FOREIGN, MALFORMED = "foreign", "malformed"
WINDOW_S = 0.5  # s (wall) over which a topic's samples are judged
TICK_S = 0.25  # s (wall) between two judgements (the guard's timer); a report comes <= WINDOW_S + TICK_S late
MIN_DROPS = 5  # drops in a window below which nothing is judged (one stray sample is no system)
SHARE = 0.9  # share of a topic's samples in the window dropped for one reason that makes it systematic
UNTAGGED, NOT_ON_GRAPH = "(untagged)", "?"  # the guard's names of a foreign writer it cannot name

Counts = Mapping[str, Mapping[str, int]]  # topic -> reason -> cumulative drops


@dataclass(frozen=True)
class Systematic:
    """`topic`'s samples were all (or `share` of them) dropped for `reason` in the window."""

    topic: str
    reason: str
    dropped: int  # drops for `reason` in the window
    received: int  # samples in the window (delivered + dropped)
    span_s: float = WINDOW_S  # s (wall) the window spans


@dataclass(frozen=True)
class DropContext:
    """What the receiver knows that names the cause and the fix (filled in by the guard)."""

    lockstep: bool
    dt_s: float
    tolerance_s: float
    node: str  # the receiving node's name
    expected: str = ""  # pinned topics: the expected publisher (fully qualified)
    source_key: str = ""  # pinned topics: the parameter naming it, e.g. sources.plant
    foreign: str = ""  # the last foreign writer dropped: a node name, UNTAGGED or NOT_ON_GRAPH
    malformed_why: str = ""  # the first validator / CDR reason


def explain(s: Systematic, ctx: DropContext) -> str:
    """One sentence: topic, reason, likely cause and fix (module docstring)."""
    head = f"{s.topic}: {s.dropped} of {s.received} samples in the last {s.span_s:.2f} s dropped as {s.reason}"
    mode = "lockstep" if ctx.lockstep else "realtime"
    other = "realtime" if ctx.lockstep else "lockstep"
    if s.reason == "off_grid":
        cause = (
            f"the stamps are not on the lockstep grid (multiples of sample_period = {ctx.dt_s:g} s); is the graph "
            f"in realtime (wall-clock stamps)? set clock_mode:=realtime on this node ({ctx.node}), every node of "
            "a graph in the same clock_mode"
        )
    elif s.reason == "ahead" and not ctx.lockstep:
        cause = (
            f"the stamps run more than stamps.tolerance = {ctx.tolerance_s:g} s ahead of this node's wall clock: "
            "a publisher in lockstep (sim-time stamps run faster than the wall clock)? set clock_mode:=lockstep "
            f"on this node ({ctx.node}) or run the publisher in realtime, every node in the same clock_mode"
        )
    elif s.reason == "ahead":
        cause = (
            f"the stamps are more than stamps.tolerance = {ctx.tolerance_s:g} s ahead of this node's ring time: a "
            f"publisher in realtime or with another clock origin? run every node in {mode} (clock_mode:={mode}) "
            f"or restart this node ({ctx.node}) so that its stamp discipline anchors afresh"
        )
    elif s.reason == "old":
        cause = (
            "the stamps are older than the newest one accepted: the publisher's clock went back (a graph restarted "
            f"in {other} or with another clock, a replay from the expected source name)? restart this node "
            f"({ctx.node}) so that its stamp discipline anchors afresh"
        )
    elif s.reason == "invalid":
        cause = "the stamps are negative or their nanosec is outside [0, 1e9): the publisher fills header.stamp wrongly"
    elif s.reason == FOREIGN:
        cause = _foreign_cause(ctx)
    elif s.reason == MALFORMED:
        why = f" ({ctx.malformed_why})" if ctx.malformed_why else ""
        cause = f"the messages are not what this node reads{why}: check the publisher's message type and layout"
    else:
        cause = "see the guard's counters"
    return f"{head}: {cause}"


def _foreign_cause(ctx: DropContext) -> str:
    key = ctx.source_key or "sources.<role>"
    if ctx.foreign == NOT_ON_GRAPH:
        return (
            f"the samples are tagged by a writer that is not on this node's graph, not by the configured source "
            f"{ctx.expected}: a replayed recording (play it as {ctx.expected}: eha play --node-name, or set "
            f"{key}:=<the player's node name> on this node ({ctx.node})), or a writer not discovered yet (the "
            "first seconds after a start: this clears by itself)"
        )
    if ctx.foreign == UNTAGGED or not ctx.foreign:
        return (
            f"untagged samples while other publishers than the configured source {ctx.expected} are on the topic; "
            f"stop the other publishers, or set {key}:=<the publisher's node name> on this node ({ctx.node})"
        )
    name = ctx.foreign.lstrip("/")
    return (
        f"publisher {ctx.foreign} is not the configured source {ctx.expected}; set {key}:={name} on this node "
        f"({ctx.node}) if {ctx.foreign} is meant to feed it (a hardware driver, a player), else stop {ctx.foreign} "
        f"and start {ctx.expected}"
    )


@dataclass
class DropWatch:
    """Judges the guard's cumulative counters once per tick (module docstring)."""

    window_s: float = WINDOW_S
    min_drops: int = MIN_DROPS
    share: float = SHARE
    active: dict[str, Systematic] = field(default_factory=dict)  # topic -> the systematic drop now reported
    _history: deque[tuple[float, dict[str, dict[str, int]], dict[str, int]]] = field(default_factory=deque)

    def __post_init__(self) -> None:
        if not self.window_s > 0.0:
            raise ValueError(f"window_s must be > 0, got {self.window_s}")
        if self.min_drops < 1:
            raise ValueError(f"min_drops must be >= 1, got {self.min_drops}")
        if not 0.5 < self.share <= 1.0:
            raise ValueError(f"share must be in (0.5, 1], got {self.share}")

    def update(self, now_s: float, drops: Counts, delivered: Mapping[str, int]) -> tuple[list[Systematic], list[str]]:
        """Judge the window ending at `now_s` (wall, s): (topics that became systematic or changed reason,
        topics that cleared). `drops` and `delivered` are cumulative counts since start."""
        snap = {t: dict(per) for t, per in drops.items()}
        got = dict(delivered)
        hist = self._history
        hist.append((now_s, snap, got))
        # baseline: the newest snapshot at least window_s old (module docstring)
        while len(hist) > 2 and now_s - hist[1][0] >= self.window_s:
            hist.popleft()
        base_t, base_drops, base_got = hist[0]
        new: list[Systematic] = []
        cleared: list[str] = []
        for topic in set(snap) | set(got):
            per = snap.get(topic, {})
            before = base_drops.get(topic, {})
            delta = {r: n - before.get(r, 0) for r, n in per.items()}
            ok = got.get(topic, 0) - base_got.get(topic, 0)
            received = ok + sum(delta.values())
            if received <= 0:
                continue  # silent window: the state is kept
            reason, n = max(delta.items(), key=lambda item: item[1], default=("", 0))
            if n >= self.min_drops and n >= self.share * received:
                prev = self.active.get(topic)
                s = Systematic(topic, reason, n, received, now_s - base_t)
                self.active[topic] = s
                if prev is None or prev.reason != reason:
                    new.append(s)
            elif topic in self.active and ok > 0:
                del self.active[topic]
                cleared.append(topic)
        return sorted(new, key=lambda s: s.topic), sorted(cleared)
