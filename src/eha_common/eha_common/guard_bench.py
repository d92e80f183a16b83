"""Cost of the input guard per message, one JSON line: `python -m eha_common.guard_bench [N]`.

Times, in one process and one run (ratios and differences, no absolute claims), a no-op callback called
directly, through the guard's wrapper (pinned writer tag, stamp gate, boundary), a foreign message dropped
by the guard, and the writer tag set by a TaggedPublisher. Figures are microseconds per message.
"""

from __future__ import annotations

import json
import sys
import time
from typing import Any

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

        wrapped = guard.wrap(topics.POSITION, noop)
        msg = JointState(name=["piston"], position=[0.1])
        msg.header.stamp.sec = 1
        pub.tag(msg)
        wrapped(msg)  # pins the tag
        tag = msg.header.frame_id

        def tagged(m: Any) -> None:
            m.header.frame_id = pub.suffix  # what arrives: the writer's tag
            wrapped(m)

        def reset(m: Any) -> None:
            m.header.frame_id = pub.suffix

        foreign = JointState(name=["piston"], position=[0.1])
        foreign.header.stamp.sec = 1

        def forged(m: Any) -> None:
            m.header.frame_id = "#" + "ab" * 16
            wrapped(m)

        direct = _per_call_us(noop, msg, n)
        base = _per_call_us(reset, msg, n)  # the frame_id assignment alone, subtracted below
        guarded = _per_call_us(tagged, msg, n) - base
        dropped = _per_call_us(forged, foreign, n) - base
        tagging = _per_call_us(pub.tag, msg, n)
        node.destroy_node()
    print(
        json.dumps(
            {
                "messages": n,
                "direct_callback_us": round(direct, 3),
                "guarded_callback_us": round(guarded, 3),
                "guard_overhead_us": round(guarded - direct, 3),
                "foreign_drop_us": round(dropped, 3),
                "publish_tag_us": round(tagging, 3),
                "tag": tag[-33:],
            }
        )
    )
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
