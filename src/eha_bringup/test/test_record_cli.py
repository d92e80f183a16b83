"""`eha record` as a process: SIGINT / SIGTERM leave a complete bag with every received message;
SIGKILL leaves a recoverable one (`eha record --recover`)."""

from __future__ import annotations

import re
import signal
import time
from pathlib import Path

import pytest
from mcap.reader import make_reader
from rosbags.highlevel import AnyReader

from eha_bringup.bag.recovery import recover
from eha_bringup.graph.testing import eha, ros_env, talker

pytestmark = pytest.mark.ros
TOPIC = "/eha/test/joint"
LATCHED = "/eha/test/latched"


def wait_for_messages(mcap: Path, tmp: Path, n: int, timeout: float = 60.0) -> int:
    """Until the (unfinished) file on disk holds at least `n` messages, counted by recovering a copy of it;
    returns the count. A count of messages written, not a wall time: a loaded machine just takes longer."""
    deadline = time.monotonic() + timeout
    i = 0
    while time.monotonic() < deadline:
        if mcap.exists() and mcap.stat().st_size > 2000:
            snap = tmp / f"poll{i}"
            snap.mkdir()
            (snap / "poll.mcap").write_bytes(mcap.read_bytes())
            count = recover(snap).messages
            if count >= n:
                return count
            i += 1
        time.sleep(0.1)
    raise AssertionError(f"fewer than {n} messages flushed to {mcap} within {timeout} s")


def read_bag(bag: Path) -> dict[str, list[object]]:
    out: dict[str, list[object]] = {}
    with AnyReader([bag]) as reader:
        for conn, _t, raw in reader.messages():
            out.setdefault(conn.topic, []).append(reader.deserialize(raw, conn.msgtype))
    return out


def assert_contiguous(msgs: list[object]) -> list[int]:
    ks = [int(m.position[0]) for m in msgs]  # type: ignore[attr-defined]
    assert ks == list(range(ks[0], ks[0] + len(ks))), "a reliable stream must have no gap"
    assert all(m.velocity.size == 0 for m in msgs)  # type: ignore[attr-defined]  # empty sequences round-trip
    return ks


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM], ids=["SIGINT", "SIGTERM"])
def test_signal_leaves_a_complete_bag_with_every_received_message(tmp_path: Path, sig: int) -> None:
    env = ros_env()
    pub = talker("--topic", TOPIC, "--rate", "500", env=env)
    bag = tmp_path / "bags" / "sig"
    rec = eha("record", "-o", str(bag), "--topics", TOPIC, LATCHED, env=env)
    try:
        rec.wait_line(rf"recording {TOPIC} ", 60.0, "err")  # discovered (generous: only a failure waits this long)
        rec.wait_line(rf"recording {LATCHED} ", 30.0, "err")
        wait_for_messages(bag / "sig.mcap", tmp_path, 250)
        assert rec.stop(sig) == 130, rec.text()  # interrupted, like `eha run` (the bag is complete all the same)
    finally:
        rec.kill()
        pub.stop(signal.SIGINT)
    sent = int(pub.wait_line(r"^sent (\d+)$", 5.0, "out").group(1))
    m = re.search(r"recorded (\d+) messages \(received (\d+)\) on 2 topics", "\n".join(rec.out))
    assert m, rec.text()
    written, received = int(m.group(1)), int(m.group(2))
    assert written == received
    assert signal.Signals(sig).name in "\n".join(rec.out)

    msgs = read_bag(bag)
    assert len(msgs[LATCHED]) == 1 and msgs[LATCHED][0].data == "hello"  # type: ignore[attr-defined]
    assert len(msgs[TOPIC]) + 1 == received  # bag == what the recorder received
    ks = assert_contiguous(msgs[TOPIC])
    assert len(ks) >= 250 and ks[-1] < sent  # at least what was on disk before the signal; never more than sent
    with (bag / "sig.mcap").open("rb") as f:
        assert sum(1 for _ in make_reader(f).iter_messages()) == received


def test_sigkill_then_recover(tmp_path: Path) -> None:
    env = ros_env()
    pub = talker("--topic", TOPIC, "--rate", "500", env=env)
    bag = tmp_path / "killed"
    rec = eha("record", "-o", str(bag), "--topics", TOPIC, "--flush-period", "0.2", env=env)
    try:
        rec.wait_line(rf"recording {TOPIC} ", 60.0, "err")
        wait_for_messages(bag / "killed.mcap", tmp_path, 200)
        on_disk = (bag / "killed.mcap").read_bytes()  # the file only grows: all of this must come back
        rec.kill()  # SIGKILL: no handler runs
    finally:
        rec.kill()
        pub.stop(signal.SIGINT)
    snap = tmp_path / "snapshot"
    snap.mkdir()
    (snap / "snapshot.mcap").write_bytes(on_disk)
    n_snapshot = recover(snap).messages
    assert not (bag / "metadata.yaml").exists()
    fix = eha("record", "--recover", str(bag), env=env)
    assert fix.wait(60.0) == 0, fix.text()
    n = int(re.search(r"recovered (\d+) messages", "\n".join(fix.out)).group(1))  # type: ignore[union-attr]
    msgs = read_bag(bag)[TOPIC]
    assert len(msgs) == n
    ks = assert_contiguous(msgs)
    # Everything that was on disk before the kill survives (at least the 200 messages waited for).
    assert len(ks) >= n_snapshot >= 200
    assert (bag / "killed.mcap.damaged").exists()


def test_existing_output_is_refused_and_kept(tmp_path: Path) -> None:
    bag = tmp_path / "exists"
    bag.mkdir()
    (bag / "metadata.yaml").write_text("recorded earlier\n")
    proc = eha("record", "-o", str(bag), env=ros_env())
    assert proc.wait(60.0) == 2
    assert "exists already" in "\n".join(proc.err) and "never overwritten" in "\n".join(proc.err)
    assert (bag / "metadata.yaml").read_text() == "recorded earlier\n"
