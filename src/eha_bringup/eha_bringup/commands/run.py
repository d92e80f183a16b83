"""`eha run SCENARIO`: run a scenario's variants through the ROS 2 graph (or in-process with --no-ros)."""

from __future__ import annotations

import argparse
import json
import sys
from collections.abc import Mapping
from pathlib import Path
from typing import Any

import yaml

from eha_bringup.errors import CommandError
from eha_common.schema import _Loader

DEFAULT_BAGS = Path("bags")


def parse_overrides(items: list[str]) -> dict[str, dict[str, Any]]:
    """`-p node.param=value` (value parsed as YAML) -> {node: {param: value}}."""
    out: dict[str, dict[str, Any]] = {}
    for item in items:
        key, sep, raw = item.partition("=")
        node, dot, param = key.partition(".")
        if not sep or not dot or not param:
            raise CommandError(f"override {item!r} must look like NODE.PARAM=VALUE (e.g. observer.detector.kappa=0.05)")
        try:
            value = yaml.load(raw, Loader=_Loader)  # noqa: S506 - _Loader is a SafeLoader
        except yaml.YAMLError as exc:
            raise CommandError(f"override {item!r}: value is not valid YAML: {exc}") from exc
        out.setdefault(node, {})[param] = value
    return out


def parse_kill_at(items: list[str]) -> dict[str, float]:
    """`--kill-at NODE=T` -> {node: T s}; CommandError naming a bad item."""
    from eha_bringup.graph.launcher import EXECUTABLES

    out: dict[str, float] = {}
    for item in items:
        node, sep, raw = item.partition("=")
        if not sep or node not in EXECUTABLES:
            raise CommandError(f"--kill-at {item!r} must look like NODE=T with NODE one of {', '.join(EXECUTABLES)}")
        try:
            t = float(raw)
        except ValueError:
            raise CommandError(f"--kill-at {item!r}: T must be a number of seconds") from None
        if not t >= 0.0:
            raise CommandError(f"--kill-at {item!r}: T must be >= 0 s")
        out[node] = t
    return out


def add_run_arguments(p: argparse.ArgumentParser) -> None:
    p.add_argument("--variant", action="append", help="variant(s) to run (default: all of the scenario's)")
    p.add_argument("--mode", choices=("lockstep", "realtime"), default="lockstep", help="clock mode (default lockstep)")
    p.add_argument("--composed", action="store_true", help="all four nodes in one process on one executor")
    p.add_argument("--no-ros", action="store_true", help="in-process run of the cores (no ROS, no bag)")
    p.add_argument(
        "--fused",
        action="store_true",
        help="with --no-ros: the compiled fused loop (same numbers as the step-by-step runner, ~10-40x faster; "
        "docs/performance.md)",
    )
    p.add_argument("--duration", type=float, help="override the scenario duration (s)")
    p.add_argument("--seed", type=int, help="override the plant noise seed")
    p.add_argument("--bags", type=Path, default=DEFAULT_BAGS, help="directory for the run bags (default bags/)")
    p.add_argument("--tag", default="", help="suffix for the run names (bags/<scenario>__<variant><tag>)")
    p.add_argument("--no-report", action="store_true", help="skip metrics and plots after the runs")
    p.add_argument(
        "--domain-id",
        type=int,
        metavar="N",
        help="ROS_DOMAIN_ID of the graph (0..232, default: the environment's or 0); discovery stays on localhost "
        "unless ROS_AUTOMATIC_DISCOVERY_RANGE is set (docs/security.md)",
    )
    p.add_argument(
        "--kill-at",
        action="append",
        default=[],
        metavar="NODE=T",
        help="fault injection: SIGKILL node NODE at run time T s (sim time in lockstep); e.g. observer=1.5",
    )
    p.add_argument(
        "--after-death",
        type=float,
        default=2.0,
        metavar="S",
        help="when a node dies, keep the others running (and recording) this many seconds, then stop (default 2)",
    )
    p.add_argument(
        "-p", dest="overrides", action="append", default=[], metavar="NODE.PARAM=VALUE", help="parameter override"
    )


def register(sub: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    p = sub.add_parser(
        "run",
        help="run a scenario through the four-node graph and record it",
        description="Run a scenario (config/scenarios/NAME.yaml or a path) through the ROS 2 graph, "
        "record each variant to bags/<scenario>__<variant>/, then write metrics and plots.",
    )
    p.add_argument("scenario", help="scenario name or file")
    add_run_arguments(p)
    p.set_defaults(func=main)


def run_variants(args: argparse.Namespace, scenario_name: str) -> list[dict[str, Any]]:
    """Run the selected variants of one scenario; returns one summary row per run."""
    from eha_bringup.scenario.definition import load_scenario

    scenario = load_scenario(scenario_name)
    variants = args.variant or scenario.variant_names()
    overrides = parse_overrides(args.overrides)
    if args.seed is not None:
        overrides.setdefault("plant_sim", {})["seed"] = args.seed
    if getattr(args, "fused", False) and not args.no_ros:
        raise CommandError("--fused is the compiled in-process loop: use it with --no-ros")
    rows = []
    for variant in variants:
        name = scenario.run_name(variant) + args.tag
        if args.no_ros:
            rows.append(_run_inprocess(scenario, variant, name, args, overrides))
        else:
            rows.append(_run_graph(scenario, variant, name, args, overrides))
    return rows


def _run_inprocess(scenario: Any, variant: str, name: str, args: argparse.Namespace, overrides: Mapping) -> dict:
    from eha_bringup.scenario.closed_loop import run_inprocess
    from eha_bringup.scenario.fused import run_fused
    from eha_bringup.scenario.metrics import compute_metrics

    if getattr(args, "kill_at", None):
        raise CommandError("--kill-at needs the ROS graph (not --no-ros): it kills a node process")
    fused = bool(getattr(args, "fused", False))
    runner = run_fused if fused else run_inprocess
    log = runner(scenario, variant, duration=args.duration, overrides=overrides)
    m = compute_metrics(log.series())
    mode = "in-process fused" if fused else "in-process"
    row = {"run": name, "mode": mode, "ok": True, **m.as_dict()}
    print(f"  {name}: {mode}, {log.t.size} samples, wall {log.wall_time_s:.1f} s", file=sys.stderr)
    return row


def _run_graph(scenario: Any, variant: str, name: str, args: argparse.Namespace, overrides: Mapping) -> dict:
    from eha_bringup.graph.run import run_graph

    bag = args.bags / name
    if bag.exists():
        raise CommandError(f"bag {bag} exists already (recorded runs are never overwritten); use --tag or --bags")
    args.bags.mkdir(parents=True, exist_ok=True)
    label = "composed" if args.composed else "4 processes"
    print(f"  {name}: {args.mode}, {label} -> {bag}", file=sys.stderr)

    def progress(t: float) -> None:
        print(f"\r    t = {t:6.2f} s", end="", file=sys.stderr, flush=True)

    extra: dict[str, Any] = {}
    kills = parse_kill_at(getattr(args, "kill_at", None) or [])
    if kills:
        extra["kill_at"] = kills
    if getattr(args, "domain_id", None) is not None:
        extra["domain_id"] = args.domain_id
    if getattr(args, "after_death", None) is not None:
        if not args.after_death >= 0:
            raise CommandError(f"--after-death must be >= 0 s, got {args.after_death}")
        extra["after_death"] = args.after_death
    res = run_graph(
        scenario,
        variant,
        bag,
        mode=args.mode,
        composed=args.composed,
        duration=args.duration,
        overrides=overrides,
        progress=progress if sys.stderr.isatty() else None,
        **extra,
    )
    if sys.stderr.isatty():
        print("", file=sys.stderr)
    row: dict[str, Any] = {
        "run": name,
        "bag": str(bag),
        "mode": args.mode,
        "composed": args.composed,
        "ok": res.ok,
        "sim_time_s": round(res.sim_time_s, 6),
        "wall_time_s": round(res.wall_time_s, 3),
        "cycles_per_s": round(res.cycles_per_s, 1),
        "messages": res.messages,
        "dead_node": res.dead_node,
        "death_exit_code": res.death_exit_code,
        "death_time_s": res.death_sim_time_s,
        "interrupted": res.interrupted,
        "stalled": res.stalled,
    }
    if res.interrupted:
        print(f"    interrupted; bag {bag} holds everything received ({res.messages} messages)", file=sys.stderr)
    elif res.stalled:
        logs = bag.parent / f".{name}.logs"
        print(f"    the graph stalled (no progress); see the logs in {logs}", file=sys.stderr)
    return row


def main(args: argparse.Namespace) -> int:
    rows = run_variants(args, args.scenario)
    if not args.no_report and not args.no_ros:
        from eha_bringup.results.report import report_runs

        report_runs([Path(r["bag"]) for r in rows if r.get("bag")], rows)
    print(json.dumps(rows, indent=None))
    failed = [r for r in rows if not r["ok"]]
    for r in failed:
        if r.get("dead_node"):
            print(
                f"eha run: {r['run']}: node '{r['dead_node']}' died (exit code {r.get('death_exit_code')}) at "
                f"t = {r.get('death_time_s')} s",
                file=sys.stderr,
            )
    if any(r.get("interrupted") for r in rows):
        return 130
    return 1 if failed else 0
