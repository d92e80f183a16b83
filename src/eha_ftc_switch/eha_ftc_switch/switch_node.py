"""ftc_switch node: the seed's flag switch between the plant/observer and the controller.

Subscribes  topics.POSITION (sensor_msgs/JointState ['piston'], SENSOR_QOS),
            topics.ESTIMATE (JointState ['piston'] position [m], velocity [m/s]),
            topics.FAULT_ESTIMATE (JointState ['sensor_fault', 'fault_flag', 'nis'], position [d^s m, 0/1, NIS]).
Publishes   topics.FEEDBACK (JointState ['piston'] position [m], stamp of the sample, RELIABLE_QOS),
            topics.FEEDBACK_SOURCE (std_msgs/String 'sensor' | 'estimate' | 'none', LATCHED_QOS, on change),
            /diagnostics (diagnostic_msgs/DiagnosticArray, every `diagnostics_period`).
Service     ~/reset_latch (std_srvs/Trigger): operator return to the sensor (refused unless clean).

The observer topics are subscribed best effort (keep last 100): that matches a reliable or a
best-effort observer publisher; a lost message costs the lockstep ring a re-publish, never a deadlock.
The fault flag is read from FAULT_ESTIMATE (matched by stamp); the Bool topics.FAULT_FLAG is for humans.

Safety (docs/safety.md, docs/security.md): a sample with nothing to forward (source 'none') is answered with
a feedback message carrying the sample's stamp and no position, so the controller knows at once that it has
no feedback (it holds, then commands 0 V) and the lockstep ring goes on; never a non-finite position. Inputs
silent for `input_timeout`, several publishers on an input and conflicting inputs are reported on
/diagnostics; with `allow_runtime_disable: false` a runtime set cannot switch FTC off.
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
from sensor_msgs.msg import JointState
from std_msgs.msg import String
from std_srvs.srv import Trigger

from eha_common import messages, topics
from eha_common.errors import ParameterError
from eha_common.input_guard import InputGuard, untagged
from eha_common.matched import matched_subscriptions
from eha_common.ros_main import spin_node
from eha_common.ros_params import NodeParameters
from eha_common.schema import default_params
from eha_common.watchdog import StreamMonitor
from eha_ftc_switch.config import CLOCK_MODE, NODE_NAME, SCHEMA, MatchConfig, SwitchConfig, check_renamed
from eha_ftc_switch.matching import EstimateSample, Republish, Request, StampMatcher
from eha_ftc_switch.switch import FlagSwitch, Mode, Reason, Selection, Source

FAULT_FLAG_NAME = "fault_flag"
# The observer publishes its outputs reliably: a lost estimate would stall the lockstep ring.
OBSERVER_QOS = topics.RELIABLE_QOS

_LEVEL_OK = DiagnosticStatus.OK  # bytes b'\x00' in rclpy
_LEVEL_WARN = DiagnosticStatus.WARN
_LEVEL_ERROR = DiagnosticStatus.ERROR

Output = tuple[JointState | None, Selection]
INPUT_TOPICS = (topics.POSITION, topics.ESTIMATE, topics.FAULT_ESTIMATE)


def stamp_ns(stamp: Time) -> int:
    return int(stamp.sec) * 1_000_000_000 + int(stamp.nanosec)


def _joint_value(values: Any, names: Any, name: str) -> float:
    """Value of joint `name` (or the only entry of an unlabelled message); NaN when absent."""
    if name in names:
        i = list(names).index(name)
    elif len(names) == 0 and len(values) == 1:
        i = 0
    else:
        return math.nan
    return float(values[i]) if i < len(values) else math.nan


class FtcSwitchNode(Node):
    """Thin ROS layer over `FlagSwitch` (rules) and `StampMatcher` (lockstep / realtime matching)."""

    def __init__(self, **kwargs: Any) -> None:
        super().__init__(NODE_NAME, **kwargs)
        check_renamed(getattr(self, "_parameter_overrides", {}))  # e.g. the old 'sync': named with its new name
        self._params = NodeParameters(
            self, SCHEMA, default_params(NODE_NAME), check=self._check, on_change=self._on_params
        )
        values = self._params.values
        self._enabled_at_start = bool(values["enabled"])
        self.inputs = StreamMonitor(("sensor", "estimate", "fault"), float(values["input_timeout"]), time.monotonic())
        self.switch = FlagSwitch(SwitchConfig.from_params(values))
        self.matcher: StampMatcher[Output] = StampMatcher(MatchConfig.from_params(values))
        self._last_source: Source | None = None
        self._last_selection: Selection | None = None
        self._last_stamp_ns: int | None = None
        self._published = 0
        self._republished = 0
        self._bad_fault_msgs = 0
        self._empty = 0  # feedback messages without a position (source 'none')

        # Input guard (docs/security.md): source pinning, stamp discipline, exception boundary; tagged outputs.
        guard = self.input_guard = InputGuard(
            self, values, INPUT_TOPICS, dt=float(values["sample_period"]), lockstep=values[CLOCK_MODE] == "lockstep"
        )
        self._feedback_pub = guard.create_publisher(JointState, topics.FEEDBACK, topics.RELIABLE_QOS)
        self._source_pub = guard.create_publisher(String, topics.FEEDBACK_SOURCE, topics.LATCHED_QOS)
        self._diag_pub = self.create_publisher(DiagnosticArray, topics.DIAGNOSTICS, 10)
        guard.subscribe(JointState, topics.POSITION, self._on_sensor, topics.SENSOR_READER_QOS)
        guard.subscribe(JointState, topics.ESTIMATE, self._on_estimate, OBSERVER_QOS)
        guard.subscribe(JointState, topics.FAULT_ESTIMATE, self._on_fault, OBSERVER_QOS)
        self.create_service(Trigger, "~/reset_latch", self._on_reset)
        # Diagnostics on the wall clock (steady): they come also before /clock runs and while a lockstep ring
        # stands still (eha run's start gate reads them).
        self._steady = Clock(clock_type=ClockType.STEADY_TIME)
        self._poll_timer = self.create_timer(self._poll_period(), guard.protect("poll", self._on_poll))
        self._diag_timer = self.create_timer(
            float(values["diagnostics_period"]), self._publish_diagnostics, clock=self._steady
        )
        self.get_logger().info(
            f"ftc_switch: FTC {'on' if values['enabled'] else 'OFF'}, clock_mode={values[CLOCK_MODE]}, "
            f"return_policy={values['return_policy']}"
        )

    # ---- parameters -------------------------------------------------------------------------
    def _poll_period(self) -> float:
        wait = self.matcher.config.wait_s
        return 0.1 if wait is None else min(max(wait, 0.005), 0.1)

    def _check(self, values: Mapping[str, Any]) -> None:
        """Runtime sets: cross checks, and FTC may be switched off only when `allow_runtime_disable`."""
        SwitchConfig.from_params(values)  # sensor_min < sensor_max, ...
        current = getattr(self, "switch", None)
        disabling = current is not None and current.config.enabled and not values["enabled"]
        if disabling and not values["allow_runtime_disable"]:
            raise ParameterError(
                "parameter 'enabled' = False refused: allow_runtime_disable is false, fault tolerance cannot "
                "be switched off while the node runs (restart it with enabled: false)"
            )

    def _on_params(self, values: Mapping[str, Any]) -> None:
        if self.switch.config.enabled and not values["enabled"]:
            self.get_logger().warning("FTC switched OFF by a runtime parameter set: the sensor is fed back unchecked")
        self.inputs.timeout = float(values["input_timeout"])
        self.switch.reconfigure(SwitchConfig.from_params(values))
        self.matcher.config = MatchConfig.from_params(values)
        for timer in (self._poll_timer, self._diag_timer):
            self.destroy_timer(timer)
        self._poll_timer = self.create_timer(self._poll_period(), self.input_guard.protect("poll", self._on_poll))
        self._diag_timer = self.create_timer(
            float(values["diagnostics_period"]), self._publish_diagnostics, clock=self._steady
        )

    # ---- inputs -----------------------------------------------------------------------------
    def _on_sensor(self, msg: JointState) -> None:
        self.inputs.seen("sensor", time.monotonic())
        pos = _joint_value(msg.position, msg.name, topics.PISTON)
        self._handle(
            self.matcher.add_sensor(stamp_ns(msg.header.stamp), pos, time.monotonic(), untagged(msg.header.frame_id))
        )

    def _on_estimate(self, msg: JointState) -> None:
        self.inputs.seen("estimate", time.monotonic())
        pos = _joint_value(msg.position, msg.name, topics.PISTON)
        vel = _joint_value(msg.velocity, msg.name, topics.PISTON)
        sample = EstimateSample(pos, vel if math.isfinite(vel) else None) if math.isfinite(pos) else None
        self._handle(self.matcher.add_estimate(stamp_ns(msg.header.stamp), sample, time.monotonic()))

    def _on_fault(self, msg: JointState) -> None:
        self.inputs.seen("fault", time.monotonic())
        flag: bool | None = None
        if FAULT_FLAG_NAME in msg.name:
            value = _joint_value(msg.position, msg.name, FAULT_FLAG_NAME)
            flag = bool(value >= 0.5) if math.isfinite(value) else None
        if flag is None:
            self._bad_fault_msgs += 1
            self.get_logger().warning(
                f"{topics.FAULT_ESTIMATE}: no finite '{FAULT_FLAG_NAME}' entry (names {list(msg.name)}); flag unknown",
                throttle_duration_sec=5.0,
            )
        self._handle(self.matcher.add_fault(stamp_ns(msg.header.stamp), flag, time.monotonic()))

    def _on_poll(self) -> None:
        self._handle(self.matcher.poll(time.monotonic()))

    # ---- decisions --------------------------------------------------------------------------
    def _handle(self, items: list[Request] | list[Request | Republish[Output]]) -> None:
        for item in items:
            if isinstance(item, Republish):
                feedback, _ = item.output
                if feedback is not None:
                    self._feedback_pub.publish(feedback)
                    self._republished += 1
                continue
            self._decide(item)

    def _decide(self, req: Request) -> None:
        est = req.estimate
        sel = self.switch.select(
            req.sensor_position,
            est.position if est is not None else None,
            req.fault_flag,
            estimate_age=req.estimate_age,
            estimate_velocity=est.velocity if est is not None else None,
            fault_age=req.fault_age,
        )
        position: tuple[float, ...] = ()
        if sel.position is not None and math.isfinite(sel.position):  # never forward a non-finite value
            position = (sel.position,)
            self._published += 1
        else:
            self._empty += 1  # no position: "no feedback for this sample" (the controller holds, then stops)
        feedback = messages.joint_state(messages.header(req.stamp_ns, req.frame_id), [topics.PISTON], position)
        self._feedback_pub.publish(feedback)
        self.matcher.record(req.stamp_ns, (feedback, sel))
        self._last_selection = sel
        self._last_stamp_ns = req.stamp_ns
        if sel.source is not self._last_source:
            self._source_pub.publish(String(data=sel.source.value))
            if self._last_source is not None:
                self.get_logger().info(
                    f"feedback source {self._last_source.value} -> {sel.source.value} at stamp "
                    f"{req.stamp_ns / 1e9:.3f} s ({sel.reason.value})"
                )
            self._last_source = sel.source

    def _on_reset(self, request: Trigger.Request, response: Trigger.Response) -> Trigger.Response:
        ok, message = self.switch.reset_latch()
        response.success, response.message = ok, message
        self.get_logger().info(f"reset_latch: {message}")
        return response

    # ---- diagnostics ------------------------------------------------------------------------
    def _publish_diagnostics(self) -> None:
        sel, st, ms = self._last_selection, self.switch.stats, self.matcher.stats
        status = DiagnosticStatus(name=f"{self.get_name()}: feedback selection", hardware_id="eha")
        if sel is None:
            status.level, status.message = _LEVEL_WARN, "waiting for the first sample"
        elif sel.source is Source.NONE:
            status.level, status.message = _LEVEL_ERROR, sel.reason.value
        elif sel.held or sel.mode is Mode.ESTIMATE or sel.reason is Reason.OBSERVER_SILENT:
            status.level, status.message = _LEVEL_WARN, sel.reason.value
        else:
            status.level, status.message = _LEVEL_OK, sel.reason.value
        silent = self.inputs.silent(time.monotonic()) if sel is not None else []
        inputs = (topics.POSITION, topics.ESTIMATE, topics.FAULT_ESTIMATE)
        publishers = {t: self.input_guard.publisher_count(t) for t in inputs}
        if status.level != _LEVEL_ERROR and max(publishers.values()) > 1:
            status.level = _LEVEL_ERROR
            status.message = f"several publishers on an input topic ({publishers}): inputs combined fail-safe"
        elif status.level == _LEVEL_OK and not self.switch.config.enabled and self._enabled_at_start:
            status.level, status.message = _LEVEL_WARN, "FTC switched off at runtime: sensor fed back unchecked"
        elif status.level == _LEVEL_OK and silent:
            status.level, status.message = _LEVEL_WARN, f"inputs silent for > {self.inputs.timeout:g} s: {silent}"
        cfg = self.switch.config
        values = {
            "enabled": cfg.enabled,
            "return_policy": cfg.return_policy.value,
            CLOCK_MODE: self.matcher.config.clock_mode.value,
            "mode": self.switch.mode.value,
            "source": sel.source.value if sel else "",
            "last_stamp_s": f"{self._last_stamp_ns / 1e9:.6f}" if self._last_stamp_ns is not None else "",
            "samples": st.samples,
            "published": self._published,
            "republished_duplicates": self._republished,
            "switches_to_estimate": st.to_estimate,
            "returns_to_sensor": st.to_sensor,
            "held_samples": st.held,
            "no_feedback_samples": st.no_feedback,
            "sensor_non_finite": st.sensor_non_finite,
            "sensor_missing": st.sensor_missing,
            "estimate_unusable": st.estimate_unusable,
            "flag_unknown": st.flag_unknown,
            "incomplete_decisions": ms.incomplete,
            "late_inputs": ms.late,
            "lost_inputs": ",".join(sorted(self.matcher.lost)),
            "bad_fault_messages": self._bad_fault_msgs,
            "sensor_implausible": st.sensor_implausible,
            "no_feedback_messages": self._empty,
            "conflicting_inputs": ms.conflicts,
            "silent_inputs": ",".join(silent),
            "input_stops": self.inputs.stops,
            "input_publishers": ",".join(str(n) for n in publishers.values()),
        }
        status.values = [messages.key_value(k, str(v)) for k, v in values.items()]
        status.values.append(matched_subscriptions(self))
        array = DiagnosticArray(status=[status, self.input_guard.status()])
        array.header.stamp = self.get_clock().now().to_msg()
        self._diag_pub.publish(array)


def main(args: list[str] | None = None) -> None:
    sys.exit(spin_node(FtcSwitchNode, args))


if __name__ == "__main__":
    main()
