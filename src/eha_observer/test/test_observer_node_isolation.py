"""observer node: the sensor-isolation outputs on a private Context. A head-pressure step from sample 250 is fed in
lockstep; /eha/observer/isolation equals the core (IsolatingObserver) fed the same samples, number for number, the
latched /eha/observer/isolated_sensors gives a late subscriber 'p_head', and /diagnostics has an ERROR isolation
status naming the sensor, its residual and the threshold."""

from __future__ import annotations

from collections.abc import Iterator

import numpy as np
import pytest
from diagnostic_msgs.msg import DiagnosticStatus
from rclpy.context import Context
from rclpy.parameter import Parameter
from sensor_msgs.msg import JointState
from std_msgs.msg import String

from eha_common import testing, topics
from eha_observer.config import DetectorConfig, ObserverConfig, load_params
from eha_observer.detector import FaultDetector
from eha_observer.ekbuio import make_observer
from eha_observer.isolation import IsolatingObserver, IsolationConfig, SensorIsolator
from eha_observer.supervisor import SupervisedObserver
from eha_observer.testbench import ClosedLoopRun, simulate
from eha_plant_sim.faults import StepFault

from .test_observer_node import MS, Rig, _drive, _ns

pytestmark = pytest.mark.ros
N = 400
CAL = 0.1
ONSET = 0.25


@pytest.fixture(scope="module")
def run() -> ClosedLoopRun:
    return simulate("sine", N * 1e-3, [StepFault(name="f", sensor="p_head", start=ONSET, value=5e5)], seed=4)


class IsoRig(Rig):
    def __init__(self, ctx, overrides: list[Parameter]) -> None:  # type: ignore[no-untyped-def]
        super().__init__(ctx, overrides)
        self.isolation: list[JointState] = []
        self.peer.create_subscription(JointState, topics.ISOLATION, self.isolation.append, topics.RELIABLE_QOS)


@pytest.fixture
def rig(ctx: Context) -> Iterator[IsoRig]:
    # The reference is the bank without the online estimate (with it: test_observer_node_adaptation.py).
    no_estimate = Parameter("adaptation.enabled", value=False)
    r = IsoRig(ctx, [Parameter("calibration_time", value=CAL), Parameter("sample_timeout", value=0.3), no_estimate])
    try:
        yield r
    finally:
        r.close()


def _core(run: ClosedLoopRun) -> np.ndarray:
    """(n, 3, 4) isolated / residual / statistic of the core on the same samples."""
    cfg = ObserverConfig.from_config({"calibration_time": CAL})
    fdi = IsolatingObserver(
        SupervisedObserver(make_observer(cfg), FaultDetector(DetectorConfig.from_config())),
        SensorIsolator(IsolationConfig.from_params(load_params())),
    )
    out = np.zeros((N, 3, 4))
    for k in range(N):
        _o, iso = fdi.process(run.measured[k], run.valid[k], float(run.u_prev[k]))
        assert iso is not None
        out[k] = iso.isolated, iso.residual, iso.statistic
    return out


def test_isolation_outputs_equal_the_core_and_are_latched(rig: IsoRig, run: ClosedLoopRun) -> None:
    _drive(rig, run, N, {})
    assert testing.spin_until(rig.exe, lambda: len(rig.isolation) >= N, 5.0)
    assert [_ns(m) for m in rig.isolation] == [k * MS for k in range(N)]
    assert all(list(m.name) == list(topics.ISOLATION_NAMES) for m in rig.isolation)
    got = np.array([[list(m.position), list(m.velocity), list(m.effort)] for m in rig.isolation])
    core = _core(run)
    np.testing.assert_array_equal(got, core)
    k_iso = int(np.flatnonzero(got[:, 0, 2])[0])
    assert ONSET * 1e3 <= k_iso <= ONSET * 1e3 + 100 and not np.delete(got[:, 0], 2, axis=1).any()
    # A late subscriber of the latched topic gets the current set.
    late: list[str] = []
    rig.peer.create_subscription(String, topics.ISOLATED_SENSORS, lambda m: late.append(m.data), topics.LATCHED_QOS)
    assert testing.spin_until(rig.exe, lambda: bool(late), 5.0) and late[-1] == "p_head"
    # /diagnostics: the isolation status (second entry) is ERROR and names the sensor, residual and threshold.
    seen = len(rig.diagnostics)
    assert testing.spin_until(rig.exe, lambda: len(rig.diagnostics) >= seen + 2, 5.0)
    st = rig.diagnostics[-1].status[2]
    values = {kv.key: kv.value for kv in st.values}
    assert st.level == DiagnosticStatus.ERROR and "p_head" in st.message and "mean shift" in st.message
    assert values["isolated_sensors"] == "p_head" and values["p_head.isolated"] == "true"
    assert float(values["p_head.residual [sigma]"]) == pytest.approx(core[-1, 1, 2], rel=1e-3)
    assert values["p_head.threshold"].startswith("h = 20") and values["position.threshold"] == "kappa = 0.03 m"
    assert values["p1.isolated"] == "false" and "p_head.isolated_since [s]" in values
