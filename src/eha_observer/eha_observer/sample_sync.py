"""Assembles the observer's inputs by header stamp (ROS-free; the node feeds it, docs/architecture.md).

Sample k arrives as four messages (position, P1, Ph, Pr) stamped t_k and the command stamped t_{k-1}
(the voltage held over [t_{k-1}, t_k]). Stamps are mapped to sample indices on the grid of the first stamp
seen, k = round((t - t_first) / dt), so lockstep (sim time k dt) and realtime (t0 + k dt) look alike.

Rules (`poll` / `add_*` return the actions to take, in order):
  * The next sample n is processed exactly once, when its four parts are in and (lockstep) the command
    stamped t_{n-1} is in. The first processed sample initialises the observer and needs no command.
  * Waiting ends early - the sample is processed with the parts it has, missing ones are dropouts - when
    a part of a later sample arrives, when a part of sample n arrives a second time (the plant re-published
    it, so what is missing will not come), or when `timeout` wall seconds passed since its first part.
    A sample with no part at all before a later one is a predict-only step; in realtime it is a catch-up
    step (`Process.catch_up`): the node predicts over it and publishes nothing for it.
  * Lockstep: the command stamped t_{n-1} exists (the plant stepped to n only on it) and comes on a reliable
    channel, so its wait is not ended by a repeated part or by `timeout`: a sample whose parts are settled
    waits for it until a part of a later sample arrives or `command_timeout` wall seconds passed since its
    first part (a lost command repaired late by DDS must not change the answer: lockstep determinism).
    A command that never arrives is then replaced by the latest one stamped before it (counted).
    Realtime: the plant holds the latest command, so the latest one stamped at or before t_{n-1} is used -
    unless the plant publishes its applied input (`add_applied`, /eha/plant/applied_input stamped t_n: the
    voltage and valve hold it really applied over [t_{n-1}, t_n]). Once one has been seen it is a fifth part
    of every sample (same waiting rules); a sample whose applied input is missing falls back to the command
    (counted). In lockstep the plant applies exactly the guarded command and never holds, so the command
    is used there (the in-process runner does the same).
  * A part of an already processed sample asks the node to re-publish its cached outputs (at most once per
    sample per `timeout`); older than the cache, or before the first sample, it is counted and ignored.
  * A stamp more than `max_gap` samples ahead or behind, or (lockstep) stamp 0 older than the cache,
    restarts the stream (plant restarted, or the observer was stalled): the observer is re-initialised
    there, with a new start-up calibration. A plant restarted in realtime less than `max_gap` samples
    after its previous start is not recognised (its samples look stale): restart the observer with it.
"""

from __future__ import annotations

import itertools
import math
from collections import OrderedDict
from dataclasses import dataclass, field

import numpy as np
import numpy.typing as npt

NCH = 4
CACHE = 64  # samples whose outputs can be re-published

FloatArray = npt.NDArray[np.float64]
BoolArray = npt.NDArray[np.bool_]


@dataclass(frozen=True)
class Process:
    """Run the observer for sample k with these inputs (valid False = missing part)."""

    k: int
    stamp_ns: int
    y: FloatArray  # (4,) [m, Pa, Pa, Pa]
    valid: BoolArray  # (4,)
    voltage: float  # V held over [t_{k-1}, t_k] (0 and unused for an initialising sample)
    command_missing: bool  # the command of k-1 was not received: `voltage` is the latest earlier one known
    initialise: bool  # first sample of the stream (after start or restart)
    hold: bool = False  # the plant held every valve closed over [t_{k-1}, t_k] (its safe state; realtime)
    catch_up: bool = False  # realtime: no part of k came and a later sample is in: predict over k, publish nothing


@dataclass(frozen=True)
class Republish:
    """Send the cached outputs of this stamp again."""

    stamp_ns: int


Action = Process | Republish


REPEAT_GRACE_S = 0.02  # s (wall) after a repeated part before the missing parts of a sample count as dropouts
COMMAND_TIMEOUT_S = 5.0  # s (wall) lockstep: a sample waits this long for the command stamped t_(k-1)


_NO_VALUES = np.full(NCH, np.nan)
_NONE_PRESENT = np.zeros(NCH, dtype=np.bool_)


@dataclass
class _Pending:
    values: FloatArray = field(default_factory=_NO_VALUES.copy)
    present: BoolArray = field(default_factory=_NONE_PRESENT.copy)
    count: int = 0  # parts present (present.sum(), kept as the parts come: read for every poll)
    first_wall: float = math.inf
    repeated: bool = False
    repeated_wall: float = math.inf  # wall time the first repeated part arrived


@dataclass
class SyncCounters:
    """What the assembler had to work around (reported on /diagnostics)."""

    dropouts: int = 0  # sample parts never received (per part)
    predict_only: int = 0  # samples with no part at all
    catch_up: int = 0  # realtime: of those, predicted over without outputs (a later sample was in already)
    commands_missing: int = 0  # lockstep: command of k-1 replaced by the latest earlier one known
    applied_missing: int = 0  # realtime: the plant's applied input of a sample never came (command used)
    hold_samples: int = 0  # realtime: samples predicted with the valves closed (the plant's safe state)
    duplicates: int = 0  # parts of already processed samples (answered by re-publishing)
    stale: int = 0  # parts too old to answer, or from before the first sample
    restarts: int = 0  # stream restarted (time jump)
    off_grid: int = 0  # stamps further than dt/4 from the sample grid


class SampleAssembler:
    """Stamp matcher of the observer node (module docstring)."""

    def __init__(
        self,
        dt_ns: int,
        lockstep: bool,
        timeout: float,
        max_gap: int = 1000,
        repeat_grace: float = REPEAT_GRACE_S,
        command_timeout: float = COMMAND_TIMEOUT_S,
    ) -> None:
        if dt_ns <= 0:
            raise ValueError(f"dt_ns must be > 0, got {dt_ns}")
        self.dt_ns = int(dt_ns)
        self.lockstep = lockstep
        self.timeout = float(timeout)
        self.repeat_grace = float(repeat_grace)  # s (wall), parameter sample_repeat_grace
        self.command_timeout = float(command_timeout)  # s (wall), parameter lockstep_command_timeout
        self.max_gap = int(max_gap)
        self.counters = SyncCounters()
        self._restart()

    def _restart(self) -> None:
        self._t0: int | None = None
        self._next: int | None = None  # index of the next sample to process (None: not initialised)
        self._pending: dict[int, _Pending] = {}
        self._commands: OrderedDict[int, float] = OrderedDict()
        self._commands_ordered = True  # the keys of _commands increase in its order (pruned from the front)
        self._done: OrderedDict[int, float] = OrderedDict()  # processed index -> wall time of last republish
        self._last_voltage: float | None = None
        self._applied: dict[int, tuple[float, bool]] = {}  # sample index -> (V, hold) over [t_{k-1}, t_k]
        self._applied_seen = False

    @property
    def next_index(self) -> int | None:
        return self._next

    def stamp_of(self, k: int) -> int:
        assert self._t0 is not None
        return self._t0 + k * self.dt_ns

    def _index(self, stamp_ns: int) -> int:
        if self._t0 is None:
            self._t0 = int(stamp_ns)
        k = round((int(stamp_ns) - self._t0) / self.dt_ns)
        if abs(int(stamp_ns) - (self._t0 + k * self.dt_ns)) * 4 > self.dt_ns:
            self.counters.off_grid += 1
        return k

    def _check_jump(self, k: int, stamp_ns: int) -> int:
        """Restart the stream on a large time jump; returns the index of the part (re-based on a restart)."""
        oldest = next(iter(self._done)) if self._done else None
        ahead = self._next is not None and k > self._next + self.max_gap
        behind = oldest is not None and k < oldest - self.max_gap
        # Lockstep sim time starts at 0: stamp 0 older than the duplicate cache is a restarted plant.
        rewound = self.lockstep and stamp_ns == 0 and oldest is not None and k < oldest
        if ahead or behind or rewound:
            self.counters.restarts += 1
            stamp = self.stamp_of(k)
            self._restart()
            return self._index(stamp)
        return k

    def add_sensor(self, stamp_ns: int, channel: int, value: float, now: float) -> list[Action]:
        """A sensor part (channel 0 position m, 1 P1, 2 Ph, 3 Pr Pa) stamped `stamp_ns`, at wall time `now`."""
        if not 0 <= channel < NCH:
            raise ValueError(f"channel must be 0..3, got {channel}")
        k = self._check_jump(self._index(stamp_ns), int(stamp_ns))
        if self._next is not None and k < self._next:
            return self._duplicate(k, stamp_ns, now)
        if k < 0:
            self.counters.stale += 1
            return []
        p = self._pending.setdefault(k, _Pending())
        if p.present[channel]:
            if not p.repeated:
                p.repeated = True
                p.repeated_wall = now
        else:
            p.count += 1
        p.values[channel] = value
        p.present[channel] = True
        p.first_wall = min(p.first_wall, now)
        return self.poll(now)

    def add_command(self, stamp_ns: int, voltage: float, now: float) -> list[Action]:
        """The command stamped `stamp_ns` (the sample it answers), V."""
        k = self._index(stamp_ns)
        if self._next is not None and k > self._next + self.max_gap:
            return []  # a sensor part will restart the stream; a command alone does not
        if k not in self._commands and self._commands and k < next(reversed(self._commands)):
            self._commands_ordered = False
        self._commands[k] = float(voltage)
        self._last_voltage = float(voltage)
        while len(self._commands) > 4 * CACHE:
            self._commands.popitem(last=False)
        return self.poll(now)

    def add_applied(self, stamp_ns: int, voltage: float, hold: bool, now: float) -> list[Action]:
        """The plant's applied input stamped t_k: `voltage` V and `hold` over [t_{k-1}, t_k] (realtime only)."""
        if self.lockstep:
            return []  # lockstep: the guarded command is what the plant applied (module docstring)
        k = self._index(stamp_ns)
        if self._next is not None and (k < self._next or k > self._next + self.max_gap):
            return []  # processed already, or a restart a sensor part will notice
        self._applied_seen = True
        self._applied[k] = (float(voltage), bool(hold))
        return self.poll(now)

    def _input_for(self, n: int) -> tuple[float, bool, bool]:
        """(voltage, hold, substituted) over [t_{n-1}, t_n]: the applied input if it came, else the command."""
        applied = self._applied.pop(n, None)
        if applied is not None:
            return applied[0], applied[1], False
        if self._applied_seen:
            self.counters.applied_missing += 1
        voltage, missing = self._command_for(n)
        return voltage, False, missing

    def _duplicate(self, k: int, stamp_ns: int, now: float) -> list[Action]:
        last = self._done.get(k)
        if last is None:
            self.counters.stale += 1
            return []
        self.counters.duplicates += 1
        if now - last < self.timeout:
            return []
        self._done[k] = now
        return [Republish(stamp_ns)]

    def _command_for(self, n: int) -> tuple[float, bool]:
        """Voltage over [t_{n-1}, t_n] and whether it had to be substituted."""
        if self.lockstep and (n - 1) in self._commands:
            return self._commands[n - 1], False
        # Realtime: the plant holds the latest command, the one stamped at or before t_{n-1}. Lockstep (the
        # command of n-1 lost): that latest earlier one is the best guess too, not a newer one.
        best = None
        for idx, volt in self._commands.items():
            if idx <= n - 1 and (best is None or idx > best[0]):
                best = (idx, volt)
        if not self.lockstep:
            return (best[1], False) if best is not None else (0.0, True)
        if best is not None:
            return best[1], True
        return (self._last_voltage if self._last_voltage is not None else 0.0), True

    def _prune_commands(self, below: int) -> None:
        """Forget the commands of samples before `below`: from the front while the keys are in order (every
        sample in steady state, O(1)), by a scan once a command came out of order."""
        commands = self._commands
        if self._commands_ordered:
            while commands and next(iter(commands)) < below:
                commands.popitem(last=False)
            return
        for old in [i for i in commands if i < below]:
            del commands[old]
        keys = list(commands)
        self._commands_ordered = all(a < b for a, b in itertools.pairwise(keys))

    def poll(self, now: float) -> list[Action]:
        """Process whatever is ready at wall time `now` (also call it periodically for the timeouts)."""
        out: list[Action] = []
        while True:
            if not self._pending:
                return out
            if self._next is None:
                n = min(self._pending)
                initialise = True
            else:
                n = self._next
                initialise = False
            p = self._pending.get(n)
            later = any(i > n for i in self._pending)
            catch_up = False
            if p is None:
                if not later:
                    return out
                # Nothing at all of sample n, while later samples arrive: predict over it. In realtime nothing
                # downstream can use its outputs any more (no sensor sample has its stamp, a newer one is in):
                # they are not published, so a late loop catches up instead of spiralling (docs/observer.md).
                p = _Pending()
                self.counters.predict_only += 1
                catch_up = not self.lockstep
                self.counters.catch_up += int(catch_up)
            complete = p.count == NCH and (initialise or not self._applied_seen or n in self._applied)
            has_command = initialise or not self.lockstep or (n - 1) in self._commands
            # A re-published sample brings all four parts: give its missing part `repeat_grace` (parameter
            # sample_repeat_grace) to arrive (the repeat of a part we hold can come first), so a part lost in
            # transport is repaired by the plant's re-publish and lockstep stays deterministic.
            repeat_over = p.repeated and now - p.repeated_wall >= self.repeat_grace
            waited = now - p.first_wall
            parts_settled = complete or later or repeat_over or waited >= self.timeout
            # Lockstep: the command of n-1 exists (the plant stepped on it) and is reliable: only a later sample
            # (the ring went on without this node) or command_timeout ends its wait (module docstring).
            command_settled = has_command or later or (not self.lockstep) or waited >= self.command_timeout
            if not (parts_settled and command_settled):
                return out
            voltage, hold, missing = (0.0, False, False) if initialise else self._input_for(n)
            if missing and not initialise:
                self.counters.commands_missing += 1
            if hold:
                self.counters.hold_samples += 1
            self.counters.dropouts += NCH - p.count if p.count else 0
            self._pending.pop(n, None)
            self._next = n + 1
            self._done[n] = -math.inf
            while len(self._done) > CACHE:
                self._done.popitem(last=False)
            self._prune_commands(n - 2 * CACHE)
            for old in [i for i in self._applied if i <= n]:
                del self._applied[old]
            out.append(Process(n, self.stamp_of(n), p.values, p.present, voltage, missing, initialise, hold, catch_up))
