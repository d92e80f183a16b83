"""Helpers for CLI tests: `eha` and test publishers as subprocesses on a random, localhost-only domain.

Used by the tests of this package (like eha_common.testing), not by the CLI itself.
"""

from __future__ import annotations

import os
import re
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

from eha_common.testing import random_domain_id

TEST_DIR = Path(__file__).resolve().parents[2] / "test"
# Parameter overrides for a lockstep run that a test loads with other processes (a flood, players starting up):
# the ring's wall-clock give-ups (observer: a sample incomplete for `sample_timeout`, a part still missing
# `sample_repeat_grace` after the plant re-published the sample; switch: a sensor sample missing for
# `sensor_grace`) would then fire for a part that is only late, or lost once and re-published 0.1 s later, and
# change the lockstep result for a reason that is not what the test is about. Patient, a lost best-effort part
# gets ~10 re-publishes before it counts as a dropout (docs/observer.md "Matching").
PATIENT_LOCKSTEP = {
    "observer": {"sample_timeout": 10.0, "sample_repeat_grace": 1.0},
    "ftc_switch": {"sensor_grace": 1.0, "lockstep_timeout": 60.0},
}


def ros_env() -> dict[str, str]:
    env = dict(os.environ)
    env["ROS_DOMAIN_ID"] = str(random_domain_id())
    env["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    env["PYTHONUNBUFFERED"] = "1"
    return env


class Proc:
    """A subprocess whose stdout / stderr lines are collected by background threads."""

    def __init__(
        self, args: list[str], env: dict[str, str], cwd: Path | None = None, new_session: bool = False
    ) -> None:
        self.args = args
        # new_session: its own process group, so `ctrl_c()` reaches it (and its children in the group) as a
        # terminal's Ctrl-C would, not the test's process.
        self.p = subprocess.Popen(
            args,
            env=env,
            cwd=cwd,
            stdout=subprocess.PIPE,
            stderr=subprocess.PIPE,
            text=True,
            start_new_session=new_session,
        )
        self.out: list[str] = []
        self.err: list[str] = []
        self._threads = [
            threading.Thread(target=self._pump, args=(self.p.stdout, self.out), daemon=True),
            threading.Thread(target=self._pump, args=(self.p.stderr, self.err), daemon=True),
        ]
        for t in self._threads:
            t.start()

    @staticmethod
    def _pump(stream, sink: list[str]) -> None:  # type: ignore[no-untyped-def]
        for line in stream:
            sink.append(line.rstrip("\n"))

    def wait_line(self, pattern: str, timeout: float, stream: str = "any") -> re.Match[str]:
        rx = re.compile(pattern)
        deadline = time.monotonic() + timeout
        while time.monotonic() < deadline:
            lines = {"out": self.out, "err": self.err}.get(stream, self.out + self.err)
            for line in list(lines):
                m = rx.search(line)
                if m:
                    return m
            if self.p.poll() is not None and time.monotonic() > deadline - timeout + 0.5:
                break
            time.sleep(0.02)
        raise AssertionError(f"no line matching {pattern!r} from {self.args}:\n{self.text()}")

    def stop(self, sig: int = signal.SIGINT, timeout: float = 15.0) -> int:
        if self.p.poll() is None:
            self.p.send_signal(sig)
        rc = self.p.wait(timeout=timeout)
        for t in self._threads:
            t.join(timeout=5.0)
        return rc

    def ctrl_c(self, timeout: float = 60.0) -> int:
        """SIGINT to the process group (as a terminal's Ctrl-C: the process and the children that stayed in its
        group; needs `new_session`), then wait for the exit code."""
        if self.p.poll() is None:
            os.killpg(self.p.pid, signal.SIGINT)
        return self.wait(timeout)

    def wait(self, timeout: float = 60.0) -> int:
        rc = self.p.wait(timeout=timeout)
        for t in self._threads:
            t.join(timeout=5.0)
        return rc

    def text(self) -> str:
        return "\n".join(["--- stdout", *self.out, "--- stderr", *self.err])

    def kill(self) -> None:
        if self.p.poll() is None:
            self.p.kill()
            self.p.wait(timeout=10.0)


def eha(*args: str, env: dict[str, str], cwd: Path | None = None, new_session: bool = False) -> Proc:
    return Proc([sys.executable, "-m", "eha_bringup.cli", *args], env, cwd, new_session)


def talker(*args: str, env: dict[str, str]) -> Proc:
    """test/talker.py (JointState position = [k] at --rate Hz); returns once it is publishing."""
    proc = Proc([sys.executable, str(TEST_DIR / "talker.py"), *args], env)
    proc.wait_line(r"^ready$", 30.0, "out")
    return proc
