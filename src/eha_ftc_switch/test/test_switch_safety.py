"""FTC switch safety: implausible readings, fail-safe combination of conflicting inputs, "no feedback"
messages, bad streams into the running node, and the runtime-disable guard."""

from __future__ import annotations

import math
from typing import Any

import pytest
from diagnostic_msgs.msg import DiagnosticStatus
from rclpy.parameter import Parameter
from sensor_msgs.msg import JointState
from std_msgs.msg import String

from eha_common import testing, topics
from eha_ftc_switch.config import ClockMode, MatchConfig, SwitchConfig
from eha_ftc_switch.matching import EstimateSample, Request, StampMatcher
from eha_ftc_switch.switch import FlagSwitch, Mode, Reason, Source
from eha_ftc_switch.switch_node import FtcSwitchNode

MS = 1_000_000


def test_a_reading_beyond_the_plausible_range_is_fault_evidence() -> None:
    sw = FlagSwitch(SwitchConfig.from_config())  # sensor_min -0.5 m, sensor_max 1.0 m
    assert sw.select(0.25, 0.251, False).source is Source.SENSOR
    sel = sw.select(2.0, 0.252, False)  # 2 m on a 0.5 m stroke: not the piston
    assert sel.position == 0.252 and sel.mode is Mode.ESTIMATE and sel.reason is Reason.SENSOR_NON_FINITE
    assert sw.stats.sensor_implausible == 1
    off = FlagSwitch(SwitchConfig.from_config({"enabled": False}))
    assert off.select(0.25, None, None).position == 0.25
    held = off.select(-3.0, None, None)  # without FTC an implausible reading is held, never forwarded
    assert held.held and held.position == 0.25


def _matcher() -> StampMatcher[Any]:
    return StampMatcher(MatchConfig(ClockMode.LOCKSTEP, 0.002, 5.0))


def _decide(m: StampMatcher[Any], events: list[tuple[str, Any]]) -> Request:
    out: list[Any] = []
    for kind, value in events:
        if kind == "sensor":
            out += m.add_sensor(MS, value, 0.0)
        elif kind == "estimate":
            out += m.add_estimate(MS, value, 0.0)
        else:
            out += m.add_fault(MS, value, 0.0)
    out += m.poll(100.0)
    reqs = [r for r in out if isinstance(r, Request)]
    assert len(reqs) == 1
    return reqs[0]


@pytest.mark.parametrize(
    ("flags", "combined"),
    [
        ((False, True), True),
        ((True, False), True),  # a second publisher cannot clear a raised flag
        ((False, None), None),
        ((None, False), None),
        ((False, False), False),  # an identical repeat is no conflict
    ],
)
def test_conflicting_fault_flags_combine_fail_safe(
    flags: tuple[bool | None, bool | None], combined: bool | None
) -> None:
    m = _matcher()
    est = EstimateSample(0.25, 0.0)
    req = _decide(m, [("fault", flags[0]), ("fault", flags[1]), ("estimate", est), ("sensor", 0.25)])
    assert req.fault_flag is combined
    assert m.stats.conflicts == (0 if flags[0] == flags[1] else 1)


def test_conflicting_estimates_and_sensor_values_are_not_trusted() -> None:
    m = _matcher()
    events = [
        ("estimate", EstimateSample(0.25, 0.0)),
        ("estimate", EstimateSample(0.40, 0.0)),  # a rogue estimate for the same stamp
        ("sensor", 0.25),
        ("sensor", 0.31),  # a second, different reading of the same (undecided) sample
        ("fault", False),
    ]
    req = _decide(m, events)
    assert req.estimate is None and req.sensor_position is not None and math.isnan(req.sensor_position)
    assert m.stats.conflicts == 2


# ---- node -------------------------------------------------------------------------------------------


def joint(stamp_ns: int, names: list[str], position: list[float], velocity: list[float] | None = None) -> JointState:
    msg = JointState()
    msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(stamp_ns, 1_000_000_000)
    msg.name = names
    msg.position = position
    msg.velocity = velocity or []
    return msg


class Rig(testing.NodeRig[FtcSwitchNode]):
    def __init__(self, ctx: Any, overrides: list[Parameter]) -> None:
        base = [Parameter("diagnostics_period", value=0.05), Parameter("lockstep_timeout", value=0.3)]
        super().__init__(ctx, FtcSwitchNode(context=ctx, parameter_overrides=base + overrides), "fake_plant_observer")
        self.sensor = self.peer.create_publisher(JointState, topics.POSITION, topics.SENSOR_QOS)
        self.estimate = self.peer.create_publisher(JointState, topics.ESTIMATE, topics.RELIABLE_QOS)
        self.fault = self.peer.create_publisher(JointState, topics.FAULT_ESTIMATE, topics.RELIABLE_QOS)
        self.feedback: list[JointState] = []
        self.sources: list[str] = []
        self.peer.create_subscription(JointState, topics.FEEDBACK, self.feedback.append, topics.RELIABLE_QOS)
        self.peer.create_subscription(
            String, topics.FEEDBACK_SOURCE, lambda m: self.sources.append(m.data), topics.LATCHED_QOS
        )
        self.wait_connected((self.sensor, self.estimate, self.fault), topics.FEEDBACK)

    def observer(self, k: int, x: float, flag: float, pub: Any = None) -> None:
        self.estimate.publish(joint(k * MS, [topics.PISTON], [x], [0.0]))
        (pub or self.fault).publish(joint(k * MS, ["sensor_fault", "fault_flag", "nis"], [0.0, flag, 1.0]))

    def plant(self, k: int, y: float) -> None:
        self.sensor.publish(joint(k * MS, [topics.PISTON], [y]))

    def wait(self, n: int, timeout: float = 5.0) -> bool:
        return self.spin_until(lambda: len(self.feedback) >= n, timeout)

    def last(self) -> tuple[int, list[float]]:
        m = self.feedback[-1]
        return (m.header.stamp.sec * 1_000_000_000 + m.header.stamp.nanosec) // MS, list(m.position)


@pytest.mark.ros
def test_no_feedback_is_announced_per_sample_without_a_position(ctx: Any) -> None:
    rig = Rig(ctx, [Parameter("max_hold_samples", value=2)])
    try:
        rig.observer(1, 0.25, 1.0)  # flagged: on the estimate
        rig.plant(1, 0.9)
        assert rig.wait(1) and rig.last() == (1, [0.25])
        for k in range(2, 6):  # the estimate is NaN from now on: hold 2 samples, then nothing to forward
            rig.estimate.publish(joint(k * MS, [topics.PISTON], [math.nan]))
            rig.fault.publish(joint(k * MS, ["sensor_fault", "fault_flag", "nis"], [0.0, 1.0, 1.0]))
            rig.plant(k, 0.9)
            assert rig.wait(k)
        got = [(m.header.stamp.nanosec // MS, list(m.position)) for m in rig.feedback]
        assert got == [(1, [0.25]), (2, [0.25]), (3, [0.25]), (4, []), (5, [])]  # one message per stamp, never NaN
        assert testing.spin_until(rig.exe, lambda: rig.sources[-1:] == ["none"], 2.0)
        assert rig.diag_says(DiagnosticStatus.ERROR, "no feedback")
        rig.plant(5, 0.9)  # the plant re-publishing sample 5: the cached "no feedback" answer again
        assert rig.wait(6) and rig.last() == (5, [])
    finally:
        rig.close()


@pytest.mark.ros
def test_a_second_fault_publisher_cannot_hide_a_fault(ctx: Any) -> None:
    rig = Rig(ctx, [])
    rogue = rig.peer.create_publisher(JointState, topics.FAULT_ESTIMATE, topics.RELIABLE_QOS)
    try:
        assert testing.spin_until(rig.exe, lambda: rig.node.count_publishers(topics.FAULT_ESTIMATE) == 2, 5.0)
        rig.observer(1, 0.25, 0.0)
        rig.plant(1, 0.25)
        assert rig.wait(1) and rig.last() == (1, [0.25])
        # The observer flags sample 2; the rogue says "no fault" for the same stamp, before and after it.
        rogue.publish(joint(2 * MS, ["sensor_fault", "fault_flag", "nis"], [0.0, 0.0, 1.0]))
        rig.observer(2, 0.26, 1.0)
        rogue.publish(joint(2 * MS, ["sensor_fault", "fault_flag", "nis"], [0.0, 0.0, 1.0]))
        rig.plant(2, 0.40)
        assert rig.wait(2) and rig.last() == (2, [0.26])  # the estimate: the flag stood
        assert rig.node.matcher.stats.conflicts >= 1
        assert rig.diag_says(DiagnosticStatus.ERROR, "several publishers")
    finally:
        rig.close()


@pytest.mark.ros
def test_backwards_stamps_and_a_burst_of_missing_sensor_samples(ctx: Any) -> None:
    rig = Rig(ctx, [Parameter("sensor_grace", value=0.02)])
    try:
        for k in range(1, 4):
            rig.observer(k, 0.1 * k + 0.001, 0.0)
            rig.plant(k, 0.1 * k)
            assert rig.wait(k)
        dropped_before = rig.node.input_guard.gate.dropped()
        rig.plant(1, 0.5)  # an old stamp: dropped by the stamp discipline (eha_common.stamp_gate), no answer
        rig.observer(2, 0.7, 1.0)  # observer outputs for an old stamp: dropped too
        assert not testing.spin_until(rig.exe, lambda: len(rig.feedback) > 3, 0.2)
        assert rig.node.input_guard.gate.dropped() > dropped_before and len(rig.feedback) == 3
        assert rig.node.switch.stats.samples == 3
        # A burst of 5 missing sensor samples: bridged 3 (max_missing_sensor_samples), then the sensor is faulty.
        for k in range(4, 9):
            rig.observer(k, 0.4 + 0.001 * k, 0.0)
            assert rig.wait(k, timeout=3.0)
        assert rig.node.switch.mode is Mode.ESTIMATE and rig.node.switch.stats.sensor_missing == 5
        rig.observer(9, 0.5, 0.0)
        rig.plant(9, 0.45)
        assert rig.wait(9) and rig.last() == (9, [pytest.approx(0.5)])  # latched on the estimate
    finally:
        rig.close()


@pytest.mark.ros
def test_runtime_disable_guard_and_silent_inputs(ctx: Any) -> None:
    rig = Rig(ctx, [Parameter("input_timeout", value=0.1)])  # the default: allow_runtime_disable false
    try:
        res = rig.node.set_parameters([Parameter("enabled", value=False)])[0]
        assert not res.successful and "allow_runtime_disable" in res.reason
        assert rig.node.switch.config.enabled
        res = rig.node.set_parameters([Parameter("sensor_min", value=2.0)])[0]  # above sensor_max
        assert not res.successful and "sensor_min" in res.reason
        assert not rig.node.set_parameters([Parameter("allow_runtime_disable", value=True)])[0].successful  # RO
        rig.observer(1, 0.25, 0.0)
        rig.plant(1, 0.25)
        assert rig.wait(1)
        assert testing.spin_until(
            rig.exe,
            lambda: bool(rig.diag) and "sensor" in {v.key: v.value for v in rig.diag[-1].values}["silent_inputs"],
            5.0,
        )
        assert rig.diag[-1].level == DiagnosticStatus.WARN and "silent" in rig.diag[-1].message
    finally:
        rig.close()
