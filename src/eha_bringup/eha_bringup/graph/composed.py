"""All four eha nodes in one process on one EventsExecutor (the rclpy counterpart of composition).

    python -m eha_bringup.graph.composed --ros-args --params-file run.yaml
    python -m eha_bringup.graph.composed --record BAG --custom-data FILE.json --ros-args --params-file run.yaml

Parameters come from the same params file as the separate processes (sections matched by node name).
With --record the bag recorder runs on the same executor: its callbacks are served in turn with the
ring's, so a fast ring cannot outrun it and lose messages (a recorder in another process can fall more
than a history depth behind). The plant (start_mode on_request) is started once the recorder listens to
every topic, and the process exits 0 when the plant reports `stop_time` reached and the bag is closed.
"""

from __future__ import annotations

import argparse
import json
import signal
import sys
import time
from collections.abc import Sequence
from pathlib import Path

import rclpy
from rclpy.executors import ExternalShutdownException
from rclpy.experimental import EventsExecutor
from rclpy.node import Node

from eha_common.errors import ConfigFileError, ParameterError
from eha_common.ros_main import EXIT_BAD_PARAMETER

_START_TIMEOUT_S = 60.0
_GRACE_S = 0.3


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


def main(argv: Sequence[str] | None = None) -> int:
    args, ros_argv = _parse(list(argv) if argv is not None else sys.argv)
    rclpy.init(args=ros_argv)
    nodes: list[Node] = []
    recorder = None
    code = 0
    try:
        executor = EventsExecutor()
        for factory in node_factories():
            node = factory()
            nodes.append(node)
            executor.add_node(node)
        plant = nodes[-1]
        if args.record is not None:
            from eha_bringup.graph.run import expected_topics
            from eha_bringup.recording.recorder import BagRecorder

            custom = json.loads(args.custom_data.read_text()) if args.custom_data else {}
            recorder = BagRecorder(args.record, custom_data=custom)
            executor.add_node(recorder.node)
            want = set(expected_topics())
            deadline = time.monotonic() + _START_TIMEOUT_S
            while rclpy.ok() and not want <= set(recorder.topics) and time.monotonic() < deadline:
                executor.spin_once(timeout_sec=0.02)
                recorder.discover()
            plant.start()  # type: ignore[attr-defined]
        done_at: float | None = None
        while rclpy.ok():
            executor.spin_once(timeout_sec=0.02 if recorder is not None else 0.1)
            if recorder is not None and plant.finished:  # type: ignore[attr-defined]
                done_at = done_at or time.monotonic()
                if time.monotonic() - done_at > _GRACE_S:
                    break
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except (ParameterError, ConfigFileError) as exc:
        print(f"[FATAL] {exc}", file=sys.stderr, flush=True)
        code = EXIT_BAD_PARAMETER
    finally:
        if recorder is not None:
            signal.signal(signal.SIGINT, signal.SIG_IGN)  # a second Ctrl-C must not cut the bag's close short
            signal.signal(signal.SIGTERM, signal.SIG_IGN)
            summary = recorder.close()  # complete, readable bag whatever ended the run
            recorder.destroy()
            print(f"recorded {summary.written} messages to {summary.path}", flush=True)
        for node in reversed(nodes):
            node.destroy_node()
        rclpy.try_shutdown()
    return code


if __name__ == "__main__":
    sys.exit(main())
