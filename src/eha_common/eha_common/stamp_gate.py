"""Stamp discipline of a node's ring inputs (ROS-free): which header stamps may change a node's state.

Every eha node passes each ring input through one `StampGate` before its core sees it (eha_common.input_guard
does it for the ROS nodes). Stamps are integer nanoseconds; sample k is stamped t_k = k dt (lockstep, sim
time) or t0 + k dt (realtime, the publisher's wall clock). A stamp is dropped (verdict != OK, counted per
stream and verdict) when:

  INVALID   negative, or `nanosec` outside [0, 1e9) in the message (checked by the caller, see `stamp_ns`);
  OFF_GRID  lockstep only: not a multiple of the sample period dt (lockstep stamps are exactly k dt);
  OLD       older than the last stamp accepted on the same stream (an equal stamp is a re-publish and
            passes: the nodes answer it from their caches);
  AHEAD     more than `tolerance` ahead of the expected next stamp t_ring + dt (lockstep) or t_ring + the
            receiver's elapsed time since t_ring was accepted (realtime, `now_ns` on a monotonic clock), with
            t_ring the newest stamp accepted on ANY of the gate's streams (the node's ring time: a stream
            silent through a sensor dropout catches up with the others' stamps); or, on a stream with a
            horizon (`bound`), any stamp past the horizon, whatever the tolerance.

A horizon is what the receiver itself knows of a stream's future: the plant's commands answer the samples it
published, so a command stamped after the plant's newest sample cannot be a real answer (`bound(COMMAND,
t_published)` at each publish). Without it a stray stamp from the expected source a few samples ahead
(within the tolerance) would be accepted and then make the real answers before it look OLD: the plant would
wait for an answer it had dropped. Streams whose future the receiver cannot know (sensors, estimates) keep
the tolerance: a stray ahead stamp from the *pinned* source there is accepted, and the samples before it are
then dropped as OLD (at most `tolerance` of them; a foreign source never gets this far).

The first stamp after start or `reset()` anchors the timeline and is accepted (the observer's sample grid is
anchored the same way): realtime stamps are not compared with the receiver's own clock, since a hardware
driver may stamp with another host's clock. A source that restarts with an older clock is a new publisher
(eha_common.input_guard resets the gate then); a stale or replayed stream from anyone else is pinned out.

So a dropped stamp never moves a stream's "last" nor the ring time: a forged stamp 1e5 s in the future
cannot make the node wait for, or jump to, that time, and a stale one cannot rewind it. `reset()` forgets
everything (the node's expected publisher was replaced, e.g. the plant restarted: eha_common.input_guard).

Hand-derived example (dt = 1 ms, lockstep, tolerance 0.5 s):
    gate.check("a", 0) OK; gate.check("a", 1_000_000) OK; gate.check("a", 0) OLD;
    gate.check("b", 502_000_000) OK (ring time 1 ms: expected 2 ms, exactly 500 ms ahead);
    gate.check("a", 1_003_000_001) OFF_GRID; gate.check("a", 1_004_000_000) AHEAD (501 ms past the expected
    503 ms); gate.check("a", 1_003_000_000) OK (exactly the tolerance);
    gate.bound("c", 5_000_000); gate.check("c", 6_000_000) AHEAD (past the horizon, well inside the tolerance);
    gate.check("c", 5_000_000) OK.
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass, field
from enum import Enum

NS_PER_S = 1_000_000_000


class Verdict(Enum):
    OK = "ok"
    INVALID = "invalid"
    OFF_GRID = "off_grid"
    OLD = "old"
    AHEAD = "ahead"


DROPS = (Verdict.INVALID, Verdict.OFF_GRID, Verdict.OLD, Verdict.AHEAD)


@dataclass(frozen=True)
class StampRules:
    """`dt_ns` sample period (ns, > 0); `lockstep` (sim-time grid) or realtime; `tolerance_ns` (> 0, module doc)."""

    dt_ns: int
    lockstep: bool
    tolerance_ns: int

    def __post_init__(self) -> None:
        if self.dt_ns <= 0:
            raise ValueError(f"dt_ns must be > 0, got {self.dt_ns}")
        if self.tolerance_ns <= 0:
            raise ValueError(f"tolerance_ns must be > 0, got {self.tolerance_ns}")

    @classmethod
    def from_seconds(cls, dt: float, lockstep: bool, tolerance: float) -> StampRules:
        return cls(round(dt * NS_PER_S), lockstep, round(tolerance * NS_PER_S))


def stamp_ns(sec: int, nanosec: int) -> int | None:
    """Nanoseconds of a header stamp, or None when it is malformed (negative, nanosec outside [0, 1e9))."""
    if sec < 0 or not 0 <= nanosec < NS_PER_S:
        return None
    return sec * NS_PER_S + nanosec


@dataclass
class StampGate:
    """Per-stream stamp discipline (module docstring). Streams are named by the caller (topic names)."""

    rules: StampRules
    last: dict[str, int] = field(default_factory=dict)  # newest accepted stamp per stream
    horizon: dict[str, int] = field(default_factory=dict)  # stream -> newest stamp that can exist (`bound`)
    drops: dict[str, dict[Verdict, int]] = field(default_factory=dict)  # stream -> verdict -> count
    resets: int = 0
    _ring_ns: int | None = None  # newest stamp accepted on any stream
    _ring_now: int = 0  # receiver's clock (ns) when _ring_ns was accepted (realtime)

    @property
    def ring_ns(self) -> int | None:
        return self._ring_ns

    def verdict(self, stream: str, stamp: int | None, now_ns: int = 0) -> Verdict:
        """What the rules say about `stamp` on `stream` (`now_ns`: receiver's monotonic clock, realtime); no change."""
        r = self.rules
        if stamp is None or stamp < 0:
            return Verdict.INVALID
        if r.lockstep and stamp % r.dt_ns:
            return Verdict.OFF_GRID
        last = self.last.get(stream)
        if last is not None and stamp < last:
            return Verdict.OLD
        horizon = self.horizon.get(stream)
        if horizon is not None and stamp > horizon:
            return Verdict.AHEAD
        if self._ring_ns is None:
            return Verdict.OK  # the first stamp anchors the timeline
        expected = self._ring_ns + (r.dt_ns if r.lockstep else max(now_ns - self._ring_now, 0) + r.dt_ns)
        return Verdict.AHEAD if stamp - expected > r.tolerance_ns else Verdict.OK

    def check(self, stream: str, stamp: int | None, now_ns: int = 0) -> Verdict:
        """`verdict`, and record it: an OK stamp becomes the stream's last, a drop is counted."""
        v = self.verdict(stream, stamp, now_ns)
        if v is Verdict.OK:
            assert stamp is not None
            self.last[stream] = stamp
            if self._ring_ns is None or stamp > self._ring_ns:
                self._ring_ns, self._ring_now = stamp, now_ns
        else:
            per = self.drops.setdefault(stream, {})
            per[v] = per.get(v, 0) + 1
        return v

    def bound(self, stream: str, horizon_ns: int) -> None:
        """From now on no stamp on `stream` after `horizon_ns` is real (module docstring); kept over `reset()`."""
        self.horizon[stream] = horizon_ns

    def dropped(self, stream: str | None = None) -> int:
        """Stamps dropped on `stream` (all streams when None)."""
        items: Iterable[dict[Verdict, int]] = self.drops.values() if stream is None else [self.drops.get(stream, {})]
        return sum(sum(d.values()) for d in items)

    def summary(self) -> str:
        """ "stream:verdict=n,..." of every drop so far ("" when none), for /diagnostics."""
        return ",".join(f"{s}:{v.value}={n}" for s, per in sorted(self.drops.items()) for v, n in per.items() if n)

    def reset(self) -> None:
        """Forget the stamps seen (a new publisher replaced the expected one); drop counts and horizons are kept
        (a horizon is the receiver's own knowledge, not the old publisher's)."""
        self.last.clear()
        self._ring_ns = None
        self.resets += 1
