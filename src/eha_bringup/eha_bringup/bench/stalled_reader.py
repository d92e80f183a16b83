"""`eha bench stalled-reader`: a reader that stops reading must not stall the loop (docs/security.md).

A reliable keep-all subscriber of every reliable ring topic (eha_bringup.bench.stalled_reader_node) joins a
graph run and is SIGSTOPped once it has matched every writer: from then on it acknowledges nothing. The
writers keep the last `topics.RELIABLE_DEPTH` samples for it (keep-last) and go on; the reader loses data,
the loop does not. Each mode runs twice in one call, without the reader and with it (2 shared cores: ratios):

    {mode}_rate_ratio              loop rate with the stopped reader / without (lockstep: cycles per wall
                                   second; realtime: samples the plant published per wall second)
    {mode}_watchdog_trips_base / _stalled    the plant's command-watchdog trips (realtime)
    {mode}_rss_growth_mb_base / _stalled     largest RSS growth of a node process over the run
    {mode}_samples_stalled         samples the plant published while the reader was stopped (above
                                   RELIABLE_DEPTH: every writer's history for the reader was full)

Targets (issue 11): rate and trips within 10 %, RSS growth < 50 MB over 60 s. `run_with_reader` is also what
test/test_stalled_reader.py runs (its assertions are on properties, not on these rates).
"""

from __future__ import annotations

import argparse
import os
import signal
import subprocess
import sys
import tempfile
import threading
from collections.abc import Callable, Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

MB = 1024 * 1024
READER_MODULE = "eha_bringup.bench.stalled_reader_node"
RSS_FROM_S = 1.0  # s of run time: growth counts from the first reading after it (a process may still be importing at 0)


@dataclass(frozen=True)
class ReaderRun:
    """One graph run with (or without) the stopped reader."""

    result: Any  # eha_bringup.graph.run.GraphRunResult
    rate: float  # lockstep: cycles per wall s; realtime: samples published per wall s
    watchdog_trips: int
    samples_published: int
    republishes: int  # lockstep: samples the plant published again because their command was late (lost / slow)
    rss_series: dict[str, list[tuple[float, int]]]  # node executable -> (run time s, RSS bytes) readings
    reader_stopped: bool  # the reader had matched every writer and was SIGSTOPped during the run

    def growth_by_node_mb(self, t: float = RSS_FROM_S) -> dict[str, float]:
        """node executable -> RSS growth (MB) between run time `t` and the end (nodes read after `t`)."""
        out: dict[str, float] = {}
        for name, readings in sorted(self.rss_series.items()):
            later = [v for when, v in readings if when >= t]
            if later:
                out[name] = (max(later) - later[0]) / MB
        return out

    def growth_after_mb(self, t: float) -> float:
        """Largest RSS growth of any node process between run time `t` and the end (MB)."""
        return max(self.growth_by_node_mb(t).values(), default=0.0)

    @property
    def rss_growth_mb(self) -> float:
        """Largest growth of any node process's RSS over the run (from RSS_FROM_S on)."""
        return self.growth_after_mb(RSS_FROM_S)

    @property
    def rss_growth_mb_by_node(self) -> dict[str, float]:
        """node executable -> RSS growth over the run (from RSS_FROM_S on), rounded to 0.1 MB."""
        return {k: round(v, 1) for k, v in self.growth_by_node_mb().items()}

    @property
    def rss_samples(self) -> int:
        """Fewest RSS readings of any node process."""
        return min((len(v) for v in self.rss_series.values()), default=0)


def _node_pids(run_name: str) -> dict[str, int]:
    """pid of each node process of the run (its command line names the run's temporary parameter file)."""
    out: dict[str, int] = {}
    for d in Path("/proc").iterdir():
        if not d.name.isdigit():
            continue
        try:
            cmd = (d / "cmdline").read_bytes().split(b"\0")
        except OSError:
            continue  # the process ended while we looked
        text = [c.decode(errors="replace") for c in cmd]
        if any(f"eha-{run_name}-" in c for c in text) and len(text) > 1:
            # `python -m eha_bringup.graph.composed ...` (composed) or `python .../observer_node ...`
            out[text[2] if text[1] == "-m" and len(text) > 2 else Path(text[1]).name] = int(d.name)
    return out


def _rss(pid: int) -> int | None:
    try:
        for line in Path(f"/proc/{pid}/status").read_text().splitlines():
            if line.startswith("VmRSS:"):
                return int(line.split()[1]) * 1024
    except OSError:
        return None  # the process ended
    return None


def status_values(bag: Path, prefix: str) -> list[dict[str, str]]:
    """Key/values of every /diagnostics status in the bag whose name starts with `prefix`, in bag order."""
    from rosbags.highlevel import AnyReader

    from eha_common import topics

    out: list[dict[str, str]] = []
    with AnyReader([bag]) as reader:
        conns = [c for c in reader.connections if c.topic == topics.DIAGNOSTICS]
        for conn, _t, raw in reader.messages(connections=conns):
            for st in reader.deserialize(raw, conn.msgtype).status:
                if st.name.startswith(prefix):
                    out.append({k.key: k.value for k in st.values})
    return out


def plant_status(bag: Path) -> dict[str, str]:
    """The plant's last /diagnostics values before it finished (from the bag)."""
    running = [kv for kv in status_values(bag, "plant_sim:") if kv.get("finished") != "true"]
    return running[-1] if running else {}


class _Reader:
    """The stalled-reader process; `matched` is set once it has matched a writer on every topic."""

    def __init__(self) -> None:
        self.proc = subprocess.Popen(
            [sys.executable, "-m", READER_MODULE], stdout=subprocess.PIPE, text=True, env=dict(os.environ)
        )
        self.matched = threading.Event()
        threading.Thread(target=self._watch, daemon=True).start()

    def _watch(self) -> None:
        assert self.proc.stdout is not None
        for line in self.proc.stdout:
            if line.strip() == "matched":
                self.matched.set()

    def stop_reading(self) -> None:
        os.kill(self.proc.pid, signal.SIGSTOP)

    def end(self) -> None:
        if self.proc.poll() is None:
            os.kill(self.proc.pid, signal.SIGCONT)
            self.proc.terminate()
        try:
            self.proc.wait(timeout=20)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            self.proc.wait(timeout=20)


def run_with_reader(
    scenario: Any,
    variant: str,
    bag: Path,
    *,
    mode: str,
    duration: float,
    stall: bool,
    composed: bool = False,
    progress: Callable[[float], None] | None = None,
    overrides: Mapping[str, Mapping[str, Any]] | None = None,
) -> ReaderRun:
    """One graph run of `variant`, with the reader stopped once matched (`stall`), node RSS sampled throughout.

    overrides : node -> parameter overrides of the run (run_graph), e.g. graph.testing.PATIENT_LOCKSTEP.

    Raises eha_bringup.errors.CommandError when the run fails or the reader never matched its writers.
    """
    from eha_bringup.errors import CommandError
    from eha_bringup.graph.run import run_graph

    reader = _Reader() if stall else None
    series: dict[str, list[tuple[float, int]]] = {}
    stopped = [False]

    def on_progress(t: float) -> None:
        if reader is not None and not stopped[0] and reader.matched.is_set():
            reader.stop_reading()
            stopped[0] = True
        for name, pid in _node_pids(bag.name).items():
            value = _rss(pid)
            if value is not None:
                series.setdefault(name, []).append((t, value))
        if progress is not None:
            progress(t)

    try:
        res = run_graph(
            scenario,
            variant,
            bag,
            mode=mode,
            duration=duration,
            composed=composed,
            progress=on_progress,
            overrides=overrides,
        )
    finally:
        if reader is not None:
            reader.end()
    if not res.ok:
        raise CommandError(f"the {mode} run {'with' if stall else 'without'} the stopped reader failed: {res.logs}")
    if reader is not None and not stopped[0]:
        raise CommandError(f"the stalled reader never matched every ring writer within the run ({duration} s)")
    plant = plant_status(bag)
    samples = int(plant.get("samples_published", "0"))
    return ReaderRun(
        result=res,
        rate=res.cycles_per_s if mode == "lockstep" else samples / res.wall_time_s,
        watchdog_trips=int(plant.get("watchdog_trips", "0")),
        samples_published=samples,
        republishes=int(plant.get("republishes", "0")),
        rss_series=series,
        reader_stopped=stopped[0],
    )


def add_arguments(parser: argparse.ArgumentParser) -> None:
    parser.add_argument("--mode", choices=("lockstep", "realtime", "both"), default="both")
    parser.add_argument("--scenario", default="additive_sine", help="scenario (default additive_sine, ftc_on)")
    parser.add_argument("--lockstep-duration", type=float, default=20.0, help="sim s per lockstep run (default 20)")
    parser.add_argument("--realtime-duration", type=float, default=60.0, help="wall s per realtime run (default 60)")
    parser.add_argument("--composed", action="store_true", help="the composed layout instead of four processes")


def run(args: argparse.Namespace) -> dict[str, Any]:
    from eha_bringup.errors import CommandError
    from eha_bringup.scenario.definition import load_scenario
    from eha_common import topics
    from eha_common.testing import random_domain_id

    for name in ("lockstep_duration", "realtime_duration"):
        if not getattr(args, name) > 0:
            raise CommandError(f"--{name.replace('_', '-')} must be positive, got {getattr(args, name)}")
    scenario = load_scenario(args.scenario)
    variant = "ftc_on" if "ftc_on" in scenario.variants else next(iter(scenario.variants))
    modes = ("lockstep", "realtime") if args.mode == "both" else (args.mode,)
    os.environ.setdefault("ROS_DOMAIN_ID", str(random_domain_id()))
    out: dict[str, Any] = {"scenario": scenario.name, "composed": bool(args.composed), "depth": topics.RELIABLE_DEPTH}
    with tempfile.TemporaryDirectory(prefix="eha-bench-stall-") as tmp:
        for mode in modes:
            duration = args.lockstep_duration if mode == "lockstep" else args.realtime_duration
            runs = {
                label: run_with_reader(
                    scenario,
                    variant,
                    Path(tmp) / f"{mode}-{label}",
                    mode=mode,
                    duration=duration,
                    stall=label == "stalled",
                    composed=args.composed,
                )
                for label in ("base", "stalled")
            }
            base, stalled = runs["base"], runs["stalled"]
            out.update(
                {
                    f"{mode}_duration_s": duration,
                    f"{mode}_rate_ratio": round(stalled.rate / base.rate, 3) if base.rate > 0 else None,
                    f"{mode}_rate_base": round(base.rate, 1),
                    f"{mode}_rate_stalled": round(stalled.rate, 1),
                    f"{mode}_watchdog_trips_base": base.watchdog_trips,
                    f"{mode}_watchdog_trips_stalled": stalled.watchdog_trips,
                    f"{mode}_rss_growth_mb_base": round(base.rss_growth_mb, 1),
                    f"{mode}_rss_growth_mb_stalled": round(stalled.rss_growth_mb, 1),
                    f"{mode}_samples_stalled": stalled.samples_published,
                }
            )
    out["targets"] = {
        "rate_ratio": ">= 0.9",
        "watchdog_trips_stalled": "<= 1.1 x base",
        "rss_growth_mb_stalled": "< 50 over 60 s",
        "samples_stalled": f"> {topics.RELIABLE_DEPTH} (the writers' history for the reader filled)",
    }
    return out
