"""Outputs of `eha tune` (ROS-free): terminal table and summary, CSV / JSON tables, a ready params file.

Files written into the output directory (never into an input bag):

    sweep.csv                 one row per (q_scale, r_scale, persistence, kappa): the figures of tuning.Row
    faults.csv                one row per (setting, kappa, recording, fault): onset, peak, delay
    tune.json                 everything: recordings and their evidence, observer settings, grid, options,
                              recommendations, best setting, rows, faults, rate-curve fits
    recommended_observer.yaml the best setting as an observer params file (--params-file for the node)
    series_<bag>.npz          with --save-series: t, stamp_ns, d^s (m) of every noise setting
"""

from __future__ import annotations

import csv
import json
import math
from collections.abc import Mapping, Sequence
from dataclasses import asdict
from pathlib import Path
from typing import Any

import numpy as np

from eha_bringup.bag.reader import Recording
from eha_bringup.tuning.sweep import Recommendation, Row, TuneResult

ROW_FIELDS = (
    "q_scale",
    "r_scale",
    "persistence",
    "kappa_m",
    "tags",
    "bound_m",
    "false_alarms",
    "false_alarms_per_h",
    "false_alarms_per_h_upper95",
    "fault_free_s",
    "flagged_ff_fraction",
    "faults",
    "detected",
    "missed",
    "missed_ge_2kappa",
    "delay_median_s",
    "delay_max_s",
)
FAULT_FIELDS = (
    "q_scale",
    "r_scale",
    "persistence",
    "kappa_m",
    "recording",
    "fault",
    "source",
    "onset_s",
    "end_s",
    "peak_m",
    "detected",
    "delay_s",
)


def _num(x: float) -> float | None:
    return None if x is None or not math.isfinite(x) else float(x)


def row_record(row: Row) -> dict[str, Any]:
    s = row.setting
    return {
        "q_scale": s.q_scale,
        "r_scale": s.r_scale,
        "persistence": s.persistence,
        "kappa_m": row.kappa,
        "tags": " ".join(row.tags),
        "bound_m": _num(row.bound),
        "false_alarms": row.false_alarms,
        "false_alarms_per_h": _num(row.false_alarms_per_hour),
        "false_alarms_per_h_upper95": _num(row.false_alarms_per_hour_upper95),
        "fault_free_s": row.fault_free_s,
        "flagged_ff_fraction": _num(row.flagged_ff_fraction),
        "faults": row.faults,
        "detected": row.detected,
        "missed": row.missed,
        "missed_ge_2kappa": row.missed_ge_2kappa,
        "delay_median_s": _num(row.delay_median_s),
        "delay_max_s": _num(row.delay_max_s),
    }


def fault_records(row: Row) -> list[dict[str, Any]]:
    s = row.setting
    return [
        {
            "q_scale": s.q_scale,
            "r_scale": s.r_scale,
            "persistence": s.persistence,
            "kappa_m": row.kappa,
            "recording": f.recording,
            "fault": f.index,
            "source": f.source,
            "onset_s": f.onset_s,
            "end_s": f.end_s,
            "peak_m": _num(f.magnitude),
            "detected": math.isfinite(f.delay_s),
            "delay_s": _num(f.delay_s),
        }
        for f in row.fault_results
    ]


def recommendation_record(r: Recommendation) -> dict[str, Any]:
    return {
        "setting": asdict(r.setting),
        "bound_m": _num(r.bound),
        "q999_m": _num(r.q999),
        "margin": r.margin,
        "kappa_seed_rule_m": _num(r.kappa_seed),
        "target_false_alarms_per_h": r.target_rate_per_hour,
        "kappa_target_m": _num(r.kappa_target) if r.kappa_target is not None else None,
        "target_method": r.target_method,
        "rate_fit": None
        if r.fit is None
        else {
            "log_rate_per_h": f"{r.fit.a:.6g} - {r.fit.b:.6g} * kappa^2",
            "a": r.fit.a,
            "b_per_m2": r.fit.b,
            "sigma_m": 1.0 / math.sqrt(2.0 * r.fit.b),
            "kappa_range_m": [r.fit.kappa_lo, r.fit.kappa_hi],
            "points": r.fit.points,
        },
        "fault_free_s": r.fault_free_s,
        "hours_to_demonstrate_target": r.hours_to_demonstrate,
        "recommended_kappa_m": _num(r.kappa),
    }


def _fmt(x: float, unit: str = "", scale: float = 1.0, digits: int = 3) -> str:
    if x is None or not math.isfinite(x):
        return "-"
    return f"{x * scale:.{digits}g}{unit}"


def format_table(result: TuneResult, max_rows: int = 40) -> str:
    """The sweep as a fixed-width table; long sweeps show evenly spaced rows plus every tagged one."""
    head = (
        f"{'setting':<16} {'kappa mm':>9} {'bound mm':>9} {'FA':>5} {'FA/h':>8} {'FA/h<=95%':>10} "
        f"{'detected':>9} {'miss>=2k':>8} {'delay med':>10} {'delay max':>10}  tags"
    )
    rows = result.rows
    if len(rows) > max_rows:
        keep = {id(r) for r in rows if r.tags}
        step = max(1, len(rows) // max(1, max_rows - len(keep)))
        keep |= {id(r) for r in rows[::step]}
        shown = [r for r in rows if id(r) in keep]
    else:
        shown = rows
    lines = [head, "-" * len(head)]
    for r in shown:
        lines.append(
            f"{r.setting.label:<16} {r.kappa * 1e3:>9.3f} {_fmt(r.bound, '', 1e3, 4):>9} {r.false_alarms:>5d} "
            f"{_fmt(r.false_alarms_per_hour, '', 1.0, 3):>8} {_fmt(r.false_alarms_per_hour_upper95, '', 1.0, 3):>10} "
            f"{f'{r.detected}/{r.faults}':>9} {r.missed_ge_2kappa:>8d} {_fmt(r.delay_median_s, ' s'):>10} "
            f"{_fmt(r.delay_max_s, ' s'):>10}  {' '.join(r.tags)}"
        )
    if len(shown) < len(rows):
        lines.append(f"({len(rows) - len(shown)} of {len(rows)} rows not shown; all are in sweep.csv)")
    return "\n".join(lines)


def replay_starts(result: TuneResult, name: str) -> list[dict[str, Any]]:
    """How each segment of recording `name`'s replay started (tuning.sweep.segment_start), for tune.json."""
    rep = next(iter(result.replays.values()))[name]
    return [
        {
            "t_s": st.t,
            "stamp_s": st.stamp_ns * 1e-9,
            "rule": st.rule,
            "position_m": _num(st.position) if st.rule == "recording" else None,
            # sample time at which the replay took the live observer's state (sweep.align_to_live_observer)
            "aligned_to_live_observer_t_s": st.aligned_t,
            # the live online estimate's factors taken there (sweep.take_live_factors; {} when none recorded)
            "aligned_factors": dict(st.aligned_factors),
        }
        for st in rep.starts
    ]


def replay_start_lines(result: TuneResult) -> list[str]:
    """One line per segment whose replay started from the recording itself (the others: the configured start)."""
    return [
        f"replay start: {name}: from the recording at t = {st.t:.3f} s (stamp {st.stamp_ns * 1e-9:.3f} s, not the "
        f"plant's start): position = the first usable reading {st.position * 1e3:.1f} mm, pressures from their "
        "readings, velocity 0; assumes the sensor is healthy there (docs/tuning.md, --initial)"
        + (
            ""
            if st.aligned_t is None
            else f"; after the start-up calibration (t = {st.aligned_t:.3f} s) x_p, v and d^s "
            "are the live observer's recorded estimate"
            + (
                ", and so are the online estimate's factors ("
                + ", ".join(f"{k} {v:.3f}" for k, v in st.aligned_factors.items())
                + ")"
                if st.aligned_factors
                else ""
            )
        )
        for name, rep in next(iter(result.replays.values())).items()
        for st in rep.starts
        if st.rule == "recording"
    ]


def format_summary(result: TuneResult) -> str:
    """Evidence, recommendation and caveats in words."""
    out: list[str] = []
    ff = [e for e in result.evidence if e.fault_free_s > 0]
    fe = [e for e in result.evidence if e.faults > 0]
    out.append(
        "fault-free evidence: "
        + (", ".join(f"{e.recording} ({e.fault_free_s:.1f} s, {e.source})" for e in ff) if ff else "none")
    )
    out.append("fault evidence: " + (", ".join(f"{e.recording} ({e.faults} fault(s))" for e in fe) if fe else "none"))
    unused = [e for e in result.evidence if e.fault_free_s == 0 and e.faults == 0]
    for e in unused:
        out.append(f"not used as evidence: {e.recording} ({e.note or 'nothing labelled'})")
    for e in result.evidence:
        if e.note and e not in unused:
            out.append(f"note: {e.recording}: {e.note}")
    for name, chk in result.replay_checks.items():
        if chk.matches:
            out.append(
                f"replay check: {name}: offline d^s matches the recorded /eha/observer/sensor_fault "
                f"(max |diff| {chk.max_abs_diff:.3g} m over {chk.samples} samples)"
            )
            continue
        why = (
            f"the recording lacks {', '.join(chk.missing_at_first)} there: the recorder lost messages the live "
            "observer received (best effort), so the bag is not exactly what the node saw"
            if chk.missing_at_first
            else "the live observer ran with other parameters (or another plant model) than these"
        )
        out.append(
            f"replay check: {name}: offline d^s differs from the recorded /eha/observer/sensor_fault from "
            f"t = {chk.first_diff_t:.3f} s on (max |diff| {chk.max_abs_diff:.3g} m over {chk.samples} samples); {why}"
        )
    out.extend(replay_start_lines(result))
    out.extend(f"observer: {f}" for f in result.failures)
    rec = result.recommendation
    s = result.best
    out.append("")
    if not math.isfinite(rec.bound):
        out.append("no fault-free evidence: cannot recommend kappa by the seed's rule (mark windows with --fault-free)")
        return "\n".join(out)
    out.append(
        f"no-fault bound of |d^s| ({s.label}): {rec.bound * 1e3:.3f} mm over {rec.fault_free_s:.1f} s "
        f"(99.9 % quantile {rec.q999 * 1e3:.3f} mm)"
    )
    out.append(
        f"seed rule (Section 5.1.3, bound + {rec.margin * 100:g} % margin): kappa = {rec.kappa_seed * 1e3:.3f} mm"
    )
    if rec.target_rate_per_hour is not None:
        t = rec.target_rate_per_hour
        if rec.kappa_target is None:
            out.append(
                f"target {t:g} false alarms/h: cannot be resolved from {rec.fault_free_s:.1f} s of evidence (too few "
                f"alarms to fit the rate curve); {rec.hours_to_demonstrate:.3g} h without an alarm would demonstrate it"
            )
        else:
            how = (
                "read off the evidence"
                if rec.target_method == "observed"
                else (
                    f"extrapolated with Rice's formula from the alarm rates at {rec.fit.kappa_lo * 1e3:.2f}-"
                    f"{rec.fit.kappa_hi * 1e3:.2f} mm (sigma {1e3 / math.sqrt(2.0 * rec.fit.b):.3f} mm)"
                    if rec.fit is not None
                    else "extrapolated"
                )
            )
            out.append(
                f"target {t:g} false alarms/h: kappa = {rec.kappa_target * 1e3:.3f} mm ({how}); demonstrating it "
                f"needs {rec.hours_to_demonstrate:.3g} h of fault-free recording without an alarm, you have "
                f"{rec.fault_free_s / 3600.0:.3g} h"
            )
    row = result.row(s, rec.kappa)
    out.append(
        f"recommended: kappa = {rec.kappa * 1e3:.3f} mm, persistence {s.persistence}, q_scale {s.q_scale:g}, "
        f"r_scale {s.r_scale:g}: {row.false_alarms} false alarms on the evidence, {row.detected}/{row.faults} faults "
        f"detected (median delay {_fmt(row.delay_median_s, ' s')}, max {_fmt(row.delay_max_s, ' s')}), "
        f"{row.missed_ge_2kappa} missed of those >= 2 kappa"
    )
    for f in row.fault_results:
        status = f"detected after {f.delay_s * 1e3:.0f} ms" if math.isfinite(f.delay_s) else "MISSED"
        peak = f"peak {f.magnitude * 1e3:.1f} mm" if math.isfinite(f.magnitude) else "peak unknown"
        out.append(f"  {f.recording} fault {f.index} at {f.onset_s:.3f} s ({peak}): {status}")
    return "\n".join(out)


def _write_csv(path: Path, fields: Sequence[str], records: Sequence[Mapping[str, Any]]) -> None:
    with path.open("w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=list(fields))
        w.writeheader()
        for r in records:
            w.writerow({k: ("" if r[k] is None else r[k]) for k in fields})


def recommended_params_yaml(result: TuneResult, base_params: Mapping[str, Any], sources: Sequence[str]) -> str:
    """The best setting as an observer params file (noise scales relative to the base parameters)."""
    rec = result.recommendation
    s = result.best
    if not math.isfinite(rec.kappa):
        return (
            f"# eha tune: no recommendation for {', '.join(sources)}: no fault-free evidence "
            "(mark fault-free windows with --fault-free)\n"
        )
    q = float(base_params.get("noise.q_scale", 1.0)) * s.q_scale
    r = float(base_params.get("noise.r_scale", 1.0)) * s.r_scale
    rule = "target false-alarm rate" if rec.kappa == rec.kappa_target else "seed rule (bound + margin)"
    return (
        f"# eha tune: recommended fault detector for {', '.join(sources)}\n"
        f"# kappa by the {rule}; no-fault bound {rec.bound * 1e3:.3f} mm. Use: --params-file this file.\n"
        "/**:\n"
        "  ros__parameters:\n"
        "    detector:\n"
        f"      kappa: {rec.kappa:.6g}\n"
        f"      persistence: {s.persistence}\n"
        "    noise:\n"
        f"      q_scale: {q:.6g}\n"
        f"      r_scale: {r:.6g}\n"
    )


def write_outputs(
    result: TuneResult,
    recordings: Sequence[Recording],
    out_dir: Path,
    observer: Mapping[str, Any],
    save_series: bool = False,
) -> dict[str, Path]:
    """Write the files of the module docstring into `out_dir` (created); returns name -> path."""
    out_dir.mkdir(parents=True, exist_ok=True)
    files: dict[str, Path] = {}
    rows = [row_record(r) for r in result.rows]
    faults = [f for r in result.rows for f in fault_records(r)]
    files["sweep.csv"] = out_dir / "sweep.csv"
    _write_csv(files["sweep.csv"], ROW_FIELDS, rows)
    files["faults.csv"] = out_dir / "faults.csv"
    _write_csv(files["faults.csv"], FAULT_FIELDS, faults)
    doc = {
        "recordings": [
            {
                "name": rec.name,
                "path": str(rec.path),
                "duration_s": rec.duration,
                "samples": rec.n,
                "segments": len(rec.segments),
                "label_source": result.labels[rec.name].source,
                "fault_free_s": result.labels[rec.name].fault_free_s,
                "faults": len(result.labels[rec.name].episodes),
                "replay_check": None
                if rec.name not in result.replay_checks
                else {
                    "max_abs_diff_m": _num(result.replay_checks[rec.name].max_abs_diff),
                    "samples": result.replay_checks[rec.name].samples,
                    "first_difference_s": result.replay_checks[rec.name].first_diff_t,
                    "missing_in_recording_there": list(result.replay_checks[rec.name].missing_at_first),
                },
                "replay_start": replay_starts(result, rec.name),
                "issues": list(rec.issues),
                "notes": list(rec.notes),
            }
            for rec in recordings
        ],
        "observer_parameters": {k: (list(v) if isinstance(v, tuple) else v) for k, v in observer.items()},
        "grid": {
            "kappa_m": [float(k) for k in result.kappas],
            "persistence": list(result.grid.persistence),
            "q_scale": list(result.grid.q_scales),
            "r_scale": list(result.grid.r_scales),
        },
        "options": asdict(result.options),
        "recommendations": [recommendation_record(r) for r in result.recommendations.values()],
        "best": recommendation_record(result.recommendation),
        "rows": rows,
        "faults": faults,
    }
    files["tune.json"] = out_dir / "tune.json"
    files["tune.json"].write_text(json.dumps(doc, indent=1, allow_nan=False) + "\n")
    files["recommended_observer.yaml"] = out_dir / "recommended_observer.yaml"
    files["recommended_observer.yaml"].write_text(
        recommended_params_yaml(result, observer, [rec.name for rec in recordings])
    )
    if save_series:
        for rec in recordings:
            arrays: dict[str, Any] = {"t": rec.t, "stamp_ns": rec.stamp_ns}
            for (q, r), per in result.replays.items():
                arrays[f"d_q{q:g}_r{r:g}"] = per[rec.name].d
            if rec.truth_fault is not None:
                arrays["truth_fault"] = rec.truth_fault
            path = out_dir / f"series_{rec.name}.npz"
            np.savez_compressed(path, **arrays)
            files[path.name] = path
    return files
