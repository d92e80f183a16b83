"""`eha tune` on a bag that `eha record` took from a running graph (issue 26): the recording starts in
mid-motion, a fault comes later. The replay initialises from the recording itself (the first position
reading, the pressure readings; docs/tuning.md "Replay"), so the recommended kappa and the detections equal
those of the `eha run` bag of the same run, which starts at the plant's start (stamp 0: the configured rest
position, bit for bit the live observer).

Before: the replay started every recording at the configured rest position 0.25 m; on a mid-motion recording
d^s sat tens of mm off and the recommended kappa was several times the real bound. The last assertion
shows that start (`--initial config`) still gives that wrong answer, so this test fails on the old code.

Why within 5 % (docs/tuning.md "Replay"): after its own start-up calibration the live replay takes the
live observer's recorded x_p, v and d^s (the calibration's average of 15 mm-noise readings alone knows the
position to 0.34 mm, which moved the recommended kappa by -6 % to +17 % with the recording's start), so its
d^s is the run bag's on the samples both have; the bounds then differ only where the run bag's largest
no-fault |d^s| lies before the live replay's evaluation starts. The record starts at sim time >= 3 s, when
the piston is >= 4 cm above the rest position on the 0.25-0.41 m triangle."""

from __future__ import annotations

import json
import os
import signal
import sys
from pathlib import Path

import numpy as np
import pytest

from eha_bringup.bag.reader import read_recording
from eha_bringup.cli import main
from eha_bringup.graph.run import run_graph
from eha_bringup.graph.testing import PATIENT_LOCKSTEP, Proc
from eha_bringup.scenario.definition import load_scenario
from eha_common.testing import random_domain_id

# s, sim time: the dead sensor (gain 0), as gain_zero_saw's but later. `eha record` joins the lockstep run after
# its start-up and discovery (seconds of wall time under load, while the ring runs ~1 sim-s per wall-s); the
# fault comes well after that, with fault-free evidence before it.
FAULT_AT = 16.0
RECORD_FROM = 3.0  # s, sim time at which `eha record` is started (it records from its discovery on)
SCENARIO = f"""
scenario:
  description: saw with a dead position sensor later (tuning from a live recording)
  duration: {FAULT_AT + 1.0}
  seed: 2
  variants:
    ftc_on: {{ftc_switch: {{enabled: true}}}}
plant_sim:
  ros__parameters:
    faults:
      names: [dead_sensor]
      dead_sensor: {{kind: gain, sensor: position, start: {FAULT_AT}, end: .inf, value: 0.0}}
controller:
  ros__parameters:
    reference:
      type: saw
      # 0.25 -> 0.41 m and back, from its lowest point (the rest position: no start-up step) at 0.05 Hz: within
      # the run the piston never returns to the rest position, so wherever the recording starts it is far from
      # it (a start there would not show the old start's error)
      saw: {{offset: 0.33, amplitude: 0.08, frequency: 0.05, phase: -1.5707963267948966}}
"""


def tune(bag: Path, out: Path, capfd: pytest.CaptureFixture[str], *extra: str) -> tuple[dict, str]:  # type: ignore[type-arg]
    rc = main(["tune", "--no-progress", "--no-plot", str(bag), "-o", str(out), *extra])
    text = capfd.readouterr().out
    assert rc == 0, text
    return json.loads((out / "tune.json").read_text()), text


def at_recommendation(doc: dict) -> list[tuple[float, bool, float]]:  # type: ignore[type-arg]
    """(onset stamp-free: s since the fault's onset is 0, detected, delay) of every fault at the recommended kappa."""
    best = doc["best"]
    k = best["recommended_kappa_m"]
    return [
        (f["onset_s"], f["detected"], f["delay_s"])
        for f in doc["faults"]
        if f["kappa_m"] == k and f["persistence"] == best["setting"]["persistence"]
    ]


@pytest.mark.ros
def test_tune_on_a_live_mid_motion_recording_equals_the_run_bag(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capfd: pytest.CaptureFixture[str]
) -> None:
    monkeypatch.setenv("ROS_DOMAIN_ID", str(random_domain_id()))
    monkeypatch.setenv("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    (tmp_path / "s.yaml").write_text(SCENARIO)
    scenario = load_scenario(str(tmp_path / "s.yaml"))
    live = tmp_path / "live"
    env = dict(os.environ, PYTHONUNBUFFERED="1")
    procs: list[Proc] = []

    def progress(t: float) -> None:  # sim time of the running graph
        if not procs and t >= RECORD_FROM:
            procs.append(Proc([sys.executable, "-m", "eha_bringup.cli", "record", "-o", str(live)], env))

    try:
        res = run_graph(
            scenario, "ftc_on", tmp_path / "run", mode="lockstep", progress=progress, overrides=PATIENT_LOCKSTEP
        )
    finally:
        for p in procs:
            p.p.send_signal(signal.SIGINT)  # the user's Ctrl-C: the recorder closes the bag
    assert res.ok, res.logs
    assert procs, "the graph never reached the sim time at which the recorder starts"
    rc = procs[0].wait(60)
    assert rc in (0, 130), procs[0].text()

    run_rec = read_recording(tmp_path / "run", 1e-3)
    live_rec = read_recording(live, 1e-3)
    assert int(run_rec.stamp_ns[0]) == 0  # the run bag starts at the plant's start
    start_s = int(live_rec.stamp_ns[0]) * 1e-9
    assert RECORD_FROM <= start_s < FAULT_AT - 3.0, start_s  # mid-motion, with fault-free evidence before the fault
    assert live_rec.truth_position is not None
    truth = live_rec.truth_position[np.isfinite(live_rec.truth_position)]  # the first samples may precede truth's
    assert abs(float(truth[0]) - 0.25) > 0.02  # far from the rest position: the old start was wrong

    run_doc, run_text = tune(tmp_path / "run", tmp_path / "tune_run", capfd)
    live_doc, live_text = tune(live, tmp_path / "tune_live", capfd)
    assert "replay start" not in run_text  # stamp 0: the configured start-up, as the live observer
    # The first usable position reading (a recorder that joins late may see the pressures a few samples first).
    first = int(np.flatnonzero(live_rec.valid[:, 0] & np.isfinite(live_rec.y[:, 0]))[0])
    assert f"replay start: live: from the recording at t = {first * 1e-3:.3f} s" in live_text, live_text
    (start,) = live_doc["recordings"][0]["replay_start"]
    assert start["rule"] == "recording" and start["position_m"] == pytest.approx(float(live_rec.y[first, 0]))
    # The live observer's estimate is in the recording: the replay took it after its calibration (2 s).
    assert start["aligned_to_live_observer_t_s"] == pytest.approx(first * 1e-3 + 2.0, abs=2e-3), start
    assert "are the live observer's recorded estimate" in live_text
    assert run_doc["recordings"][0]["replay_start"][0]["rule"] == "config"

    k_run = run_doc["best"]["recommended_kappa_m"]
    k_live = live_doc["best"]["recommended_kappa_m"]
    assert k_live == pytest.approx(k_run, rel=0.05), (k_run, k_live)
    # The same detections: the one fault, at the same stamp, flagged with the same delay.
    (f_run,) = at_recommendation(run_doc)
    (f_live,) = at_recommendation(live_doc)
    assert f_run[1] and f_live[1]
    assert f_run[0] == pytest.approx(FAULT_AT, abs=1e-6)
    assert f_live[0] + start_s == pytest.approx(FAULT_AT, abs=1e-6)
    assert f_live[2] == pytest.approx(f_run[2], abs=2e-3)

    # The old start (the configured rest position on a mid-motion recording) is far off.
    old_doc, _ = tune(live, tmp_path / "tune_old", capfd, "--initial", "config")
    assert old_doc["best"]["recommended_kappa_m"] > 2.0 * k_run
    assert np.isfinite(k_run) and k_run < 0.03
