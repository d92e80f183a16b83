"""Campaign planning: the spec's axes expanded into runs, each keyed by the hash of its full parameter set.

A run is one closed-loop simulation: every node's complete flat parameter mapping (config/*.yaml defaults,
then the spec's `params`, then the run's axis values), the duration and the evaluation settings (kappa x
persistence grid, transient, fault window). Its key is the SHA-256 of that set written as canonical JSON
(sorted keys, shortest round-trip floats) together with RESULT_FORMAT, so any change of a default file, of
an axis value or of the evaluation gives a new key, and the same spec always gives the same keys.

Grid sampling runs, per fault class, the product magnitude x onset x reference x controller x mismatch x seed
x FTC (mismatch: the union of the spec's designs, `_mismatch_levels`: product, one_at_a_time, corners,
latin_hypercube; a class with its own `seeds` runs those). Random sampling draws `runs` configurations,
configuration i from its own generator SeedSequence([campaign seed, i]) in a fixed order (class, magnitude,
onset, reference, controller, mismatch groups, seed), so run i does not change when `runs` grows. Every
configuration runs once per FTC setting (the pairs give the RMSE ratio with and without FTC); `config_id`
names the pair. `mismatch_case` names a run's mismatch: nominal, the one group off nominal, or together.
"""

from __future__ import annotations

import hashlib
import itertools
import json
import math
import zlib
from collections.abc import Iterator, Mapping
from dataclasses import dataclass
from typing import Any

import numpy as np

from eha_bringup.campaign.errors import SpecError
from eha_bringup.campaign.spec import NO_FAULT, CampaignSpec, FaultClass

RESULT_FORMAT = 3  # bump when a run's stored record changes meaning: every run is then recomputed
FAULT_NAME = "campaign_fault"  # the injector's name of the run's fault (faults.names)


@dataclass(frozen=True)
class Config:
    """One point of the axes, before the FTC pairing."""

    fault: FaultClass
    magnitude: float  # NaN without a size
    onset: float  # s; inf without a fault
    reference: str
    controller: str
    mismatch: tuple[float, ...]  # per spec.mismatch group
    seed: int


@dataclass(frozen=True)
class Run:
    index: int
    config_id: int
    key: str
    axes: Mapping[str, Any]  # the run's axis values (table columns)
    task: Mapping[str, Any]  # what the worker needs: params, duration, evaluation


def canonical_json(obj: Any) -> str:
    """Deterministic JSON (sorted keys, no spaces; tuples as lists; inf / nan as JSON's Infinity / NaN)."""
    return json.dumps(obj, sort_keys=True, separators=(",", ":"), default=_default)


def _default(o: Any) -> Any:
    if isinstance(o, (np.floating, np.integer, np.bool_)):
        return o.item()
    raise TypeError(f"not serialisable: {type(o).__name__}")


def run_key(task: Mapping[str, Any]) -> str:
    return hashlib.sha256(canonical_json({"format": RESULT_FORMAT, "task": task}).encode()).hexdigest()


LHS_STREAM = "campaign.mismatch_design.latin_hypercube"  # names the Latin hypercube's random stream


def _mismatch_levels(spec: CampaignSpec) -> list[tuple[float, ...]]:
    """The mismatch points of a grid: the union of the spec's designs, in their order, each point once.

    product: every combination of the groups' levels; one_at_a_time: nominal (1.0 everywhere), then each
    group at each of its levels with the others nominal; corners: every group at its lowest or highest level
    at once (2^G points, the extremes of the "together" case); latin_hypercube n: n points with every group
    off nominal at once, each group's scale stratified over [lowest, highest level] (McKay, Beckman and
    Conover 1979; scipy.stats.qmc.LatinHypercube on the stream SeedSequence([seed, crc32(LHS_STREAM)]))."""
    grids = [g.scale.grid(spec.seed) for g in spec.mismatch]
    if not grids:
        return [()]
    out: list[tuple[float, ...]] = []

    def add(c: Any) -> None:
        point = tuple(float(x) for x in c)
        if point not in out:
            out.append(point)

    nominal = tuple(1.0 for _ in grids)
    for design in spec.mismatch_design:
        if design == "product":
            for c in itertools.product(*grids):
                add(c)
        elif design == "one_at_a_time":
            add(nominal)
            for i, levels in enumerate(grids):
                for v in levels:
                    alone = list(nominal)
                    alone[i] = float(v)
                    add(alone)
        elif design == "corners":
            for c in itertools.product(*[sorted({min(lv), max(lv)}) for lv in grids]):
                add(c)
        elif design == "latin_hypercube":
            from scipy.stats import qmc

            rng = np.random.default_rng(np.random.SeedSequence([spec.seed, zlib.crc32(LHS_STREAM.encode())]))
            unit = qmc.LatinHypercube(d=len(grids), seed=rng).random(spec.mismatch_points)
            lo = np.array([min(lv) for lv in grids], dtype=np.float64)
            hi = np.array([max(lv) for lv in grids], dtype=np.float64)
            for row in lo + unit * (hi - lo):
                add(row)
        else:  # pragma: no cover - spec.py admits only MISMATCH_DESIGNS
            raise SpecError(f"unknown mismatch design {design!r}")
    return out


def mismatch_case(spec: CampaignSpec, scales: tuple[float, ...]) -> str:
    """'nominal' (every scale 1), the one group off nominal, or 'together' (several groups off at once)."""
    off = [g.name for g, s in zip(spec.mismatch, scales, strict=True) if s != 1.0]
    return "nominal" if not off else off[0] if len(off) == 1 else "together"


def _grid_configs(spec: CampaignSpec) -> Iterator[Config]:
    mism = _mismatch_levels(spec)
    for f in spec.faults:
        seeds = (f.seeds or spec.seeds).grid(spec.seed)
        mags = f.magnitude.grid(spec.seed) if f.magnitude is not None else (math.nan,)
        onsets = f.onset.grid(spec.seed) if f.onset is not None else (math.inf,)
        refs = (f.reference,) if f.reference is not None else spec.reference_axis
        for m, o, r, c, mm, s in itertools.product(mags, onsets, refs, spec.controllers, mism, seeds):
            yield Config(f, float(m), float(o), r, c, mm, int(s))


def _random_configs(spec: CampaignSpec) -> Iterator[Config]:
    weights = np.array([f.weight for f in spec.faults])
    weights = weights / weights.sum()
    for i in range(spec.runs):
        rng = np.random.default_rng(np.random.SeedSequence([spec.seed, i]))
        f = spec.faults[int(rng.choice(len(spec.faults), p=weights))]
        m = float(f.magnitude.draw(rng)) if f.magnitude is not None else math.nan
        o = float(f.onset.draw(rng)) if f.onset is not None else math.inf
        r = (
            f.reference
            if f.reference is not None
            else str(spec.reference_axis[int(rng.integers(len(spec.reference_axis)))])
        )
        c = str(spec.controllers[int(rng.integers(len(spec.controllers)))])
        mm = tuple(float(g.scale.draw(rng)) for g in spec.mismatch)
        s = int((f.seeds or spec.seeds).draw(rng))
        yield Config(f, m, o, r, c, mm, s)


def base_params(spec: CampaignSpec) -> dict[str, dict[str, Any]]:
    """Every node's flat parameters before the axes: config/*.yaml defaults, the spec's `params`, lockstep,
    the plant stopping at the run's duration (the layers of `eha run`, eha_bringup.graph.run.graph_params)."""
    from eha_bringup.scenario.definition import Scenario, graph_params

    sections = {n: dict(v) for n, v in spec.params.items()}
    seed = int(sections.get("plant_sim", {}).get("seed", 0))
    scenario = Scenario(spec.name, spec.path, spec.description, spec.duration, seed, sections)
    return graph_params(scenario, "default", "lockstep", spec.duration, None)


def node_params(
    spec: CampaignSpec, cfg: Config, ftc: bool, base: Mapping[str, Mapping[str, Any]] | None = None
) -> dict[str, dict[str, Any]]:
    """Every node's full flat parameters of one run: `base_params`, then the run's axis values."""
    base = base_params(spec) if base is None else base
    params = {n: dict(v) for n, v in base.items()}
    plant = params["plant_sim"]
    plant["seed"] = cfg.seed
    f = cfg.fault
    for k in [k for k in plant if k.startswith("faults.")]:
        del plant[k]  # the run's fault replaces any configured one
    if f.kind == NO_FAULT:
        plant["faults.names"] = []
    else:
        prefix = f"faults.{FAULT_NAME}."
        plant["faults.names"] = [FAULT_NAME]
        plant[prefix + "kind"] = f.kind
        plant[prefix + "sensor"] = f.sensor
        plant[prefix + "start"] = cfg.onset
        plant[prefix + "end"] = f.end
        if f.magnitude_key is not None:
            plant[prefix + f.magnitude_key] = cfg.magnitude
        for k, v in f.keys.items():
            plant[prefix + k] = v
    ctl = params["controller"]
    ctl.update(spec.references[cfg.reference])
    if cfg.controller != "configured":
        ctl["controller_type"] = cfg.controller
    params["ftc_switch"]["enabled"] = bool(ftc)
    for group, scale in zip(spec.mismatch, cfg.mismatch, strict=True):
        for name in group.params:
            plant[name] = float(base["plant_sim"][name]) * scale
    return params


def _axes(spec: CampaignSpec, cfg: Config, ftc: bool) -> dict[str, Any]:
    f = cfg.fault
    axes: dict[str, Any] = {
        "seed": cfg.seed,
        "fault_class": f.name,
        "fault_kind": f.kind,
        "fault_sensor": f.sensor if f.kind != NO_FAULT else "",
        "fault_magnitude": cfg.magnitude,
        "fault_onset_s": cfg.onset,
        "reference": cfg.reference,
        "controller": cfg.controller,
        "ftc": bool(ftc),
    }
    for g, s in zip(spec.mismatch, cfg.mismatch, strict=True):
        axes[f"mismatch_{g.name}"] = s
    axes["mismatch_case"] = mismatch_case(spec, cfg.mismatch)
    return axes


def evaluation(spec: CampaignSpec) -> dict[str, Any]:
    return {
        "kappas": list(spec.detector.kappas),
        "persistence": list(spec.detector.persistence),
        "transient_s": spec.transient,
    }


def plan(spec: CampaignSpec, validate: bool = True) -> list[Run]:
    """Every run of the campaign, in a fixed order (module docstring); parameters checked by the node schemas."""
    configs = _grid_configs(spec) if spec.sampling == "grid" else _random_configs(spec)
    ev = evaluation(spec)
    base = base_params(spec)
    runs: list[Run] = []
    checked: set[str] = set()
    keys: dict[str, int] = {}
    for cid, cfg in enumerate(configs):
        for ftc in spec.ftc:
            params = node_params(spec, cfg, ftc, base)
            if validate:
                # Schemas are checked once per distinct plant / controller section (seed and FTC aside).
                sig = canonical_json(
                    {
                        "p": {k: v for k, v in params["plant_sim"].items() if k != "seed"},
                        "c": params["controller"],
                        "o": params["observer"],
                    }
                )
                if sig not in checked:
                    check_params(params, f"run {len(runs)} ({_describe(_axes(spec, cfg, ftc))})")
                    checked.add(sig)
            fault = {
                "onset_s": cfg.onset,
                "end_s": cfg.fault.end if cfg.fault.kind != NO_FAULT else math.inf,
                "kind": cfg.fault.kind,
                "sensor": cfg.fault.sensor if cfg.fault.kind != NO_FAULT else "",
            }
            task = {"params": params, "duration": spec.duration, "evaluation": ev, "fault": fault}
            key = run_key(task)
            if key in keys:
                raise SpecError(
                    f"campaign spec {spec.path}: runs {keys[key]} and {len(runs)} have the same parameters "
                    "(a level is listed twice, or a random draw repeated a grid point)"
                )
            keys[key] = len(runs)
            runs.append(Run(len(runs), cid, key, _axes(spec, cfg, ftc), task))
    return runs


def _describe(axes: Mapping[str, Any]) -> str:
    return ", ".join(f"{k}={v}" for k, v in axes.items())


def check_params(params: Mapping[str, Mapping[str, Any]], what: str) -> None:
    """The node schemas' start-up checks (as ClosedLoop / the nodes apply them); SpecError naming the run."""
    from eha_belbic.config import SCHEMA as CONTROLLER_SCHEMA
    from eha_common.errors import EhaError
    from eha_ftc_switch.config import SCHEMA as SWITCH_SCHEMA
    from eha_observer.config import SCHEMA as OBSERVER_SCHEMA
    from eha_plant_sim import plant_schema

    try:
        schema, filled = plant_schema.prepare(dict(params["plant_sim"]))
        schema.validate(filled)
        OBSERVER_SCHEMA.validate(params["observer"])
        SWITCH_SCHEMA.validate(params["ftc_switch"])
        CONTROLLER_SCHEMA.validate(params["controller"])
    except EhaError as exc:
        raise SpecError(f"{what}: {exc}") from None
