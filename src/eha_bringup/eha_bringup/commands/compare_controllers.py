"""`eha compare-controllers`: BELBIC vs the PID baseline on the three reference trajectories.

Runs the in-process closed loop (eha_belbic.closed_loop: controller core + simulated plant with seeded
sensor noise, no fault) for each controller and trajectory, prints a Markdown table (RMSE, max error,
control effort; step-response figures for the multi-step) and writes it to a results directory (-o,
default results/compare-controllers-<date>-<time>/: table.md, rows.json). Only with --write-docs [PATH]
it refreshes the table in docs/controller.md (or PATH) between `<!-- <marker>:begin -->` and
`<!-- <marker>:end -->`. Nothing outside the markers is touched; the file is replaced atomically.
"""

from __future__ import annotations

import argparse
import json
import math
import shlex
import sys
from pathlib import Path
from typing import Any

from eha_bringup.commands.doc_table import (
    add_write_docs_arguments,
    docs_target,
    replace_between_markers,
    results_dir,
    write_atomic,
)
from eha_bringup.errors import CommandError

TRAJECTORIES = ("sine", "saw", "multistep")
VARIANTS: dict[str, tuple[str, dict[str, Any]]] = {
    "belbic": ("BELBIC", {"controller_type": "belbic"}),
    "pid": ("PID", {"controller_type": "pid"}),
    "belbic_eq43_printed": (
        "BELBIC, eq 43 as printed",
        {"controller_type": "belbic", "belbic.ofc_sees_thalamus": False},
    ),
    "belbic_unbounded": (
        "BELBIC, no weight bounds",
        {"controller_type": "belbic", "belbic.amygdala_weight_max": 1e6, "belbic.orbitofrontal_weight_limit": 1e6},
    ),
}
DEFAULT_MARKER = "compare-controllers"
DOC_NAME = "controller.md"


def register(subparsers: Any) -> None:
    p = subparsers.add_parser(
        "compare-controllers",
        help="BELBIC vs PID on the sine, saw and multi-step references (table for docs/controller.md)",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("--duration", type=float, default=30.0, help="seconds of sim time per run (default 30)")
    p.add_argument("--seed", type=int, default=1, help="plant noise seed (default 1)")
    p.add_argument(
        "--position-std",
        type=float,
        default=None,
        help="position sensor noise std in m (default: config/plant_sim.yaml, the seed's 0.015 m)",
    )
    p.add_argument(
        "--controllers",
        nargs="+",
        default=["belbic", "pid"],
        choices=sorted(VARIANTS),
        help="controllers / variants to compare (default: belbic pid)",
    )
    p.add_argument("--trajectories", nargs="+", default=list(TRAJECTORIES), choices=TRAJECTORIES)
    p.add_argument(
        "-o",
        "--output",
        type=Path,
        metavar="DIR",
        help="results directory (default results/compare-controllers-<date>-<time>)",
    )
    add_write_docs_arguments(p, DOC_NAME, "refresh the table in")
    p.add_argument("--marker", default=DEFAULT_MARKER, help=f"marker name in the doc (default {DEFAULT_MARKER})")
    p.add_argument("--json", type=Path, default=None, help="also write the figures as JSON to this file")
    p.set_defaults(func=run)


def _command_line(args: argparse.Namespace) -> str:
    parts = ["eha", "compare-controllers", "--duration", f"{args.duration:g}", "--seed", str(args.seed)]
    if args.position_std is not None:
        parts += ["--position-std", f"{args.position_std:g}"]
    if args.controllers != ["belbic", "pid"]:
        parts += ["--controllers", *args.controllers]
    if list(args.trajectories) != list(TRAJECTORIES):
        parts += ["--trajectories", *args.trajectories]
    if args.marker != DEFAULT_MARKER:
        parts += ["--marker", args.marker]
    return shlex.join(parts)


def evaluate(
    controllers: list[str], trajectories: list[str], duration: float, seed: int, position_std: float | None
) -> list[dict[str, Any]]:
    """Figures of every (trajectory, controller) run, in that order."""
    from eha_belbic import config
    from eha_belbic.closed_loop import plant_config, simulate
    from eha_belbic.controller import PositionController
    from eha_belbic.metrics import step_metrics, tracking_metrics
    from eha_belbic.references import MultiStepReference, reference_from_params

    rows: list[dict[str, Any]] = []
    for trajectory in trajectories:
        for name in controllers:
            label, overrides = VARIANTS[name]
            values = config.load({**overrides, "reference.type": trajectory})
            ref = reference_from_params(values)
            ctrl = PositionController.from_params(values)
            plant = plant_config(initial_position=ref.value(0.0), position_std=position_std, seed=seed)
            run = simulate(ctrl, ref, duration, plant)
            m = tracking_metrics(run.t, run.reference, run.position, run.command)
            row: dict[str, Any] = {"trajectory": trajectory, "controller": name, "label": label, **m.as_dict()}
            row["position_std"] = plant.noise.position_std
            row["held_samples"] = run.held
            if isinstance(ref, MultiStepReference):
                steps = step_metrics(run.t, run.position, ref.step_times(duration))
                row["steps"] = len(steps)
                row["worst_entry_time"] = max((s.entry_time for s in steps), default=math.nan)
                row["worst_settling_time"] = max((s.settling_time for s in steps), default=math.nan)
                row["settled_within_1s"] = sum(s.settling_time <= 1.0 for s in steps)
                row["max_overshoot"] = max((s.overshoot for s in steps), default=math.nan)
                row["mean_jitter"] = sum(s.jitter for s in steps) / len(steps) if steps else math.nan
                row["max_abs_offset"] = max((abs(s.offset) for s in steps), default=math.nan)
            rows.append(row)
    return rows


def _fmt(x: float, scale: float = 1.0, digits: int = 2) -> str:
    if isinstance(x, float) and math.isinf(x):
        return "> hold"
    if isinstance(x, float) and math.isnan(x):
        return "-"
    return f"{x * scale:.{digits}f}"


def render(rows: list[dict[str, Any]], command: str) -> str:
    """Markdown tables (tracking, then step response) with the command that produced them."""
    std = rows[0]["position_std"] if rows else math.nan
    lines = [
        f"Produced by `{command}` (position noise std {std * 1e3:g} mm, errors against the true position).",
        "",
        "| trajectory | controller | RMSE [mm] | RMSE / p-p [%] | max error [mm] | RMSE first / last third [mm]"
        " | effort rms [V] | mean abs u [V] | du/dt rms [V/s] |",
        "|---|---|---:|---:|---:|---:|---:|---:|---:|",
    ]
    for r in rows:
        lines.append(
            f"| {r['trajectory']} | {r['label']} | {_fmt(r['rmse'], 1e3)} | {_fmt(r['rmse_fraction'], 100, 1)} | "
            f"{_fmt(r['max_error'], 1e3, 1)} | "
            f"{_fmt(r['rmse_first_third'], 1e3)} / {_fmt(r['rmse_last_third'], 1e3)} | "
            f"{_fmt(r['effort_rms'], 1.0, 3)} | {_fmt(r['effort_mean_abs'], 1.0, 3)} | "
            f"{_fmt(r['command_rate_rms'], 1.0, 0)} |"
        )
    steps = [r for r in rows if "steps" in r]
    if steps:
        lines += [
            "",
            "| multi-step | controller | steps | settled to 2 % within 1 s | worst entry into 2 % [s]"
            " | worst settling [s] | max overshoot [%] | hold jitter std [mm] | max hold offset [mm] |",
            "|---|---|---:|---:|---:|---:|---:|---:|---:|",
        ]
        for r in steps:
            lines.append(
                f"| {r['trajectory']} | {r['label']} | {r['steps']} | {r['settled_within_1s']} | "
                f"{_fmt(r['worst_entry_time'], 1.0, 3)} | {_fmt(r['worst_settling_time'], 1.0, 2)} | "
                f"{_fmt(r['max_overshoot'], 100, 1)} | {_fmt(r['mean_jitter'], 1e3)} | "
                f"{_fmt(r['max_abs_offset'], 1e3)} |"
            )
    return "\n".join(lines) + "\n"


def _json_safe(row: dict[str, Any]) -> dict[str, Any]:
    # JSON has no inf / NaN: not settled -> "inf", not applicable -> null.
    out: dict[str, Any] = {}
    for k, v in row.items():
        if isinstance(v, float) and math.isnan(v):
            out[k] = None
        elif isinstance(v, float) and math.isinf(v):
            out[k] = "inf" if v > 0 else "-inf"
        else:
            out[k] = v
    return out


def run(args: argparse.Namespace) -> int:
    if not 0.0 < args.duration <= 3600.0:
        raise CommandError(f"--duration {args.duration!r} must be in (0, 3600] s")
    if args.position_std is not None and not (args.position_std >= 0.0 and math.isfinite(args.position_std)):
        raise CommandError(f"--position-std {args.position_std!r} must be a finite value >= 0 m")
    doc = docs_target(args, DOC_NAME, args.marker)  # checked before minutes of runs
    rows = evaluate(list(args.controllers), list(args.trajectories), args.duration, args.seed, args.position_std)
    table = render(rows, _command_line(args))
    print(table, end="")
    out = results_dir(args.output, "compare-controllers")
    out.mkdir(parents=True, exist_ok=True)
    (out / "table.md").write_text(table)
    (out / "rows.json").write_text(json.dumps([_json_safe(r) for r in rows], indent=2))
    print(f"[eha compare-controllers] table and rows in {out}/ (table.md, rows.json)", file=sys.stderr)
    if args.json is not None:
        args.json.write_text(json.dumps([_json_safe(r) for r in rows], indent=2))
    if doc is not None:
        text = doc.read_text()
        write_atomic(doc, replace_between_markers(text, args.marker, table, doc))
        print(f"[eha compare-controllers] table refreshed in {doc} ({args.marker})")
    return 0
