"""Cost of the input guard per message, one JSON line: `python -m eha_common.guard_bench [N]`.

Times, in one process and one run (ratios and differences, no absolute claims), per serialized JointState:
an unguarded subscription's work (deserialize + no-op callback), the guard's raw path for a sample of the
pinned writer (tag and stamp read from the bytes, stamp gate, deserialize, boundary), a foreign sample
dropped by it, and the writer tag set by a TaggedPublisher. Figures are microseconds per message (best of 5).
"""

from __future__ import annotations

import json
import sys
import time
from typing import Any

from rclpy.serialization import deserialize_message, serialize_message
from sensor_msgs.msg import JointState

from eha_common import topics
from eha_common.input_guard import InputGuard
from eha_common.testing import private_context


def _per_call_us(fn: Any, arg: Any, n: int) -> float:
    best = float("inf")
    for _ in range(5):  # best of 5: the least disturbed by other processes on a shared machine
        t0 = time.perf_counter()
        for _ in range(n):
            fn(arg)
        best = min(best, (time.perf_counter() - t0) / n)
    return best * 1e6


def main(argv: list[str] | None = None) -> int:
    import rclpy

    args = sys.argv[1:] if argv is None else argv
    n = int(args[0]) if args else 20000
    with private_context() as ctx:
        node = rclpy.create_node("guard_bench", context=ctx)
        values = {"stamps.tolerance": 1.0, "sources.plant": "guard_bench"}
        guard = InputGuard(node, values, (topics.POSITION,), dt=1e-3, lockstep=True)
        pub = guard.create_publisher(JointState, topics.POSITION, topics.SENSOR_QOS)
        guard.trust("guard_bench")
        calls = [0]

        def noop(_msg: Any) -> None:
            calls[0] += 1

        on_raw = guard.wrap_raw(JointState, topics.POSITION, noop)
        msg = JointState(name=["piston"], position=[0.1])
        msg.header.stamp.sec = 1
        own = serialize_message(pub.tag(msg))
        on_raw(own)  # pins the writer's tag
        forged_msg = JointState(name=["piston"], position=[0.1])
        forged_msg.header.stamp.sec = 1
        forged_msg.header.frame_id = "#" + "ab" * 16
        forged = serialize_message(forged_msg)

        def plain(data: bytes) -> None:  # what an unguarded subscription does: convert, call
            noop(deserialize_message(data, JointState))

        direct = _per_call_us(plain, own, n)
        guarded = _per_call_us(on_raw, own, n)
        dropped = _per_call_us(on_raw, forged, n)
        tagging = _per_call_us(pub.tag, msg, n)
        assert guard.counters.foreign.get(topics.POSITION, 0) >= n, "the forged samples were dropped"
        node.destroy_node()
    print(
        json.dumps(
            {
                "messages": n,
                "plain_subscription_us": round(direct, 3),
                "guarded_subscription_us": round(guarded, 3),
                "guard_overhead_us": round(guarded - direct, 3),
                "guard_overhead_ratio": round(guarded / direct, 3),
                "foreign_drop_us": round(dropped, 3),
                "publish_tag_us": round(tagging, 3),
            }
        )
    )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
