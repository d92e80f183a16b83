"""Where a lockstep observer node starts (observer_node `mid_run`): a stream that starts at sim time 0 (with the
plant) from the known rest position `initial.position`; one that starts later (a node started beside a running
lockstep graph, or `eha play` of a recording that starts in mid-motion) from the first position reading, as
`eha tune` replays such a recording (eha_bringup.tuning.sweep.segment_start)."""

from __future__ import annotations

import numpy as np
import pytest
from rclpy.context import Context
from rclpy.parameter import Parameter
from sensor_msgs.msg import FluidPressure, JointState

from eha_common import testing, topics
from eha_observer.config import ObserverConfig
from eha_observer.ekbuio import make_observer
from eha_observer.observer_node import ObserverNode
from eha_observer.testbench import ClosedLoopRun, simulate

pytestmark = pytest.mark.ros
MS = 1_000_000
NS = 1_000_000_000
START = 1500  # samples: the mid-run stream starts 1.5 s into the run
N = 30


@pytest.fixture(scope="module")
def run() -> ClosedLoopRun:
    return simulate("saw", (START + N) * 1e-3, seed=5)


def _stamp(msg, ns: int) -> None:  # type: ignore[no-untyped-def]
    msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(ns, NS)


class Rig(testing.NodeRig[ObserverNode]):
    def __init__(self, ctx: Context) -> None:
        super().__init__(
            ctx,
            ObserverNode(
                context=ctx,
                # the reference is the EKBUIO without the online estimate (with it: test_observer_node_adaptation.py)
                parameter_overrides=[
                    Parameter("calibration_time", value=0.1),
                    Parameter("adaptation.enabled", value=False),
                ],
            ),
            "fake_plant",
        )
        self.position = self.peer.create_publisher(JointState, topics.POSITION, topics.SENSOR_QOS)
        self.pressures = [self.peer.create_publisher(FluidPressure, t, topics.SENSOR_QOS) for t in topics.PRESSURES]
        self.command = self.peer.create_publisher(JointState, topics.COMMAND, topics.RELIABLE_QOS)
        self.estimates: list[JointState] = []
        self.peer.create_subscription(JointState, topics.ESTIMATE, self.estimates.append, topics.RELIABLE_QOS)
        self.wait_connected([self.position, *self.pressures, self.command], topics.ESTIMATE)

    def drive(self, run: ClosedLoopRun, first: int, n: int) -> None:
        """Lockstep: sample k (stamped k ms) and the command of k - 1, then wait for the estimate of k."""
        for k in range(first, first + n):
            if k > first:
                m = JointState()
                _stamp(m, (k - 1) * MS)
                m.name = [topics.PUMP_MOTOR]
                m.effort = [float(run.voltage[k - 1])]
                self.command.publish(m)
            y = run.measured[k]
            m = JointState()
            _stamp(m, k * MS)
            m.name = [topics.PISTON]
            m.position = [float(y[0])]
            self.position.publish(m)
            for i, pub in enumerate(self.pressures, start=1):
                p = FluidPressure()
                _stamp(p, k * MS)
                p.fluid_pressure = float(y[i])
                p.variance = 4e10
                pub.publish(p)
            count = k - first + 1
            assert self.spin_until(lambda c=count: len(self.estimates) >= c, 30.0), f"no estimate for sample {k}"


def _positions(rig: Rig) -> np.ndarray:
    return np.array([[m.velocity[0], m.position[0]] for m in rig.estimates])


def test_a_stream_starting_in_mid_run_starts_from_the_reading(ctx: Context, run: ClosedLoopRun) -> None:
    assert abs(run.truth[START, 1] - 0.25) > 0.03  # the piston is far from its rest position by then
    rig = Rig(ctx)
    try:
        rig.drive(run, START, N)
    finally:
        rig.close()
    est = _positions(rig)
    assert est[0, 1] == run.measured[START, 0]  # x_p = the first reading (no update on it), not 0.25 m
    # Reference: the core started from the reading, fed the same samples.
    cfg = ObserverConfig.from_config({"calibration_time": 0.1})
    obs = make_observer(cfg)
    obs.reset(from_sensor=True)
    ref = obs.run(run.measured[START : START + N], run.u_prev[START : START + N])
    np.testing.assert_array_equal(est, ref.state[:, :2])


def test_a_stream_starting_at_sim_time_zero_starts_at_the_rest_position(ctx: Context, run: ClosedLoopRun) -> None:
    rig = Rig(ctx)
    try:
        rig.drive(run, 0, N)
    finally:
        rig.close()
    est = _positions(rig)
    ref = make_observer(ObserverConfig.from_config({"calibration_time": 0.1})).run(run.measured[:N], run.u_prev[:N])
    np.testing.assert_array_equal(est, ref.state[:, :2])  # the prior start (initial.position 0.25 m)
    assert abs(est[0, 1] - 0.25) < 0.002 and est[0, 1] != run.measured[0, 0]
