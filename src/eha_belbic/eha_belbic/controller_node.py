"""controller node: BELBIC (or the PID baseline) closing the position loop, one command per feedback sample.

Subscribes  feedback.topic (default topics.FEEDBACK, the FTC switch output; sensor_msgs/JointState ['piston']
            position [m]); `feedback.qos` reliable | best_effort (best_effort for the raw sensor topic).
            topics.REFERENCE (JointState ['piston'] position [m]) -- used when reference.source = topic.
Publishes   topics.COMMAND (JointState ['pump_motor'], effort[0] = u_k [V], header = the feedback sample's
            stamp and frame, RELIABLE_QOS), topics.CONTROLLER_SIGNALS (JointState, names = the core's
            signal labels, values in `position`, same stamp), /diagnostics (DiagnosticArray, every
            diagnostics_period).

Lockstep (docs/architecture.md): one command per feedback stamp. A stamp already answered re-publishes the
cached command and does not step the controller again; an older stamp (out of order) is ignored and
counted. In realtime mode every new feedback sample is answered the same way. The reference time is the
feedback stamp (sim time in lockstep), or the stamp minus the first one (reference.time_origin; `auto`, the
default, is `stamp` in lockstep and `first_sample` in realtime, where the stamps are wall-clock time).
A non-finite (or missing) feedback position is answered with the held command, never reaches the control
law, and is counted (PositionController); so the plant still gets its command for that stamp.

Stale feedback (docs/safety.md): after more than `feedback_timeout` of feedback stamps without a usable
position (non-finite or missing values, or samples that never arrived) the command is 0 V, not the held one.
Realtime: when no feedback message at all has arrived for `feedback_timeout` of wall time, the node publishes
0 V on its own (stamped like the last feedback sample, so the plant takes it as a repeated answer). Lockstep
has no wall-clock notion of staleness: a stream that stops altogether stops sim time (the plant waits).
"""

from __future__ import annotations

import math
import sys
import time
from collections.abc import Mapping
from typing import Any

from builtin_interfaces.msg import Time
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import JointState

from eha_belbic import config
from eha_belbic.belbic import Belbic
from eha_belbic.controller import PositionController
from eha_belbic.references import AnyReference, build_reference, reference_section
from eha_common import messages, topics
from eha_common.input_guard import InputGuard, untagged
from eha_common.matched import matched_subscriptions
from eha_common.ros_main import spin_node
from eha_common.ros_params import NodeParameters
from eha_common.schema import default_params

_NS = 1_000_000_000
BEST_EFFORT_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=100, reliability=ReliabilityPolicy.BEST_EFFORT)


def stamp_ns(stamp: Time) -> int:
    return int(stamp.sec) * _NS + int(stamp.nanosec)


def joint_value(values: Any, names: Any, name: str) -> float:
    """Value of joint `name` (or the only entry of an unlabelled message); NaN when absent."""
    names = list(names)
    if name in names:
        i = names.index(name)
    elif len(names) == 0 and len(values) == 1:
        i = 0
    else:
        return math.nan
    return float(values[i]) if i < len(values) else math.nan


def reference_starts_at_first_sample(values: Mapping[str, Any]) -> bool:
    """Whether the reference time is the feedback stamp minus the first one (`reference.time_origin`).

    auto: in lockstep the stamps are sim time, which starts at 0 with the plant, so t = stamp (a controller
    restarted in mid-run stays on the run's time line); in realtime they are wall-clock time, so t = 0 at the
    first feedback sample (the run's first sample), not at a random phase of the trajectory.
    """
    origin = str(values["reference.time_origin"])
    if origin == "auto":
        return values["clock_mode"] == "realtime"
    return origin == "first_sample"


class ControllerNode(Node):
    """Thin ROS layer over `PositionController` and a reference generator."""

    def __init__(self, **kwargs: Any) -> None:
        super().__init__(config.NODE_NAME, **kwargs)
        self._params = NodeParameters(
            self, config.SCHEMA, default_params(config.NODE_NAME), check=config.check_params, on_change=self._on_params
        )
        values = self._params.values
        self.controller = PositionController.from_params(values)
        self._reference: AnyReference = build_reference(reference_section(values))
        self._apply_node_values(values)
        self._dt_ns = round(float(values["sample_period"]) * _NS)

        self._last_stamp: int | None = None
        self._first_stamp: int | None = None
        self._cached: JointState | None = None
        self._external_ref: float | None = None
        self._external_ref_stamp: int | None = None
        self._hold_ref: float | None = None
        self.published = 0
        self.republished = 0
        self.out_of_order = 0
        self.irregular_intervals = 0
        self.bad_reference_msgs = 0
        self._held_at_last_diag = 0
        self._realtime = values["clock_mode"] == "realtime"
        self._feedback_timeout = float(values["feedback_timeout"])
        self._last_feedback_wall: float | None = None  # time.monotonic() of the last feedback message
        self._last_zero_wall = 0.0  # realtime: when the last stale 0 V command was published
        self.stale_commands = 0  # 0 V commands published by the wall-clock check (realtime)

        qos = topics.RELIABLE_QOS if values["feedback.qos"] == "reliable" else BEST_EFFORT_QOS
        # Input guard (docs/security.md): source pinning, stamp discipline, exception boundary; tagged outputs.
        feedback_topic = str(values["feedback.topic"])
        guard = self.input_guard = InputGuard(
            self, values, (feedback_topic,), dt=float(values["sample_period"]), lockstep=not self._realtime
        )
        self._command_pub = guard.create_publisher(JointState, topics.COMMAND, topics.RELIABLE_QOS)
        self._signals_pub = guard.create_publisher(JointState, topics.CONTROLLER_SIGNALS, topics.RELIABLE_QOS)
        self._diag_pub = self.create_publisher(DiagnosticArray, topics.DIAGNOSTICS, 10)
        guard.subscribe(JointState, feedback_topic, self._on_feedback, qos)
        # The external reference is not a ring topic: not pinned, not on the sample grid (any rate); boundary only.
        self.create_subscription(
            JointState,
            topics.REFERENCE,
            guard.wrap(topics.REFERENCE, self._on_reference, stamped=False),
            BEST_EFFORT_QOS,
        )
        # Wall clock (steady), as in every eha node: diagnostics come also before /clock runs and while a
        # lockstep ring stands still (eha run's start gate reads them; a stall must still be reported).
        self.create_timer(
            float(values["diagnostics_period"]),
            self._publish_diagnostics,
            clock=Clock(clock_type=ClockType.STEADY_TIME),
        )
        if self._realtime:  # wall-clock staleness of the feedback stream (steady clock, not ROS time)
            period = min(max(self._feedback_timeout / 4.0, 0.001), 0.005)
            self.create_timer(
                period, guard.protect("stale check", self._check_stale), clock=Clock(clock_type=ClockType.STEADY_TIME)
            )
        self.get_logger().info(
            f"controller: {self.controller.kind}, feedback {values['feedback.topic']} ({values['feedback.qos']}), "
            f"reference {values['reference.source']}"
            + (f" ({values['reference.type']})" if values["reference.source"] == "internal" else "")
        )

    # ---- parameters ---------------------------------------------------------------------------------
    def _apply_node_values(self, values: Mapping[str, Any]) -> None:
        self._source = str(values["reference.source"])
        self._origin_first = reference_starts_at_first_sample(values)
        self._publish_signals = bool(values["publish_signals"])

    def _on_params(self, values: Mapping[str, Any]) -> None:
        self.controller.reconfigure(config.controller_config(values))
        self._reference = build_reference(reference_section(values))
        self._apply_node_values(values)

    # ---- inputs -------------------------------------------------------------------------------------
    def _on_reference(self, msg: JointState) -> None:
        value = joint_value(msg.position, msg.name, topics.PISTON)
        if not math.isfinite(value):
            self.bad_reference_msgs += 1
            return
        self._external_ref = value
        self._external_ref_stamp = stamp_ns(msg.header.stamp)

    def _reference_at(self, stamp: int, feedback: float) -> float:
        if self._source == "topic":
            if self._external_ref is not None:
                return self._external_ref
            # No reference received yet: hold where the piston is (bumpless start).
            if self._hold_ref is None and math.isfinite(feedback):
                self._hold_ref = feedback
            return self._hold_ref if self._hold_ref is not None else math.nan
        if self._first_stamp is None:
            self._first_stamp = stamp
        t = (stamp - self._first_stamp if self._origin_first else stamp) / _NS
        return self._reference.value(t)

    def _on_feedback(self, msg: JointState) -> None:
        self._last_feedback_wall = time.monotonic()
        stamp = stamp_ns(msg.header.stamp)
        last = self._last_stamp
        missed = 0
        if last is not None:
            if stamp == last:
                if self._cached is not None:  # lockstep re-publish: same answer, no second control step
                    self._command_pub.publish(self._cached)
                    self.republished += 1
                return
            if stamp < last:
                self.out_of_order += 1
                return
            if stamp - last != self._dt_ns:
                self.irregular_intervals += 1
                missed = max(0, (stamp - last) // self._dt_ns - 1)  # samples that never arrived
        position = joint_value(msg.position, msg.name, topics.PISTON)
        reference = self._reference_at(stamp, position)
        was_stale = self.controller.stale
        out = self.controller.step(reference, position, missed)
        self._log_stale_change(was_stale, stamp)
        if out.held and not self.controller.stale:
            self.get_logger().warning(
                f"feedback stamp {stamp / _NS:.3f} s: non-finite position {position!r} or reference "
                f"{reference!r}; command held at {out.command:.3f} V",
                throttle_duration_sec=2.0,
            )
        # The feedback sample's stamp and frame, each message its own header: the writer tag goes into the
        # header, and the feedback message itself may still be read (the composed layout records it later).
        frame = untagged(msg.header.frame_id)
        cmd = messages.joint_state(messages.header(stamp, frame), [topics.PUMP_MOTOR], effort=(out.command,))
        self._command_pub.publish(cmd)
        self.published += 1
        self._cached = cmd
        self._last_stamp = stamp
        if self._publish_signals:
            header = messages.header(stamp, frame)
            sig = messages.joint_state(header, list(self.controller.signal_names), out.signals)
            self._signals_pub.publish(sig)

    def _log_stale_change(self, was_stale: bool, stamp: int) -> None:
        if self.controller.stale and not was_stale:
            self.get_logger().error(
                f"feedback stale at stamp {stamp / _NS:.3f} s (no usable position for more than "
                f"{self._feedback_timeout * 1e3:g} ms): commanding 0 V (pump stopped)"
            )
        elif was_stale and not self.controller.stale:
            self.get_logger().warning(f"usable feedback again at stamp {stamp / _NS:.3f} s: control resumes")

    def _check_stale(self) -> None:
        """Realtime: no feedback message for `feedback_timeout` of wall time -> publish 0 V (repeated while stale)."""
        if self._last_feedback_wall is None or self._cached is None:
            return  # nothing to answer yet: the plant holds until the first command anyway
        now = time.monotonic()
        if now - self._last_feedback_wall <= self._feedback_timeout:
            return
        if self.controller.stale and now - self._last_zero_wall < self._feedback_timeout:
            return
        was_stale = self.controller.stale
        out = self.controller.mark_stale()
        self._log_stale_change(was_stale, self._last_stamp or 0)
        # The last sample's stamp and frame: the plant takes it as a repeated answer.
        header = messages.header(stamp_ns(self._cached.header.stamp), untagged(self._cached.header.frame_id))
        cmd = messages.joint_state(header, [topics.PUMP_MOTOR], effort=(out.command,))
        self._command_pub.publish(cmd)
        self._cached = cmd  # a late duplicate of that stamp must not bring the old command back
        self._last_zero_wall = now
        self.stale_commands += 1

    # ---- diagnostics --------------------------------------------------------------------------------
    def _publish_diagnostics(self) -> None:
        ctrl = self.controller
        cnt = ctrl.counters
        status = DiagnosticStatus(name=f"{self.get_name()}: position controller", hardware_id="eha")
        held_now = cnt.held - self._held_at_last_diag
        self._held_at_last_diag = cnt.held
        feedback_publishers = self.input_guard.publisher_count(str(self._params.values["feedback.topic"]))
        if self._last_stamp is None:
            status.level, status.message = DiagnosticStatus.WARN, "waiting for the first feedback sample"
        elif ctrl.stale:
            status.level = DiagnosticStatus.ERROR
            status.message = f"feedback stale (> {self._feedback_timeout * 1e3:g} ms): commanding 0 V (pump stopped)"
        elif feedback_publishers > 1:
            status.level = DiagnosticStatus.ERROR
            status.message = f"{feedback_publishers} publishers on the feedback topic: feedback from several sources"
        elif isinstance(ctrl.core, Belbic) and not ctrl.core.weights_finite():
            status.level, status.message = DiagnosticStatus.ERROR, "BELBIC weights are not finite"
        elif held_now:
            status.level = DiagnosticStatus.WARN
            status.message = f"{held_now} non-finite input sample(s) since the last report: command held"
        else:
            status.level, status.message = DiagnosticStatus.OK, f"{ctrl.kind} running"
        values: dict[str, Any] = {
            "controller_type": ctrl.kind,
            "reference_source": self._source,
            "last_stamp_s": f"{self._last_stamp / _NS:.6f}" if self._last_stamp is not None else "",
            "last_command_v": f"{ctrl.last_command:.6g}",
            "steps": cnt.steps,
            "published": self.published,
            "republished_duplicates": self.republished,
            "out_of_order_ignored": self.out_of_order,
            "irregular_intervals": self.irregular_intervals,
            "held_samples": cnt.held,
            "nonfinite_feedback": cnt.nonfinite_feedback,
            "nonfinite_reference": cnt.nonfinite_reference,
            "bad_reference_messages": self.bad_reference_msgs,
            "clock_mode": "realtime" if self._realtime else "lockstep",
            "feedback_timeout_ms": f"{self._feedback_timeout * 1e3:g}",
            "feedback_stale": str(ctrl.stale).lower(),
            "stale_samples": cnt.stale,
            "missed_samples": cnt.missed,
            "restarts_after_stale": cnt.restarts,
            "stale_commands_published": self.stale_commands,
            "feedback_age_ms": (
                f"{(time.monotonic() - self._last_feedback_wall) * 1e3:.1f}" if self._last_feedback_wall else ""
            ),
            "feedback_publishers": feedback_publishers,
        }
        if isinstance(ctrl.core, Belbic):
            v, w = ctrl.core.weights()
            values["amygdala_weights"] = " ".join(f"{x:.6g}" for x in v)
            values["orbitofrontal_weights"] = " ".join(f"{x:.6g}" for x in w)
            values["command_integral_vs"] = f"{ctrl.core.command_integral:.6g}"
        status.values = [messages.key_value(k, str(val)) for k, val in values.items()]
        status.values.append(matched_subscriptions(self))
        array = DiagnosticArray(status=[status, self.input_guard.status()])
        array.header.stamp = self.get_clock().now().to_msg()
        self._diag_pub.publish(array)


def main(args: list[str] | None = None) -> None:
    sys.exit(spin_node(ControllerNode, args))


if __name__ == "__main__":
    main()
