"""Parameter names on the command line and in files, through the real commands (issue 26): `eha run`,
`eha experiments`, `eha tune` and the node executables refuse an unknown node, file section or parameter
with a did-you-mean naming where it came from (exit 2, one line, no traceback), and take the ROS spelling
`NAME:=VALUE` exactly as `NAME=VALUE`."""

from __future__ import annotations

import json
import os
import subprocess
import sys
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path

import pytest

from eha_bringup.bag.synthetic import write_closed_loop_bag
from eha_bringup.cli import main
from eha_bringup.scenario.closed_loop import run_inprocess
from eha_bringup.scenario.definition import load_scenario
from eha_bringup.scenario.metrics import compute_metrics
from eha_common import testing
from eha_plant_sim.faults import StepFault

NODES_LIST = "nodes: controller, ftc_switch, observer, plant_sim"


def eha(args: list[str], capsys: pytest.CaptureFixture[str]) -> tuple[int, str, str]:
    rc = main(args)
    out, err = capsys.readouterr()
    return rc, out, err


def _file(path: Path, text: str) -> Path:
    path.write_text(text)
    return path


def _bad_run_items(tmp: Path) -> list[tuple[list[str], list[str]]]:
    typo_section = _file(tmp / "typo_section.yaml", "obsrver:\n  ros__parameters:\n    detector: {kappa: 0.02}\n")
    typo_param = _file(tmp / "typo_param.yaml", "/**/observer:\n  ros__parameters:\n    detector: {kapa: 0.02}\n")
    return [
        (
            ["-p", "obsrver.detector.kappa=0.02"],
            ["-p 'obsrver.detector.kappa=0.02': unknown node 'obsrver' (did you mean 'observer'?); " + NODES_LIST],
        ),
        (
            ["-p", "detector.kappa=0.02"],
            ["-p 'detector.kappa=0.02': unknown node 'detector' (did you mean 'observer.detector.kappa'?"],
        ),
        (
            ["-p", "observer.detector.kapa:=0.02"],
            [
                "-p 'observer.detector.kapa:=0.02': unknown parameter 'detector.kapa' for node 'observer' "
                "(did you mean 'detector.kappa'?)"
            ],
        ),
        (
            ["-p", "observer.detector.kappa:=-1"],
            ["-p 'observer.detector.kappa:=-1': parameter 'detector.kappa' = -1.0 is out of range"],
        ),
        (
            ["-p", "plant_sim.faults.additive.valeu=0.1"],
            ["-p 'plant_sim.faults.additive.valeu=0.1': fault 'additive'", "'valeu' (did you mean 'value'?)"],
        ),
        (
            ["--params-file", str(typo_section)],
            [
                f"parameter file {typo_section}: section 'obsrver' names no known node (did you mean 'observer'?); "
                + NODES_LIST
            ],
        ),
        (
            ["--params-file", str(typo_param)],
            [
                f"parameter file {typo_param}, section '/**/observer': unknown parameter 'detector.kapa' for node "
                "'observer' (did you mean 'detector.kappa'?)"
            ],
        ),
    ]


def test_run_refuses_unknown_names_with_did_you_mean(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    for extra, parts in _bad_run_items(tmp_path):
        rc, out, err = eha(
            ["run", "additive_sine", "--no-ros", "--duration", "0.2", "--bags", str(tmp_path / "b"), *extra], capsys
        )
        assert rc == 2, (extra, err)
        assert err.startswith("eha run: error: ") and err.count("\n") == 1, err  # one line, no traceback
        for part in parts:
            assert part in err, (extra, err)
        assert out == ""  # nothing ran
    rc, _, err = eha(
        [
            "experiments",
            "--no-ros",
            "--duration",
            "0.2",
            "--scenarios",
            "additive_sine",
            "-p",
            "obsrver.detector.kappa=0.02",
        ],
        capsys,
    )
    assert rc == 2 and "unknown node 'obsrver' (did you mean 'observer'?)" in err, err
    assert not (tmp_path / "b").exists()


def test_scenario_file_typos_are_named(tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    cases = {
        "section": (
            "scenario: {duration: 1}\nobsrver:\n  ros__parameters: {detector: {kappa: 0.02}}\n",
            "unknown section(s) ['obsrver'] (did you mean 'observer'?)",
        ),
        "variant_node": (
            "scenario: {duration: 1, variants: {x: {contoller: {output_limit: 5}}}}\n",
            "variant 'x': 'contoller' is not a node section (did you mean 'controller'?)",
        ),
        "variant_param": (
            "scenario: {duration: 1, variants: {x: {observer: {detector: {kapa: 0.02}}}}}\n",
            "variant 'x': unknown parameter 'detector.kapa' for node 'observer' (did you mean 'detector.kappa'?)",
        ),
        "section_param": (
            "scenario: {duration: 1}\nplant_sim:\n  ros__parameters: {sensors: {postion_std: 0.001}}\n",
            "section 'plant_sim': unknown parameter 'sensors.postion_std' for node 'plant_sim' "
            "(did you mean 'sensors.position_std'?)",
        ),
    }
    for name, (text, part) in cases.items():
        f = _file(tmp_path / f"{name}.yaml", text)
        rc, _, err = eha(["run", str(f), "--no-ros"], capsys)
        assert rc == 2 and str(f) in err and part in err, (name, err)


def _row(args: list[str], capsys: pytest.CaptureFixture[str]) -> dict:
    rc, out, err = eha(
        ["run", "additive_sine", "--variant", "ftc_on", "--no-ros", "--duration", "1.0", "--json", *args], capsys
    )
    assert rc == 0, err
    rows = json.loads(out)
    assert len(rows) == 1
    return rows[0]


def test_ros_spelling_and_params_file_give_the_values_of_plain_overrides(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    # kappa 0.5 mm is below the no-fault |d^s|: false alarms, which the configured 30 mm never gives (1 s, no fault).
    plain = _row(["-p", "observer.detector.kappa=0.0005"], capsys)
    ros = _row(["-p", "observer.detector.kappa:=0.0005"], capsys)
    f = _file(
        tmp_path / "k.yaml",
        "/**:\n  ros__parameters: {}\nobserver:\n  ros__parameters:\n    detector:\n      kappa: 0.0005\n",
    )
    from_file = _row(["--params-file", str(f)], capsys)
    default = _row([], capsys)
    assert plain == ros == from_file
    sc = load_scenario("additive_sine")
    log = run_inprocess(sc, "ftc_on", duration=1.0, overrides={"observer": {"detector.kappa": 0.0005}})
    reference = compute_metrics(log.series()).as_dict()
    assert plain["false_alarms_before_fault"] == reference["false_alarms_before_fault"] > 0
    assert plain["control_effort_rms_v"] == reference["control_effort_rms_v"]
    assert default["false_alarms_before_fault"] == 0
    # -p after a params file wins, as on a node's command line
    later = _row(["--params-file", str(f), "-p", "observer.detector.kappa:=0.03"], capsys)
    assert later == default


@pytest.fixture(scope="module")
def small_bag(tmp_path_factory: pytest.TempPathFactory) -> Path:
    bag = tmp_path_factory.mktemp("tune") / "run"
    write_closed_loop_bag(
        bag,
        duration=4.0,
        seed=3,
        faults=[StepFault(name="add", start=3.0, end=3.5, value=0.06)],
        observer_outputs=False,
    )
    return bag


def _tune(bag: Path, out: Path, extra: list[str], capsys: pytest.CaptureFixture[str]) -> dict:
    rc, _, err = eha(
        ["tune", str(bag), "-o", str(out), "--kappa", "0.01,0.02", "--no-plot", "--no-progress", *extra], capsys
    )
    assert rc == 0, err
    return json.loads((out / "tune.json").read_text())


def test_tune_parameters(small_bag: Path, tmp_path: Path, capsys: pytest.CaptureFixture[str]) -> None:
    typo = _file(tmp_path / "typo.yaml", "obsrver:\n  ros__parameters: {noise: {r_scale: 4.0}}\n")
    spec = _file(tmp_path / "spec.yaml", "params: {noise: {r_scal: 4.0}}\n")
    for extra, part in [
        (
            ["-p", "noise.r_scal:=4"],
            "-p 'noise.r_scal:=4': unknown parameter 'noise.r_scal' for node 'observer' "
            "(did you mean 'noise.r_scale'?)",
        ),
        (["-p", "noise.r_scale"], "-p 'noise.r_scale' must be NAME=VALUE or NAME:=VALUE"),
        (
            ["--params-file", str(typo)],
            f"parameter file {typo}: section 'obsrver' names no known node (did you mean 'observer'?)",
        ),
        (["-c", str(spec)], f"--config {spec}, 'params': unknown parameter 'noise.r_scal' for node 'observer'"),
    ]:
        rc, _, err = eha(["tune", str(small_bag), "-o", str(tmp_path / "x"), *extra], capsys)
        assert rc == 2 and part in err and err.count("\n") == 1, (extra, err)
    good = _file(
        tmp_path / "good.yaml",
        "controller:\n  ros__parameters: {output_limit: 5.0}\n/observer:\n  ros__parameters: {noise: {r_scale: 4.0}}\n",
    )
    plain = _tune(small_bag, tmp_path / "plain", ["-p", "noise.r_scale=4"], capsys)
    ros = _tune(small_bag, tmp_path / "ros", ["-p", "noise.r_scale:=4"], capsys)
    from_file = _tune(small_bag, tmp_path / "file", ["--params-file", str(good)], capsys)
    default = _tune(small_bag, tmp_path / "default", [], capsys)
    assert plain["observer_parameters"]["noise.r_scale"] == 4.0
    assert plain["observer_parameters"] == ros["observer_parameters"] == from_file["observer_parameters"]
    assert plain["rows"] == ros["rows"] == from_file["rows"]
    assert default["observer_parameters"]["noise.r_scale"] == 1.0 and default["rows"] != plain["rows"]


def _start(exe: str, args: list[str]) -> subprocess.CompletedProcess[str]:
    env = {**os.environ, "ROS_DOMAIN_ID": str(testing.random_domain_id()), "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST"}
    path = Path(sys.executable).with_name(exe)
    return subprocess.run(
        [str(path), "--ros-args", *args], capture_output=True, text=True, timeout=120, env=env, check=False
    )


@pytest.mark.ros
def test_node_refuses_a_section_or_prefix_naming_no_node(tmp_path: Path) -> None:
    bad = _file(
        tmp_path / "bad.yaml",
        "/**:\n  ros__parameters: {}\n/ns/obsrver:\n  ros__parameters: {detector: {kappa: 0.02}}\n",
    )
    cases = [
        (
            "observer",
            ["--params-file", str(bad)],
            f"parameter file {bad}: section '/ns/obsrver' names no known node (did you mean 'observer'?)",
        ),
        (
            "ftc_switch",
            ["-p", "obsrver:detector.kappa:=0.02"],
            "-p 'obsrver:detector.kappa:=0.02': unknown node 'obsrver' (did you mean 'observer'?)",
        ),
        ("controller", ["-p", "output_limit=5.0"], "ROS arguments take ':=': -p output_limit:=5.0"),
    ]
    with ThreadPoolExecutor(max_workers=2) as pool:
        procs = list(pool.map(lambda c: _start(c[0], c[1]), cases))
    for (exe, _args, part), proc in zip(cases, procs, strict=True):
        assert proc.returncode == 2, f"{exe}: exit {proc.returncode}\n{proc.stderr}"
        assert "[FATAL]" in proc.stderr and part in proc.stderr, f"{exe}:\n{proc.stderr}"
        assert "Traceback" not in proc.stderr


@pytest.mark.ros
def test_graph_run_takes_the_ros_spelling_and_params_files(tmp_path: Path, capfd: pytest.CaptureFixture[str]) -> None:
    # capfd: rclpy's EventsExecutor enables faulthandler, which needs a real stderr file descriptor
    import yaml

    f = _file(tmp_path / "p.yaml", "/**/ftc_switch:\n  ros__parameters: {max_hold_samples: 7}\n")
    args = ["run", "additive_sine", "--variant", "ftc_on", "--duration", "0.2", "--composed", "--no-report"]
    args += ["--domain-id", str(testing.random_domain_id()), "--bags", str(tmp_path / "bags"), "--params-file", str(f)]
    rc, _, err = eha([*args, "-p", "observer.detector.kappa:=0.02"], capfd)
    assert rc == 0, err
    meta = yaml.safe_load((tmp_path / "bags" / "additive_sine__ftc_on" / "metadata.yaml").read_text())
    used = yaml.safe_load(meta["rosbag2_bagfile_information"]["custom_data"]["eha.params"])  # what the nodes got
    assert used["observer"]["detector.kappa"] == 0.02  # configured: 0.03
    assert used["ftc_switch"]["max_hold_samples"] == 7
