"""`eha campaign` on a real Dask cluster of separate processes (a `dask scheduler` and two `dask worker`
processes on localhost, started and stopped here), against the same 40-run campaign on a LocalCluster:

* the Parquet tables are identical (the runs are deterministic and the table holds only what the spec fixes);
* one worker is killed (SIGKILL) while the campaign runs: the scheduler reports the task it was processing,
  that task is re-run on the other worker, no run is lost and the table is still identical;
* re-running the spec against the cluster computes 0 runs and leaves every stored record untouched.

Short runs (1.5 s of sim time, observer calibration 0.3 s, ~0.1 CPU-s each): the time goes into starting
five Python processes that load the compiled kernels (LocalCluster's two workers, the two cluster workers,
the campaign process); with the machine shared by ~25 other busy processes (load ~30) it took 8-16 minutes.
"""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

pytest.importorskip("distributed")
pq = pytest.importorskip("pyarrow.parquet")

SPEC = """
campaign:
  description: "cluster test: 40 short runs"
  duration: 1.5
  seed: 7
  transient: 0.3
seeds: {range: [1, 5]}
faults:
  additive: {kind: step, sensor: position, magnitude: 0.06, onset: 1.0}
  degraded: {kind: gain, magnitude: 0.7, onset: 1.0}
mismatch:
  bulk_modulus: {params: [bulk_modulus_max], scale: [0.8, 1.2]}
references:
  sine: {type: sine}
ftc: [true, false]
detector:
  kappa: {geomspace: [0.002, 0.2, 50]}
  persistence: [1, 5]
  target_false_alarm_rate: 100.0
params:
  observer: {calibration_time: 0.3}
"""


def _dask_cli(*args: str) -> list[str]:
    return [sys.executable, "-m", "dask", *args]


def _wait_for(pred, timeout: float, what: str) -> None:  # type: ignore[no-untyped-def]
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if pred():
            return
        time.sleep(0.2)
    raise AssertionError(f"timed out after {timeout} s waiting for {what}")


@pytest.fixture
def cluster(tmp_path: Path):  # type: ignore[no-untyped-def]
    """A scheduler and two single-threaded workers, each its own process; stopped by their pids at the end."""
    sched_file = tmp_path / "scheduler.json"
    logs = tmp_path / "logs"
    logs.mkdir()
    env = dict(os.environ)
    procs: dict[str, subprocess.Popen[bytes]] = {}
    procs["scheduler"] = subprocess.Popen(
        _dask_cli(
            "scheduler", "--host", "127.0.0.1", "--port", "0", "--no-dashboard", "--scheduler-file", str(sched_file)
        ),
        stdout=subprocess.DEVNULL,
        stderr=(logs / "scheduler.log").open("wb"),
        env=env,
    )
    try:
        _wait_for(sched_file.is_file, 60, "the scheduler file")
        address = json.loads(sched_file.read_text())["address"]
        for name in ("w1", "w2"):
            procs[name] = subprocess.Popen(
                _dask_cli(
                    "worker",
                    address,
                    "--nthreads",
                    "1",
                    "--nworkers",
                    "1",
                    "--no-nanny",
                    "--no-dashboard",
                    "--name",
                    name,
                ),
                stdout=subprocess.DEVNULL,
                stderr=(logs / f"{name}.log").open("wb"),
                env=env,
            )
        from distributed import Client

        with Client(address, timeout=60) as c:
            c.wait_for_workers(2, timeout=120)
            workers = {w["name"]: a for a, w in c.scheduler_info()["workers"].items()}
        yield address, procs, workers
    finally:
        for p in procs.values():
            if p.poll() is None:
                p.send_signal(signal.SIGTERM)
        for p in procs.values():
            try:
                p.wait(timeout=20)
            except subprocess.TimeoutExpired:
                p.kill()
                p.wait(timeout=10)


def _records(out: Path) -> dict[str, dict]:
    return (
        {p.stem: json.loads(p.read_text()) for p in (out / "runs").glob("*/*.json")} if (out / "runs").is_dir() else {}
    )


@pytest.mark.timeout(2400)  # minutes when many other jobs share the two cores (see module docstring)
def test_campaign_on_a_cluster_matches_localcluster_survives_a_killed_worker_and_resumes(tmp_path: Path, cluster):  # type: ignore[no-untyped-def]
    from distributed import Client

    from eha_bringup.campaign.report import run_campaign

    address, procs, workers = cluster
    spec = tmp_path / "cluster40.yaml"
    spec.write_text(SPEC)

    local = run_campaign(spec, tmp_path / "local", workers=2, progress=False, plot=False)
    assert local.execution.planned == 40 and local.execution.computed == 40

    out = tmp_path / "remote"
    log = (tmp_path / "campaign.log").open("wb")
    camp = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "eha_bringup.cli",
            "campaign",
            str(spec),
            "-o",
            str(out),
            "--scheduler",
            address,
            "--no-plot",
            "--no-progress",
        ],
        stdout=log,
        stderr=subprocess.STDOUT,
    )
    try:
        # Kill worker w1 (SIGKILL: no goodbye to the scheduler) once the campaign is under way.
        _wait_for(lambda: camp.poll() is not None or len(_records(out)) >= 8, 600, "8 stored runs")
        stored_at_kill = len(_records(out))
        procs["w1"].send_signal(signal.SIGKILL)
        procs["w1"].wait(timeout=20)
        rc = camp.wait(timeout=1500)
    finally:
        if camp.poll() is None:
            camp.kill()
            camp.wait(timeout=10)
    assert rc == 0, (tmp_path / "campaign.log").read_text()
    assert stored_at_kill < 40  # the kill happened mid-campaign

    # The scheduler saw w1 go while it was processing a run; that run is stored (it was re-run on w2).
    with Client(address, timeout=30) as c:
        events = [msg for _, msg in c.get_events("all") if isinstance(msg, dict)]
    removed = [e for e in events if e.get("action") == "remove-worker" and e.get("worker") == workers["w1"]]
    assert removed, events
    lost = [str(k) for e in removed for k in e.get("processing-tasks", ())]
    assert any(k.startswith("eha-run-") for k in lost), removed
    recs = _records(out)
    assert len(recs) == 40
    for k in lost:
        assert k.removeprefix("eha-run-") in recs

    # Same table as on the LocalCluster: every column, every value, bit for bit.
    t_local = pq.read_table(tmp_path / "local" / "table.parquet")
    t_remote = pq.read_table(out / "table.parquet")
    assert t_local.num_rows == 40 * 2 * 50
    assert t_local.equals(t_remote)

    # A re-run of the spec computes nothing and leaves the records as they were.
    mtimes = {p: p.stat().st_mtime_ns for p in (out / "runs").glob("*/*.json")}
    again = run_campaign(spec, out, scheduler=address, progress=False, plot=False)
    assert again.execution.computed == 0 and again.execution.cached == 40
    assert {p: p.stat().st_mtime_ns for p in (out / "runs").glob("*/*.json")} == mtimes
    assert pq.read_table(out / "table.parquet").equals(t_local)
