"""A reader that stops reading must not stall the loop (docs/security.md, eha_common.topics.RELIABLE_QOS).

A reliable keep-all subscriber of every reliable ring topic (test/stalled_reader.py) is SIGSTOPped as soon as
the run starts. Against a baseline run without it, measured in the same test (2 shared, loaded cores: ratios
only): the loop rate (lockstep: cycles per wall second; realtime: samples the plant published per wall
second) is within 10 %, the realtime watchdog trips are within 10 % (+2, for the trips a loaded machine
causes in either run), and no node process grows by 50 MB or more while the reader is stopped. One JSON line
per mode is printed with the figures.

Durations: realtime 60 s (`EHA_STALL_REALTIME_S`), lockstep 20 s of sim time (`EHA_STALL_LOCKSTEP_S`; the
lockstep ring runs below 1 kHz on a loaded 2-core machine, 20 s of sim time already take minutes of wall time).
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
from pathlib import Path
from typing import Any

import pytest

from eha_bringup.graph.run import GraphRunResult, run_graph
from eha_bringup.scenario.definition import load_scenario
from eha_common import topics
from eha_common.testing import random_domain_id

MB = 1024 * 1024
SCENARIO = """
scenario:
  description: sine tracking for the stalled-reader test
  duration: 60.0
  seed: 3
  variants:
    ftc_on: {ftc_switch: {enabled: true}}
controller:
  ros__parameters:
    reference: {type: sine}
"""


@pytest.fixture(scope="module")
def scenario(tmp_path_factory: pytest.TempPathFactory):  # type: ignore[no-untyped-def]
    path = tmp_path_factory.mktemp("scen") / "stall.yaml"
    path.write_text(SCENARIO)
    return load_scenario(str(path))


@pytest.fixture(autouse=True)
def private_domain(monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setenv("ROS_DOMAIN_ID", str(random_domain_id()))
    monkeypatch.setenv("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")


def _node_pids(run_name: str) -> dict[str, int]:
    """pid of each node process of the run (its command line names the run's temporary parameter file)."""
    out: dict[str, int] = {}
    for d in Path("/proc").iterdir():
        if not d.name.isdigit():
            continue
        try:
            cmd = (d / "cmdline").read_bytes().split(b"\0")
        except OSError:
            continue
        text = [c.decode(errors="replace") for c in cmd]
        if any(f"eha-{run_name}-" in c for c in text) and len(text) > 1:
            out[Path(text[1]).name] = int(d.name)
    return out


def _rss(pid: int) -> int:
    try:
        for line in Path(f"/proc/{pid}/status").read_text().splitlines():
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) * 1024
    except OSError:
        pass
    return 0


def _plant_status(bag: Path) -> dict[str, str]:
    """The plant's last /diagnostics values before it finished (from the bag)."""
    from rosbags.highlevel import AnyReader

    last: dict[str, str] = {}
    with AnyReader([bag]) as reader:
        conns = [c for c in reader.connections if c.topic == topics.DIAGNOSTICS]
        for conn, _t, raw in reader.messages(connections=conns):
            for st in reader.deserialize(raw, conn.msgtype).status:
                if st.name.startswith("plant_sim:"):
                    kv = {k.key: k.value for k in st.values}
                    if kv.get("finished") != "true":
                        last = kv
    return last


def _run(scenario: Any, mode: str, bag: Path, duration: float, stall: bool) -> dict[str, Any]:
    reader = None
    if stall:
        script = Path(__file__).with_name("stalled_reader.py")
        reader = subprocess.Popen([sys.executable, str(script)], stdout=subprocess.PIPE, text=True)
    rss: dict[str, list[int]] = {}
    stopped = [False]

    def progress(_t: float) -> None:
        if reader is not None and not stopped[0]:
            os.kill(reader.pid, signal.SIGSTOP)  # the run has started: the reader stops reading
            stopped[0] = True
        for name, pid in _node_pids(bag.name).items():
            rss.setdefault(name, []).append(_rss(pid))

    try:
        res: GraphRunResult = run_graph(scenario, "ftc_on", bag, mode=mode, duration=duration, progress=progress)
    finally:
        if reader is not None:
            os.kill(reader.pid, signal.SIGCONT)
            reader.terminate()
            reader.wait(timeout=20)
    assert res.ok, res.logs
    assert not stall or stopped[0], "the reader was stopped during the run"
    plant = _plant_status(bag)
    samples = int(plant.get("samples_published", "0"))
    growth = max((max(v) - v[0] for v in rss.values() if v), default=0)
    return {
        "rate": res.cycles_per_s if mode == "lockstep" else samples / res.wall_time_s,
        "trips": int(plant.get("watchdog_trips", "0")),
        "rss_growth_mb": growth / MB,
        "rss_samples": min((len(v) for v in rss.values()), default=0),
    }


@pytest.mark.ros
@pytest.mark.timeout(3600)
@pytest.mark.parametrize("mode", ["lockstep", "realtime"])
def test_a_stopped_reader_does_not_stall_the_loop(scenario, tmp_path: Path, mode: str) -> None:  # type: ignore[no-untyped-def]
    duration = float(os.environ.get(f"EHA_STALL_{mode.upper()}_S", "20" if mode == "lockstep" else "60"))
    base = _run(scenario, mode, tmp_path / "base", duration, stall=False)
    stalled = _run(scenario, mode, tmp_path / "stalled", duration, stall=True)
    print(
        json.dumps(
            {
                "mode": mode,
                "duration_s": duration,
                "rate_ratio": round(stalled["rate"] / base["rate"], 3),
                "rate_base": round(base["rate"], 1),
                "rate_stalled": round(stalled["rate"], 1),
                "watchdog_trips_base": base["trips"],
                "watchdog_trips_stalled": stalled["trips"],
                "rss_growth_mb_base": round(base["rss_growth_mb"], 1),
                "rss_growth_mb_stalled": round(stalled["rss_growth_mb"], 1),
            }
        )
    )
    assert stalled["rss_samples"] >= 5, "node memory was sampled through the run"
    assert stalled["rate"] >= 0.9 * base["rate"], (base, stalled)
    assert stalled["trips"] <= 1.1 * base["trips"] + 2, (base, stalled)
    assert stalled["rss_growth_mb"] < 50.0, stalled
