"""A realtime graph started by hand (README "Running the nodes one by one": four node processes, started one
after the other) counts none of its own samples as foreign (docs/security.md, source pinning).

At the start the first samples of a node's writer reach a reader before the reader's graph knows which node
that writer belongs to (the DDS match comes before discovery's node information). Such samples wait: they
are counted as `unidentified_messages` on /diagnostics, not as `foreign_messages`, and no genuine node is
named a foreign publisher. Before the fix the switch counted ~40 and the plant ~20 genuine samples as
foreign in this set-up (and the issue saw 422 in the observer)."""

from __future__ import annotations

import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from diagnostic_msgs.msg import DiagnosticArray

from eha_bringup.graph.testing import Proc, ros_env
from eha_common import testing, topics

pytestmark = pytest.mark.ros
CONFIG = Path(__file__).resolve().parents[1] / "config"
NODES = ("plant_sim", "observer", "ftc_switch", "controller")


def executable(name: str) -> str:
    found = shutil.which(name, path=str(Path(sys.executable).parent)) or shutil.which(name)
    assert found, f"{name} is not installed (./scripts/setup.sh)"
    return found


def test_a_realtime_graph_started_by_hand_counts_none_of_its_samples_as_foreign() -> None:
    env = ros_env()
    procs: list[Proc] = []
    reports: dict[str, dict[str, str]] = {}
    with testing.private_context(int(env["ROS_DOMAIN_ID"])) as ctx:
        import rclpy

        peer = rclpy.create_node("diagnostics_listener", context=ctx)

        def on_diag(msg: DiagnosticArray) -> None:
            for st in msg.status:
                if st.name.startswith("input guard: "):
                    reports[st.name.removeprefix("input guard: ")] = {kv.key: kv.value for kv in st.values}

        peer.create_subscription(DiagnosticArray, topics.DIAGNOSTICS, on_diag, topics.RELIABLE_QOS)
        exe = testing.make_executor(ctx)
        exe.add_node(peer)
        try:
            for name in NODES:  # as the README starts them, one after the other
                procs.append(
                    Proc(
                        [
                            executable(name),
                            "--ros-args",
                            "--params-file",
                            str(CONFIG / f"{name}.yaml"),
                            "-p",
                            "clock_mode:=realtime",
                        ],
                        env,
                    )
                )
            # The loop runs once the controller's first command reached the plant; then every node reports.
            assert testing.spin_until(exe, lambda: set(NODES) <= set(reports), 60.0), (
                reports,
                [p.text() for p in procs],
            )
            running = time.monotonic()
            testing.spin_until(exe, lambda: time.monotonic() - running > 3.0, 10.0)
            assert all(p.p.poll() is None for p in procs), [p.text() for p in procs]
        finally:
            for p in procs:
                if p.p.poll() is None:
                    p.p.send_signal(signal.SIGINT)
            for p in procs:
                try:
                    p.wait(20)
                except subprocess.TimeoutExpired:  # a node that does not stop is killed, the test goes on
                    p.kill()
            exe.shutdown()
            peer.destroy_node()
    logs = "\n".join(line for p in procs for line in p.err if "foreign" in line)
    for node in NODES:
        values = reports[node]
        assert values.get("foreign_messages", "") == "", (node, values, logs)
        assert values.get("foreign_publishers", "") == "", (node, values, logs)
    assert "foreign publisher" not in logs, logs
