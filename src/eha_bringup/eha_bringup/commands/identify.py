"""`eha identify BAG [BAG ...]`: estimate the plant model's parameters from recordings (docs/identification.md).

    eha identify bags/identification__excite -o config/identified.yaml
    eha identify rig_a rig_b --params bulk_modulus_max,load_force --plot fit.png

Reads the sensors and /eha/plant/applied_input of each bag (never /eha/truth/*), fits the model by a
multiple-shooting simulation-error fit (eha_bringup.identification.fit), prints one JSON line and writes
the overlay params file (-o). Exit codes: 0 every requested parameter identified; 3 none of them
identifiable from these data (named with the reason, no values, no overlay); 2 bad input. When only some
are identifiable, the others are named in `not_identifiable` and the exit code is 0 unless --strict. In the
overlay a parameter the data do not determine at all keeps its base value; one determined, but not to the
precision limit (`poorly_determined`), carries its estimate (it was fitted with the others), commented.
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from pathlib import Path
from typing import Any

from eha_bringup.errors import CommandError

EXIT_NOT_IDENTIFIABLE = 3


def register(sub: Any) -> None:
    from eha_bringup.identification.options import FitOptions

    d = FitOptions()
    p = sub.add_parser(
        "identify",
        help="identify the plant model's parameters from recorded bags (overlay params file)",
        description=__doc__,
        formatter_class=argparse.RawDescriptionHelpFormatter,
    )
    p.add_argument("bags", nargs="+", type=Path, metavar="BAG", help="bags of `eha record` / `eha run`")
    p.add_argument("-o", "--output", type=Path, help="overlay params file to write (YAML)")
    p.add_argument("--force", action="store_true", help="overwrite an existing --output / --plot file")
    p.add_argument(
        "--params",
        metavar="NAME,...",
        help="model parameters to fit (default: bulk_modulus_max, viscous_up/down, coulomb_up/down, load_force, "
        "valve_area)",
    )
    p.add_argument(
        "--base",
        type=Path,
        help="params file whose plant_sim model.* entries are laid over config/plant_sim.yaml: the start point and "
        "the values of every parameter not identified (default: config/plant_sim.yaml)",
    )
    p.add_argument("--plot", type=Path, help="figure of measured against simulated on the held-out windows (PNG)")
    p.add_argument("--window", type=float, default=d.window_s, help=f"shooting window [s] (default {d.window_s:g})")
    p.add_argument(
        "--holdout-every",
        type=int,
        default=d.holdout_every,
        metavar="N",
        help=f"every N-th window is held out of the fit for validation (default {d.holdout_every})",
    )
    p.add_argument(
        "--max-rel-std-error",
        type=float,
        default=d.max_rel_std_error,
        help=f"a parameter with a larger relative standard error is not identifiable (default {d.max_rel_std_error:g})",
    )
    p.add_argument(
        "--max-correlation",
        type=float,
        default=d.max_correlation,
        help=f"two parameters correlated beyond this cannot be separated (default {d.max_correlation:g})",
    )
    p.add_argument("--max-iterations", type=int, default=d.max_iterations, help="least-squares iterations per fit")
    p.add_argument(
        "--strict", action="store_true", help=f"exit {EXIT_NOT_IDENTIFIABLE} if any parameter is not identifiable"
    )
    p.add_argument("--no-progress", action="store_true", help="no progress lines on stderr")
    p.set_defaults(func=run)


def load_base(path: Path | None) -> tuple[Any, int, dict[str, Any]]:
    """(PlantParams, integrator substeps, all plant_sim values) of config/plant_sim.yaml with the entries of
    `path` laid over."""
    from eha_common.schema import default_params, load_params_file
    from eha_plant_sim.config import PlantParams, model_section

    values = default_params("plant_sim")
    if path is not None:
        values.update(load_params_file(path, "plant_sim"))
    return PlantParams.from_mapping(model_section(values)), int(values.get("integrator.substeps", 2)), values


def _finite(v: float) -> float | None:
    return v if math.isfinite(v) else None


def run(args: argparse.Namespace) -> int:
    from eha_bringup.identification.data import read_id_data
    from eha_bringup.identification.fit import identify, stderr_progress
    from eha_bringup.identification.model import parse_param_names
    from eha_bringup.identification.options import FitOptions
    from eha_bringup.identification.overlay import overlay_text, write_overlay

    wall0 = time.perf_counter()
    for out in (args.output, args.plot):
        if out is not None and out.exists() and not args.force:
            raise CommandError(f"output {out} exists; pass --force to overwrite it")
        if out is not None and not out.parent.is_dir():
            raise CommandError(f"output directory {out.parent} does not exist")
    names = parse_param_names(args.params)
    base, substeps, base_values = load_base(args.base)
    opts = FitOptions(
        window_s=args.window,
        holdout_every=args.holdout_every,
        max_rel_std_error=args.max_rel_std_error,
        max_correlation=args.max_correlation,
        substeps=substeps,
        max_iterations=args.max_iterations,
    )
    opts.check()
    progress = None if args.no_progress else stderr_progress("eha identify")
    data = []
    for b in args.bags:
        d = read_id_data(b)
        if progress is not None:
            progress(f"{b}: {d.duration:.2f} s of samples with applied inputs in {len(d.stretches)} stretch(es)")
        data.append(d)
    res = identify(data, base, names, opts, progress)
    row: dict[str, Any] = {
        "bags": [str(b) for b in args.bags],
        "parameters": {n: {"value": res.values[n], "std_error": res.std_error[n]} for n in res.names},
        "not_identifiable": res.not_identifiable,
        "poorly_determined": {n: {"value": v, "std_error": se} for n, (v, se) in res.poorly_determined.items()},
        "correlations": res.correlation,
        "nrmse": {k: _finite(v) for k, v in res.nrmse.items()},
        "nrmse_base_model": {k: _finite(v) for k, v in res.nrmse_nominal.items()},
        "nrmse_noise_floor": {k: _finite(v) for k, v in res.noise_floor.items()},
        "noise_std": res.noise_std,
        "residual_scale": res.residual_scale,
        "fit_windows": res.fit_windows,
        "holdout_windows": res.holdout_windows,
        "iterations": res.iterations,
        "overlay": None,
        "plot": None,
    }
    for n, why in res.not_identifiable.items():
        print(f"eha identify: {n}: not identifiable: {why}", file=sys.stderr)
    if not res.names:
        row["identifiable"] = False
        row["nrmse"] = None  # no identified model to validate
        row["wall_s"] = round(time.perf_counter() - wall0, 3)
        print(
            f"eha identify: not identifiable: none of {', '.join(names)} is determined by these data "
            "(excite the plant: config/scenarios/identification.yaml, docs/identification.md); no overlay written",
            file=sys.stderr,
        )
        print(json.dumps(row), flush=True)
        return EXIT_NOT_IDENTIFIABLE
    row["identifiable"] = True
    if args.output is not None:
        text = overlay_text(
            res.params,
            {n: (res.values[n], res.std_error[n]) for n in res.names},
            res.not_identifiable,
            [str(b) for b in args.bags],
            res.poorly_determined,
            base_values,
        )
        row["overlay"] = str(write_overlay(args.output, text, force=args.force))
    if args.plot is not None:
        from eha_bringup.identification.plots import plot_holdout

        row["plot"] = str(plot_holdout(res.holdout, res.nrmse, res.nrmse_nominal, args.plot))
    row["wall_s"] = round(time.perf_counter() - wall0, 3)
    print(json.dumps(row), flush=True)
    if args.strict and res.not_identifiable:
        return EXIT_NOT_IDENTIFIABLE
    return 0
