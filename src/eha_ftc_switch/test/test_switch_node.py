"""ftc_switch node in-process on a private Context: fake plant/observer messages in, feedback out."""

from __future__ import annotations

import math

import pytest
from rclpy.parameter import Parameter
from sensor_msgs.msg import JointState
from std_msgs.msg import String
from std_srvs.srv import Trigger

from eha_common import testing, topics
from eha_common.errors import ParameterError
from eha_common.input_guard import untagged
from eha_ftc_switch.switch_node import FtcSwitchNode

pytestmark = pytest.mark.ros
MS = 1_000_000


def joint(stamp_ns: int, names: list[str], position: list[float], velocity: list[float] | None = None) -> JointState:
    msg = JointState()
    msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(stamp_ns, 1_000_000_000)
    msg.header.frame_id = "cylinder"
    msg.name = names
    msg.position = position
    msg.velocity = velocity or []
    return msg


class Rig(testing.NodeRig[FtcSwitchNode]):
    """Fake plant + observer publishers and a controller-side subscriber around one FtcSwitchNode."""

    def __init__(self, ctx, overrides: list[Parameter]) -> None:  # type: ignore[no-untyped-def]
        super().__init__(ctx, FtcSwitchNode(context=ctx, parameter_overrides=overrides), "fake_plant_observer")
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

    def observer(self, k: int, x_hat: float, v_hat: float, flag: float) -> None:
        self.estimate.publish(joint(k * MS, [topics.PISTON], [x_hat], [v_hat]))
        self.fault.publish(joint(k * MS, ["sensor_fault", "fault_flag", "nis"], [0.0, flag, 1.0]))

    def plant(self, k: int, y: float) -> None:
        self.sensor.publish(joint(k * MS, [topics.PISTON], [y]))

    def wait_feedback(self, n: int, timeout: float = 5.0) -> bool:
        return self.spin_until(lambda: len(self.feedback) >= n, timeout)

    def values(self) -> list[tuple[int, float]]:
        # Messages without a position say "no feedback for this stamp" (source 'none'); they carry no value.
        return [
            (m.header.stamp.sec * 1_000_000_000 + m.header.stamp.nanosec, m.position[0])
            for m in self.feedback
            if len(m.position)
        ]


def test_lockstep_switches_on_the_flag_and_never_forwards_nan(ctx) -> None:  # type: ignore[no-untyped-def]
    rig = Rig(ctx, [Parameter("lockstep_timeout", value=0.3), Parameter("max_hold_samples", value=1)])
    try:
        # k = 1..4: healthy (flag 0): the sensor is forwarded with the sample's stamp.
        for k in range(1, 5):
            rig.observer(k, 0.1 * k + 0.005, 1.0, 0.0)
            rig.plant(k, 0.1 * k)
            assert rig.wait_feedback(k)
        assert rig.values() == [(k * MS, pytest.approx(0.1 * k)) for k in range(1, 5)]
        assert rig.feedback[0].name == [topics.PISTON] and untagged(rig.feedback[0].header.frame_id) == "cylinder"
        # k = 5: flag 1 -> the estimate, in the same sample; the sensor (+0.5 m fault) is masked.
        rig.plant(5, 1.0)  # sensor first this time: order of arrival must not matter
        rig.observer(5, 0.505, 1.0, 1.0)
        assert rig.wait_feedback(5)
        assert rig.values()[-1] == (5 * MS, pytest.approx(0.505))
        # k = 6: NaN sensor, flag cleared: latched on the estimate.
        rig.observer(6, 0.606, 2.0, 0.0)
        rig.plant(6, math.nan)
        assert rig.wait_feedback(6)
        assert rig.values()[-1] == (6 * MS, pytest.approx(0.606))
        # Duplicate sensor stamp 6 (plant re-publishing): the cached feedback again, nothing else.
        rig.plant(6, math.nan)
        assert rig.wait_feedback(7)
        assert rig.values()[-1] == (6 * MS, pytest.approx(0.606))
        assert rig.node.switch.stats.samples == 6
        # k = 7: observer dead. After lockstep_timeout the estimate of stamp 6 is advanced by v * 1 ms.
        rig.plant(7, 0.7)
        assert rig.wait_feedback(8, timeout=3.0)
        assert rig.values()[-1] == (7 * MS, pytest.approx(0.606 + 2.0 * 0.001))
        # k = 8..: the estimate is 2 ms old, then stale (> 5 ms); held 1 sample, then nothing forwarded.
        for k in range(8, 14):
            rig.plant(k, 0.8)
            testing.spin_until(rig.exe, lambda: False, 0.05)
        got = {s: v for s, v in rig.values()}
        assert got[8 * MS] == pytest.approx(0.606 + 2.0 * 0.002)
        assert got[11 * MS] == pytest.approx(0.606 + 2.0 * 0.005)  # exactly max_estimate_age old
        assert got[12 * MS] == pytest.approx(got[11 * MS])  # held (max_hold_samples = 1)
        assert 13 * MS not in got
        assert all(math.isfinite(v) for _, v in rig.values())
        assert testing.spin_until(rig.exe, lambda: rig.sources[-1:] == ["none"], 2.0)
        assert rig.sources == ["sensor", "estimate", "none"]
        # Diagnostics report the state (DiagnosticStatus.level is bytes).
        assert testing.spin_until(rig.exe, lambda: len(rig.diagnostics) >= 2, 2.0)
        status = rig.diagnostics[-1].status[0]
        assert status.name == "ftc_switch: feedback selection" and status.level == b"\x02"
        kv = {v.key: v.value for v in status.values}
        assert kv["switches_to_estimate"] == "1" and kv["republished_duplicates"] == "1"
        assert kv["mode"] == "estimate" and "estimate" in kv["lost_inputs"]
    finally:
        rig.close()


def test_reset_and_runtime_parameters(ctx) -> None:  # type: ignore[no-untyped-def]
    rig = Rig(ctx, [Parameter("allow_runtime_disable", value=True)])  # a bench set-up: FTC may go off at runtime
    try:
        rig.observer(1, 0.2, 0.0, 1.0)
        rig.plant(1, 0.9)
        assert rig.wait_feedback(1) and rig.values()[-1][1] == pytest.approx(0.2)
        client = rig.peer.create_client(Trigger, "/ftc_switch/reset_latch")
        assert client.wait_for_service(timeout_sec=5.0)

        def call() -> Trigger.Response:
            fut = client.call_async(Trigger.Request())
            assert testing.spin_until(rig.exe, fut.done, 5.0)
            return fut.result()

        assert call().success is False  # last sample flagged: refused
        rig.observer(2, 0.21, 0.0, 0.0)
        rig.plant(2, 0.215)
        assert rig.wait_feedback(2) and rig.values()[-1][1] == pytest.approx(0.21)  # latched
        assert call().success is True
        rig.observer(3, 0.22, 0.0, 0.0)
        rig.plant(3, 0.225)
        assert rig.wait_feedback(3) and rig.values()[-1][1] == pytest.approx(0.225)  # sensor again

        # Bad runtime sets are rejected with the reason; the node keeps its value and keeps running.
        res = rig.node.set_parameters([Parameter("max_hold_samples", value=-3)])[0]
        assert not res.successful and "max_hold_samples" in res.reason and "out of range" in res.reason
        res = rig.node.set_parameters([Parameter("return_policy", value="sometimes")])[0]
        assert not res.successful and "return_policy" in res.reason
        assert not rig.node.set_parameters([Parameter("clock_mode", value="realtime")])[0].successful  # read-only
        # A good one takes effect on the next sample: FTC off forwards the (flagged) sensor.
        assert rig.node.set_parameters([Parameter("enabled", value=False)])[0].successful
        rig.observer(4, 0.23, 0.0, 1.0)
        rig.plant(4, 0.9)
        assert rig.wait_feedback(4) and rig.values()[-1][1] == pytest.approx(0.9)
    finally:
        rig.close()


def test_lockstep_sensor_dropout_is_bridged_after_the_grace(ctx) -> None:  # type: ignore[no-untyped-def]
    # The plant publishes no position message for a dropped-out sample; the observer still answers it.
    rig = Rig(ctx, [Parameter("sensor_grace", value=0.05)])
    try:
        rig.observer(1, 0.101, 0.0, 0.0)
        rig.plant(1, 0.1)
        assert rig.wait_feedback(1)
        rig.observer(2, 0.202, 0.0, 0.0)  # no sensor sample 2
        assert rig.wait_feedback(2, timeout=2.0)
        assert rig.values()[-1] == (2 * MS, pytest.approx(0.202))
        rig.observer(3, 0.303, 0.0, 0.0)
        rig.plant(3, 0.3)
        assert rig.wait_feedback(3)
        assert rig.values()[-1] == (3 * MS, pytest.approx(0.3))  # one gap does not condemn the sensor
        assert testing.spin_until(rig.exe, lambda: len(rig.sources) >= 3, 2.0)
        assert rig.sources == ["sensor", "estimate", "sensor"]
        assert rig.node.switch.stats.sensor_missing == 1 and rig.node.switch.stats.to_estimate == 0
    finally:
        rig.close()


def test_realtime_does_not_wait_for_a_silent_observer(ctx) -> None:  # type: ignore[no-untyped-def]
    rig = Rig(ctx, [Parameter("clock_mode", value="realtime"), Parameter("realtime_wait", value=0.002)])
    try:
        for k in range(1, 6):
            rig.plant(k, 0.01 * k)
            assert rig.wait_feedback(k, timeout=2.0)
        assert rig.values() == [(k * MS, pytest.approx(0.01 * k)) for k in range(1, 6)]
        assert rig.node.matcher.stats.incomplete == 5
    finally:
        rig.close()


@pytest.mark.parametrize(
    ("override", "fragment"),
    [
        (Parameter("return_policy", value="sometimes"), "return_policy"),
        (Parameter("return_after_samples", value=0), "return_after_samples"),
        (Parameter("max_hold_sample", value=3), "unknown parameter 'max_hold_sample'"),
        (Parameter("sync", value="realtime"), "parameter 'sync' of node 'ftc_switch' is now 'clock_mode'"),
    ],
)
def test_bad_startup_parameter_rejected_with_reason(ctx, override: Parameter, fragment: str) -> None:  # type: ignore[no-untyped-def]
    with pytest.raises(ParameterError, match=fragment):
        FtcSwitchNode(context=ctx, parameter_overrides=[override])


@pytest.mark.parametrize("how", ["-p", "params-file"])
def test_the_executable_refuses_the_old_sync_name_naming_clock_mode(how: str, tmp_path) -> None:  # type: ignore[no-untyped-def]
    # The real process as a user starts it: the old spelling ends it with exit code 2 and names the new one.
    import os
    import subprocess
    import sys

    if how == "-p":
        ros_args = ["-p", "sync:=realtime"]
    else:
        params = tmp_path / "switch.yaml"
        params.write_text("ftc_switch:\n  ros__parameters:\n    sync: realtime\n")
        ros_args = ["--params-file", str(params)]
    env = {**os.environ, "ROS_DOMAIN_ID": str(testing.random_domain_id()), "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST"}
    proc = subprocess.run(
        [sys.executable, "-m", "eha_ftc_switch.switch_node", "--ros-args", *ros_args],
        capture_output=True,
        text=True,
        env=env,
        timeout=120,
        check=False,
    )
    assert proc.returncode == 2, proc.stderr[-2000:]
    assert "parameter 'sync' of node 'ftc_switch' is now 'clock_mode'" in proc.stderr
    assert "-p clock_mode:=realtime" in proc.stderr
