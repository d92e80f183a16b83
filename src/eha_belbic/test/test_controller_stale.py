"""Stale feedback: the controller commands 0 V instead of the held command, and restarts its filters after.

Core (PositionController, no ROS) and node (lockstep by feedback stamps, realtime by wall clock).
"""

from __future__ import annotations

import math
import time
from typing import Any

import pytest
from diagnostic_msgs.msg import DiagnosticStatus
from rclpy.parameter import Parameter
from sensor_msgs.msg import JointState

from eha_belbic import config
from eha_belbic.belbic import SIGNAL_NAMES as BELBIC_SIGNALS
from eha_belbic.controller import PositionController
from eha_belbic.controller_node import ControllerNode
from eha_belbic.errors import ControllerConfigError
from eha_belbic.pid import SIGNAL_NAMES as PID_SIGNALS
from eha_common import testing, topics

MS = 1_000_000


def _controller(kind: str = "belbic", stale: int = 20) -> PositionController:
    values = config.load({"controller_type": kind})
    return PositionController(config.controller_config(values), stale)


def _ramp(ctrl: PositionController, n: int) -> float:
    u = 0.0
    for k in range(n):
        u = ctrl.step(0.26, 0.25 + 1e-4 * k).command
    return u


def test_held_for_the_timeout_then_zero_volts() -> None:
    ctrl = _controller(stale=20)
    u = _ramp(ctrl, 30)
    assert u != 0.0
    outs = [ctrl.step(0.26, math.nan) for _ in range(25)]
    assert [o.command for o in outs[:20]] == [u] * 20  # up to the timeout: the held command (ZOH)
    assert [o.command for o in outs[20:]] == [0.0] * 5  # beyond it: pump stopped
    assert all(o.held for o in outs) and ctrl.stale
    assert ctrl.counters.stale == 5 and ctrl.counters.held == 25 and ctrl.last_command == 0.0


def test_stale_samples_zero_keeps_the_old_behaviour() -> None:
    ctrl = _controller(stale=0)
    u = _ramp(ctrl, 30)
    assert all(ctrl.step(0.26, math.nan).command == u for _ in range(100)) and not ctrl.stale


@pytest.mark.parametrize("kind", ["belbic", "pid"])
def test_resume_restarts_the_filters_from_the_new_sample(kind: str) -> None:
    ctrl = _controller(kind, stale=20)
    _ramp(ctrl, 200)
    integral_before = ctrl.core.error_integral
    for _ in range(21):
        ctrl.step(0.26, math.nan)
    assert ctrl.stale
    y = 0.2  # far from the last filtered value (~0.27): a low-pass with memory would blend the two
    out = ctrl.step(0.26, y)
    names = BELBIC_SIGNALS if kind == "belbic" else PID_SIGNALS
    sig = dict(zip(names, out.signals, strict=True))
    assert sig["feedback"] == y  # the (low-passed) feedback restarted at this sample (y_0 = x_0)
    assert ctrl.counters.restarts == 1 and not ctrl.stale and not out.held
    if kind == "pid":
        c = ctrl.config
        assert sig["d_term"] == 0.0  # the derivative restarted too (d_0 = 0)
        # the integral is kept: I = I_before + e dt (backward Euler), e = 0.26 - 0.2
        assert ctrl.core.error_integral == pytest.approx(integral_before + 0.06 * 1e-3, rel=1e-12)
        assert sig["i_term"] == pytest.approx(c.ki * ctrl.core.error_integral, rel=1e-12)  # type: ignore[union-attr]


def test_samples_that_never_arrived_count_toward_staleness() -> None:
    ctrl = _controller(stale=20)
    _ramp(ctrl, 30)
    out = ctrl.step(0.26, 0.25, missed=10)  # a 10-sample gap: below the timeout, the law just continues
    assert ctrl.counters.restarts == 0 and not out.held
    ctrl.step(0.26, 0.25, missed=25)  # a gap beyond it: a resumption, filters restarted
    assert ctrl.counters.restarts == 1 and ctrl.counters.missed == 35


def test_mark_stale_and_validation() -> None:
    ctrl = _controller(stale=20)
    _ramp(ctrl, 5)
    out = ctrl.mark_stale()
    assert out.command == 0.0 and ctrl.stale and ctrl.step(0.26, math.nan).command == 0.0
    values = config.load()
    assert PositionController.from_params(values).stale_samples == round(values["feedback_timeout"] / 1e-3) == 20
    with pytest.raises(ControllerConfigError, match="stale_samples"):
        PositionController(config.controller_config(values), -1)


# ---- node ---------------------------------------------------------------------------------------------


def joint(stamp_ns: int, y: float | None) -> JointState:
    msg = JointState()
    msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(stamp_ns, 1_000_000_000)
    msg.name = [topics.PISTON]
    msg.position = [] if y is None else [y]  # no position = the switch's "no feedback for this sample"
    return msg


class Rig(testing.NodeRig[ControllerNode]):
    def __init__(self, ctx: Any, overrides: list[Parameter]) -> None:
        node = ControllerNode(
            context=ctx, parameter_overrides=[Parameter("diagnostics_period", value=0.05), *overrides]
        )
        super().__init__(ctx, node, "fake_switch")
        self.pub = self.peer.create_publisher(JointState, topics.FEEDBACK, topics.RELIABLE_QOS)
        self.commands: list[JointState] = []
        self.peer.create_subscription(JointState, topics.COMMAND, self.commands.append, topics.RELIABLE_QOS)
        self.wait_connected((self.pub,), topics.COMMAND)

    def send(self, k: int, y: float | None, n: int | None = None) -> None:
        self.pub.publish(joint(k * MS, y))
        assert self.spin_until(lambda: len(self.commands) >= (n if n is not None else 0), 5.0)

    def volts(self) -> list[tuple[int, float]]:
        return [
            ((c.header.stamp.sec * 1_000_000_000 + c.header.stamp.nanosec) // MS, c.effort[0]) for c in self.commands
        ]


@pytest.mark.ros
def test_lockstep_no_feedback_messages_go_to_zero_volts_then_resume(ctx: Any) -> None:
    rig = Rig(ctx, [])
    try:
        for k in range(10):
            rig.send(k, 0.25 + 1e-3 * k, k + 1)
        held = rig.commands[-1].effort[0]
        assert held != 0.0
        for k in range(10, 40):  # 30 samples without a position (the switch forwards nothing)
            rig.send(k, None, k + 1)
        got = dict(rig.volts())
        assert [got[k] for k in range(10, 30)] == [held] * 20  # 20 ms = feedback_timeout: held
        assert [got[k] for k in range(30, 40)] == [0.0] * 10  # then 0 V, one answer per stamp (the ring goes on)
        assert rig.diag_says(DiagnosticStatus.ERROR, "feedback stale")
        rig.send(40, 0.26, 41)
        assert rig.node.controller.counters.restarts == 1 and not rig.node.controller.stale
        assert testing.spin_until(rig.exe, lambda: rig.diag and rig.diag[-1].level != DiagnosticStatus.ERROR, 5.0)
        kv = {v.key: v.value for v in rig.diag[-1].values}
        assert kv["stale_samples"] == "10" and kv["restarts_after_stale"] == "1"
    finally:
        rig.close()


@pytest.mark.ros
def test_realtime_silent_stream_gets_zero_volts_from_the_wall_clock(ctx: Any) -> None:
    rig = Rig(ctx, [Parameter("clock_mode", value="realtime"), Parameter("feedback_timeout", value=0.03)])
    try:
        t0 = 1_700_000_000_000 * MS
        for k in range(5):
            rig.pub.publish(joint(t0 + k * MS, 0.25 - 2e-3 * k))
            assert testing.spin_until(rig.exe, lambda k=k: len(rig.commands) >= k + 1, 5.0)
        last = rig.commands[-1]
        assert last.effort[0] != 0.0
        silent_from = time.monotonic()
        assert testing.spin_until(rig.exe, lambda: len(rig.commands) >= 6, 5.0)  # nobody sent feedback
        waited = time.monotonic() - silent_from
        zero = rig.commands[5]
        assert zero.effort[0] == 0.0 and zero.header.stamp == last.header.stamp  # a re-answer of the last sample
        assert waited >= 0.03
        assert rig.diag_says(DiagnosticStatus.ERROR, "feedback stale")
        rig.pub.publish(joint(t0 + 4 * MS, 0.25))  # a late duplicate of that stamp: the cached answer is now 0 V
        assert testing.spin_until(
            rig.exe,
            lambda: any(c.header.stamp == last.header.stamp and c.effort[0] == 0.0 for c in rig.commands[6:]),
            5.0,
        )
        assert all(c.effort[0] == 0.0 for c in rig.commands[5:])
        assert rig.node.stale_commands >= 1
    finally:
        rig.close()
