"""plant_sim node in-process (private Context on a random domain): topics, lockstep, realtime, bad input."""

from __future__ import annotations

import itertools
import math
import os
import subprocess
import sys
import time
from collections.abc import Callable, Iterator
from contextlib import contextmanager
from pathlib import Path

import numpy as np
import pytest
from diagnostic_msgs.msg import DiagnosticArray
from rclpy.node import Node
from rclpy.parameter import Parameter
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import FluidPressure, JointState

from eha_common import topics
from eha_common.errors import ParameterError
from eha_common.testing import make_executor, private_context, spin_until
from eha_plant_sim.errors import FaultSpecError
from eha_plant_sim.plant_node import PlantSimNode
from eha_plant_sim.simulator import PlantSimulator, SimulatorConfig

pytestmark = pytest.mark.ros

NS = 1_000_000_000
# answer(k, stamp) -> list of command messages to publish for sample k (k from the stamp, dt = 1 ms)
Answer = Callable[[int], list[JointState]]


def command(k: int, volts: float, name: str = "pump_motor", stamp_k: int | None = None) -> JointState:
    msg = JointState()
    ns = (k if stamp_k is None else stamp_k) * 1_000_000
    msg.header.stamp.sec, msg.header.stamp.nanosec = divmod(ns, NS)
    msg.name = [name]
    msg.effort = [volts]
    return msg


class Harness:
    """Plays the controller: answers each truth sample (reliable) and records every plant topic."""

    def __init__(self, node: Node, answer: Answer | None, light: bool = False) -> None:
        self.node = node
        self.answer = answer
        self.truth: dict[int, list[float]] = {}
        self.truth_count = 0
        self.position: dict[int, float] = {}
        self.pressure: list[dict[int, tuple[float, float]]] = [{}, {}, {}]
        self.clock: list[int] = []
        self.diag: list[dict[str, str]] = []
        self.guard_diag: list[dict[str, str]] = []
        self.levels: list[bytes] = []
        self.answered: set[int] = set()
        self.cmd = node.create_publisher(JointState, topics.COMMAND, topics.RELIABLE_QOS)
        node.create_subscription(JointState, topics.TRUTH, self._on_truth, topics.RELIABLE_QOS)
        node.create_subscription(DiagnosticArray, topics.DIAGNOSTICS, self._on_diag, topics.RELIABLE_QOS)
        if light:  # truth and diagnostics only: less CPU taken from the plant in the realtime test
            return
        node.create_subscription(JointState, topics.POSITION, self._on_position, topics.SENSOR_QOS)
        for i, name in enumerate(topics.PRESSURES):
            node.create_subscription(FluidPressure, name, lambda m, i=i: self._on_pressure(i, m), topics.SENSOR_QOS)
        node.create_subscription(Clock, topics.CLOCK, self._on_clock, topics.CLOCK_QOS)

    @staticmethod
    def ns(msg) -> int:
        return msg.header.stamp.sec * NS + msg.header.stamp.nanosec

    def _on_truth(self, msg: JointState) -> None:
        assert list(msg.name) == list(topics.TRUTH_NAMES)
        ns = self.ns(msg)
        self.truth_count += 1
        self.truth[ns] = list(msg.position)
        if self.answer is not None and ns not in self.answered:
            self.answered.add(ns)
            for c in self.answer(ns // 1_000_000):
                self.cmd.publish(c)

    def _on_position(self, msg: JointState) -> None:
        assert list(msg.name) == ["piston"]
        self.position[self.ns(msg)] = msg.position[0]

    def _on_pressure(self, i: int, msg: FluidPressure) -> None:
        self.pressure[i][self.ns(msg)] = (msg.fluid_pressure, msg.variance)

    def _on_clock(self, msg: Clock) -> None:
        self.clock.append(msg.clock.sec * NS + msg.clock.nanosec)

    def _on_diag(self, msg: DiagnosticArray) -> None:
        st = msg.status[0]
        self.levels.append(st.level)
        self.diag.append({kv.key: kv.value for kv in st.values})
        if len(msg.status) > 1:  # the plant's input guard (eha_common.input_guard)
            self.guard_diag.append({kv.key: kv.value for kv in msg.status[1].values})


@contextmanager
def graph(answer: Answer | None, light: bool = False, **overrides) -> Iterator[tuple[PlantSimNode, Harness, object]]:
    params = [
        Parameter(k, value=v)
        for k, v in {"republish_timeout": 0.05, "sources.controller": "harness", **overrides}.items()
    ]
    with private_context() as ctx:
        plant = PlantSimNode(context=ctx, parameter_overrides=params)
        tester = Node("harness", context=ctx)
        h = Harness(tester, answer, light)
        ex = make_executor(ctx)
        ex.add_node(plant)
        ex.add_node(tester)
        try:
            yield plant, h, ex
        finally:
            ex.shutdown()
            plant.destroy_node()
            tester.destroy_node()


def run_lockstep(n: int, answer: Answer, **overrides) -> tuple[Harness, dict[str, str]]:
    """Answer samples 0..n-1, then wait for the diagnostics of step n (the plant then waits at sample n)."""
    with graph(lambda k: answer(k) if k < n else [], **overrides) as (_plant, h, ex):
        assert spin_until(ex, lambda: len(h.truth) >= n + 1, 30.0), f"only {len(h.truth)} samples"
        assert spin_until(ex, lambda: bool(h.diag) and h.diag[-1]["step_index"] == str(n), 5.0)
        return h, h.diag[-1]


def profile(k: int) -> float:
    return 3.0 * math.sin(k / 20.0)


def test_lockstep_sensors_match_truth_and_share_stamps() -> None:
    n = 200
    h, diag = run_lockstep(n, lambda k: [command(k, 2.0)])
    stamps = sorted(h.truth)[: n + 1]
    assert stamps == [k * 1_000_000 for k in range(n + 1)]  # t_k = k dt, integer ns
    assert len(h.position) >= 0.9 * n  # best effort: a few may be lost, never invented
    truth = {s: np.array(v) for s, v in h.truth.items()}
    for s, y in h.position.items():
        assert abs(y - truth[s][1]) < 5 * 0.015  # 5 sigma of the position noise
    for i in range(3):
        assert len(h.pressure[i]) >= 0.9 * n and set(h.pressure[i]) <= set(truth)
        for s, (p, var) in h.pressure[i].items():
            assert abs(p - truth[s][2 + i]) < 5 * 2e5 and var == pytest.approx((2e5) ** 2)
    assert h.clock and set(h.clock) <= set(truth) and max(h.clock) >= stamps[-2]
    x = np.array([truth[s] for s in stamps])
    assert x[-1, 1] > x[0, 1] + 0.01  # +2 V extends the piston
    assert diag["commands_received"] == str(n) and diag["commands_ignored_stamp"] == "0"


def test_lockstep_is_deterministic_and_equals_the_core() -> None:
    n = 200
    a, _ = run_lockstep(n, lambda k: [command(k, profile(k))], seed=3)
    b, _ = run_lockstep(n, lambda k: [command(k, profile(k))], seed=3)
    stamps = [k * 1_000_000 for k in range(n)]
    ta = np.array([a.truth[s] for s in stamps])
    np.testing.assert_array_equal(ta, np.array([b.truth[s] for s in stamps]))
    common = sorted(set(a.position) & set(b.position) & set(stamps))
    assert len(common) >= 0.8 * n
    assert [a.position[s] for s in common] == [b.position[s] for s in common]
    # the same numbers as the core driven directly (what the in-process runner does)
    core = PlantSimulator(SimulatorConfig.from_config({"seed": 3}))
    rec = core.run(np.array([profile(k) for k in range(n)]))
    np.testing.assert_array_equal(ta[:, :5], rec.truth)
    rows = [s // 1_000_000 for s in common]
    np.testing.assert_array_equal([a.position[s] for s in common], rec.measured[rows, 0])


def test_bad_commands_are_held_clamped_and_counted(capfd: pytest.CaptureFixture[str]) -> None:
    special = {5: [math.nan], 6: [math.inf], 7: [50.0], 8: [-50.0]}

    def answer(k: int) -> list[JointState]:
        if k == 3:
            return [command(k, 9.0, stamp_k=k + 2000), command(k, 1.0)]  # a stray stamp 2 s ahead first: dropped
        if k in special:
            return [command(k, special[k][0])]
        if k == 9:
            bad = command(k, 0.0)
            bad.effort = []
            return [bad]
        if k == 10:
            return [command(k, 4.0, name="valve")]
        return [command(k, 1.0)]

    n = 40
    h, diag = run_lockstep(n, answer)
    assert diag["commands_rejected_nonfinite"] == "2"
    assert diag["commands_clamped"] == "2"
    assert diag["commands_malformed"] == "2"
    assert h.guard_diag[-1]["stamps_dropped"] == "/eha/command:ahead=1"  # stamp discipline (tolerance 1 s)
    assert b"\x01" in h.levels  # WARN reported
    # applied voltages, derived by hand: NaN and Inf hold 1 V; +-50 V clamp to +-10 V; malformed hold -10 V
    applied = [1.0] * n
    applied[7], applied[8], applied[9], applied[10] = 10.0, -10.0, -10.0, -10.0
    rec = PlantSimulator(SimulatorConfig.from_config()).run(np.array(applied))
    got = np.array([h.truth[k * 1_000_000][:5] for k in range(n)])
    np.testing.assert_array_equal(got, rec.truth)
    # logged once per burst: NaN + Inf are one burst, +-50 V another, the two malformed a third
    log = capfd.readouterr().err
    assert log.count("rejected non-finite command") == 1
    assert log.count("clamped to") == 1
    assert log.count("command without effort") == 1
    assert "2 non-finite command(s) in the last burst" in log


def test_lockstep_republishes_a_sample_whose_command_is_missing() -> None:
    with graph(None) as (_plant, h, ex):
        assert spin_until(ex, lambda: h.truth_count >= 4, 5.0)  # 0.05 s timeout: sample 0 again and again
        assert set(h.truth) == {0}
        assert spin_until(ex, lambda: bool(h.diag) and int(h.diag[-1]["republishes"]) >= 3, 3.0)
        assert h.diag[-1]["step_index"] == "0"
        h.cmd.publish(command(0, 1.0))  # the answer arrives: the plant moves on
        assert spin_until(ex, lambda: 1_000_000 in h.truth, 3.0)


def test_realtime_publishes_at_about_one_kilohertz_with_zoh() -> None:
    first: list[int] = []

    def once(k: int) -> list[JointState]:
        if first:
            return []
        first.append(k)
        return [command(k, 3.0)]

    # One command held for 0.6 s: only without the 50 ms command watchdog (test_plant_safety.py covers it).
    with graph(once, light=True, clock_mode="realtime", **{"watchdog.command_timeout": 5.0}) as (plant, h, ex):
        assert spin_until(ex, lambda: h.truth_count > 0, 30.0)  # generous: only a failing run waits this long
        assert spin_until(ex, lambda: not plant.in_hold, 30.0)  # the answer arrived (late on a starved machine)
        n0, k0 = h.truth_count, plant._sim.k
        spin_until(ex, lambda: False, 0.6)
        # Sim time follows wall time: the sample due by the plant's own clock now is reached (the timer catches
        # up when a busy CPU made it late) and never passed. Wall-rate bounds would fail on a starved machine.
        due = (time.time_ns() - plant._t0_ns) // 1_000_000
        assert due - k0 >= 590  # the test did wait 0.6 s
        assert spin_until(ex, lambda: plant._sim.k >= due, 30.0), (plant._sim.k, due)
        assert plant._sim.k <= (time.time_ns() - plant._t0_ns) // 1_000_000 + 1
        assert spin_until(ex, lambda: h.truth_count > n0, 30.0)  # it publishes (a starved harness receives late)
        # ... up to the sample due now (the harness may receive late): 0.59 s or more of the held command.
        assert spin_until(ex, lambda: max(h.truth) >= plant._t0_ns + (k0 + 590) * 1_000_000, 30.0)
        n, steps = h.truth_count - n0, plant._sim.k - k0
        assert spin_until(ex, lambda: len(h.diag) >= 2, 30.0)
        diag = plant.diagnostics()
    # A starved process publishes fewer samples than it steps (counted as overruns), never more.
    assert 0 < n <= steps + 1
    stamps = sorted(h.truth)
    assert all((b - a) % 1_000_000 == 0 for a, b in itertools.pairwise(stamps))
    x = np.array([h.truth[s][1] for s in stamps])
    assert x[-1] > x[0] + 0.02  # the single 3 V command is held: the piston keeps extending
    assert int(diag["missed_deadlines"]) > 100 and not h.clock  # no /clock in realtime
    assert int(diag["samples_published"]) + int(diag["overruns"]) == int(diag["step_index"]) + 1


def test_runtime_parameter_changes_are_validated_and_applied() -> None:
    faults = {"faults.names": ["g"], "faults.g.kind": "gain", "faults.g.start": 0.0, "faults.g.value": 1.0}
    with graph(lambda k: [command(k, 0.0)], **faults) as (plant, h, ex):
        bad = plant.set_parameters([Parameter("sensors.position_std", value=-1.0)])[0]
        assert not bad.successful and "sensors.position_std" in bad.reason
        ro = plant.set_parameters([Parameter("seed", value=4)])[0]
        assert not ro.successful
        window = plant.set_parameters([Parameter("faults.g.end", value=-1.0)])[0]
        assert not window.successful and "faults.g.end" in window.reason
        ok = plant.set_parameters([Parameter("faults.g.value", value=0.0)])[0]
        assert ok.successful
        k_set = plant._sim.k  # samples measured after the set read 0
        assert spin_until(ex, lambda: len([s for s in h.position if s > (k_set + 2) * 1_000_000]) > 20, 10.0)
    late = [y for s, y in h.position.items() if s > (k_set + 2) * 1_000_000]
    assert late and all(y == 0.0 for y in late)


def test_unknown_fault_key_is_rejected_by_name() -> None:
    with private_context() as ctx:
        bad = {"faults.names": ["g"], "faults.g.kind": "gain", "faults.g.start": 1.0, "faults.g.valeu": 0.0}
        with pytest.raises(FaultSpecError, match="'valeu' \\(did you mean 'value'\\?\\)"):
            PlantSimNode(context=ctx, parameter_overrides=[Parameter(k, value=v) for k, v in bad.items()])


def test_misspelt_parameter_gets_a_suggestion() -> None:
    with private_context() as ctx, pytest.raises(ParameterError, match=r"did you mean 'sensors\.position_std'"):
        PlantSimNode(context=ctx, parameter_overrides=[Parameter("sensors.postion_std", value=0.01)])


def test_params_file_with_flattened_faults(tmp_path: Path) -> None:
    f = tmp_path / "faults.yaml"
    f.write_text(
        "/**/plant_sim:\n  ros__parameters:\n    republish_timeout: 0.05\n    faults:\n      names: [deg]\n"
        "      deg: {kind: gain, sensor: position, start: 0.02, end: .inf, value: 0.7}\n"
    )
    with private_context() as ctx:
        plant = PlantSimNode(
            context=ctx, cli_args=["--ros-args", "--params-file", str(f), "-p", "sources.controller:=harness"]
        )
        assert plant.get_parameter("faults.deg.end").value == math.inf
        tester = Node("harness", context=ctx)
        h = Harness(tester, lambda k: [command(k, 1.0)])
        ex = make_executor(ctx)
        ex.add_node(plant)
        ex.add_node(tester)
        assert spin_until(ex, lambda: len(h.truth) > 60, 10.0)
        ex.shutdown()
        plant.destroy_node()
        tester.destroy_node()
    # gain 0.7 from 20 ms: y = 0.7 y_h, and the truth's injected value is y - y_h = -(0.3 / 0.7) y
    for s, y in h.position.items():
        fault = h.truth[s][5]
        if s < 20_000_000:
            assert fault == 0.0
        else:
            assert fault == pytest.approx(-0.3 / 0.7 * y, rel=1e-9, abs=1e-15)


def test_empty_fault_list_in_a_params_file(tmp_path: Path) -> None:
    f = tmp_path / "none.yaml"
    f.write_text("plant_sim:\n  ros__parameters:\n    faults:\n      names: []\n")
    with private_context() as ctx:
        plant = PlantSimNode(context=ctx, cli_args=["--ros-args", "--params-file", str(f)])
        assert plant._sim.faults == ()
        plant.destroy_node()


def test_executable_exits_2_naming_a_bad_parameter() -> None:
    exe = Path(sys.executable).with_name("plant_sim")
    env = {**os.environ, "ROS_DOMAIN_ID": "77", "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST"}
    args = ["--ros-args", "-p", "sensors.position_std:=-0.5"]
    proc = subprocess.run([str(exe), *args], capture_output=True, text=True, timeout=60, env=env, check=False)
    assert proc.returncode == 2
    assert "sensors.position_std" in proc.stderr
