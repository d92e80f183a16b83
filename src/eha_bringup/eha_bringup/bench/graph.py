"""`eha bench graph`: lockstep control cycles per wall second of the ring, against its ceiling.

Measured in one run, on this machine's load: the real four-node graph as 4 processes and composed (one
process, one executor), and the same message set passed by trivial nodes doing no math
(eha_bringup.bench.null_nodes) in both layouts: the ceiling the middleware and rclpy allow. Then the
real graph in realtime mode: period jitter of the plant's samples at a subscriber and the share of
cycles whose command missed its deadline (the plant's own count). No recorder runs during the bench.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np


def add_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--steps", type=int, default=3000, help="lockstep cycles per measurement (default 3000)")
    p.add_argument("--realtime-seconds", type=float, default=5.0, help="length of the realtime run (default 5 s)")
    p.add_argument("--skip-realtime", action="store_true", help="lockstep figures only")


def _argv_real(params_file: Path, composed: bool) -> dict[str, list[str]]:
    from eha_bringup.graph.launcher import EXECUTABLES, find_executable

    if composed:
        return {
            "composed": [
                sys.executable,
                "-m",
                "eha_bringup.graph.composed",
                "--ros-args",
                "--params-file",
                str(params_file),
            ]
        }
    return {
        n: [str(find_executable(pkg, exe)), "--ros-args", "--params-file", str(params_file)]
        for n, (pkg, exe) in EXECUTABLES.items()
    }


def _argv_null(composed: bool) -> dict[str, list[str]]:
    from eha_bringup.bench.null_nodes import NODES

    names = ["composed"] if composed else list(NODES)
    return {n: [sys.executable, "-m", "eha_bringup.bench.null_nodes", n] for n in names}


def _measure(argvs: dict[str, list[str]], steps: int, env: dict[str, str], realtime_s: float = 0.0) -> dict[str, Any]:
    """Start the processes, start the plant, time `steps` cycles (lockstep) or `realtime_s` s (realtime)."""
    import rclpy
    from diagnostic_msgs.msg import DiagnosticArray
    from rclpy.context import Context
    from rclpy.experimental import EventsExecutor
    from rclpy.signals import SignalHandlerOptions
    from sensor_msgs.msg import JointState
    from std_srvs.srv import Trigger

    from eha_bringup.graph.launcher import GraphLauncher, NodeProcess
    from eha_common import topics

    log_dir = Path(tempfile.mkdtemp(prefix="eha-bench-graph-"))
    launcher = GraphLauncher(log_dir / "unused.yaml", log_dir, env, nodes=())
    for name, argv in argvs.items():
        launcher.processes[name] = NodeProcess(name, argv, log_dir / f"{name}.log")
    ctx = Context()
    rclpy.init(context=ctx, domain_id=int(env["ROS_DOMAIN_ID"]), signal_handler_options=SignalHandlerOptions.NO)
    node = rclpy.create_node("eha_bench_graph", context=ctx, start_parameter_services=False)
    ex = EventsExecutor(context=ctx)
    ex.add_node(node)
    last = [-1]
    arrivals: list[float] = []
    plant_diag: dict[str, str] = {}

    def on_cmd(m: JointState) -> None:
        last[0] = max(last[0], m.header.stamp.sec * 1_000_000_000 + m.header.stamp.nanosec)

    def on_truth(_m: JointState) -> None:
        arrivals.append(time.perf_counter())

    def on_diag(m: DiagnosticArray) -> None:
        for st in m.status:
            if st.name.startswith("plant_sim"):
                plant_diag.update({kv.key: kv.value for kv in st.values})

    node.create_subscription(JointState, topics.COMMAND, on_cmd, topics.RELIABLE_QOS)
    if realtime_s:
        node.create_subscription(JointState, topics.TRUTH, on_truth, topics.RELIABLE_QOS)
        node.create_subscription(DiagnosticArray, topics.DIAGNOSTICS, on_diag, topics.RELIABLE_QOS)
    client = node.create_client(Trigger, "/plant_sim/start")
    need = {topics.POSITION: 2, topics.COMMAND: 3, topics.ESTIMATE: 1, topics.FAULT_ESTIMATE: 1, topics.FEEDBACK: 1}
    out: dict[str, Any] = {}
    launcher.start()
    try:
        deadline = time.monotonic() + 60.0
        while time.monotonic() < deadline:
            ex.spin_once(timeout_sec=0.02)
            if client.service_is_ready() and all(node.count_subscribers(t) >= n for t, n in need.items()):
                break
        settle = time.monotonic() + 0.3
        while time.monotonic() < settle:
            ex.spin_once(timeout_sec=0.02)
        fut = client.call_async(Trigger.Request())
        t0 = time.perf_counter()
        if realtime_s:
            end = t0 + realtime_s
            while time.perf_counter() < end:
                ex.spin_once(timeout_sec=0.005)
            time.sleep(0.25)  # let the plant's 10 Hz diagnostics report the end state
            for _ in range(20):
                ex.spin_once(timeout_sec=0.02)
            period = np.diff(np.array(arrivals)) if len(arrivals) > 2 else np.zeros(0)
            jitter = np.abs(period - 1e-3)
            steps_done = int(plant_diag.get("step_index", "0") or 0)
            missed = int(plant_diag.get("missed_deadlines", "0") or 0)
            out = {
                "samples_received": len(arrivals),
                "jitter_p50_ms": float(np.percentile(jitter, 50) * 1e3) if jitter.size else None,
                "jitter_p99_ms": float(np.percentile(jitter, 99) * 1e3) if jitter.size else None,
                "missed_share": missed / steps_done if steps_done else None,
                "plant_steps": steps_done,
                "plant_overruns": int(plant_diag.get("overruns", "0") or 0),
            }
        else:
            target = steps * 1_000_000
            deadline = time.monotonic() + max(120.0, steps / 50.0)
            while last[0] < target and time.monotonic() < deadline and not launcher.dead():
                ex.spin_once(timeout_sec=0.01)
            wall = time.perf_counter() - t0
            done = max(last[0], 0) // 1_000_000
            out = {"cycles": int(done), "wall_s": wall, "cycles_per_s": done / wall if wall > 0 else 0.0}
        del fut
    finally:
        launcher.stop()
        node.destroy_node()
        ex.shutdown()
        rclpy.try_shutdown(context=ctx)
    return out


def run(args: argparse.Namespace) -> dict[str, Any]:
    from eha_bringup.graph.run import apply_dds_profile, graph_env
    from eha_bringup.scenario.definition import graph_params, load_scenario, write_params_file
    from eha_common.testing import random_domain_id

    apply_dds_profile()
    env = graph_env(random_domain_id())
    scenario = load_scenario("additive_sine")
    steps = int(args.steps)
    result: dict[str, Any] = {"steps": steps}
    with tempfile.TemporaryDirectory(prefix="eha-bench-") as tmp:
        for mode in ("lockstep", "realtime"):
            duration = steps * 1e-3 if mode == "lockstep" else float(args.realtime_seconds) + 5.0
            params = graph_params(scenario, "ftc_on", mode, duration, None)
            write_params_file(params, Path(tmp) / f"{mode}.yaml")
        lock = Path(tmp) / "lockstep.yaml"
        for label, argvs in (
            ("four_process", _argv_real(lock, False)),
            ("composed", _argv_real(lock, True)),
            ("ceiling_four_process", _argv_null(False)),
            ("ceiling_composed", _argv_null(True)),
        ):
            m = _measure(argvs, steps, env)
            result[f"{label}_cycles_per_s"] = round(m["cycles_per_s"], 1)
            if m["cycles"] < steps:
                result[f"{label}_incomplete_cycles"] = m["cycles"]
        for layout in ("four_process", "composed"):
            ceiling = result[f"ceiling_{layout}_cycles_per_s"]
            result[f"{layout}_ratio_to_ceiling"] = (
                round(result[f"{layout}_cycles_per_s"] / ceiling, 3) if ceiling else None
            )
        if not args.skip_realtime:
            rt = _measure(_argv_real(Path(tmp) / "realtime.yaml", False), 0, env, float(args.realtime_seconds))
            result.update({f"realtime_{k}": (round(v, 4) if isinstance(v, float) else v) for k, v in rt.items()})
    result["targets"] = {
        "composed_cycles_per_s": ">= 2000",
        "four_process_cycles_per_s": ">= 1000",
        "ratio_to_ceiling": ">= 0.7",
        "realtime_jitter_p99_ms": "<= 0.2",
        "realtime_missed_share": "< 0.001",
    }
    return result
