"""observer node with the online effective-parameter estimate on (`adaptation.enabled`, eha_observer.adaptation), on
a private Context: a sine through a plant whose bulk modulus is 0.8x the observer's model, fed in lockstep.
/eha/observer/isolation equals the core (IsolatingObserver with the adapter) fed the same samples, number for
number; /eha/observer/model_parameters carries the core's factors, standard deviations and effective values of
the last sample; /diagnostics has the model-parameter status with the same numbers."""

from __future__ import annotations

from collections.abc import Iterator

import numpy as np
import pytest
from diagnostic_msgs.msg import DiagnosticStatus
from rclpy.context import Context
from rclpy.parameter import Parameter
from sensor_msgs.msg import JointState

from eha_common import testing, topics
from eha_observer.adaptation import GROUPS, AdaptationConfig
from eha_observer.config import DetectorConfig, ObserverConfig, load_params
from eha_observer.detector import FaultDetector
from eha_observer.ekbuio import make_observer
from eha_observer.isolation import IsolatingObserver, IsolationConfig, SensorIsolator, make_adapter
from eha_observer.observer_node import MODEL_PARAMETERS
from eha_observer.supervisor import SupervisedObserver
from eha_observer.testbench import ClosedLoopRun, simulate
from eha_plant_sim.config import PlantParams

from .test_observer_node import MS, Rig, _drive, _ns

pytestmark = pytest.mark.ros
N = 400
CAL = 0.1


@pytest.fixture(scope="module")
def run() -> ClosedLoopRun:
    beta = 0.8 * PlantParams.from_config().bulk_modulus_max
    return simulate("sine", N * 1e-3, [], seed=4, overrides={"model.bulk_modulus_max": beta})


class AdaptRig(Rig):
    def __init__(self, ctx, overrides: list[Parameter]) -> None:  # type: ignore[no-untyped-def]
        super().__init__(ctx, overrides)
        self.isolation: list[JointState] = []
        self.model: list[JointState] = []
        self.peer.create_subscription(JointState, topics.ISOLATION, self.isolation.append, topics.RELIABLE_QOS)
        self.peer.create_subscription(JointState, MODEL_PARAMETERS, self.model.append, topics.RELIABLE_QOS)


@pytest.fixture
def rig(ctx: Context) -> Iterator[AdaptRig]:
    r = AdaptRig(
        ctx,
        [
            Parameter("calibration_time", value=CAL),
            Parameter("sample_timeout", value=0.3),
            Parameter("adaptation.enabled", value=True),
        ],
    )
    try:
        yield r
    finally:
        r.close()


def _core(run: ClosedLoopRun) -> tuple[np.ndarray, IsolatingObserver]:
    cfg = ObserverConfig.from_config({"calibration_time": CAL})
    obs = make_observer(cfg)
    values = load_params()
    values["adaptation.enabled"] = True
    fdi = IsolatingObserver(
        SupervisedObserver(obs, FaultDetector(DetectorConfig.from_config())),
        SensorIsolator(IsolationConfig.from_params(values)),
        make_adapter(AdaptationConfig.from_params(values), obs),
    )
    out = np.zeros((N, 3, 4))
    for k in range(N):
        _o, iso = fdi.process(run.measured[k], run.valid[k], float(run.u_prev[k]))
        assert iso is not None
        out[k] = iso.isolated, iso.residual, iso.statistic
    return out, fdi


def test_estimate_is_published_and_equals_the_core(rig: AdaptRig, run: ClosedLoopRun) -> None:
    _drive(rig, run, N, {})
    assert testing.spin_until(rig.exe, lambda: len(rig.isolation) >= N, 5.0)
    got = np.array([[list(m.position), list(m.velocity), list(m.effort)] for m in rig.isolation])
    core, fdi = _core(run)
    np.testing.assert_array_equal(got, core)
    adapter = fdi.adapter
    assert adapter is not None
    last = (N - 1) * MS
    assert testing.spin_until(rig.exe, lambda: any(_ns(m) == last for m in rig.model), 5.0)
    m = [m for m in rig.model if _ns(m) == last][-1]
    assert list(m.name) == ["bulk_modulus", "friction", "load"]
    assert list(m.position) == [float(v) for v in adapter.factors]
    assert list(m.velocity) == [float(v) for v in adapter.std]
    eff = adapter.effective_values()
    assert list(m.effort) == [eff[GROUPS[n][0]] for n in adapter.names]
    assert adapter.factors[0] < 1.0  # the plant's bulk modulus is lower than the model's: the factor moved down
    # /diagnostics: the model-parameter status (fourth entry) with the same factors.
    seen = len(rig.diagnostics)
    assert testing.spin_until(rig.exe, lambda: len(rig.diagnostics) >= seen + 2, 5.0)
    st = rig.diagnostics[-1].status[3]
    values = {kv.key: kv.value for kv in st.values}
    assert st.level == DiagnosticStatus.OK and "bulk_modulus" in st.message
    assert values["enabled"] == "true"
    assert float(values["bulk_modulus.factor"]) == pytest.approx(adapter.factors[0], rel=1e-3)
    assert float(values["effective.bulk_modulus_max"]) == pytest.approx(eff["bulk_modulus_max"], rel=1e-4)
