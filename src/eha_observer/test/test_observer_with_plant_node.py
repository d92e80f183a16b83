"""The observer node behind the real plant_sim node in lockstep (one private Context): the estimate stream
equals the cores replayed in-process with the same commands, and a position fault raises the flag."""

from __future__ import annotations

import numpy as np
import pytest
import rclpy
from rclpy.parameter import Parameter
from sensor_msgs.msg import JointState

from eha_common import testing, topics
from eha_observer.config import ObserverConfig
from eha_observer.ekbuio import make_observer
from eha_observer.observer_node import ObserverNode
from eha_plant_sim.faults import StepFault, specs_to_params
from eha_plant_sim.plant_node import PlantSimNode
from eha_plant_sim.simulator import PlantSimulator, SimulatorConfig

pytestmark = pytest.mark.ros
MS = 1_000_000
NS = 1_000_000_000
N = 400
FAULT = StepFault(name="bias", start=0.25, value=0.05)


CTL = "fake_controller"  # the test's controller node, named as the nodes' expected command source


def _ns(msg: JointState) -> int:
    return int(msg.header.stamp.sec) * NS + int(msg.header.stamp.nanosec)


def test_lockstep_ring_with_the_plant_node() -> None:
    fault_params = specs_to_params([FAULT])
    plant_overrides = [Parameter(k, value=v) for k, v in fault_params.items()]
    with testing.private_context() as ctx:
        # The plant and the observer pin their command source (eha_common.input_guard): the fake controller.
        plant = PlantSimNode(
            context=ctx, parameter_overrides=[*plant_overrides, Parameter("sources.controller", value=CTL)]
        )
        obs = ObserverNode(
            context=ctx,
            parameter_overrides=[
                Parameter("calibration_time", value=0.1),
                Parameter("sample_timeout", value=1.0),
                # the reference is the EKBUIO without the online estimate (with it: test_observer_node_adaptation.py)
                Parameter("adaptation.enabled", value=False),
                Parameter("sources.controller", value=CTL),
            ],
        )
        ctl = rclpy.create_node(CTL, context=ctx)
        exe = testing.make_executor(ctx)
        for n in (plant, obs, ctl):
            exe.add_node(n)
        pub = ctl.create_publisher(JointState, topics.COMMAND, topics.RELIABLE_QOS)
        sent: dict[int, float] = {}
        estimates: dict[int, tuple[float, float]] = {}
        faults: dict[int, tuple[float, float]] = {}

        def on_estimate(msg: JointState) -> None:
            k = _ns(msg) // MS
            estimates[k] = (msg.position[0], msg.velocity[0])
            if k in sent or k >= N:
                return
            # A controller on the estimate (what the FTC switch forwards once the sensor is faulty).
            u = float(np.clip(0.6 + 20.0 * (0.28 - msg.position[0]), -10.0, 10.0))
            sent[k] = u
            cmd = JointState()
            cmd.header.stamp = msg.header.stamp
            cmd.name = [topics.PUMP_MOTOR]
            cmd.effort = [u]
            pub.publish(cmd)

        def on_fault(msg: JointState) -> None:
            faults[_ns(msg) // MS] = (msg.position[0], msg.position[1])

        ctl.create_subscription(JointState, topics.ESTIMATE, on_estimate, topics.RELIABLE_QOS)
        ctl.create_subscription(JointState, topics.FAULT_ESTIMATE, on_fault, topics.RELIABLE_QOS)
        try:
            assert testing.spin_until(exe, lambda: len(faults) >= N, 120.0), f"{len(faults)} samples only"
        finally:
            exe.shutdown()
            for n in (plant, obs, ctl):
                n.destroy_node()

    # Replay: the plant core with the same commands, the observer core on its samples.
    sim = PlantSimulator(SimulatorConfig.from_config(fault_params))
    Y = np.empty((N, 4))
    valid = np.empty((N, 4), dtype=bool)
    for k in range(N):
        s = sim.measure(k)
        Y[k] = s.values()
        valid[k] = s.valid
        sim.step(sent[k])
    u_prev = np.array([0.0] + [sent[k] for k in range(N - 1)])
    core = make_observer(ObserverConfig.from_config({"calibration_time": 0.1})).run(Y, u_prev, valid)
    got = np.array([estimates[k] for k in range(N)])
    np.testing.assert_array_equal(got[:, 0], core.state[:, 1])
    np.testing.assert_array_equal(got[:, 1], core.state[:, 0])
    d = np.array([faults[k][0] for k in range(N)])
    flag = np.array([faults[k][1] for k in range(N)])
    np.testing.assert_array_equal(d, core.sensor_fault)
    onset = round(FAULT.start / 1e-3)
    assert not flag[:onset].any() and flag[onset : onset + 50].any()
