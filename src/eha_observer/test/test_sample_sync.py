"""Stamp matching of the observer node (ROS-free): lockstep, realtime, dropouts, duplicates, restarts."""

from __future__ import annotations

import math

import numpy as np

from eha_observer.sample_sync import REPEAT_GRACE_S, Process, Republish, SampleAssembler

MS = 1_000_000


def _all(sa: SampleAssembler, k: int, now: float, skip: tuple[int, ...] = (), base: int = 0) -> list:
    out: list = []
    for ch in range(4):
        if ch not in skip:
            out += sa.add_sensor(base + k * MS, ch, float(10 * k + ch), now)
    return out


def test_lockstep_waits_for_all_parts_and_the_previous_command() -> None:
    sa = SampleAssembler(MS, lockstep=True, timeout=1.0)
    out = _all(sa, 0, 0.0)
    assert len(out) == 1 and isinstance(out[0], Process) and out[0].initialise and out[0].k == 0
    assert _all(sa, 1, 0.1) == []  # no command of sample 0 yet
    out = sa.add_command(0, 2.5, 0.2)
    assert len(out) == 1 and out[0].k == 1 and out[0].voltage == 2.5 and not out[0].command_missing
    np.testing.assert_array_equal(out[0].y, [10, 11, 12, 13])
    assert out[0].valid.all() and not out[0].initialise
    sa.add_command(1 * MS, -1.0, 0.3)  # command first, then the parts: processed at the last part
    out = _all(sa, 2, 0.3)
    assert [a.k for a in out] == [2] and out[0].voltage == -1.0


def test_missing_part_is_a_dropout_after_timeout_or_repeat() -> None:
    sa = SampleAssembler(MS, lockstep=True, timeout=0.05)
    _all(sa, 0, 0.0)
    sa.add_command(0, 1.0, 0.0)
    assert _all(sa, 1, 0.0, skip=(2,)) == []
    assert sa.poll(0.01) == []
    out = sa.poll(0.06)
    assert len(out) == 1 and out[0].valid.tolist() == [True, True, False, True] and math.isnan(out[0].y[2])
    # A re-published part of an incomplete sample ends the wait REPEAT_GRACE_S (20 ms) later: the missing
    # parts of the re-published sample may still come, behind the repeat of a part already held.
    sa.add_command(MS, 1.0, 0.1)
    assert sa.add_sensor(2 * MS, 0, 0.2, 0.1) == []
    assert sa.add_sensor(2 * MS, 0, 0.2, 0.1) == []  # the repeat
    assert sa.poll(0.1 + REPEAT_GRACE_S / 2) == []
    out = sa.poll(0.1 + REPEAT_GRACE_S)
    assert len(out) == 1 and out[0].valid.tolist() == [True, False, False, False]
    assert sa.counters.dropouts == 1 + 3
    # A part lost in transport arrives with the re-publish, after the repeat of one already held: complete.
    sa.add_command(2 * MS, 1.0, 0.2)
    _all(sa, 3, 0.2, skip=(1,))
    assert sa.add_sensor(3 * MS, 0, 0.3, 0.21) == []  # re-published position (repeat), within the timeout
    out = sa.add_sensor(3 * MS, 1, 1e5, 0.21 + REPEAT_GRACE_S / 2)  # the lost P1, re-published
    assert len(out) == 1 and out[0].valid.all()
    assert sa.counters.dropouts == 1 + 3


def test_gap_gives_predict_only_steps() -> None:
    sa = SampleAssembler(MS, lockstep=False, timeout=1.0)
    _all(sa, 0, 0.0)
    for k in range(0, 5):
        sa.add_command(k * MS, float(k), 0.0)
    out = _all(sa, 3, 0.0)  # samples 1 and 2 never arrive
    assert [a.k for a in out] == [1, 2, 3]
    assert not out[0].valid.any() and not out[1].valid.any() and out[2].valid.all()
    # Realtime: a later sample was in already, so the skipped ones are caught up without outputs.
    assert [a.catch_up for a in out] == [True, True, False] and sa.counters.catch_up == 2
    # Realtime: the latest command stamped at or before t_{k-1}.
    assert [a.voltage for a in out] == [0.0, 1.0, 2.0]
    assert sa.counters.predict_only == 2


def test_realtime_uses_the_latest_earlier_command() -> None:
    sa = SampleAssembler(MS, lockstep=False, timeout=1.0)
    _all(sa, 0, 0.0)
    out = _all(sa, 1, 0.0)  # realtime does not wait for the command
    assert out[0].k == 1 and out[0].command_missing and out[0].voltage == 0.0
    sa.add_command(0, 3.0, 0.0)
    sa.add_command(5 * MS, 9.0, 0.0)  # stamped later than t_{k-1}: not the held one
    out = _all(sa, 2, 0.0)
    assert out[0].voltage == 3.0 and not out[0].command_missing


def test_lockstep_lost_command_holds_the_last_one_after_the_command_timeout() -> None:
    sa = SampleAssembler(MS, lockstep=True, timeout=0.05, command_timeout=1.0)
    _all(sa, 0, 0.0)
    sa.add_command(0, 4.0, 0.0)
    _all(sa, 1, 0.0)
    assert _all(sa, 2, 0.0) == []  # command of sample 1 lost
    # The plant re-publishes the sample (a repeat) and the sample timeout passes: the command of sample 1
    # exists (the plant stepped on it), so neither ends its wait.
    assert _all(sa, 2, 0.1) == [] and sa.poll(0.1 + 2 * REPEAT_GRACE_S) == [] and sa.poll(0.99) == []
    out = sa.poll(1.0)
    assert out[0].k == 2 and out[0].voltage == 4.0 and out[0].command_missing
    assert sa.counters.commands_missing == 1 and sa.counters.dropouts == 0


def test_lockstep_late_command_after_a_repeat_is_used() -> None:
    # A reliable command repaired by DDS long after the plant re-published the sample: the exact voltage,
    # not the last one known (the answer does not depend on wall-clock timing).
    sa = SampleAssembler(MS, lockstep=True, timeout=0.05)
    _all(sa, 0, 0.0)
    sa.add_command(0, 4.0, 0.0)
    _all(sa, 1, 0.0)
    assert _all(sa, 2, 0.0) == [] and _all(sa, 2, 0.1) == [] and sa.poll(0.4) == []
    out = sa.add_command(MS, -2.0, 0.4)
    assert len(out) == 1 and out[0].k == 2 and out[0].voltage == -2.0 and not out[0].command_missing
    assert sa.counters.commands_missing == 0


def test_lockstep_later_sample_ends_the_command_wait() -> None:
    sa = SampleAssembler(MS, lockstep=True, timeout=0.05)
    _all(sa, 0, 0.0)
    sa.add_command(0, 4.0, 0.0)
    assert len(_all(sa, 1, 0.0)) == 1
    assert _all(sa, 2, 0.0) == []  # the command of sample 1 is lost...
    sa.add_command(2 * MS, 1.5, 0.01)  # ...yet the ring went on (the plant stepped to 3): waiting is pointless
    out = _all(sa, 3, 0.01)
    assert [a.k for a in out] == [2, 3] and out[0].command_missing and out[0].voltage == 4.0
    assert not any(a.catch_up for a in out)  # lockstep: every processed sample publishes (the ring needs it)
    assert out[1].voltage == 1.5 and not out[1].command_missing and sa.counters.commands_missing == 1


def test_duplicates_republish_once_per_timeout() -> None:
    sa = SampleAssembler(MS, lockstep=True, timeout=0.05)
    _all(sa, 0, 0.0)
    out = _all(sa, 0, 1.0)  # the whole sample again
    assert out == [Republish(0)]
    assert _all(sa, 0, 1.01) == []  # within the timeout: not again
    assert _all(sa, 0, 1.1) == [Republish(0)]
    assert sa.counters.duplicates == 12


def test_grid_off_grid_stale_and_restart() -> None:
    t0 = 1_700_000_000_123_000_000  # realtime wall stamps: t0 + k dt
    sa = SampleAssembler(MS, lockstep=False, timeout=1.0, max_gap=100)
    _all(sa, 0, 0.0, base=t0)
    assert sa.stamp_of(7) == t0 + 7 * MS
    out = sa.add_sensor(t0 + MS + 400_000, 0, 1.0, 0.0)  # 0.4 dt off the grid: counted, nearest sample
    assert sa.counters.off_grid == 1 and out == []
    assert sa.add_sensor(t0 - 5 * MS, 0, 1.0, 0.0) == []  # before the first sample
    assert sa.counters.stale == 1
    out = _all(sa, 5000, 0.0, base=t0)  # 5 s ahead: restart, re-initialise there
    assert len(out) == 1 and out[0].initialise and out[0].stamp_ns == t0 + 5000 * MS
    assert sa.counters.restarts == 1


def test_lockstep_stamp_zero_after_the_cache_is_a_restart() -> None:
    sa = SampleAssembler(MS, lockstep=True, timeout=1.0)
    _all(sa, 0, 0.0)
    for k in range(1, 100):
        sa.add_command((k - 1) * MS, 0.0, 0.0)
        assert len(_all(sa, k, 0.0)) == 1
    assert _all(sa, 90, 0.0) == [Republish(90 * MS)]  # in the cache: a duplicate
    out = _all(sa, 0, 0.0)  # sample 0 again, long after: the plant restarted
    assert len(out) == 1 and out[0].initialise and out[0].k == 0
    assert sa.counters.restarts == 1


def test_realtime_predicts_with_the_applied_input_and_its_hold() -> None:
    # The plant's applied input stamped t_k is the input over [t_{k-1}, t_k]; once seen it is a fifth part.
    sa = SampleAssembler(MS, lockstep=False, timeout=1.0)
    _all(sa, 0, 0.0)
    sa.add_command(0, 3.0, 0.0)
    assert sa.add_applied(1 * MS, 3.0, False, 0.0) == []  # parts of sample 1 not in yet
    out = _all(sa, 1, 0.0)
    assert out[0].k == 1 and out[0].voltage == 3.0 and not out[0].hold
    # Watchdog trip: the controller said 3 V, the plant held 0 V with the valves closed.
    sa.add_command(1 * MS, 3.0, 0.0)
    assert _all(sa, 2, 0.0) == []  # waits for the applied input now that the plant sends it
    out = sa.add_applied(2 * MS, 0.0, True, 0.0)
    assert out[0].k == 2 and out[0].voltage == 0.0 and out[0].hold and not out[0].command_missing
    assert sa.counters.hold_samples == 1
    # A sample whose applied input never comes falls back to the command, at give-up (counted).
    _all(sa, 3, 0.0)
    out = sa.poll(1.5)
    assert out[0].k == 3 and out[0].voltage == 3.0 and not out[0].hold
    assert sa.counters.applied_missing == 1


def test_lockstep_ignores_the_applied_input() -> None:
    # In lockstep the plant applies the guarded command and never holds: the command path, unchanged.
    sa = SampleAssembler(MS, lockstep=True, timeout=1.0)
    _all(sa, 0, 0.0)
    assert sa.add_applied(1 * MS, 7.0, True, 0.0) == []
    sa.add_command(0, 2.5, 0.0)
    out = _all(sa, 1, 0.0)
    assert out[0].voltage == 2.5 and not out[0].hold


def test_old_commands_are_forgotten_in_and_out_of_order() -> None:
    """After sample n the commands of samples < n - 2 CACHE are gone, whatever order they came in (and at most
    4 CACHE are kept, the first received going first); the rest, and the command each sample is processed
    with, are what a fresh scan of everything received gives."""
    from eha_observer.sample_sync import CACHE

    rng = np.random.default_rng(3)
    for shuffled in (False, True):
        sa = SampleAssembler(MS, lockstep=False, timeout=1.0)
        received: dict[int, float] = {}
        n_samples = 6 * CACHE
        order = list(range(n_samples))
        if shuffled:  # commands up to 40 samples out of order, some of them repeated
            order = sorted(order, key=lambda i: i + rng.uniform(0, 40))
            order += [int(i) for i in rng.choice(n_samples, size=30)]
        it = iter(order)
        for k in range(n_samples):
            for _ in range(1 + int(shuffled)):  # shuffled: ahead of the samples, as a late ring can be
                c = next(it, None)
                if c is not None:
                    received[c] = 0.01 * c
                    while len(received) > 4 * CACHE:  # the assembler's bound: the first received goes
                        del received[next(iter(received))]
                    sa.add_command(c * MS, 0.01 * c, 0.0)
            out = [a for a in _all(sa, k, 0.0) if isinstance(a, Process)]
            assert [a.k for a in out] == [k]
            kept = {i: v for i, v in received.items() if i >= k - 2 * CACHE}
            assert dict(sa._commands) == kept, (shuffled, k)
            received = kept
            if k:
                earlier = [i for i in kept if i <= k - 1]
                expected = kept[max(earlier)] if earlier else 0.0
                assert out[0].voltage == expected
