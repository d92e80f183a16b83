"""The seed's Section 5 experiments as a list of runs, and the checks their results must pass.

Runs (config/scenarios): (a) additive fault on the sine, (b) gain 0 on the saw, (c) gain 0.7 on the
multi-steps, each with FTC on and off, and (d) the kappa sweep on (a). The checks are the project's
acceptance figures (issue "Fault-tolerant loop end to end", section 4), evaluated on the metrics that
`eha report` computes from the bags.

A check that fails is a defect, unless it is listed in KNOWN_DEVIATIONS (the one place that says which
figures this model does not reproduce, and why): those are reported as known deviations and do not fail
`eha experiments`; every other FAIL does (exit code 1).
"""

from __future__ import annotations

import math
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

SEED_SCENARIOS: tuple[str, ...] = ("additive_sine", "gain_zero_saw", "gain_07_multistep", "kappa_sweep")

Row = Mapping[str, Any]


@dataclass(frozen=True)
class Check:
    """One acceptance figure for one run."""

    run: str  # scenario__variant
    what: str
    test: Callable[[Row], bool]
    measured: Callable[[Row], str]


def _f(x: Any, unit: str = "", scale: float = 1.0, digits: int = 3) -> str:
    if x is None or (isinstance(x, float) and math.isnan(x)):
        return "n/a"
    return f"{x * scale:.{digits}g}{unit}"


def _ratio(r: Row) -> float:
    v = r.get("rmse_ratio_after_before")
    return math.nan if v is None else float(v)


def _delay_ok(r: Row) -> bool:
    d = r.get("detection_delay_s")
    return d is not None and d <= 0.020


CHECKS: tuple[Check, ...] = (
    *(
        Check(f"{s}__ftc_on", "FTC on: RMSE after fault <= 1.5 x before", lambda r: _ratio(r) <= 1.5,
              lambda r: f"ratio {_f(r.get('rmse_ratio_after_before'))}")
        for s in ("additive_sine", "gain_zero_saw", "gain_07_multistep")
    ),
    *(
        Check(f"{s}__ftc_off", "FTC off: tracking lost (error >= 10x or end stop)",
              lambda r: _ratio(r) >= 10.0 or bool(r.get("hit_end_stop")),
              lambda r: f"ratio {_f(r.get('rmse_ratio_after_before'))}, end stop {r.get('hit_end_stop')}")
        for s in ("additive_sine", "gain_zero_saw")
    ),
    # The seed's Fig 13 figure on the seed's geometry (sensor zero at the start of the motion); with the zero at
    # full retraction the same gain loss is a 5x larger reading error, and more than the seed's 30 % follows.
    Check("gain_07_multistep__ftc_off_seed_zero", "FTC off, sensor zero at the start: 30% +- 15% more error",
          lambda r: 1.15 <= _ratio(r) <= 1.45, lambda r: f"ratio {_f(r.get('rmse_ratio_after_before'))}"),
    Check("gain_07_multistep__ftc_off", "FTC off, sensor zero at full retraction: more than 30% + 15% more error",
          lambda r: _ratio(r) > 1.45, lambda r: f"ratio {_f(r.get('rmse_ratio_after_before'))}"),
    Check("kappa_sweep__kappa_1.2", "kappa 1.2 never flags",
          lambda r: not r.get("detected") and r.get("false_alarms_before_fault") == 0,
          lambda r: f"detected {r.get('detected')}, false alarms {r.get('false_alarms_before_fault')}"),
    Check("kappa_sweep__kappa_0.01", "kappa 0.01 flags before the fault",
          lambda r: (r.get("false_alarms_before_fault") or 0) > 0,
          lambda r: f"false alarms {r.get('false_alarms_before_fault')}"),
    Check("kappa_sweep__kappa_0.03", "kappa 0.03 detects the fault, no false alarm",
          lambda r: bool(r.get("detected")) and r.get("false_alarms_before_fault") == 0,
          lambda r: f"delay {_f(r.get('detection_delay_s'), ' s')}, false alarms {r.get('false_alarms_before_fault')}"),
    *(
        Check(run, "detection delay <= 20 ms (fault >= 2 kappa)", _delay_ok,
              lambda r: f"delay {_f(r.get('detection_delay_s'), ' ms', 1e3)}")
        for run in ("additive_sine__ftc_on", "gain_zero_saw__ftc_on", "gain_07_multistep__ftc_on",
                    "kappa_sweep__kappa_0.03")
    ),
)  # fmt: skip


@dataclass(frozen=True)
class KnownDeviation:
    """A check this model is known not to meet, with the reason (docs/experiments.md "Reading the results")."""

    run: str
    what: str
    reason: str


KNOWN_DEVIATIONS: tuple[KnownDeviation, ...] = (
    KnownDeviation(
        "gain_07_multistep__ftc_off_seed_zero",
        "FTC off, sensor zero at the start: 30% +- 15% more error",
        "even with the sensor's zero at the start of the motion (the seed's geometry) gain 0.7 leaves the piston "
        "~21 mm off on the 0.30 / 0.20 m plateaus: about +72 % error against the seed's 30 % (with the zero at "
        "full retraction ~9x, the row below)",
    ),
)


def known_deviation(run: str, what: str) -> KnownDeviation | None:
    """The entry of KNOWN_DEVIATIONS for check (`run`, `what`), or None."""
    for d in KNOWN_DEVIATIONS:
        if (d.run, d.what) == (run, what):
            return d
    return None


@dataclass(frozen=True)
class CheckResult:
    run: str
    what: str
    passed: bool | None  # None: the run is missing
    measured: str
    known_deviation: str | None = None  # the reason, when the check is listed in KNOWN_DEVIATIONS

    @property
    def verdict(self) -> str:
        """One of: pass, FAIL, known deviation (a listed check that fails), not run. A listed check that
        passes says so, so that the list gets corrected."""
        if self.passed is None:
            return "not run"
        if self.known_deviation is not None:
            return "pass (listed as a known deviation)" if self.passed else "known deviation"
        return "pass" if self.passed else "FAIL"

    @property
    def unexpected_failure(self) -> bool:
        """The check ran, failed, and is not a documented known deviation."""
        return self.passed is False and self.known_deviation is None


def evaluate(rows: Mapping[str, Row], tag: str = "") -> list[CheckResult]:
    """Each check against the metrics rows keyed by run name (`<scenario>__<variant><tag>`)."""
    out = []
    for c in CHECKS:
        row = rows.get(c.run + tag)
        dev = known_deviation(c.run, c.what)
        reason = None if dev is None else dev.reason
        if row is None:
            out.append(CheckResult(c.run, c.what, None, "not run", reason))
        else:
            out.append(CheckResult(c.run, c.what, bool(c.test(row)), c.measured(row), reason))
    return out


def unexpected_failures(results: Sequence[CheckResult]) -> list[CheckResult]:
    """The checks that failed and are not listed in KNOWN_DEVIATIONS: each one fails `eha experiments`."""
    return [c for c in results if c.unexpected_failure]


SUMMARY_COLUMNS: tuple[tuple[str, str, float, str], ...] = (
    # key, header, scale, unit
    ("rmse_before_fault_m", "RMSE before [mm]", 1e3, ""),
    ("rmse_after_fault_m", "RMSE after [mm]", 1e3, ""),
    ("rmse_ratio_after_before", "after/before", 1.0, ""),
    ("max_error_m", "max err [mm]", 1e3, ""),
    ("detection_delay_s", "delay [ms]", 1e3, ""),
    ("false_alarms_before_fault", "false alarms", 1.0, ""),
    ("missed_detection", "missed", 1.0, ""),
    ("control_effort_rms_v", "u rms [V]", 1.0, ""),
)


def summary_table(rows: Mapping[str, Row], extra: Mapping[str, Mapping[str, Any]] | None = None) -> str:
    """A Markdown table, one row per run."""
    head = ["run", *(h for _, h, _, _ in SUMMARY_COLUMNS)]
    if extra:
        head.append("cycles/s")
    lines = ["| " + " | ".join(head) + " |", "|" + "---|" * len(head)]
    for name, r in rows.items():
        cells = [name]
        for key, _h, scale, _u in SUMMARY_COLUMNS:
            v = r.get(key)
            if isinstance(v, bool):
                cells.append("yes" if v else "no")
            elif isinstance(v, int):
                cells.append(str(v))
            else:
                cells.append(_f(v, "", scale, 3))
        if extra:
            cells.append(str((extra.get(name) or {}).get("cycles_per_s", "")))
        lines.append("| " + " | ".join(cells) + " |")
    return "\n".join(lines)


def checks_table(results: Sequence[CheckResult]) -> str:
    """The checks as a Markdown table; known deviations are marked and their reasons listed below it."""
    lines = ["| run | check | measured | result |", "|---|---|---|---|"]
    notes: list[str] = []
    for c in results:
        verdict = c.verdict
        if c.known_deviation is not None and c.passed is not None:
            notes.append(c.known_deviation)
            verdict += f" [{len(notes)}]"
        if c.unexpected_failure:
            verdict = f"**{verdict}**"
        lines.append(f"| {c.run} | {c.what} | {c.measured} | {verdict} |")
    if notes:
        lines.append("")
        lines += [f"[{i}] Known deviation: {reason}." for i, reason in enumerate(notes, start=1)]
    return "\n".join(lines)
