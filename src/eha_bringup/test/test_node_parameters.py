"""Bad parameters for every node executable: at start-up (subprocess `<exe> --ros-args --params-file bad.yaml`:
exit code 2, [FATAL], the parameter or file named) and at runtime through the node's parameter service, as a
remote `ros2 param set` would do it (rejected with a reason, the node keeps its value)."""

from __future__ import annotations

import os
import subprocess
import sys
from collections.abc import Callable
from concurrent.futures import ThreadPoolExecutor
from pathlib import Path
from typing import Any

import pytest
import rclpy
from rclpy.parameter import Parameter
from rclpy.parameter_client import AsyncParameterClient

from eha_belbic.controller_node import ControllerNode
from eha_common import testing
from eha_ftc_switch.switch_node import FtcSwitchNode
from eha_observer.observer_node import ObserverNode
from eha_plant_sim.plant_node import PlantSimNode

pytestmark = pytest.mark.ros

# node -> (unknown name + its suggestion, wrong type (name: yaml value), out of range (name: yaml value))
CASES: dict[str, dict[str, tuple[str, str, str]]] = {
    "plant_sim": {
        "unknown": ("sensors.postion_std", "0.01", "did you mean 'sensors.position_std'"),
        "type": ("seed", '"abc"', "wrong type"),
        "range": ("sensors.position_std", "-0.5", "out of range"),
    },
    "observer": {
        "unknown": ("detector.kapa", "0.02", "did you mean 'detector.kappa'"),
        "type": ("sample_timeout", '"abc"', "wrong type"),
        "range": ("detector.kappa", "0.0", "out of range"),
    },
    "ftc_switch": {
        "unknown": ("max_hold_sample", "3", "did you mean 'max_hold_samples'"),
        "type": ("enabled", "3", "wrong type"),
        "range": ("max_hold_samples", "5000", "out of range"),
    },
    "controller": {
        "unknown": ("output_limt", "5.0", "did you mean 'output_limit'"),
        "type": ("output_limit", '"ten"', "wrong type"),
        "range": ("belbic.alpha", "5.0", "out of range"),
    },
}


def _nested(name: str, value: str) -> str:
    """`a.b.c: v` as the nested YAML of a params file."""
    *parents, leaf = name.split(".")
    lines = [f"{'  ' * (2 + i)}{p}:" for i, p in enumerate(parents)]
    lines.append(f"{'  ' * (2 + len(parents))}{leaf}: {value}")
    return "\n".join(lines)


def _start(exe: str, params: Path) -> subprocess.CompletedProcess[str]:
    env = {**os.environ, "ROS_DOMAIN_ID": str(testing.random_domain_id()), "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST"}
    path = Path(sys.executable).with_name(exe)
    args = [str(path), "--ros-args", "--params-file", str(params)]
    return subprocess.run(args, capture_output=True, text=True, timeout=120, env=env, check=False)


@pytest.mark.parametrize("node", list(CASES))
def test_bad_params_file_exits_2_naming_the_problem(node: str, tmp_path: Path) -> None:
    files: dict[str, tuple[Path, str]] = {}
    syntax = tmp_path / "syntax.yaml"
    syntax.write_text(f"{node}:\n  ros__parameters:\n    seed: [1\n")  # unclosed flow sequence
    files["syntax"] = (syntax, "line 3")
    for case, (name, value, needle) in CASES[node].items():
        f = tmp_path / f"{case}.yaml"
        f.write_text(f"{node}:\n  ros__parameters:\n{_nested(name, value)}\n")
        files[case] = (f, needle)
    with ThreadPoolExecutor(max_workers=2) as pool:  # 2 cores: halve the wall time of 4 node starts
        procs = dict(zip(files, pool.map(lambda item: _start(node, item[0]), files.values()), strict=True))
    for case, proc in procs.items():
        path, needle = files[case]
        err = proc.stderr
        assert proc.returncode == 2, f"{node} {case}: exit {proc.returncode}\n{err}"
        assert "[FATAL]" in err and needle in err, f"{node} {case}:\n{err}"
        if case == "syntax":
            assert str(path) in err and "not valid YAML" in err
        else:
            assert CASES[node][case][0] in err  # the parameter is named


# ---- runtime, through the parameter service -----------------------------------------------------------

# node class -> [(parameter, bad value, fragment of the reason)]
RUNTIME: dict[str, tuple[Callable[..., Any], list[tuple[str, Any, str]]]] = {
    "plant_sim": (PlantSimNode, [("sensors.position_std", -1.0, "out of range"), ("seed", 3, "read-only")]),
    "observer": (ObserverNode, [("detector.kappa", -1.0, "out of range"), ("sample_period", 0.002, "read-only")]),
    "ftc_switch": (FtcSwitchNode, [("max_hold_samples", -3, "out of range"), ("clock_mode", "realtime", "read-only")]),
    "controller": (ControllerNode, [("belbic.alpha", 5.0, "out of range"), ("controller_type", "pid", "read-only")]),
}


@pytest.mark.parametrize("node", list(RUNTIME))
def test_runtime_sets_are_rejected_with_a_reason(node: str) -> None:
    cls, cases = RUNTIME[node]
    with testing.private_context() as ctx:
        target = cls(context=ctx)
        remote = rclpy.create_node("remote_operator", context=ctx)
        exe = testing.make_executor(ctx)
        exe.add_node(target)
        exe.add_node(remote)
        try:
            client = AsyncParameterClient(remote, node)
            assert testing.spin_until(exe, client.services_are_ready, 10.0)
            wrong_type = ("diagnostics_period" if node != "ftc_switch" else "enabled", "fast")
            calls = [*cases, (*wrong_type, "")]
            before = {name: target.get_parameter(name).value for name, _, _ in calls}
            for name, value, fragment in calls:
                fut = client.set_parameters([Parameter(name, value=value)])
                assert testing.spin_until(exe, fut.done, 10.0)
                result = fut.result().results[0]
                assert not result.successful, (node, name, value)
                assert result.reason and (fragment in result.reason or not fragment), (node, name, result.reason)
                if fragment == "out of range":
                    assert name in result.reason  # our schema names the parameter and what is allowed
            fut = client.set_parameters([Parameter("no_such_parameter", value=1.0)])
            assert testing.spin_until(exe, fut.done, 10.0)
            assert not fut.result().results[0].successful  # an unknown name is not created
            assert {name: target.get_parameter(name).value for name, _, _ in calls} == before
            assert not target.has_parameter("no_such_parameter")
        finally:
            exe.shutdown()
            target.destroy_node()
            remote.destroy_node()
