"""All four eha nodes in one process, connected by an in-process fast path (the rclpy counterpart of composition).

    python -m eha_bringup.graph.composed --ros-args --params-file run.yaml
    python -m eha_bringup.graph.composed --record BAG --custom-data FILE.json --ros-args --params-file run.yaml

Parameters come from the same params file as the separate processes (sections matched by node name).

Data path (docs/performance.md): the nodes' subscriptions to each other are served by direct calls through
`IntraProcessBus` (eha_bringup.graph.intra_process): same message objects, same float64 values, no DDS on
the ring; every topic is still published on DDS when a reader outside the process is matched. With --record
the bag recorder takes the ring's topics from the bus (a tap that encodes each message to CDR as it is
published: nothing can be lost to a history depth) and the rest (/diagnostics, the latched source) over DDS.

One thread runs everything, so no node callback ever runs concurrently with another:
- lockstep: the plant publishes sample k+1 inside the callback of the command answering k; the loop drains
  the bus (the ring turns without the executor) and serves the executor (timers, services) every 2 ms;
- realtime: the plant's tick runs on a loop paced to absolute deadlines t0 + k dt (eha_common.paced_loop,
  SCHED_FIFO where permitted, collector frozen); right after each tick the bus is drained, so the command
  answering sample k is in before the deadline of k+1; the executor is served while waiting;
- the observer publishes sample k's estimate, d^s and flag before its online-estimate and bank step, which
  act on sample k+1 only: the bus runs that step (`IntraProcessBus.defer`) once the ring's messages are
  delivered, i.e. after the command answering k is in (or at the observer's next sample, whichever is first).

The plant (start_mode on_request) is started once the recorder holds every topic, and the process exits 0
when the plant reports `stop_time` reached and the bag is closed. The loop's timing goes into the bag's
metadata (custom_data `eha.loop`, JSON) and onto /diagnostics.
"""

from __future__ import annotations

import argparse
import json
import signal
import sys
import time
from collections.abc import Sequence
from pathlib import Path
from typing import Any

import rclpy
from rclpy.executors import ExternalShutdownException
from rclpy.experimental import EventsExecutor
from rclpy.node import Node

from eha_bringup.graph.intra_process import IntraProcessBus
from eha_common.errors import ConfigFileError, ParameterError
from eha_common.ros_main import EXIT_BAD_PARAMETER

_START_TIMEOUT_S = 60.0
_GRACE_S = 0.3
_LOCKSTEP_SLICE_S = 0.002  # s of ring turns between two executor polls (timers, services) in lockstep
# Executor events served per slice: 1000/s, above the timers' rate (an empty spin_once(0) costs ~60 us here).
_EVENTS_PER_SLICE = 2


def node_factories() -> list[type[Node]]:
    from eha_belbic.controller_node import ControllerNode
    from eha_ftc_switch.switch_node import FtcSwitchNode
    from eha_observer.observer_node import ObserverNode
    from eha_plant_sim.plant_node import PlantSimNode

    # Consumers first, so the plant's first sample finds its subscribers in place.
    return [ControllerNode, FtcSwitchNode, ObserverNode, PlantSimNode]


def _parse(argv: Sequence[str]) -> tuple[argparse.Namespace, list[str]]:
    ros_at = list(argv).index("--ros-args") if "--ros-args" in argv else len(argv)
    p = argparse.ArgumentParser(prog="python -m eha_bringup.graph.composed")
    p.add_argument("--record", type=Path, help="record every topic to this new bag directory")
    p.add_argument("--custom-data", type=Path, help="JSON file of string key/values for the bag metadata")
    args = p.parse_args(list(argv[1:ros_at]))
    return args, [argv[0], *argv[ros_at:]]


def type_name(msg_type: Any) -> str:
    """'sensor_msgs/msg/JointState' of a generated message class."""
    return f"{msg_type.__module__.split('.')[0]}/msg/{msg_type.__name__}"


def local_topics(nodes: Sequence[Node]) -> dict[str, tuple[str, Any]]:
    """topic -> (type, offered QoS) of every /eha topic and /clock published by `nodes` (the bus' topics)."""
    out: dict[str, tuple[str, Any]] = {}
    for node in nodes:
        for pub in node.publishers:
            if IntraProcessBus.taps_wanted(pub.topic_name):
                out.setdefault(pub.topic_name, (type_name(pub.msg_type), pub.qos_profile))
    return out


def warm_up_kernels() -> None:
    """Load the plant's, the observer's and its isolation bank's numba kernels in this process now (from the
    on-disk cache): the first call of each otherwise takes ~30-50 ms inside the loop (a burst of missed deadlines
    at the start)."""
    import numpy as np

    from eha_observer.config import ObserverConfig
    from eha_observer.detector import FaultDetector
    from eha_observer.ekbuio import Ekbuio
    from eha_observer.isolation import IsolatingObserver, SensorIsolator
    from eha_observer.supervisor import SupervisedObserver
    from eha_plant_sim.config import PlantParams
    from eha_plant_sim.simulator import PlantSimulator, SimulatorConfig

    sim = PlantSimulator(SimulatorConfig.from_config())
    obs = Ekbuio(ObserverConfig.from_config(), PlantParams.from_config())
    fdi = IsolatingObserver(SupervisedObserver(obs, FaultDetector()), SensorIsolator())  # and the isolation bank
    for _ in range(3):
        s = sim.measure()
        fdi.process(np.array([s.position, s.p1, s.p_head, s.p_rod]), np.ones(4, dtype=np.bool_), 0.5)
        sim.step(0.5)


def run_lockstep(executor: Any, bus: IntraProcessBus, plant: Any) -> None:
    """Turn the ring through the bus until the plant is finished; serve the executor every slice."""
    while rclpy.ok() and not plant.finished:
        n = bus.drain(_LOCKSTEP_SLICE_S)
        bus.drain_taps()
        if not n:
            executor.spin_once(timeout_sec=0.01)
            continue
        # spin_once serves ONE event; the nodes' timers (the observer's 1 ms poll, 10 Hz diagnostics, ...) make
        # more than one per slice, and a backlog would delay the diagnostics the runner follows without bound.
        for _ in range(_EVENTS_PER_SLICE):
            executor.spin_once(timeout_sec=0.0)


def realtime_loop(executor: Any, bus: IntraProcessBus, plant: Any) -> Any:
    """The plant's tick on a paced loop, the ring drained through the bus right after each tick (prepared:
    call before the plant starts)."""
    from eha_common.paced_loop import SPIN_MIN_S, PacedLoop

    # The ring runs through the bus (after_tick), not the executor: the executor's timers and services may wait
    # for room in the period (spin_min_s) instead of making the next tick late, and a tick that overran is
    # followed at once by the next one, late, which finds its command in (run_late): no sample is lost to it.
    loop = PacedLoop(
        executor,
        plant,
        plant.take_tick(),
        plant.sample_period_ns,
        after_tick=bus.drain,
        background=bus.drain_taps,
        spin_min_s=SPIN_MIN_S,
        run_late=True,
    )
    loop.prepare()
    return loop


def run_realtime(executor: Any, bus: IntraProcessBus, plant: Any, loop: Any) -> dict[str, float]:
    while rclpy.ok() and not plant.started:
        executor.spin_once(timeout_sec=0.01)
    bus.drain()  # sample 0 (published by the start)
    summary: dict[str, float] = loop.run(
        plant.sample_epoch_ns, plant.step_index + 1, lambda: plant.finished or not rclpy.ok()
    )
    return summary


def main(argv: Sequence[str] | None = None) -> int:
    args, ros_argv = _parse(list(argv) if argv is not None else sys.argv)
    rclpy.init(args=ros_argv)
    nodes: list[Node] = []
    recorder = None
    code = 0
    loop_summary: dict[str, Any] = {}
    try:
        executor = EventsExecutor()
        for factory in node_factories():
            node = factory()
            nodes.append(node)
            executor.add_node(node)
        plant: Any = nodes[-1]
        bus = IntraProcessBus()
        wired = bus.connect(nodes)
        for node in nodes:  # work nothing on the ring waits for runs once the ring's messages are delivered
            set_deferral = getattr(node, "set_deferral", None)
            if set_deferral is not None:
                set_deferral(bus.defer)
        warm_up_kernels()
        loop = None if plant.lockstep else realtime_loop(executor, bus, plant)
        if args.record is not None:
            from eha_bringup.graph.run import expected_topics
            from eha_bringup.recording.recorder import BagRecorder

            custom = json.loads(args.custom_data.read_text()) if args.custom_data else {}
            recorder = BagRecorder(
                args.record, custom_data=custom, local_topics=local_topics(nodes), writer_process=True
            )
            bus.taps.append(recorder.local_tap())
            executor.add_node(recorder.node)
            want = set(expected_topics())
            deadline = time.monotonic() + _START_TIMEOUT_S
            while rclpy.ok() and not want <= set(recorder.topics) and time.monotonic() < deadline:
                executor.spin_once(timeout_sec=0.02)
                recorder.discover()
            plant.start()
        loop_summary["bus_routes"] = wired.routes
        t0 = time.monotonic()
        if plant.lockstep:
            run_lockstep(executor, bus, plant)
        else:
            loop_summary.update(run_realtime(executor, bus, plant, loop))
        loop_summary["loop_wall_s"] = time.monotonic() - t0  # from the start to the last sample answered
        loop_summary["sim_time_s"] = plant.step_index * plant.sample_period_ns / 1e9
        loop_summary["bus"] = bus.stats()
        loop_summary["taps_forced"] = bus.taps_forced
        done_at = time.monotonic()
        while rclpy.ok() and time.monotonic() - done_at < _GRACE_S:
            bus.drain()
            bus.drain_taps()
            executor.spin_once(timeout_sec=0.02)
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except (ParameterError, ConfigFileError) as exc:
        print(f"[FATAL] {exc}", file=sys.stderr, flush=True)
        code = EXIT_BAD_PARAMETER
    finally:
        if loop_summary:
            print(f"composed loop: {json.dumps(loop_summary)}", flush=True)
        if recorder is not None:
            signal.signal(signal.SIGINT, signal.SIG_IGN)  # a second Ctrl-C must not cut the bag's close short
            signal.signal(signal.SIGTERM, signal.SIG_IGN)
            recorder.set_custom_data("eha.loop", json.dumps(loop_summary))
            summary = recorder.close()  # complete, readable bag whatever ended the run
            recorder.destroy()
            print(f"recorded {summary.written} messages to {summary.path}", flush=True)
        for node in reversed(nodes):
            node.destroy_node()
        rclpy.try_shutdown()
    return code


if __name__ == "__main__":
    sys.exit(main())
