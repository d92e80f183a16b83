"""controller node in-process on a private Context (random domain): feedback in, command out."""

from __future__ import annotations

import math
import time
from typing import Any

import pytest
import rclpy
from diagnostic_msgs.msg import DiagnosticStatus
from rclpy.parameter import Parameter
from sensor_msgs.msg import JointState

from eha_belbic import config
from eha_belbic.controller import PositionController
from eha_belbic.controller_node import ControllerNode
from eha_belbic.references import reference_from_params
from eha_common import testing, topics
from eha_common.errors import ParameterError
from eha_common.input_guard import untagged

pytestmark = pytest.mark.ros
MS = 1_000_000


def joint(stamp_ns: int, names: list[str], position: list[float]) -> JointState:
    msg = JointState()
    msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(stamp_ns, 1_000_000_000)
    msg.header.frame_id = "cylinder"
    msg.name = names
    msg.position = position
    return msg


def stamp_of(msg: JointState) -> int:
    return msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec


class Rig(testing.NodeRig[ControllerNode]):
    """A fake FTC switch (feedback publisher) and plant-side subscribers around one ControllerNode."""

    def __init__(self, ctx: Any, overrides: list[Parameter] | None = None) -> None:
        super().__init__(ctx, ControllerNode(context=ctx, parameter_overrides=overrides or []), "fake_switch_plant")
        self.feedback = self.peer.create_publisher(JointState, topics.FEEDBACK, topics.RELIABLE_QOS)
        self.reference = self.peer.create_publisher(JointState, topics.REFERENCE, topics.RELIABLE_QOS)
        self.commands: list[JointState] = []
        self.signals: list[JointState] = []
        self.peer.create_subscription(JointState, topics.COMMAND, self.commands.append, topics.RELIABLE_QOS)
        self.peer.create_subscription(JointState, topics.CONTROLLER_SIGNALS, self.signals.append, topics.RELIABLE_QOS)
        self.wait_connected((self.feedback, self.reference), topics.COMMAND)

    def send(self, k: int, y: float, names: list[str] | None = None) -> None:
        self.feedback.publish(joint(k * MS, [topics.PISTON] if names is None else names, [y]))

    def wait_commands(self, n: int, timeout: float = 5.0) -> bool:
        return self.spin_until(lambda: len(self.commands) >= n, timeout)


def test_feedback_to_command_same_stamp_and_same_numbers_as_the_core(ctx: Any) -> None:
    rig = Rig(ctx)
    try:
        values = config.load()
        twin = PositionController.from_params(values)  # the same core, driven directly
        ref = reference_from_params(values)
        ys = [0.25, 0.2512, 0.2496, 0.2531, 0.2504]
        for k, y in enumerate(ys):
            rig.send(k, y)
            assert rig.wait_commands(k + 1)
        assert testing.spin_until(rig.exe, lambda: len(rig.signals) >= len(ys), 5.0)
        for k, (cmd, y) in enumerate(zip(rig.commands, ys, strict=True)):
            assert stamp_of(cmd) == k * MS
            assert list(cmd.name) == [topics.PUMP_MOTOR]
            assert untagged(cmd.header.frame_id) == "cylinder"  # the controller tags its writer (source pinning)
            expected = twin.step(ref.value(k * 1e-3), y).command
            assert cmd.effort[0] == pytest.approx(expected, abs=1e-12)
        sig = rig.signals[-1]
        assert list(sig.name) == list(twin.signal_names)
        assert stamp_of(sig) == 4 * MS
        assert sig.position[sig.name.index("reference")] == pytest.approx(ref.value(4e-3))
        assert sig.position[sig.name.index("command")] == pytest.approx(rig.commands[-1].effort[0])
    finally:
        rig.close()


def test_duplicate_stamp_republishes_without_stepping(ctx: Any) -> None:
    rig = Rig(ctx)
    try:
        rig.send(0, 0.25)
        rig.send(1, 0.24)
        assert rig.wait_commands(2)
        steps = rig.node.controller.counters.steps
        rig.send(1, 0.30)  # same stamp, different value: the answer for stamp 1 is the cached one
        assert rig.wait_commands(3)
        assert stamp_of(rig.commands[2]) == 1 * MS
        assert rig.commands[2].effort[0] == rig.commands[1].effort[0]
        assert rig.node.controller.counters.steps == steps
        assert rig.node.republished == 1
        rig.send(0, 0.25)  # older stamp: dropped and counted by the stamp discipline, nothing published
        rig.send(2, 0.25)
        assert rig.wait_commands(4)
        assert stamp_of(rig.commands[3]) == 2 * MS
        assert rig.node.input_guard.gate.dropped() == 1
    finally:
        rig.close()


def test_nonfinite_feedback_is_held_counted_and_reported(ctx: Any) -> None:
    rig = Rig(ctx, [Parameter("diagnostics_period", value=0.05)])
    try:
        rig.send(0, 0.25)
        rig.send(1, 0.23)
        assert rig.wait_commands(2)
        core = rig.node.controller.core
        weights = core.weights()  # type: ignore[union-attr]
        rig.send(2, math.nan)
        rig.send(3, 0.0, names=["not_the_piston"])  # no 'piston' entry: treated as missing
        assert rig.wait_commands(4)
        held = rig.commands[1].effort[0]
        assert [stamp_of(c) for c in rig.commands[2:]] == [2 * MS, 3 * MS]
        assert [c.effort[0] for c in rig.commands[2:]] == [held, held]
        assert core.weights() == weights  # type: ignore[union-attr]
        counters = rig.node.controller.counters
        assert counters.nonfinite_feedback == 2 and counters.held == 2
        rig.diagnostics.clear()

        def reported() -> bool:
            for arr in rig.diagnostics:
                st = arr.status[0]
                kv = {v.key: v.value for v in st.values}
                if kv.get("nonfinite_feedback") == "2" and st.level == DiagnosticStatus.WARN:
                    return True
            return False

        assert testing.spin_until(rig.exe, reported, 5.0)
        assert isinstance(rig.diagnostics[-1].status[0].level, bytes)
        rig.send(4, 0.25)  # the loop goes on
        assert rig.wait_commands(5)
        assert math.isfinite(rig.commands[4].effort[0])
    finally:
        rig.close()


def test_bad_parameter_set_rejected_with_reason_node_alive(ctx: Any) -> None:
    rig = Rig(ctx)
    try:
        res = rig.node.set_parameters([Parameter("belbic.alpha", value=-1.0)])
        assert not res[0].successful and "belbic.alpha" in res[0].reason
        res = rig.node.set_parameters([Parameter("belbic.length_unit", value=1e-5)])
        assert not res[0].successful and "learning step too large" in res[0].reason
        res = rig.node.set_parameters([Parameter("reference.sine.frequency", value=0.7)])
        assert not res[0].successful and "max_extension_speed" in res[0].reason
        res = rig.node.set_parameters([Parameter("controller_type", value="pid")])
        assert not res[0].successful  # read-only
        assert rig.node.controller.config.beta == 2e-6  # type: ignore[union-attr]
        res = rig.node.set_parameters([Parameter("belbic.beta", value=1e-6)])
        assert res[0].successful
        assert rig.node.controller.config.beta == 1e-6  # type: ignore[union-attr]
        rig.send(0, 0.25)
        assert rig.wait_commands(1)  # alive and answering
    finally:
        rig.close()


def test_bad_startup_parameter_raises(ctx: Any) -> None:
    with pytest.raises(ParameterError, match=r"belbic\.beta"):
        ControllerNode(context=ctx, parameter_overrides=[Parameter("belbic.beta", value=5.0)])
    with pytest.raises(ParameterError, match=r"belbic\.alhpa"):
        ControllerNode(context=ctx, parameter_overrides=[Parameter("belbic.alhpa", value=1e-7)])


def test_external_reference_topic_and_pid(ctx: Any) -> None:
    rig = Rig(
        ctx,
        [Parameter("reference.source", value="topic"), Parameter("controller_type", value="pid")],
    )
    try:
        rig.send(0, 0.25)  # no reference yet: hold where the piston is -> zero error
        assert rig.wait_commands(1)
        assert rig.commands[0].effort[0] == pytest.approx(0.0, abs=1e-12)
        rig.reference.publish(joint(0, [topics.PISTON], [0.26]))
        assert testing.spin_until(rig.exe, lambda: rig.node._external_ref == 0.26, 5.0)
        rig.send(1, 0.25)
        assert rig.wait_commands(2)
        assert testing.spin_until(rig.exe, lambda: len(rig.signals) >= 2, 5.0)
        sig = rig.signals[-1]
        assert sig.position[sig.name.index("reference")] == 0.26
        # PID by hand: y_f = 0.25 (the low-pass holds 0.25), e = 0.01 m, int e = 0.01 * 1e-3 m s; the error
        # low-pass (tau_d = 0.02 s) moves from 0 to 0.01 (1 - exp(-0.05)), derivative = that / 1e-3 s.
        d = 0.01 * -math.expm1(-1e-3 / 0.02) / 1e-3
        assert rig.commands[1].effort[0] == pytest.approx(100.0 * 0.01 + 4.0 * 1e-5 + 0.2 * d, abs=1e-12)
    finally:
        rig.close()


def test_ros_lockstep_loop_equals_the_in_process_loop(ctx: Any) -> None:
    """plant_sim node + controller node (feedback = raw sensor topic, best effort) in lockstep give the very
    same trajectory as eha_belbic.closed_loop on the same cores, seed and parameters (architecture.md)."""
    import numpy as np

    from eha_belbic.closed_loop import plant_config, simulate
    from eha_plant_sim.plant_node import PlantSimNode

    n = 1000
    plant = PlantSimNode(context=ctx)
    node = ControllerNode(
        context=ctx,
        parameter_overrides=[
            Parameter("feedback.topic", value=topics.POSITION),
            Parameter("feedback.qos", value="best_effort"),
        ],
    )
    peer = rclpy.create_node("truth_probe", context=ctx)
    truth: dict[int, float] = {}
    commands: dict[int, float] = {}
    peer.create_subscription(
        JointState, topics.TRUTH, lambda m: truth.__setitem__(stamp_of(m), m.position[1]), topics.RELIABLE_QOS
    )
    peer.create_subscription(
        JointState, topics.COMMAND, lambda m: commands.__setitem__(stamp_of(m), m.effort[0]), topics.RELIABLE_QOS
    )
    exe = testing.make_executor(ctx)
    for nd in (plant, node, peer):
        exe.add_node(nd)
    try:
        assert testing.spin_until(exe, lambda: len(truth) >= n and len(commands) >= n, 60.0)
    finally:
        exe.shutdown()
        for nd in (plant, node, peer):
            nd.destroy_node()
    values = config.load()
    ref = reference_from_params(values)
    run = simulate(PositionController.from_params(values), ref, n * 1e-3, plant_config(initial_position=ref.value(0.0)))
    x_ros = np.array([truth[k * MS] for k in range(n)])
    u_ros = np.array([commands[k * MS] for k in range(n)])
    assert np.array_equal(x_ros, run.position)
    assert np.array_equal(u_ros, run.command)
    assert np.ptp(run.command) > 0.1  # the loop did something


def test_realtime_reference_starts_at_the_first_feedback_sample_by_default(ctx: Any) -> None:
    # Realtime feedback carries wall-clock stamps (~1.8e9 s): with the default reference.time_origin (auto) the
    # reference time is 0 at the first feedback sample, r(0) = offset + amplitude sin(phase), not r(1.8e9 s).
    phase = 0.5
    rig = Rig(ctx, [Parameter("clock_mode", value="realtime"), Parameter("reference.sine.phase", value=phase)])
    try:
        assert config.load()["reference.time_origin"] == "auto"
        k0 = time.time_ns() // MS  # now, on the 1 ms grid
        rig.send(k0, 0.25)
        rig.send(k0 + 250, 0.25)  # 250 ms later: r(0.25 s)
        assert testing.spin_until(rig.exe, lambda: len(rig.signals) >= 2, 5.0)
        refs = [s.position[s.name.index("reference")] for s in rig.signals]
        # config/controller.yaml sine: offset 0.25 m, amplitude 0.08 m, 0.1 Hz
        assert refs[0] == pytest.approx(0.25 + 0.08 * math.sin(phase), abs=1e-12)
        assert refs[1] == pytest.approx(0.25 + 0.08 * math.sin(2 * math.pi * 0.1 * 0.25 + phase), abs=1e-12)
    finally:
        rig.close()


def test_lockstep_reference_time_is_the_stamp_by_default(ctx: Any) -> None:
    # Lockstep stamps are sim time (0 at the plant's first sample): a controller that joins at 5 s stays on
    # the run's time line, r(5 s), as the in-process runner computes it.
    rig = Rig(ctx)
    try:
        rig.send(5000, 0.25)
        assert testing.spin_until(rig.exe, lambda: len(rig.signals) >= 1, 5.0)
        ref = rig.signals[0].position[rig.signals[0].name.index("reference")]
        assert ref == pytest.approx(0.25 + 0.08 * math.sin(2 * math.pi * 0.1 * 5.0), abs=1e-12)
    finally:
        rig.close()


def test_reference_time_origin_and_runtime_reference_change(ctx: Any) -> None:
    rig = Rig(ctx, [Parameter("reference.time_origin", value="first_sample")])
    try:
        ref = reference_from_params(config.load())
        rig.send(5000, 0.25)  # first stamp 5 s: with first_sample the reference starts at r(0)
        rig.send(5250, 0.25)  # 250 ms later: r(0.25 s)
        assert testing.spin_until(rig.exe, lambda: len(rig.signals) >= 2, 5.0)
        refs = [s.position[s.name.index("reference")] for s in rig.signals]
        assert refs == [pytest.approx(ref.value(0.0)), pytest.approx(ref.value(0.25))]
        res = rig.node.set_parameters(
            [Parameter("reference.type", value="hold"), Parameter("reference.hold.position", value=0.3)]
        )
        assert all(r.successful for r in res)
        rig.send(5251, 0.25)
        assert testing.spin_until(rig.exe, lambda: len(rig.signals) >= 3, 5.0)
        assert rig.signals[-1].position[rig.signals[-1].name.index("reference")] == 0.3
    finally:
        rig.close()
