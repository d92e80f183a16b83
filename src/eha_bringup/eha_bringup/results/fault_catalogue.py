"""The fault catalogue: every fault kind of the injector on the position sensor and five kinds on each pressure
sensor, FTC on, with bounds.

Scenario: config/scenarios/catalogue/sensor_faults.yaml (one variant per kind and sensor, the fault-free `none`, and
a pressure fault followed by a position fault).
Each variant runs in-process (`closed_loop.run_inprocess`, the cores the nodes call, same numbers) or
through the ROS graph (`graph_run.run_graph`, then the series are read back from the bag), and is judged
on the same RunSeries:

    detection      flag delay   = first flagged sample at or after the onset - onset (observer, seed Section 4.2)
                   switch delay = first sample at or after the onset whose feedback is not the sensor reading
                                  (the FTC switch left the sensor: flag, non-finite/implausible or missing sensor;
                                  a reading the plant published but the bag lacks is no evidence either way)
    false alarms   flag rising edges before the onset; switches away from the sensor before the onset
    tracking       RMSE of r - x (TRUE position) before (from 2 s) and after the onset, max |r - x| after it
    isolation      the first sensor the observer isolated, its delay after the first fault's start, and the
                   isolations of sensors without a fault then (eha_bringup.scenario.metrics.isolation_figures);
                   for a pressure fault also max |x^ - x| (position estimate) after its start

Bounds (docs/faults.md explains them): the fault is detected (flag or switch) and the switch leaves the
sensor within `MAX_SWITCH_DELAY_S`; no false alarm before the onset; after the onset
max |r - x| <= KAPPA + TRACKING_MARGIN (a drift that stays below the threshold kappa can bias the loop by up to
kappa before it is flagged; the margin is the normal tracking error of this trajectory) and
RMSE <= MAX_RMSE_AFTER_M. `none` must stay within the same tracking bound with no alarm. Every row: no wrong
isolation, and the first sensor isolated is the faulty one (none for `none`). A pressure fault: isolated within
MAX_ISOLATION_DELAY_S (a drift within MAX_SWITCH_DELAY_S: it grows from zero), no position flag and no switch,
position estimate error after its start <= MAX_ESTIMATE_ERROR_M.
"""

from __future__ import annotations

import math
import tempfile
from collections.abc import Callable, Mapping, Sequence
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np

from eha_bringup.scenario.definition import Scenario, load_scenario, scenarios_dir
from eha_bringup.scenario.metrics import RunSeries, compute_metrics, rising_edges

CATALOGUE = "catalogue/sensor_faults"  # under config/scenarios
KAPPA = 0.03  # m, detector threshold (config/observer.yaml, seed Section 5.1.3)
TRACKING_MARGIN = 0.010  # m, normal tracking error of the catalogue's sine (max |r - x| without fault: ~7 mm)
MAX_ERROR_AFTER_M = KAPPA + TRACKING_MARGIN
MAX_RMSE_AFTER_M = 0.010  # m
MAX_SWITCH_DELAY_S = 1.0  # s: the slowest kinds (drift, stuck) need the piston to move kappa away
MAX_ISOLATION_DELAY_S = 0.1  # s: a pressure-sensor fault (gain, step, stuck, dropout) isolated within this
MAX_ESTIMATE_ERROR_M = 0.005  # m: position estimate error after a pressure-sensor fault
PRESSURE_SENSORS = ("p1", "p_head", "p_rod")


def catalogue_path() -> Path:
    return scenarios_dir() / f"{CATALOGUE}.yaml"


def load_catalogue(path: Path | None = None) -> Scenario:
    return load_scenario(str(path or catalogue_path()))


@dataclass(frozen=True)
class CatalogueRow:
    """Figures of one fault kind (SI units; NaN where not applicable)."""

    variant: str
    fault: str  # human-readable kind and magnitude
    sensor: str  # the sensor of the first fault ("-" for none)
    onset_s: float
    detected_by: str  # "flag", "switch", "flag+switch" or "-"
    flag_delay_s: float
    switch_delay_s: float
    false_alarms: int  # flag rising edges before the onset
    switches_before_onset: int  # feedback left the sensor before the onset
    rmse_before_m: float
    rmse_after_m: float
    max_error_after_m: float
    max_error_m: float  # over the whole run after the 2 s transient
    isolated_sensor: str | None  # first sensor the observer isolated
    isolation_delay_s: float  # first isolation of the first fault's sensor - the fault's start
    wrong_isolations: int
    estimate_error_max_after_m: float  # max |x^ - x| after the first fault's start
    ok: bool
    why: str  # the failed bound(s), "" when ok

    def as_dict(self) -> dict[str, Any]:
        return {k: (None if isinstance(v, float) and math.isnan(v) else v) for k, v in asdict(self).items()}


def _describe_one(values: Mapping[str, Any], n: str) -> str:
    kind = str(values[f"faults.{n}.kind"])
    sensor = str(values.get(f"faults.{n}.sensor", "position"))
    pa = sensor != "position"

    def mag(key: str) -> str:  # in the sensor's unit: m, or bar for a pressure
        v = float(values[f"faults.{n}.{key}"])
        return f"{v / 1e5:g} bar" if pa else f"{v:g} m"

    start, end = float(values[f"faults.{n}.start"]), float(values.get(f"faults.{n}.end", math.inf))
    window = f" for {end - start:g} s" if math.isfinite(end) else ""
    extra = {
        "step": lambda: f"+{mag('value')}",
        "ramp": lambda: f"{mag('rate')}/s",
        "sine": lambda: f"{mag('amplitude')} at {values[f'faults.{n}.frequency']:g} Hz",
        "gain": lambda: f"x {values[f'faults.{n}.value']:g}",
        "noise": lambda: f"std {mag('std')}",
        "nonfinite": lambda: str(values.get(f"faults.{n}.replacement", "nan")),
    }.get(kind, lambda: "")()
    where = f"{sensor} " if pa or len(values.get("faults.names") or []) > 1 else ""
    return f"{where}{kind} {extra}{window}".strip().replace("  ", " ")


def _describe(values: Mapping[str, Any]) -> str:
    names = list(values.get("faults.names") or [])
    if not names:
        return "none"
    parts = [_describe_one(values, n) for n in names]
    if len(names) == 1:
        return parts[0]
    starts = [float(values[f"faults.{n}.start"]) for n in names]
    return ", then ".join(
        f"{p} at +{st - min(starts):g} s" if st > min(starts) else p for p, st in zip(parts, starts, strict=True)
    )


def shifted_overrides(scenario: Scenario, variant: str, onset: float | None) -> dict[str, dict[str, Any]]:
    """plant_sim overrides moving the variant's faults so that the first starts at `onset` (s), the others keeping
    their delays after it; {} for None."""
    if onset is None:
        return {}
    values = scenario.node_params(variant)["plant_sim"]
    out: dict[str, Any] = {}
    names = list(values.get("faults.names") or [])
    if not names:
        return {}
    shift = float(onset) - min(float(values[f"faults.{n}.start"]) for n in names)
    for n in names:
        start = float(values[f"faults.{n}.start"])
        end = float(values.get(f"faults.{n}.end", math.inf))
        out[f"faults.{n}.start"] = start + shift
        if math.isfinite(end):
            out[f"faults.{n}.end"] = end + shift
    return {"plant_sim": out} if out else {}


def judge(variant: str, fault: str, series: RunSeries, first_kind: str = "") -> CatalogueRow:
    """The catalogue's figures and bounds of one run (module docstring); first_kind = the injector kind of the
    earliest fault ('ramp': a drift, whose isolation bound is the switch's)."""
    m = compute_metrics(series)
    t = series.t
    onset = m.fault_onset_s
    has_fault = not math.isnan(onset)
    before = t < onset if has_fault else np.ones(t.size, dtype=bool)
    after = t >= onset if has_fault else np.zeros(t.size, dtype=bool)
    on_sensor = np.isfinite(series.sensor) & (series.feedback == series.sensor)
    # A reading the plant published (its injected value is finite) but the bag lacks was lost on the way to the
    # recorder (best-effort sensor topic): no evidence either way, not a switch.
    unknown = ~np.isfinite(series.sensor) & np.isfinite(series.injected_fault)
    off_sensor = ~on_sensor & ~unknown
    left = np.flatnonzero(off_sensor & after)
    switch_delay = float(t[left[0]] - onset) if left.size else math.nan
    switches_before = rising_edges(off_sensor[before])
    flag_delay = m.detection_delay_s
    by = [name for name, d in (("flag", flag_delay), ("switch", switch_delay)) if not math.isnan(d)]
    problems: list[str] = []
    if has_fault and not (switch_delay <= MAX_SWITCH_DELAY_S):
        problems.append(f"switch delay {switch_delay:.3f} s > {MAX_SWITCH_DELAY_S:g} s (or never)")
    if m.false_alarms_before_fault or switches_before:
        problems.append(f"{m.false_alarms_before_fault} false alarm(s), {switches_before} early switch(es)")
    max_after = m.max_error_after_fault_m if has_fault else m.max_error_m
    if not max_after <= MAX_ERROR_AFTER_M:
        problems.append(f"max |r - x| {max_after * 1e3:.1f} mm > {MAX_ERROR_AFTER_M * 1e3:.0f} mm")
    if has_fault and not m.rmse_after_fault_m <= MAX_RMSE_AFTER_M:
        problems.append(f"RMSE after {m.rmse_after_fault_m * 1e3:.1f} mm > {MAX_RMSE_AFTER_M * 1e3:.0f} mm")
    first = min(series.fault_windows, key=lambda w: w[1]) if series.fault_windows else None
    sensor = first[0] if first is not None else "-"
    est_err = math.nan
    if first is not None:
        late = (t >= first[1]) & np.isfinite(series.estimate)
        est_err = float(np.max(np.abs(series.estimate - series.position)[late])) if late.any() else math.nan
    if series.isolated is not None:
        problems += _isolation_problems(m, first, est_err, first_kind == "ramp")
    return CatalogueRow(
        variant=variant,
        fault=fault,
        sensor=sensor,
        onset_s=onset if has_fault or first is None else first[1],  # a pressure fault: its start
        detected_by="+".join(by) if by else "-",
        flag_delay_s=flag_delay,
        switch_delay_s=switch_delay,
        false_alarms=m.false_alarms_before_fault,
        switches_before_onset=switches_before,
        rmse_before_m=m.rmse_before_fault_m,
        rmse_after_m=m.rmse_after_fault_m,
        max_error_after_m=m.max_error_after_fault_m,
        max_error_m=m.max_error_m,
        isolated_sensor=m.isolated_sensor,
        isolation_delay_s=m.isolation_delay_s,
        wrong_isolations=m.wrong_isolations,
        estimate_error_max_after_m=est_err,
        ok=not problems,
        why="; ".join(problems),
    )


def _isolation_problems(m: Any, first: tuple[str, float, float] | None, est_err: float, drift: bool) -> list[str]:
    """The isolation bounds of the module docstring (first = the earliest fault window, None without fault)."""
    out: list[str] = []
    if m.wrong_isolations:
        out.append(f"{m.wrong_isolations} wrong isolation(s)")
    want = first[0] if first is not None else None
    if m.isolated_sensor != want:
        out.append(f"first isolated {m.isolated_sensor or 'none'}, faulty {want or 'none'}")
    if first is not None and first[0] in PRESSURE_SENSORS:
        kind_bound = MAX_SWITCH_DELAY_S if drift else MAX_ISOLATION_DELAY_S
        if not m.isolation_delay_s <= kind_bound:
            out.append(f"isolation delay {m.isolation_delay_s:.3f} s > {kind_bound:g} s (or never)")
        if not est_err <= MAX_ESTIMATE_ERROR_M:
            out.append(f"position estimate error {est_err * 1e3:.1f} mm > {MAX_ESTIMATE_ERROR_M * 1e3:.0f} mm")
    return out


def run_catalogue(
    variants: Sequence[str] | None = None,
    *,
    duration: float | None = None,
    onset: float | None = None,
    graph: bool = False,
    bags: Path | None = None,
    scenario: Scenario | None = None,
    progress: Callable[[str], None] | None = None,
    jobs: int = 1,
) -> list[CatalogueRow]:
    """Run the catalogue (all variants by default), in-process or through the graph (bags under `bags`).

    jobs > 1 (in-process only) runs that many variants at once in worker processes; each variant is an
    independent seeded run, so the rows are the same as one after the other."""
    sc = scenario or load_catalogue()
    names = list(variants or sc.variant_names())
    unknown = [v for v in names if v not in sc.variant_names()]
    if unknown:
        from eha_bringup.errors import CommandError

        raise CommandError(f"no catalogue variant(s) {unknown}; variants: {', '.join(sc.variant_names())}")
    if jobs > 1 and not graph:
        from concurrent.futures import ProcessPoolExecutor

        with ProcessPoolExecutor(max_workers=jobs) as pool:
            futures = [pool.submit(_row_inprocess, str(sc.path), v, duration, onset) for v in names]
            out = []
            for v, f in zip(names, futures, strict=True):
                out.append(f.result())
                if progress is not None:
                    progress(v)
        return out
    rows = []
    with tempfile.TemporaryDirectory(prefix="eha-faults-") as tmp:
        bag_root = bags or Path(tmp)
        for v in names:
            if progress is not None:
                progress(v)
            ov = shifted_overrides(sc, v, onset)
            values = {**sc.node_params(v)["plant_sim"], **ov.get("plant_sim", {})}
            fault = _describe(values)
            rows.append(judge(v, fault, _series(sc, v, ov, duration, graph, bag_root), _first_kind(values)))
    return rows


def _row_inprocess(path: str, variant: str, duration: float | None, onset: float | None) -> CatalogueRow:
    """One in-process catalogue row (the worker of run_catalogue's jobs > 1)."""
    from eha_bringup.scenario.closed_loop import run_inprocess

    sc = load_scenario(path)
    ov = shifted_overrides(sc, variant, onset)
    values = {**sc.node_params(variant)["plant_sim"], **ov.get("plant_sim", {})}
    series = run_inprocess(sc, variant, duration=duration, overrides=ov).series()
    return judge(variant, _describe(values), series, _first_kind(values))


def _first_kind(values: Mapping[str, Any]) -> str:
    names = list(values.get("faults.names") or [])
    if not names:
        return ""
    n = min(names, key=lambda n: float(values[f"faults.{n}.start"]))
    return str(values[f"faults.{n}.kind"])


def _series(
    sc: Scenario, variant: str, ov: Mapping[str, Mapping[str, Any]], duration: float | None, graph: bool, root: Path
) -> RunSeries:
    if not graph:
        from eha_bringup.scenario.closed_loop import run_inprocess

        return run_inprocess(sc, variant, duration=duration, overrides=ov).series()
    from eha_bringup.errors import CommandError
    from eha_bringup.graph.run import run_graph
    from eha_bringup.results.report import read_run

    bag = root / f"{sc.name}__{variant}"
    res = run_graph(sc, variant, bag, duration=duration, overrides=ov)
    if not res.ok:
        raise CommandError(
            f"graph run of '{variant}' failed (dead node {res.dead_node}, stalled {res.stalled}); logs in "
            f"{bag.parent / ('.' + bag.name + '.logs')}"
        )
    return read_run(bag).series


def _ms(x: float) -> str:
    return "—" if math.isnan(x) else f"{x * 1e3:.0f}"


def _mm(x: float) -> str:
    return "—" if math.isnan(x) else f"{x * 1e3:.1f}"


def render(rows: Sequence[CatalogueRow], command: str) -> str:
    """Markdown table of the rows (what `eha faults` writes between the markers of docs/faults.md)."""
    lines = [
        f"Produced by `{command}` (kappa = {KAPPA * 1e3:.0f} mm; bounds: switch within "
        f"{MAX_SWITCH_DELAY_S:g} s, no false alarm, max |r − x| after the onset ≤ {MAX_ERROR_AFTER_M * 1e3:.0f} mm, "
        f"RMSE after ≤ {MAX_RMSE_AFTER_M * 1e3:.0f} mm; the faulty sensor isolated first, no wrong isolation; "
        f"pressure faults isolated within {MAX_ISOLATION_DELAY_S * 1e3:.0f} ms (drift {MAX_SWITCH_DELAY_S:g} s), "
        f"no position flag, |x̂ − x| after ≤ {MAX_ESTIMATE_ERROR_M * 1e3:.0f} mm).",
        "",
        "| fault | sensor, kind, magnitude | onset s | detected by | flag delay ms | switch delay ms | false alarms "
        "(flag / switch) | isolated sensor | isolation delay ms | wrong isolations | RMSE before mm | RMSE after mm "
        "| max \\|r − x\\| after mm | max \\|x̂ − x\\| after mm | bounds |",
        "|---|---|---:|---|---:|---:|---:|---|---:|---:|---:|---:|---:|---:|---|",
    ]
    for r in rows:
        onset = "—" if math.isnan(r.onset_s) else f"{r.onset_s:.3f}"
        verdict = "met" if r.ok else f"**not met**: {r.why}"
        lines.append(
            f"| `{r.variant}` | {r.fault} | {onset} | {r.detected_by} | {_ms(r.flag_delay_s)} | "
            f"{_ms(r.switch_delay_s)} | {r.false_alarms} / {r.switches_before_onset} | {r.isolated_sensor or '—'} | "
            f"{_ms(r.isolation_delay_s)} | {r.wrong_isolations} | {_mm(r.rmse_before_m)} | "
            f"{_mm(r.rmse_after_m)} | {_mm(r.max_error_after_m)} | {_mm(r.estimate_error_max_after_m)} | {verdict} |"
        )
    return "\n".join(lines) + "\n"
