"""One eha run per ROS domain, and the run command's ends (`eha run` / `eha experiments` / `eha record` as
subprocesses, real nodes, real bags, each group on its own random localhost-only domain).

- a second `eha run` (or `eha experiments`) on a domain where a run is live refuses to start (exit 2) and
  names the live run; the first finishes ok with an intact bag;
- forced together (a test peer posing as another run's plant, started after the run's pre-flight): the run
  fails (exit 1) saying "another run's writer", and its bag holds none of the peer's samples, which a plain
  `eha record` on the same domain did receive;
- Ctrl-C (SIGINT to the process group) of `eha run`, at start-up under load and mid-run, and of `eha record`:
  exit 130, no traceback, a complete bag;
- two runs into one --bags: report/summary.json holds both; `eha run` ends with the summary table on stdout,
  `--json` with one JSON line.
"""

from __future__ import annotations

import json
import re
import subprocess
import sys
import time
from collections.abc import Callable, Iterator
from dataclasses import dataclass
from pathlib import Path

import pytest
import yaml
from rclpy.serialization import deserialize_message
from sensor_msgs.msg import JointState

from eha_bringup.bag.reader import open_bag
from eha_bringup.graph.testing import TEST_DIR, Proc, eha, ros_env
from eha_common import topics

pytestmark = [pytest.mark.ros, pytest.mark.slow]

SCENARIO = "additive_sine"
PEER_POSITION_M = 0.123  # test/run_peer.py's position
# s: the first run of `two_runs` (4 processes in lockstep). It must stay live through the start-up of the second
# run and of `eha experiments` and their pre-flight (up to PREFLIGHT_MAX_S = 6 s of discovery): at the ring's
# ~1000 cycles/s here, 12 s of sim time is >= 12 s of stepping. (2 s, sized when the ring ran ~200 cycles/s,
# let the first graph end during the pre-flight once the ring got faster: a half-gone graph, no run id.)
FIRST_S = 12
RUN_ID = re.compile(r"\(run ([0-9a-f]{12})\)")  # eha run's start line: "  NAME: MODE, ... -> BAG (run ID)"
PROGRESS = re.compile(r"^\s*t =\s*[\d.]+ / ")  # eha run's progress line: the ring is stepping


def run_args(bags: Path, env: dict[str, str], *extra: str) -> list[str]:
    return ["run", SCENARIO, "--bags", str(bags), "--domain-id", env["ROS_DOMAIN_ID"], *extra]


def bag_meta(bag: Path) -> dict:
    return yaml.safe_load((bag / "metadata.yaml").read_text())["rosbag2_bagfile_information"]


def positions(bag: Path) -> list[JointState]:
    with open_bag(bag) as b:
        raw = b.read_raw([topics.POSITION])
    if topics.POSITION not in raw:
        return []
    pos = raw[topics.POSITION]
    return [deserialize_message(pos.payload(i), JointState) for i in range(len(pos))]


def bag_message_count(bag: Path) -> int:
    """Messages a reader finds in the bag (every topic), to hold against metadata.yaml's count."""
    with open_bag(bag) as b:
        names = [t["topic_metadata"]["name"] for t in bag_meta(bag)["topics_with_message_count"]]
        return sum(len(r) for r in b.read_raw(names).values())


def assert_complete(bag: Path) -> dict:
    """metadata.yaml written and agreeing with what a reader finds in the storage file."""
    assert (bag / "metadata.yaml").is_file(), f"{bag}: no metadata.yaml"
    meta = bag_meta(bag)
    assert meta["message_count"] == bag_message_count(bag) > 0
    return meta


def wait_for(cond: Callable[[], bool], proc: Proc, timeout: float) -> None:
    deadline = time.monotonic() + timeout
    while time.monotonic() < deadline and proc.p.poll() is None:
        if cond():
            return
        time.sleep(0.05)
    raise AssertionError(f"not reached while {proc.args} ran: {proc.text()}")


def no_traceback(text: str) -> None:
    assert "Traceback" not in text and "RCLError" not in text and "context is invalid" not in text, text


# ---- two runs on one domain ---------------------------------------------------------------------------


@dataclass
class TwoRuns:
    first: Proc
    first_rc: int
    first_id: str
    second: Proc
    second_rc: int
    experiments: Proc
    experiments_rc: int
    bags: Path
    json_run: Proc
    json_rc: int


@pytest.fixture(scope="module")
def two_runs(tmp_path_factory: pytest.TempPathFactory) -> Iterator[TwoRuns]:
    """A 4-process run on a domain; while it steps, a second `eha run` and an `eha experiments` on the same
    domain; after it, a run of another variant into the same --bags with --json."""
    root = tmp_path_factory.mktemp("two_runs")
    env = ros_env()
    bags = root / "bags"
    first = eha(*run_args(bags, env, "--variant", "ftc_on", "--duration", str(FIRST_S)), env=env)
    procs = [first]
    try:
        first_id = first.wait_line(RUN_ID.pattern, 60.0, "err").group(1)
        first.wait_line(PROGRESS.pattern, 120.0, "err")  # live: its nodes run and step
        second = eha(*run_args(root / "other", env, "--variant", "ftc_off", "--duration", "3"), env=env)
        experiments = eha(
            "experiments",
            "--scenarios",
            "gain_zero_saw",
            "--duration",
            "1",
            "--bags",
            str(root / "experiments"),
            "--domain-id",
            env["ROS_DOMAIN_ID"],
            env=env,
        )
        procs += [second, experiments]
        second_rc, experiments_rc = second.wait(60.0), experiments.wait(60.0)
        first_rc = first.wait(240.0)
        json_run = eha(*run_args(bags, env, "--variant", "ftc_off", "--duration", "2", "--composed", "--json"), env=env)
        procs.append(json_run)
        json_rc = json_run.wait(180.0)
        yield TwoRuns(
            first, first_rc, first_id, second, second_rc, experiments, experiments_rc, bags, json_run, json_rc
        )
    finally:
        for p in procs:
            p.kill()


def test_a_second_run_on_a_live_domain_is_refused_naming_the_first(two_runs: TwoRuns) -> None:
    err = "\n".join(two_runs.second.err)
    assert two_runs.second_rc == 2, two_runs.second.text()
    assert "another eha graph is live" in err and two_runs.first_id in err, err
    assert "/plant_sim" in err and "--domain-id" in err  # names the live nodes and the way out
    assert not (two_runs.bags.parent / "other").exists()  # nothing recorded
    assert not any(RUN_ID.search(line) for line in two_runs.second.err)  # refused before any run started


def test_experiments_on_a_live_domain_is_refused_naming_the_first(two_runs: TwoRuns) -> None:
    err = "\n".join(two_runs.experiments.err)
    assert two_runs.experiments_rc == 2, two_runs.experiments.text()
    assert "another eha graph is live" in err and two_runs.first_id in err, err


def test_the_first_run_finishes_ok_with_an_intact_bag(two_runs: TwoRuns) -> None:
    assert two_runs.first_rc == 0, two_runs.first.text()
    bag = two_runs.bags / f"{SCENARIO}__ftc_on"
    meta = assert_complete(bag)
    assert meta["custom_data"]["eha.run_id"] == two_runs.first_id
    samples = positions(bag)
    ks = sorted({(m.header.stamp.sec * 1_000_000_000 + m.header.stamp.nanosec) // 1_000_000 for m in samples})
    assert ks == list(range(FIRST_S * 1000 + 1))  # 0 .. FIRST_S s on the 1 ms grid, every sample once
    assert len({m.header.frame_id for m in samples}) == 1  # one writer


def test_run_ends_with_the_summary_table(two_runs: TwoRuns) -> None:
    out = [line for line in two_runs.first.out if line.strip()]
    head = next(i for i, line in enumerate(out) if line.split()[:2] == ["run", "status"])
    assert set(out[head + 1].replace(" ", "")) == {"-"}
    row = out[head + 2].split()
    assert row[:3] == [f"{SCENARIO}__ftc_on", "ok", "lockstep"]
    assert out[-1].startswith("1 of 1 runs ok")
    assert not any(line.lstrip().startswith(("[", "{")) for line in out)  # no raw JSON


def test_json_gives_one_json_line(two_runs: TwoRuns) -> None:
    assert two_runs.json_rc == 0, two_runs.json_run.text()
    out = [line for line in two_runs.json_run.out if line.strip()]
    assert len(out) == 1, out
    rows = json.loads(out[0])
    assert [(r["run"], r["ok"], r["mode"]) for r in rows] == [(f"{SCENARIO}__ftc_off", True, "lockstep")]
    assert rows[0]["bag"] == str(two_runs.bags / f"{SCENARIO}__ftc_off") and rows[0]["run_id"]


def test_the_report_covers_every_run_in_the_bags_directory(two_runs: TwoRuns) -> None:
    report = two_runs.bags / "report"
    summary = json.loads((report / "summary.json").read_text())
    names = [f"{SCENARIO}__ftc_off", f"{SCENARIO}__ftc_on"]
    assert sorted(summary["runs"]) == names
    for name in names:  # each entry is that run's own metrics
        assert summary["runs"][name] == json.loads((report / f"{name}.metrics.json").read_text())
    assert summary["runs"][names[0]] != summary["runs"][names[1]]
    assert sorted(summary["figures"]) == [SCENARIO] and Path(summary["figures"][SCENARIO]).is_file()


# ---- forced together: another run's plant on the domain ------------------------------------------------


@dataclass
class Forced:
    run: Proc
    rc: int
    peer_gid: str
    bag: Path
    record: Proc
    record_rc: int
    record_bag: Path


@pytest.fixture(scope="module")
def forced(tmp_path_factory: pytest.TempPathFactory) -> Iterator[Forced]:
    """`eha record` on a domain; a 4-process run; right after the run's pre-flight passed (its start line), the
    test peer publishes /eha/sensors/position as `plant_sim`; Ctrl-C to the recorder once the run ended."""
    root = tmp_path_factory.mktemp("forced")
    env = ros_env()
    record_bag = root / "recorded"
    record = eha("record", "-o", str(record_bag), env=env, new_session=True)
    procs = [record]
    try:
        record.wait_line(r"eha record|recording", 60.0)
        bag = root / "bags" / f"{SCENARIO}__ftc_on"
        run = eha(*run_args(root / "bags", env, "--variant", "ftc_on", "--duration", "5", "--json"), env=env)
        procs.append(run)
        # The pre-flight passed (the domain was free): the other run's plant comes now, while this run's nodes
        # start, so its writer is the first /plant_sim the run's recorder sees (the case name pinning alone
        # cannot tell: docs/security.md "Source pinning" pins the first).
        run.wait_line(RUN_ID.pattern, 60.0, "err")
        peer = Proc([sys.executable, str(TEST_DIR / "run_peer.py")], env)
        procs.append(peer)
        peer_gid = peer.wait_line(r"^gid ([0-9a-f]{32})$", 30.0, "out").group(1)
        rc = run.wait(180.0)
        record.wait_line(rf"recording {re.escape(topics.POSITION)}", 30.0, "err")
        record_rc = record.ctrl_c(60.0)
        peer.stop()
        yield Forced(run, rc, peer_gid, bag, record, record_rc, record_bag)
    finally:
        for p in procs:
            p.kill()


def test_a_run_that_sees_another_runs_writer_fails_and_says_so(forced: Forced) -> None:
    err = "\n".join(forced.run.err)
    assert forced.rc == 1, forced.run.text()
    assert "another run's writer" in err and topics.POSITION in err, err
    (row,) = json.loads(forced.run.out[-1])
    assert not row["ok"] and topics.POSITION in row["foreign_run_writers"]
    assert forced.peer_gid in " ".join(row["foreign_run_writers"][topics.POSITION])  # names the peer's writer


def test_the_failed_runs_bag_holds_none_of_the_other_runs_samples(forced: Forced) -> None:
    meta = bag_meta(forced.bag)  # closed (metadata.yaml), everything in it readable
    assert meta["message_count"] == bag_message_count(forced.bag)
    samples = positions(forced.bag)
    assert not any(abs(m.position[0] - PEER_POSITION_M) < 1e-12 for m in samples if len(m.position))
    assert not any(forced.peer_gid in m.header.frame_id for m in samples)
    # ... though its recorder received them: counted, not written.
    (row,) = json.loads(forced.run.out[-1])
    assert row["foreign_messages"].get(topics.POSITION, 0) > 0, row  # (the 0.123 m samples above)


def test_eha_record_on_the_same_domain_did_receive_the_peer(forced: Forced) -> None:
    """The peer's samples were on the domain for every reader (a plain recorder keeps them), and Ctrl-C ends
    `eha record` with 130 and a complete bag."""
    assert forced.record_rc == 130, forced.record.text()
    no_traceback(forced.record.text())
    assert_complete(forced.record_bag)
    mine = [m for m in positions(forced.record_bag) if forced.peer_gid in m.header.frame_id]
    assert mine and all(m.position[0] == PEER_POSITION_M for m in mine)


# ---- Ctrl-C ----------------------------------------------------------------------------------------------


@pytest.mark.parametrize("when", ["start-up", "mid-run"])
def test_ctrl_c_ends_eha_run_with_130_no_traceback_and_a_complete_bag(tmp_path: Path, when: str) -> None:
    """Start-up: the nodes are still importing and compiling (the load of a machine starting four Python
    processes at once); mid-run: the ring steps."""
    env = ros_env()
    bags = tmp_path / "bags"
    bag = bags / f"{SCENARIO}__ftc_on"
    proc = eha(
        *run_args(bags, env, "--variant", "ftc_on", "--duration", "30", "--no-report"), env=env, new_session=True
    )
    try:
        # start-up: the recorder made the bag and the nodes are being started; mid-run: > 1 MB recorded
        # (~0.3 s of the ring, > 4000 messages)
        wait_for((bag / f"{bag.name}.mcap").exists, proc, 120.0)
        if when == "mid-run":
            wait_for(lambda: (bag / f"{bag.name}.mcap").stat().st_size > 1e6, proc, 120.0)
        rc = proc.ctrl_c(90.0)
    finally:
        proc.kill()
    assert rc == 130, proc.text()
    no_traceback(proc.text())
    for log in (bags / f".{SCENARIO}__ftc_on.logs").glob("*.log"):  # the nodes stopped cleanly too
        no_traceback(log.read_text(errors="replace"))
    assert (bag / "metadata.yaml").is_file(), proc.text()
    meta = bag_meta(bag)
    assert meta["message_count"] == bag_message_count(bag)
    if when == "mid-run":
        assert meta["message_count"] > 1000


def test_run_peer_is_a_tagged_plant_writer() -> None:
    """The peer's tag is its own writer GID, in the Fast DDS form the run attributes to a process (so the
    forced-together tests exercise the real attribution, graph/identity.py)."""
    from eha_bringup.graph.identity import writer_pid16

    env = ros_env()
    peer = subprocess.Popen([sys.executable, str(TEST_DIR / "run_peer.py")], env=env, stdout=subprocess.PIPE, text=True)
    try:
        assert peer.stdout is not None
        gid = peer.stdout.readline().split()[1]
        assert writer_pid16(gid) == peer.pid & 0xFFFF
    finally:
        peer.terminate()
        peer.wait(30.0)
