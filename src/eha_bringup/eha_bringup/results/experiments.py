"""The seed's Section 5 experiments as a list of runs, and the checks their results must pass.

Runs (config/scenarios): (a) additive fault on the sine, (b) gain 0 on the saw, (c) gain 0.7 on the
multi-steps, each with FTC on and off, and (d) the kappa sweep on (a). The checks are the project's
acceptance figures (issue "Fault-tolerant loop end to end", section 4), evaluated on the metrics that
`eha report` computes from the bags.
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
class CheckResult:
    run: str
    what: str
    passed: bool | None  # None: the run is missing
    measured: str


def evaluate(rows: Mapping[str, Row], tag: str = "") -> list[CheckResult]:
    """Each check against the metrics rows keyed by run name (`<scenario>__<variant><tag>`)."""
    out = []
    for c in CHECKS:
        row = rows.get(c.run + tag)
        if row is None:
            out.append(CheckResult(c.run, c.what, None, "not run"))
        else:
            out.append(CheckResult(c.run, c.what, bool(c.test(row)), c.measured(row)))
    return out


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
    lines = ["| run | check | measured | result |", "|---|---|---|---|"]
    for c in results:
        verdict = "not run" if c.passed is None else ("pass" if c.passed else "**FAIL**")
        lines.append(f"| {c.run} | {c.what} | {c.measured} | {verdict} |")
    return "\n".join(lines)
