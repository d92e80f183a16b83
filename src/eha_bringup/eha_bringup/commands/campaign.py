"""`eha campaign SPEC.yaml`: a robustness campaign of closed-loop runs over seeds, faults and model mismatch.

Plans every run of the spec (docs/campaign.md), computes the runs not yet stored in the results directory
on Dask distributed (a LocalCluster of one single-threaded worker process per core, or the cluster of
`--scheduler tcp://HOST:PORT`), one task per run, and writes the Parquet table, the summary (false alarms per
hour with 95 % intervals, missed detections and delays per fault class and size, RMSE ratios with and without
FTC, mismatch sensitivity), the recommended detector as an observer params file and the figures.
An interrupted campaign resumes where it stopped; re-running the same spec computes nothing.
"""

from __future__ import annotations

import argparse
import sys


def register(sub: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    p = sub.add_parser(
        "campaign",
        help="robustness campaign: many closed-loop runs on Dask, FDI statistics, recommended threshold",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument(
        "spec", metavar="SPEC.yaml", help="campaign spec (docs/campaign.md; e.g. config/campaigns/seed_faults.yaml)"
    )
    p.add_argument("-o", "--output", metavar="DIR", help="results directory (default: campaigns/<spec name>)")
    p.add_argument(
        "--scheduler", metavar="tcp://HOST:PORT", help="an existing Dask scheduler (default: a LocalCluster)"
    )
    p.add_argument(
        "-j", "--workers", type=int, metavar="N", help="LocalCluster worker processes (default: one per core)"
    )
    p.add_argument("--retries", type=int, default=2, help="re-tries of a run that raised (default 2)")
    p.add_argument("--plan", action="store_true", help="only check the spec and print the plan (no run)")
    p.add_argument(
        "--stored-only",
        action="store_true",
        help="compute nothing: summarise the runs stored so far (e.g. of an interrupted campaign)",
    )
    p.add_argument("--no-plot", action="store_true", help="do not draw the PNG figures")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.set_defaults(func=run)


def run(args: argparse.Namespace) -> int:
    from eha_bringup.errors import CommandError

    if args.workers is not None and args.workers < 1:
        raise CommandError("--workers must be >= 1")
    if args.workers is not None and args.scheduler:
        raise CommandError("--workers sizes the LocalCluster; with --scheduler the cluster has its own workers")
    if args.plan:
        from eha_bringup.campaign.plan import plan
        from eha_bringup.campaign.spec import load_spec

        spec = load_spec(args.spec)
        runs = plan(spec)
        print(
            f"{spec.name}: {len(runs)} runs of {spec.duration:g} s "
            f"({len(runs) * spec.duration / 3600:.2f} h of sim time), "
            f"{len(spec.detector.kappas)} kappa x {len(spec.detector.persistence)} persistence per run"
        )
        return 0
    from eha_bringup.campaign.report import run_campaign
    from eha_bringup.campaign.summary import format_summary

    res = run_campaign(
        args.spec,
        args.output,
        scheduler=args.scheduler,
        workers=args.workers,
        retries=args.retries,
        progress=not args.no_progress and sys.stderr.isatty(),
        plot=not args.no_plot,
        stored_only=args.stored_only,
    )
    ex = res.execution
    print(
        f"campaign {res.spec.name}: {ex.planned} runs, {ex.computed} computed, {ex.cached} already stored "
        f"({ex.wall_s:.1f} s on {ex.workers or 'no'} workers)"
    )
    print(format_summary(res.summary))
    out = res.files["table.parquet"].parent
    print(f"results in {out}/: " + ", ".join(sorted(res.files)))
    return 0
