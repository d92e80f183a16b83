"""observer node in-process on a private Context (random domain): simulated sensor samples in, estimate /
d^s / flag / diagnostics out, compared number for number with the core fed the same samples."""

from __future__ import annotations

import math
from collections.abc import Iterator
from pathlib import Path

import numpy as np
import pytest
from diagnostic_msgs.msg import DiagnosticStatus
from rclpy.context import Context
from rclpy.parameter import Parameter
from sensor_msgs.msg import FluidPressure, JointState
from std_msgs.msg import Bool

from eha_common import testing, topics
from eha_common.errors import ConfigFileError, ParameterError, UnknownParameterError
from eha_observer.config import ObserverConfig
from eha_observer.ekbuio import RunResult, make_observer
from eha_observer.observer_node import FAULT_NAMES, PRESSURE_NAMES, ObserverNode
from eha_observer.testbench import ClosedLoopRun, simulate

pytestmark = pytest.mark.ros
MS = 1_000_000
NS = 1_000_000_000
N = 400
CAL = 0.1  # s: short calibration so the UIO path runs within the test


def _stamp(msg, ns: int) -> None:  # type: ignore[no-untyped-def]
    msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(ns, NS)


def _ns(msg) -> int:  # type: ignore[no-untyped-def]
    return int(msg.header.stamp.sec) * NS + int(msg.header.stamp.nanosec)


@pytest.fixture(scope="module")
def run() -> ClosedLoopRun:
    r = simulate("sine", N * 1e-3, seed=3)
    measured = r.measured.copy()
    measured[150, 0] = math.nan  # non-finite position: excluded from the update, counted
    measured[160, 1] = 5e7  # 500 bar: out of the plausible range
    return ClosedLoopRun(
        r.trajectory, r.t, r.truth, measured, r.valid, r.voltage, r.reference, r.fault, r.nominal_fault
    )


def _core(run: ClosedLoopRun, valid: np.ndarray) -> RunResult:
    cfg = ObserverConfig.from_config({"calibration_time": CAL})
    return make_observer(cfg).run(run.measured, run.u_prev, valid)


NO_ESTIMATE = Parameter("adaptation.enabled", value=False)


class Rig(testing.NodeRig[ObserverNode]):
    """A fake plant (sensor + command publishers) and a recorder of every observer output."""

    def __init__(self, ctx, overrides: list[Parameter]) -> None:  # type: ignore[no-untyped-def]
        super().__init__(ctx, ObserverNode(context=ctx, parameter_overrides=overrides), "fake_plant")
        self.position = self.peer.create_publisher(JointState, topics.POSITION, topics.SENSOR_QOS)
        self.pressures = [self.peer.create_publisher(FluidPressure, t, topics.SENSOR_QOS) for t in topics.PRESSURES]
        self.command = self.peer.create_publisher(JointState, topics.COMMAND, topics.RELIABLE_QOS)
        self.estimates: list[JointState] = []
        self.pressure_est: list[JointState] = []
        self.faults: list[JointState] = []
        self.flags: list[bool] = []
        self.peer.create_subscription(JointState, topics.ESTIMATE, self.estimates.append, topics.RELIABLE_QOS)
        self.peer.create_subscription(
            JointState, topics.ESTIMATE_PRESSURES, self.pressure_est.append, topics.RELIABLE_QOS
        )
        self.peer.create_subscription(JointState, topics.FAULT_ESTIMATE, self.faults.append, topics.RELIABLE_QOS)
        self.peer.create_subscription(Bool, topics.FAULT_FLAG, lambda m: self.flags.append(m.data), topics.LATCHED_QOS)
        self.wait_connected([self.position, *self.pressures, self.command], topics.FAULT_ESTIMATE)

    def send_sample(self, k: int, y: np.ndarray, skip: tuple[int, ...] = ()) -> None:
        self.send_sample_at(k * MS, y, skip)

    def send_sample_at(self, stamp_ns: int, y: np.ndarray, skip: tuple[int, ...] = ()) -> None:
        if 0 not in skip:
            m = JointState()
            _stamp(m, stamp_ns)
            m.name = [topics.PISTON]
            m.position = [float(y[0])]
            self.position.publish(m)
        for i, pub in enumerate(self.pressures, start=1):
            if i in skip:
                continue
            p = FluidPressure()
            _stamp(p, stamp_ns)
            p.fluid_pressure = float(y[i])
            p.variance = 4e10
            pub.publish(p)

    def send_command(self, k: int, volts: float) -> None:
        m = JointState()
        _stamp(m, k * MS)
        m.name = [topics.PUMP_MOTOR]
        m.effort = [float(volts)]
        self.command.publish(m)

    def stamps(self) -> list[int]:
        return [_ns(m) for m in self.estimates]

    def wait_for(self, k: int, count: int | None = None, timeout: float = 30.0) -> bool:
        return self.spin_until(
            lambda: (count is None and k * MS in self.stamps()) or (count is not None and len(self.estimates) >= count),
            timeout,
        )


@pytest.fixture
def rig(ctx: Context) -> Iterator[Rig]:
    # A generous timeout: a part delayed by a busy CPU must not be mistaken for a dropout.
    # The reference is the EKBUIO without the online estimate (the node with it: test_observer_node_adaptation.py).
    r = Rig(ctx, [Parameter("calibration_time", value=CAL), Parameter("sample_timeout", value=0.3), NO_ESTIMATE])
    try:
        yield r
    finally:
        r.close()


def _drive(rig: Rig, run: ClosedLoopRun, n: int, skip: dict[int, tuple[int, ...]]) -> None:
    """Lockstep: sample k (all parts but `skip[k]`) + command of k - 1, then wait for estimate k. A sample
    with parts withheld is given up when the next sample's parts arrive (an event the test causes, not a wall
    timeout): its estimate is awaited after sample k + 1 has been sent."""
    for k in range(n):
        if k > 0:
            rig.send_command(k - 1, run.voltage[k - 1])
        rig.send_sample(k, run.measured[k], skip.get(k, ()))
        if k in skip and k + 1 < n:
            continue
        for j in range(k, -1, -1):
            assert rig.wait_for(j), f"no estimate for sample {j}"
            if j - 1 not in skip:
                break


def test_lockstep_outputs_equal_the_core(rig: Rig, run: ClosedLoopRun) -> None:
    # Dropped messages: the sample is processed as dropouts when a later sample's part arrives. The wall
    # timeout is set far beyond any scheduling delay, so the count below is exactly the parts withheld.
    assert rig.node.set_parameters([Parameter("sample_timeout", value=10.0)])[0].successful  # the schema maximum
    skip = {200: (2,), 201: (0, 3)}
    valid = np.ones((N, 4), dtype=bool)
    valid[200, 2] = False
    valid[201, [0, 3]] = False
    _drive(rig, run, N, skip)
    assert testing.spin_until(rig.exe, lambda: len(rig.pressure_est) >= N and len(rig.faults) >= N, 5.0)
    core = _core(run, valid)
    assert rig.stamps() == [k * MS for k in range(N)]  # every sample exactly once, in order
    est = np.array([[m.velocity[0], m.position[0]] for m in rig.estimates])
    np.testing.assert_array_equal(est, core.state[:, :2])
    assert all(list(m.name) == list(PRESSURE_NAMES) for m in rig.pressure_est)
    np.testing.assert_array_equal(np.array([list(m.position) for m in rig.pressure_est]), core.state[:, 2:5])
    assert all(list(m.name) == list(FAULT_NAMES) for m in rig.faults)
    fault = np.array([list(m.position) for m in rig.faults])
    np.testing.assert_array_equal(fault[:, 0], core.sensor_fault)
    np.testing.assert_array_equal(np.isnan(fault[:, 2]), np.isnan(core.nis))
    np.testing.assert_array_equal(fault[~np.isnan(fault[:, 2]), 2], core.nis[~np.isnan(core.nis)])
    assert set(fault[:, 1]) == {0.0}  # |d^s| < kappa = 0.03 m: no flag
    # One Bool per sample (the latched, keep-last-1 topic may coalesce a burst for a slow reader).
    assert len(rig.flags) >= 0.9 * N and not any(rig.flags)
    ex = rig.node.observer.exclusions
    assert ex.nonfinite.tolist() == [1, 0, 0, 0] and ex.out_of_range.tolist() == [0, 1, 0, 0]
    assert rig.node.sync.counters.dropouts == 3
    # Diagnostics (about 10 Hz): report the exclusions; level is bytes in rclpy.
    seen = len(rig.diagnostics)
    assert testing.spin_until(rig.exe, lambda: len(rig.diagnostics) >= seen + 2, 5.0)  # a report after the run
    status = rig.diagnostics[-1].status[0]
    assert isinstance(status.level, bytes)
    values = {kv.key: kv.value for kv in status.values}
    assert values["excluded_nonfinite [x,P1,Ph,Pr]"] == "[1, 0, 0, 0]"
    assert values["dropped_parts"] == "3"
    assert float(values["kappa [m]"]) == 0.03
    assert float(values["sensor_fault [m]"]) == pytest.approx(core.sensor_fault[-1], rel=1e-5)


def test_duplicates_are_answered_from_the_cache(rig: Rig, run: ClosedLoopRun) -> None:
    _drive(rig, run, 30, {})
    before = list(rig.estimates)
    rig.send_sample(29, run.measured[29])  # the plant re-publishes its latest sample
    assert rig.wait_for(0, count=31)
    again = rig.estimates[30]
    assert _ns(again) == 29 * MS and list(again.position) == list(before[29].position)
    rig.send_sample(25, run.measured[25])  # older than the last one processed: dropped (stamp discipline)
    # No further output (spinning long enough for an answer to the old sample to arrive).
    assert not testing.spin_until(rig.exe, lambda: len(rig.estimates) > 31, 0.2)
    assert len(rig.estimates) == 31
    assert rig.node.input_guard.gate.dropped() == 4  # its four parts
    # ... and the stream continues where it was: sample 30 is the next step, not a repeat.
    rig.send_command(29, run.voltage[29])
    rig.send_sample(30, run.measured[30])
    assert rig.wait_for(30)
    core = _core(run, np.ones((N, 4), dtype=bool))
    assert rig.estimates[-1].position[0] == core.state[30, 1]
    assert rig.node.sync.counters.duplicates >= 1


def test_parameters_are_validated_at_runtime(rig: Rig, run: ClosedLoopRun) -> None:
    node = rig.node
    res = node.set_parameters([Parameter("detector.kappa", value=-1.0)])
    assert not res[0].successful and "detector.kappa" in res[0].reason
    res = node.set_parameters([Parameter("validity.position_min", value=2.0)])  # above position_max
    assert not res[0].successful and "validity.position_min" in res[0].reason
    res = node.set_parameters([Parameter("detector.persistence", value=0)])
    assert not res[0].successful and "detector.persistence" in res[0].reason
    res = node.set_parameters([Parameter("sample_period", value=0.002)])  # read-only
    assert not res[0].successful
    assert node.detector.config.kappa == 0.03
    # A valid set takes effect: a threshold below the d^s noise raises the flag after the calibration.
    res = node.set_parameters([Parameter("detector.kappa", value=1e-4)])
    assert res[0].successful and node.detector.config.kappa == 1e-4
    _drive(rig, run, 200, {})
    assert any(rig.flags)
    assert testing.spin_until(
        rig.exe, lambda: bool(rig.diagnostics) and rig.diagnostics[-1].status[0].level == DiagnosticStatus.ERROR, 5.0
    )
    # The latched flag topic hands the current value to a late subscriber.
    late: list[bool] = []
    rig.peer.create_subscription(Bool, topics.FAULT_FLAG, lambda m: late.append(m.data), topics.LATCHED_QOS)
    assert testing.spin_until(rig.exe, lambda: bool(late), 5.0)
    assert late[-1] == rig.flags[-1]


@pytest.mark.parametrize(
    ("overrides", "error", "match"),
    [
        ([Parameter("detector.kappa", value=0.0)], ParameterError, "detector.kappa"),
        ([Parameter("detector.kapa", value=0.02)], UnknownParameterError, "detector.kapa"),
        ([Parameter("validity.pressure_min", value=2e7)], ParameterError, "validity.pressure_min"),
        ([Parameter("sample_period", value=0.002)], ParameterError, "sample_period"),
        ([Parameter("plant_params_file", value="/nonexistent/plant.yaml")], ConfigFileError, "/nonexistent"),
    ],
)
def test_bad_startup_parameters_are_rejected(overrides: list[Parameter], error: type, match: str) -> None:
    with testing.private_context() as ctx, pytest.raises(error, match=match):
        ObserverNode(context=ctx, parameter_overrides=overrides)


def test_plant_model_from_a_user_file(tmp_path: Path) -> None:
    src = Path(__file__).resolve().parents[3] / "config" / "plant_sim.yaml"
    text = src.read_text().replace("piston_mass: 0.43 ", "piston_mass: 0.5  ")
    assert "piston_mass: 0.5" in text
    f = tmp_path / "rig.yaml"
    f.write_text(text)
    with testing.private_context() as ctx:
        node = ObserverNode(context=ctx, parameter_overrides=[Parameter("plant_params_file", value=str(f))])
        try:
            assert node.observer.params.piston_mass == 0.5
        finally:
            node.destroy_node()


def test_commands_go_through_the_plants_guard(rig: Rig, run: ClosedLoopRun) -> None:
    # Non-finite: the plant holds the last valid voltage; beyond +-10 V: clamped (config/plant_sim.yaml).
    volts = run.voltage[:60].copy()
    volts[20] = math.nan
    volts[30] = 15.0
    for k in range(60):
        if k > 0:
            rig.send_command(k - 1, volts[k - 1])
        rig.send_sample(k, run.measured[k])
        assert rig.wait_for(k)
    applied = volts.copy()
    applied[20] = applied[19]
    applied[30] = 10.0
    u_prev = np.concatenate([[0.0], applied[:-1]])
    cfg = ObserverConfig.from_config({"calibration_time": CAL})
    core = make_observer(cfg).run(run.measured[:60], u_prev)
    np.testing.assert_array_equal([m.position[0] for m in rig.estimates], core.state[:, 1])
    assert rig.node.guard.counters.nonfinite == 1 and rig.node.guard.counters.clamped == 1


def test_realtime_gap_is_predicted_over(run: ClosedLoopRun) -> None:
    # Realtime: wall-clock stamps t0 + k dt, no waiting for commands; sample 30 never arrives and is a
    # predict-only step once sample 31 is in: the state advances over it, but nothing is published for it
    # (a catch-up step: no sensor sample has its stamp and a newer one is in).
    t0 = 1_700_000_000_000_000_000
    with testing.private_context() as ctx:
        rig = Rig(ctx, [Parameter("clock_mode", value="realtime"), Parameter("sample_timeout", value=0.3), NO_ESTIMATE])
        try:
            for k in range(40):
                if k > 0:
                    m = JointState()
                    _stamp(m, t0 + (k - 1) * MS)
                    m.name = [topics.PUMP_MOTOR]
                    m.effort = [float(run.voltage[k - 1])]
                    rig.command.publish(m)
                    # the command must be in before the sample: realtime takes the latest one received
                    assert testing.spin_until(rig.exe, lambda k=k: rig.node.sync._commands.get(k - 1) is not None, 5.0)
                if k == 30:
                    continue
                rig.send_sample_at(t0 + k * MS, run.measured[k])
                assert testing.spin_until(rig.exe, lambda k=k: t0 + k * MS in rig.stamps(), 5.0), k
            assert testing.spin_until(rig.exe, lambda: len(rig.faults) >= 39, 5.0)
        finally:
            rig.close()
    published = [k for k in range(40) if k != 30]
    assert rig.stamps() == [t0 + k * MS for k in published]
    valid = np.ones((40, 4), dtype=bool)
    valid[30] = False
    core = make_observer().run(run.measured[:40], run.u_prev[:40], valid)
    np.testing.assert_array_equal([m.position[0] for m in rig.estimates], core.state[published, 1])
    assert len(rig.faults) == 39 and all(math.isfinite(m.position[2]) for m in rig.faults[1:])  # NIS of updates
    c = rig.node.sync.counters
    assert c.predict_only == 1 and c.catch_up == 1


def test_nis_band_is_the_chi_square_quantiles_of_the_window():
    """The mean-NIS band: chi2 quantiles of the window's total dof over its count. Reference: chi2 with 2 dof
    has the closed-form quantile q(p) = -2 ln(1 - p); the cached value is the same after the window moved on."""
    from eha_observer.observer_node import NisWindow

    a = (1.0 - 0.999) / 2.0
    w = NisWindow(4)
    assert all(math.isnan(v) for v in w.band())
    w.add(1.0, 2)
    lo, hi = w.band()
    assert lo == pytest.approx(-2.0 * math.log(1.0 - a), rel=1e-12)
    assert hi == pytest.approx(-2.0 * math.log(a), rel=1e-12)
    for nis in (0.5, 3.0, 2.0, 7.0):  # the window fills (4 x 2 dof) and then slides: the same total dof
        w.add(nis, 2)
    sliding = w.band()
    from scipy.stats import chi2

    ref = chi2.ppf([a, 1.0 - a], 8) / 4
    assert sliding == pytest.approx(tuple(ref), rel=1e-12)
    w.add(1.0, 3)  # one update with 3 rows: the total is 9
    assert w.band() == pytest.approx(tuple(chi2.ppf([a, 1.0 - a], 9) / 4), rel=1e-12)
    w.add(math.nan, 2)  # ignored
    w.add(1.0, 0)  # ignored
    assert w.band() == pytest.approx(tuple(chi2.ppf([a, 1.0 - a], 9) / 4), rel=1e-12)
