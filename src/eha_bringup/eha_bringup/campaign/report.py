"""A whole campaign: plan, execute what is missing, write the table, summary, params file and figures.

Files in the results directory (default `campaigns/<spec name>/`):

    runs/<key[:2]>/<key>.json   one record per run (eha_bringup.campaign.store), kept across re-runs
    spec.yaml                    the spec as read (for the record)
    plan.json                    every run: index, configuration pair, key, axis values
    table.parquet                one row per run x persistence x kappa
    summary.json / summary.md    eha_bringup.campaign.summary
    recommended_observer.yaml    the recommended detector as an observer params file
    roc.png, delay_size.png, mismatch.png, isolation.png
"""

from __future__ import annotations

import json
import shutil
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from eha_bringup.campaign.errors import CampaignError
from eha_bringup.campaign.execute import ExecutionReport, execute
from eha_bringup.campaign.plan import Run, plan
from eha_bringup.campaign.spec import CampaignSpec, load_spec
from eha_bringup.campaign.store import ResultStore, table_rows, write_table
from eha_bringup.campaign.summary import format_summary, recommended_params_yaml, summarise


@dataclass
class CampaignResult:
    spec: CampaignSpec
    runs: list[Run]
    execution: ExecutionReport
    summary: dict[str, Any]
    files: dict[str, Path]


def run_campaign(
    spec_path: str | Path,
    out_dir: str | Path | None = None,
    *,
    scheduler: str | None = None,
    workers: int | None = None,
    retries: int = 2,
    progress: bool = True,
    plot: bool = True,
    on_result: Callable[[Run], None] | None = None,
    stored_only: bool = False,
) -> CampaignResult:
    """Plan, compute the missing runs (none with `stored_only`: summarise what is stored), write the files."""
    spec = load_spec(spec_path)
    out = Path(out_dir) if out_dir is not None else Path("campaigns") / spec.name
    out.mkdir(parents=True, exist_ok=True)
    runs = plan(spec)
    files: dict[str, Path] = {}
    files["spec.yaml"] = out / "spec.yaml"
    if spec.path.resolve() != files["spec.yaml"].resolve():
        shutil.copyfile(spec.path, files["spec.yaml"])
    files["plan.json"] = out / "plan.json"
    files["plan.json"].write_text(
        json.dumps([{"run": r.index, "config_id": r.config_id, "key": r.key, **r.axes} for r in runs], indent=0)
    )
    store = ResultStore(out)
    if stored_only:
        planned = len(runs)
        runs = [r for r in runs if store.has(r.key)]
        if not runs:
            raise CampaignError(f"--stored-only: no run of {spec.name} is stored in {out}")
        report = ExecutionReport(planned, len(runs), 0, 0.0, 0, "none (stored runs only)")
    else:
        report = execute(
            runs, store, scheduler=scheduler, workers=workers, retries=retries, progress=progress, on_result=on_result
        )
    records = [store.get(r.key) for r in runs]
    cols = table_rows(runs, records, spec.detector.kappas)
    files["table.parquet"] = write_table(out / "table.parquet", cols)
    core_s = sum(float(r["timing"].get("cpu_s", r["timing"]["total_s"])) for r in records)
    wall_task_s = sum(float(r["timing"]["total_s"]) for r in records)
    sim_s = sum(float(r["timing"]["simulate_s"]) for r in records)
    timing = {
        "planned": report.planned,
        "computed": report.computed,
        "cached": report.cached,
        "wall_s": report.wall_s,
        "workers": report.workers,
        "scheduler": report.scheduler,
        "task_core_s": core_s,  # CPU seconds of the tasks (their cost on one core, whatever the load)
        "task_wall_s": wall_task_s,
        "simulate_wall_s": sim_s,
        "runs_per_core_s": len(runs) / core_s if core_s > 0 else None,
        "sim_seconds_per_run": spec.duration,
        "realtime_factor_per_core": len(runs) * spec.duration / core_s if core_s > 0 else None,
    }
    dt = float(runs[0].task["params"]["plant_sim"]["sample_period"])
    summary = summarise(cols, dt, spec.detector.target_false_alarm_rate, [g.name for g in spec.mismatch], timing)
    summary["campaign"] = {
        "name": spec.name,
        "description": spec.description,
        "duration_s": spec.duration,
        "planned_runs": report.planned,
        "summarised_runs": len(runs),
    }
    files["summary.json"] = out / "summary.json"
    files["summary.json"].write_text(json.dumps(summary, indent=1))
    files["summary.md"] = out / "summary.md"
    files["summary.md"].write_text(f"# Campaign {spec.name}\n\n{spec.description}\n\n" + format_summary(summary))
    files["recommended_observer.yaml"] = out / "recommended_observer.yaml"
    files["recommended_observer.yaml"].write_text(recommended_params_yaml(summary, f"campaign {spec.name}"))
    if plot:
        from eha_bringup.campaign.plots import plot_all

        files.update(plot_all(summary, out))
    return CampaignResult(spec, runs, report, summary, files)
