"""`eha report BAG [BAG...]`: metrics JSON and seed-style plots from recorded run bags alone."""

from __future__ import annotations

import argparse
import json
from pathlib import Path


def register(sub: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    p = sub.add_parser(
        "report",
        help="metrics and plots from run bags",
        description="Compute tracking, detection and effort metrics from run bags (recorded by `eha run`) and "
        "draw Fig 9/11-13-style plots; bags of one scenario are overlaid in one figure.",
    )
    p.add_argument("bags", nargs="+", type=Path, help="run bag directories")
    p.add_argument("-o", "--out", type=Path, help="output directory (default: <first bag's parent>/report)")
    p.set_defaults(func=main)


def main(args: argparse.Namespace) -> int:
    from eha_bringup.results.report import report

    summary = report(args.bags, args.out)
    for name, m in summary["runs"].items():
        keys = ("rmse_before_fault_m", "rmse_after_fault_m", "detection_delay_s", "false_alarms_before_fault")
        print(name, json.dumps({k: m.get(k) for k in keys}))
        for note in m.get("notes", []):
            print(f"  note: {note}")
    out = Path(next(iter(summary["figures"].values()))).parent
    print(f"metrics: {out}/<run>.metrics.json, {out}/summary.json")
    for fig in summary["figures"].values():
        print(f"figure:  {fig}")
    return 0
