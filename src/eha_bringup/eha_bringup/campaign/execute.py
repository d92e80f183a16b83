"""Campaign execution: one run = one Dask task (simulate, evaluate, return a small record); the client stores it.

Worker side (`run_task`, a pure function of the task mapping):

1. `simulate(params, duration)` — the run executor: the fused compiled closed loop (eha_bringup.scenario.fused),
   bit-identical to the step-by-step runner eha_bringup.scenario.closed_loop (the ROS graph's twin), which
   runs what the fused loop does not reproduce.
2. Evidence from the run's own d^s series (labels from the spec, not guessed): fault-free samples are the
   observer's estimates after its start-up calibration and before the fault onset (after its end + 0.5 s for a
   fault that ends); the fault episode is [onset, end of run) (or until end + 0.5 s).
3. The detector sweep: `eha tune`'s vectorised evaluator (eha_bringup.tuning.sweep.DetectorEvaluator) for every
   persistence and every kappa at once, on that one d^s series: false alarms (rising edges inside the fault-
   free samples), flagged fault-free samples and the first flag after the onset (delay). A 50-kappa sweep
   costs one run.
4. Run metrics (eha_bringup.scenario.metrics.compute_metrics): RMSE before / after the onset against the true
   position, their ratio, end-stop contact, control effort, the run's own detector figures, and the observer's
   sensor isolation (isolated_sensor, isolation_delay_s, wrong_isolations: the figures `eha run` prints) with
   its exposure `monitored_s` (the observer's calibrated samples).

A pressure-sensor fault (sensor p1 / p_head / p_rod) leaves the position sensor healthy: for the position
detector its whole calibrated run is fault-free evidence (a position flag during it is a false alarm) and it
has no detection episode; it is scored by its isolation.

With FTC off the switch always forwards the sensor, so the trajectory and d^s do not depend on the detector
and the sweep is exact for every kappa. With FTC on the feedback switches at the run's own flag; the sweep's
figures for another kappa then describe that kappa's flag on this run's d^s (exact up to the run's own first
flag). The summary takes detector statistics from FTC-off runs when the campaign has them (docs/campaign.md).

Client side (`execute`): a Dask client (a LocalCluster of one single-threaded worker process per core, or
an existing scheduler), one task per run not yet in the store, `retries` per task (a task whose worker dies
is re-run elsewhere by the scheduler in any case), results written to the store as they complete, so an
interrupted campaign resumes and a re-run of the same spec computes nothing.
"""

from __future__ import annotations

import math
import os
import time
from collections.abc import Callable, Mapping, Sequence
from dataclasses import dataclass
from typing import Any

import numpy as np
import numpy.typing as npt

from eha_bringup.campaign.errors import CampaignError, RunFailedError
from eha_bringup.campaign.plan import Run
from eha_bringup.campaign.store import ResultStore

FloatArray = npt.NDArray[np.float64]
BoolArray = npt.NDArray[np.bool_]
SETTLE_S = 0.5  # s after a fault ends that are not fault-free evidence (eha tune's default)


@dataclass(frozen=True)
class RunTrace:
    """What the evaluation needs of one closed-loop run; arrays (n,)."""

    t: FloatArray  # s
    d: FloatArray  # d^s, m (NaN where the observer gave no estimate)
    calibrating: BoolArray  # observer start-up calibration (d^s pinned at 0)
    flag: BoolArray  # the run's own detector flag
    series: Any  # eha_bringup.scenario.metrics.RunSeries
    runner: str  # 'fused' | 'stepwise' (the same numbers; recorded with the timing only)


def simulate(params: Mapping[str, Mapping[str, Any]], duration: float) -> RunTrace:
    """The run executor: one closed-loop run of `duration` s with the nodes' flat parameters.

    The fused compiled loop (eha_bringup.scenario.fused, bit-identical to the step-by-step runner); a run it
    does not reproduce (UnsupportedByFusedError names why) goes through the step-by-step ClosedLoop."""
    from eha_bringup.scenario.closed_loop import ClosedLoop
    from eha_bringup.scenario.fused import FusedLoop, UnsupportedByFusedError

    try:
        fused: FusedLoop | None = FusedLoop(params)
    except UnsupportedByFusedError:
        fused = None
    if fused is not None:
        loop = fused.loop
        log = fused.run(duration)
    else:
        loop = ClosedLoop(params)
        log = loop.run(duration)
    d = log.estimate[:, 5]
    processed = np.isfinite(log.estimate[:, 1])
    cal_steps = loop.observer.config.calibration_steps
    calibrating = np.zeros(d.shape, dtype=np.bool_)
    for a, b in _runs(processed):
        calibrating[a : min(a + cal_steps, b)] = True  # the start-up calibration of each stream
    return RunTrace(log.t, d, calibrating, log.flag, log.series(), "fused" if fused is not None else "stepwise")


def _runs(mask: BoolArray) -> list[tuple[int, int]]:
    if mask.size == 0:
        return []
    e = np.diff(np.concatenate([[0], mask.astype(np.int8), [0]]))
    return list(zip(np.flatnonzero(e == 1).tolist(), np.flatnonzero(e == -1).tolist(), strict=True))


def _num(x: float) -> float | None:
    return None if not math.isfinite(x) else float(x)


def evaluate(trace: RunTrace, ev: Mapping[str, Any], fault: Mapping[str, Any]) -> dict[str, Any]:
    """Sweep and metrics of one run (module docstring, steps 2-4); JSON-able record."""
    from eha_bringup.scenario.metrics import compute_metrics
    from eha_bringup.tuning.sweep import DetectorEvaluator, FaultEpisode, Labels, Replay
    from eha_observer.config import DetectorConfig

    t, d = trace.t, trace.d
    n = t.size
    dt = float(t[1] - t[0]) if n > 1 else 1e-3
    processed = np.isfinite(d)
    rep = Replay(d, trace.series.estimate, processed, trace.calibrating, tuple(_runs(processed)))
    onset_s = float(fault["onset_s"])
    end_s = float(fault["end_s"])
    has_fault = fault["kind"] != "none" and onset_s < t[-1] + dt / 2
    # A pressure-sensor fault leaves the position sensor healthy: for the position detector every calibrated
    # sample of such a run is fault-free (a position flag there is a false alarm), and it has no episode.
    position_fault = has_fault and str(fault.get("sensor") or "position") == "position"
    onset = int(np.searchsorted(t, onset_s - dt / 2)) if position_fault else n
    stop = int(np.searchsorted(t, end_s - dt / 2)) if math.isfinite(end_s) else n
    detect_stop = min(int(np.searchsorted(t, end_s + SETTLE_S - dt / 2)), n) if math.isfinite(end_s) else n
    ff = rep.evaluable & (np.arange(n) < onset)
    if position_fault and math.isfinite(end_s):
        ff |= rep.evaluable & (np.arange(n) >= detect_stop)
    episodes: tuple[FaultEpisode, ...] = ()
    injected = trace.series.injected_fault
    size = math.nan  # m: peak |injected fault| of the position reading (a pressure fault has no size in m)
    if position_fault:
        seg = np.abs(injected[onset:stop])
        size = float(np.nanmax(seg)) if np.isfinite(seg).any() else math.nan
        if rep.evaluable[onset:detect_stop].any():
            episodes = (FaultEpisode(onset, stop, detect_stop, onset_s, end_s, size, "truth"),)
    labels = Labels(ff, episodes, "truth", float(ff.sum()) * dt)
    kappas = np.asarray(ev["kappas"], dtype=np.float64)
    sweep: dict[str, list[list[Any]]] = {"false_alarms": [], "flagged_ff": [], "delay_s": []}
    bounds = []
    for p in ev["persistence"]:
        de = DetectorEvaluator(rep, labels, DetectorConfig(persistence=int(p)))
        fig = de.evaluate(kappas)
        sweep["false_alarms"].append(fig.false_alarms.tolist())
        sweep["flagged_ff"].append(fig.flagged_ff.tolist())
        if episodes:
            first = fig.first_flag[:, 0]
            sweep["delay_s"].append([_num(f * dt) if f >= 0 else None for f in first.tolist()])
        else:
            sweep["delay_s"].append([None] * kappas.size)
        bounds.append(_num(de.bound))
    m = compute_metrics(trace.series, transient_s=float(ev["transient_s"]), onset=onset_s if has_fault else None)
    own = np.flatnonzero(trace.flag)
    metrics = {
        "rmse_before_m": _num(m.rmse_before_fault_m),
        "rmse_after_m": _num(m.rmse_after_fault_m),
        "rmse_ratio": _num(m.rmse_ratio_after_before),
        "max_error_after_m": _num(m.max_error_after_fault_m),
        "estimate_error_max_after_m": _num(m.estimate_error_max_after_fault_m),
        "control_effort_rms_v": _num(m.control_effort_rms_v),
        "hit_end_stop": bool(m.hit_end_stop),
        "own_detected": bool(m.detected),
        "own_delay_s": _num(m.detection_delay_s),
        "own_false_alarms": int(m.false_alarms_before_fault),
        "own_first_flag_s": float(t[own[0]]) if own.size else None,
        # The observer's sensor isolation over the whole run (scenario.metrics.isolation_figures, as `eha run`).
        "isolated_sensor": m.isolated_sensor,
        "isolation_delay_s": _num(m.isolation_delay_s),
        "wrong_isolations": int(m.wrong_isolations),
    }
    return {
        "has_fault": bool(has_fault),
        "fault_size_m": _num(size),
        "fault_free_s": labels.fault_free_s,
        "monitored_s": float(rep.evaluable.sum()) * dt,  # observer calibrated: the wrong isolations' exposure
        "detectable": bool(episodes),
        "bound_m": bounds,
        "metrics": metrics,
        "sweep": sweep,
        "samples": int(n),
    }


def run_task(task: Mapping[str, Any]) -> dict[str, Any]:
    """The Dask task of one run (worker side): simulate, evaluate, time it."""
    start, cpu0 = time.perf_counter(), time.process_time()
    trace = simulate(task["params"], float(task["duration"]))
    sim_s = time.perf_counter() - start
    record = evaluate(trace, task["evaluation"], task["fault"])
    # Wall time grows with the load of the machine; the task's CPU time is its cost on one core.
    record["timing"] = {
        "simulate_s": sim_s,
        "total_s": time.perf_counter() - start,
        "cpu_s": time.process_time() - cpu0,
        "pid": os.getpid(),
        "runner": trace.runner,
    }
    return record


@dataclass
class ExecutionReport:
    planned: int
    cached: int
    computed: int
    wall_s: float
    workers: int
    scheduler: str


def default_workers() -> int:
    return max(1, len(os.sched_getaffinity(0)) if hasattr(os, "sched_getaffinity") else (os.cpu_count() or 1))


def execute(
    runs: Sequence[Run],
    store: ResultStore,
    *,
    scheduler: str | None = None,
    workers: int | None = None,
    retries: int = 2,
    progress: bool = True,
    on_result: Callable[[Run], None] | None = None,
) -> ExecutionReport:
    """Compute every run missing from `store` on Dask (module docstring); returns what was done."""
    start = time.perf_counter()
    # Submitted in key order, a pseudo-random permutation of the plan: the runs stored at any moment are a
    # random sample of the campaign, so an interrupted campaign's summary (--stored-only) is not biased
    # towards the first fault class of the spec.
    todo = sorted((r for r in runs if not store.has(r.key)), key=lambda r: r.key)
    cached = len(runs) - len(todo)
    if not todo:
        return ExecutionReport(len(runs), cached, 0, time.perf_counter() - start, 0, scheduler or "none")
    try:
        from distributed import Client, LocalCluster, as_completed
    except ImportError as exc:  # pragma: no cover - a dependency of the project
        raise CampaignError(f"dask distributed is not installed ({exc}); run ./scripts/setup.sh") from None
    cluster = None
    if scheduler is None:
        n = workers or default_workers()
        cluster = LocalCluster(
            n_workers=n, threads_per_worker=1, processes=True, dashboard_address=None, silence_logs=40
        )
        client = Client(cluster)
    else:
        try:
            client = Client(scheduler, timeout=30)
        except OSError as exc:
            raise CampaignError(f"cannot reach the Dask scheduler {scheduler}: {exc}") from None
    try:
        nworkers = len(client.scheduler_info().get("workers", {}))
        by_key = {f"eha-run-{r.key}": r for r in todo}
        futures = [client.submit(run_task, r.task, key=k, pure=False, retries=retries) for k, r in by_key.items()]
        bar = _progress(len(todo), cached, progress)
        try:
            for fut in as_completed(futures):
                run = by_key[str(fut.key)]
                try:
                    record = fut.result()
                except Exception as exc:  # the run's own error (any type, from the worker), re-raised with its name
                    raise RunFailedError(
                        f"run {run.index} ({run.key[:12]}) failed: {type(exc).__name__}: {exc}"
                    ) from exc
                store.put(run, record)
                if on_result is not None:
                    on_result(run)
                if bar is not None:
                    bar.update(1)
        finally:
            if bar is not None:
                bar.close()
            for f in futures:
                f.release()
    finally:
        client.close()
        if cluster is not None:
            cluster.close()
    return ExecutionReport(len(runs), cached, len(todo), time.perf_counter() - start, nworkers, scheduler or "local")


def _progress(total: int, cached: int, show: bool) -> Any:
    if not show:
        return None
    from tqdm import tqdm

    return tqdm(total=total, unit="run", desc=f"campaign ({cached} stored)", smoothing=0.05, dynamic_ncols=True)
