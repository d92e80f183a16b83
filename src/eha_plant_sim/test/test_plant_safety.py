"""plant_sim's safe state and bad command streams, on the running node (private Context, random domain).

Realtime: hold (0 V, valves closed) until the first valid command; after `watchdog.command_timeout` without
one, hold again with /diagnostics ERROR; only a fresh valid command resumes. Lockstep: a stalled ring is an
ERROR, sim time waits. A command flood neither kills the node nor changes the lockstep result.
"""

from __future__ import annotations

import math
import random
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager

import numpy as np
import pytest
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from rclpy.node import Node
from rclpy.parameter import Parameter
from sensor_msgs.msg import JointState

from eha_common import topics
from eha_common.testing import make_executor, private_context, spin_until
from eha_plant_sim.plant_node import PlantSimNode
from eha_plant_sim.simulator import PlantSimulator, SimulatorConfig

pytestmark = pytest.mark.ros
NS = 1_000_000_000


def command(stamp_ns: int, volts: float) -> JointState:
    msg = JointState()
    msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(stamp_ns, NS)
    msg.name = [topics.PUMP_MOTOR]
    msg.effort = [volts]
    return msg


def ns(msg: JointState) -> int:
    return msg.header.stamp.sec * NS + msg.header.stamp.nanosec


class Controller:
    """Answers every truth sample (if `volts` is not None) and records truth and diagnostics."""

    def __init__(self, node: Node) -> None:
        self.node = node
        self.volts: float | None = None
        self.extra: Callable[[int], list[JointState]] = lambda _s: []
        self.truth: dict[int, list[float]] = {}
        self.answered_wall: list[float] = []  # monotonic time of every answer `volts` sent
        self.diag: list[tuple[bytes, str, dict[str, str]]] = []
        self.pub = node.create_publisher(JointState, topics.COMMAND, topics.RELIABLE_QOS)
        node.create_subscription(JointState, topics.TRUTH, self._on_truth, topics.RELIABLE_QOS)
        node.create_subscription(DiagnosticArray, topics.DIAGNOSTICS, self._on_diag, topics.RELIABLE_QOS)

    def _on_truth(self, msg: JointState) -> None:
        s = ns(msg)
        first = s not in self.truth
        self.truth[s] = list(msg.position)
        if first:
            for c in self.extra(s):
                self.pub.publish(c)
            if self.volts is not None:
                self.pub.publish(command(s, self.volts))
                self.answered_wall.append(time.monotonic())

    def _on_diag(self, msg: DiagnosticArray) -> None:
        st = msg.status[0]
        self.diag.append((st.level, st.message, {kv.key: kv.value for kv in st.values}))


@contextmanager
def rig(**params: object) -> Iterator[tuple[PlantSimNode, Controller, object]]:
    # The plant pins its command source (eha_common.input_guard): the fake controller below.
    base = {"diagnostics_period": 0.05, "sources.controller": "fake_controller"}
    overrides = [Parameter(k, value=v) for k, v in {**base, **params}.items()]
    with private_context() as ctx:
        plant = PlantSimNode(context=ctx, parameter_overrides=overrides)
        node = Node("fake_controller", context=ctx)
        ctl = Controller(node)
        ex = make_executor(ctx)
        ex.add_node(plant)
        ex.add_node(node)
        try:
            assert spin_until(ex, lambda: ctl.pub.get_subscription_count() > 0, 10.0)
            yield plant, ctl, ex
        finally:
            ex.shutdown()
            plant.destroy_node()
            node.destroy_node()


def wait_diag(ex: object, ctl: Controller, pred: Callable[[bytes, str, dict[str, str]], bool], t: float = 30.0) -> bool:
    start = len(ctl.diag)
    return spin_until(ex, lambda: any(pred(*d) for d in ctl.diag[start:]), t)  # type: ignore[arg-type]


def test_realtime_watchdog_holds_reports_and_resumes_only_on_fresh_valid_commands() -> None:
    with rig(clock_mode="realtime") as (plant, ctl, ex):
        # Before the first command: hold (the piston stays exactly at its rest position), not an error.
        assert spin_until(ex, lambda: len(ctl.truth) > 50, 60.0)  # generous: only a failing run waits this long
        assert plant.in_hold
        x = np.array([v[1] for v in ctl.truth.values()])
        assert np.all(x == 0.25)
        assert wait_diag(ex, ctl, lambda lvl, msg, kv: lvl == DiagnosticStatus.OK and "first valid" in msg)
        # A controller answering every sample: the plant leaves the hold and the piston extends.
        ctl.volts = 2.0
        assert spin_until(ex, lambda: not plant.in_hold, 30.0)
        trips0, w0 = int(plant.diagnostics()["watchdog_trips"]), time.monotonic()
        spin_until(ex, lambda: False, 0.3)
        sent = [t for t in ctl.answered_wall if t >= w0]
        gap = max(b - a for a, b in zip([w0, *sent], [*sent, time.monotonic()], strict=True))
        if gap < 0.040:  # every answer within 40 ms of the previous one (measured here), well inside the 50 ms
            assert not plant.in_hold, "a controller answering every sample must keep the watchdog fed"
            assert int(plant.diagnostics()["watchdog_trips"]) == trips0
        else:  # a starved test process answered late: the plant may have held, correctly; it resumes on answers
            print(f"\nloaded machine: answers up to {gap * 1e3:.0f} ms apart; not judging the watchdog's feed here")
            assert spin_until(ex, lambda: not plant.in_hold, 30.0)
        trips_before = int(plant.diagnostics()["watchdog_trips"])
        # The controller goes silent: after the timeout the plant holds, 0 V, ERROR with the measured delay.
        ctl.volts = None
        silent_from = time.monotonic()
        assert spin_until(ex, lambda: plant.in_hold, 30.0)
        noticed = time.monotonic() - silent_from
        assert wait_diag(ex, ctl, lambda lvl, msg, kv: lvl == DiagnosticStatus.ERROR and "safe state" in msg)
        kv = plant.diagnostics()
        delay = float(kv["watchdog_trip_delay_ms"]) / 1e3
        trip_ns = int(kv["watchdog_trip_stamp_ns"])
        print(
            f"\nwatchdog trip: {delay * 1e3:.2f} ms after the last valid command (noticed {noticed * 1e3:.0f} ms "
            f"after the controller stopped, detection lag {kv['watchdog_detection_lag_ms']} ms)"
        )
        # Judged on the samples' own times: the pump stops at the first sample whose interval would end more
        # than 50 ms after the last valid command, i.e. within (50 ms - dt, 50 ms], whatever the CPU load.
        assert 0.049 - 1e-5 <= delay <= 0.05 + 1e-9  # (reported with 0.01 ms resolution)
        assert kv["last_voltage"] == "0" and int(kv["watchdog_trips"]) == trips_before + 1
        # Hydraulically locked: 20 ms after the trip the piston no longer moves.
        assert spin_until(ex, lambda: max(ctl.truth) > trip_ns + 120 * 1_000_000, 30.0)
        late = np.array([v[:2] for s, v in sorted(ctl.truth.items()) if trip_ns + 20_000_000 <= s])
        # (Residual creep: the core, valves closed after 0.05-1.5 s at +-1-2 V, creeps at 4e-6-8e-5 m/s, and for
        # up to ~25 ms at 1.6e-4 m/s inside the friction's stiction band, against ~0.13 m/s before the trip.)
        assert np.max(np.abs(late[:, 0])) < 5e-4 and np.ptp(late[:, 1]) < 1e-5
        # Neither invalid nor stale commands resume: NaN, and a valid answer to a sample before the trip (but
        # newer than the last one answered, which is ~50 ms before it: older ones are ignored by stamp anyway).
        # (Answers the controller sent before it went silent may still be arriving late on a loaded machine:
        # they count as stale too, hence the count from here on.)
        stale0 = int(plant.diagnostics()["commands_stale_after_trip"])
        ctl.pub.publish(command(trip_ns - 10_000_000, 1.0))
        ctl.pub.publish(command(max(ctl.truth), math.nan))
        assert spin_until(ex, lambda: int(plant.diagnostics()["commands_stale_after_trip"]) >= stale0 + 1, 30.0)
        spin_until(ex, lambda: False, 0.1)
        assert plant.in_hold
        kv = plant.diagnostics()
        # The stale 1 V answer is not the voltage a resume would hold: the trip's 0 V stays.
        assert kv["last_voltage"] == "0" and kv["applied_voltage"] == "0"
        # A fresh valid command does.
        ctl.volts = 1.0
        assert spin_until(ex, lambda: not plant.in_hold, 30.0)
        assert wait_diag(ex, ctl, lambda lvl, msg, kv: lvl != DiagnosticStatus.ERROR)


def test_lockstep_stall_is_an_error_and_sim_time_waits() -> None:
    with rig(**{"watchdog.lockstep_stall_timeout": 0.2, "republish_timeout": 0.05}) as (plant, ctl, ex):
        answered: list[int] = []

        def five(s: int) -> list[JointState]:
            if len(answered) < 5:
                answered.append(s)
                return [command(s, 1.0)]
            return []

        ctl.extra = five
        assert spin_until(ex, lambda: plant.diagnostics()["step_index"] == "5", 10.0)
        assert wait_diag(ex, ctl, lambda lvl, msg, kv: lvl == DiagnosticStatus.ERROR and "stands still" in msg)
        assert plant.diagnostics()["safe_state"] == "stalled" and plant.diagnostics()["step_index"] == "5"
        ctl.pub.publish(command(5 * 1_000_000, 1.0))  # the missing answer arrives: sim time runs again
        assert spin_until(ex, lambda: plant.diagnostics()["step_index"] == "6", 5.0)
        assert wait_diag(ex, ctl, lambda lvl, msg, kv: lvl != DiagnosticStatus.ERROR and kv["safe_state"] == "no")


def test_lockstep_command_flood_changes_nothing_but_the_counters() -> None:
    rng = random.Random(5)
    n = 150

    def flood(s: int) -> list[JointState]:
        # 40 bad commands per sample before the good one: other stamps, NaN, Inf, absurd voltages.
        bad = [command(s + rng.choice((-2, -1, 1, 3)) * 1_000_000, rng.uniform(-10, 10)) for _ in range(30)]
        bad += [command(s, v) for v in (math.nan, math.inf, -math.inf)] if s % 7 == 0 else []
        return bad if s < n * 1_000_000 else []

    with rig() as (plant, ctl, ex):
        ctl.extra = flood
        ctl.volts = 1.5
        assert spin_until(ex, lambda: len(ctl.truth) > n, 30.0)
        kv = plant.diagnostics()
        # Older than the last answer or after the newest sample: dropped by the stamp gate (its horizon: the
        # plant's newest sample); a re-sent answer to the previous sample: ignored by the plant.
        gate_drops = plant.input_guard.gate.dropped(topics.COMMAND)
    got = np.array([ctl.truth[k * 1_000_000][:5] for k in range(n)])
    # The flood is ignored (other stamps, or the sample was answered already): the trajectory is exactly the
    # core's with 1.5 V, except that at k = 0, 7, 14, ... a NaN answer came first: the last valid voltage is
    # held then (0 V at k = 0, 1.5 V later).
    volts = np.full(n, 1.5)
    volts[0] = 0.0
    ref = PlantSimulator(SimulatorConfig.from_config()).run(volts)
    np.testing.assert_array_equal(got, ref.truth)
    assert int(kv["commands_ignored_stamp"]) + gate_drops >= 30 * (n - 1)


def test_realtime_command_flood_above_1khz_keeps_the_plant_publishing() -> None:
    with rig(clock_mode="realtime") as (plant, ctl, ex):
        ctl.volts = 0.5
        assert spin_until(ex, lambda: not plant.in_hold, 10.0)
        before, k0 = len(ctl.truth), plant._sim.k
        kv0 = plant.diagnostics()

        gate0 = plant.input_guard.gate.dropped(topics.COMMAND)

        def counted() -> int:  # flood commands seen: re-answers of the held sample, older than it (by the plant or,
            kv = plant.diagnostics()  # once a newer answer came, by its stamp gate as `old`), or (once the flood
            keys = ("commands_repeated", "commands_ignored_stamp", "commands_stale_after_trip")  # delayed the real
            gate = plant.input_guard.gate.dropped(topics.COMMAND) - gate0  # answers past the timeout) older than
            return sum(int(kv[k]) - int(kv0[k]) for k in keys) + gate  # the trip

        s = max(ctl.truth)
        sent, publishing_ns = 5000, 0
        for _ in range(25):  # 5000 commands re-answering one sample, in bursts (keep-all: let them drain)
            t0_ns = time.perf_counter_ns()
            for _ in range(200):
                ctl.pub.publish(command(s, 0.5))
            publishing_ns += time.perf_counter_ns() - t0_ns
            ex.spin_once(timeout_sec=0.0)  # type: ignore[attr-defined]  # (the plant's catch-up steps run here)
        # A flood when each burst outruns the 1 ms samples (timed here, publishing only: the time the plant spends
        # catching up in between is the plant's). On a starved machine the reliable writer's flow control slows
        # the bursts below that: the checks below still hold (every command counted, none feeds the watchdog),
        # only the "above 1 kHz" part is then not exercised, and the output says so.
        burst_ms = publishing_ns / 25 / 1e6
        flood = burst_ms < 200
        print(
            f"\nflood: {sent} commands in bursts of 200 taking {burst_ms:.1f} ms each"
            + ("" if flood else " (slower than 1 kHz on this loaded machine: not a flood)")
        )
        # Reliable keep-all: every one arrives and is counted; none is taken as "the loop is alive".
        assert spin_until(ex, lambda: counted() >= sent, 60.0), (counted(), sent)  # generous: drains late
        # While this executor worked through the flood the controller's real answers may have been more than
        # 50 ms late: then the plant held (correctly) and resumes on the next fresh answer.
        assert spin_until(ex, lambda: not plant.in_hold, 30.0)
        # ... and keeps stepping with wall time (the sample due by its clock is reached), publishing to the
        # controller. Counts of samples per wall second would depend on the machine's load, not on the plant.
        n1 = len(ctl.truth)
        spin_until(ex, lambda: False, 0.5)
        due = (time.time_ns() - plant._t0_ns) // 1_000_000
        assert spin_until(ex, lambda: plant._sim.k >= due, 30.0), (plant._sim.k, due)
        assert spin_until(ex, lambda: len(ctl.truth) > n1, 30.0)
        assert len(ctl.truth) > before and plant._sim.k > k0


def test_two_command_publishers_are_an_error() -> None:
    with rig() as (plant, ctl, ex):
        ctl.volts = 0.0
        other = Node("second_controller", context=ctl.node.context)
        other.create_publisher(JointState, topics.COMMAND, topics.RELIABLE_QOS)
        ex.add_node(other)  # type: ignore[attr-defined]
        try:
            assert wait_diag(ex, ctl, lambda lvl, msg, kv: lvl == DiagnosticStatus.ERROR and "2 publishers" in msg)
            assert plant.diagnostics()["command_publishers"] == "2"
        finally:
            ex.remove_node(other)  # type: ignore[attr-defined]
            other.destroy_node()


@pytest.mark.parametrize("mode", ["lockstep", "realtime"])
def test_stop_service_ends_stepping_and_names_the_last_sample(mode: str) -> None:
    from std_srvs.srv import Trigger

    with rig(clock_mode=mode) as (plant, ctl, ex):
        ctl.volts = 1.0
        assert spin_until(ex, lambda: len(ctl.truth) > 200, 60.0)  # generous: only a failing run waits this long
        client = ctl.node.create_client(Trigger, "/plant_sim/stop")
        assert spin_until(ex, client.service_is_ready, 30.0)
        future = client.call_async(Trigger.Request())
        assert spin_until(ex, future.done, 30.0)
        reply = future.result().message
        last = int(reply.rsplit("last_stamp_ns=", 1)[1])
        # Every sample up to the named one arrives, none after it; the diagnostics say why it stopped.
        assert spin_until(ex, lambda: max(ctl.truth) >= last, 30.0)
        spin_until(ex, lambda: False, 0.3)
        assert max(ctl.truth) == last and plant.finished
        assert int(plant.diagnostics()["step_index"]) == (last - plant._t0_ns) // 1_000_000
        assert wait_diag(ex, ctl, lambda lvl, msg, kv: lvl == DiagnosticStatus.OK and msg == "finished: stop requested")
        # A second call changes nothing and names the same sample.
        again = client.call_async(Trigger.Request())
        assert spin_until(ex, again.done, 30.0)
        assert again.result().message == reply
