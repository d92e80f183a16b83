"""`eha report`: metrics JSON and seed-style plots computed from recorded bags alone.

A run bag written by `eha run` holds every topic of the graph and, in its metadata `custom_data`, the
scenario, variant, mode and parameters. Everything here is recomputed from the bag: the series are
aligned on the plant's sample stamps (the truth topic), never on arrival order.
"""

from __future__ import annotations

import json
import math
from collections.abc import Iterable, Mapping, Sequence
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
import yaml

from eha_bringup.bag import cdr
from eha_bringup.bag.reader import BagDataError, open_bag
from eha_bringup.results.plots import LabelledRun, overlay_labels, overlay_title, plot_comparison, plot_kappa_sweep
from eha_bringup.scenario.metrics import RunMetrics, RunSeries, compute_metrics, fault_windows_from_params
from eha_common import topics

_TRUTH_X = topics.TRUTH_NAMES.index("piston_position")
_TRUTH_FAULT = topics.TRUTH_NAMES.index("sensor_fault")


@dataclass(frozen=True)
class RunRecord:
    """A run read back from its bag."""

    bag: Path
    name: str
    scenario: str
    variant: str
    kappa: float | None
    ftc_enabled: bool | None
    series: RunSeries
    notes: tuple[str, ...]


def _joint_columns(raw: Any, wanted: Sequence[tuple[str, str]]) -> tuple[np.ndarray, np.ndarray]:
    """(stamps ns, values (m, len(wanted))) of a JointState topic; duplicates (re-publishes) keep the first."""
    stamps, values = [], []
    for _idx, rows in raw.by_length():
        s, v, ok, _fails = cdr.decode_joint_states(rows, wanted, raw.topic)
        stamps.append(s[ok])
        values.append(v[ok])
    if not stamps:
        return np.zeros(0, dtype=np.int64), np.zeros((0, len(wanted)))
    st = np.concatenate(stamps)
    va = np.concatenate(values)
    uniq, first = np.unique(st, return_index=True)
    return uniq, va[first]


def _on_grid(grid: np.ndarray, stamps: np.ndarray, values: np.ndarray, fill: float = math.nan) -> np.ndarray:
    out = np.full((grid.size, *values.shape[1:]), fill)
    pos = np.searchsorted(grid, stamps)
    hit = (pos < grid.size) & (grid[np.minimum(pos, grid.size - 1)] == stamps)
    out[pos[hit]] = values[hit]
    return out


def read_run(bag: Path) -> RunRecord:
    """Series of a run bag on its sample grid; raises BagDataError naming what is missing."""
    with open_bag(bag) as b:
        custom = _custom_data(bag)
        want = [
            topics.TRUTH,
            topics.POSITION,
            topics.FEEDBACK,
            topics.ESTIMATE,
            topics.FAULT_ESTIMATE,
            topics.COMMAND,
            topics.CONTROLLER_SIGNALS,
            topics.ISOLATION,
        ]
        raw = b.read_raw(want)
        missing = [t for t in (topics.TRUTH, topics.COMMAND) if t not in raw or len(raw[t]) == 0]
        if missing:
            raise BagDataError(f"{bag}: no messages on {', '.join(missing)}: not a run bag of `eha run`")
        ts, truth = _joint_columns(raw[topics.TRUTH], [("position", n) for n in topics.TRUTH_NAMES])
        grid = ts
        t = (grid - grid[0]) / 1e9

        def col(topic: str, field: str, joint: str) -> np.ndarray:
            if topic not in raw:
                return np.full(grid.size, math.nan)
            s, v = _joint_columns(raw[topic], [(field, joint)])
            return _on_grid(grid, s, v[:, 0])

        sensor = col(topics.POSITION, "position", topics.PISTON)
        feedback = col(topics.FEEDBACK, "position", topics.PISTON)
        estimate = col(topics.ESTIMATE, "position", topics.PISTON)
        d = col(topics.FAULT_ESTIMATE, "position", "sensor_fault")
        flag = col(topics.FAULT_ESTIMATE, "position", "fault_flag")
        command = col(topics.COMMAND, "effort", topics.PUMP_MOTOR)
        reference = col(topics.CONTROLLER_SIGNALS, "position", "reference")
        isolated = (
            np.column_stack([col(topics.ISOLATION, "position", n) for n in topics.ISOLATION_NAMES]) > 0.5
            if topics.ISOLATION in raw
            else None
        )
        notes = list(b.notes) + metadata_mismatches(bag, {t: info.count for t, info in b.topics.items()})
    params = yaml.safe_load(custom.get("eha.params", "")) or {}
    kappa = params.get("observer", {}).get("detector.kappa")
    enabled = params.get("ftc_switch", {}).get("enabled")
    stroke = float(params.get("plant_sim", {}).get("model.stroke", 0.5))
    lost = int(np.count_nonzero(np.isnan(command)))
    if lost > 1:  # the last sample's command may be the one the plant no longer takes
        notes.append(f"{lost} samples have no recorded command")
    series = RunSeries(
        t=t,
        reference=reference,
        position=truth[:, _TRUTH_X],
        sensor=sensor,
        feedback=feedback,
        estimate=estimate,
        fault_estimate=d,
        flag=np.nan_to_num(flag, nan=0.0) > 0.5,
        command=np.nan_to_num(command, nan=0.0),
        injected_fault=truth[:, _TRUTH_FAULT],
        stroke=stroke,
        isolated=isolated,
        fault_windows=_fault_windows(params.get("plant_sim", {}), notes),
    )
    return RunRecord(
        bag=bag,
        name=bag.name,
        scenario=custom.get("eha.scenario", ""),
        variant=custom.get("eha.variant", ""),
        kappa=float(kappa) if kappa is not None else None,
        ftc_enabled=bool(enabled) if enabled is not None else None,
        series=series,
        notes=tuple(notes),
    )


def _fault_windows(plant_values: Mapping[str, Any], notes: list[str]) -> tuple[tuple[str, float, float], ...]:
    """The injected faults' (sensor, start, end) from the run's recorded plant parameters (isolation metrics)."""
    from eha_plant_sim.errors import FaultSpecError

    try:
        return fault_windows_from_params(plant_values)
    except FaultSpecError as exc:
        notes.append(f"fault parameters in the bag metadata are unreadable ({exc}): isolation figures without them")
        return ()


def metadata_mismatches(bag: Path, counts: Mapping[str, int]) -> list[str]:
    """Where `metadata.yaml` disagrees with the messages the storage holds (`counts`: topic -> messages).

    A bag whose index says more (or other topics) than its data was cut, edited or mixed up with another
    recording; the report says so instead of trusting either silently.
    """
    meta = bag / "metadata.yaml" if bag.is_dir() else bag.parent / "metadata.yaml"
    if not meta.is_file():
        return []
    try:
        info = (yaml.safe_load(meta.read_text()) or {}).get("rosbag2_bagfile_information", {})
        listed = {
            str(t["topic_metadata"]["name"]): int(t.get("message_count", 0))
            for t in info.get("topics_with_message_count") or []
        }
    except (yaml.YAMLError, AttributeError, KeyError, TypeError, ValueError) as exc:
        return [f"metadata.yaml is unreadable ({type(exc).__name__}: {exc}); the storage was read directly"]
    notes = []
    for topic in sorted(set(listed) | set(counts)):
        want, have = listed.get(topic), counts.get(topic)
        if want is None:
            notes.append(f"metadata.yaml does not list {topic} ({have} messages in the data)")
        elif have is None:
            notes.append(f"metadata.yaml lists {topic} ({want} messages) but the data holds none")
        elif want != have:
            notes.append(f"metadata.yaml says {want} messages on {topic}, the data holds {have}")
    total = info.get("message_count")
    if isinstance(total, int) and total != sum(counts.values()):
        notes.append(f"metadata.yaml says {total} messages in all, the data holds {sum(counts.values())}")
    return notes


def _custom_data(bag: Path) -> dict[str, str]:
    meta = bag / "metadata.yaml" if bag.is_dir() else bag.parent / "metadata.yaml"
    if not meta.is_file():
        return {}
    doc = yaml.safe_load(meta.read_text()) or {}
    info = doc.get("rosbag2_bagfile_information", {})
    return {str(k): str(v) for k, v in (info.get("custom_data") or {}).items()}


def metrics_of(record: RunRecord) -> RunMetrics:
    return compute_metrics(record.series)


def _title(records: Sequence[RunRecord]) -> str:
    return overlay_title(records[0].scenario, overlay_labels([r.variant for r in records], [r.name for r in records]))


def report(bags: Iterable[Path], out_dir: Path | None = None) -> dict[str, Any]:
    """Metrics JSON per bag and one figure per scenario (all its variants overlaid; Fig 9 style for sweeps).

    Files: <out_dir>/<run>.metrics.json, <out_dir>/<scenario>.png, <out_dir>/summary.json
    (out_dir defaults to `<bags' parent>/report`).
    """
    records = [read_run(Path(b)) for b in bags]
    if not records:
        raise BagDataError("no bags given")
    out_dir = out_dir or records[0].bag.parent / "report"
    out_dir.mkdir(parents=True, exist_ok=True)
    rows: dict[str, Any] = {}
    for rec in records:
        m: dict[str, Any] = dict(metrics_of(rec).as_dict())  # metrics, then the run's labels and notes
        m.update({"scenario": rec.scenario, "variant": rec.variant, "kappa": rec.kappa, "ftc": rec.ftc_enabled})
        if rec.notes:
            m["notes"] = list(rec.notes)
        (out_dir / f"{rec.name}.metrics.json").write_text(json.dumps(m, indent=2))
        rows[rec.name] = m
    by_scenario: dict[str, list[RunRecord]] = {}
    for rec in records:
        by_scenario.setdefault(rec.scenario or rec.name, []).append(rec)
    figures = {}
    for scen, recs in by_scenario.items():
        labels = overlay_labels([r.variant for r in recs], [r.name for r in recs])
        labelled = [LabelledRun(label, r.series, r.kappa) for label, r in zip(labels, recs, strict=True)]
        sweep = len({r.kappa for r in recs}) > 1
        path = out_dir / f"{scen}.png"
        (plot_kappa_sweep if sweep else plot_comparison)(labelled, _title(recs), path)
        figures[scen] = str(path)
    summary = {"runs": rows, "figures": figures}
    (out_dir / "summary.json").write_text(json.dumps(summary, indent=2))
    return summary


def report_runs(bags: Sequence[Path], run_rows: Sequence[Mapping[str, Any]] | None = None) -> dict[str, Any]:
    """Report after `eha run`: `<bags dir>/report/` covers every run in that directory, not only this call's.

    The figure of each scenario this call ran overlays every closed run bag of that scenario in the directory
    (earlier calls' too, e.g. another `--tag`); `summary.json` keeps the earlier runs' entries (of bags still
    there) and adds this call's; each run's `<run>.metrics.json` is its own file. Prints where the files are.
    """
    good = [b for b in bags if (b / "metadata.yaml").is_file()]
    if not good:
        return {}
    root = good[0].parent
    out_dir = root / "report"
    scenarios = {_custom_data(b).get("eha.scenario", "") for b in good}
    mine = {b.resolve() for b in good}
    siblings = sorted(
        d
        for d in root.iterdir()
        if d.is_dir()
        and d.resolve() not in mine
        and (d / "metadata.yaml").is_file()
        and _custom_data(d).get("eha.scenario", "") in scenarios - {""}
    )
    prior = _summary_of(out_dir / "summary.json")
    try:
        summary = report([*good, *siblings], out_dir)
    except BagDataError as exc:  # an earlier bag that cannot be read: this call's runs still get their report
        if siblings:
            print(f"report: earlier bags in {root} left out of the figures ({exc})", flush=True)
        try:
            summary = report(good, out_dir)
        except BagDataError as exc2:  # a bag of this call without a run in it (stopped before the first sample)
            print(f"report: none written: {exc2}", flush=True)
            return {}
    runs = {n: m for n, m in prior.get("runs", {}).items() if (root / n / "metadata.yaml").is_file()}
    runs.update(summary["runs"])
    figures = {s: f for s, f in prior.get("figures", {}).items() if Path(f).is_file()}
    figures.update(summary["figures"])
    merged = {"runs": dict(sorted(runs.items())), "figures": dict(sorted(figures.items()))}
    (out_dir / "summary.json").write_text(json.dumps(merged, indent=2))
    earlier = len(merged["runs"]) - len(good)
    more = f" (with {earlier} earlier run(s) in {root})" if earlier > 0 else ""
    print(f"report: {out_dir}{more}", flush=True)
    return merged


def _summary_of(path: Path) -> dict[str, Any]:
    """An earlier report's summary.json ({} when there is none or it is unreadable: it is rebuilt)."""
    try:
        doc = json.loads(path.read_text())
    except (OSError, ValueError):
        return {}
    return doc if isinstance(doc, dict) else {}
