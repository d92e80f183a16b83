"""The controller core the node and the in-process runner call: one of BELBIC / PID behind a guard.

    ctrl = PositionController.from_params(values)     # validated controller parameters (config.load())
    out = ctrl.step(r_k, y_k)                         # once per feedback sample k
    out.command                                       # u_k in V, in [-output_limit, output_limit]

A sample whose reference or feedback is not finite, or beyond +-MAX_ABS_INPUT_M (no cylinder's position:
a finite 1e308 would overflow the law's products to inf and 0 * inf = NaN, into its weights for good),
never reaches the control law (no filter, integrator or learning law sees it): the previous command is
held (0 V before the first good sample) and the event is counted. The guard is here, not in the node, so
the runner and the node behave identically.

Stale feedback (docs/safety.md): once more than `stale_samples` consecutive samples had no usable input
(non-finite or missing feedback, or samples never received: `step(..., missed=n)`), the command is 0 V
(pump stopped) instead of the held one, and stays 0 V until a usable sample arrives; that sample restarts
the law's filters (low-pass, derivative, anti-windup memory) from its own value, so nothing old is
integrated or differentiated. `stale_samples = 0` keeps the held command forever (the behaviour before the
watchdog existed).
"""

from __future__ import annotations

import math
from collections.abc import Mapping
from dataclasses import dataclass
from typing import Any, NamedTuple

from eha_belbic.belbic import Belbic
from eha_belbic.config import BelbicConfig, ControllerConfig, PidConfig, controller_config
from eha_belbic.errors import ControllerConfigError
from eha_belbic.pid import Pid

Core = Belbic | Pid
MAX_ABS_INPUT_M = 1.0e6  # m: larger |reference| or |feedback| is unusable, as a non-finite one (module docstring)


class ControllerOutput(NamedTuple):
    """Result of one sample: the command and the labelled internal signals (NaN when the sample was held)."""

    command: float  # V
    signals: tuple[float, ...]
    held: bool  # True: input not finite, previous command repeated, core not stepped


@dataclass
class ControllerCounters:
    steps: int = 0  # samples the control law ran on
    held: int = 0  # samples answered with the held command (non-finite reference or feedback)
    nonfinite_feedback: int = 0  # non-finite or beyond +-MAX_ABS_INPUT_M
    nonfinite_reference: int = 0  # non-finite or beyond +-MAX_ABS_INPUT_M
    stale: int = 0  # samples answered with 0 V because the feedback was stale (subset of `held`)
    missed: int = 0  # samples never received (gaps in the feedback stamps)
    restarts: int = 0  # resumptions after a stale period (filters restarted)


def make_core(config: ControllerConfig) -> Core:
    if isinstance(config, BelbicConfig):
        return Belbic(config)
    return Pid(config)


class PositionController:
    """Non-finite guard + held output around a BELBIC or PID core."""

    def __init__(self, config: ControllerConfig, stale_samples: int = 0) -> None:
        if isinstance(stale_samples, bool) or not isinstance(stale_samples, int) or stale_samples < 0:
            raise ControllerConfigError(f"stale_samples = {stale_samples!r} must be an integer >= 0 (0 = never)")
        self.core: Core = make_core(config)
        self.kind = "belbic" if isinstance(config, BelbicConfig) else "pid"
        self.counters = ControllerCounters()
        self.stale_samples = stale_samples
        self._last = 0.0
        self._unusable = 0  # consecutive samples without a usable input (received or missed)
        self._nan_signals = tuple(math.nan for _ in self.core.signal_names)

    @classmethod
    def from_params(cls, values: Mapping[str, Any]) -> PositionController:
        """From a validated node parameter mapping (`config.validate` / `config.load`).

        `feedback_timeout` (s) / `sample_period` (s) gives `stale_samples` (absent: 0, never stale).
        """
        timeout = values.get("feedback_timeout")
        stale = 0 if timeout is None else max(1, round(float(timeout) / float(values["sample_period"])))
        return cls(controller_config(values), stale)

    @property
    def signal_names(self) -> tuple[str, ...]:
        return self.core.signal_names

    @property
    def config(self) -> ControllerConfig:
        return self.core.config

    @property
    def last_command(self) -> float:
        return self._last

    def reconfigure(self, config: ControllerConfig) -> None:
        """Runtime parameter change of the same controller type (state kept)."""
        core = self.core
        if isinstance(core, Belbic) and isinstance(config, BelbicConfig):
            core.reconfigure(config)
            return
        if isinstance(core, Pid) and isinstance(config, PidConfig):
            core.reconfigure(config)
            return
        raise ControllerConfigError(
            f"cannot switch a running {self.kind} controller to {type(config).__name__}; "
            "parameter 'controller_type' is read-only"
        )

    def reset(self) -> None:
        self.core.reset()
        self._last = 0.0
        self._unusable = 0

    @property
    def stale(self) -> bool:
        """The feedback is stale: the controller commands 0 V until a usable sample arrives."""
        return self.stale_samples > 0 and self._unusable > self.stale_samples

    def mark_stale(self) -> ControllerOutput:
        """Declare the feedback stale now (the node's wall-clock check: no feedback message at all) -> 0 V."""
        if self.stale_samples > 0:
            self._unusable = max(self._unusable, self.stale_samples + 1)
        return self._stop()

    def _stop(self) -> ControllerOutput:
        self.counters.held += 1
        self.counters.stale += 1
        self._last = 0.0
        return ControllerOutput(0.0, self._nan_signals, True)

    def hold(self) -> ControllerOutput:
        """Answer a sample without running the law: the previous command again."""
        self.counters.held += 1
        return ControllerOutput(self._last, self._nan_signals, True)

    def step(self, reference: float, feedback: float, missed: int = 0) -> ControllerOutput:
        """u_k for r_k (m) and y_k (m); a non-finite input is counted and answered with the held command
        (0 V once the feedback is stale). `missed` = samples since the previous call that never arrived."""
        if missed > 0:
            self.counters.missed += missed
            self._unusable += missed
        ok_y = abs(feedback) <= MAX_ABS_INPUT_M  # False for NaN too
        ok_r = abs(reference) <= MAX_ABS_INPUT_M
        if not (ok_y and ok_r):
            if not ok_y:
                self.counters.nonfinite_feedback += 1
            if not ok_r:
                self.counters.nonfinite_reference += 1
            self._unusable += 1
            return self._stop() if self.stale else self.hold()
        if self.stale:
            self.core.restart_filters()  # nothing from before the stale period enters the law
            self.counters.restarts += 1
        self._unusable = 0
        u, sig = self.core.step(reference, feedback)
        self.counters.steps += 1
        self._last = u
        return ControllerOutput(u, sig, False)
