"""`eha tune BAG [BAG ...]`: replay recordings through the observer core offline and recommend the fault threshold.

Runs the EKBUIO over the recorded sensor samples and commands (not the live graph, much faster than real
time), sweeps kappa (and optionally persistence N and scale factors of Q_c^a and R_k), reports per setting
the false alarms, detection delay per fault, missed detections and the no-fault bound of |d^s|, and
recommends kappa by the seed's rule (bound + margin, Section 5.1.3) and for a target false-alarm rate.
docs/tuning.md explains the figures. Nothing is written into the input bags.
"""

from __future__ import annotations

import argparse
import sys
import time
from datetime import datetime
from pathlib import Path
from typing import Any

from eha_bringup.errors import CommandError


def register(sub: argparse._SubParsersAction) -> None:  # type: ignore[type-arg]
    p = sub.add_parser(
        "tune",
        help="offline FDI tuning: replay bags through the observer, sweep kappa, recommend a threshold",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("bags", nargs="*", metavar="BAG", help="bag directories (or .mcap files) of recorded runs")
    p.add_argument("-c", "--config", metavar="YAML", help="sweep, labels and options in a file (docs/tuning.md)")
    p.add_argument("-o", "--output", metavar="DIR", help="output directory (default: tuning/tune_<date-time>)")
    p.add_argument(
        "--kappa",
        metavar="SPEC",
        help="thresholds in m: 'auto' (50 values over bound/4..4 bound), 'a,b,c' or 'start:stop:num'",
    )
    p.add_argument("--kappa-spacing", choices=("lin", "log"), default="lin", help="spacing of start:stop:num")
    p.add_argument("--persistence", metavar="LIST", help="samples above kappa before the flag rises, e.g. 1,5,20")
    p.add_argument("--q-scale", metavar="LIST", help="factors on Q_c^a, e.g. 0.5,1,2 (each needs one replay)")
    p.add_argument("--r-scale", metavar="LIST", help="factors on R_k, e.g. 1,4 (each needs one replay)")
    p.add_argument("--margin", type=float, help="seed rule: kappa = bound * (1 + margin) (default 0.2)")
    p.add_argument("--target-rate", type=float, metavar="PER_H", help="target false alarms per hour of operation")
    p.add_argument(
        "--fault-free",
        action="append",
        default=[],
        metavar="[BAG=]S:E,...",
        help="fault-free time windows (s since the bag's first sample) for bags without ground truth",
    )
    p.add_argument(
        "--fault-window",
        action="append",
        default=[],
        metavar="[BAG=]S:E,...",
        help="windows with a known fault (detection delay is measured from S)",
    )
    p.add_argument("--settle", type=float, help="s after a fault ends that are not fault-free evidence (0.5)")
    p.add_argument("--merge-gap", type=float, help="faults closer than this (s) count as one (0.1)")
    p.add_argument(
        "--initial",
        choices=("auto", "config", "recording"),
        help="how the replay starts: auto (default: the configured start-up where the recording starts at the "
        "plant's start, stamp 0; else from the recording), config (initial.* as the live node), recording (the "
        "first position reading, the pressure readings, velocity 0)",
    )
    p.add_argument(
        "--params-file",
        metavar="FILE",
        help="observer parameters (ROS params file, as for the node: sections observer:, /**, ...; a section "
        "naming no node is an error)",
    )
    p.add_argument(
        "-p",
        "--param",
        action="append",
        default=[],
        metavar="NAME=VALUE",
        help="observer parameter override, e.g. detector.kappa=0.02 (or detector.kappa:=0.02); an unknown name "
        "is an error",
    )
    p.add_argument("--save-series", action="store_true", help="also write the d^s series (series_<bag>.npz)")
    p.add_argument("--no-plot", action="store_true", help="do not draw the PNG figures")
    p.add_argument("--no-progress", action="store_true", help="no progress bar")
    p.add_argument("--max-rows", type=int, default=40, help="rows of the terminal table (all are in the CSV)")
    p.set_defaults(func=run)


def _observer_params(
    params_file: str | None, spec_params: dict[str, Any], items: list[str], config: str | None = None
) -> dict[str, Any]:
    """The observer's parameters: config/observer.yaml, the params file (its sections checked by rcl's rules:
    `observer`, `/**`, ...; a section naming no node is an error), the --config file's `params`, then each
    `-p NAME=VALUE` / `-p NAME:=VALUE`. An unknown name is an error naming where it came from, with a
    did-you-mean; a bad value names the parameter."""
    from eha_common.param_names import Origin, check_param_names, parse_param_items
    from eha_common.schema import _flatten, config_dir, default_params, load_params_file
    from eha_observer.config import NODE_NAME, SCHEMA

    given = parse_param_items(items, "-p")
    layers: list[tuple[dict[str, Any], Origin]] = [(default_params(NODE_NAME), str(config_dir() / "observer.yaml"))]
    if params_file:
        layers.append((load_params_file(params_file, NODE_NAME), f"parameter file {params_file}"))
    if spec_params:
        flat: dict[str, Any] = {}
        _flatten("", spec_params, flat)  # `detector: {kappa: 0.02}` is `detector.kappa`, as in a params file
        layers.append((flat, f"--config {config}, 'params'" if config else "'params'"))
    layers.append(({k: v for k, (v, _) in given.items()}, lambda name: given[name][1]))
    values: dict[str, Any] = {}
    for layer, origin in layers:
        check_param_names(NODE_NAME, layer, SCHEMA.specs, origin)
        values.update(layer)
    return SCHEMA.validate(values)


def bag_root(bag: Path) -> Path:
    """The directory that belongs to the bag `bag` (no output may go there), or the file itself.

    A bag directory is the bag; a storage file is part of the bag directory holding it when that directory is a
    rosbag2 bag (it has metadata.yaml, or the file is named `<directory>_<n>.mcap/.db3` as rosbag2 names them, or
    `<directory>.mcap`:
    a bag whose recorder was killed before writing metadata.yaml); otherwise a bare .mcap / .db3 stands alone,
    and only the file itself is the bag (`eha tune run.mcap` from the folder holding it writes beside it).
    """
    res = bag.resolve()
    if res.is_dir():
        return res
    parent = res.parent
    stem, _, index = res.stem.rpartition("_")
    if (parent / "metadata.yaml").exists() or res.stem == parent.name or (stem == parent.name and index.isdigit()):
        return parent
    return res


def _output_dir(arg: str | None, bags: list[Path]) -> Path:
    out = Path(arg) if arg else Path("tuning") / datetime.now().strftime("tune_%Y_%m_%d-%H_%M_%S")
    res = out.resolve()
    for b in bags:
        root = bag_root(b)
        if res == root or root in res.parents:
            raise CommandError(f"output directory '{out}' lies inside the input bag '{b}'; nothing is written there")
    if out.exists() and any(out.iterdir()):
        raise CommandError(f"output directory '{out}' exists and is not empty; choose another with -o")
    return out


def run(args: argparse.Namespace) -> int:
    from eha_bringup.bag.reader import read_recording
    from eha_bringup.tuning import report as tuning_report
    from eha_bringup.tuning import spec as tuning_spec
    from eha_bringup.tuning import sweep as tuning
    from eha_observer.config import DetectorConfig, ObserverConfig, load_plant_params, plant_command_policy

    spec = tuning_spec.load_yaml(args.config) if args.config else tuning_spec.TuneSpec()
    bag_args = args.bags or spec.bags
    if not bag_args:
        raise CommandError("no bag given (BAG arguments or 'bags:' in the --config file)")
    values = _observer_params(args.params_file or spec.params_file, dict(spec.params), args.param, args.config)
    cfg = ObserverConfig.from_params(values)
    det = DetectorConfig.from_params(values)
    plant = load_plant_params(str(values["plant_params_file"]), cfg.sample_period)

    kappas = tuning_spec.parse_kappas(args.kappa, args.kappa_spacing) if args.kappa is not None else None
    if args.kappa is None and spec.kappa not in (None, "auto"):
        kappas = spec.kappa
    grid = tuning.Grid(
        kappas=kappas,
        persistence=tuning_spec.parse_ints(args.persistence, "--persistence")
        if args.persistence
        else (spec.persistence or (det.persistence,)),
        q_scales=tuning_spec.parse_floats(args.q_scale, "--q-scale") if args.q_scale else (spec.q_scale or (1.0,)),
        r_scales=tuning_spec.parse_floats(args.r_scale, "--r-scale") if args.r_scale else (spec.r_scale or (1.0,)),
    )

    def pick(cli: float | None, yml: float | None, default: float | None) -> float | None:
        return cli if cli is not None else yml if yml is not None else default

    options = tuning.Options(
        margin=float(pick(args.margin, spec.margin, 0.2)),  # type: ignore[arg-type]
        target_rate_per_hour=pick(args.target_rate, spec.target_rate, None),
        settle_s=float(pick(args.settle, spec.settle, 0.5)),  # type: ignore[arg-type]
        merge_gap_s=float(pick(args.merge_gap, spec.merge_gap, 0.1)),  # type: ignore[arg-type]
    )
    paths = [Path(b) for b in bag_args]
    out = _output_dir(args.output, paths)

    t0 = time.perf_counter()
    recordings = [read_recording(p, cfg.sample_period) for p in paths]
    t_read = time.perf_counter() - t0
    names = [r.name for r in recordings]
    labels = tuning_spec.add_window_labels(spec.labels, args.fault_free, names, "fault_free")
    labels = tuning_spec.add_window_labels(labels, args.fault_window, names, "faults")
    for rec in recordings:
        print(rec.describe(), flush=True)
        for note in rec.notes:
            print(f"  note: {note}")
        for issue in rec.issues[:12]:
            print(f"  issue: {issue}")
        if len(rec.issues) > 12:
            print(f"  ... {len(rec.issues) - 12} more issues in tune.json")

    from tqdm import tqdm

    total = sum(r.n for r in recordings) * len(grid.noise_settings())
    bar = tqdm(
        total=total,
        unit="sample",
        unit_scale=True,
        desc="replaying",
        file=sys.stderr,
        disable=True if args.no_progress else None,
        delay=0.5,
        leave=False,
    )
    t1 = time.perf_counter()
    with bar:
        policy = plant_command_policy(str(values["plant_params_file"]))
        initial = args.initial or spec.initial or "auto"
        diagnosis = tuning.Diagnosis.from_params(values)  # the node's bank and online estimate act on d^s too
        result = tuning.tune(
            recordings, cfg, det, plant, grid, options, labels, bar.update, policy, initial=initial, diagnosis=diagnosis
        )
    t_tune = time.perf_counter() - t1
    recorded = sum(r.duration for r in recordings) * len(grid.noise_settings())
    # Files first: a closed terminal (| head) must not lose the results.
    files = tuning_report.write_outputs(result, recordings, out, values, args.save_series)
    if not args.no_plot:
        from eha_bringup.tuning.plots import plot_curves, plot_fig9

        files["fig9_tuning.png"] = plot_fig9(result, recordings, out / "fig9_tuning.png")
        files["tuning_curves.png"] = plot_curves(result, out / "tuning_curves.png")
    print()
    print(tuning_report.format_table(result, args.max_rows))
    print()
    print(tuning_report.format_summary(result))
    print()
    print(
        f"read {len(recordings)} bag(s) in {t_read:.2f} s; {len(grid.noise_settings())} replay(s) x "
        f"{len(grid.persistence)} persistence x {result.kappas.size} kappa in {t_tune:.2f} s "
        f"({recorded / max(t_tune, 1e-9):.0f} recorded s per s)"
    )
    print(f"wrote {out}/:")
    for path in files.values():
        print(f"  {path}")
    return 0
