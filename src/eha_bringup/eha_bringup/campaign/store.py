"""Campaign results: one JSON record per run under `runs/<key[:2]>/<key>.json`, and the Parquet table.

A record is written to a temporary file and renamed into place (atomic on POSIX), so an interrupted campaign
leaves only complete records and resumes from them; a record is keyed by the hash of the run's full
parameter set (eha_bringup.campaign.plan), so a run whose parameters changed is never mistaken for a stored
one. Floats are written with Python's shortest round-trip repr: a record read back is bit-identical.

The table (`table.parquet`, pyarrow) has one row per run x persistence x kappa: the run's axes, its metrics
and the detector figures of that setting; a missing value (no detection: `delay_s`, no fault: `fault_magnitude`,
no RMSE window) is a null. It holds only what the spec determines (no timings, no worker
names): the same spec gives the same table on any cluster, in any completion order.
"""

from __future__ import annotations

import json
import math
import os
import tempfile
from collections.abc import Iterable, Mapping, Sequence
from pathlib import Path
from typing import Any

from eha_bringup.campaign.errors import CampaignError
from eha_bringup.campaign.plan import RESULT_FORMAT, Run


class ResultStore:
    """Per-run records of one results directory (module docstring)."""

    def __init__(self, root: str | os.PathLike[str]) -> None:
        self.root = Path(root)
        self.runs_dir = self.root / "runs"

    def path(self, key: str) -> Path:
        return self.runs_dir / key[:2] / f"{key}.json"

    def has(self, key: str) -> bool:
        return self.path(key).is_file()

    def put(self, run: Run, record: Mapping[str, Any]) -> Path:
        p = self.path(run.key)
        p.parent.mkdir(parents=True, exist_ok=True)
        doc = {"format": RESULT_FORMAT, "key": run.key, "axes": dict(run.axes), "record": dict(record)}
        fd, tmp = tempfile.mkstemp(dir=p.parent, prefix=".tmp-", suffix=".json")
        try:
            with os.fdopen(fd, "w") as f:
                json.dump(doc, f, separators=(",", ":"))
            os.replace(tmp, p)
        except BaseException:
            Path(tmp).unlink(missing_ok=True)
            raise
        return p

    def get(self, key: str) -> dict[str, Any]:
        p = self.path(key)
        try:
            doc = json.loads(p.read_text())
        except (OSError, json.JSONDecodeError) as exc:
            raise CampaignError(f"run record {p} cannot be read: {exc}") from None
        if doc.get("key") != key or doc.get("format") != RESULT_FORMAT:
            raise CampaignError(f"run record {p} is not the record of run {key} in format {RESULT_FORMAT}")
        return dict(doc["record"])

    def count(self) -> int:
        return sum(1 for _ in self.runs_dir.glob("*/*.json")) if self.runs_dir.is_dir() else 0


METRIC_COLUMNS = (
    "rmse_before_m",
    "rmse_after_m",
    "rmse_ratio",
    "max_error_after_m",
    "estimate_error_max_after_m",
    "control_effort_rms_v",
    "hit_end_stop",
    "own_detected",
    "own_delay_s",
    "own_false_alarms",
    "own_first_flag_s",
)


def _f(x: Any) -> float | None:
    """A float cell; missing (None or NaN) is a Parquet null (nulls compare equal, NaNs do not)."""
    if x is None:
        return None
    v = float(x)
    return None if math.isnan(v) else v


def table_rows(runs: Sequence[Run], records: Iterable[Mapping[str, Any]], kappas: Sequence[float]) -> dict[str, list]:
    """Columns of the campaign table (module docstring), runs in plan order."""
    cols: dict[str, list[Any]] = {}

    def add(name: str, value: Any) -> None:
        cols.setdefault(name, []).append(value)

    for run, rec in zip(runs, records, strict=True):
        m = rec["metrics"]
        for pi, persistence in enumerate(run.task["evaluation"]["persistence"]):
            fa = rec["sweep"]["false_alarms"][pi]
            fl = rec["sweep"]["flagged_ff"][pi]
            dl = rec["sweep"]["delay_s"][pi]
            for ki, kappa in enumerate(kappas):
                add("run", run.index)
                add("config_id", run.config_id)
                add("key", run.key)
                for k, v in run.axes.items():
                    add(k, _f(v) if isinstance(v, float) else v)
                add("fault_size_m", _f(rec["fault_size_m"]))
                add("has_fault", bool(rec["has_fault"]))
                add("detectable", bool(rec["detectable"]))
                add("fault_free_s", float(rec["fault_free_s"]))
                for c in METRIC_COLUMNS:
                    v = m[c]
                    add(c, v if isinstance(v, bool) else int(v) if c == "own_false_alarms" else _f(v))
                add("persistence", int(persistence))
                add("kappa", float(kappa))
                add("bound_m", _f(rec["bound_m"][pi]))
                add("false_alarms", int(fa[ki]))
                add("flagged_ff", int(fl[ki]))
                delay = _f(dl[ki])
                add("detected", bool(rec["detectable"]) and delay is not None)
                add("delay_s", delay)
    return cols


def write_table(path: Path, cols: Mapping[str, list]) -> Path:
    import pyarrow as pa
    import pyarrow.parquet as pq

    table = pa.table(dict(cols))
    tmp = path.with_suffix(".parquet.tmp")
    pq.write_table(table, tmp)
    os.replace(tmp, path)
    return path
