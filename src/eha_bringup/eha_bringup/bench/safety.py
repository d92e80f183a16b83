"""`eha bench safety`: how fast the plant's command watchdog puts the plant in its safe state (docs/safety.md).

In-process (default): the realtime plant_sim node and a fake controller answering every sample on one
EventsExecutor; the controller goes silent `--trips` times, and resumes after each trip. Per trip:
    trip_delay_ms      the plant's own figure: last valid command -> first sample stepped in hold
                       (judged at each sample's time; the contract is `watchdog.command_timeout`, 50 ms)
    detection_lag_ms   how late the plant's tick noticed it (wall; a busy CPU delays this, not the hold)
    seen_after_ms      independent: last command published -> the fake controller receives the first
                       truth sample stamped at or after the trip sample (includes transport)
`--graph`: one realtime `eha run` through the four node processes with the controller SIGKILLed at 1.5 s;
reports kill_to_hold_ms (kill -> first held sample, from the bag) and the plant's trip_delay_ms.
Figures are ratios to the contract too (`*_over_timeout`); no pass/fail here.
"""

from __future__ import annotations

import argparse
import statistics
import tempfile
import time
from pathlib import Path
from typing import Any


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--trips", type=int, default=5, help="watchdog trips in-process (default 5)")
    parser.add_argument("--graph", action="store_true", help="also kill the controller of a realtime graph run")


def _in_process(trips: int) -> dict[str, Any]:
    from rclpy.node import Node
    from rclpy.parameter import Parameter
    from sensor_msgs.msg import JointState

    from eha_common import topics
    from eha_common.testing import make_executor, private_context, spin_until
    from eha_plant_sim.plant_node import PlantSimNode

    ns = 1_000_000_000
    delays, lags, seen = [], [], []
    with private_context() as ctx:
        plant = PlantSimNode(context=ctx, parameter_overrides=[Parameter("clock_mode", value="realtime")])
        node = Node("bench_controller", context=ctx)
        pub = node.create_publisher(JointState, topics.COMMAND, topics.RELIABLE_QOS)
        state: dict[str, Any] = {"answer": True, "last_pub": 0.0, "trip": None, "seen": None}

        def on_truth(msg: JointState) -> None:
            s = msg.header.stamp.sec * ns + msg.header.stamp.nanosec
            trip = state["trip"]
            if trip is not None and state["seen"] is None and s >= trip:
                state["seen"] = time.monotonic()
            if state["answer"]:
                c = JointState()
                c.header.stamp = msg.header.stamp
                c.name = [topics.PUMP_MOTOR]
                c.effort = [0.5]
                pub.publish(c)
                state["last_pub"] = time.monotonic()

        node.create_subscription(JointState, topics.TRUTH, on_truth, topics.RELIABLE_QOS)
        ex = make_executor(ctx)
        ex.add_node(plant)
        ex.add_node(node)
        try:
            if not spin_until(ex, lambda: not plant.in_hold, 20.0):
                raise RuntimeError("the plant never left its initial hold")
            for _ in range(trips):
                spin_until(ex, lambda: False, 0.2)
                state["answer"], state["seen"], state["trip"] = False, None, None
                if not spin_until(ex, lambda: plant.in_hold, 5.0):
                    raise RuntimeError("the watchdog did not trip")
                kv = plant.diagnostics()
                state["trip"] = int(kv["watchdog_trip_stamp_ns"])
                spin_until(ex, lambda: state["seen"] is not None, 5.0)
                delays.append(float(kv["watchdog_trip_delay_ms"]))
                lags.append(float(kv["watchdog_detection_lag_ms"]))
                if state["seen"] is not None:
                    seen.append((state["seen"] - state["last_pub"]) * 1e3)
                state["answer"] = True
                spin_until(ex, lambda: not plant.in_hold, 5.0)
            timeout_ms = float(plant.diagnostics()["watchdog_timeout_ms"])
        finally:
            ex.shutdown()
            plant.destroy_node()
            node.destroy_node()
    return {
        "trips": len(delays),
        "timeout_ms": timeout_ms,
        "trip_delay_ms": {"min": min(delays), "median": statistics.median(delays), "max": max(delays)},
        "trip_delay_over_timeout_max": round(max(delays) / timeout_ms, 4),
        "detection_lag_ms": {"median": statistics.median(lags), "max": max(lags)},
        "seen_after_ms": {"median": statistics.median(seen), "max": max(seen)} if seen else None,
    }


def _graph() -> dict[str, Any]:
    from rosbags.highlevel import AnyReader

    from eha_bringup.graph.run import run_graph
    from eha_bringup.scenario.definition import load_scenario

    with tempfile.TemporaryDirectory(prefix="eha-bench-safety-") as tmp:
        bag = Path(tmp) / "kill"
        res = run_graph(
            load_scenario("additive_sine"),
            "ftc_on",
            bag,
            mode="realtime",
            duration=4.0,
            kill_at={"controller": 1.5},
            after_death=1.0,
        )
        kv: dict[str, str] = {}
        t0 = None
        with AnyReader([bag]) as reader:
            for conn, _t, raw in reader.messages():
                msg = reader.deserialize(raw, conn.msgtype)
                if conn.topic == "/eha/truth/state":
                    s = msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec
                    t0 = s if t0 is None else min(t0, s)
                elif conn.topic == "/diagnostics":
                    for st in msg.status:
                        if st.name.startswith("plant_sim"):
                            kv = {v.key: v.value for v in st.values}
    if t0 is None or not kv.get("watchdog_trip_stamp_ns") or res.death_sim_time_s is None:
        return {"graph_error": "no trip recorded", "dead_node": res.dead_node}
    hold_t = (int(kv["watchdog_trip_stamp_ns"]) - t0) / 1e9
    return {
        "graph_kill_at_s": round(res.death_sim_time_s, 4),
        "graph_kill_to_hold_ms": round((hold_t - res.death_sim_time_s) * 1e3, 2),
        "graph_trip_delay_ms": float(kv["watchdog_trip_delay_ms"]),
        "graph_detection_lag_ms": float(kv["watchdog_detection_lag_ms"]),
        "graph_trips": int(kv["watchdog_trips"]),
    }


def run(args: argparse.Namespace) -> dict[str, Any]:
    from eha_bringup.errors import CommandError

    if not 1 <= args.trips <= 100:
        raise CommandError(f"--trips {args.trips} must be in 1..100")
    out = _in_process(args.trips)
    if args.graph:
        out.update(_graph())
    return out
