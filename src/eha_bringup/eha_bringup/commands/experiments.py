"""`eha experiments`: the seed's Section 5 experiments through the ROS 2 graph, with metrics, plots, checks.

This is the project's main job (`./scripts/run_experiments.sh`): every variant of (a) additive fault on the
sine, (b) gain 0 on the saw, (c) gain 0.7 on the multi-steps (FTC on / off) and (d) the kappa sweep, each
run through the four nodes in lockstep (composed in one process by default, `--four-process` for separate
processes: the same numbers) and recorded to a bag; then `eha report` on those bags, a summary table and the
acceptance checks.

Exit code: 0 when every run completed and every check that ran passed or is a documented known deviation
(eha_bringup.results.experiments.KNOWN_DEVIATIONS, reported as such); 1 when a run did not complete or a
check failed that is not one of those; 2 on bad arguments.
"""

from __future__ import annotations

import argparse
import json
import sys
import time
from pathlib import Path
from typing import Any

from eha_bringup.commands.run import add_run_arguments, run_variants

DOCS_MARK = ("<!-- experiments-table:begin -->", "<!-- experiments-table:end -->")


def register(sub: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    p = sub.add_parser(
        "experiments",
        help="run the seed's FTC experiments (Section 5) through the graph; metrics, plots, checks",
        description="Run every variant of the seed's experiments through the four-node graph on the simulated "
        "plant, record each to a bag, report metrics and plots, and check the acceptance figures.",
    )
    add_run_arguments(p)
    # Composed by default: the same nodes, bit-identical in lockstep (test_graph_equivalence), ~4x faster than
    # four processes (docs/performance.md); --four-process runs them as separate processes.
    p.set_defaults(bags=None, composed=True)
    p.add_argument("--four-process", dest="composed", action="store_false", help="run the nodes as four processes")
    p.add_argument("--scenarios", nargs="+", default=None, help="subset of the seed scenarios (default: all four)")
    p.add_argument("--write-docs", type=Path, help="write the tables into this Markdown file between markers")
    p.set_defaults(func=main)


def main(args: argparse.Namespace) -> int:
    from eha_bringup.results.experiments import (
        SEED_SCENARIOS,
        checks_table,
        evaluate,
        summary_table,
        unexpected_failures,
    )

    scenarios = args.scenarios or list(SEED_SCENARIOS)
    unknown = [s for s in scenarios if s not in SEED_SCENARIOS]
    if unknown:
        print(f"eha experiments: unknown scenario(s) {unknown}; choose from {list(SEED_SCENARIOS)}", file=sys.stderr)
        return 2
    if args.bags is None:
        args.bags = Path("bags") / time.strftime("experiments-%Y%m%d-%H%M%S")
    started = time.monotonic()
    how = "in-process (no ROS)" if args.no_ros else f"{args.mode}, {'composed' if args.composed else '4 processes'}"
    print(f"eha experiments: {len(scenarios)} scenarios, {how}", file=sys.stderr)
    run_rows: list[dict[str, Any]] = run_variants(args, scenarios)
    if args.no_ros:
        metrics = {r["run"].removesuffix(args.tag) if args.tag else r["run"]: r for r in run_rows}
        figures: dict[str, str] = {}
    else:
        from eha_bringup.results.report import report

        bags = [Path(r["bag"]) for r in run_rows if r.get("bag") and (Path(r["bag"]) / "metadata.yaml").is_file()]
        summary = report(bags, args.bags / "report")
        metrics = {name.removesuffix(args.tag) if args.tag else name: m for name, m in summary["runs"].items()}
        figures = summary["figures"]
    graph = {r["run"].removesuffix(args.tag) if args.tag else r["run"]: r for r in run_rows}
    results = evaluate(metrics)
    table = summary_table(metrics, None if args.no_ros else graph)
    checks = checks_table(results)
    print("\n" + table + "\n\n" + checks + "\n")
    failed_runs = [r["run"] for r in run_rows if not r.get("ok", True)]
    n_pass = sum(1 for c in results if c.passed)
    n_run = sum(1 for c in results if c.passed is not None)
    failed = unexpected_failures(results)
    n_known = sum(1 for c in results if c.passed is False and c.known_deviation is not None)
    print(
        f"checks: {n_pass} of {n_run} passed, {n_known} known deviation(s), {len(failed)} failed "
        f"({len(results) - n_run} not run)"
    )
    if not args.no_ros:
        print(f"bags:    {args.bags}/")
        print(f"report:  {args.bags / 'report'}/ (metrics JSON per run, summary.json)")
        for fig in figures.values():
            print(f"figure:  {fig}")
    print(f"wall time: {time.monotonic() - started:.0f} s")
    (args.bags if not args.no_ros else Path(".")).mkdir(parents=True, exist_ok=True)
    if not args.no_ros:
        (args.bags / "experiments.json").write_text(
            json.dumps({"runs": run_rows, "metrics": metrics, "checks": [c.__dict__ for c in results]}, indent=2)
        )
    if args.write_docs:
        _write_docs(args.write_docs, table, checks, how, args)
    if failed_runs:
        print(f"eha experiments: runs that did not complete: {failed_runs}", file=sys.stderr)
    for c in failed:
        print(f"eha experiments: FAIL {c.run}: {c.what} ({c.measured})", file=sys.stderr)
    return 1 if failed_runs or failed else 0


def _write_docs(path: Path, table: str, checks: str, how: str, args: argparse.Namespace) -> None:
    begin, end = DOCS_MARK
    text = path.read_text() if path.is_file() else f"# Experiments\n\n{begin}\n{end}\n"
    if begin not in text or end not in text:
        text += f"\n{begin}\n{end}\n"
    dur = f"{args.duration:g} s" if args.duration else "the scenarios' 30 s"
    block = (
        f"{begin}\n_Written by `eha experiments --write-docs {path}` ({how}, {dur}, "
        f"{time.strftime('%Y-%m-%d')})._\n\n{table}\n\n{checks}\n{end}"
    )
    head, _, rest = text.partition(begin)
    _, _, tail = rest.partition(end)
    path.write_text(head + block + tail)
