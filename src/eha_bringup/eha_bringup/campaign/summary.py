"""Campaign summary from the table (ROS-free): false-alarm rate, detection, delays, RMSE ratios, mismatch.

Evidence. Detector figures come from the FTC-off runs when the campaign has them (their d^s does not depend
on the detector, so every swept kappa is exact; eha_bringup.campaign.execute), else from every run.
False alarms are counted over the fault-free samples (observer calibrated, before the onset) of every such
run, faulty or not; detection over the runs whose fault the observer saw.

Per detector setting (persistence N, kappa):
    false alarms per hour with its 95 % Clopper-Pearson interval (eha_bringup.campaign.stats)
    detection rate (runs whose fault was flagged at or after the onset) with its 95 % Clopper-Pearson interval
Recommendation for the target false-alarm rate r* (per hour), per persistence, on the swept kappas:
    kappa_point       smallest kappa whose estimated rate is <= r* (and stays so for every larger kappa)
    kappa_demonstrated smallest kappa whose upper 95 % limit is <= r* (the evidence shows rate <= r*)
    kappa interval    [smallest kappa whose lower 95 % limit is <= r*, kappa_demonstrated]: the thresholds
                      the evidence cannot tell from rate = r*
    recommended       kappa_demonstrated if it exists, else kappa_point (flagged 'not demonstrated', with the
                      fault-free hours a demonstration needs: 3 / r* with no alarm)
    the persistence recommended: a demonstrated one first, then the highest detection rate at its kappa, then
    the shortest median delay, then the smaller N.
At the recommended setting: missed-detection rate and delay percentiles (50/90/99 %, max) per fault class
and size (the class's magnitude level; random draws are binned into quartiles), and the sensitivity to each
mismatch group (same figures per scale level or quartile bin). RMSE ratio (after / before the onset, true
position) percentiles for FTC on and off per fault class, and per configuration pair off / on.

Sensor isolation (`isolation`, every run, FTC on and off: the isolation bank does not depend on the swept
kappa), from the per-run `isolated_sensor`, `isolation_delay_s`, `wrong_isolations` and exposure `monitored_s`:
    wrong isolations per hour of monitored operation with the false alarms' interval (k wrong isolations in
    the n calibrated samples of dt: Clopper-Pearson of k / n scaled by 3600 / dt, stats.rate_per_hour), over
    every run, per mismatch case (nominal / one group alone / together), per mismatch group and level
    isolation per pressure-fault class (sensor p1 / p_head / p_rod): isolation rate (runs whose faulty sensor
    was isolated at or after the fault's start) with its Clopper-Pearson interval, delay p50 / p90 / max,
    the runs whose first isolation was the faulty sensor, wrong isolations, and runs with a position flag
    after the onset (a pressure fault must not raise it).
"""

from __future__ import annotations

import math
from collections.abc import Mapping, Sequence
from typing import Any

import numpy as np
import numpy.typing as npt

from eha_bringup.campaign.spec import PRESSURE_SENSORS
from eha_bringup.campaign.stats import SECONDS_PER_HOUR, clopper_pearson, rate_per_hour

FloatArray = npt.NDArray[np.float64]
PERCENTILES = (50.0, 90.0, 99.0)
ISOLATION_PERCENTILES = (50.0, 90.0)
RATIO_PERCENTILES = (5.0, 25.0, 50.0, 75.0, 95.0)
POISSON_ZERO_95 = -math.log(0.05)  # no alarm in T h shows rate < 3/T at 95 % (one-sided)


def _arrays(cols: Mapping[str, Any]) -> dict[str, np.ndarray]:
    """Columns as arrays; a numeric column with nulls (None) becomes float with NaN."""
    out = {}
    for k, v in cols.items():
        a = np.asarray(v)
        if a.dtype == object and all(x is None or isinstance(x, (int, float)) for x in v):
            a = np.array([math.nan if x is None else float(x) for x in v], dtype=np.float64)
        out[k] = a
    return out


def _num(x: float) -> float | None:
    return float(x) if math.isfinite(x) else None


def _pct(x: FloatArray, qs: Sequence[float]) -> dict[str, float | None]:
    x = x[np.isfinite(x)]
    return {f"p{q:g}": (float(np.percentile(x, q)) if x.size else None) for q in qs}


def _delays(delay: FloatArray) -> dict[str, float | None]:
    d = delay[np.isfinite(delay)]
    out = _pct(d, PERCENTILES)
    out["max"] = float(d.max()) if d.size else None
    return out


def _levels(x: FloatArray, max_levels: int = 8) -> list[tuple[str, np.ndarray, float]]:
    """(label, mask, x) per distinct value x, or per quartile bin (x = its median) when there are more than
    `max_levels` values (random draws)."""
    finite = np.isfinite(x)
    u = np.unique(x[finite])
    if u.size <= max_levels:
        return [(f"{v:g}", x == v, float(v)) for v in u]
    edges = np.quantile(x[finite], [0, 0.25, 0.5, 0.75, 1.0])
    out = []
    for i in range(4):
        lo, hi = edges[i], edges[i + 1]
        m = finite & (x >= lo) & ((x < hi) if i < 3 else (x <= hi))
        out.append((f"[{lo:.4g}, {hi:.4g}{')' if i < 3 else ']'}", m, float(np.median(x[m])) if m.any() else math.nan))
    return out


def detector_table(a: Mapping[str, np.ndarray], dt: float) -> list[dict[str, Any]]:
    """False-alarm rate and detection rate per (persistence, kappa) over the evidence rows `a`."""
    out = []
    for p in np.unique(a["persistence"]):
        for k in np.unique(a["kappa"][a["persistence"] == p]):
            sel = (a["persistence"] == p) & (a["kappa"] == k)
            fa = int(a["false_alarms"][sel].sum())
            ff_samples = int(np.round(a["fault_free_s"][sel] / dt).sum())
            rate, lo, hi = rate_per_hour(fa, ff_samples, dt)
            det = sel & a["detectable"]
            n_f = int(det.sum())
            n_d = int(a["detected"][det].sum())
            dlo, dhi = clopper_pearson(n_d, n_f)
            out.append(
                {
                    "persistence": int(p),
                    "kappa": float(k),
                    "false_alarms": fa,
                    "fault_free_h": ff_samples * dt / SECONDS_PER_HOUR,
                    "false_alarms_per_hour": _num(rate),
                    "fa_per_hour_lo95": _num(lo),
                    "fa_per_hour_hi95": _num(hi),
                    "faults": n_f,
                    "detected": n_d,
                    "detection_rate": n_d / n_f if n_f else None,
                    "detection_lo95": _num(dlo),
                    "detection_hi95": _num(dhi),
                    "delay_median_s": _delays(a["delay_s"][det])["p50"],
                }
            )
    return out


def _smallest_from(kappas: FloatArray, ok: np.ndarray) -> float | None:
    """Smallest kappa from which `ok` holds for every larger kappa (kappas ascending)."""
    if not ok.size or not ok[-1]:
        return None
    bad = np.flatnonzero(~ok)
    return float(kappas[bad[-1] + 1]) if bad.size else float(kappas[0])


def recommend(rows: Sequence[Mapping[str, Any]], target: float) -> dict[str, Any]:
    """Recommended kappa per persistence and overall for the target rate (module docstring)."""
    per: list[dict[str, Any]] = []
    for p in sorted({int(r["persistence"]) for r in rows}):
        rs = sorted((r for r in rows if r["persistence"] == p), key=lambda r: r["kappa"])
        k = np.array([r["kappa"] for r in rs])
        if not rs or rs[0]["fault_free_h"] <= 0:
            per.append({"persistence": p, "kappa": None, "status": "no fault-free evidence"})
            continue

        def col(name: str, rs: list[Mapping[str, Any]] = rs) -> FloatArray:
            return np.array([math.nan if r[name] is None else r[name] for r in rs], dtype=np.float64)

        rate, lo, hi = col("false_alarms_per_hour"), col("fa_per_hour_lo95"), col("fa_per_hour_hi95")
        k_point = _smallest_from(k, rate <= target)
        k_demo = _smallest_from(k, hi <= target)
        k_lo = _smallest_from(k, lo <= target)
        kappa = k_demo if k_demo is not None else k_point
        status = "demonstrated" if k_demo is not None else ("not demonstrated" if k_point is not None else "unresolved")
        at = next((r for r in rs if r["kappa"] == kappa), None) if kappa is not None else None
        per.append(
            {
                "persistence": p,
                "kappa": kappa,
                "status": status,
                "kappa_point": k_point,
                "kappa_interval": [k_lo, k_demo],
                "fault_free_h": rs[0]["fault_free_h"],
                "hours_to_demonstrate": POISSON_ZERO_95 / target,
                "at_kappa": dict(at) if at is not None else None,
            }
        )

    def rank(e: Mapping[str, Any]) -> tuple[float, float, float, float]:
        at = e.get("at_kappa")
        if not at:
            return (math.inf, math.inf, math.inf, math.inf)
        det = at["detection_rate"] if at["detection_rate"] is not None else 0.0
        delay = at["delay_median_s"] if at["delay_median_s"] is not None else math.inf
        demo = 0.0 if e["status"] == "demonstrated" else 1.0
        return (demo, -det, delay, float(e["persistence"]))

    usable = [e for e in per if e.get("at_kappa")]
    best = min(usable, key=rank) if usable else None
    return {"target_false_alarms_per_hour": target, "per_persistence": per, "best": best}


def summarise(
    cols: Mapping[str, Any],
    dt: float,
    target: float,
    mismatch_groups: Sequence[str],
    timing: Mapping[str, Any] | None = None,
) -> dict[str, Any]:
    """The summary of the module docstring as a JSON-able mapping."""
    a = _arrays(cols)
    n_rows = a["run"].size
    run_first = np.unique(a["run"], return_index=True)[1]
    runs = {k: v[run_first] for k, v in a.items()}  # one row per run (run-level columns)
    has_off = bool((~a["ftc"]).any())
    ev_mask = ~a["ftc"] if has_off else np.ones(n_rows, dtype=bool)
    ev = {k: v[ev_mask] for k, v in a.items()}
    rows = detector_table(ev, dt)
    rec = recommend(rows, target)
    out: dict[str, Any] = {
        "runs": int(run_first.size),
        "rows": int(n_rows),
        "detector_evidence": "FTC-off runs" if has_off else "all runs (no FTC-off runs: see docs/campaign.md)",
        "evidence_runs": int(np.unique(ev["run"]).size),
        "fault_free_h": float(runs["fault_free_s"][~runs["ftc"] if has_off else slice(None)].sum() / SECONDS_PER_HOUR),
        "detector": rows,
        "recommendation": rec,
        "timing": dict(timing or {}),
    }
    best = rec["best"]
    at: dict[str, np.ndarray] | None = None
    if best is not None:
        sel = (ev["persistence"] == best["persistence"]) & (ev["kappa"] == best["kappa"])
        at = {k: v[sel] for k, v in ev.items()}
        out["by_fault"] = _by_fault(at)
        out["mismatch"] = {g: _by_level(at, f"mismatch_{g}", dt) for g in mismatch_groups}
    out["rmse_ratio"] = _rmse(runs)
    if "wrong_isolations" in runs:
        out["isolation"] = isolation_summary(runs, dt, mismatch_groups, at)
        if best is not None:  # the detector setting of the by_case position false alarms
            out["isolation"]["position_flag_at"] = {"persistence": best["persistence"], "kappa": best["kappa"]}
    return out


def _names(col: np.ndarray) -> np.ndarray:
    """A string column with nulls (None, or NaN after _arrays) as '' ."""
    return np.array(["" if x is None or (isinstance(x, float) and math.isnan(x)) else str(x) for x in col])


def wrong_isolation_rate(runs: Mapping[str, np.ndarray], mask: np.ndarray, dt: float) -> dict[str, Any]:
    """Wrong isolations per hour of monitored operation over the runs `mask` (module docstring)."""
    k = int(runs["wrong_isolations"][mask].sum())
    samples = int(np.round(runs["monitored_s"][mask] / dt).sum())
    rate, lo, hi = rate_per_hour(k, samples, dt) if samples >= k else (math.nan, math.nan, math.nan)
    return {
        "runs": int(mask.sum()),
        "monitored_h": samples * dt / SECONDS_PER_HOUR,
        "wrong_isolations": k,
        "runs_with_wrong_isolation": int((runs["wrong_isolations"][mask] > 0).sum()),
        "wrong_isolations_per_hour": _num(rate),
        "wi_per_hour_lo95": _num(lo),
        "wi_per_hour_hi95": _num(hi),
    }


def _position_fa(at: Mapping[str, np.ndarray] | None, col: str, value: Any, dt: float) -> dict[str, Any]:
    """Position false alarms per hour at the recommended setting over the evidence rows with col == value."""
    if at is None or col not in at:
        return {}
    m = at[col] == value
    fa = int(at["false_alarms"][m].sum())
    rate, lo, hi = rate_per_hour(fa, int(np.round(at["fault_free_s"][m] / dt).sum()), dt)
    return {"position_false_alarms_per_hour": _num(rate), "fa_per_hour_lo95": _num(lo), "fa_per_hour_hi95": _num(hi)}


def isolation_summary(
    runs: Mapping[str, np.ndarray],
    dt: float,
    mismatch_groups: Sequence[str],
    at: Mapping[str, np.ndarray] | None = None,
) -> dict[str, Any]:
    """The sensor-isolation figures of the module docstring from the one-row-per-run columns `runs`."""
    everything = np.ones(runs["run"].size, dtype=bool)
    out: dict[str, Any] = {"overall": wrong_isolation_rate(runs, everything, dt)}
    if "mismatch_case" in runs:
        cases = [str(c) for c in dict.fromkeys(runs["mismatch_case"].tolist())]  # first-seen order
        out["by_case"] = [
            {
                "case": c,
                **wrong_isolation_rate(runs, runs["mismatch_case"] == c, dt),
                **_position_fa(at, "mismatch_case", c, dt),
            }
            for c in cases
        ]
    out["mismatch"] = {
        g: [
            {"scale": label, "scale_value": x, **wrong_isolation_rate(runs, m, dt)}
            for label, m, x in _levels(runs[f"mismatch_{g}"].astype(np.float64))
        ]
        for g in mismatch_groups
    }
    sensor = _names(runs["fault_sensor"])
    isolated = _names(runs["isolated_sensor"])
    delay = runs["isolation_delay_s"].astype(np.float64)
    classes: list[dict[str, Any]] = []
    pressure = runs["has_fault"] & np.isin(sensor, PRESSURE_SENSORS)
    for cls in dict.fromkeys(runs["fault_class"][pressure].tolist()):
        c = pressure & (runs["fault_class"] == cls)
        n = int(c.sum())
        ok = c & np.isfinite(delay)
        k = int(ok.sum())
        lo, hi = clopper_pearson(k, n)
        d = delay[ok]
        classes.append(
            {
                "fault_class": str(cls),
                "kind": str(runs["fault_kind"][c][0]),
                "sensor": str(sensor[c][0]),
                "runs": n,
                "isolated": k,
                "isolation_rate": k / n if n else None,
                "isolation_lo95": _num(lo),
                "isolation_hi95": _num(hi),
                "first_isolated_faulty": int((isolated[c] == sensor[c]).sum()),
                "delay_s": {**_pct(d, ISOLATION_PERCENTILES), "max": float(d.max()) if d.size else None},
                "wrong_isolations": int(runs["wrong_isolations"][c].sum()),
                "position_flagged_runs": int(runs["own_detected"][c].sum()),
            }
        )
    out["by_pressure_fault"] = classes
    return out


def _by_fault(at: Mapping[str, np.ndarray]) -> list[dict[str, Any]]:
    out = []
    # Position-sensor faults only: a pressure fault is no position-detector episode (scored by its isolation).
    position = at["has_fault"] & (_names(at["fault_sensor"]) == "position") if "fault_sensor" in at else at["has_fault"]
    for cls in np.unique(at["fault_class"][position]):
        c = position & (at["fault_class"] == cls)
        for label, m, _ in _levels(at["fault_magnitude"][c]):
            sel = np.flatnonzero(c)[m]
            det = sel[at["detectable"][sel]]
            n_f = int(det.size)
            missed = int((~at["detected"][det]).sum())
            lo, hi = clopper_pearson(missed, n_f)
            out.append(
                {
                    "fault_class": str(cls),
                    "kind": str(at["fault_kind"][sel[0]]),
                    "magnitude": label,
                    "size_m_median": _num(float(np.nanmedian(at["fault_size_m"][sel]))) if sel.size else None,
                    "runs": int(sel.size),
                    "observed": n_f,
                    "missed": missed,
                    "missed_rate": missed / n_f if n_f else None,
                    "missed_lo95": _num(lo),
                    "missed_hi95": _num(hi),
                    "delay_s": _delays(at["delay_s"][det]),
                }
            )
    return out


def _by_level(at: Mapping[str, np.ndarray], col: str, dt: float) -> list[dict[str, Any]]:
    out = []
    for label, m, x in _levels(at[col].astype(np.float64)):
        fa = int(at["false_alarms"][m].sum())
        ffs = int(np.round(at["fault_free_s"][m] / dt).sum())
        rate, lo, hi = rate_per_hour(fa, ffs, dt)
        det = m & at["detectable"]
        n_f = int(det.sum())
        n_d = int(at["detected"][det].sum())
        out.append(
            {
                "scale": label,
                "scale_value": x,
                "runs": int(m.sum()),
                "false_alarms_per_hour": _num(rate),
                "fa_per_hour_lo95": _num(lo),
                "fa_per_hour_hi95": _num(hi),
                "detection_rate": n_d / n_f if n_f else None,
                "delay_s": _delays(at["delay_s"][det]),
            }
        )
    return out


def _rmse(runs: Mapping[str, np.ndarray]) -> dict[str, Any]:
    faulty = runs["has_fault"]
    out: dict[str, Any] = {"ftc_on": {}, "ftc_off": {}, "paired_off_over_on": {}}
    for cls in np.unique(runs["fault_class"][faulty]):
        c = faulty & (runs["fault_class"] == cls)
        for name, f in (("ftc_on", True), ("ftc_off", False)):
            sel = c & (runs["ftc"] == f)
            if sel.any():
                out[name][str(cls)] = {"runs": int(sel.sum()), **_pct(runs["rmse_ratio"][sel], RATIO_PERCENTILES)}
        on = {
            int(cid): r
            for cid, r in zip(runs["config_id"][c & runs["ftc"]], runs["rmse_ratio"][c & runs["ftc"]], strict=True)
        }
        pairs = [
            r / on[int(cid)]
            for cid, r in zip(runs["config_id"][c & ~runs["ftc"]], runs["rmse_ratio"][c & ~runs["ftc"]], strict=True)
            if int(cid) in on and on[int(cid)] > 0
        ]
        if pairs:
            out["paired_off_over_on"][str(cls)] = {"pairs": len(pairs), **_pct(np.array(pairs), RATIO_PERCENTILES)}
    return out


def _f(x: Any, scale: float = 1.0, digits: int = 3, unit: str = "") -> str:
    if x is None or (isinstance(x, float) and not math.isfinite(x)):
        return "-"
    return f"{x * scale:.{digits}g}{unit}"


def format_summary(s: Mapping[str, Any]) -> str:
    """Markdown summary (what `eha campaign` prints and writes to summary.md)."""
    camp = s.get("campaign") or {}
    partial = camp.get("planned_runs", s["runs"]) != s["runs"]
    lines = [
        *(
            [f"PARTIAL: {s['runs']} of {camp['planned_runs']} planned runs are stored and summarised", ""]
            if partial
            else []
        ),
        f"runs: {s['runs']}  evidence: {s['detector_evidence']} ({s['evidence_runs']} runs, "
        f"{s['fault_free_h']:.3f} h fault-free)",
    ]
    t = s.get("timing") or {}
    if t:
        lines.append(
            f"cost: {t.get('computed', 0)} runs computed, {t.get('cached', 0)} stored; "
            f"{_f(t.get('task_core_s'), digits=4)} core-s in tasks, "
            f"{_f(t.get('runs_per_core_s'), digits=3)} runs per core-second, wall {_f(t.get('wall_s'), digits=4)} s"
        )
    rec = s["recommendation"]
    lines += ["", f"## Recommended threshold (target {rec['target_false_alarms_per_hour']:g} false alarms / h)", ""]
    lines.append(
        "| N | kappa (mm) | status | kappa interval (mm) | FA/h [95 %] | detection [95 %] | median delay (ms) |"
    )
    lines.append("|---|---|---|---|---|---|---|")
    for e in rec["per_persistence"]:
        at = e.get("at_kappa") or {}
        iv = e.get("kappa_interval") or [None, None]
        best = " **best**" if rec["best"] is not None and e["persistence"] == rec["best"]["persistence"] else ""
        lines.append(
            f"| {e['persistence']}{best} | {_f(e.get('kappa'), 1e3, 4)} | {e['status']} | "
            f"{_f(iv[0], 1e3, 4)} .. {_f(iv[1], 1e3, 4)} | "
            f"{_f(at.get('false_alarms_per_hour'))} "
            f"[{_f(at.get('fa_per_hour_lo95'))}, {_f(at.get('fa_per_hour_hi95'))}] | "
            f"{_f(at.get('detection_rate'))} [{_f(at.get('detection_lo95'))}, {_f(at.get('detection_hi95'))}] | "
            f"{_f(at.get('delay_median_s'), 1e3)} |"
        )
    if "by_fault" in s:
        lines += ["", "## Detection per fault class and size (recommended setting)", ""]
        lines.append(
            "| class | magnitude | size (mm, median) | runs | missed [95 %] | delay p50 / p90 / p99 / max (ms) |"
        )
        lines.append("|---|---|---|---|---|---|")
        for r in s["by_fault"]:
            d = r["delay_s"]
            lines.append(
                f"| {r['fault_class']} ({r['kind']}) | {r['magnitude']} | {_f(r['size_m_median'], 1e3)} | "
                f"{r['observed']} | "
                f"{r['missed']} = {_f(r['missed_rate'])} [{_f(r['missed_lo95'])}, {_f(r['missed_hi95'])}] | "
                f"{_f(d['p50'], 1e3)} / {_f(d['p90'], 1e3)} / {_f(d['p99'], 1e3)} / {_f(d['max'], 1e3)} |"
            )
    for g, rows in (s.get("mismatch") or {}).items():
        lines += ["", f"## Sensitivity to mismatch '{g}' (recommended setting)", ""]
        lines.append("| scale | runs | FA/h [95 %] | detection | delay p50 / p90 (ms) |")
        lines.append("|---|---|---|---|---|")
        for r in rows:
            lines.append(
                f"| {r['scale']} | {r['runs']} | {_f(r['false_alarms_per_hour'])} [{_f(r['fa_per_hour_lo95'])}, "
                f"{_f(r['fa_per_hour_hi95'])}] | {_f(r['detection_rate'])} | "
                f"{_f(r['delay_s']['p50'], 1e3)} / {_f(r['delay_s']['p90'], 1e3)} |"
            )
    if "isolation" in s:
        lines += format_isolation(s["isolation"])
    rr = s["rmse_ratio"]
    lines += ["", "## RMSE ratio after / before the onset (true position)", ""]
    lines.append("| class | FTC | runs | p5 | p25 | p50 | p75 | p95 |")
    lines.append("|---|---|---|---|---|---|---|---|")
    for name, label in (("ftc_on", "on"), ("ftc_off", "off"), ("paired_off_over_on", "off / on (paired)")):
        for cls, r in rr[name].items():
            n = r.get("runs", r.get("pairs"))
            qs = " | ".join(_f(r[f"p{q:g}"]) for q in RATIO_PERCENTILES)
            lines.append(f"| {cls} | {label} | {n} | {qs} |")
    return "\n".join(lines) + "\n"


def _wi(r: Mapping[str, Any]) -> str:
    return f"{_f(r['wrong_isolations_per_hour'])} [{_f(r['wi_per_hour_lo95'])}, {_f(r['wi_per_hour_hi95'])}]"


def format_isolation(iso: Mapping[str, Any]) -> list[str]:
    """The markdown tables of the `isolation` summary entry."""
    o = iso["overall"]
    lines = [
        "",
        "## Sensor isolation (every run)",
        "",
        f"wrong isolations: {o['wrong_isolations']} in {o['runs']} runs ({o['runs_with_wrong_isolation']} runs with "
        f"one or more), {o['monitored_h']:.3f} h monitored: {_wi(o)} per hour [95 %]",
    ]
    if iso.get("by_case"):
        at = iso.get("position_flag_at")
        where = f" (kappa {at['kappa'] * 1e3:.4g} mm, N = {at['persistence']})" if at else ""
        lines += ["", "### Wrong isolations per mismatch case", ""]
        lines.append(
            f"| case | runs | monitored (h) | wrong isolations (runs) | WI/h [95 %] | position FA/h [95 %]{where} |"
        )
        lines.append("|---|---|---|---|---|---|")
        for r in iso["by_case"]:
            fa = (
                f"{_f(r['position_false_alarms_per_hour'])} [{_f(r['fa_per_hour_lo95'])}, {_f(r['fa_per_hour_hi95'])}]"
                if "position_false_alarms_per_hour" in r
                else "-"
            )
            lines.append(
                f"| {r['case']} | {r['runs']} | {r['monitored_h']:.3f} | {r['wrong_isolations']} "
                f"({r['runs_with_wrong_isolation']}) | {_wi(r)} | {fa} |"
            )
    for g, rows in (iso.get("mismatch") or {}).items():
        lines += ["", f"### Wrong isolations against mismatch '{g}'", ""]
        lines.append("| scale | runs | monitored (h) | wrong isolations (runs) | WI/h [95 %] |")
        lines.append("|---|---|---|---|---|")
        for r in rows:
            lines.append(
                f"| {r['scale']} | {r['runs']} | {r['monitored_h']:.3f} | {r['wrong_isolations']} "
                f"({r['runs_with_wrong_isolation']}) | {_wi(r)} |"
            )
    if iso.get("by_pressure_fault"):
        lines += ["", "### Isolation per pressure-sensor fault class", ""]
        lines.append(
            "| class | sensor (kind) | runs | isolated [95 %] | first isolated = faulty | delay p50 / p90 / max (ms) "
            "| wrong isolations | position flag raised (runs) |"
        )
        lines.append("|---|---|---|---|---|---|---|---|")
        for r in iso["by_pressure_fault"]:
            d = r["delay_s"]
            lines.append(
                f"| {r['fault_class']} | {r['sensor']} ({r['kind']}) | {r['runs']} | {r['isolated']} = "
                f"{_f(r['isolation_rate'])} [{_f(r['isolation_lo95'])}, {_f(r['isolation_hi95'])}] | "
                f"{r['first_isolated_faulty']} | {_f(d['p50'], 1e3)} / {_f(d['p90'], 1e3)} / {_f(d['max'], 1e3)} | "
                f"{r['wrong_isolations']} | {r['position_flagged_runs']} |"
            )
    return lines


def recommended_params_yaml(s: Mapping[str, Any], source: str) -> str:
    """The recommended detector as an observer params file (like `eha tune`)."""
    rec = s["recommendation"]
    best = rec["best"]
    if best is None:
        return f"# eha campaign: no recommendation from {source}: no fault-free evidence below the target rate\n"
    at = best["at_kappa"]
    iv = best["kappa_interval"]
    return (
        f"# eha campaign: recommended fault detector from {source} ({s['evidence_runs']} runs, "
        f"{s['fault_free_h']:.3f} h fault-free)\n"
        f"# target {rec['target_false_alarms_per_hour']:g} false alarms / h: {best['status']}; "
        f"kappa interval {_f(iv[0], 1e3, 4)} .. {_f(iv[1], 1e3, 4)} mm; at this kappa "
        f"{_f(at['false_alarms_per_hour'])} / h [{_f(at['fa_per_hour_lo95'])}, {_f(at['fa_per_hour_hi95'])}], "
        f"detection {_f(at['detection_rate'])}.\n"
        "# Use: --params-file this file.\n"
        "/**:\n"
        "  ros__parameters:\n"
        "    detector:\n"
        f"      kappa: {best['kappa']:.6g}\n"
        f"      persistence: {best['persistence']}\n"
    )
