#!/usr/bin/env bash
# Set up eha-ftc on a fresh machine: create .venv (Python 3.11) and install the pinned dependencies
# plus the project's packages (editable). Idempotent and quick when nothing changed.
set -euo pipefail
root="$(cd "$(dirname "${BASH_SOURCE[0]}")/.." && pwd)"
cd "$root"
venv="$root/.venv"
py="${PYTHON:-python3.11}"
command -v "$py" >/dev/null 2>&1 || py=python3
if [ ! -x "$venv/bin/python" ]; then
  echo "[setup] creating virtual environment in $venv" >&2
  "$py" -m venv "$venv"
fi
# One installer at a time (parallel test runs, several developers in one tree).
exec 9>"$venv/.eha-setup.lock"
flock 9
# Re-install only when the requirements or a package's metadata changed.
stamp="$venv/.eha-installed"
want="$(cat requirements.txt requirements-lock.txt src/*/setup.py src/*/setup.cfg src/*/package.xml 2>/dev/null | sha256sum | cut -c1-16)"
if [ ! -f "$stamp" ] || [ "$(cat "$stamp")" != "$want" ]; then
  echo "[setup] installing pinned dependencies" >&2
  "$venv/bin/python" -m pip install --quiet --disable-pip-version-check --upgrade "pip==26.3" "setuptools==65.5.0" "wheel==0.45.1" 2>&1 | grep -v '^WARNING: Location' >&2 || true
  "$venv/bin/python" -m pip install --quiet --disable-pip-version-check -r requirements.txt -c requirements-lock.txt 2>&1 | grep -v '^WARNING: Location' >&2 || true
  for pkg in src/*/; do
    [ -f "$pkg/setup.py" ] || continue
    "$venv/bin/python" -m pip install --quiet --disable-pip-version-check --no-deps --no-build-isolation -e "$pkg" 2>&1 | grep -v '^WARNING: Location' >&2 || true
  done
  "$venv/bin/python" -c "import rclpy, numba, rosbags, eha_common, eha_plant_sim" || { echo "[setup] install check failed" >&2; exit 1; }
  echo "$want" > "$stamp"
fi
# Compile the numba kernels once into their on-disk cache (quick when the cache is valid), so nodes
# started together do not all compile at once.
if [ ! -f "$venv/.eha-warm" ] || [ -n "$(find src -name '*.py' -newer "$venv/.eha-warm" -print -quit)" ]; then
  echo "[setup] compiling numba kernels" >&2
  "$venv/bin/python" - <<'PY' >&2 || { echo "[setup] kernel warm-up failed" >&2; exit 1; }
import numpy as np
from eha_observer.config import ObserverConfig
from eha_observer.ekbuio import Ekbuio
from eha_plant_sim.config import PlantParams
from eha_plant_sim.simulator import PlantSimulator, SimulatorConfig

from eha_observer.detector import FaultDetector
from eha_observer.isolation import IsolatingObserver, SensorIsolator
from eha_observer.supervisor import SupervisedObserver

sim = PlantSimulator(SimulatorConfig.from_config())
obs = Ekbuio(ObserverConfig.from_config(), PlantParams.from_config())
fdi = IsolatingObserver(SupervisedObserver(obs, FaultDetector()), SensorIsolator())  # and the isolation bank
for _ in range(3):
    s = sim.measure()
    fdi.process(np.array([s.position, s.p1, s.p_head, s.p_rod]), np.ones(4, dtype=np.bool_), 0.5)
    sim.step(0.5)
PY
  touch "$venv/.eha-warm"
fi
