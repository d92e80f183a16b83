"""`eha tune` on recorded runs (bags of in-process closed-loop runs: plant core + observer core).

The issue's acceptance: tuning on a recorded no-fault run plus recorded fault runs recommends a kappa that
flags every fault of at least 2 kappa and gives no false alarm on them, stably across noise seeds; bags
without ground truth are tuned from marked windows; bad input gives a clear error; the input bags are
byte-identical afterwards."""

from __future__ import annotations

import csv
import hashlib
import json
import math
from pathlib import Path

import numpy as np
import pytest

from eha_bringup.bag import cdr
from eha_bringup.bag.reader import open_bag, read_recording
from eha_bringup.bag.synthetic import TopicSpec, write_bag, write_closed_loop_bag
from eha_bringup.cli import main
from eha_common import topics
from eha_common.schema import default_params, load_params_file
from eha_observer.config import NODE_NAME, SCHEMA
from eha_plant_sim.faults import FaultSpec, RampFault, SineFault, StepFault, specs_from_params

QOS = {"best_effort": topics.SENSOR_QOS, "reliable": topics.RELIABLE_QOS}
DURATION = 6.0  # s per run; the observer calibrates for the first 2 s (config/observer.yaml)


def gain(name: str, start: float, value: float) -> FaultSpec:
    return specs_from_params(
        {
            "faults.names": [name],
            f"faults.{name}.kind": "gain",
            f"faults.{name}.sensor": "position",
            f"faults.{name}.start": start,
            f"faults.{name}.end": math.inf,
            f"faults.{name}.value": value,
        }
    )[0]


# Two faults per run. Seed Fig 11: additive offset; Fig 13: gain 0.7; Fig 12: dead sensor; plus drift,
# interference and a bias below any sensible kappa.
FAULT_RUNS: dict[str, tuple[str, list[FaultSpec]]] = {
    "additive_drift": (
        "sine",
        [
            StepFault(name="additive", start=2.5, end=3.5, value=0.1),
            RampFault(name="drift", start=4.0, end=5.5, rate=0.04),
        ],
    ),
    "hum_degraded": (
        "multistep",
        [SineFault(name="hum", start=2.5, end=3.5, amplitude=0.04, frequency=2.0), gain("degraded", 4.5, 0.7)],
    ),
    "tiny_dead": ("saw", [StepFault(name="tiny", start=2.5, end=4.0, value=0.005), gain("dead", 4.5, 0.0)]),
}
N_FAULTS = 6


def digest(paths: list[Path]) -> dict[str, str]:
    return {
        str(p): hashlib.sha256(p.read_bytes()).hexdigest() for b in paths for p in sorted(b.rglob("*")) if p.is_file()
    }


@pytest.fixture(scope="module")
def bags(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    root = tmp_path_factory.mktemp("bags")
    out = {}
    for seed in range(1, 6):
        out[f"nofault_{seed}"] = root / f"nofault_{seed}"
        write_closed_loop_bag(out[f"nofault_{seed}"], duration=DURATION, seed=seed, observer_outputs=seed == 1)
    for i, (name, (traj, faults)) in enumerate(FAULT_RUNS.items()):
        out[name] = root / name
        write_closed_loop_bag(
            out[name], trajectory=traj, duration=DURATION, faults=faults, seed=20 + i, observer_outputs=False
        )
    return out


def tune(args: list[str], capsys: pytest.CaptureFixture[str]) -> tuple[int, str, str]:
    rc = main(["tune", "--no-progress", *args])
    cap = capsys.readouterr()
    return rc, cap.out, cap.err


def test_recommended_kappa_flags_every_fault_of_two_kappa_and_no_false_alarm(
    bags: dict[str, Path], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    inputs = [bags["nofault_1"], *(bags[n] for n in FAULT_RUNS)]
    before = digest(inputs)
    out = tmp_path / "tune"
    rc, text, err = tune([*map(str, inputs), "-o", str(out), "--target-rate", "1"], capsys)
    assert rc == 0, err
    assert digest(inputs) == before  # nothing written into the input bags
    doc = json.loads((out / "tune.json").read_text())
    best = doc["best"]
    kappa = best["recommended_kappa_m"]
    # The seed's rule, by hand: the largest |d^s| over the fault-free evidence, plus 20 %.
    assert best["kappa_seed_rule_m"] == pytest.approx(1.2 * best["bound_m"], rel=1e-12)
    assert best["target_method"] == "extrapolated" and best["kappa_target_m"] > best["bound_m"]
    row = next(r for r in doc["rows"] if r["kappa_m"] == kappa and r["persistence"] == 1)
    assert row["false_alarms"] == 0 and row["missed_ge_2kappa"] == 0
    faults = [f for f in doc["faults"] if f["kappa_m"] == kappa]
    assert len(faults) == N_FAULTS and {f["recording"] for f in faults} == set(FAULT_RUNS)
    big = [f for f in faults if f["peak_m"] is not None and f["peak_m"] >= 2 * kappa]
    assert len(big) == N_FAULTS - 1  # all but the 5 mm bias are >= 2 kappa
    for f in big:
        # Flagged no later than 50 ms (5 UIO time constants) after the fault first reaches 2 kappa.
        rec = read_recording(bags[f["recording"]])
        after = (rec.t >= f["onset_s"]) & (np.abs(np.nan_to_num(rec.truth_fault, nan=1.0)) >= 2 * kappa)
        reach = rec.t[np.flatnonzero(after)[0]] - f["onset_s"]
        assert f["detected"] and f["delay_s"] <= reach + 0.05, (f, reach)
    tiny = next(f for f in faults if f["peak_m"] is not None and f["peak_m"] < 2 * kappa)
    assert tiny["recording"] == "tiny_dead" and tiny["peak_m"] == pytest.approx(0.005, rel=1e-9)
    # The live observer's d^s recorded in nofault_1 is reproduced bit for bit offline.
    rec = next(r for r in doc["recordings"] if r["name"] == "nofault_1")
    assert rec["replay_check"]["max_abs_diff_m"] == 0.0 and rec["replay_check"]["first_difference_s"] is None
    assert "replay check: nofault_1: offline d^s matches" in text
    assert f"recommended: kappa = {kappa * 1e3:.3f} mm" in text and "fault-free evidence: nofault_1" in text
    # Files, and where they are.
    for name in (
        "sweep.csv",
        "faults.csv",
        "tune.json",
        "recommended_observer.yaml",
        "fig9_tuning.png",
        "tuning_curves.png",
    ):
        assert (out / name).stat().st_size > 100, name
        assert str(out / name) in text
    with (out / "sweep.csv").open() as f:
        rows = list(csv.DictReader(f))
    assert len(rows) == len(doc["rows"]) >= 50
    # The recommended file is a valid observer params file with that kappa.
    params = default_params(NODE_NAME)
    params.update(load_params_file(out / "recommended_observer.yaml", NODE_NAME))
    assert SCHEMA.validate(params)["detector.kappa"] == pytest.approx(kappa, rel=1e-5)


def test_recommendation_is_stable_across_noise_seeds(
    bags: dict[str, Path], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    faults = [str(bags[n]) for n in FAULT_RUNS]
    seed_rule, target = [], []
    for seed in range(1, 6):
        out = tmp_path / f"s{seed}"
        rc, _, err = tune(
            [str(bags[f"nofault_{seed}"]), *faults, "-o", str(out), "--no-plot", "--target-rate", "1"], capsys
        )
        assert rc == 0, err
        doc = json.loads((out / "tune.json").read_text())
        best = doc["best"]
        for k in (best["kappa_seed_rule_m"], best["kappa_target_m"]):
            row = next(r for r in doc["rows"] if r["kappa_m"] == k)
            assert row["false_alarms"] == 0 and row["missed_ge_2kappa"] == 0 and row["detected"] >= N_FAULTS - 1
        seed_rule.append(best["kappa_seed_rule_m"])
        target.append(best["kappa_target_m"])

    def spread(v: list[float]) -> float:
        a = np.array(v)
        return float((a.max() - a.min()) / np.median(a))

    print(
        f"kappa over 5 noise seeds (6 s runs, 6 s of fault-free evidence each): seed rule "
        f"{np.round(np.array(seed_rule) * 1e3, 2).tolist()} mm (spread {100 * spread(seed_rule):.0f} % of the median), "
        f"1 false alarm/h {np.round(np.array(target) * 1e3, 2).tolist()} mm (spread {100 * spread(target):.0f} %)"
    )
    # The seed rule rides on the maximum of a few seconds of noise (Gumbel-distributed: measured 23 %);
    # the rate fit uses the whole tail of the alarm-rate curve (measured 9 %). docs/tuning.md.
    assert spread(seed_rule) < 0.35
    assert spread(target) < 0.15


def test_bag_without_ground_truth_is_tuned_from_marked_windows(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    fault = [StepFault(name="bias", start=4.0, end=4.5, value=0.06)]
    with_truth = tmp_path / "sim"
    hardware = tmp_path / "hw"  # the same run as a hardware recording would give it: no /eha/truth/state
    write_closed_loop_bag(with_truth, duration=DURATION, faults=fault, seed=9, observer_outputs=False)
    write_closed_loop_bag(hardware, duration=DURATION, faults=fault, seed=9, observer_outputs=False, truth=False)
    # No truth and no windows: nothing to tune from.
    rc, _, err = tune([str(hardware), "-o", str(tmp_path / "x")], capsys)
    assert rc == 2 and "no recording has labelled evidence" in err
    kap = "0.015,0.02,0.03"
    rc, _, err = tune([str(with_truth), "--kappa", kap, "--settle", "0.5", "-o", str(tmp_path / "t")], capsys)
    assert rc == 0, err
    rc, text, err = tune(
        [
            str(hardware),
            "--kappa",
            kap,
            "--fault-free",
            "2:4,5:6",
            "--fault-window",
            "hw=4:4.5",
            "-o",
            str(tmp_path / "w"),
        ],
        capsys,
    )
    assert rc == 0, err
    a = json.loads((tmp_path / "t" / "tune.json").read_text())
    b = json.loads((tmp_path / "w" / "tune.json").read_text())
    assert b["recordings"][0]["label_source"] == "windows" and "fault-free evidence: hw (3.0 s, windows)" in text
    # Same samples labelled the same way (truth: fault-free 2-4 s and 5-6 s, fault 4-4.5 s): same figures.
    assert a["recordings"][0]["fault_free_s"] == pytest.approx(b["recordings"][0]["fault_free_s"])
    for ra, rb in zip(a["rows"], b["rows"], strict=True):
        assert (ra["kappa_m"], ra["false_alarms"], ra["detected"], ra["delay_median_s"]) == (
            rb["kappa_m"],
            rb["false_alarms"],
            rb["detected"],
            rb["delay_median_s"],
        )
    assert b["faults"][0]["peak_m"] is None  # magnitude unknown without truth


def test_noise_and_persistence_sweep_from_yaml(
    bags: dict[str, Path], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    cfg = tmp_path / "tune.yaml"
    cfg.write_text(
        f"bags: [{bags['nofault_2']}, {bags['additive_drift']}]\n"
        "kappa: {start: 0.005, stop: 0.05, num: 10, spacing: log}\n"
        "persistence: [1, 5]\nq_scale: [1.0, 4.0]\nmargin: 0.3\nparams: {calibration_time: 1.5}\n"
    )
    rc, text, err = tune(["-c", str(cfg), "-o", str(tmp_path / "o"), "--no-plot", "--save-series"], capsys)
    assert rc == 0, err
    doc = json.loads((tmp_path / "o" / "tune.json").read_text())
    settings = {(r["q_scale"], r["persistence"]) for r in doc["rows"]}
    assert settings == {(1.0, 1), (1.0, 5), (4.0, 1), (4.0, 5)}
    assert doc["observer_parameters"]["calibration_time"] == 1.5
    for rec in doc["recommendations"]:
        assert rec["kappa_seed_rule_m"] == pytest.approx(1.3 * rec["bound_m"], rel=1e-12)
    series = np.load(tmp_path / "o" / "series_additive_drift.npz")
    assert set(series.files) == {"t", "stamp_ns", "d_q1_r1", "d_q4_r1", "truth_fault"}
    assert not np.array_equal(series["d_q1_r1"], series["d_q4_r1"], equal_nan=True)  # Q changed the filter
    assert "2 replay(s) x 2 persistence" in text


def test_replay_check_points_at_messages_the_recorder_lost(
    bags: dict[str, Path], tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    # The live observer got sample 3.2 s's p_head, the recorder did not: rebuild nofault_1 without it.
    with open_bag(bags["nofault_1"]) as b:
        raw = b.read_raw(list(b.topics))
        specs = [TopicSpec(t, i.msgtype, QOS[i.offered_qos[0].reliability]) for t, i in b.topics.items()]
    msgs = []
    for t, r in raw.items():
        for i in range(len(r)):
            data = r.payload(i)
            if t == topics.PRESSURE_HEAD and cdr.decode_fluid_pressure(data).stamp_ns == 3_200_000_000:
                continue
            msgs.append((t, int(r.log_time[i]), data))
    lossy = tmp_path / "lossy"
    write_bag(lossy, specs, sorted(msgs, key=lambda m: m[1]))
    rc, text, err = tune([str(lossy), "-o", str(tmp_path / "o"), "--no-plot"], capsys)
    assert rc == 0, err
    assert "differs from the recorded /eha/observer/sensor_fault from t = 3.200 s on" in text
    assert "the recording lacks /eha/sensors/p_head there: the recorder lost messages" in text


def test_bad_input_is_named(bags: dict[str, Path], tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    rc, _, err = tune([str(tmp_path / "missing_bag")], capsys)
    assert rc == 2 and "missing_bag': no such file or directory" in err
    rc, _, err = tune([str(bags["nofault_1"]), "-o", str(bags["nofault_1"] / "results")], capsys)
    assert rc == 2 and "lies inside the input bag" in err
    assert not (bags["nofault_1"] / "results").exists()
    bad = tmp_path / "bad.yaml"
    bad.write_text("kapa: [0.01]\n")
    rc, _, err = tune([str(bags["nofault_1"]), "-c", str(bad)], capsys)
    assert rc == 2 and "unknown key 'kapa' (did you mean 'kappa'?)" in err
    rc, _, err = tune([str(bags["nofault_1"]), "--kappa", "0.05:0.01:5"], capsys)
    assert rc == 2 and "0 < start < stop" in err
    rc, _, err = tune([str(bags["nofault_1"]), "-p", "detector.kapa=0.1"], capsys)
    assert rc == 2 and "unknown parameter 'detector.kapa'" in err
    rc, _, err = tune([str(bags["nofault_1"]), "--fault-free", "other=1:2"], capsys)
    assert rc == 2 and "no bag named 'other'" in err
