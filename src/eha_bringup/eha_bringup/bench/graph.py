"""`eha bench graph`: the ROS 2 loop's speed and timing, against the middleware's ceiling measured in the same run.

Lockstep (no recorder): control cycles per wall second of the real four-node graph as 4 processes and
composed (one process, in-process bus), of the null nodes passing the same message set (no math), and of
the minimal ring (4 trivial nodes, ONE reused JointState per hop: the middleware's ceiling), in both layouts.
The rate is the steady one, read from the plant's own /diagnostics (step_index against the time each
report is received): the bench subscribes to nothing on the ring (a reader of /eha/command in another
process would make the composed graph serialise and send every command over DDS, which `eha run` does
not: ~25 % of its cycles, measured), and start-up and the last partial report are left out.

Realtime (recorder on, as `eha run --mode realtime`, additive_sine ftc_on, `--duration` s at 1 kHz): the real
graph composed and as 4 processes, read back from each run's bag:
    missed_share       the plant's missed deadlines / steps (no command answering sample k at the tick of k+1)
    jitter_p99_ms      p99 period jitter |s_k - s_{k-1} - dt| of the plant's tick starts (its paced loop's
                       own measurement, 'paced loop: <node>' on /diagnostics)
    recorder_lost_samples  samples the plant published (its samples_published) with no truth message in the bag
    complete_share     samples 0..K (K the last recorded) with position, 3 pressures, the command and the truth
                       all in the bag (an overrunning tick publishes only the newest of the samples it steps)
and the minimal ring in realtime (ring_plant on the same paced loop): its missed share is what the
middleware alone allows; and `cpu_noise_*` (eha_bringup.bench.cpu_noise): a 1 kHz loop of pure Python
whose work per tick is the composed run's measured median, no ROS: what the machine alone allows that
work. The machine is shared: compare figures as ratios within one run.
"""

from __future__ import annotations

import argparse
import sys
import tempfile
import time
from pathlib import Path
from typing import Any


def add_arguments(p: argparse.ArgumentParser) -> None:
    # 10 000: a window of ~4 s composed, ~18 s as 4 processes; with 3000 (~1.2 s composed) one slow second of
    # this shared machine moved the composed figure from ~2600 to ~1700.
    p.add_argument("--steps", type=int, default=10_000, help="lockstep cycles per measurement (default 10000)")
    p.add_argument(
        "--duration", type=float, default=60.0, help="length of each realtime run in s (default 60, the target's)"
    )
    p.add_argument("--realtime-seconds", type=float, default=None, help=argparse.SUPPRESS)  # old name of --duration
    p.add_argument("--skip-realtime", action="store_true", help="lockstep figures only")
    p.add_argument("--skip-lockstep", action="store_true", help="realtime figures only")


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


def _argv_null(composed: bool, ring: bool = False, realtime: bool = False) -> dict[str, list[str]]:
    from eha_bringup.bench.null_nodes import NODES, RING_NODES

    table = RING_NODES if ring else NODES
    names = [("ring_composed" if ring else "composed")] if composed else list(table)
    tail = ["--realtime"] if realtime else []
    return {n: [sys.executable, "-m", "eha_bringup.bench.null_nodes", n, *tail] for n in names}


def _measure(argvs: dict[str, list[str]], steps: int, env: dict[str, str], realtime_s: float = 0.0) -> dict[str, Any]:
    """Start the processes, start the plant, time `steps` cycles (lockstep) or run `realtime_s` s (realtime:
    the plant's step_index / missed_deadlines from its /diagnostics)."""
    import rclpy
    from diagnostic_msgs.msg import DiagnosticArray
    from rclpy.context import Context
    from rclpy.experimental import EventsExecutor
    from rclpy.signals import SignalHandlerOptions
    from std_srvs.srv import Trigger

    from eha_bringup.graph.launcher import GraphLauncher, NodeProcess
    from eha_common import topics
    from eha_common.paced_loop import LOOP_STATUS_PREFIX

    log_dir = Path(tempfile.mkdtemp(prefix="eha-bench-graph-"))
    launcher = GraphLauncher(log_dir / "unused.yaml", log_dir, env, nodes=())
    for name, argv in argvs.items():
        launcher.processes[name] = NodeProcess(name, argv, log_dir / f"{name}.log")
    ctx = Context()
    rclpy.init(context=ctx, domain_id=int(env["ROS_DOMAIN_ID"]), signal_handler_options=SignalHandlerOptions.NO)
    node = rclpy.create_node("eha_bench_graph", context=ctx, start_parameter_services=False)
    ex = EventsExecutor(context=ctx)
    ex.add_node(node)
    plant_diag: dict[str, str] = {}
    loop_diag: dict[str, str] = {}

    def on_diag(m: DiagnosticArray) -> None:
        for st in m.status:
            if st.name == f"{LOOP_STATUS_PREFIX}plant_sim":
                loop_diag.update({kv.key: kv.value for kv in st.values})
            elif st.name.startswith("plant_sim"):
                plant_diag.update({kv.key: kv.value for kv in st.values})

    def on_step_report(m: DiagnosticArray) -> None:  # lockstep: (reception time, step_index)
        # Reception, not publication time: the EventsExecutor refuses callbacks that take message_info. This
        # process does nothing else, so a report is taken within ~0.1 ms of its arrival.
        now = time.time_ns()
        for st in m.status:
            if st.name.startswith("plant_sim") and not st.name.startswith(LOOP_STATUS_PREFIX):
                for kv in st.values:
                    if kv.key == "step_index":
                        reports.append((now, int(kv.value)))

    reports: list[tuple[int, int]] = []
    if realtime_s:
        node.create_subscription(DiagnosticArray, topics.DIAGNOSTICS, on_diag, topics.RELIABLE_QOS)
    else:
        node.create_subscription(DiagnosticArray, topics.DIAGNOSTICS, on_step_report, topics.RELIABLE_QOS)
    client = node.create_client(Trigger, "/plant_sim/start")
    out: dict[str, Any] = {}
    launcher.start()
    try:
        deadline = time.monotonic() + 120.0
        need = {topics.POSITION: 1, topics.ESTIMATE: 1, topics.FEEDBACK: 1, topics.COMMAND: 1}  # every hop's reader
        while time.monotonic() < deadline:
            ex.spin_once(timeout_sec=0.02)
            if client.service_is_ready() and all(node.count_subscribers(t) >= n for t, n in need.items()):
                break
        settle = time.monotonic() + 1.0
        while time.monotonic() < settle:
            ex.spin_once(timeout_sec=0.02)
        fut = client.call_async(Trigger.Request())
        t0 = time.perf_counter()
        if realtime_s:
            end = t0 + realtime_s
            while time.perf_counter() < end:
                ex.spin_once(timeout_sec=0.02)
            steps_done = int(plant_diag.get("step_index", "0") or 0)
            missed = int(plant_diag.get("missed_deadlines", "0") or 0)
            out = {
                "missed_share": missed / steps_done if steps_done else None,
                "steps": steps_done,
                "jitter_p99_ms": float(loop_diag["jitter_p99_ms"]) if "jitter_p99_ms" in loop_diag else None,
            }
        else:
            deadline = time.monotonic() + max(120.0, steps / 50.0)
            while not (reports and reports[-1][1] >= steps) and time.monotonic() < deadline and not launcher.dead():
                ex.spin_once(timeout_sec=0.01)
            done = max((r[1] for r in reports), default=0)
            rate = steady_rate(reports, steps)
            out = {"cycles": int(done), "wall_s": time.perf_counter() - t0, "cycles_per_s": rate or 0.0}
        del fut
    finally:
        launcher.stop()
        node.destroy_node()
        ex.shutdown()
        rclpy.try_shutdown(context=ctx)
    return out


def steady_rate(reports: list[tuple[int, int]], steps: int) -> float | None:
    """Steps per second between the first and the last step report of the running loop.

    `reports`: (time ns, step_index) of the plant's /diagnostics, in arrival order. Kept: the
    reports after the first step (0 < step_index) and before the last one (step_index < steps: the report
    that saw the end may include idle time after it). None with fewer than two such reports.

    >>> steady_rate([(0, 0), (100_000_000, 150), (200_000_000, 350), (300_000_000, 550), (400_000_000, 600)], 600)
    2000.0
    """
    run = sorted((t, k) for t, k in reports if 0 < k < steps)
    if len(run) < 2 or run[-1][0] <= run[0][0]:
        return None
    return (run[-1][1] - run[0][1]) / ((run[-1][0] - run[0][0]) / 1e9)


def bag_figures(bag: Path) -> dict[str, Any]:
    """Realtime figures of a recorded run: the plant's last diagnostics and paced-loop timing, completeness."""
    import numpy as np

    from eha_bringup.bag.reader import BagDataError, open_bag, read_recording
    from eha_common import topics
    from eha_common.paced_loop import LOOP_STATUS_PREFIX

    try:
        rec = read_recording(bag, require_truth=True)
    except BagDataError:  # e.g. samples further apart than 1 ms (a loop that fell behind): count per topic
        span, complete_n, truth_n = _counts(bag)
    else:
        complete = rec.valid.all(axis=1) & ~np.isnan(rec.command)
        if rec.truth_known is not None:
            complete &= rec.truth_known
        stamps = rec.stamp_ns
        span = int((stamps[-1] - stamps[0]) // 1_000_000) + 1 if stamps.size else 0
        truth_n = int(rec.truth_known.sum()) if rec.truth_known is not None else 0
        complete_n = int(complete.sum())
    plant: dict[str, str] = {}
    loop: dict[str, str] = {}
    from diagnostic_msgs.msg import DiagnosticArray
    from rclpy.serialization import deserialize_message

    with open_bag(bag) as b:
        for raw in b.batches({topics.DIAGNOSTICS}):
            for i in range(len(raw)):
                msg = deserialize_message(raw.payload(i), DiagnosticArray)
                for st in msg.status:
                    if st.name == f"{LOOP_STATUS_PREFIX}plant_sim":
                        loop = {kv.key: kv.value for kv in st.values}
                    elif st.name.startswith("plant_sim"):
                        plant = {kv.key: kv.value for kv in st.values}
    steps = int(plant.get("step_index", "0") or 0)
    missed = int(plant.get("missed_deadlines", "0") or 0)
    published = int(plant.get("samples_published", "0") or 0)
    return {
        "samples": span,
        "complete_share": complete_n / span if span else 0.0,
        # published by the plant but not in the bag (samples an overrunning tick never published are not lost)
        "recorder_lost_samples": max(published - truth_n, 0),
        "missed_share": missed / steps if steps else None,
        "watchdog_trips": int(plant.get("watchdog_trips", "0") or 0),
        "overruns": int(plant.get("overruns", "0") or 0),
        "jitter_p99_ms": float(loop["jitter_p99_ms"]) if "jitter_p99_ms" in loop else None,
        "lateness_p99_ms": float(loop["lateness_p99_ms"]) if "lateness_p99_ms" in loop else None,
        "work_p50_ms": float(loop["work_p50_ms"]) if "work_p50_ms" in loop else None,
        "work_p99_ms": float(loop["work_p99_ms"]) if "work_p99_ms" in loop else None,
        "loop_setup": loop.get("setup", ""),
    }


def _counts(bag: Path) -> tuple[int, int, int]:
    """(samples spanned by the truth stamps at 1 ms, the fewest messages of any sample topic, truth messages)."""
    from eha_bringup.bag import cdr
    from eha_bringup.bag.reader import open_bag
    from eha_common import topics

    want = {topics.TRUTH, topics.POSITION, *topics.PRESSURES, topics.COMMAND}
    counts: dict[str, int] = dict.fromkeys(want, 0)
    stamps: list[int] = []
    with open_bag(bag) as b:
        for raw in b.batches(want):
            counts[raw.topic] += len(raw)
            if raw.topic == topics.TRUTH:
                stamps += [cdr.decode_leading_time(raw.payload(i)) for i in range(len(raw))]
    span = (max(stamps) - min(stamps)) // 1_000_000 + 1 if stamps else 0
    return int(span), min(counts.values()), counts[topics.TRUTH]


def _realtime_run(composed: bool, duration: float, tmp: Path, domain: int) -> dict[str, Any]:
    from eha_bringup.graph.run import run_graph
    from eha_bringup.scenario.definition import load_scenario

    bag = tmp / f"rt_{'composed' if composed else 'four_process'}"
    res = run_graph(
        load_scenario("additive_sine"),
        "ftc_on",
        bag,
        mode="realtime",
        composed=composed,
        duration=duration,
        domain_id=domain,
    )
    out = bag_figures(bag) if (bag / "metadata.yaml").is_file() else {}
    out["ok"] = res.ok
    return out


def _r(v: Any, digits: int = 4) -> Any:
    return round(v, digits) if isinstance(v, float) else v


def run(args: argparse.Namespace) -> dict[str, Any]:
    from eha_bringup.graph.run import apply_dds_profile, graph_env
    from eha_bringup.scenario.definition import graph_params, load_scenario, write_params_file
    from eha_common.testing import random_domain_id

    apply_dds_profile()
    domain = random_domain_id()
    env = graph_env(domain)
    scenario = load_scenario("additive_sine")
    steps = int(args.steps)
    duration = float(args.realtime_seconds if args.realtime_seconds is not None else args.duration)
    result: dict[str, Any] = {"steps": steps, "realtime_duration_s": duration}
    with tempfile.TemporaryDirectory(prefix="eha-bench-") as tmp:
        lock = write_params_file(
            graph_params(scenario, "ftc_on", "lockstep", steps * 1e-3, None), Path(tmp) / "lockstep.yaml"
        )
        if not args.skip_lockstep:
            for label, argvs in (
                ("lockstep_four_process", _argv_real(lock, False)),
                ("lockstep_composed", _argv_real(lock, True)),
                ("null_nodes_four_process", _argv_null(False)),
                ("null_nodes_composed", _argv_null(True)),
                ("minimal_ring_four_process", _argv_null(False, ring=True)),
                ("minimal_ring_composed", _argv_null(True, ring=True)),
            ):
                m = _measure(argvs, steps, env)
                result[f"{label}_cycles_per_s"] = round(m["cycles_per_s"], 1)
                if m["cycles"] < steps:
                    result[f"{label}_incomplete_cycles"] = m["cycles"]
            for layout in ("four_process", "composed"):
                ring = result[f"minimal_ring_{layout}_cycles_per_s"]
                real = result[f"lockstep_{layout}_cycles_per_s"]
                result[f"lockstep_{layout}_ratio_to_minimal_ring"] = round(real / ring, 3) if ring else None
        if not args.skip_realtime:
            lost = 0
            for layout, composed in (("composed", True), ("four_process", False)):
                rt = _realtime_run(composed, duration, Path(tmp), domain)
                lost += int(rt.get("recorder_lost_samples", 0) or 0)
                for k, v in rt.items():
                    result[f"realtime_{layout}_{k}"] = _r(v)
            result["recorder_lost_samples"] = lost
            for layout, composed in (("composed", True), ("four_process", False)):
                m = _measure(_argv_null(composed, ring=True, realtime=True), 0, env, min(duration, 20.0))
                for k, v in m.items():
                    result[f"minimal_ring_realtime_{layout}_{k}"] = _r(v)
            work_ms = result.get("realtime_composed_work_p50_ms")
            for k, v in _cpu_noise(work_ms if isinstance(work_ms, float) else 0.5, min(duration, 20.0)).items():
                result[f"cpu_noise_{k}"] = v
    result["targets"] = {
        "lockstep_four_process_cycles_per_s": ">= 800 (>= 0.8 of minimal_ring_four_process)",
        "lockstep_composed_cycles_per_s": ">= 2000",
        "realtime_composed_missed_share": "<= 0.005",
        "realtime_composed_jitter_p99_ms": "<= 1",
        "realtime_four_process_missed_share": "<= 0.02",
        "recorder_lost_samples": "0",
    }
    result["machine_load_1min"] = round(_load(), 2)
    return result


def _cpu_noise(work_ms: float, duration: float) -> dict[str, Any]:
    """The CPU-noise probe (eha_bringup.bench.cpu_noise) in a fresh interpreter: a 1 kHz loop of `work_ms` of
    pure Python per tick on the same pacing, no ROS: what the machine alone misses with that work."""
    import json
    import subprocess

    work_ms = min(max(work_ms, 0.05), 0.95)
    cmd = [sys.executable, "-m", "eha_bringup.bench.cpu_noise", "--work-ms", f"{work_ms:.4f}"]
    out = subprocess.run([*cmd, "--duration", f"{duration:g}"], capture_output=True, text=True, check=False)
    if out.returncode != 0:
        return {"error": out.stderr.strip().splitlines()[-1] if out.stderr.strip() else f"exit {out.returncode}"}
    parsed: dict[str, Any] = json.loads(out.stdout.strip().splitlines()[-1])
    return parsed


def _load() -> float:
    import os

    try:
        return os.getloadavg()[0]
    except OSError:
        return float("nan")
