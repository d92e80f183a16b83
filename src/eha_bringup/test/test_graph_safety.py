"""Node death and signals in the four-process graph (`eha run` as a subprocess, real nodes, real bags).

- observer killed (lockstep): the switch falls back to the sensor (rule 10) and says so, `eha run` names the
  dead node and exits 1, the bag is complete up to the kill;
- controller killed (realtime): the plant's watchdog holds within its 50 ms contract of the controller's last
  command, nothing commanded after the hold, and the hold at most 50 ms + the measured transport lag after the kill;
- SIGINT / SIGTERM to `eha run`: every received message is in the bag, which rosbags and the mcap reader open;
- SIGKILL of `eha run`: no node outlives it, and `eha record --recover` restores the run bag.
"""

from __future__ import annotations

import os
import re
import signal
import time
from pathlib import Path
from typing import Any

import numpy as np
import pytest
import yaml
from mcap.reader import make_reader
from rosbags.highlevel import AnyReader

from eha_bringup.graph.testing import Proc, eha, ros_env
from eha_common import topics

pytestmark = [pytest.mark.ros, pytest.mark.slow]
MS = 1_000_000


def read_bag(bag: Path) -> dict[str, list[tuple[int, Any]]]:
    out: dict[str, list[tuple[int, Any]]] = {}
    with AnyReader([bag]) as reader:
        for conn, t, raw in reader.messages():
            out.setdefault(conn.topic, []).append((t, reader.deserialize(raw, conn.msgtype)))
    return out


def stamp(msg: Any) -> int:
    return int(msg.header.stamp.sec) * 1_000_000_000 + int(msg.header.stamp.nanosec)


def diag_values(msgs: list[tuple[int, Any]], name: str) -> list[tuple[int, str, dict[str, str]]]:
    out = []
    for _t, arr in msgs:
        for st in arr.status:
            if st.name.startswith(name):
                out.append(
                    (
                        int.from_bytes(st.level, "little") if isinstance(st.level, bytes) else int(st.level),
                        st.message,
                        {kv.key: kv.value for kv in st.values},
                    )
                )
    return out


def start_run(tmp: Path, *args: str, env: dict[str, str] | None = None) -> Proc:
    """`eha run additive_sine --variant ftc_on` recording under `tmp`, as a subprocess."""
    return eha(
        "run", "additive_sine", "--variant", "ftc_on", "--bags", str(tmp), "--no-report", *args, env=env or ros_env()
    )


PROGRESS = re.compile(r"^\s*t =\s*([\d.]+) / ")  # eha run's progress line (sim s; every 10 s off a terminal)


def wait_for_sim_time(proc: Proc, t: float, timeout: float = 150.0) -> None:
    """Until `eha run`'s progress says the ring has stepped `t` s of sim time (more than 1000 t samples are
    recorded then, however long the start-up took; a bag's size also grows with the start-up's /diagnostics)."""
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline:
        if any(float(m.group(1)) >= t for line in list(proc.err) if (m := PROGRESS.search(line))):
            return
        if proc.p.poll() is not None:
            break
        time.sleep(0.1)
    raise AssertionError(f"the run did not reach t = {t} s: {proc.text()}")


def run_eha(tmp: Path, *args: str, timeout: float = 150.0) -> tuple[int, str]:
    proc = start_run(tmp, *args)
    rc = proc.wait(timeout)
    return rc, "\n".join(proc.err + proc.out)


def test_observer_killed_switch_falls_back_run_fails_and_bag_is_complete(tmp_path: Path) -> None:
    rc, text = run_eha(
        tmp_path,
        "--duration",
        "3",
        "--kill-at",
        "observer=1.5",
        "--after-death",
        "2",
        "-p",
        "ftc_switch.lockstep_timeout=0.3",
    )
    assert rc == 1, text
    m = re.search(r"node 'observer' killed by kill_at \(exit code -9\) at t = ([\d.]+) s", text)
    assert m and 1.5 <= float(m.group(1)) < 1.6, text  # the runner polls the sim time every 20 ms (wall)
    assert "node 'observer' died" in text  # the final summary names it too
    msgs = read_bag(tmp_path / "additive_sine__ftc_on")
    # Complete up to the kill: on every reliable topic each sample from the first recorded one to the kill is
    # there (the observer's last outputs, in flight at the SIGKILL, may be missing for the last millisecond);
    # the best-effort sensor topics may lose a message in transport on a loaded machine, never more.
    kill_k = round(float(m.group(1)) * 1e3)
    reliable = [topics.TRUTH, topics.ESTIMATE, topics.FAULT_ESTIMATE, topics.FEEDBACK, topics.COMMAND]
    for topic in reliable:
        ks = sorted({stamp(msg) // MS for _t, msg in msgs[topic]})
        upto = [k for k in ks if k < kill_k - 1]
        assert upto == list(range(upto[0], kill_k - 1)), (topic, upto[:3], len(upto), text)
    for topic in (topics.POSITION, *topics.PRESSURES):
        ks = {stamp(msg) // MS for _t, msg in msgs[topic]}
        assert len([k for k in range(kill_k - 1) if k in ks]) >= 0.99 * (kill_k - 1), topic
    # The graph went on without the observer: the switch kept the sensor (rule 10) and said so.
    truth_k = max(stamp(m) for _t, m in msgs[topics.TRUTH]) // MS
    assert truth_k > 1600, "the other nodes kept running after the kill"
    feedback = {stamp(m): m.position[0] for _t, m in msgs[topics.FEEDBACK] if len(m.position)}
    sensor = {stamp(m): m.position[0] for _t, m in msgs[topics.POSITION]}
    late = [s for s in feedback if s > 1600 * MS and s in sensor]
    assert late and all(feedback[s] == sensor[s] for s in late)
    switch = diag_values(msgs[topics.DIAGNOSTICS], "ftc_switch")
    assert any("observer silent" in m and "estimate" in kv["lost_inputs"] for _lvl, m, kv in switch)


def test_controller_killed_realtime_plant_stops_the_pump(tmp_path: Path) -> None:
    rc, text = run_eha(
        tmp_path, "--mode", "realtime", "--duration", "4", "--kill-at", "controller=1.5", "--after-death", "1"
    )
    assert rc == 1, text
    death = float(re.search(r"node 'controller' killed by kill_at \(exit code -9\) at t = ([\d.]+) s", text).group(1))  # type: ignore[union-attr]
    msgs = read_bag(tmp_path / "additive_sine__ftc_on")
    plant = diag_values(msgs[topics.DIAGNOSTICS], "plant_sim")
    # The runner stops the plant at the end (`finished: stop requested`, or `stop_time reached` if a loaded
    # machine delayed that request past the run's duration); that final status holds the plant's state then:
    # in the watchdog's safe state. (The 10 Hz reports run on the executor between the paced ticks: a loop that
    # is behind may publish none in the second between the kill and the stop, so the last report before the
    # final one need not be the hold; every report made in a hold is an ERROR.)
    assert plant[-1][1].startswith("finished: ") and plant[-1][2]["applied_voltage"] == "0", plant[-1]
    kv = plant[-1][2]
    assert kv["safe_state"].startswith("watchdog: no valid command"), kv["safe_state"]
    assert all(level == 2 for level, message, _kv in plant if message.startswith("safe state")), plant
    trip_ns = int(kv["watchdog_trip_stamp_ns"])
    t0 = min(stamp(m) for _t, m in msgs[topics.TRUTH])  # realtime: sample 0 is the start request
    trip_t = (trip_ns - t0) / 1e9
    delay = float(kv["watchdog_trip_delay_ms"]) / 1e3
    assert kv["applied_voltage"] == "0" and kv["last_voltage"] == "0", kv  # the pump is stopped at the end
    assert 0.049 - 1e-5 <= delay <= 0.05 + 1e-9, delay  # ... within 50 ms of the last valid command
    # The hold follows the controller's last command: nothing was commanded from the hold on (a command stamped
    # at or after the trip sample would mean the controller was still answering when the plant held).
    commands = msgs[topics.COMMAND]
    last_cmd_ns = max(stamp(m) for _t, m in commands)
    assert last_cmd_ns < trip_ns, ((last_cmd_ns - t0) / 1e9, trip_t)
    # ... and that last command is the kill's: the hold comes at most the 50 ms timeout after the kill, plus
    # the command transport lag measured in this run (the recorder's receive time minus the stamp, which bounds
    # how late the plant can have received the last command and the start request): no fixed wall margin.
    lag = max([0.0, *((t - stamp(m)) / 1e9 for t, m in commands)])
    assert trip_t - death <= 0.05 + 2 * lag + 2e-3, (death, trip_t, lag)
    if death < trip_t:
        print(
            f"\ncontroller killed at t = {death:.3f} s; plant hold from t = {trip_t:.3f} s "
            f"({(trip_t - death) * 1e3:.1f} ms after the kill), {delay * 1e3:.2f} ms after the last valid command; "
            f"detection lag {kv['watchdog_detection_lag_ms']} ms, command transport lag <= {lag * 1e3:.1f} ms"
        )
    else:
        # A loaded machine delayed the controller past the timeout just before the kill: its last command was
        # the one above, the plant held 50 ms later and no command resumed it before the controller died.
        print(
            f"\nplant in hold from t = {trip_t:.3f} s ({delay * 1e3:.2f} ms after the last valid command, trip "
            f"{kv['watchdog_trips']} of the run, on a loaded machine) when the controller was killed"
            f" at t = {death:.3f} s; the controller's last command was stamped t = {(last_cmd_ns - t0) / 1e9:.3f} s"
        )
    # After the trip the piston is hydraulically locked: 20 ms later only the residual creep (< 0.5 mm/s; see
    # test_plant_safety) is left.
    v = np.array([m.position[0] for _t, m in msgs[topics.TRUTH] if stamp(m) > trip_ns + 20 * MS])
    assert v.size > 100 and np.max(np.abs(v)) < 5e-4


@pytest.mark.parametrize("sig", [signal.SIGINT, signal.SIGTERM], ids=["SIGINT", "SIGTERM"])
def test_signal_to_eha_run_leaves_a_complete_bag(tmp_path: Path, sig: int) -> None:
    proc = start_run(tmp_path, "--duration", "30")
    mcap = tmp_path / "additive_sine__ftc_on" / "additive_sine__ftc_on.mcap"
    try:
        wait_for_sim_time(proc, 1.0)
        assert mcap.exists(), proc.text()
        rc = proc.stop(sig, timeout=60.0)
    finally:
        proc.kill()
    assert rc == 130, proc.text()
    assert "interrupted" in proc.text()
    bag = tmp_path / "additive_sine__ftc_on"
    meta = yaml.safe_load((bag / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    received = int(meta["custom_data"]["eha.received_messages"])
    with AnyReader([bag]) as reader:
        n_rosbags = sum(1 for _ in reader.messages())
    with mcap.open("rb") as f:
        n_mcap = sum(1 for _ in make_reader(f).iter_messages())
    assert received == n_rosbags == n_mcap == meta["message_count"] > 1000


def _children(pid: int) -> list[int]:
    out = []
    for d in Path("/proc").iterdir():
        if d.name.isdigit():
            try:
                fields = (d / "stat").read_text().rsplit(")", 1)[1].split()
            except OSError:
                continue
            if int(fields[1]) == pid:
                out.append(int(d.name))
    return out


def _alive(pid: int) -> bool:
    try:
        state = (Path("/proc") / str(pid) / "stat").read_text().rsplit(")", 1)[1].split()[0]
    except OSError:
        return False
    return state != "Z"


def test_sigkill_of_eha_run_leaves_no_orphans_and_a_recoverable_bag(tmp_path: Path) -> None:
    env = ros_env()
    domain = env.pop("ROS_DOMAIN_ID")  # given on the command line instead
    env.pop("ROS_AUTOMATIC_DISCOVERY_RANGE")  # eha run must default to localhost by itself
    proc = start_run(tmp_path, "--duration", "30", "--domain-id", domain, env=env)
    bag = tmp_path / "additive_sine__ftc_on"
    mcap = bag / "additive_sine__ftc_on.mcap"
    try:
        wait_for_sim_time(proc, 1.0)
        children = _children(proc.p.pid)
        # The four node processes and the recorder's bag writer (eha_bringup.bag.writer_process): none may
        # outlive the run.
        writers = [p for p in children if b"writer_process" in (Path("/proc") / str(p) / "cmdline").read_bytes()]
        nodes = [p for p in children if p not in writers]
        assert len(nodes) == 4 and len(writers) == 1, children
        for pid in nodes:  # every node on the requested domain, localhost discovery only
            environ = dict(
                kv.split("=", 1) for kv in (Path("/proc") / str(pid) / "environ").read_text().split("\0") if "=" in kv
            )
            assert environ["ROS_DOMAIN_ID"] == domain and environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] == "LOCALHOST"
        on_disk = mcap.stat().st_size
        proc.p.send_signal(signal.SIGKILL)
        proc.p.wait(10.0)
    finally:
        proc.kill()
    deadline = time.monotonic() + 20.0
    while time.monotonic() < deadline and any(_alive(p) for p in children):
        time.sleep(0.1)
    survivors = [p for p in children if _alive(p)]
    for p in survivors:
        os.kill(p, signal.SIGKILL)
    assert not survivors, "node or writer processes outlived a SIGKILLed eha run"
    if (bag / "metadata.yaml").exists():
        # The bag writer runs in its own process (bag/writer_process.py): when eha run dies it finishes the bag
        # from what it was handed, so the bag is complete without recovery.
        msgs = read_bag(bag)
        meta = yaml.safe_load((bag / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
        assert sum(len(v) for v in msgs.values()) == meta["message_count"] > 1000
    else:  # the writer was killed too: the damaged bag is recovered
        fix = eha("record", "--recover", str(bag), env=env)
        assert fix.wait(120.0) == 0, fix.text()
        n = int(re.search(r"recovered (\d+) messages", "\n".join(fix.out)).group(1))  # type: ignore[union-attr]
        msgs = read_bag(bag)
        assert sum(len(v) for v in msgs.values()) == n > 1000
        assert on_disk > 0 and (bag / "additive_sine__ftc_on.mcap.damaged").exists()
    custom = yaml.safe_load((bag / "metadata.yaml").read_text())["rosbag2_bagfile_information"]["custom_data"]
    assert custom["eha.scenario"] == "additive_sine" and "detector.kappa" in custom["eha.params"]  # from the sidecar
    # What was recovered is a consistent run: sample stamps without gaps on the truth topic.
    ks = sorted({stamp(m) // MS for _t, m in msgs[topics.TRUTH]})  # re-published samples counted once
    assert ks == list(range(ks[0], ks[0] + len(ks))) and ks[0] == 0
