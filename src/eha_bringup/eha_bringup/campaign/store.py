"""Campaign results: one JSON record per run under `runs/<key[:2]>/<key>.json`, and the Parquet table.

A record is written to a temporary file and renamed into place (atomic on POSIX), so an interrupted campaign
leaves only complete records and resumes from them; a record is keyed by the hash of the run's full
parameter set (eha_bringup.campaign.plan), so a run whose parameters changed is never mistaken for a stored
one. Floats are written with Python's shortest round-trip repr: a record read back is bit-identical.

The table (`table.parquet`, pyarrow) has one row per run x persistence x kappa: the run's axes, its metrics
and the detector figures of that setting; a missing value (no detection: `delay_s`, no fault: `fault_magnitude`,
no RMSE window, no isolation: `isolated_sensor`, `isolation_delay_s`) is a null. The isolation figures
(`isolated_sensor`, `isolation_delay_s`, `wrong_isolations`, exposure `monitored_s`) are per run, repeated
over the detector settings. It holds only what the spec determines (no timings, no worker
names): the same spec gives the same table on any cluster, in any completion order.
"""

from __future__ import annotations

import json
import math
import os
import tempfile
from collections.abc import Mapping, Sequence
from pathlib import Path
from typing import Any

import numpy as np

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
        # Not '*.json' while incomplete: nothing that lists the records sees a half-written one.
        fd, tmp = tempfile.mkstemp(dir=p.parent, prefix=".tmp-", suffix=".part")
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
    "isolated_sensor",
    "isolation_delay_s",
    "wrong_isolations",
)


def _nan(x: Any) -> float:
    return math.nan if x is None else float(x)


def table_rows(
    runs: Sequence[Run], records: Sequence[Mapping[str, Any]], kappas: Sequence[float]
) -> dict[str, np.ndarray]:
    """Columns of the campaign table (module docstring), runs in plan order, then persistence, then kappa.

    Vectorised: run-level values repeated over the P x K detector settings, the sweep arrays (R, P, K)
    flattened, so 10^5 runs x 150 settings build in seconds. Missing floats are NaN here and nulls in Parquet.
    """
    n_runs = len(runs)
    pers = [int(p) for p in runs[0].task["evaluation"]["persistence"]] if runs else []
    k = np.asarray(kappas, dtype=np.float64)
    per_run = len(pers) * k.size
    cols: dict[str, np.ndarray] = {}

    def rep(values: Sequence[Any], dtype: Any = None) -> np.ndarray:
        return np.repeat(np.asarray(values, dtype=dtype), per_run)

    cols["run"] = rep([r.index for r in runs], np.int64)
    cols["config_id"] = rep([r.config_id for r in runs], np.int64)
    cols["key"] = rep([r.key for r in runs], object)
    for name in runs[0].axes if runs else ():
        vals = [r.axes[name] for r in runs]
        if isinstance(vals[0], bool):
            cols[name] = rep(vals, np.bool_)
        elif isinstance(vals[0], int):
            cols[name] = rep(vals, np.int64)
        elif isinstance(vals[0], float):
            cols[name] = rep(vals, np.float64)
        else:
            cols[name] = rep(vals, object)
    cols["fault_size_m"] = rep([_nan(r["fault_size_m"]) for r in records], np.float64)
    cols["has_fault"] = rep([bool(r["has_fault"]) for r in records], np.bool_)
    detectable = np.array([bool(r["detectable"]) for r in records], dtype=np.bool_)
    cols["detectable"] = np.repeat(detectable, per_run)
    cols["fault_free_s"] = rep([float(r["fault_free_s"]) for r in records], np.float64)
    cols["monitored_s"] = rep([float(r["monitored_s"]) for r in records], np.float64)
    for c in METRIC_COLUMNS:
        vals = [r["metrics"][c] for r in records]
        if c in ("hit_end_stop", "own_detected"):
            cols[c] = rep(vals, np.bool_)
        elif c in ("own_false_alarms", "wrong_isolations"):
            cols[c] = rep(vals, np.int64)
        elif c == "isolated_sensor":
            cols[c] = rep(vals, object)  # a sensor name, null when the observer isolated none
        else:
            cols[c] = rep([_nan(v) for v in vals], np.float64)
    cols["persistence"] = np.tile(np.repeat(np.asarray(pers, dtype=np.int64), k.size), n_runs)
    cols["kappa"] = np.tile(k, n_runs * len(pers))
    cols["bound_m"] = np.repeat(np.array([[_nan(b) for b in r["bound_m"]] for r in records], dtype=np.float64), k.size)
    shape = (n_runs * per_run,)
    cols["false_alarms"] = np.array([r["sweep"]["false_alarms"] for r in records], dtype=np.int64).reshape(shape)
    cols["flagged_ff"] = np.array([r["sweep"]["flagged_ff"] for r in records], dtype=np.int64).reshape(shape)
    delay = np.array(
        [[[_nan(x) for x in row] for row in r["sweep"]["delay_s"]] for r in records], dtype=np.float64
    ).reshape(shape)
    cols["detected"] = cols["detectable"] & np.isfinite(delay)
    cols["delay_s"] = delay
    return cols


def write_table(path: Path, cols: Mapping[str, np.ndarray]) -> Path:
    """The columns as one Parquet table; NaN floats become nulls (nulls compare equal, NaNs do not)."""
    import pyarrow as pa
    import pyarrow.parquet as pq

    arrays = {
        # Object columns are strings (names, keys); typed so that an all-null one (no isolation) stays a string.
        name: pa.array(v, from_pandas=True)
        if v.dtype.kind == "f"
        else (pa.array(v.tolist(), type=pa.string()) if v.dtype == object else pa.array(v))
        for name, v in cols.items()
    }
    table = pa.table(arrays)
    tmp = path.with_suffix(".parquet.tmp")
    pq.write_table(table, tmp)
    os.replace(tmp, path)
    return path
