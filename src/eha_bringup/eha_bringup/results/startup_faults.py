"""Position-sensor faults during the observer's start-up: the figures of docs/observer.md "Start-up".

In-process closed loop (`additive_sine`, FTC on, the scenario's seed) with one position-sensor fault from
`onset` to the end: additive +0.1 m (`step`), gain 0 (`gain`) or `stuck`, and a fault-free run to compare:

    flagged_s        first flag at or after the onset (s), NaN if never
    due_s            latest acceptable flag: onset + 20 ms; for `stuck`, whose error grows with the motion from 0,
                     20 ms after its error (10-sample mean of reading - truth) first reaches 2 kappa (inf if never)
    estimate_error_m max |x^ - x| from the onset on
    rmse_m / rmse_free_m   tracking RMSE of the true position from the onset on, faulty / fault-free run
    flags_before     flagged samples before the onset

`python -m eha_bringup.results.startup_faults [--duration 30]` prints the table (Markdown).
"""

from __future__ import annotations

import argparse
import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

KINDS: dict[str, dict[str, float]] = {"step": {"value": 0.1}, "gain": {"value": 0.0}, "stuck": {}}
ONSETS: tuple[float, ...] = (0.0, 0.5, 1.5)
KAPPA = 0.03  # m, config/observer.yaml detector.kappa


@dataclass(frozen=True)
class StartupFault:
    kind: str
    onset_s: float
    flagged_s: float
    due_s: float
    estimate_error_m: float
    rmse_m: float
    rmse_free_m: float
    flags_before: int

    @property
    def in_time(self) -> bool:
        return self.flagged_s <= self.due_s


def run_loop(duration: float, fault: dict[str, object] | None):  # type: ignore[no-untyped-def]
    """The in-process loop of `additive_sine` FTC on with `fault` (faults.f.* keys) or none (LoopLog)."""
    from eha_bringup.scenario.closed_loop import ClosedLoop
    from eha_bringup.scenario.definition import graph_params, load_scenario

    params = graph_params(load_scenario("additive_sine"), "ftc_on", "lockstep", duration, None)
    plant = params["plant_sim"]
    for key in [k for k in plant if k.startswith("faults.")]:
        del plant[key]
    plant["faults.names"] = [] if fault is None else ["f"]
    for key, value in (fault or {}).items():
        plant[f"faults.f.{key}"] = value
    return ClosedLoop(params).run(duration)


def evaluate(kind: str, onset: float, log, free) -> StartupFault:  # type: ignore[no-untyped-def]
    """Figures of one faulty run `log` against the fault-free run `free` (module docstring)."""
    t = log.t
    after = t >= onset
    hits = np.flatnonzero(log.flag & after)
    flagged = float(t[hits[0]]) if hits.size else math.nan
    if kind == "stuck":
        err = np.convolve(log.measured[:, 0] - log.truth[:, 1], np.ones(10) / 10, mode="full")[: t.size]
        big = np.flatnonzero((np.abs(err) >= 2 * KAPPA) & (t >= onset + 0.009))
        due = float(t[big[0]]) + 0.020 if big.size else math.inf
    else:
        due = onset + 0.020
    return StartupFault(
        kind=kind,
        onset_s=onset,
        flagged_s=flagged,
        due_s=due,
        estimate_error_m=float(np.max(np.abs(log.estimate[after, 1] - log.truth[after, 1]))),
        rmse_m=float(np.sqrt(np.mean((log.reference - log.truth[:, 1])[after] ** 2))),
        rmse_free_m=float(np.sqrt(np.mean((free.reference - free.truth[:, 1])[after] ** 2))),
        flags_before=int(np.count_nonzero(log.flag[~after])),
    )


def table(rows: Sequence[StartupFault]) -> str:
    lines = [
        "| fault | onset [s] | flagged [s] | due [s] | estimate error max [mm] | RMSE / fault-free |",
        "|---|---|---|---|---|---|",
    ]
    for r in rows:
        lines.append(
            f"| {r.kind} | {r.onset_s:g} | {r.flagged_s:.3f} | {r.due_s:.3f} | {r.estimate_error_m * 1e3:.2f} | "
            f"{r.rmse_m / r.rmse_free_m:.2f} |"
        )
    return "\n".join(lines)


def main(argv: Sequence[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--duration", type=float, default=30.0, help="run length (s), default 30")
    args = parser.parse_args(argv)
    free = run_loop(args.duration, None)
    print(
        f"fault-free: {int(free.flag.sum())} flagged samples, max |d^s| "
        f"{np.nanmax(np.abs(free.estimate[:, 5])) * 1e3:.1f} mm, max estimate error "
        f"{np.nanmax(np.abs(free.estimate[:, 1] - free.truth[:, 1])) * 1e3:.2f} mm"
    )
    rows = []
    for kind, extra in KINDS.items():
        for onset in ONSETS:
            fault = {"kind": kind, "sensor": "position", "start": onset, "end": math.inf, **extra}
            rows.append(evaluate(kind, onset, run_loop(args.duration, fault), free))
    print(table(rows))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
