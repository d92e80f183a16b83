"""Fuzz test (hypothesis): random messages of every subscribed type, fed in-process to every node's callbacks
as if they came from the pinned source (`InputGuard.deliver`: stamp discipline and boundary apply, no graph).

No exception may reach the nodes' boundary (`callback_errors` stays 0: the nodes' own conversions handle
every message) and no state turns non-finite: the observer's state and covariance, the plant's state and held
voltage, the controller's command and BELBIC weights, the switch's forwarded feedback.
"""

from __future__ import annotations

import math
from collections.abc import Iterator
from typing import Any

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from rclpy.parameter import Parameter
from sensor_msgs.msg import FluidPressure, JointState

from eha_belbic.belbic import Belbic
from eha_belbic.controller_node import ControllerNode
from eha_common import topics
from eha_common.testing import private_context
from eha_ftc_switch.switch_node import FtcSwitchNode
from eha_observer.observer_node import ObserverNode
from eha_plant_sim.plant_node import PlantSimNode

MS = 1_000_000
# Hostile values, and plausible ones (positions in m, pressures in Pa, volts) so that the nodes' cores also
# initialise and step on fuzzed input, not only reject it.
floats = st.one_of(
    st.floats(allow_nan=True, allow_infinity=True),
    st.sampled_from([0.0, 0.25, -0.25, 1e308, -1e308, 5e-324, 4e6, 1e9]),
    st.floats(-0.1, 0.6),
    st.floats(-0.1, 0.6),
)
pressure_values = st.one_of(floats, st.floats(0.0, 4e6), st.floats(0.0, 4e6))
names = st.one_of(
    st.sampled_from([["piston"], ["pump_motor"], ["sensor_fault", "fault_flag", "nis"]]),
    st.sampled_from(
        [[], ["piston"], ["pump_motor"], ["sensor_fault", "fault_flag", "nis"], ["p1", "p_head", "p_rod"], ["x"]]
    ),
    st.lists(st.text(max_size=12), max_size=4),
)
# Stamps: mostly near the ring's current sample (so that messages pass the stamp discipline and reach the
# node's code), some anywhere in the representable range.
near = st.integers(min_value=-3, max_value=3)
anywhere = st.tuples(st.integers(0, 2**31 - 1), st.integers(0, 2**32 - 1))


@st.composite
def joint_states(draw: Any) -> tuple[int | tuple[int, int], JointState]:
    m = JointState()
    m.name = draw(names)
    m.position = draw(st.lists(floats, max_size=5))
    m.velocity = draw(st.lists(floats, max_size=5))
    m.effort = draw(st.lists(floats, max_size=5))
    m.header.frame_id = draw(st.sampled_from(["", "cylinder", "#" + "0" * 32, "x#"]))
    return draw(st.one_of(near, anywhere)), m


@st.composite
def pressures(draw: Any) -> tuple[int | tuple[int, int], FluidPressure]:
    p = FluidPressure()
    p.fluid_pressure = draw(pressure_values)
    p.variance = draw(floats)
    return draw(st.one_of(near, anywhere)), p


class Graph:
    """The four nodes in one context (not spun: the test calls their callbacks)."""

    def __init__(self, ctx: Any) -> None:
        lock = [Parameter("stop_time", value=0.0)]
        self.plant = PlantSimNode(context=ctx, parameter_overrides=lock)
        self.observer = ObserverNode(context=ctx)
        self.switch = FtcSwitchNode(context=ctx)
        self.controller = ControllerNode(context=ctx)
        self.nodes = (self.plant, self.observer, self.switch, self.controller)
        self.k = 0  # the ring's current sample (advanced by the test)

    def stamp(self, s: int | tuple[int, int]) -> tuple[int, int]:
        if isinstance(s, tuple):
            return s
        return divmod(max(self.k + s, 0) * MS, 1_000_000_000)

    def clean_sample(self) -> None:
        """Sample k as the plant and the controller would send it to the observer, then k + 1."""
        sec, nsec = divmod(self.k * MS, 1_000_000_000)
        guard = self.observer.input_guard
        pos = JointState(name=["piston"], position=[0.25])
        pos.header.stamp.sec, pos.header.stamp.nanosec = sec, nsec
        guard.deliver(topics.POSITION, pos)
        for t in topics.PRESSURES:
            p = FluidPressure(fluid_pressure=1.0e6)
            p.header.stamp.sec, p.header.stamp.nanosec = sec, nsec
            guard.deliver(t, p)
        cmd = JointState(name=["pump_motor"], effort=[0.5])
        cmd.header.stamp.sec, cmd.header.stamp.nanosec = sec, nsec
        guard.deliver(topics.COMMAND, cmd)
        self.k += 1

    def errors(self) -> int:
        return sum(n.input_guard.counters.callback_errors for n in self.nodes)

    def assert_finite(self) -> None:
        obs = self.observer.observer
        if obs.initialized:
            assert np.isfinite(obs.state).all(), obs.state
            assert np.isfinite(obs.covariance).all()
        assert np.isfinite(self.plant._sim.state).all()
        assert math.isfinite(self.plant._guard.last_valid)
        ctrl = self.controller.controller
        assert math.isfinite(ctrl.last_command)
        if isinstance(ctrl.core, Belbic):
            assert ctrl.core.weights_finite()
        sel = self.switch._last_selection
        assert sel is None or sel.position is None or math.isfinite(sel.position)


@pytest.fixture(scope="module")
def graph() -> Iterator[Graph]:
    with private_context() as ctx:
        g = Graph(ctx)
        try:
            yield g
        finally:
            for n in g.nodes:
                n.destroy_node()


INPUTS = [  # (node, topic, message kind) of every subscription of the four nodes
    ("plant", topics.COMMAND, "joint"),
    ("observer", topics.POSITION, "joint"),
    *(("observer", t, "pressure") for t in topics.PRESSURES),
    *(("observer", t, "pressure") for t in topics.PRESSURES),  # pressures twice: samples complete more often
    ("observer", topics.COMMAND, "joint"),
    ("switch", topics.POSITION, "joint"),
    ("switch", topics.ESTIMATE, "joint"),
    ("switch", topics.FAULT_ESTIMATE, "joint"),
    ("controller", topics.FEEDBACK, "joint"),
    ("observer", "", "clean"),  # a plausible, complete sample k (4 parts and the command of k - 1)
]


@pytest.mark.ros
@settings(
    max_examples=300, deadline=None, derandomize=True, suppress_health_check=[HealthCheck.function_scoped_fixture]
)
@given(
    steps=st.lists(
        st.tuples(st.integers(0, len(INPUTS) - 1), joint_states(), pressures(), st.booleans()),
        min_size=1,
        max_size=30,
    ),
)
def test_random_messages_never_raise_nor_make_state_non_finite(graph: Graph, steps: list) -> None:  # type: ignore[type-arg]
    for which, joint, pressure, advance in steps:
        who, topic, kind = INPUTS[which]
        if kind == "clean":
            graph.clean_sample()
            continue
        s, msg = joint if kind == "joint" else pressure
        msg.header.stamp.sec, msg.header.stamp.nanosec = graph.stamp(s)
        getattr(graph, who).input_guard.deliver(topic, msg)
        graph.k += int(advance)
    assert graph.errors() == 0
    graph.assert_finite()


@pytest.mark.ros
def test_the_fuzzed_messages_reached_every_node(graph: Graph) -> None:
    """After the fuzz run (same module fixture): the messages passed the stamp discipline and ran the nodes'
    code, so the test above exercised more than the guard."""
    assert graph.controller.published > 0  # commands computed from fuzzed feedback
    assert graph.switch.switch.stats.samples > 0  # decisions on fuzzed sensor / observer inputs
    assert graph.observer._processed > 0  # observer steps on fuzzed samples
    assert graph.plant._guard.counters.received + graph.plant._malformed > 0  # fuzzed commands read
    assert graph.errors() == 0
