"""`eha identify` on bags recorded through the graph (`eha run` lockstep, composed: the real nodes, the recorder)
from plants whose parameters differ from the nominal model the identification starts from.

- every parameter reported identifiable is within 5 % of the plant's true value and within 3 standard errors,
  the parameters changed in each case are among them, and every requested parameter is either identified or
  named as not identifiable with a reason (a poorly determined one's estimate is within 3 standard errors too);
- coulomb_up, asked for, is named not identifiable (load and Coulomb friction act as sums in steady motion);
- the overlay is accepted by the observer (`plant_params_file`) and by plant_sim (`--params-file`) and holds the
  identified values; the held-out NRMSE of the pressures improves on the nominal model's and reaches the noise;
- the identification's simulation agrees with the plant's own kernel (eha_plant_sim.integrator) to far below
  the sensor noise;
- the observer with the identified overlay on the same plant (the fused closed loop, the nodes' cores):
  no wrong isolation and no position flag over 10 seeds;
- a hold (0 V, nothing moves) gives "not identifiable", exit code 3, no values and no overlay;
- bad input (a bag without /eha/plant/applied_input, an unknown parameter name) is named, exit code 2.
"""

from __future__ import annotations

import json
import os
from pathlib import Path
from typing import Any

import pytest
import yaml

from eha_bringup.cli import main as eha_main
from eha_bringup.graph.testing import Proc, eha, ros_env
from eha_bringup.identification.model import DEFAULT_PARAMS
from eha_plant_sim.config import PlantParams

pytestmark = [pytest.mark.ros, pytest.mark.slow]

NOMINAL = PlantParams.from_config()
# coulomb_up is not among them: with the load it acts only as the sum load + F_cu (docs/identification.md "What can
# be identified"), so eha identify holds it at its base value and a mismatch in it would show as one of the load.
FRICTION = ("viscous_up", "viscous_down", "coulomb_down")


def _scaled(**factors: float) -> dict[str, float]:
    out: dict[str, float] = {}
    for name, k in factors.items():
        for n in FRICTION if name == "friction" else (name,):
            out[n] = float(getattr(NOMINAL, n)) * k
    return out


# One parameter group off at a time (run as variants of one scenario), and all together (run with -p).
SINGLE_CASES: dict[str, dict[str, float]] = {
    "bulk": _scaled(bulk_modulus_max=0.8),
    "friction": _scaled(friction=1.2),
    "load": _scaled(load_force=1.3),
    "valve": _scaled(valve_area=0.93),
}
COMBINED = _scaled(bulk_modulus_max=0.75, friction=1.25, load_force=1.25, valve_area=1.08)
# The parameters each case must report.
MUST_IDENTIFY = {
    "bulk": {"bulk_modulus_max"},
    "friction": {"viscous_up", "viscous_down", "coulomb_down"},
    "load": {"load_force"},
    "valve": {"valve_area"},
    "combined": {"bulk_modulus_max", "viscous_up", "viscous_down", "coulomb_down", "load_force", "valve_area"},
}
TRUTH = {**SINGLE_CASES, "combined": COMBINED}
SCENARIO = Path(__file__).resolve().parents[3] / "config" / "scenarios" / "identification.yaml"


def _run_graph(*args: str, timeout: float = 300.0) -> None:
    proc = eha("run", *args, "--composed", "--no-report", env=ros_env())
    rc = proc.wait(timeout)
    assert rc == 0, proc.text()


@pytest.fixture(scope="module")
def bags(tmp_path_factory: pytest.TempPathFactory) -> dict[str, Path]:
    root = tmp_path_factory.mktemp("identify")
    doc = yaml.safe_load(SCENARIO.read_text())
    doc["scenario"]["variants"] = {name: {"plant_sim": {"model": values}} for name, values in SINGLE_CASES.items()}
    scenario = root / "identification_cases.yaml"
    scenario.write_text(yaml.safe_dump(doc))
    _run_graph(str(scenario), "--duration", "12", "--jobs", "2", "--bags", str(root))
    overrides = [a for n, v in COMBINED.items() for a in ("-p", f"plant_sim.model.{n}={v!r}")]
    _run_graph("identification", "--duration", "20", "--bags", str(root), "--tag", "_combined", *overrides)
    _run_graph(
        "identification",
        "--duration",
        "4",
        "--bags",
        str(root),
        "--tag",
        "_hold",
        *("-p", "controller.reference.type=hold", "-p", "controller.controller_type=pid"),
        *("-p", "controller.pid.kp=0.0", "-p", "controller.pid.ki=0.0", "-p", "controller.pid.kd=0.0"),
    )
    out = {name: root / f"identification_cases__{name}" for name in SINGLE_CASES}
    out["combined"] = root / "identification__excite_combined"
    out["hold"] = root / "identification__excite_hold"
    return out


def identify(args: list[str], capsys: pytest.CaptureFixture[str]) -> tuple[int, dict[str, Any] | None, str]:
    capsys.readouterr()
    rc = eha_main(["identify", "--no-progress", *args])
    cap = capsys.readouterr()
    lines = [ln for ln in cap.out.splitlines() if ln.startswith("{")]
    return rc, (json.loads(lines[-1]) if lines else None), cap.err


@pytest.fixture(scope="module")
def identified(bags: dict[str, Path], tmp_path_factory: pytest.TempPathFactory) -> dict[str, tuple[int, Any, Path]]:
    """Each case identified once (exit code, JSON row, overlay), shared by the checks and the observer runs.

    Through the `eha identify` command, two processes at a time (the machine's two cores: the fits are
    single-threaded compiled loops)."""
    root = tmp_path_factory.mktemp("overlays")
    out: dict[str, tuple[int, Any, Path]] = {}
    pending = list(TRUTH)
    running: list[tuple[str, Proc]] = []
    while pending or running:
        while pending and len(running) < 2:
            case = pending.pop(0)
            plot = ["--plot", str(root / f"{case}.png")] if case == "combined" else []
            args = ["identify", "--no-progress", str(bags[case]), "-o", str(root / f"{case}.yaml"), *plot]
            running.append((case, eha(*args, env=dict(os.environ))))
        case, proc = running.pop(0)
        rc = proc.wait(600.0)
        lines = [ln for ln in proc.out if ln.startswith("{")]
        out[case] = (rc, json.loads(lines[-1]) if lines else None, root / f"{case}.yaml")
    return out


def check_against_truth(case: str, row: dict[str, Any], truth: dict[str, float]) -> None:
    params = row["parameters"]
    assert MUST_IDENTIFY[case] <= set(params), (case, row["not_identifiable"])
    assert set(params) | set(row["not_identifiable"]) == set(DEFAULT_PARAMS), row
    assert not set(params) & set(row["not_identifiable"])
    for name, why in row["not_identifiable"].items():
        assert why, name
    for name, est in row["poorly_determined"].items():  # named, and its uncertainty honest
        assert name in row["not_identifiable"]
        true = truth.get(name, float(getattr(NOMINAL, name)))
        assert abs(est["value"] - true) <= 3.0 * est["std_error"], (case, name, est, true)
    for name, est in params.items():
        true = truth.get(name, float(getattr(NOMINAL, name)))
        err = est["value"] - true
        assert abs(err) <= 0.05 * abs(true), (case, name, est, true)
        assert est["std_error"] > 0.0
        assert abs(err) <= 3.0 * est["std_error"], (case, name, est, true)


@pytest.mark.parametrize("case", sorted(SINGLE_CASES))
def test_each_mismatch_is_identified_within_5_percent_and_3_standard_errors(
    case: str, identified: dict[str, tuple[int, Any, Path]]
) -> None:
    rc, row, _overlay = identified[case]
    assert rc == 0, row
    assert row is not None
    print(case, json.dumps({"parameters": row["parameters"], "nrmse": row["nrmse"], "wall_s": row["wall_s"]}))
    check_against_truth(case, row, SINGLE_CASES[case])


def test_coulomb_up_asked_for_is_named_not_identifiable(
    bags: dict[str, Path], capsys: pytest.CaptureFixture[str]
) -> None:
    names = ",".join((*DEFAULT_PARAMS, "coulomb_up"))
    rc, row, err = identify([str(bags["friction"]), "--params", names, "--strict"], capsys)
    assert rc == 3, err  # --strict: a requested parameter is not identifiable
    assert row is not None and row["identifiable"] is True
    assert "coulomb_up" in row["not_identifiable"] and "coulomb_up" not in row["parameters"], row
    assert "coulomb_up: not identifiable" in err
    assert {"viscous_up", "viscous_down"} <= set(row["parameters"])


def test_the_fit_simulates_like_the_plant_kernel(bags: dict[str, Path]) -> None:
    """The smooth-Newton simulation of the fit against eha_plant_sim's own ZOH kernel on recorded inputs."""
    import numpy as np

    from eha_bringup.identification.data import read_id_data
    from eha_bringup.identification.fit import _NODE_SCALE, _initial_node, make_windows
    from eha_bringup.identification.model import simulate_smooth
    from eha_plant_sim.integrator import simulate_kernel

    data = read_id_data(bags["combined"])
    p = NOMINAL.replace(**COMBINED).to_array()
    for w in make_windows([data], 2.0):
        x0 = np.zeros(5)
        x0[1:] = _initial_node(w) * _NODE_SCALE
        ref = simulate_kernel(x0, w.voltage, w.modes, w.dt, 2, p)
        dev = np.abs(simulate_smooth(x0, w.voltage, w.modes, w.dt, 2, p, 1) - ref)
        rms_x, rms_p = float(np.sqrt(np.mean(dev[:, 1] ** 2))), float(np.sqrt(np.mean(dev[:, 2:] ** 2)))
        print(f"window {w.k0}: rms |smooth - plant| {rms_x:.3g} m, {rms_p:.3g} Pa; worst {dev.max(axis=0)[1:]}")
        # What the least-squares fit sees: the RMS over a window, far below the sensor noise (15 mm, 2 bar)
        assert rms_x <= 1.5e-4 and rms_p <= 1.0e4, (w.k0, rms_x, rms_p)  # 0.01 and 0.05 of the noise


def test_all_together_identified_and_the_overlay_is_accepted_by_observer_and_plant(
    bags: dict[str, Path],
    identified: dict[str, tuple[int, Any, Path]],
    tmp_path: Path,
    capsys: pytest.CaptureFixture[str],
) -> None:
    from eha_common.schema import default_params, load_params_file
    from eha_observer.config import load_plant_params
    from eha_plant_sim.simulator import SimulatorConfig

    rc, row, overlay = identified["combined"]
    plot = overlay.with_suffix(".png")
    assert rc == 0, row
    assert row is not None
    print("combined", json.dumps({"parameters": row["parameters"], "nrmse": row["nrmse"], "wall_s": row["wall_s"]}))
    check_against_truth("combined", row, COMBINED)
    for key in ("nrmse", "nrmse_base_model", "nrmse_noise_floor", "wall_s", "correlations"):
        assert key in row
    assert set(row["nrmse"]) == {"position", "p1", "p_head", "p_rod"}
    for ch in ("p1", "p_rod"):  # the channels the mismatch moves most: better than nominal, at the noise
        assert row["nrmse"][ch] < 0.9 * row["nrmse_base_model"][ch], row
        assert row["nrmse"][ch] < 1.1 * row["nrmse_noise_floor"][ch], row
    for a, cols in row["correlations"].items():
        assert cols[a] == pytest.approx(1.0)
        assert all(abs(v) <= 0.95 + 1e-9 for b, v in cols.items() if b != a)
    assert plot.stat().st_size > 10_000

    observer_model = load_plant_params(str(overlay))
    plant_values = default_params("plant_sim")
    plant_values.update(load_params_file(overlay, "plant_sim"))
    plant_model = SimulatorConfig.from_params(plant_values).plant
    for model in (observer_model, plant_model):
        for name, est in row["parameters"].items():
            assert getattr(model, name) == pytest.approx(est["value"], rel=1e-12)
        for name in row["not_identifiable"]:
            want = row["poorly_determined"].get(name, {}).get("value", getattr(NOMINAL, name))
            assert getattr(model, name) == pytest.approx(want, rel=1e-12)
        assert model.area_head == NOMINAL.area_head  # not fitted: the base model's value
        assert model.coulomb_up == NOMINAL.coulomb_up

    before = overlay.read_text()
    rc, _row, err = identify([str(bags["combined"]), "-o", str(overlay)], capsys)
    assert rc == 2 and "exists" in err and overlay.read_text() == before  # never overwritten without --force


@pytest.mark.parametrize("case", sorted(TRUTH))
def test_the_observer_with_the_identified_overlay_accuses_no_healthy_sensor(
    case: str, identified: dict[str, tuple[int, Any, Path]]
) -> None:
    """The closed loop on the mismatched plant, the observer on the overlay (`plant_params_file`), no fault,
    10 seeds x 20 s of the catalogue's sine (docs/faults.md): no wrong isolation, no position flag."""
    from eha_bringup.identification.overlay import overlay_text
    from eha_bringup.scenario.definition import inprocess_params, load_scenario
    from eha_bringup.scenario.fused import FusedLoop
    from eha_bringup.scenario.metrics import compute_metrics
    from eha_observer.config import load_plant_params

    rc, row, overlay = identified[case]
    assert rc == 0 and overlay.is_file(), row
    scenario = load_scenario("catalogue/sensor_faults")
    plant_model = {f"model.{n}": v for n, v in TRUTH[case].items()}
    # Control: the observer on the TRUE model of this plant. If it accuses a healthy sensor, the observer itself
    # fails, whatever the identification gives (then this test says so instead of blaming the overlay).
    truth_file = overlay.with_name(f"{case}_truth.yaml")
    truth_file.write_text(overlay_text(NOMINAL.replace(**TRUTH[case]), {}, {}, ["the plant's true model"]))
    control = {"plant_sim": {"seed": 1, **plant_model}, "observer": {"plant_params_file": str(truth_file)}}
    m0 = compute_metrics(FusedLoop(inprocess_params(scenario, "none", 20.0, control)[0]).run(20.0).series())
    assert m0.wrong_isolations == 0 and m0.false_alarms_before_fault == 0, (
        f"the observer on the plant's TRUE model: {m0.wrong_isolations} wrong isolations, "
        f"{m0.false_alarms_before_fault} position flags (an observer problem, not the identification's)"
    )
    for seed in range(1, 11):
        overrides = {"plant_sim": {"seed": seed, **plant_model}, "observer": {"plant_params_file": str(overlay)}}
        params, seconds = inprocess_params(scenario, "none", 20.0, overrides)
        loop = FusedLoop(params)
        if seed == 1:  # the runner's observer predicts with the overlay, its plant is the mismatched one
            assert loop.loop.observer.params == load_plant_params(str(overlay))
            assert loop.loop.plant.config.plant == NOMINAL.replace(**TRUTH[case])
        log = loop.run(seconds)
        m = compute_metrics(log.series())
        assert log.isolated is not None
        print(case, seed, "flags", m.false_alarms_before_fault, "wrong isolations", m.wrong_isolations)
        assert not log.flag.any() and m.false_alarms_before_fault == 0, (case, seed)
        assert m.wrong_isolations == 0 and not log.isolated.any(), (case, seed, m.isolated_sensor)


def test_a_hold_is_not_identifiable(bags: dict[str, Path], tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    overlay = tmp_path / "hold.yaml"
    rc, row, err = identify([str(bags["hold"]), "-o", str(overlay)], capsys)
    assert rc == 3, err
    assert row is not None
    assert row["identifiable"] is False and row["parameters"] == {}
    assert set(row["not_identifiable"]) == set(DEFAULT_PARAMS)
    assert "not identifiable" in err
    assert not overlay.exists()


def test_bad_input_is_named(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    from eha_bringup.bag.synthetic import write_closed_loop_bag

    bag = tmp_path / "no_applied_input"
    write_closed_loop_bag(bag, duration=0.5, observer_outputs=False)  # a bag without /eha/plant/applied_input
    rc, row, err = identify([str(bag)], capsys)
    assert rc == 2 and row is None
    assert "/eha/plant/applied_input" in err
    rc, row, err = identify([str(bag), "--params", "bulk_modulus_max,stroke_length"], capsys)
    assert rc == 2 and "stroke_length" in err
    rc, row, err = identify([str(tmp_path / "missing")], capsys)
    assert rc == 2 and "missing" in err
