"""A controller whose feedback is all dropped for one systematic reason says so on /diagnostics and in its log,
naming the cause and the fix, and clears once its feedback is accepted (eha_common.drop_watch; issue 26).

Real nodes on a private Context (random domain): the ControllerNode under test, a test publisher of feedback,
a real /diagnostics subscriber (the rig's). No timed assertion: each wait has a generous deadline; the
measured report latency is printed (the design bound is drop_watch.WINDOW_S + TICK_S = 0.75 s).
"""

from __future__ import annotations

import time
from collections.abc import Callable
from typing import Any

import pytest
import rclpy
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from rclpy.parameter import Parameter
from sensor_msgs.msg import JointState

from eha_belbic.controller_node import ControllerNode
from eha_common import testing, topics
from eha_common.input_guard import TaggedPublisher

pytestmark = pytest.mark.ros
MS = 1_000_000
GUARD = "input guard: controller"


def feedback(stamp_ns: int, y: float) -> JointState:
    msg = JointState()
    msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(stamp_ns, 1_000_000_000)
    msg.name = [topics.PISTON]
    msg.position = [y]
    return msg


class Watch:
    """The ControllerNode, its feedback publishers and a /diagnostics subscriber on one executor."""

    def __init__(self, ctx: Any, overrides: list[Parameter] | None = None) -> None:
        self.node = ControllerNode(context=ctx, parameter_overrides=overrides or [])
        self.peer = rclpy.create_node("drop_test_peer", context=ctx)
        self.exe = testing.make_executor(ctx)
        self.exe.add_node(self.node)
        self.exe.add_node(self.peer)
        self.guard_status: list[DiagnosticStatus] = []
        self.commands: list[JointState] = []

        def on_diag(arr: DiagnosticArray) -> None:
            self.guard_status.extend(s for s in arr.status if s.name == GUARD)

        self.peer.create_subscription(DiagnosticArray, topics.DIAGNOSTICS, on_diag, topics.RELIABLE_QOS)
        self.peer.create_subscription(JointState, topics.COMMAND, self.commands.append, topics.RELIABLE_QOS)

    def pump(self, publish: Callable[[int], None], until: Callable[[], bool], timeout_s: float = 10.0) -> bool:
        """Publish one sample (`publish(i)`) and spin ~1 ms, in turn, until `until()` or the deadline."""
        deadline = time.monotonic() + timeout_s
        i = 0
        while time.monotonic() < deadline:
            if until():
                return True
            publish(i)
            i += 1
            self.exe.spin_once(timeout_sec=0.001)
        return until()

    def latest(self) -> dict[str, str]:
        return {kv.key: kv.value for kv in self.guard_status[-1].values} if self.guard_status else {}

    def reports(self, text: str, start: int) -> bool:
        return any(s.level == DiagnosticStatus.WARN and text in s.message for s in self.guard_status[start:])

    def close(self) -> None:
        self.exe.shutdown()
        self.node.destroy_node()
        self.peer.destroy_node()


def wall_stamp_off_grid() -> int:
    """A realtime (wall-clock) stamp, never a multiple of 1 ms (as a realtime graph's stamps almost never are)."""
    ns = time.time_ns()
    return ns + 1 if ns % MS == 0 else ns


def test_lockstep_controller_fed_realtime_stamps_reports_off_grid_and_clock_mode_then_clears(
    ctx: Any, capfd: pytest.CaptureFixture[str]
) -> None:
    w = Watch(ctx)
    try:
        w.node.input_guard.trust("drop_test_peer")  # the test peer is the expected feedback source
        pub = w.peer.create_publisher(JointState, topics.FEEDBACK, topics.RELIABLE_QOS)
        sent = [0]

        def realtime(i: int) -> None:
            pub.publish(feedback(wall_stamp_off_grid(), 0.25))
            sent[0] += 1

        t0 = time.monotonic()
        start = len(w.guard_status)
        assert w.pump(realtime, lambda: w.reports("dropped as off_grid", start)), [s.message for s in w.guard_status]
        print(f"off_grid reported {time.monotonic() - t0:.3f} s after the first sample was sent")
        status = next(s for s in w.guard_status[start:] if "dropped as off_grid" in s.message)
        assert status.message.startswith(f"all input dropped on {topics.FEEDBACK}: ")
        assert "not on the lockstep grid" in status.message and "clock_mode:=realtime" in status.message
        kv = {v.key: v.value for v in status.values}
        assert kv["systematic_drops"] == f"{topics.FEEDBACK}:off_grid"
        # every sample received was dropped: none reached the core, no command went out
        dropped = w.node.input_guard.gate.drops[topics.FEEDBACK]
        assert 0 < sum(v for v in dropped.values()) <= sent[0]
        assert w.node.input_guard.counters.delivered[topics.FEEDBACK] == 0 and w.commands == []
        err = capfd.readouterr().err
        lines = [ln for ln in err.splitlines() if "all input dropped on" in ln]
        assert len(lines) == 1 and "clock_mode:=realtime" in lines[0], err[-2000:]  # one line, not one per sample

        # Feedback on the lockstep grid: accepted, answered, and the report clears.
        start = len(w.guard_status)

        def lockstep(i: int) -> None:
            pub.publish(feedback(i * MS, 0.25))

        def cleared() -> bool:
            return any(
                s.values and {v.key: v.value for v in s.values}["systematic_drops"] == ""
                for s in w.guard_status[start:]
            )

        assert w.pump(lockstep, lambda: len(w.commands) > 0 and cleared())
        assert all("all input dropped" not in s.message for s in w.guard_status[-1:])
        assert "samples accepted again" in capfd.readouterr().err
    finally:
        w.close()


def test_controller_fed_by_a_foreign_writer_names_it_and_the_source_parameter_then_clears(ctx: Any) -> None:
    w = Watch(ctx)
    rogue = rclpy.create_node("rogue", context=ctx)
    real = rclpy.create_node("ftc_switch", context=ctx)  # the configured source (config/controller.yaml)
    w.exe.add_node(rogue)
    w.exe.add_node(real)
    try:
        rogue_pub = TaggedPublisher(rogue, JointState, topics.FEEDBACK, topics.RELIABLE_QOS)

        def from_rogue(i: int) -> None:
            rogue_pub.publish(feedback(i * MS, 0.25))  # on the grid: only the source is wrong

        start = len(w.guard_status)
        text = "publisher /rogue is not the configured source /ftc_switch"
        assert w.pump(from_rogue, lambda: w.reports(text, start)), [s.message for s in w.guard_status[-3:]]
        status = next(s for s in w.guard_status[start:] if text in s.message)
        assert "dropped as foreign" in status.message
        assert "set sources.ftc_switch:=rogue on this node (controller)" in status.message
        assert {v.key: v.value for v in status.values}["systematic_drops"] == f"{topics.FEEDBACK}:foreign"
        assert w.commands == [] and w.node.input_guard.counters.foreign[topics.FEEDBACK] > 0

        real_pub = TaggedPublisher(real, JointState, topics.FEEDBACK, topics.RELIABLE_QOS)
        start = len(w.guard_status)

        def from_real(i: int) -> None:
            real_pub.publish(feedback(i * MS, 0.25))

        def cleared() -> bool:
            return any({v.key: v.value for v in s.values}["systematic_drops"] == "" for s in w.guard_status[start:])

        assert w.pump(from_real, lambda: len(w.commands) > 0 and cleared())
        assert w.node.input_guard.counters.delivered[topics.FEEDBACK] > 0
    finally:
        real.destroy_node()
        rogue.destroy_node()
        w.close()
