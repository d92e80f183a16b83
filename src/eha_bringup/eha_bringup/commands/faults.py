"""`eha faults`: run the fault catalogue (every fault kind of the injector, FTC on) and write its table.

In-process by default (the cores the nodes call, same numbers, ~3 s per 20 s variant); `--graph` runs
each variant through the four-node ROS graph (lockstep) and reads the figures back from its bag. The table
is printed and written to a results directory (`-o`, default `results/faults-<date>-<time>/`: `table.md`,
`rows.json`); only `--write-docs [PATH]` writes it into docs/faults.md (or PATH) between
`<!-- fault-catalogue:begin -->` and `<!-- fault-catalogue:end -->` (nothing outside the markers changes).
Exit code 1 when a bound is not met.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path
from typing import Any

from eha_bringup.commands import doc_table
from eha_bringup.commands.doc_table import (
    add_write_docs_arguments,
    docs_target,
    replace_between_markers,
    results_dir,
    write_atomic,
)
from eha_bringup.errors import CommandError

MARKER = "fault-catalogue"
DOC_NAME = "faults.md"


def register(sub: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    p = sub.add_parser(
        "faults",
        help="run the fault catalogue (every sensor-fault kind, FTC on); table to results/ (--write-docs: docs)",
        description="Run config/scenarios/catalogue/sensor_faults.yaml: one run per fault kind of the injector "
        "(step, drift, sinusoid, gain 0, gain 0.7, stuck-at, dropout, noise burst, non-finite burst) and a "
        "fault-free reference, FTC on; report detection delay, false alarms and tracking against the "
        "documented bounds, and write the table to a results directory (-o); --write-docs also writes it into "
        "docs/faults.md between its marker comments.",
    )
    p.add_argument("--variant", action="append", help="catalogue variant(s) to run (default: all)")
    p.add_argument("--graph", action="store_true", help="run through the ROS graph (4 processes, lockstep)")
    p.add_argument("--duration", type=float, help="override the catalogue's duration (s of sim time)")
    p.add_argument("--onset", type=float, help="move every fault window to start at this time (s)")
    p.add_argument("--bags", type=Path, help="--graph: keep the run bags here (default: a temporary directory)")
    p.add_argument(
        "-o", "--output", type=Path, metavar="DIR", help="results directory (default results/faults-<date>-<time>)"
    )
    add_write_docs_arguments(p, DOC_NAME, "write the table into")
    p.add_argument("--json", type=Path, help="also write the rows as JSON to this file")
    p.add_argument("--jobs", type=int, default=1, help="in-process: run this many variants at once (default 1)")
    p.set_defaults(func=main)


def _command_line(args: argparse.Namespace) -> str:
    parts = ["eha faults"]
    for v in args.variant or []:
        parts += ["--variant", v]
    if args.graph:
        parts.append("--graph")
    if args.duration is not None:
        parts += ["--duration", f"{args.duration:g}"]
    if args.onset is not None:
        parts += ["--onset", f"{args.onset:g}"]
    if args.jobs > 1:
        parts += ["--jobs", str(args.jobs)]
    return " ".join(parts)


def default_doc() -> Path:
    return doc_table.default_doc(DOC_NAME)


def main(args: argparse.Namespace) -> int:
    from eha_bringup.results.fault_catalogue import load_catalogue, render, run_catalogue

    if args.duration is not None and not 0.0 < args.duration <= 3600.0:
        raise CommandError(f"--duration {args.duration!r} must be in (0, 3600] s")
    scenario = load_catalogue()
    duration = args.duration if args.duration is not None else scenario.duration
    if args.onset is not None and not 0.0 <= args.onset < duration:
        raise CommandError(f"--onset {args.onset!r} must lie in [0, duration = {duration:g}) s")
    if args.jobs < 1 or (args.jobs > 1 and args.graph):
        raise CommandError(f"--jobs {args.jobs!r} must be >= 1, and 1 with --graph (one graph at a time)")
    if args.bags is not None and not args.graph:
        raise CommandError("--bags needs --graph (in-process runs record no bag)")
    doc = docs_target(args, DOC_NAME, MARKER)

    def progress(v: str) -> None:
        print(f"  {v} ({'graph' if args.graph else 'in-process'})", file=sys.stderr, flush=True)

    rows = run_catalogue(
        args.variant,
        duration=args.duration,
        onset=args.onset,
        graph=args.graph,
        bags=args.bags,
        scenario=scenario,
        progress=progress,
        jobs=args.jobs,
    )
    table = render(rows, _command_line(args))
    print(table, end="")
    data: list[dict[str, Any]] = [r.as_dict() for r in rows]
    out = results_dir(args.output, "faults")
    out.mkdir(parents=True, exist_ok=True)
    (out / "table.md").write_text(table)
    (out / "rows.json").write_text(json.dumps(data, indent=2))
    print(f"[eha faults] table and rows in {out}/ (table.md, rows.json)", file=sys.stderr)
    if args.json is not None:
        args.json.write_text(json.dumps(data, indent=2))
    if doc is not None:
        write_atomic(doc, replace_between_markers(doc.read_text(), MARKER, table, doc))
        print(f"[eha faults] table written to {doc} ({MARKER})", file=sys.stderr)
    failed = [r.variant for r in rows if not r.ok]
    if failed:
        print(f"eha faults: bounds not met for {', '.join(failed)}", file=sys.stderr)
        return 1
    return 0
