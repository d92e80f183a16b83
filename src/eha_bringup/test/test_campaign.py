"""Campaign core (ROS-free): spec checks, planning and keys, the per-run evaluation against a sample-by-sample
detector, the confidence intervals against scipy and textbook values, the recommendation, the store."""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np
import pytest

from eha_bringup.campaign import stats
from eha_bringup.campaign.errors import SpecError
from eha_bringup.campaign.execute import RunTrace, evaluate, execute
from eha_bringup.campaign.plan import plan, run_key
from eha_bringup.campaign.spec import load_spec
from eha_bringup.campaign.store import ResultStore
from eha_bringup.campaign.summary import recommend
from eha_bringup.scenario.metrics import RunSeries
from eha_observer.config import DetectorConfig
from eha_observer.detector import FaultDetector

BASE = """
campaign: {duration: 3.0, seed: 4}
seeds: [1, 2]
faults:
  add: {kind: step, magnitude: [0.05, 0.1], onset: 2.5}
  free: {kind: none}
mismatch:
  beta: {params: [bulk_modulus_max], scale: [0.8, 1.2]}
  friction: {params: [viscous_up, coulomb_up], scale: [0.9]}
references: {sine: {type: sine}, saw: {type: saw}}
ftc: [true, false]
detector: {kappa: {geomspace: [0.005, 0.1, 20]}, persistence: [1, 3]}
"""


def _spec(tmp_path: Path, text: str = BASE, name: str = "c.yaml") -> Path:
    p = tmp_path / name
    p.write_text(text)
    return p


# ---- intervals -------------------------------------------------------------------------------------


@pytest.mark.parametrize(("k", "n"), [(0, 10), (3, 10), (10, 10), (1, 5000), (37, 120)])
def test_clopper_pearson_and_wilson_match_scipy(k: int, n: int) -> None:
    from scipy.stats import binomtest

    ref = binomtest(k, n).proportion_ci(0.95, method="exact")
    assert stats.clopper_pearson(k, n) == pytest.approx((ref.low, ref.high), rel=1e-9, abs=1e-12)
    ref_w = binomtest(k, n).proportion_ci(0.95, method="wilson")
    assert stats.wilson(k, n) == pytest.approx((ref_w.low, ref_w.high), rel=1e-9, abs=1e-12)


def test_intervals_textbook_values() -> None:
    # Clopper-Pearson, 0 of 10: upper = 1 - 0.025^(1/10) = 0.30850 (closed form for k = 0).
    assert stats.clopper_pearson(0, 10)[1] == pytest.approx(1 - 0.025 ** (1 / 10), rel=1e-12)
    assert stats.clopper_pearson(0, 10)[1] == pytest.approx(0.30850, abs=5e-6)
    # Wilson, 5 of 10 (z = 1.95996): 0.5 +- 0.26340 (Newcombe 1998, Table I: 0.2366 .. 0.7634).
    lo, hi = stats.wilson(5, 10)
    assert (lo, hi) == pytest.approx((0.2366, 0.7634), abs=5e-5)
    # Garwood, 0 events in T: upper = chi2_0.975(2) / 2 / T = 3.689 / T.
    assert stats.garwood(0, 2.0)[1] == pytest.approx(3.6889 / 2.0, abs=1e-4)


def test_false_alarm_rate_interval_is_the_poisson_limit() -> None:
    dt = 1e-3
    samples = 36_000_000  # 10 h of fault-free samples
    for k in (0, 3, 40):
        rate, lo, hi = stats.rate_per_hour(k, samples, dt)
        assert rate == pytest.approx(k / 10.0)
        g_lo, g_hi = stats.garwood(k, 10.0)
        assert hi == pytest.approx(g_hi, rel=1e-5)
        assert lo == pytest.approx(g_lo, rel=1e-5, abs=1e-12)


# ---- spec ------------------------------------------------------------------------------------------


@pytest.mark.parametrize(
    ("old", "new", "message"),
    [
        ("seeds: [1, 2]", "seeds: [1, 2]\nseed: [3]", r"unknown key 'seed' \(did you mean 'seeds'\?\)"),
        ("campaign: {duration: 3.0, seed: 4}", "campaign: {duraton: 3.0, seed: 4}", r"did you mean 'duration'"),
        ("kind: step", "kind: stpe", r"'faults.add.kind' = 'stpe' is unknown \(did you mean 'step'\?\)"),
        ("onset: 2.5}", "onst: 2.5}", r"faults.add: unknown key 'onst' \(did you mean 'onset'\?\)"),
        ("[bulk_modulus_max]", "[bulk_modulus_mx]", r"'bulk_modulus_mx' is not a plant model parameter \(did you mean"),
        ("scale: [0.9]", "scale: {uniform: [0.8, 1.2]}", r"'mismatch.friction.scale': a distribution on a grid needs"),
        ("persistence: [1, 3]", "persistance: [1, 3]", r"did you mean 'persistence'"),
        ("onset: 2.5}", "onset: 5.0}", r"'faults.add.onset' = 5.0 is outside \[0.0, 3.0\]"),
        ("ftc: [true, false]", "ftc: [true, true]", r"'ftc' lists a value twice"),
        ("{type: saw}", "[saw]", r"'references.saw' must be a mapping"),
    ],
)
def test_spec_errors_name_the_key(tmp_path: Path, old: str, new: str, message: str) -> None:
    assert old in BASE
    with pytest.raises(SpecError, match=message):
        load_spec(_spec(tmp_path, BASE.replace(old, new, 1)))


def test_bad_node_parameter_is_reported_with_the_run(tmp_path: Path) -> None:
    text = BASE + "params: {observer: {detector: {kapa: 0.02}}}\n"
    with pytest.raises(SpecError, match=r"run 0 \(.*fault_class=add.*\).*detector.kapa.*did you mean 'detector.kappa'"):
        plan(load_spec(_spec(tmp_path, text)))


# ---- planning --------------------------------------------------------------------------------------


def test_grid_plan_counts_keys_and_parameters(tmp_path: Path) -> None:
    runs = plan(load_spec(_spec(tmp_path)))
    # Classes: add (2 magnitudes) + free (1); x 2 references x (2 x 1 mismatch) x 2 seeds x 2 FTC.
    assert len(runs) == (2 + 1) * 2 * 2 * 2 * 2
    assert len({r.key for r in runs}) == len(runs)
    assert [r.key for r in plan(load_spec(_spec(tmp_path)))] == [r.key for r in runs]  # deterministic
    r = next(r for r in runs if r.axes["fault_class"] == "add" and r.axes["mismatch_beta"] == 1.2)
    plant, obs = r.task["params"]["plant_sim"], r.task["params"]["observer"]
    assert plant["model.bulk_modulus_max"] == pytest.approx(1.5e9 * 1.2, rel=1e-15)
    assert plant["model.viscous_up"] == pytest.approx(5915.8 * 0.9, rel=1e-15)
    assert plant["model.coulomb_up"] == pytest.approx(28.62 * 0.9, rel=1e-15)
    assert plant["model.viscous_down"] == 22554.0  # not in the group
    assert obs["plant_params_file"] == ""  # the observer keeps the nominal model of config/plant_sim.yaml
    assert plant["faults.names"] == ["campaign_fault"]
    assert plant["faults.campaign_fault.kind"] == "step" and plant["faults.campaign_fault.start"] == 2.5
    assert plant["faults.campaign_fault.value"] in (0.05, 0.1)
    assert plant["seed"] == r.axes["seed"] and plant["stop_time"] == 3.0
    assert r.task["params"]["ftc_switch"]["enabled"] is r.axes["ftc"]
    # Pairs: the same configuration with FTC on and off share config_id and differ only in the switch.
    pair = [x for x in runs if x.config_id == r.config_id]
    assert sorted(x.axes["ftc"] for x in pair) == [False, True]
    # The key covers the whole parameter set: any change gives another key.
    task = dict(r.task)
    task["duration"] = 3.001
    assert run_key(task) != r.key


def test_one_at_a_time_and_random_sampling(tmp_path: Path) -> None:
    text = BASE.replace(
        "campaign: {duration: 3.0, seed: 4}", "campaign: {duration: 3.0, seed: 4, mismatch_design: one_at_a_time}"
    )
    runs = plan(load_spec(_spec(tmp_path, text)))
    levels = {(r.axes["mismatch_beta"], r.axes["mismatch_friction"]) for r in runs}
    assert levels == {(1.0, 1.0), (0.8, 1.0), (1.2, 1.0), (1.0, 0.9)}
    rnd = (
        BASE.replace(
            "campaign: {duration: 3.0, seed: 4}", "campaign: {duration: 3.0, seed: 4, sampling: random, runs: 30}"
        )
        .replace("scale: [0.8, 1.2]", "scale: {uniform: [0.8, 1.2]}")
        .replace("onset: 2.5}", "onset: {uniform: [1.0, 2.5]}}")
    )
    a = plan(load_spec(_spec(tmp_path, rnd)))
    assert len(a) == 60  # 30 configurations x FTC on / off
    more = plan(load_spec(_spec(tmp_path, rnd.replace("runs: 30", "runs: 40"), "more.yaml")))
    assert [r.key for r in more[:60]] == [r.key for r in a]  # run i does not depend on the number of runs
    beta = np.array([r.axes["mismatch_beta"] for r in a])
    assert beta.min() >= 0.8 and beta.max() <= 1.2 and np.unique(beta).size == 30
    onsets = [r.axes["fault_onset_s"] for r in a if r.axes["fault_class"] == "add"]
    assert onsets and all(1.0 <= o <= 2.5 for o in onsets)


# ---- evaluation ------------------------------------------------------------------------------------


def _trace(d: np.ndarray, dt: float, fault_from: int, cal: int) -> RunTrace:
    n = d.size
    t = np.arange(n) * dt
    inj = np.where(np.arange(n) >= fault_from, 0.05, 0.0)
    z = np.zeros(n)
    series = RunSeries(t, z, z, z + inj, z, z, d, np.zeros(n, dtype=bool), z, inj)
    calibrating = np.arange(n) < cal
    return RunTrace(t, d, calibrating, np.zeros(n, dtype=bool), series, "synthetic")


def test_sweep_matches_the_sample_by_sample_detector() -> None:
    rng = np.random.default_rng(3)
    n, dt, onset, cal = 4000, 1e-3, 2500, 300
    d = 0.01 * rng.standard_normal(n)
    d[:cal] = 0.0
    d[onset:] += np.linspace(0.0, 0.08, n - onset)  # a growing fault: the delay depends on kappa
    kappas = [0.01, 0.02, 0.03, 0.045]
    rec = evaluate(
        _trace(d, dt, onset, cal),
        {"kappas": kappas, "persistence": [1, 4], "transient_s": 0.0},
        {"onset_s": onset * dt, "end_s": math.inf, "kind": "step"},
    )
    assert rec["fault_free_s"] == pytest.approx((onset - cal) * dt)
    for pi, p in enumerate([1, 4]):
        for ki, kappa in enumerate(kappas):
            det = FaultDetector(DetectorConfig(kappa=kappa, persistence=p))
            flags = np.array([det.update(x) for x in d])
            ff = np.zeros(n, dtype=bool)
            ff[cal:onset] = True
            prev = np.concatenate([[False], flags[:-1]])
            prev_ff = np.concatenate([[False], ff[:-1]])
            fa = int(np.count_nonzero(ff & flags & ~(prev & prev_ff)))
            first = np.flatnonzero(flags[onset:])
            delay = first[0] * dt if first.size else None
            assert rec["sweep"]["false_alarms"][pi][ki] == fa, (p, kappa)
            got = rec["sweep"]["delay_s"][pi][ki]
            assert (got is None and delay is None) or got == pytest.approx(delay, abs=1e-12), (p, kappa)
    assert rec["has_fault"] and rec["detectable"] and rec["fault_size_m"] == pytest.approx(0.05)


# ---- recommendation and store ----------------------------------------------------------------------


def test_recommendation_picks_the_demonstrated_kappa() -> None:
    # 100 h of evidence; alarms fall with kappa. Target 0.1 / h.
    counts = {0.01: 500, 0.02: 40, 0.03: 5, 0.04: 0, 0.05: 0}
    rows = []
    for k, fa in counts.items():
        rate, lo, hi = stats.rate_per_hour(fa, 360_000_000, 1e-3)
        rows.append(
            {
                "persistence": 1,
                "kappa": k,
                "fault_free_h": 100.0,
                "false_alarms_per_hour": rate,
                "fa_per_hour_lo95": lo,
                "fa_per_hour_hi95": hi,
                "detection_rate": 1.0 - k,
                "delay_median_s": k,
            }
        )
    r = recommend(rows, 0.1)
    best = r["best"]
    # 5 alarms in 100 h: 0.05 / h <= 0.1 but its upper limit 0.117 > 0.1; 0 alarms: upper 0.0369 <= 0.1.
    assert best["kappa_point"] == 0.03 and best["kappa"] == 0.04 and best["status"] == "demonstrated"
    # Lower limit of 40 in 100 h is 0.286 > 0.1; of 5 in 100 h 0.016 <= 0.1: interval [0.03, 0.04].
    assert best["kappa_interval"] == [0.03, 0.04]


def test_store_round_trip_and_nothing_to_compute(tmp_path: Path) -> None:
    runs = plan(load_spec(_spec(tmp_path)))[:3]
    store = ResultStore(tmp_path / "out")
    rec = {"x": 0.1 + 0.2, "y": [1e-300, math.pi], "z": None}
    for r in runs:
        store.put(r, rec)
    assert store.count() == 3 and store.get(runs[1].key) == rec  # floats bit-identical after the round trip
    report = execute(runs, store, progress=False)  # everything stored: no cluster is started
    assert (report.computed, report.cached) == (0, 3)


# ---- command line ----------------------------------------------------------------------------------


def test_cli_plan_and_bad_spec(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    from eha_bringup.cli import main

    assert main(["campaign", str(_spec(tmp_path)), "--plan"]) == 0
    assert "c: 48 runs of 3 s" in capsys.readouterr().out
    bad = _spec(tmp_path, BASE.replace("ftc:", "ftcc:"), "bad.yaml")
    assert main(["campaign", str(bad), "--plan"]) == 2
    assert "unknown key 'ftcc' (did you mean 'ftc'?)" in capsys.readouterr().err
    assert main(["campaign", str(_spec(tmp_path)), "--stored-only", "-o", str(tmp_path / "none")]) == 2
    assert "no run of c is stored" in capsys.readouterr().err


def test_shipped_spec_plans_900_runs() -> None:
    from eha_common.schema import config_dir

    spec = load_spec(config_dir() / "campaigns" / "seed_faults.yaml")
    runs = plan(spec)
    assert len(runs) == 3 * 3 * 10 * 5 * 2
    assert {r.axes["fault_class"] for r in runs} == {"additive", "dead_sensor", "degraded"}
    assert len(spec.detector.kappas) == 50


def test_table_rows_order_and_nulls(tmp_path: Path) -> None:
    import pyarrow.parquet as pq

    from eha_bringup.campaign.store import METRIC_COLUMNS, table_rows, write_table

    spec = load_spec(_spec(tmp_path))
    runs = plan(spec)[:4]
    nk, npers = len(spec.detector.kappas), len(spec.detector.persistence)
    metrics = {c: None for c in METRIC_COLUMNS} | {
        "hit_end_stop": False,
        "own_detected": True,
        "own_false_alarms": 2,
        "wrong_isolations": 0,
    }
    recs = []
    for i in range(len(runs)):
        fa = [[100 * i + 10 * p + k for k in range(nk)] for p in range(npers)]
        delay = [[None if k % 2 else 0.001 * k for k in range(nk)] for _ in range(npers)]
        recs.append(
            {
                "fault_size_m": None if i == 0 else 0.05,
                "has_fault": i > 0,
                "detectable": i > 0,
                "fault_free_s": 1.5,
                "monitored_s": 2.0,
                "bound_m": [0.01] * npers,
                "metrics": metrics,
                "sweep": {"false_alarms": fa, "flagged_ff": fa, "delay_s": delay},
            }
        )
    cols = table_rows(runs, recs, spec.detector.kappas)
    assert cols["run"].size == len(runs) * npers * nk
    row = 2 * npers * nk + 1 * nk + 3  # run 2, persistence index 1, kappa index 3
    assert (cols["run"][row], cols["persistence"][row]) == (runs[2].index, spec.detector.persistence[1])
    assert cols["kappa"][row] == spec.detector.kappas[3] and cols["false_alarms"][row] == 213
    assert not cols["detected"][row] and math.isnan(cols["delay_s"][row])  # k = 3: not detected
    assert cols["detected"][row - 1] and cols["delay_s"][row - 1] == pytest.approx(0.002)
    t = pq.read_table(write_table(tmp_path / "t.parquet", cols))
    assert t.column("delay_s").null_count == len(runs) * npers * (nk // 2)
    assert t.column("fault_size_m").null_count == npers * nk  # run 0: no fault
