"""Observer health and bad sensor input: diverging covariance -> reset from the measurements, estimate withheld
while re-calibrating, ERROR; non-finite / implausible / backwards / missing samples into the running node."""

from __future__ import annotations

import math
from dataclasses import replace
from typing import Any

import numpy as np
import pytest
from diagnostic_msgs.msg import DiagnosticStatus
from rclpy.parameter import Parameter
from sensor_msgs.msg import FluidPressure, JointState

from eha_common import testing, topics
from eha_observer.config import ObserverConfig
from eha_observer.detector import FaultDetector
from eha_observer.ekbuio import make_observer
from eha_observer.errors import CovarianceError, ObserverError
from eha_observer.observer_node import ObserverNode
from eha_observer.supervisor import SupervisedObserver
from eha_observer.testbench import ClosedLoopRun, simulate

MS = 1_000_000
CAL = 0.1  # s: short calibration so recovery ends within the test


@pytest.fixture(scope="module")
def run() -> ClosedLoopRun:
    return simulate("sine", 0.6, seed=4)


def test_normalized_trace_of_the_initial_covariance_by_hand(run: ClosedLoopRun) -> None:
    # Started from the first reading (no start-up position prior, so no update at sample 0):
    obs = make_observer(ObserverConfig.from_config({"initial.position_source": "sensor"}))
    obs.initialize(run.measured[0])
    # P_0 = diag(0.05^2, 0.015^2, (2e5)^2 x 3, 0) over N = (1 m/s, 0.5 m, 4e6 Pa x 3, 0.5 m):
    expected = 0.05**2 / 1.0 + 0.015**2 / 0.25 + 3 * (2e5 / 4e6) ** 2 + 0.0
    assert obs.normalized_trace() == pytest.approx(expected, rel=1e-12)  # = 0.0109


def test_diverged_covariance_raises_and_keeps_the_state(run: ClosedLoopRun) -> None:
    obs = make_observer(ObserverConfig.from_config({"health.max_covariance_trace": 1e-6}))
    obs.initialize(run.measured[0])
    x0 = obs.state
    with pytest.raises(CovarianceError, match=r"covariance diverged at sample 1: normalised trace .* \(bound 1e-06"):
        obs.step(run.measured[1], None, run.u_prev[1])
    assert obs.k == 0 and np.array_equal(obs.state, x0)
    obs.set_config(ObserverConfig.from_config())
    obs._Ps[0, 0] = math.nan  # a corrupted covariance never yields an estimate (NaN fails every check)
    with pytest.raises(ObserverError):
        obs.step(run.measured[1], None, run.u_prev[1])
    assert obs.k == 0


def test_supervisor_resets_from_the_same_sample_and_withholds_the_estimate(run: ClosedLoopRun) -> None:
    cfg = ObserverConfig.from_config({"calibration_time": CAL})
    obs = make_observer(cfg)
    sup = SupervisedObserver(obs, FaultDetector())
    outs = []
    for k in range(run.t.size):
        if k == 300:
            obs.set_config(replace(cfg, max_covariance_trace=1e-6))  # this sample's update "diverges"
        if k == 301:
            obs.set_config(cfg)
        outs.append(sup.process(run.measured[k], run.valid[k], run.u_prev[k]))
    assert [k for k, o in enumerate(outs) if o.failure] == [300]
    assert "covariance diverged" in (outs[300].failure or "")
    e = outs[300].estimate
    assert e is not None and e.position == run.measured[300, 0] and e.calibrating  # re-initialised from y_300
    usable = [o.estimate_usable for o in outs]
    assert all(usable[:300]) and not any(usable[300:400]) and all(usable[400:])  # withheld for CAL = 100 samples
    assert all(o.estimate is not None for o in outs) and sup.failures == 1


# ---- node -------------------------------------------------------------------------------------------


def _stamp(msg: Any, ns: int) -> None:
    msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(ns, 1_000_000_000)


class Rig(testing.NodeRig[ObserverNode]):
    def __init__(self, ctx: Any, overrides: list[Parameter]) -> None:
        base = [Parameter("calibration_time", value=CAL), Parameter("diagnostics_period", value=0.05)]
        super().__init__(ctx, ObserverNode(context=ctx, parameter_overrides=base + overrides), "fake_plant")
        self.position = self.peer.create_publisher(JointState, topics.POSITION, topics.SENSOR_QOS)
        self.pressures = [self.peer.create_publisher(FluidPressure, t, topics.SENSOR_QOS) for t in topics.PRESSURES]
        self.command = self.peer.create_publisher(JointState, topics.COMMAND, topics.RELIABLE_QOS)
        self.estimates: list[JointState] = []
        self.peer.create_subscription(JointState, topics.ESTIMATE, self.estimates.append, topics.RELIABLE_QOS)
        self.wait_connected([self.position, *self.pressures, self.command], topics.ESTIMATE)

    def sample(self, stamp_ns: int, y: np.ndarray, skip: tuple[int, ...] = ()) -> None:
        if 0 not in skip:
            m = JointState()
            _stamp(m, stamp_ns)
            m.name = [topics.PISTON]
            m.position = [float(y[0])]
            self.position.publish(m)
        for i, pub in enumerate(self.pressures, start=1):
            if i not in skip:
                p = FluidPressure()
                _stamp(p, stamp_ns)
                p.fluid_pressure = float(y[i])
                pub.publish(p)

    def cmd(self, stamp_ns: int, volts: float) -> None:
        m = JointState()
        _stamp(m, stamp_ns)
        m.name = [topics.PUMP_MOTOR]
        m.effort = [float(volts)]
        self.command.publish(m)

    def stamps(self) -> list[int]:
        return [m.header.stamp.sec * 1_000_000_000 + m.header.stamp.nanosec for m in self.estimates]

    def drive(self, run: ClosedLoopRun, ks: range, y: np.ndarray | None = None) -> None:
        """Lockstep: command of k-1, then sample k; wait for estimate k."""
        meas = run.measured if y is None else y
        for k in ks:
            if k > 0:
                self.cmd((k - 1) * MS, run.voltage[k - 1])
            self.sample(k * MS, meas[k])
            assert self.spin_until(lambda k=k: k * MS in self.stamps(), 5.0), f"no estimate {k}"

    def diag_kv(self) -> dict[str, str]:
        return {v.key: v.value for v in self.diag[-1].values}


@pytest.mark.ros
def test_bad_sensor_values_are_excluded_counted_and_the_node_keeps_serving(ctx: Any, run: ClosedLoopRun) -> None:
    y = run.measured.copy()
    y[50, 0] = math.inf  # non-finite position
    y[60, 1] = -math.inf  # non-finite pump-line pressure
    y[70, 0] = 5.0  # 5 m: far beyond the 0.5 m stroke
    y[80, 2] = -5e6  # -50 bar: an absurd negative gauge pressure
    y[90, 3] = 1e9  # 10 000 bar
    rig = Rig(ctx, [Parameter("sample_timeout", value=0.3)])
    try:
        rig.drive(run, range(120), y)
        ex = rig.node.observer.exclusions
        assert ex.nonfinite.tolist() == [1, 1, 0, 0] and ex.out_of_range.tolist() == [1, 0, 1, 1]
        est = np.array([m.position[0] for m in rig.estimates])
        assert rig.stamps() == [k * MS for k in range(120)] and np.all(np.isfinite(est))
        assert np.max(np.abs(est - run.truth[:120, 1])) < 0.02  # the bad samples did not throw the estimate off
        # A report published after the last sample: one received during the drive may predate sample 90.
        seen = len(rig.diag)
        assert testing.spin_until(rig.exe, lambda: len(rig.diag) > seen, 5.0)
        kv = rig.diag_kv()
        assert kv["excluded_nonfinite [x,P1,Ph,Pr]"] == "[1, 1, 0, 0]"
        assert kv["excluded_out_of_range [x,P1,Ph,Pr]"] == "[1, 0, 1, 1]"
    finally:
        rig.close()


@pytest.mark.ros
def test_backwards_stamps_and_a_dropped_burst_then_a_silent_stream(ctx: Any, run: ClosedLoopRun) -> None:
    t0 = 1_700_000_000 * 1_000_000_000  # realtime: wall-clock stamps
    rig = Rig(ctx, [Parameter("clock_mode", value="realtime"), Parameter("health.input_timeout", value=0.2)])
    try:
        for k in range(200):
            if 100 <= k < 120:
                continue  # a burst of 20 samples that never arrive (all four parts)
            if k > 0:
                rig.cmd(t0 + (k - 1) * MS, run.voltage[k - 1])
                assert testing.spin_until(rig.exe, lambda k=k: (k - 1) in rig.node.sync._commands, 5.0)
            rig.sample(t0 + k * MS, run.measured[k])
            assert testing.spin_until(rig.exe, lambda k=k: t0 + k * MS in rig.stamps(), 5.0), k
        # The burst was predicted over, in order, without outputs (realtime catch-up: sample 120 was in already).
        assert rig.stamps() == [t0 + k * MS for k in range(200) if not 100 <= k < 120]
        assert rig.node.sync.counters.predict_only == 20 and rig.node.sync.counters.catch_up == 20
        n = len(rig.estimates)
        rig.sample(t0 + 10 * MS, run.measured[10])  # 190 samples backwards
        rig.sample(t0 + 150 * MS, run.measured[150])  # older than the last one processed, within the cache
        # Both are older than the last sample processed: the stamp discipline drops them (eha_common.stamp_gate;
        # only a re-publish of the latest stamp is answered again), nothing is published, nothing changes.
        assert not testing.spin_until(rig.exe, lambda: len(rig.estimates) > n, 0.2)
        assert rig.node.input_guard.gate.dropped() >= 8  # the four parts of each old sample
        # The stream stops: the diagnostics name the silent inputs. The four parts of the last sample reach
        # their callbacks a few ms apart under load, so one diagnostics tick may name only the first ones
        # silent: wait for the tick that names all five (in schema order).
        all_silent = "position,p1,p_head,p_rod,command"
        assert testing.spin_until(
            rig.exe, lambda: bool(rig.diag) and rig.diag_kv().get("silent_inputs", "") == all_silent, 5.0
        ), rig.diag_kv().get("silent_inputs") if rig.diag else "no diagnostics"
        assert rig.diag[-1].level == DiagnosticStatus.WARN and "silent" in rig.diag[-1].message
    finally:
        rig.close()


@pytest.mark.ros
def test_runtime_divergence_resets_withholds_the_estimate_and_recovers(ctx: Any, run: ClosedLoopRun) -> None:
    rig = Rig(ctx, [Parameter("sample_timeout", value=0.3)])
    try:
        rig.drive(run, range(150))
        assert all(len(m.position) == 1 for m in rig.estimates)
        bad = rig.node.set_parameters([Parameter("health.max_covariance_trace", value=-1.0)])[0]
        assert not bad.successful and "health.max_covariance_trace" in bad.reason
        assert rig.node.set_parameters([Parameter("health.max_covariance_trace", value=1e-6)])[0].successful
        rig.drive(run, range(150, 151))  # this update "diverges": reset from sample 150's measurements
        assert rig.node.set_parameters([Parameter("health.max_covariance_trace", value=100.0)])[0].successful
        rig.drive(run, range(151, 300))
        assert rig.node.supervisor.failures == 1
        withheld = [k for k, m in zip(range(300), rig.estimates, strict=True) if len(m.position) == 0]
        assert withheld == list(range(150, 250))  # the new calibration (CAL = 0.1 s = 100 samples)
        assert testing.spin_until(rig.exe, lambda: len(rig.diag) >= 1, 5.0)
        kv = rig.diag_kv()
        assert kv["observer_failures"] == "1" and kv["estimates_withheld"] == "100" and kv["recovering"] == "false"
    finally:
        rig.close()


@pytest.mark.ros
def test_command_flood_keeps_the_observer_serving(ctx: Any, run: ClosedLoopRun) -> None:
    rig = Rig(ctx, [Parameter("sample_timeout", value=0.3)])
    try:
        rig.drive(run, range(20))
        for i in range(1200):  # far faster than 1 kHz, all non-finite
            rig.cmd(19 * MS, math.nan if i % 2 else math.inf)
        rig.drive(run, range(20, 40))
        assert rig.node.guard.counters.nonfinite == 1200  # reliable keep-all: every one arrived and was counted
        assert rig.stamps() == [k * MS for k in range(40)]
    finally:
        rig.close()
