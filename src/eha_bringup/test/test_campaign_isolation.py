"""`eha campaign` scores sensor isolation (issue 25): pressure-sensor fault classes, the per-run isolation
columns of the table, wrong isolations per hour per mismatch group and level, isolation rate and delay per
pressure-fault class, the mismatch designs (corners, Latin hypercube) and the shipped rig_mismatch spec.

The end-to-end test runs a tiny campaign (a fault-free class and a P1 step, nominal and bulk modulus x 0.6)
through the real campaign path (plan, a LocalCluster worker, the store, the Parquet table, the summary) and
checks it against independent references: the same runs as a scenario file through `eha run --no-ros`'s
code (`closed_loop.run_inprocess` + `compute_metrics`, the step-by-step runner, not the campaign's fused
one), the intervals recomputed here with scipy's beta quantiles, the rates and percentiles with numpy.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Any

import numpy as np
import pytest

from eha_bringup.campaign.errors import SpecError
from eha_bringup.campaign.execute import RunTrace, evaluate
from eha_bringup.campaign.plan import _mismatch_levels, plan
from eha_bringup.campaign.spec import load_spec
from eha_bringup.scenario.metrics import RunSeries

DT = 1e-3
DURATION = 6.0
ONSET = 4.5
BETA = 0.6  # bulk modulus scale: the seed's bank (members with the main observer's Q) isolates healthy sensors here
# The campaign and its reference run the seed's bank (isolation.pressure_process_noise 0) on the nominal model
# (adaptation.enabled false: no online estimate): a setting known to
# accuse healthy sensors on this plant, so the wrong-isolation columns and intervals are checked on counts > 0.

TINY = f"""
campaign: {{duration: {DURATION}, seed: 3, mismatch_design: one_at_a_time}}
seeds: [1]
faults:
  free: {{kind: none}}
  p1_step: {{kind: step, sensor: p1, magnitude: 5.0e+5, onset: {ONSET}}}
mismatch:
  beta: {{params: [bulk_modulus_max], scale: [{BETA}]}}
references: {{sine: {{type: sine}}}}
ftc: [true]
detector: {{kappa: [0.02, 0.03, 0.05], persistence: [1]}}
params: {{observer: {{isolation.pressure_process_noise: 0.0, adaptation.enabled: false}}}}
"""


@pytest.fixture(scope="module")
def campaign(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Any]:
    """The tiny campaign run once through `run_campaign` on a one-worker LocalCluster; its table read back."""
    pytest.importorskip("distributed")
    pq = pytest.importorskip("pyarrow.parquet")
    from eha_bringup.campaign.report import run_campaign

    root = tmp_path_factory.mktemp("iso")
    spec = root / "tiny.yaml"
    spec.write_text(TINY)
    res = run_campaign(spec, root / "out", workers=1, progress=False, plot=True)
    table = pq.read_table(res.files["table.parquet"]).to_pydict()
    return {"result": res, "table": table, "root": root}


def _per_run(table: dict[str, list[Any]]) -> dict[str, np.ndarray]:
    """One row per run (the run-level columns repeat over the detector settings)."""
    runs = np.asarray(table["run"])
    _, first = np.unique(runs, return_index=True)
    return {k: np.asarray(v, dtype=object)[first] for k, v in table.items()}


def _reference_scenario(root: Path) -> Path:
    """The campaign's four runs as one scenario file of `eha run` (variants), written independently."""
    beta = 1.5e9 * BETA
    fault = f"faults: {{names: [f], f: {{kind: step, sensor: p1, start: {ONSET}, value: 5.0e+5}}}}"
    text = f"""
scenario:
  description: "the tiny isolation campaign's runs"
  duration: {DURATION}
  seed: 1
  variants:
    free_nominal: {{}}
    free_beta: {{plant_sim: {{model: {{bulk_modulus_max: {beta!r}}}}}}}
    p1_nominal: {{plant_sim: {{{fault}}}}}
    p1_beta: {{plant_sim: {{model: {{bulk_modulus_max: {beta!r}}}, {fault}}}}}
ftc_switch:
  ros__parameters:
    enabled: true
controller:
  ros__parameters:
    reference: {{type: sine}}
observer:
  ros__parameters:
    isolation: {{pressure_process_noise: 0.0}}
    adaptation: {{enabled: false}}
"""
    p = root / "reference.yaml"
    p.write_text(text)
    return p


def test_table_isolation_columns_equal_eha_run_no_ros(campaign: dict[str, Any]) -> None:
    from eha_bringup.scenario.closed_loop import run_inprocess
    from eha_bringup.scenario.definition import load_scenario
    from eha_bringup.scenario.metrics import compute_metrics

    runs = _per_run(campaign["table"])
    assert runs["run"].size == 4
    for col in ("isolated_sensor", "isolation_delay_s", "wrong_isolations", "mismatch_case", "monitored_s"):
        assert col in campaign["table"], col
    scenario = load_scenario(str(_reference_scenario(campaign["root"])))
    seen_wrong = 0
    for variant, (cls, case) in {
        "free_nominal": ("free", "nominal"),
        "free_beta": ("free", "beta"),
        "p1_nominal": ("p1_step", "nominal"),
        "p1_beta": ("p1_step", "beta"),
    }.items():
        m = compute_metrics(run_inprocess(scenario, variant).series())  # what `eha run --no-ros` prints
        sel = (runs["fault_class"] == cls) & (runs["mismatch_case"] == case)
        assert sel.sum() == 1, (cls, case)
        i = int(np.flatnonzero(sel)[0])
        assert runs["isolated_sensor"][i] == m.isolated_sensor, variant
        assert runs["wrong_isolations"][i] == m.wrong_isolations, variant
        got = runs["isolation_delay_s"][i]
        if math.isnan(m.isolation_delay_s):
            assert got is None, variant
        else:
            assert got == pytest.approx(m.isolation_delay_s, abs=1e-9), variant
        seen_wrong += m.wrong_isolations
    # The P1 step on the nominal plant is isolated, on P1, with no wrong isolation (docs/faults.md).
    nominal_p1 = int(np.flatnonzero((runs["fault_class"] == "p1_step") & (runs["mismatch_case"] == "nominal"))[0])
    assert runs["isolated_sensor"][nominal_p1] == "p1" and runs["wrong_isolations"][nominal_p1] == 0
    # The seed's bank accuses healthy sensors on the 0.6 x bulk-modulus plant (issue 25): the campaign must
    # show it, and the interval test below is non-trivial.
    assert seen_wrong > 0


def _cp_rate(k: int, n: int) -> tuple[float, float, float]:
    from scipy.stats import beta

    lo = 0.0 if k == 0 else float(beta.ppf(0.025, k, n - k + 1))
    hi = 1.0 if k == n else float(beta.ppf(0.975, k + 1, n - k))
    s = 3600.0 / DT
    return k / n * s, lo * s, hi * s


def test_summary_wrong_isolations_per_hour_equal_a_hand_computation(campaign: dict[str, Any]) -> None:
    from scipy.stats import chi2

    runs = _per_run(campaign["table"])
    iso = campaign["result"].summary["isolation"]
    wrong = runs["wrong_isolations"].astype(np.int64)
    monitored = runs["monitored_s"].astype(np.float64)
    scale = runs["mismatch_beta"].astype(np.float64)
    levels = iso["mismatch"]["beta"]
    assert [r["scale_value"] for r in levels] == [BETA, 1.0]
    for r in levels:
        m = scale == r["scale_value"]
        k, n = int(wrong[m].sum()), int(np.round(monitored[m] / DT).sum())
        rate, lo, hi = _cp_rate(k, n)
        assert r["wrong_isolations"] == k and r["runs"] == int(m.sum())
        assert r["wrong_isolations_per_hour"] == pytest.approx(rate, rel=1e-12)
        assert r["wi_per_hour_lo95"] == pytest.approx(lo, rel=1e-9, abs=1e-9)
        assert r["wi_per_hour_hi95"] == pytest.approx(hi, rel=1e-9)
        # For n >> k it is the Garwood (exact Poisson) interval over the monitored hours.
        hours = n * DT / 3600.0
        assert r["wi_per_hour_hi95"] == pytest.approx(chi2.ppf(0.975, 2 * k + 2) / 2 / hours, rel=2e-3)
    assert levels[0]["wrong_isolations"] > 0  # the mismatched level has them (see the test above)
    o = iso["overall"]
    k, n = int(wrong.sum()), int(np.round(monitored / DT).sum())
    assert (o["wrong_isolations"], o["runs"]) == (k, 4)
    assert (o["wi_per_hour_lo95"], o["wi_per_hour_hi95"]) == pytest.approx(_cp_rate(k, n)[1:], rel=1e-9)
    # Every calibrated sample is monitored: duration minus the observer's 2 s calibration (config/observer.yaml).
    assert monitored == pytest.approx(DURATION - 2.0, abs=2 * DT)
    by_case = {r["case"]: r for r in iso["by_case"]}
    assert set(by_case) == {"nominal", "beta"}
    assert by_case["beta"]["wrong_isolations"] == levels[0]["wrong_isolations"]
    md = (campaign["root"] / "out" / "summary.md").read_text()
    assert "### Wrong isolations against mismatch 'beta'" in md and "### Isolation per pressure-sensor fault" in md
    assert (campaign["root"] / "out" / "isolation.png").stat().st_size > 0


def test_summary_isolation_per_pressure_class_equals_numpy(campaign: dict[str, Any]) -> None:
    runs = _per_run(campaign["table"])
    (row,) = campaign["result"].summary["isolation"]["by_pressure_fault"]
    assert (row["fault_class"], row["sensor"], row["kind"]) == ("p1_step", "p1", "step")
    c = runs["fault_class"] == "p1_step"
    delay = np.array([math.nan if d is None else d for d in runs["isolation_delay_s"][c]], dtype=np.float64)
    ok = np.isfinite(delay)
    assert row["runs"] == int(c.sum()) == 2
    assert row["isolated"] == int(ok.sum()) and row["isolation_rate"] == pytest.approx(ok.mean())
    assert row["delay_s"]["p50"] == pytest.approx(np.percentile(delay[ok], 50), abs=1e-12)
    assert row["delay_s"]["p90"] == pytest.approx(np.percentile(delay[ok], 90), abs=1e-12)
    assert row["wrong_isolations"] == int(runs["wrong_isolations"][c].sum())
    assert row["first_isolated_faulty"] == int((runs["isolated_sensor"][c] == "p1").sum())
    # A pressure fault is no position-detector episode: not in the detection table, not 'detectable'.
    assert not runs["detectable"][c].any()
    assert all(r["fault_class"] != "p1_step" for r in campaign["result"].summary.get("by_fault", []))


# ---- evaluation labels of a pressure fault (synthetic d^s) ---------------------------------------------


def test_pressure_fault_leaves_every_calibrated_sample_position_fault_free() -> None:
    n, cal, onset = 3000, 200, 2000
    t = np.arange(n) * DT
    d = np.zeros(n)
    d[2500] = 0.05  # a position flag during the pressure fault: a false position alarm
    z = np.zeros(n)
    series = RunSeries(t, z, z, z, z, z, d, np.zeros(n, dtype=bool), z, z)
    trace = RunTrace(t, d, np.arange(n) < cal, np.zeros(n, dtype=bool), series, "synthetic")
    ev = {"kappas": [0.03], "persistence": [1], "transient_s": 0.0}
    rec = evaluate(trace, ev, {"onset_s": onset * DT, "end_s": math.inf, "kind": "step", "sensor": "p1"})
    assert rec["has_fault"] and not rec["detectable"]
    assert rec["fault_free_s"] == pytest.approx((n - cal) * DT) and rec["monitored_s"] == pytest.approx((n - cal) * DT)
    assert rec["sweep"]["false_alarms"] == [[1]] and rec["sweep"]["delay_s"] == [[None]]
    assert rec["fault_size_m"] is None  # no size in m for a pressure reading
    pos = evaluate(trace, ev, {"onset_s": onset * DT, "end_s": math.inf, "kind": "step", "sensor": "position"})
    assert pos["detectable"] and pos["sweep"]["false_alarms"] == [[0]]  # the same flag is a detection there
    assert pos["fault_free_s"] == pytest.approx((onset - cal) * DT)


# ---- spec: sensors, designs, per-class seeds ------------------------------------------------------------

BASE = """
campaign: {duration: 3.0, seed: 4}
seeds: [1, 2]
faults:
  ph: {kind: gain, sensor: p_head, magnitude: 0.5, onset: 2.5}
  free: {kind: none, seeds: {range: [1, 5]}}
mismatch:
  beta: {params: [bulk_modulus_max], scale: [0.6, 0.8, 1.4]}
  load: {params: [load_force], scale: [0.5, 1.5]}
  valve: {params: [valve_area], scale: [0.9, 1.1]}
references: {sine: {type: sine}}
detector: {kappa: [0.03]}
"""


def _spec(tmp_path: Path, text: str) -> Path:
    p = tmp_path / "s.yaml"
    p.write_text(text)
    return p


@pytest.mark.parametrize(
    ("old", "new", "message"),
    [
        (
            "sensor: p_head",
            "sensor: p_haed",
            r"'faults.ph.sensor' = 'p_haed' is not a sensor \(did you mean 'p_head'\?\)",
        ),
        (
            "sensor: p_head",
            "sensor: 2",
            r"'faults.ph.sensor' = 2 is not a sensor; allowed: position, p1, p_head, p_rod",
        ),
        ("seed: 4}", "seed: 4, mismatch_design: cornres}", r"mismatch_design' = 'cornres' is unknown \(did you mean"),
        ("seed: 4}", "seed: 4, mismatch_design: latin_hypercube}", r"latin_hypercube needs its number of points"),
        ("seed: 4}", "seed: 4, mismatch_design: [corners, corners]}", r"lists 'corners' twice"),
        ("seeds: {range: [1, 5]}", "seeds: {range: [5, 1]}", r"'faults.free.seeds.range' = \[5, 1\]"),
    ],
)
def test_spec_errors(tmp_path: Path, old: str, new: str, message: str) -> None:
    assert old in BASE
    with pytest.raises(SpecError, match=message):
        load_spec(_spec(tmp_path, BASE.replace(old, new, 1)))


def test_designs_one_at_a_time_corners_latin_hypercube_and_class_seeds(tmp_path: Path) -> None:
    text = BASE.replace("seed: 4}", "seed: 4, mismatch_design: [one_at_a_time, corners, {latin_hypercube: 6}]}")
    spec = load_spec(_spec(tmp_path, text))
    pts = _mismatch_levels(spec)
    alone = [(1.0, 1.0, 1.0), (0.6, 1, 1), (0.8, 1, 1), (1.4, 1, 1), (1, 0.5, 1), (1, 1.5, 1), (1, 1, 0.9), (1, 1, 1.1)]
    assert pts[:8] == [tuple(float(x) for x in p) for p in alone]
    corners = {(b, lo, v) for b in (0.6, 1.4) for lo in (0.5, 1.5) for v in (0.9, 1.1)}
    assert set(pts[8:16]) == corners
    lhs = np.array(pts[16:])
    assert lhs.shape == (6, 3)
    for j, (lo, hi) in enumerate([(0.6, 1.4), (0.5, 1.5), (0.9, 1.1)]):
        # Latin hypercube: one point in each of the 6 equal strata of every group's [lowest, highest] level.
        strata = np.floor((lhs[:, j] - lo) / (hi - lo) * 6).astype(int)
        assert sorted(strata.tolist()) == list(range(6))
    assert _mismatch_levels(load_spec(_spec(tmp_path, text))) == pts  # the same draws from the campaign seed
    runs = plan(spec)
    per_class = {c: sum(r.axes["fault_class"] == c for r in runs) for c in ("ph", "free")}
    assert per_class == {"ph": 22 * 2, "free": 22 * 5}  # the fault-free class runs its own 5 seeds
    assert {r.axes["seed"] for r in runs if r.axes["fault_class"] == "free"} == {1, 2, 3, 4, 5}
    cases = {r.axes["mismatch_case"] for r in runs}
    assert cases == {"nominal", "beta", "load", "valve", "together"}
    r = next(r for r in runs if r.axes["fault_class"] == "ph" and r.axes["mismatch_case"] == "together")
    plant = r.task["params"]["plant_sim"]
    assert plant["faults.campaign_fault.sensor"] == "p_head" and plant["faults.campaign_fault.value"] == 0.5
    assert plant["model.load_force"] == pytest.approx(196.133 * r.axes["mismatch_load"], rel=1e-15)
    assert plant["model.valve_area"] == pytest.approx(2.54e-6 * r.axes["mismatch_valve"], rel=1e-15)
    assert r.task["fault"]["sensor"] == "p_head"


def test_shipped_rig_mismatch_spec_covers_the_ranges_and_the_catalogue() -> None:
    from eha_bringup.results.fault_catalogue import PRESSURE_SENSORS, load_catalogue
    from eha_common.schema import config_dir

    spec = load_spec(config_dir() / "campaigns" / "rig_mismatch.yaml")
    runs = plan(spec)
    ranges = {"bulk_modulus": (0.6, 1.4), "friction": (0.7, 1.3), "load": (0.5, 1.5), "valve_area": (0.9, 1.1)}
    for g, (lo, hi) in ranges.items():
        s = [r.axes[f"mismatch_{g}"] for r in runs]
        assert (min(s), max(s)) == (lo, hi), g
        alone = [r for r in runs if r.axes["mismatch_case"] == g]
        assert {r.axes[f"mismatch_{g}"] for r in alone} >= {lo, hi}, g  # each alone at both ends
    together = [r for r in runs if r.axes["mismatch_case"] == "together"]
    assert {tuple(r.axes[f"mismatch_{g}"] for g in ranges) for r in together} >= {
        tuple(v[i] for v in ranges.values()) for i in (0, 1)
    }  # all low at once and all high at once
    # Every pressure-sensor fault of the catalogue is a class, with the catalogue's kind, size, start and end.
    cat = load_catalogue()
    classes = {f.name: f for f in spec.faults}
    n_pressure = 0
    for variant, sections in cat.variants.items():
        plant = sections.get("plant_sim") or {}  # flat keys: faults.names, faults.<name>.<key>
        names = plant.get("faults.names") or []
        if len(names) != 1 or plant.get(f"faults.{names[0]}.sensor") not in PRESSURE_SENSORS:
            continue
        n_pressure += 1
        prefix = f"faults.{names[0]}."
        f, want = classes[variant], {k[len(prefix) :]: v for k, v in plant.items() if k.startswith(prefix)}
        assert (f.kind, f.sensor) == (want["kind"], want["sensor"]), variant
        assert f.onset is not None and f.onset.values == (want["start"],), variant
        assert f.end == want.get("end", math.inf), variant
        if f.magnitude_key is not None:
            assert f.magnitude is not None and f.magnitude.values == (want[f.magnitude_key],), variant
    assert n_pressure == 15
    assert len(runs) == 1178 and {r.axes["ftc"] for r in runs} == {True}
