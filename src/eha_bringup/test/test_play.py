"""`eha play` as a process on a private domain: the recorded bytes reach subscribers unchanged (but for the
player's writer tag appended to an untagged recording's header.frame_id), from the nodes the readers expect
by default (plant_sim, controller), with the offered QoS (sensors best effort), never faster than the
requested rate, with /clock generated from the header stamps on request, in a loop until SIGINT; bad input
is named; the input bag is untouched."""

from __future__ import annotations

import hashlib
import itertools
import os
import re
import signal
import sys
import time
from pathlib import Path

import pytest
import rclpy
from rclpy.qos import QoSProfile, ReliabilityPolicy
from rosgraph_msgs.msg import Clock
from sensor_msgs.msg import FluidPressure, JointState

from eha_bringup.bag import cdr
from eha_bringup.bag.reader import open_bag
from eha_bringup.bag.synthetic import write_closed_loop_bag
from eha_bringup.graph.testing import Proc, eha, ros_env
from eha_bringup.recording.playback import build_schedule
from eha_bringup.recording.player import BagPlayer
from eha_common import testing, topics, wire
from eha_common.input_guard import split_tag

pytestmark = pytest.mark.ros
PLAYED = (topics.POSITION, *topics.PRESSURES, topics.COMMAND)
TYPES = {topics.POSITION: JointState, topics.COMMAND: JointState, **dict.fromkeys(topics.PRESSURES, FluidPressure)}
# The player's node of each played topic (eha_common.sources.DEFAULT_NODES: the source a reader expects).
PLAYER_NODES = {
    topics.COMMAND: "controller",
    topics.POSITION: "plant_sim",
    **dict.fromkeys(topics.PRESSURES, "plant_sim"),
}


def untag(data: bytes, topic: str) -> tuple[bytes, str | None]:
    """(the payload without the writer tag in header.frame_id, re-encoded; the tag)."""
    msg = wire.decode(data, TYPES[topic])
    msg.header.frame_id, tag = split_tag(msg.header.frame_id)
    return wire.encode(msg), tag


def digest(bag: Path) -> dict[str, str]:
    return {p.name: hashlib.sha256(p.read_bytes()).hexdigest() for p in sorted(bag.iterdir())}


@pytest.fixture(scope="module")
def bag(tmp_path_factory: pytest.TempPathFactory) -> Path:
    path = tmp_path_factory.mktemp("bags") / "short"
    write_closed_loop_bag(path, duration=0.6, seed=5)
    return path


def in_order_subset(got: list[bytes], want: list[bytes]) -> bool:
    it = iter(want)
    return all(any(g == w for w in it) for g in got)


def recorded(bag: Path, names: tuple[str, ...]) -> dict[str, list[bytes]]:
    with open_bag(bag) as b:
        raw = b.read_raw(names)
    return {t: [raw[t].payload(i) for i in range(len(raw[t]))] for t in names}


class Listener:
    """Raw subscriptions (best effort for sensors, like the observer) recording bytes and receive times."""

    def __init__(self, ctx, names: tuple[str, ...], clock: bool = False) -> None:  # type: ignore[no-untyped-def]
        self.node = rclpy.create_node("listener", context=ctx)
        self.exe = testing.make_executor(ctx)
        self.exe.add_node(self.node)
        self.got: dict[str, list[bytes]] = {t: [] for t in names}
        self.times: list[float] = []
        for t in names:
            qos = QoSProfile(
                depth=1000,
                reliability=ReliabilityPolicy.BEST_EFFORT if t != topics.COMMAND else ReliabilityPolicy.RELIABLE,
            )
            self.node.create_subscription(TYPES[t], t, self._cb(t), qos, raw=True)
        self.clock: list[bytes] = []
        if clock:
            self.node.create_subscription(Clock, topics.CLOCK, self.clock.append, topics.CLOCK_QOS, raw=True)

    def _cb(self, topic: str):  # type: ignore[no-untyped-def]
        def on(data: bytes) -> None:
            self.got[topic].append(data)
            self.times.append(time.monotonic())

        return on

    def spin_while(self, proc, timeout: float = 30.0, reliable: int = 0) -> None:  # type: ignore[no-untyped-def]
        testing.spin_until(self.exe, lambda: proc.p.poll() is not None, timeout)
        # The player exits once this reader acknowledged every reliable message (eha play
        # --wait-for-all-acked); taking them out of the reader's history may still take a moment here.
        testing.spin_until(self.exe, lambda: len(self.got.get(topics.COMMAND, ())) >= reliable, 10.0)
        testing.spin_until(self.exe, lambda: False, 0.3)  # what is still in flight

    def close(self) -> None:
        self.exe.shutdown()
        self.node.destroy_node()


def test_plays_recorded_bytes_with_the_offered_qos_at_no_more_than_the_rate(bag: Path) -> None:
    before = digest(bag)
    want = recorded(bag, PLAYED)
    env = ros_env()
    with testing.private_context(int(env["ROS_DOMAIN_ID"])) as ctx:
        lis = Listener(ctx, PLAYED)
        try:
            proc = eha("play", str(bag), "--rate", "1.5", "--wait-for-subscribers", "15", env=env)
            infos: dict[str, list] = {}

            def publishers_seen() -> bool:
                for t in PLAYED:
                    infos[t] = [i for i in lis.node.get_publishers_info_by_topic(t) if i.node_name == PLAYER_NODES[t]]
                return all(infos.values())

            assert testing.spin_until(lis.exe, publishers_seen, 20.0), proc.text()
            lis.spin_while(proc, reliable=len(want[topics.COMMAND]))
            assert proc.wait() == 0, proc.text()
        finally:
            lis.close()
    for t in (*topics.PRESSURES, topics.POSITION):
        assert infos[t][0].qos_profile.reliability == ReliabilityPolicy.BEST_EFFORT, t
    assert infos[topics.COMMAND][0].qos_profile.reliability == ReliabilityPolicy.RELIABLE
    # The synthetic bag is untagged: each message carries the player's writer tag (the GID of its publisher on
    # the graph), and without it is the recorded message byte for byte.
    got = {t: [untag(b, t) for b in lis.got[t]] for t in PLAYED}
    for t in PLAYED:
        assert {tag for _, tag in got[t]} == {bytes(infos[t][0].endpoint_gid).hex()}, t
    assert [b for b, _ in got[topics.COMMAND]] == want[topics.COMMAND]  # reliable: every message, in order
    for t in (*topics.PRESSURES, topics.POSITION):  # best effort: what arrived is exactly what was recorded
        assert {b for b, _ in got[t]} <= set(want[t]), t
        assert len(lis.got[t]) >= 0.5 * len(want[t]), t  # a loaded machine may drop some (best effort)
    first = cdr.decode_joint_state(lis.got[topics.COMMAND][0])
    assert first.stamp_ns == 0 and first.name == ("pump_motor",)  # header stamps as recorded (sim time)
    m = re.search(r"recorded span ([\d.]+) s at rate 1.5 -> ([\d.]+)x real time", proc.text())
    assert m, proc.text()
    assert float(m.group(2)) <= 1.5 * 1.01  # the schedule is a lower bound on the wall time
    assert digest(bag) == before


# A reliable reader in a process of its own that never takes its messages: its middleware's threads
# still acknowledge what arrives in its history, unless the whole process is stopped.
SILENT_READER = """
import sys, time, rclpy
from rclpy.qos import QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import JointState
rclpy.init()
node = rclpy.create_node("silent_reader")
qos = QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE)
node.create_subscription(JointState, sys.argv[1], lambda data: None, qos, raw=True)
print("ready", flush=True)
while True:
    time.sleep(1.0)
"""


def test_the_player_holds_until_its_reliable_readers_acknowledged_every_message(bag: Path) -> None:
    env = ros_env()
    reader = Proc([sys.executable, "-c", SILENT_READER, topics.COMMAND], env)
    try:
        reader.wait_line(r"^ready$", 30.0, "out")
        with testing.private_context(int(env["ROS_DOMAIN_ID"])) as ctx, open_bag(bag) as b:
            player = BagPlayer(build_schedule(b, [topics.COMMAND]), context=ctx, rate=20.0)
            try:
                assert player.wait_for_subscribers(20.0) == [], reader.text()
                os.kill(reader.p.pid, signal.SIGSTOP)  # the reader can acknowledge nothing now
                summary = player.play()
                assert summary.published == {topics.COMMAND: len(player.schedule)}
                t0 = time.monotonic()
                assert player.wait_for_acked(0.5) == [topics.COMMAND]
                assert time.monotonic() - t0 >= 0.45  # it waited the timeout out, not less
                os.kill(reader.p.pid, signal.SIGCONT)
                assert player.wait_for_acked(20.0) == []  # resumed: every message acknowledged
            finally:
                player.destroy()
    finally:
        if reader.p.poll() is None:
            os.kill(reader.p.pid, signal.SIGCONT)
        reader.kill()


def test_clock_from_header_stamps_and_loop_until_sigint(tmp_path: Path) -> None:
    bag = tmp_path / "noclock"
    write_closed_loop_bag(bag, duration=0.3, seed=6, clock=False)
    env = ros_env()
    with testing.private_context(int(env["ROS_DOMAIN_ID"])) as ctx:
        lis = Listener(ctx, (topics.COMMAND,), clock=True)
        try:
            args = [
                "--topics",
                topics.COMMAND,
                "--loop",
                "--clock",
                "on",
                "--rate",
                "3",
                "--wait-for-subscribers",
                "15",
            ]
            proc = eha("play", str(bag), *args, env=env)
            assert testing.spin_until(lis.exe, lambda: len(lis.got[topics.COMMAND]) > 450, 30.0), proc.text()
            proc.p.send_signal(signal.SIGINT)
            lis.spin_while(proc)
            assert proc.wait() == 0, proc.text()
        finally:
            lis.close()
    text = proc.text()
    assert "/clock generated from the header stamps" in text and "stopped by SIGINT" in text
    passes = int(re.search(r"\((\d+) pass\(es\)", text).group(1))  # type: ignore[union-attr]
    assert passes >= 1 and len(lis.got[topics.COMMAND]) > 300
    # Every command's stamp had its /clock; clock values are the sample stamps 0, 1, ... ms (looping).
    clocks = [cdr.decode_leading_time(b) for b in lis.clock]
    assert clocks and all(c % 1_000_000 == 0 and 0 <= c < 300_000_000 for c in clocks)
    assert any(b < a for a, b in itertools.pairwise(clocks))  # the loop went back to the start


def test_bad_input_is_named(bag: Path, tmp_path: Path) -> None:
    env = ros_env()
    p = eha("play", str(tmp_path / "nope"), env=env)
    assert p.wait() == 2 and "nope': no such file or directory" in p.text()
    p = eha("play", str(bag), "--topics", "/eha/not/there", env=env)
    assert p.wait() == 2 and "has no topic /eha/not/there (topics in the bag:" in p.text()
    p = eha("play", str(bag), "--rate", "0", env=env)
    assert p.wait() == 2 and "--rate must be > 0" in p.text()
    p = eha("play", str(bag), "--wait-for-all-acked", "nan", env=env)
    assert p.wait() == 2 and "--wait-for-all-acked must be >= 0 s" in p.text()
