"""`eha run SCENARIO`: run a scenario's variants through the ROS 2 graph (or in-process with --no-ros)."""

from __future__ import annotations

import argparse
import contextlib
import json
import sys
import time
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

from eha_bringup.errors import CommandError
from eha_common.param_names import Overrides

DEFAULT_BAGS = Path("bags")


def parse_overrides(items: list[str], params_files: Sequence[str | Path] = ()) -> Overrides:
    """Node-keyed overrides: each params file (every section a node or an rcl wildcard), then each `-p` item.

    `-p NODE.PARAM=VALUE` or `-p NODE.PARAM:=VALUE` (the ROS spelling), the value parsed as YAML -> {node:
    {param: value}}, remembering where each value came from. An unknown node (`obsrver.detector.kappa=...`,
    `detector.kappa=...`) or file section (`obsrver:`) is a ParameterError with a did-you-mean (exit 2); an
    unknown parameter of a known node is refused when the run's parameters are put together
    (Scenario.node_params), naming the item.
    """
    from eha_bringup.scenario.param_check import param_names
    from eha_common.param_names import params_file_overrides, parse_node_overrides

    out = Overrides()
    for path in params_files:
        params_file_overrides(path, into=out)
    return parse_node_overrides(items, param_names(), into=out)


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
    p.add_argument(
        "--composed", action="store_true", help="all four nodes in one process (in-process bus, docs/performance.md)"
    )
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
        "--jobs",
        type=int,
        metavar="N",
        help="graph runs at once, each on its own ROS domain (the domain id, +1, ...: docs/performance.md); "
        "default: lockstep as many as the CPUs this process may use (a lockstep run's numbers do not depend on "
        "timing), realtime 1 (parallel runs would take each other's CPU)",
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
        "-p",
        dest="overrides",
        action="append",
        default=[],
        metavar="NODE.PARAM=VALUE",
        help="parameter override, e.g. observer.detector.kappa=0.02 (or the ROS spelling NODE.PARAM:=VALUE); "
        "an unknown node or parameter is an error (exit 2)",
    )
    p.add_argument(
        "--params-file",
        dest="params_files",
        action="append",
        default=[],
        metavar="FILE",
        help="ROS 2 params file with node sections (observer:, /**, ...), applied before -p; a section naming "
        "no node is an error",
    )
    p.add_argument(
        "--json",
        action="store_true",
        help="print the runs as one JSON line (a list of rows) on stdout instead of the summary table",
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


def run_variants(args: argparse.Namespace, scenario_names: Sequence[str]) -> list[dict[str, Any]]:
    """Run the selected variants of each scenario; returns one summary row per run, in the scenarios' order.

    Graph runs go `--jobs` at a time (`graph_jobs`), each in its own worker process on its own ROS domain; every
    bag name is checked before the first run starts, so a clash ends the command before anything is recorded.
    """
    from eha_bringup.scenario.definition import load_scenario

    overrides = parse_overrides(args.overrides, getattr(args, "params_files", None) or [])
    if args.seed is not None:
        overrides.setdefault("plant_sim", {})["seed"] = args.seed
    if getattr(args, "fused", False) and not args.no_ros:
        raise CommandError("--fused is the compiled in-process loop: use it with --no-ros")
    runs = []
    for scenario_name in scenario_names:
        scenario = load_scenario(scenario_name)
        for variant in args.variant or scenario.variant_names():
            runs.append((scenario, variant, scenario.run_name(variant) + args.tag))
    if args.no_ros:
        return [_run_inprocess(scenario, variant, name, args, overrides) for scenario, variant, name in runs]
    for _scenario, _variant, name in runs:
        if (args.bags / name).exists():
            raise CommandError(
                f"bag {args.bags / name} exists already (recorded runs are never overwritten); use --tag or --bags"
            )
    jobs = graph_jobs(args, len(runs))
    refuse_live_graphs(args, jobs)
    if jobs == 1:
        return [_run_graph(scenario, variant, name, args, overrides) for scenario, variant, name in runs]
    return _run_graph_parallel(runs, args, overrides, jobs)


def graph_jobs(args: argparse.Namespace, runs: int) -> int:
    """How many graph runs go at once: `--jobs`, else the usable CPUs in lockstep and 1 in realtime; at most
    `runs`. CommandError when the domains base .. base + jobs - 1 leave the ROS range (0..232)."""
    jobs = getattr(args, "jobs", None)
    if jobs is not None and jobs < 1:
        raise CommandError(f"--jobs must be >= 1, got {jobs}")
    if jobs is None:
        from eha_bringup.campaign.execute import default_workers

        jobs = default_workers() if args.mode == "lockstep" else 1
    jobs = max(1, min(jobs, runs))
    from eha_bringup.graph.run import MAX_DOMAIN_ID

    base = _base_domain(args)
    if jobs > 1 and base + jobs - 1 > MAX_DOMAIN_ID:
        raise CommandError(
            f"--jobs {jobs} runs on ROS domains {base}..{base + jobs - 1}, past {MAX_DOMAIN_ID}: "
            "choose a smaller --domain-id or fewer --jobs"
        )
    return jobs


def refuse_live_graphs(args: argparse.Namespace, jobs: int) -> None:
    """CommandError (exit 2) naming every eha graph live on the domains the runs will use (base .. base + jobs - 1):
    two graphs on one domain would take each other's samples (docs/recording.md "One run per domain")."""
    import os

    from eha_bringup.graph.identity import live_graphs
    from eha_bringup.graph.run import graph_env

    base = _base_domain(args)
    os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = graph_env(base)["ROS_AUTOMATIC_DISCOVERY_RANGE"]
    domains = list(range(base, base + jobs))
    live = live_graphs(domains)
    if not live:
        return
    where = "; ".join(g.describe() for g in live)
    busy = {g.domain for g in live}
    free = next((d for d in range(base + jobs, 102) if d not in busy), None)
    hint = f" (e.g. --domain-id {free})" if free is not None and jobs == 1 else ""
    raise CommandError(
        f"another eha graph is live on the domain this run would use: {where}. Stop it (Ctrl-C in its terminal, "
        f"or SIGINT its processes) or run this one on a free domain with --domain-id N{hint}"
    )


def _base_domain(args: argparse.Namespace) -> int:
    """The graph's domain id: `--domain-id`, else the environment's, else 0 (checked by `graph_env`)."""
    from eha_bringup.graph.run import graph_env

    return int(graph_env(getattr(args, "domain_id", None))["ROS_DOMAIN_ID"])


def _run_graph_parallel(
    runs: list[tuple[Any, str, str]], args: argparse.Namespace, overrides: Mapping, jobs: int
) -> list[dict[str, Any]]:
    """`_run_graph` for each run, `jobs` worker processes at a time, each run on a domain of base .. base + jobs - 1.

    A slot's domain is free again only when its run has ended, so two live graphs never share a domain (they
    would pin each other out as foreign publishers, docs/security.md). Ctrl-C reaches every run (one process
    group): each closes its bag as it would alone; the rows of all runs that ended are returned.
    """
    import multiprocessing
    from concurrent.futures import FIRST_COMPLETED, Future, ProcessPoolExecutor, wait

    base = _base_domain(args)
    free = list(range(base, base + jobs))
    print(f"  {len(runs)} runs, {jobs} at a time on ROS domains {base}..{base + jobs - 1}", file=sys.stderr)
    rows: dict[int, dict[str, Any]] = {}
    pending = list(enumerate(runs))
    running: dict[Future[dict[str, Any]], tuple[int, int]] = {}  # future -> (run index, domain)
    # spawn: a fresh interpreter per worker (no forked rclpy or DDS state of this process).
    with ProcessPoolExecutor(max_workers=jobs, mp_context=multiprocessing.get_context("spawn")) as pool:
        while pending or running:
            while pending and free:
                i, (scenario, variant, name) = pending.pop(0)
                domain = free.pop(0)
                job_args = argparse.Namespace(**{**vars(args), "domain_id": domain, "func": None})
                running[pool.submit(_run_graph, scenario, variant, name, job_args, overrides, True)] = (i, domain)
            try:
                done, _ = wait(running, return_when=FIRST_COMPLETED)
            except KeyboardInterrupt:
                pending.clear()  # every running graph got the same SIGINT: let them close their bags
                continue
            for fut in done:
                i, domain = running.pop(fut)
                free.append(domain)
                rows[i] = fut.result()
    return [rows[i] for i in sorted(rows)]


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


class RunProgress:
    """Per-run progress on stderr: run time, cycles per wall second (since the first report) and ETA.

    On a terminal one line rewritten every second; otherwise (a log, CI) one line every `every_s` wall seconds.
    """

    def __init__(self, total_s: float, tty: bool, every_s: float = 10.0, label: str = "") -> None:
        self.total = total_s
        self.tty = tty
        self.every = every_s
        self.label = f"{label}: " if label else ""
        self._first: tuple[float, float] | None = None
        self._last_line = 0.0
        self._printed = False

    def __call__(self, t: float) -> None:
        now = time.monotonic()
        if self._first is None and t > 0:  # the rate counts from the first progress (start-up excluded)
            self._first = (now, t)
        w0, t0 = self._first or (now, t)
        rate = (t - t0) / (now - w0) if now > w0 else 0.0  # sim (or run) s per wall s
        eta = f"{(self.total - t) / rate:5.0f} s" if rate > 0 else "    ?"
        line = f"    {self.label}t = {t:6.2f} / {self.total:g} s, {rate * 1000:6.0f} cycles/s, ETA {eta}"
        if self.tty:
            print("\r" + line, end="", file=sys.stderr, flush=True)
            self._printed = True
        elif now - self._last_line >= self.every:
            self._last_line = now
            print(line, file=sys.stderr, flush=True)

    def done(self) -> None:
        if self._printed:
            print("", file=sys.stderr)


def _run_graph(
    scenario: Any, variant: str, name: str, args: argparse.Namespace, overrides: Mapping, labelled: bool = False
) -> dict:
    """One graph run (in a worker process of `_run_graph_parallel` too); `labelled`: progress as lines naming the
    run and its domain (runs in parallel share the terminal)."""
    from eha_bringup.graph.identity import new_run_id
    from eha_bringup.graph.run import run_graph

    bag = args.bags / name  # checked free by run_variants before the first run
    args.bags.mkdir(parents=True, exist_ok=True)
    label = "composed" if args.composed else "4 processes"
    domain = f", domain {args.domain_id}" if labelled else ""
    run_id = new_run_id()
    print(f"  {name}: {args.mode}, {label}{domain} -> {bag} (run {run_id})", file=sys.stderr)

    total = float(args.duration if args.duration is not None else scenario.duration)
    progress = RunProgress(total, tty=sys.stderr.isatty() and not labelled, label=name if labelled else "")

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
        progress=progress,
        run_id=run_id,
        **extra,
    )
    progress.done()
    row: dict[str, Any] = {
        "run": name,
        "bag": str(bag),
        "mode": args.mode,
        "composed": args.composed,
        "domain_id": _base_domain(args),
        "ok": res.ok,
        "sim_time_s": round(res.sim_time_s, 6),
        "wall_time_s": round(res.wall_time_s, 3),
        "recorder_catch_up_s": round(res.catch_up_s, 3),
        "cycles_per_s": round(res.cycles_per_s, 1),
        "messages": res.messages,
        "dead_node": res.dead_node,
        "death_exit_code": res.death_exit_code,
        "death_time_s": res.death_sim_time_s,
        "interrupted": res.interrupted,
        "stalled": res.stalled,
        "foreign_messages": res.foreign_messages,
        "run_id": res.run_id,
        "foreign_run_writers": res.foreign_run_writers,
    }
    if res.interrupted:
        print(f"    interrupted; bag {bag} holds everything received ({res.messages} messages)", file=sys.stderr)
    elif res.foreign_run_writers:
        print(
            f"    FAILED: writers of another run on {', '.join(res.foreign_run_writers)}; "
            f"their samples are not in {bag}",
            file=sys.stderr,
        )
    elif res.stalled:
        logs = bag.parent / f".{name}.logs"
        print(f"    the graph stalled (no progress); see the logs in {logs}", file=sys.stderr)
    return row


def _status(row: Mapping[str, Any]) -> str:
    if row.get("ok"):
        return "ok"
    if row.get("interrupted"):
        return "interrupted"
    if row.get("foreign_run_writers"):
        return "FAILED: another run's writers"
    if row.get("dead_node"):
        return f"FAILED: {row['dead_node']} died"
    if row.get("stalled"):
        return "FAILED: stalled"
    return "FAILED"


def summary_table(rows: Sequence[Mapping[str, Any]]) -> str:
    """The human summary `eha run` ends with: one line per run (status, run time, rate, messages, bag)."""
    head = ("run", "status", "mode", "run time", "cycles/s", "messages", "foreign", "bag")
    lines = []
    for r in rows:
        foreign = sum((r.get("foreign_messages") or {}).values())
        if "sim_time_s" in r:
            lines.append(
                (
                    str(r["run"]),
                    _status(r),
                    str(r.get("mode", "")),
                    f"{r['sim_time_s']:.3f} s",
                    f"{r.get('cycles_per_s', 0.0):.0f}",
                    str(r.get("messages", "")),
                    str(foreign),
                    str(r.get("bag", "")),
                )
            )
        else:  # --no-ros: the in-process metrics row
            b, a = r.get("rmse_before_fault_m"), r.get("rmse_after_fault_m")
            rmse = " / ".join("-" if v is None else f"{v * 1e3:.2f}" for v in (b, a))
            dur = r.get("duration_s")
            lines.append(
                (
                    str(r["run"]),
                    _status(r),
                    str(r.get("mode", "")),
                    "" if dur is None else f"{dur:.3f} s",
                    "",
                    "",
                    "",
                    f"(no bag; RMSE before / after fault {rmse} mm)",
                )
            )
    widths = [max(len(h), *(len(x[i]) for x in lines)) for i, h in enumerate(head)] if lines else [len(h) for h in head]
    fmt = "  ".join(f"{{:<{w}}}" for w in widths)
    out = [fmt.format(*head), fmt.format(*("-" * w for w in widths)), *(fmt.format(*x) for x in lines)]
    n_ok = sum(1 for r in rows if r.get("ok"))
    out.append(f"{n_ok} of {len(rows)} runs ok (--json: the rows as JSON)")
    return "\n".join(line.rstrip() for line in out)


def main(args: argparse.Namespace) -> int:
    rows = run_variants(args, [args.scenario])
    if not args.no_report and not args.no_ros:
        from eha_bringup.results.report import report_runs

        # A run that saw another run's writer is no run of its scenario: its bag is kept, not reported.
        bags = [Path(r["bag"]) for r in rows if r.get("bag") and not r.get("foreign_run_writers")]
        if getattr(args, "json", False):  # stdout is the JSON line alone: where the report went goes to stderr
            with contextlib.redirect_stdout(sys.stderr):
                report_runs(bags, rows)
        else:
            report_runs(bags, rows)
    if getattr(args, "json", False):
        print(json.dumps(rows, indent=None))
    else:
        print(summary_table(rows))
    failed = [r for r in rows if not r["ok"]]
    for r in failed:
        if r.get("dead_node"):
            print(
                f"eha run: {r['run']}: node '{r['dead_node']}' died (exit code {r.get('death_exit_code')}) at "
                f"t = {r.get('death_time_s')} s",
                file=sys.stderr,
            )
        for topic, writers in (r.get("foreign_run_writers") or {}).items():
            print(f"eha run: {r['run']}: another run's writer on {topic}: {'; '.join(writers)}", file=sys.stderr)
    if any(r.get("interrupted") for r in rows):
        return 130
    return 1 if failed else 0
