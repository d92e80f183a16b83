"""colcon builds the workspace into the ros2-run layout: executables in lib/<pkg>, config in share."""

from __future__ import annotations

import ast
import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[3]
VENV_BIN = Path(sys.executable).parent


def console_scripts(setup_py: Path) -> list[str]:
    """Names of the console_scripts entry points of a setup.py (parsed, not executed)."""
    tree = ast.parse(setup_py.read_text())
    names: list[str] = []
    for node in ast.walk(tree):
        if isinstance(node, ast.Dict):
            for key, value in zip(node.keys, node.values, strict=False):
                if isinstance(key, ast.Constant) and key.value == "console_scripts" and isinstance(value, ast.List):
                    names += [str(e.value).split("=")[0].strip() for e in value.elts if isinstance(e, ast.Constant)]
    return names


@pytest.fixture(scope="module")
def install(tmp_path_factory: pytest.TempPathFactory) -> Path:
    base = tmp_path_factory.mktemp("colcon")
    cmd = [
        str(VENV_BIN / "colcon"),
        "--log-base",
        str(base / "log"),
        "build",
        "--base-paths",
        str(ROOT / "src"),
        "--build-base",
        str(base / "build"),
        "--install-base",
        str(base / "install"),
    ]
    env = {**os.environ, "PATH": f"{VENV_BIN}{os.pathsep}{os.environ.get('PATH', '')}"}
    proc = subprocess.run(cmd, cwd=base, capture_output=True, text=True, timeout=900, env=env, check=False)
    assert proc.returncode == 0, proc.stdout[-4000:] + proc.stderr[-4000:]
    return base / "install"


def test_every_console_script_is_installed_in_lib_pkg(install: Path) -> None:
    packages = sorted(p.parent for p in (ROOT / "src").glob("*/setup.py"))
    assert any(p.name == "eha_plant_sim" for p in packages)
    for pkg in packages:
        for script in console_scripts(pkg / "setup.py"):
            exe = install / pkg.name / "lib" / pkg.name / script
            assert exe.is_file() and os.access(exe, os.X_OK), exe
    assert (install / "eha_plant_sim" / "lib" / "eha_plant_sim" / "plant_sim").is_file()


def test_config_is_installed_in_share(install: Path) -> None:
    share = install / "eha_common" / "share" / "eha_common" / "config"
    for yaml_file in (ROOT / "config").glob("*.yaml"):
        assert (share / yaml_file.name).read_text() == yaml_file.read_text()
    for yaml_file in (ROOT / "config" / "faults").glob("*.yaml"):
        assert (share / "faults" / yaml_file.name).is_file()


def test_installed_plant_sim_finds_its_config_through_the_ament_index(install: Path) -> None:
    pyver = f"python{sys.version_info.major}.{sys.version_info.minor}"
    site = install / "eha_common" / "lib" / pyver / "site-packages"
    packages = ("eha_common", "eha_plant_sim")
    env = {
        **os.environ,
        "PYTHONPATH": os.pathsep.join(str(install / p / "lib" / pyver / "site-packages") for p in packages),
        "AMENT_PREFIX_PATH": os.pathsep.join(str(install / p) for p in packages),
        "ROS_DOMAIN_ID": "79",
        "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST",
    }
    env.pop("EHA_CONFIG_DIR", None)
    probe = subprocess.run(
        [sys.executable, "-c", "import eha_common.schema as s; print(s.__file__); print(s.config_dir())"],
        capture_output=True,
        text=True,
        env=env,
        timeout=60,
        check=False,
    )
    module_file, cfg = probe.stdout.split()
    assert module_file.startswith(str(site)) and cfg == str(install / "eha_common" / "share" / "eha_common" / "config")
    exe = install / "eha_plant_sim" / "lib" / "eha_plant_sim" / "plant_sim"
    proc = subprocess.run(
        [sys.executable, str(exe), "--ros-args", "-p", "faults.names:=['f1']"],
        capture_output=True,
        text=True,
        env=env,
        timeout=60,
        check=False,
    )
    assert proc.returncode == 2 and "faults.f1.kind" in proc.stderr


def test_installed_eha_finds_the_scenarios_and_the_catalogue(install: Path) -> None:
    # Outside the source tree the scenarios come from eha_bringup's share (the defaults from eha_common's).
    pyver = f"python{sys.version_info.major}.{sys.version_info.minor}"
    packages = ("eha_common", "eha_plant_sim", "eha_observer", "eha_belbic", "eha_ftc_switch", "eha_bringup")
    env = {
        **os.environ,
        "PYTHONPATH": os.pathsep.join(str(install / p / "lib" / pyver / "site-packages") for p in packages),
        "AMENT_PREFIX_PATH": os.pathsep.join(str(install / p) for p in packages),
    }
    env.pop("EHA_CONFIG_DIR", None)
    code = (
        "from eha_bringup.scenario import definition as scenario; "
        "from eha_bringup.results import fault_catalogue as f; "
        "print(scenario.scenarios_dir()); "
        "print(','.join(scenario.available_scenarios())); print(len(f.load_catalogue().variant_names()))"
    )
    probe = subprocess.run(
        [sys.executable, "-c", code], capture_output=True, text=True, env=env, timeout=60, check=False
    )
    assert probe.returncode == 0, probe.stderr
    where, names, variants = probe.stdout.split()
    assert where == str(install / "eha_bringup" / "share" / "eha_bringup" / "config" / "scenarios")
    assert names.split(",") == sorted(p.stem for p in (ROOT / "config" / "scenarios").glob("*.yaml"))
    assert int(variants) == 26  # the fault catalogue: 10 position-sensor rows, 16 pressure rows (docs/faults.md)
