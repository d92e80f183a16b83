"""Wall-clock watchdogs of the eha nodes (ROS-free): "has a valid input arrived within the last T seconds?".

A `Watchdog` is fed with the arrival time of each valid input (`feed(now)`) and asked, at any time,
whether it has expired (`check(now)`): expired = armed and now - last feed > timeout. It latches: once
tripped it stays tripped until the caller `rearm`s it (the nodes rearm only on a fresh, valid input, so a
tripped plant does not resume on a stale or invalid command). Times are seconds of a monotonic clock
(time.monotonic(), the nodes' steady clock); the watchdog never reads a clock itself, so the tests drive
it with hand-made times.

    dog = Watchdog(timeout=0.05)           # 50 ms
    dog.arm(now)                           # start counting (e.g. the plant's start request)
    dog.feed(now)                          # a valid command arrived
    if dog.check(now): ...                 # True once, at the trip: go to the safe state
    dog.tripped                            # True until rearm()
    dog.trip_delay                         # s from the last feed (or arming) to the trip that was detected

`StreamMonitor` is the passive variant used for diagnostics: the age of the last message of each named
input stream, and which are silent beyond a timeout.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field


@dataclass
class Watchdog:
    """Latching timeout on the arrival of valid inputs (module docstring). `timeout` in s, > 0."""

    timeout: float
    armed: bool = False
    tripped: bool = False
    last_feed: float = -math.inf  # s, time of the last valid input (or of arming)
    trips: int = 0  # how many times it has tripped
    trip_time: float = math.nan  # s, when the last trip was detected
    trip_delay: float = math.nan  # s, trip_time - last_feed of the last trip (>= timeout)
    max_trip_delay: float = 0.0  # s, the largest trip_delay seen

    def __post_init__(self) -> None:
        self.set_timeout(self.timeout)

    def set_timeout(self, timeout: float) -> None:
        if not (math.isfinite(timeout) and timeout > 0.0):
            raise ValueError(f"watchdog timeout must be a finite number of seconds > 0, got {timeout!r}")
        self.timeout = float(timeout)

    def arm(self, now: float) -> None:
        """Start supervising at `now` (counts as a feed: the first input has `timeout` to arrive)."""
        self.armed = True
        self.last_feed = now

    def feed(self, now: float) -> None:
        """A valid input arrived at `now` (does not clear a trip: see `rearm`)."""
        self.last_feed = now

    def age(self, now: float) -> float:
        """s since the last feed (inf before the first one)."""
        return now - self.last_feed

    def check(self, now: float) -> bool:
        """True exactly once per trip: armed, not yet tripped, and no feed for more than `timeout`."""
        if not self.armed or self.tripped or self.age(now) <= self.timeout:
            return False
        self.tripped = True
        self.trips += 1
        self.trip_time = now
        self.trip_delay = now - self.last_feed
        self.max_trip_delay = max(self.max_trip_delay, self.trip_delay)
        return True

    def rearm(self, now: float) -> None:
        """Leave the tripped state (a fresh valid input arrived at `now`)."""
        self.tripped = False
        self.last_feed = now


@dataclass
class StreamMonitor:
    """Arrival times of named input streams; `silent(now)` lists those older than `timeout` s.

    A stream that never delivered anything counts as silent only after `timeout` from `start`.
    """

    names: tuple[str, ...]
    timeout: float
    start: float = 0.0
    last: dict[str, float] = field(default_factory=dict)
    stops: int = 0  # transitions of a stream from alive to silent (counted by `silent`)
    _silent: set[str] = field(default_factory=set)

    def seen(self, name: str, now: float) -> None:
        self.last[name] = now

    def age(self, name: str, now: float) -> float:
        """s since the last message of `name` (since `start` if there was none)."""
        return now - self.last.get(name, self.start)

    def silent(self, now: float) -> list[str]:
        """The streams without a message for more than `timeout` s (a new silence is counted in `stops`)."""
        out = [n for n in self.names if self.age(n, now) > self.timeout]
        self.stops += len(set(out) - self._silent)
        self._silent = set(out)
        return out
