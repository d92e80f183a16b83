"""tuning core without ROS: the sorted-search evaluation equals the node's stateful detector sample by sample,
replay equals the observer stepped like the node, labels follow hand-derived episode / fault-free masks, the
seed rule is bound * (1 + margin), the Rice fit recovers and extrapolates rates, and a kappa sweep never
re-runs the filter (cost independent of the number of thresholds)."""

from __future__ import annotations

import dataclasses
import math

import numpy as np
import pytest
from scipy.signal import lfilter

from eha_bringup.bag.reader import Recording, Segment
from eha_bringup.tuning import sweep as tuning
from eha_common.command_guard import CommandGuard
from eha_observer.config import DetectorConfig, ObserverConfig, load_plant_params
from eha_observer.detector import FaultDetector
from eha_observer.ekbuio import Ekbuio
from eha_observer.supervisor import SupervisedObserver
from eha_observer.testbench import simulate
from eha_plant_sim.faults import StepFault

CAL = 0.1  # s of start-up calibration in these tests


def fake_replay(d: np.ndarray, streams: tuple[tuple[int, int], ...]) -> tuning.Replay:
    n = d.size
    return tuning.Replay(d, d, np.ones(n, dtype=bool), np.zeros(n, dtype=bool), streams)


def reference_figures(d, streams, ff, episodes, cfg: DetectorConfig):  # type: ignore[no-untyped-def]
    """The node's rule: FaultDetector.update sample by sample, reset at every stream start."""
    flags = np.zeros(d.size, dtype=bool)
    for a, b in streams:
        det = FaultDetector(cfg)
        for i in range(a, b):
            flags[i] = det.update(float(d[i]))
    starts = {a for a, _ in streams}
    alarms = sum(1 for i in np.flatnonzero(ff & flags) if i in starts or not (ff[i - 1] and flags[i - 1]))
    first = []
    for ep in episodes:
        idx = np.flatnonzero(flags[ep.start : ep.detect_stop])
        first.append(int(idx[0]) if idx.size else -1)
    return alarms, int((ff & flags).sum()), first


@pytest.mark.parametrize(
    "cfg",
    [
        DetectorConfig(persistence=1),
        DetectorConfig(persistence=3),
        DetectorConfig(persistence=7),
        DetectorConfig(persistence=2, release_ratio=0.6, release_persistence=4),  # hysteresis: state machine
        DetectorConfig(persistence=2, latch=True),
    ],
    ids=["N1", "N3", "N7", "hysteresis", "latch"],
)
def test_evaluation_equals_the_nodes_detector_sample_by_sample(cfg: DetectorConfig) -> None:
    rng = np.random.default_rng(11)
    n = 3000
    d = lfilter([0.2], [1.0, -0.8], rng.standard_normal(n)) * 0.01
    d[1500:1600] += 0.05  # a fault
    d[2500:2520] += 0.04
    d[700] = np.nan  # a broken estimate counts as above every threshold
    streams = ((0, 1200), (1200, n))  # the detector restarts at 1200 (observer re-initialised)
    ff = np.ones(n, dtype=bool)
    ff[1500:1900] = False
    ff[2500:2800] = False
    ff[100:150] = False
    episodes = (
        tuning.FaultEpisode(1500, 1600, 1900, 1.5, 1.6, 0.05, "truth"),
        tuning.FaultEpisode(2500, 2520, 2800, 2.5, 2.52, 0.04, "truth"),
    )
    labels = tuning.Labels(ff, episodes, "truth", ff.sum() * 1e-3)
    ev = tuning.DetectorEvaluator(fake_replay(d, streams), labels, cfg)
    kappas = [0.002, 0.005, 0.01, 0.015, 0.02, 0.03, 0.045, 0.06]
    figs = ev.evaluate(kappas)
    for i, k in enumerate(kappas):
        alarms, flagged, first = reference_figures(d, streams, ff, episodes, cfg.replace(kappa=k))
        assert figs.false_alarms[i] == alarms, k
        assert figs.flagged_ff[i] == flagged, k
        assert figs.first_flag[i].tolist() == first, k
    # bound: the largest N-sample window minimum of |d^s| over fault-free samples (NaN counts as infinite)
    mag = np.where(np.isnan(d), np.inf, np.abs(d))
    wins = [mag[i - cfg.persistence + 1 : i + 1].min() for a, b in streams for i in range(a + cfg.persistence - 1, b)]
    idx = [i for a, b in streams for i in range(a + cfg.persistence - 1, b)]
    assert ev.bound == max(w for w, i in zip(wins, idx, strict=True) if ff[i])
    assert (ev.bound == math.inf) == (cfg.persistence == 1)  # sample 700 is fault-free and NaN


def test_bound_is_the_max_over_fault_free_samples_and_the_seed_rule_adds_the_margin() -> None:
    rng = np.random.default_rng(3)
    d = rng.normal(0.0, 0.004, 5000)
    d[3000:3200] = 0.08
    ff = np.ones(5000, dtype=bool)
    ff[3000:3700] = False
    ep = (tuning.FaultEpisode(3000, 3200, 3700, 3.0, 3.2, 0.08, "truth"),)
    ev = tuning.DetectorEvaluator(fake_replay(d, ((0, 5000),)), tuning.Labels(ff, ep, "truth", 4.3), DetectorConfig())
    bound = float(np.max(np.abs(d[ff])))
    assert ev.bound == bound
    rec, _ = tuning.recommend(tuning.Setting(), [ev], [1e-3], tuning.Options(margin=0.25))
    assert rec.kappa_seed == pytest.approx(1.25 * bound, rel=1e-15) and rec.kappa == rec.kappa_seed
    # Just above the bound: no false alarm; the fault (0.08 m) is flagged at its first sample.
    fig = ev.evaluate([bound * 1.0000001, bound * 0.999])
    assert fig.false_alarms[0] == 0 and fig.first_flag[0, 0] == 0 and fig.false_alarms[1] >= 1


def test_rate_fit_recovers_the_rice_parameters_from_exact_counts() -> None:
    a, b, hours = 12.0, 4.0e4, 0.5
    k = np.linspace(0.004, 0.016, 40)
    counts = np.round(hours * np.exp(a - b * k**2))
    fit = tuning.fit_alarm_rate(k, counts, hours, tail_from=0.0)
    assert fit is not None
    assert fit.a == pytest.approx(a, rel=1e-3) and fit.b == pytest.approx(b, rel=1e-3)
    assert fit.kappa_for(1.0) == pytest.approx(math.sqrt(a / b), rel=1e-3)


def test_rice_extrapolation_predicts_rates_far_beyond_the_evidence() -> None:
    # A Gaussian AR(1) d^s (std 10 mm, correlation time 10 samples): fit on 100 s, check against 50 min.
    rng = np.random.default_rng(7)
    n = 3_000_000
    x = lfilter([0.1], [1.0, -0.9], rng.standard_normal(n)) * 0.01 / math.sqrt(0.01 / 0.19)

    def ev(v: np.ndarray) -> tuning.DetectorEvaluator:
        lab = tuning.Labels(np.ones(v.size, dtype=bool), (), "truth", v.size * 1e-3)
        return tuning.DetectorEvaluator(fake_replay(v, ((0, v.size),)), lab, DetectorConfig())

    part, full = ev(x[:100_000]), ev(x)
    rec, _ = tuning.recommend(tuning.Setting(), [part], [1e-3], tuning.Options(target_rate_per_hour=1.0))
    assert rec.target_method == "extrapolated" and rec.fit is not None
    assert 1.0 / math.sqrt(2.0 * rec.fit.b) == pytest.approx(0.01, rel=0.05)  # sigma of the process
    ks = np.linspace(rec.fit.kappa_hi, 0.05, 12)  # beyond every threshold the fit saw alarms at
    counts = full.evaluate(ks).false_alarms
    hours = n * 1e-3 / 3600.0
    checked = [(k, c) for k, c in zip(ks, counts, strict=True) if c >= 30]
    assert len(checked) >= 3
    for k, c in checked:
        assert 0.5 < rec.fit.rate(k) / (c / hours) < 2.0, (k, c)
    assert rec.hours_to_demonstrate == pytest.approx(2.9957, rel=1e-4)  # -ln(0.05) / 1 per hour


def recording_of(run, segments: tuple[Segment, ...], name: str = "r") -> Recording:  # type: ignore[no-untyped-def]
    n = run.t.size
    return Recording(
        path=__import__("pathlib").Path(name),
        name=name,
        sample_period=1e-3,
        stamp_ns=np.arange(n, dtype=np.int64) * 1_000_000,
        t=run.t.copy(),
        y=run.measured.copy(),
        valid=run.valid.copy(),
        command=run.voltage.copy(),
        u_prev=run.u_prev.copy(),
        command_missing=np.zeros(n, dtype=bool),
        segments=segments,
        truth_fault=run.fault.copy(),
        truth_known=np.ones(n, dtype=bool),
    )


@pytest.fixture(scope="module")
def base_run():  # type: ignore[no-untyped-def]
    return simulate("sine", 0.6, faults=[StepFault(name="s", start=0.4, value=0.05)], seed=2, feedback="truth")


@pytest.fixture
def short_run(base_run):  # type: ignore[no-untyped-def]
    """A fresh copy per test (tests edit the arrays)."""
    fields = {f.name: getattr(base_run, f.name) for f in dataclasses.fields(base_run)}
    return type(base_run)(**{k: v.copy() if isinstance(v, np.ndarray) else v for k, v in fields.items()})


@pytest.mark.parametrize(("policy", "trace_bound"), [("clamp", 100.0), ("reject", 100.0), ("clamp", 3e-5)])
def test_replay_equals_the_supervised_observer_fed_like_the_node(short_run, policy: str, trace_bound: float) -> None:  # type: ignore[no-untyped-def]
    """Reference: the node's own per-sample path (CommandGuard + SupervisedObserver, eha_observer.supervisor).
    trace_bound 3e-5: the covariance check fails right after the calibration, on every sample from then on
    (reset and re-initialise from the same sample each time), which the batch kernel does not check."""
    run = short_run
    run.valid[:3, 0] = False  # no position in the first samples: the known start position initialises anyway
    run.measured[:3, 0] = np.nan
    run.valid[200, 1:] = False
    run.voltage[150:160] = 25.0  # beyond the 10 V limit: clamped, or rejected (last valid held)
    rec = recording_of(run, (Segment(0, 300), Segment(300, 600)))
    cfg = ObserverConfig.from_config({"calibration_time": CAL, "health.max_covariance_trace": trace_bound})
    plant = load_plant_params("", cfg.sample_period)
    rep = tuning.replay(rec, cfg, plant, command_policy=policy)
    expected = np.full(600, np.nan)
    failures = 0
    for a, b in ((0, 300), (300, 600)):
        guard = CommandGuard(plant.command_limit, policy)
        sup = SupervisedObserver(Ekbuio(cfg, plant), FaultDetector())
        volts = 0.0
        for k in range(a, b):
            # The node restarts a stream in mid-run from the reading (observer_node `mid_run`): only a stream
            # that starts at stamp 0 (the plant's start) uses the known start position.
            start = k == a
            out = sup.process(
                rec.y[k], rec.valid[k], volts, initialise=start, from_sensor=start and rec.stamp_ns[k] != 0
            )
            if out.estimate is not None:
                expected[k] = out.estimate.sensor_fault
            failures += out.failure is not None
            volts, _ = guard.filter(float(rec.command[k]))  # the command of k, held over [t_k, t_k+1]
    np.testing.assert_array_equal(rep.d, expected)
    assert len(rep.failures) == failures
    if trace_bound == 100.0:
        assert failures == 0 and rep.streams == ((0, 300), (300, 600))
        assert rep.processed[:3].all() and rep.calibrating[:100].all() and not rep.calibrating[100]
    else:
        assert failures > 100 and len(rep.streams) == failures + 2


@pytest.fixture(scope="module")
def mismatched_run():  # type: ignore[no-untyped-def]
    """A plant whose bulk modulus and load differ from the observer's model, p_1 reading offset at 1.2 s."""
    from eha_plant_sim.config import PlantParams

    nominal = PlantParams.from_config({})
    overrides = {"model.bulk_modulus_max": 0.7 * nominal.bulk_modulus_max, "model.load_force": 1.4 * nominal.load_force}
    faults = [StepFault(name="p", sensor="p1", start=1.2, value=15e5)]
    return simulate("sine", 2.4, faults=faults, seed=5, feedback="truth", overrides=overrides)


def test_replay_through_the_stack_equals_the_isolating_observer_fed_like_the_node(mismatched_run) -> None:  # type: ignore[no-untyped-def]
    """Reference: the node's per-sample stack (CommandGuard + IsolatingObserver: SupervisedObserver, online
    estimate, SensorIsolator). With the estimate on and a p_1 fault the bank isolates, d^s is the stack's and
    not the bare EKBUIO's; the compiled replay must give it bit for bit, and the same isolations."""
    from eha_observer.config import load_params
    from eha_observer.isolation import IsolatingObserver, SensorIsolator, make_adapter

    run = mismatched_run
    run.valid[300:303, 2] = False  # a few dropped P_h readings
    rec = recording_of(run, (Segment(0, 1800), Segment(1800, 2400)))
    values = load_params({"calibration_time": CAL, "adaptation.enabled": True})
    cfg = ObserverConfig.from_params(values)
    diagnosis = tuning.Diagnosis.from_params(values)
    assert diagnosis.acts and diagnosis.adaptation.active and diagnosis.isolation.enabled
    plant = load_plant_params("", cfg.sample_period)
    rep = tuning.replay(rec, cfg, plant, diagnosis=diagnosis)
    expected = np.full(rec.n, np.nan)
    isolated = np.zeros((rec.n, 4), dtype=bool)
    factors = []
    for a, b in ((0, 1800), (1800, 2400)):
        guard = CommandGuard(plant.command_limit, "clamp")
        obs = Ekbuio(cfg, plant)
        adapter = make_adapter(diagnosis.adaptation, obs)
        fdi = IsolatingObserver(
            SupervisedObserver(obs, FaultDetector(diagnosis.detector)), SensorIsolator(diagnosis.isolation), adapter
        )
        volts = 0.0
        for k in range(a, b):
            start = k == a
            out, iso = fdi.process(
                rec.y[k], rec.valid[k], volts, initialise=start, from_sensor=start and rec.stamp_ns[k] != 0
            )
            if out.estimate is not None:
                expected[k] = out.estimate.sensor_fault
            if iso is not None:
                isolated[k] = iso.isolated
            volts, _ = guard.filter(float(rec.command[k]))
        assert adapter is not None
        factors.append(adapter.factors)
    np.testing.assert_array_equal(rep.d, expected)
    assert rep.isolated is not None
    np.testing.assert_array_equal(rep.isolated, isolated)
    assert rep.isolated[1000:1800, 1].any() and not rep.isolated[:1200, 1:].any()  # p1 isolated after its fault
    # The estimate moved (the trust region lets it go at most 2 per s: ~0.03 in 1.8 s of this run), so this is
    # not the nominal model's d^s: the bare replay's differs.
    assert np.max(np.abs(factors[0] - 1.0)) > 0.01, factors[0]
    bare = tuning.replay(rec, cfg, plant)
    assert bare.isolated is None and np.nanmax(np.abs(bare.d - rep.d)) > 1e-4


def test_labels_from_truth_merge_close_faults_and_skip_calibration_and_settling() -> None:
    n = 3000
    f = np.zeros(n)
    f[1000:1200] = 0.03
    f[1250:1400] = -0.05  # 50 samples after the first: < merge gap 0.1 s -> one fault
    f[2000:2100] = 0.02
    f[2050:2060] = np.nan  # dropped readings during the fault: still faulty
    run = type("R", (), {})()
    run.t = np.arange(n) * 1e-3
    run.measured = np.zeros((n, 4))
    run.valid = np.ones((n, 4), dtype=bool)
    run.voltage = np.zeros(n)
    run.u_prev = np.zeros(n)
    run.fault = f
    rec = recording_of(run, (Segment(0, n),))
    rep = tuning.Replay(np.zeros(n), np.zeros(n), np.ones(n, dtype=bool), np.arange(n) < 500, ((0, n),))
    lab = tuning.label_recording(rec, rep, None, settle_s=0.3, merge_gap_s=0.1)
    got = [(e.start, e.stop, e.detect_stop, e.magnitude) for e in lab.episodes]
    assert got == [(1000, 1400, 1700, 0.05), (2000, 2100, 2400, 0.02)]
    want = np.zeros(n, dtype=bool)
    want[500:1000] = want[1700:2000] = want[2400:] = True
    np.testing.assert_array_equal(lab.fault_free, want)
    assert lab.fault_free_s == pytest.approx(want.sum() * 1e-3) and lab.source == "truth"
    # User windows replace the truth: fault-free 0.6-0.9 s, a fault from 2.0 s to 2.1 s.
    spec = tuning.LabelSpec(fault_free=(tuning.Window(0.6, 0.9),), faults=(tuning.Window(2.0, 2.1),))
    lw = tuning.label_recording(rec, rep, spec, settle_s=0.3)
    assert [(e.start, e.stop, e.source) for e in lw.episodes] == [(2000, 2100, "window")]
    assert math.isnan(lw.episodes[0].magnitude) and lw.fault_free.sum() == 300 and "not used" in lw.note


def test_kappa_and_persistence_sweeps_reuse_one_replay_per_noise_setting(short_run, monkeypatch) -> None:  # type: ignore[no-untyped-def]
    rec = recording_of(short_run, (Segment(0, 600),))
    cfg = ObserverConfig.from_config({"calibration_time": CAL})
    plant = load_plant_params("", cfg.sample_period)
    calls: list[float] = []
    real = tuning.replay

    def counting(r, c, p, progress=None, policy="clamp", initial="auto", diagnosis=None):  # type: ignore[no-untyped-def]
        calls.append(c.process_noise[0])
        return real(r, c, p, progress, policy, initial, diagnosis)

    monkeypatch.setattr(tuning, "replay", counting)
    det = DetectorConfig()
    few = tuning.tune([rec], cfg, det, plant, tuning.Grid(kappas=(0.01, 0.02, 0.03)))
    assert len(calls) == 1
    many = tuning.tune(
        [rec], cfg, det, plant, tuning.Grid(kappas=tuple(np.linspace(0.005, 0.1, 300)), persistence=(1, 4, 9))
    )
    assert len(calls) == 2  # 900 (kappa, N) points, one more replay
    both = tuning.tune([rec], cfg, det, plant, tuning.Grid(kappas=(0.02,), q_scales=(0.5, 2.0), r_scales=(1.0, 3.0)))
    assert len(calls) == 6  # 4 noise settings: one replay each
    assert sorted({c / cfg.process_noise[0] for c in calls[2:]}) == pytest.approx([0.5, 2.0])
    again = tuning.tune([rec], cfg, det, plant, tuning.Grid(kappas=(0.02, 0.04), persistence=(2,)), replays=few.replays)
    assert len(calls) == 6  # the earlier d^s series given: no filter run at all
    assert again.rows_of(tuning.Setting(persistence=2))[0].faults == 1
    # Same thresholds, same figures, however many others are evaluated alongside.
    row_few = few.row(tuning.Setting(), 0.02)
    row_many = min(many.rows_of(tuning.Setting()), key=lambda r: abs(r.kappa - 0.02))
    assert row_few.kappa == 0.02 and row_few.detected == 1
    assert {r.setting for r in both.rows} == {tuning.Setting(q, r, 1) for q in (0.5, 2.0) for r in (1.0, 3.0)}
    assert row_many.detected == 1
