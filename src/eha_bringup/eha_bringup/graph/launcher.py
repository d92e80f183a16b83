"""Start, watch and stop the graph's node processes (what `ros2 launch` would do on a full install).

Each node runs as its own process from the same executable `ros2 run <pkg> <exe>` starts, with
`--ros-args --params-file <run params>`. stdout/stderr go to `<log_dir>/<node>.log`.

The node processes are tied to the launcher's life: on Linux each asks the kernel for SIGTERM when its
parent dies (prctl PR_SET_PDEATHSIG), so a SIGKILLed `eha run` leaves no orphaned plant or controller
running (they shut down like on Ctrl-C; the plant's last commanded state is then up to its driver).
"""

from __future__ import annotations

import ctypes
import os
import shutil
import signal
import subprocess
import sys
import time
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import IO

from eha_bringup.errors import CommandError

# node name -> (package, executable)
EXECUTABLES: dict[str, tuple[str, str]] = {
    "plant_sim": ("eha_plant_sim", "plant_sim"),
    "observer": ("eha_observer", "observer"),
    "ftc_switch": ("eha_ftc_switch", "ftc_switch"),
    "controller": ("eha_belbic", "controller"),
}


_PR_SET_PDEATHSIG = 1  # linux/prctl.h


_LIBC = ctypes.CDLL(None) if sys.platform.startswith("linux") else None  # loaded here, not in the child


def _die_with_parent() -> None:  # pragma: no cover - runs in the child between fork and exec
    """preexec_fn: SIGTERM this process when its parent (the launcher) dies (a plain syscall, no imports)."""
    if _LIBC is not None:
        _LIBC.prctl(_PR_SET_PDEATHSIG, int(signal.SIGTERM))


def find_executable(package: str, executable: str) -> Path:
    """The console script of `package`: the venv's bin (pip install -e) or a colcon install tree."""
    bindir = Path(sys.executable).parent
    found = shutil.which(executable, path=str(bindir))
    if found:
        return Path(found)
    for prefix in os.environ.get("AMENT_PREFIX_PATH", "").split(os.pathsep):
        candidate = Path(prefix) / "lib" / package / executable
        if prefix and candidate.is_file():
            return candidate
    found = shutil.which(executable)
    if found:
        return Path(found)
    raise CommandError(f"executable '{executable}' of package '{package}' not found; run ./scripts/setup.sh")


@dataclass
class NodeProcess:
    """One running node."""

    name: str
    argv: list[str]
    log_path: Path
    popen: subprocess.Popen[bytes] | None = None
    _log: IO[bytes] | None = field(default=None, repr=False)

    def start(self, env: Mapping[str, str]) -> None:
        self._log = self.log_path.open("wb")
        self.popen = subprocess.Popen(
            self.argv,
            stdout=self._log,
            stderr=subprocess.STDOUT,
            env=dict(env),
            start_new_session=True,
            preexec_fn=_die_with_parent,  # noqa: PLW1509 - one prctl syscall
        )

    def returncode(self) -> int | None:
        return None if self.popen is None else self.popen.poll()

    def signal(self, sig: int) -> None:
        if self.popen is not None and self.popen.poll() is None:
            self.popen.send_signal(sig)

    def close_log(self) -> None:
        if self._log is not None:
            self._log.close()
            self._log = None

    def log_tail(self, lines: int = 15) -> str:
        try:
            text = self.log_path.read_text(errors="replace").splitlines()
        except OSError:
            return ""
        return "\n".join(text[-lines:])


class GraphLauncher:
    """The four node processes of one run."""

    def __init__(
        self,
        params_file: Path,
        log_dir: Path,
        env: Mapping[str, str],
        nodes: Sequence[str] = tuple(EXECUTABLES),
        extra_args: Mapping[str, Sequence[str]] | None = None,
    ) -> None:
        self.env = dict(env)
        self.processes: dict[str, NodeProcess] = {}
        log_dir.mkdir(parents=True, exist_ok=True)
        for name in nodes:
            package, exe = EXECUTABLES[name]
            argv = [str(find_executable(package, exe)), "--ros-args", "--params-file", str(params_file)]
            argv += list((extra_args or {}).get(name, ()))
            self.processes[name] = NodeProcess(name, argv, log_dir / f"{name}.log")

    def start(self) -> None:
        for proc in self.processes.values():
            proc.start(self.env)

    def dead(self) -> list[tuple[str, int]]:
        """Nodes that exited, with their return codes."""
        return [(n, rc) for n, p in self.processes.items() if (rc := p.returncode()) is not None]

    def kill(self, name: str, sig: int = signal.SIGKILL) -> None:
        self.processes[name].signal(sig)

    def stop(self, timeout_s: float = 5.0) -> dict[str, int]:
        """SIGINT every node, then SIGTERM, then SIGKILL after `timeout_s` each; returns exit codes."""
        for sig in (signal.SIGINT, signal.SIGTERM, signal.SIGKILL):
            alive = [p for p in self.processes.values() if p.popen is not None and p.returncode() is None]
            if not alive:
                break
            for p in alive:
                p.signal(sig)
            deadline = time.monotonic() + timeout_s
            while time.monotonic() < deadline and any(p.returncode() is None for p in alive):
                time.sleep(0.02)
        codes = {}
        for name, p in self.processes.items():
            if p.popen is not None:
                p.popen.wait()
                codes[name] = p.popen.returncode
            p.close_log()
        return codes
