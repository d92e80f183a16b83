"""Where a replay starts (tuning.sweep.segment_start, docs/tuning.md "Replay") and where `eha tune` writes.

A recording that starts in mid-motion is replayed from the recording itself (first position reading, pressure
readings); one that starts at the plant's start (stamp 0) from the configured start-up, bit for bit as before
and as the live observer. The replays run the node's whole stack as configured (tuning.sweep.Diagnosis), as
`eha tune` does. The graph-level check (`eha record` on a running graph, then `eha tune`) is
test/test_tune_live_recording.py."""

from __future__ import annotations

import dataclasses
import hashlib
import json
import shutil
from pathlib import Path

import numpy as np
import pytest

from eha_bringup.bag.reader import Recording, Segment, read_recording
from eha_bringup.bag.synthetic import write_closed_loop_bag
from eha_bringup.cli import main
from eha_bringup.commands.tune import bag_root
from eha_bringup.tuning import sweep
from eha_observer.config import ObserverConfig, load_params, load_plant_params
from eha_plant_sim.faults import StepFault

CUT = 3000  # samples: the mid-motion recording starts 3 s into the run
STACK = sweep.Diagnosis.from_params(load_params())  # the node's bank and estimate as configured: what eha tune runs
NO_ESTIMATE = {"adaptation.enabled": False}


@pytest.fixture(scope="module")
def sine_bag(tmp_path_factory: pytest.TempPathFactory) -> Path:
    bag = tmp_path_factory.mktemp("start") / "sine"
    write_closed_loop_bag(
        bag, duration=7.5, faults=[StepFault(name="a", start=6.5, end=7.0, value=0.1)], seed=3, observer_outputs=False
    )
    return bag


def later_part(rec: Recording, start: int) -> Recording:
    """`rec` from sample `start` on, as a recorder started then would have it (stamps kept: sim time)."""
    fields = {}
    for f in dataclasses.fields(rec):
        v = getattr(rec, f.name)
        fields[f.name] = v[start:].copy() if isinstance(v, np.ndarray) and v.shape[:1] == (rec.n,) else v
    fields["t"] = fields["t"] - fields["t"][0]
    fields["segments"] = (Segment(0, rec.n - start),)
    fields["name"] = f"{rec.name}_late"
    return dataclasses.replace(rec, **fields)


def test_segment_start_rule(sine_bag: Path) -> None:
    rec = read_recording(sine_bag, 1e-3)
    late = later_part(rec, CUT)
    assert sweep.segment_start(rec, 0) == "config"  # stamp 0: the plant's start
    assert sweep.segment_start(late, 0) == "recording"  # stamp 3 s: mid-run
    assert sweep.segment_start(late, 0, "config") == "config"
    assert sweep.segment_start(rec, 0, "recording") == "recording"
    with pytest.raises(sweep.TuningError, match="initial-state rule must be one of auto, config, recording"):
        sweep.segment_start(rec, 0, "sensor")


def test_mid_motion_recording_is_replayed_from_its_first_reading(sine_bag: Path) -> None:
    rec = read_recording(sine_bag, 1e-3)
    cfg = ObserverConfig.from_config()
    plant = load_plant_params("", cfg.sample_period)
    full = sweep.replay(rec, cfg, plant, diagnosis=STACK)
    late = later_part(rec, CUT)
    assert late.truth_position is not None and abs(late.truth_position[0] - 0.25) > 0.05  # far from rest
    rep = sweep.replay(late, cfg, plant, diagnosis=STACK)
    (st,) = rep.starts
    assert (st.k, st.rule, st.stamp_ns, st.position) == (0, "recording", CUT * 1_000_000, late.y[0, 0])
    assert rep.position[0] == late.y[0, 0]  # x_p = the sensor reading (not the truth, not 0.25 m)
    # After the late replay's own start-up calibration (2 s), its d^s is the full replay's up to the
    # calibration's averaging error (2 s of 15 mm noise: 0.34 mm std), and its position estimate is right.
    after = late.t >= 2.0
    no_fault = after & (late.t < 6.5 - CUT * 1e-3 - 0.05)  # before the fault (d^s decays for a while after it)
    assert np.nanmax(np.abs(rep.d[after] - full.d[CUT:][after])) < 1.5e-3
    assert np.nanmax(np.abs(rep.position[no_fault] - late.truth_position[no_fault])) < 1.5e-3
    bound_late = np.nanmax(np.abs(rep.d[no_fault]))
    bound_full_same = np.nanmax(np.abs(full.d[CUT:][no_fault]))
    assert bound_late == pytest.approx(bound_full_same, abs=1.5e-3)
    # The configured rest position instead (the old replay): the estimate starts ~0.1 m off and the
    # calibration gate keeps it off; d^s carries the difference.
    old = sweep.replay(late, cfg, plant, initial="config", diagnosis=STACK)
    assert old.starts[0].rule == "config"
    assert np.nanmax(np.abs(old.d[no_fault])) > 3 * bound_late


@pytest.fixture(scope="module")
def sine_bag_with_observer(tmp_path_factory: pytest.TempPathFactory) -> Path:
    bag = tmp_path_factory.mktemp("start_live") / "sine_live"
    # The live observer without the online estimate: its whole state is in the bag (x_p, v, d^s), so the
    # continuation is exact to the covariance. With the estimate, its covariance's correlations and its
    # sensitivities are not published either: test_mid_motion_recording_takes_the_live_online_estimate_too.
    fault = [StepFault(name="a", start=6.5, end=7.0, value=0.1)]
    write_closed_loop_bag(bag, duration=7.5, faults=fault, seed=3, observer_overrides=NO_ESTIMATE)
    return bag


def test_mid_motion_recording_continues_the_live_observer(sine_bag_with_observer: Path) -> None:
    """With the live observer's estimate in the bag, a start from the recording takes its x_p, v and d^s once
    its own calibration is over: d^s then continues the live one (no calibration offset, 0.34 mm std), so
    the no-fault bound is the live run's over the same samples, whatever the recording's start."""
    rec = read_recording(sine_bag_with_observer, 1e-3)
    assert rec.recorded_velocity is not None and np.isfinite(rec.recorded_velocity).all()
    cfg = ObserverConfig.from_config()
    bank_only = sweep.Diagnosis.from_params(load_params(NO_ESTIMATE))  # as the bag's live observer ran
    plant = load_plant_params("", cfg.sample_period)
    full = sweep.replay(
        rec, cfg, plant, diagnosis=bank_only
    )  # stamp 0: the configured start, = the live observer's d^s
    np.testing.assert_allclose(full.d, rec.recorded_fault_estimate, rtol=0, atol=1e-9)
    no_fault_full = (rec.t >= 5.0) & (rec.t < 6.45)
    for cut in (CUT, CUT + 217, CUT + 1000):  # three recording starts
        late = later_part(rec, cut)
        rep = sweep.replay(late, cfg, plant, diagnosis=bank_only)
        (st,) = rep.starts
        assert st.rule == "recording" and st.aligned_k == cfg.calibration_steps
        k = cfg.calibration_steps
        assert rep.d[k] == late.recorded_fault_estimate[k] and rep.position[k] == late.recorded_estimate[k]
        after = np.arange(late.n) >= k
        # From there the replay's d^s is the live one's to within 20 um (the covariance is the replay's own:
        # not published), against 1.5 mm without the live estimate (test above).
        assert np.nanmax(np.abs(rep.d[after] - full.d[cut:][after])) < 20e-6
        same = no_fault_full[cut:] & after
        assert np.nanmax(np.abs(rep.d[same])) == pytest.approx(np.nanmax(np.abs(full.d[cut:][same])), abs=20e-6)


def _live_stack_recording(cal: float) -> Recording:
    """A plant unlike the model (bulk modulus 0.7x, load 1.4x), 6 s of the sine, and what a live observer with
    the node's stack published over it: x_p, v, d^s every sample, the online estimate's factors and their std
    every 100 samples (/eha/observer/model_parameters at the diagnostics period)."""
    from eha_common.command_guard import CommandGuard
    from eha_observer.detector import FaultDetector
    from eha_observer.ekbuio import Ekbuio
    from eha_observer.isolation import IsolatingObserver, SensorIsolator, make_adapter
    from eha_observer.supervisor import SupervisedObserver
    from eha_observer.testbench import simulate
    from eha_plant_sim.config import PlantParams

    nominal = PlantParams.from_config({})
    overrides = {"model.bulk_modulus_max": 0.7 * nominal.bulk_modulus_max, "model.load_force": 1.4 * nominal.load_force}
    run = simulate("sine", 6.0, seed=4, feedback="truth", overrides=overrides)
    n = run.t.size
    values = load_params({"calibration_time": cal})
    cfg = ObserverConfig.from_params(values)
    plant = load_plant_params("", cfg.sample_period)
    stack = sweep.Diagnosis.from_params(values)
    obs = Ekbuio(cfg, plant)
    adapter = make_adapter(stack.adaptation, obs)
    assert adapter is not None
    fdi = IsolatingObserver(
        SupervisedObserver(obs, FaultDetector(stack.detector)), SensorIsolator(stack.isolation), adapter
    )
    guard = CommandGuard(plant.command_limit, "clamp")
    live = np.full((n, 3), np.nan)
    factors = np.full((n, 4), np.nan)
    std = np.full((n, 4), np.nan)
    volts = 0.0
    for k in range(n):
        out, _ = fdi.process(run.measured[k], run.valid[k], volts, initialise=k == 0)
        assert out.estimate is not None
        live[k] = out.estimate.position, out.estimate.velocity, out.estimate.sensor_fault
        if k % 100 == 0:
            factors[k, :3], std[k, :3] = adapter.factors, adapter.std
        volts, _ = guard.filter(float(run.voltage[k]))
    return Recording(
        path=Path("live_stack"),
        name="live_stack",
        sample_period=1e-3,
        stamp_ns=np.arange(n, dtype=np.int64) * 1_000_000,
        t=run.t.copy(),
        y=run.measured.copy(),
        valid=run.valid.copy(),
        command=run.voltage.copy(),
        u_prev=run.u_prev.copy(),
        command_missing=np.zeros(n, dtype=bool),
        segments=(Segment(0, n),),
        truth_fault=run.fault.copy(),
        truth_known=np.ones(n, dtype=bool),
        recorded_fault_estimate=live[:, 2].copy(),
        recorded_estimate=live[:, 0].copy(),
        recorded_velocity=live[:, 1].copy(),
        recorded_factors=factors,
        recorded_factor_std=std,
    )


def test_mid_motion_recording_takes_the_live_online_estimate_too() -> None:
    """On a plant unlike the model the live observer's online estimate has moved its factors away from 1 by
    the time a recording starts in mid-run; the replay takes them (and their std) at the alignment sample
    from /eha/observer/model_parameters, so after it its d^s is the live one's within 20 um (measured 10-11
    um); without them the replay's estimate starts again from the nominal model (measured 80-170 um off)."""
    cal = 0.5
    rec = _live_stack_recording(cal)
    values = load_params({"calibration_time": cal})
    cfg = ObserverConfig.from_params(values)
    plant = load_plant_params("", cfg.sample_period)
    stack = sweep.Diagnosis.from_params(values)
    full = sweep.replay(rec, cfg, plant, diagnosis=stack)
    np.testing.assert_array_equal(full.d, rec.recorded_fault_estimate)  # from the plant's start: the live d^s
    assert rec.recorded_factors is not None
    for cut in (CUT, CUT + 217):
        late = later_part(rec, cut)
        rep = sweep.replay(late, cfg, plant, diagnosis=stack)
        (st,) = rep.starts
        k = st.aligned_k
        assert k == cfg.calibration_steps
        published = np.flatnonzero(np.isfinite(rec.recorded_factors[: cut + k + 1, 0]))[-1]
        assert st.aligned_factors == dict(
            zip(("bulk_modulus", "friction", "load"), rec.recorded_factors[published, :3], strict=True)
        )
        assert abs(st.aligned_factors["bulk_modulus"] - 1.0) > 0.1  # far from nominal: the case needs the factors
        with_factors = np.nanmax(np.abs(rep.d[k:] - rec.recorded_fault_estimate[cut:][k:]))
        bare = dataclasses.replace(late, recorded_factors=None, recorded_factor_std=None)
        rep0 = sweep.replay(bare, cfg, plant, diagnosis=stack)
        assert rep0.starts[0].aligned_factors == {}
        without = np.nanmax(np.abs(rep0.d[k:] - rec.recorded_fault_estimate[cut:][k:]))
        assert with_factors < 20e-6 and without > 3 * with_factors, (with_factors, without)


def test_recording_from_the_plant_start_replays_as_before(sine_bag: Path) -> None:
    rec = read_recording(sine_bag, 1e-3)
    cfg = ObserverConfig.from_config()
    plant = load_plant_params("", cfg.sample_period)
    auto = sweep.replay(rec, cfg, plant, diagnosis=STACK)
    config = sweep.replay(rec, cfg, plant, initial="config", diagnosis=STACK)
    assert [s.rule for s in auto.starts] == ["config"]
    assert np.array_equal(auto.d, config.d, equal_nan=True)
    # Starting it from the recording instead gives the same d^s after the calibration, up to its averaging error.
    own = sweep.replay(rec, cfg, plant, initial="recording", diagnosis=STACK)
    after = rec.t >= 2.0
    assert np.nanmax(np.abs(own.d[after] - auto.d[after])) < 1.5e-3


def digest(paths: list[Path]) -> dict[str, str]:
    return {str(p): hashlib.sha256(p.read_bytes()).hexdigest() for p in paths}


def test_tune_a_bare_mcap_from_the_folder_holding_it(
    sine_bag: Path, tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    work = tmp_path / "work"
    work.mkdir()
    (mcap,) = sine_bag.glob("*.mcap")
    shutil.copy(mcap, work / "run.mcap")
    before = digest([work / "run.mcap"])
    monkeypatch.chdir(work)
    assert main(["tune", "--no-progress", "--no-plot", "run.mcap"]) == 0  # default output: tuning/tune_<time>
    out = capsys.readouterr().out
    (made,) = (work / "tuning").iterdir()
    assert json.loads((made / "tune.json").read_text())["recordings"][0]["name"] == "run"
    assert f"wrote {Path('tuning') / made.name}/" in out
    assert digest([work / "run.mcap"]) == before
    assert bag_root(Path("run.mcap")) == (work / "run.mcap").resolve()
    # A storage file of a rosbag2 bag directory belongs to that directory: no output inside it.
    assert bag_root(mcap) == sine_bag.resolve()
    assert main(["tune", "--no-progress", "--no-plot", str(mcap), "-o", str(sine_bag / "out")]) == 2
    assert "lies inside the input bag" in capsys.readouterr().err
    assert not (sine_bag / "out").exists()
    # Without metadata.yaml (a recorder killed before writing it) the rosbag2 file name still tells.
    broken = tmp_path / "broken"
    broken.mkdir()
    shutil.copy(mcap, broken / "broken_0.mcap")
    assert bag_root(broken / "broken_0.mcap") == broken.resolve()
