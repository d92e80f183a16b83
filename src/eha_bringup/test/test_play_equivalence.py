"""Played-back run equivalence: the observer node driven live by `eha play` of a lockstep bag gives the same
d^s, stamp for stamp, as the offline `eha tune` replay of that bag (within 1e-9 m; measured: identical).

The observer node (in this process, on the play process's domain) processes sample k once its four sensor
messages and the command of k-1 are in (lockstep, eha_observer.sample_sync); the player sends sample k's
sensors and command 2 ms apart (rate 0.5). Sensor topics are best effort: the test records which samples
the node processed complete and compares d^s on every stamp up to the first incomplete one (a lost message
changes the filter's state from there on); with nothing lost that is every sample. Whatever was lost, the
node's d^s must equal its core stack's (IsolatingObserver: EKBUIO, online estimate, isolation bank, with the
node's configured parameters) fed the inputs the node processed, on every sample, past the fault. The replay
of `eha tune` runs that same stack (tuning.sweep.Diagnosis), so the bank and the estimate stay on here."""

from __future__ import annotations

import itertools
from pathlib import Path

import numpy as np
import pytest
import rclpy
from rclpy.parameter import Parameter
from sensor_msgs.msg import JointState

from eha_bringup.bag.synthetic import write_closed_loop_bag
from eha_bringup.cli import main
from eha_bringup.graph.testing import eha, ros_env
from eha_common import testing, topics
from eha_observer.adaptation import AdaptationConfig
from eha_observer.config import DetectorConfig, ObserverConfig, load_params
from eha_observer.detector import FaultDetector
from eha_observer.ekbuio import make_observer
from eha_observer.isolation import IsolatingObserver, IsolationConfig, SensorIsolator, make_adapter
from eha_observer.observer_node import ObserverNode
from eha_observer.supervisor import SupervisedObserver
from eha_plant_sim.faults import StepFault

pytestmark = pytest.mark.ros
NS = 1_000_000_000
CAL = 0.5  # s: short start-up calibration so most of the 2.5 s run is the UIO path
N = 2500
FAULT_AT_S = 1.5
PLAYER = "bench_player"  # the player node, named so that the observer can pin it as its source


def stack_d(values: dict, inputs: list) -> np.ndarray:  # type: ignore[type-arg]
    """d^s of the node's core stack (IsolatingObserver: EKBUIO + detector, online estimate, isolation bank)
    fed the inputs (y, valid, voltage, initialise, stamp, hold) of one stretch, as the node's _process feeds it
    (lockstep: a stream starting at stamp 0 takes the configured start-up, any other from the reading)."""
    obs = make_observer(ObserverConfig.from_params(values))
    fdi = IsolatingObserver(
        SupervisedObserver(obs, FaultDetector(DetectorConfig.from_params(values))),
        SensorIsolator(IsolationConfig.from_params(values)),
        make_adapter(AdaptationConfig.from_params(values), obs),
    )
    d = np.full(len(inputs), np.nan)
    for i, (y, v, u, init, stamp, hold) in enumerate(inputs):
        out, _ = fdi.process(y, v, u, init, hold, from_sensor=init and stamp != 0)
        if out.estimate is not None:
            d[i] = out.estimate.sensor_fault
    return d


def test_observer_node_fed_by_play_equals_offline_tune(tmp_path: Path) -> None:
    # No capsys here: rclpy's EventsExecutor needs real file descriptors for stdout / stderr.
    bag = tmp_path / "lockstep"
    write_closed_loop_bag(bag, duration=N / 1000, faults=[StepFault(name="f", start=FAULT_AT_S, value=0.05)], seed=8)
    out = tmp_path / "tune"
    rc = main(
        [
            "tune",
            str(bag),
            "-o",
            str(out),
            "-p",
            f"calibration_time={CAL}",
            "--save-series",
            "--no-plot",
            "--no-progress",
        ]
    )
    assert rc == 0
    series = np.load(out / "series_lockstep.npz")
    offline = dict(zip(series["stamp_ns"].tolist(), series["d_q1_r1"].tolist(), strict=True))

    env = ros_env()
    with testing.private_context(int(env["ROS_DOMAIN_ID"])) as ctx:
        # The observer pins its sources (eha_common.input_guard): on the bench it is told to take the player's.
        node = ObserverNode(
            context=ctx,
            parameter_overrides=[
                Parameter("calibration_time", value=CAL),
                Parameter("sources.plant", value=PLAYER),
                Parameter("sources.controller", value=PLAYER),
            ],
        )
        peer = rclpy.create_node("fault_listener", context=ctx)
        live: dict[int, float] = {}

        def on_fault(m: JointState) -> None:
            live[int(m.header.stamp.sec) * NS + int(m.header.stamp.nanosec)] = float(m.position[0])

        peer.create_subscription(JointState, topics.FAULT_ESTIMATE, on_fault, topics.RELIABLE_QOS)
        processed: list[tuple[int, bool]] = []  # (stamp, complete: all four parts and the real command)
        inputs: list[tuple[np.ndarray, np.ndarray, float, bool]] = []  # what the node fed its observer, per sample
        real_process = node._process

        def spy(a):  # type: ignore[no-untyped-def]
            processed.append((a.stamp_ns, bool(a.valid.all()) and not a.command_missing))
            inputs.append(
                (
                    np.array(a.y, dtype=float),
                    np.array(a.valid, dtype=bool),
                    float(a.voltage),
                    a.initialise,
                    a.stamp_ns,
                    a.hold,
                )
            )
            real_process(a)

        node._process = spy  # type: ignore[method-assign]
        exe = testing.make_executor(ctx)
        exe.add_node(node)
        exe.add_node(peer)
        try:
            # --delay: the player sees the node's readers matched before the node's graph cache knows the player's
            # node name (the discovery info lags the DDS match on a loaded machine); until then the node's input
            # guard cannot attribute the samples and drops them (docs/security.md), and the node would start later.
            play = eha(
                "play",
                str(bag),
                "--rate",
                "0.25",
                "--wait-for-subscribers",
                "20",
                "--delay",
                "1.0",
                "--node-name",
                PLAYER,
                env=env,
            )
            testing.spin_until(exe, lambda: play.p.poll() is not None and len(live) >= len(processed) > 0, 60.0)
            testing.spin_until(exe, lambda: len(live) >= N, 2.0)
            assert play.wait() == 0, play.text()
        finally:
            exe.shutdown()
            node.destroy_node()
            peer.destroy_node()
    assert processed, play.text()
    # Whatever the transport lost or reordered: the node's d^s is the EKBUIO core's fed exactly the inputs the
    # node processed (parts present, the voltage it used), on every processed sample, past the fault.
    stamps = [s for s, _ in processed]
    assert stamps[0] == min(offline), f"the node started at {stamps[0] / NS} s, not at the bag's first sample"
    # A stream restart (a stamp far off the grid: the player re-sent or the node stalled) re-initialises the
    # observer there, with a new calibration: one core run per stretch between (re-)initialisations.
    starts = [i for i, (_, _, _, init, _, _) in enumerate(inputs) if init] + [len(inputs)]
    assert starts[0] == 0
    values = load_params({"calibration_time": CAL})  # the node's parameters: bank and estimate as configured
    parts = []
    for a, b in itertools.pairwise(starts):
        parts.append(stack_d(values, inputs[a:b]))
    core_d = np.concatenate(parts)
    assert stamps == sorted(stamps) and all(s in live for s in stamps), "every processed sample is published"
    np.testing.assert_array_equal(np.array([live[s] for s in stamps]), core_d)
    after = [i for i, s in enumerate(stamps) if s >= FAULT_AT_S * NS]
    assert stamps[-1] >= FAULT_AT_S * NS + 100_000_000 and np.max(np.abs(core_d[after])) > 0.04
    incomplete = [s for s, ok in processed if not ok]
    upto = incomplete[0] if incomplete else max(offline) + 1
    compared = [s for s in live if s < upto]
    print(f"compared {len(compared)} of {N} samples; node sync counters: {node.sync.counters}")
    # ... and the same d^s as `eha tune`'s offline replay of the bag on every stamp up to the first incomplete
    # sample (from there on a lost or late message changed the node's inputs; the comparison above covers the
    # rest of the run, fault included). With nothing lost that is every sample.
    assert compared, f"first incomplete sample at {upto / NS} s"
    diff = max(abs(live[s] - offline[s]) for s in compared)
    assert diff <= 1e-9
    if not incomplete:
        assert max(abs(live[s]) for s in compared if s >= FAULT_AT_S * NS) > 0.04
