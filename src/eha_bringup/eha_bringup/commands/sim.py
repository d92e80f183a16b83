"""`eha sim`: run the plant core alone (no ROS) on a voltage profile; write CSV or NPZ.

    eha sim --voltage 2.0 --duration 5 -o run.csv
    eha sim --profile "0:2.0,1.5:-1.0" --duration 3 -o run.npz
    eha sim --profile-file volts.csv --faults config/faults/seed_gain_07.yaml -o run.csv

Columns (one row per sample k = 0..n-1, SI units): t [s], v [m/s], x [m], P1, Ph, Pr [Pa] (truth at t_k);
x_meas [m], P1_meas, Ph_meas, Pr_meas [Pa] (sensor readings, faults applied, NaN where dropped);
voltage [V] (applied over [t_k, t_k+1), after the command guard); fault [m] (injected position fault).
"""

from __future__ import annotations

import argparse
import time
from pathlib import Path
from typing import Any

from eha_bringup.errors import CommandError

COLUMNS = ("t", "v", "x", "P1", "Ph", "Pr", "x_meas", "P1_meas", "Ph_meas", "Pr_meas", "voltage", "fault")
OUTPUT_SUFFIXES = (".csv", ".npz")


def register(sub: Any) -> None:
    p = sub.add_parser(
        "sim",
        help="simulate the plant alone (no ROS) on a voltage profile",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    src = p.add_mutually_exclusive_group(required=True)
    src.add_argument("--voltage", type=float, help="constant motor voltage [V]")
    src.add_argument("--profile", help="piecewise-constant 'T0:V0,T1:V1,...' [s:V], held from each T")
    src.add_argument("--profile-file", type=Path, help="CSV with columns t,voltage [s, V] (header row), held")
    p.add_argument("--duration", type=float, help="simulated time [s] (default: last profile-file time)")
    p.add_argument("--faults", type=Path, help="YAML with faults.* entries (plant_sim params file or bare)")
    p.add_argument("--params", type=Path, help="plant_sim parameter file with other overrides (e.g. sensors.*)")
    p.add_argument("--seed", type=int, help="noise seed (default: config seed)")
    p.add_argument("--substeps", type=int, help="integrator sub-steps (default: config)")
    p.add_argument("-o", "--output", type=Path, required=True, help="output file, .csv or .npz")
    p.add_argument("--force", action="store_true", help="overwrite an existing output file")
    p.set_defaults(func=run)


def parse_profile(text: str) -> list[tuple[float, float]]:
    """'0:2.0,1.5:-1.0' -> [(0.0, 2.0), (1.5, -1.0)]; times strictly increasing, the first one 0."""
    points: list[tuple[float, float]] = []
    for i, item in enumerate(text.split(",")):
        t_str, sep, v_str = item.strip().partition(":")
        try:
            if not sep:
                raise ValueError
            points.append((float(t_str), float(v_str)))
        except ValueError:
            raise CommandError(f"--profile item {i + 1} {item.strip()!r} is not 'TIME:VOLTS'") from None
    _check_breakpoints(points, "--profile")
    return points


def read_profile_file(path: Path) -> list[tuple[float, float]]:
    """Rows (t, voltage) of a CSV with a header naming the columns t and voltage."""
    import csv

    try:
        with path.open(newline="") as fh:
            reader = csv.DictReader(fh)
            fields = [f.strip() for f in reader.fieldnames or []]
            if "t" not in fields or "voltage" not in fields:
                raise CommandError(f"{path}: needs a header with columns 't' and 'voltage', found {fields}")
            points: list[tuple[float, float]] = []
            for line, raw in enumerate(reader, start=2):
                row = {k.strip(): v for k, v in raw.items() if k is not None}
                try:
                    points.append((float(row["t"]), float(row["voltage"])))
                except (TypeError, ValueError):
                    raise CommandError(f"{path}:{line}: t={row.get('t')!r}, voltage={row.get('voltage')!r}") from None
    except OSError as exc:
        raise CommandError(f"cannot read profile file {path}: {exc.strerror}") from exc
    if not points:
        raise CommandError(f"{path}: no rows")
    _check_breakpoints(points, str(path))
    return points


def _check_breakpoints(points: list[tuple[float, float]], what: str) -> None:
    import itertools
    import math

    if points[0][0] != 0.0:
        raise CommandError(f"{what}: the first time must be 0, got {points[0][0]:g} s")
    for (t0, _), (t1, _) in itertools.pairwise(points):
        if not t1 > t0:
            raise CommandError(f"{what}: times must increase strictly ({t0:g} s then {t1:g} s)")
    for t, v in points:
        if not (math.isfinite(t) and math.isfinite(v)):
            raise CommandError(f"{what}: non-finite entry {t!r}:{v!r}")


def sample_profile(points: list[tuple[float, float]], n: int, dt: float) -> Any:
    """Voltage at t_k = k dt for k < n: the value of the last breakpoint at or before t_k (ZOH).

    A breakpoint applies from the first sample at or after it (1 ns of slack absorbs decimal rounding,
    so '1.5' starts exactly at k = 1500 with dt = 1 ms).
    """
    import numpy as np

    times = np.array([p[0] for p in points])
    volts = np.array([p[1] for p in points])
    t = np.arange(n) * dt
    idx = np.searchsorted(times, t + 1e-9, side="right") - 1
    return volts[idx]


def load_fault_params(path: Path) -> dict[str, Any]:
    """`faults.*` entries of a plant_sim parameter file, or of a bare YAML mapping `faults: {...}`."""
    import yaml

    from eha_common.schema import load_params_file
    from eha_plant_sim.faults import PREFIX

    try:
        doc = yaml.safe_load(path.read_text())
    except OSError as exc:
        raise CommandError(f"cannot read fault file {path}: {exc.strerror}") from exc
    except yaml.YAMLError as exc:
        raise CommandError(f"fault file {path} is not valid YAML: {exc}") from exc
    if isinstance(doc, dict) and "faults" in doc:
        flat: dict[str, Any] = {}
        _flatten("faults", doc["faults"], flat)
        extra = sorted(k for k in doc if k != "faults")
        if extra:
            raise CommandError(f"fault file {path}: only a 'faults' mapping is allowed at the top, found {extra}")
    else:
        flat = load_params_file(path, "plant_sim")
    stray = sorted(k for k in flat if not k.startswith(PREFIX))
    if stray:
        raise CommandError(f"fault file {path} sets non-fault parameters {stray}; use --params for those")
    return flat


def _flatten(prefix: str, tree: Any, out: dict[str, Any]) -> None:
    if isinstance(tree, dict):
        for key, value in tree.items():
            _flatten(f"{prefix}.{key}", value, out)
    else:
        out[prefix] = tree


def run(args: argparse.Namespace) -> int:
    import numpy as np

    from eha_common.command_guard import CommandGuard
    from eha_common.schema import default_params, load_params_file
    from eha_plant_sim.simulator import PlantSimulator, SimulatorConfig

    out: Path = args.output
    if out.suffix.lower() not in OUTPUT_SUFFIXES:
        raise CommandError(f"output {out} must end in .csv or .npz")
    if out.exists() and not args.force:
        raise CommandError(f"output {out} exists; pass --force to overwrite it")
    if not out.parent.is_dir():
        raise CommandError(f"output directory {out.parent} does not exist")

    params = default_params("plant_sim")
    if args.params is not None:
        params.update(load_params_file(args.params, "plant_sim"))
    if args.faults is not None:
        params.update(load_fault_params(args.faults))
    if args.seed is not None:
        params["seed"] = args.seed
    if args.substeps is not None:
        params["integrator.substeps"] = args.substeps
    config = SimulatorConfig.from_params(params)
    dt = config.sample_period

    if args.voltage is not None:
        points = [(0.0, float(args.voltage))]
        _check_breakpoints(points, "--voltage")
    elif args.profile is not None:
        points = parse_profile(args.profile)
    else:
        points = read_profile_file(args.profile_file)
    duration = args.duration
    if duration is None:
        if args.profile_file is None:
            raise CommandError("--duration is required with --voltage and --profile")
        duration = points[-1][0]
    if not duration > 0.0:
        raise CommandError(f"--duration must be positive, got {duration!r}")
    n = round(duration / dt)
    if n < 1:
        raise CommandError(f"--duration {duration:g} s is shorter than one sample ({dt:g} s)")

    requested = sample_profile(points, n, dt)
    guard = CommandGuard(config.plant.command_limit, config.command_policy)
    applied = np.array([guard.filter(v)[0] for v in requested])
    sim = PlantSimulator(config)
    wall0 = time.perf_counter()
    rec = sim.run(applied)
    wall = time.perf_counter() - wall0

    table = np.column_stack([rec.t, rec.truth, rec.measured, rec.voltage, rec.fault[:, 0]])
    if out.suffix.lower() == ".csv":
        np.savetxt(out, table, delimiter=",", header=",".join(COLUMNS), comments="", fmt="%.17g")
    else:
        columns: dict[str, Any] = {name: table[:, i] for i, name in enumerate(COLUMNS)}
        np.savez(out, **columns)
    c = guard.counters
    clamped = f", {c.clamped} clamped" if c.clamped else ""
    print(
        f"eha sim: {n} samples ({n * dt:g} s) in {wall:.2f} s wall (rtf {n * dt / wall:.1f}){clamped}; "
        f"x {rec.truth[0, 1]:.4f} -> {sim.state[1]:.4f} m; wrote {out}"
    )
    return 0
