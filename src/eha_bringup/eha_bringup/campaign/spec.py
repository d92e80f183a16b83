"""Campaign spec: the YAML file of `eha campaign SPEC.yaml`, parsed and checked (docs/campaign.md).

    campaign:                    # required
      description: "..."
      duration: 20.0             # s of sim time per run, (0, 3600]
      seed: 13                   # campaign seed of every random draw (default 0)
      sampling: grid             # grid: the product of the axes | random: `runs` Monte Carlo draws
      runs: 1000                 # random sampling only
      mismatch_design: product   # product | one_at_a_time (nominal + one group off) | corners (every group at
                                 # its lowest or highest level at once) | {latin_hypercube: n}, or a list
                                 # of these (their union, in order, duplicates once)
      transient: 2.0             # s at the start left out of the tracking RMSE (default 2)
    seeds: {range: [1, 10]}      # plant noise seeds (plant_sim.seed): a list, an int or {range: [a, b]}
    faults:                      # fault classes; kind 'none' = fault-free runs
      additive: {kind: step, sensor: position, magnitude: [0.05, 0.1], onset: 10.0, reference: sine}
      p1_step: {kind: step, sensor: p1, magnitude: 5.0e+5, onset: 10.0}   # a pressure sensor (Pa): isolation
      free: {kind: none, seeds: {range: [1, 30]}}   # a class's own seeds replace `seeds` for its runs
    mismatch:                    # plant model.* parameters scaled, the observer keeps the nominal model
      friction: {params: [viscous_up, coulomb_up], scale: {uniform: [0.8, 1.2], draws: 4}}
    references: {sine: {type: sine}}   # named controller reference.* settings
    reference: [sine]            # the reference axis for classes that pin none (default: all references)
    controllers: [belbic]        # controller_type axis (default: the configured one)
    ftc: [true, false]           # FTC on / off: every configuration runs under each (paired)
    detector: {kappa: {geomspace: [0.005, 0.2, 50]}, persistence: [1, 5], target_false_alarm_rate: 1.0}
    params: {observer: {...}}    # fixed node parameter overrides of every run

A level list is a scalar, a list, or a distribution {uniform: [lo, hi]} / {normal: [mean, std]} /
{loguniform: [lo, hi]} with `draws: n` (grid sampling: n values drawn once from the campaign seed; random
sampling: one draw per run, `draws` not allowed). Every error names the file and the key, with a
"did you mean" for a misspelt one.
"""

from __future__ import annotations

import difflib
import math
import zlib
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from eha_bringup.campaign.errors import SpecError

TOP_KEYS = (
    "campaign",
    "seeds",
    "faults",
    "mismatch",
    "references",
    "reference",
    "controllers",
    "ftc",
    "detector",
    "params",
)
CAMPAIGN_KEYS = ("description", "duration", "seed", "sampling", "runs", "mismatch_design", "transient")
FAULT_KEYS = ("kind", "sensor", "magnitude", "onset", "end", "reference", "keys", "weight", "seeds")
MISMATCH_KEYS = ("params", "scale")
DETECTOR_KEYS = ("kappa", "persistence", "target_false_alarm_rate")
DIST_KINDS = ("uniform", "normal", "loguniform")
NODES = ("plant_sim", "observer", "ftc_switch", "controller")
NO_FAULT = "none"
SENSORS = ("position", "p1", "p_head", "p_rod")  # eha_plant_sim.sensors order (the isolation columns)
PRESSURE_SENSORS = SENSORS[1:]
MISMATCH_DESIGNS = ("product", "one_at_a_time", "corners", "latin_hypercube")


def _hint(word: str, options: Sequence[str]) -> str:
    close = difflib.get_close_matches(str(word), list(options), n=1)
    return f" (did you mean '{close[0]}'?)" if close else ""


def _check_keys(where: str, doc: Mapping[str, Any], allowed: Sequence[str]) -> None:
    for key in doc:
        if key not in allowed:
            raise SpecError(f"{where}: unknown key '{key}'{_hint(str(key), allowed)}; allowed: {', '.join(allowed)}")


def _number(where: str, value: Any, *, integer: bool = False) -> float:
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise SpecError(f"'{where}' must be a number, got {value!r}")
    if integer and not (isinstance(value, int) or float(value).is_integer()):
        raise SpecError(f"'{where}' must be an integer, got {value!r}")
    if math.isnan(float(value)):
        raise SpecError(f"'{where}' must not be NaN")
    return float(value)


@dataclass(frozen=True)
class Distribution:
    """A random level: uniform [lo, hi], normal (mean, std) or log-uniform [lo, hi]."""

    kind: str
    a: float
    b: float

    def draw(self, rng: np.random.Generator, size: int | None = None) -> Any:
        if self.kind == "uniform":
            return rng.uniform(self.a, self.b, size)
        if self.kind == "normal":
            return rng.normal(self.a, self.b, size)
        return np.exp(rng.uniform(math.log(self.a), math.log(self.b), size))


@dataclass(frozen=True)
class Levels:
    """The values of one axis: explicit `values`, or a `dist` with `draws` values (grid) / one per run (random)."""

    where: str  # spec path, e.g. 'faults.additive.magnitude'; names the axis' random stream
    values: tuple[Any, ...] = ()
    dist: Distribution | None = None
    draws: int = 0

    def grid(self, seed: int) -> tuple[Any, ...]:
        """Grid sampling: the explicit values, or `draws` values from this axis' own stream of the campaign seed."""
        if self.dist is None:
            return self.values
        rng = np.random.default_rng(np.random.SeedSequence([seed, zlib.crc32(self.where.encode())]))
        return tuple(float(v) for v in self.dist.draw(rng, self.draws))

    def draw(self, rng: np.random.Generator) -> Any:
        """Random sampling: one value (an explicit list is drawn from uniformly)."""
        if self.dist is None:
            return self.values[int(rng.integers(len(self.values)))]
        return float(self.dist.draw(rng))


def parse_levels(
    where: str,
    doc: Any,
    *,
    kind: str = "float",
    sampling: str = "grid",
    lo: float | None = None,
    hi: float | None = None,
    allow_inf: bool = False,
) -> Levels:
    """A scalar, a list, {range: [a, b]} (integers) or a distribution; values checked against [lo, hi]."""

    def check(v: Any, key: str = where) -> Any:
        if kind == "bool":
            if not isinstance(v, bool):
                raise SpecError(f"'{key}' values must be true or false, got {v!r}")
            return v
        if kind == "str":
            if not isinstance(v, str) or not v:
                raise SpecError(f"'{key}' values must be non-empty strings, got {v!r}")
            return v
        x = _number(key, v, integer=kind == "int")
        if math.isinf(x) and not allow_inf:
            raise SpecError(f"'{key}' must be finite, got {v!r}")
        if (lo is not None and x < lo) or (hi is not None and x > hi):
            raise SpecError(f"'{key}' = {v!r} is outside [{lo}, {hi}]")
        return int(x) if kind == "int" else x

    if isinstance(doc, Mapping):
        if "range" in doc:
            _check_keys(where, doc, ("range",))
            r = doc["range"]
            if kind != "int" or not isinstance(r, Sequence) or len(r) != 2:
                raise SpecError(f"'{where}.range' must be [first, last] integers (inclusive)")
            a, b = check(r[0], f"{where}.range"), check(r[1], f"{where}.range")
            if b < a:
                raise SpecError(f"'{where}.range' = [{a}, {b}]: last must be >= first")
            return Levels(where, tuple(range(a, b + 1)))
        if kind != "float":
            raise SpecError(f"'{where}' must be a value or a list of values (a distribution needs numbers)")
        _check_keys(where, doc, (*DIST_KINDS, "draws"))
        given = [k for k in DIST_KINDS if k in doc]
        if len(given) != 1:
            raise SpecError(f"'{where}' needs exactly one distribution of {', '.join(DIST_KINDS)}")
        dk = given[0]
        p = doc[dk]
        if not isinstance(p, Sequence) or isinstance(p, str) or len(p) != 2:
            raise SpecError(f"'{where}.{dk}' must be a pair of numbers")
        a, b = _number(f"{where}.{dk}", p[0]), _number(f"{where}.{dk}", p[1])
        if dk == "normal" and not b > 0:
            raise SpecError(f"'{where}.normal' = [mean, std] needs std > 0")
        if dk != "normal":
            if not b > a:
                raise SpecError(f"'{where}.{dk}' = [{a}, {b}]: need lo < hi")
            check(a, f"{where}.{dk}")
            check(b, f"{where}.{dk}")
            if dk == "loguniform" and a <= 0:
                raise SpecError(f"'{where}.loguniform' needs lo > 0")
        draws = 0
        if sampling == "grid":
            if "draws" not in doc:
                raise SpecError(f"'{where}': a distribution on a grid needs 'draws' (how many values to draw)")
            draws = int(_number(f"{where}.draws", doc["draws"], integer=True))
            if draws < 1:
                raise SpecError(f"'{where}.draws' must be >= 1")
        elif "draws" in doc:
            raise SpecError(f"'{where}.draws': random sampling draws one value per run; remove 'draws'")
        return Levels(where, (), Distribution(dk, a, b), draws)
    values = list(doc) if isinstance(doc, (list, tuple)) else [doc]
    if not values:
        raise SpecError(f"'{where}' must not be empty")
    out = tuple(check(v) for v in values)
    if len(set(out)) != len(out):
        raise SpecError(f"'{where}' lists a value twice: {list(out)}")
    return Levels(where, out)


@dataclass(frozen=True)
class FaultClass:
    """One fault class: an injector kind on one sensor with magnitude and onset levels (kind 'none': no fault)."""

    name: str
    kind: str
    sensor: str = "position"
    magnitude_key: str | None = None  # the kind's size key (value / rate / amplitude / std); None: no size
    magnitude: Levels | None = None
    onset: Levels | None = None
    end: float = math.inf
    reference: str | None = None  # pinned reference name (else the reference axis)
    keys: Mapping[str, Any] = field(default_factory=dict)  # further fixed keys of the kind
    weight: float = 1.0  # random sampling: relative probability of the class
    seeds: Levels | None = None  # the class's own noise seeds (else the spec's `seeds`)


@dataclass(frozen=True)
class MismatchGroup:
    """Plant model parameters scaled together by one factor (the observer keeps the nominal model)."""

    name: str
    params: tuple[str, ...]  # 'model.*' names
    scale: Levels


@dataclass(frozen=True)
class DetectorSweep:
    kappas: tuple[float, ...]
    persistence: tuple[int, ...] = (1,)
    target_false_alarm_rate: float = 1.0  # per hour of fault-free operation


@dataclass(frozen=True)
class CampaignSpec:
    name: str
    path: Path
    description: str
    duration: float
    seed: int
    sampling: str
    runs: int
    mismatch_design: tuple[str, ...]  # MISMATCH_DESIGNS, their union in this order
    transient: float
    seeds: Levels
    faults: tuple[FaultClass, ...]
    mismatch: tuple[MismatchGroup, ...]
    references: Mapping[str, Mapping[str, Any]]  # name -> flat controller overrides (reference.*)
    reference_axis: tuple[str, ...]
    controllers: tuple[str, ...]
    ftc: tuple[bool, ...]
    detector: DetectorSweep
    params: Mapping[str, Mapping[str, Any]]  # node -> flat overrides
    document: Mapping[str, Any] = field(default_factory=dict)  # the parsed YAML (stored with the results)
    mismatch_points: int = 0  # latin_hypercube design: number of points


def _flat(prefix: str, tree: Mapping[str, Any], out: dict[str, Any]) -> None:
    for k, v in tree.items():
        name = f"{prefix}.{k}" if prefix else str(k)
        if isinstance(v, Mapping):
            _flat(name, v, out)
        else:
            out[name] = v


def _kappas(doc: Any) -> tuple[float, ...]:
    where = "detector.kappa"
    if isinstance(doc, Mapping):
        _check_keys(where, doc, ("geomspace", "linspace"))
        if len(doc) != 1:
            raise SpecError(f"'{where}' needs one of geomspace / linspace: [lo, hi, count]")
        (kind, p), *_ = doc.items()
        if not isinstance(p, Sequence) or len(p) != 3:
            raise SpecError(f"'{where}.{kind}' must be [lo, hi, count]")
        a, b = _number(where, p[0]), _number(where, p[1])
        n = int(_number(where, p[2], integer=True))
        if not (0 < a < b and math.isfinite(b)) or n < 2:
            raise SpecError(f"'{where}.{kind}' = {list(p)}: need 0 < lo < hi and count >= 2")
        vals = np.geomspace(a, b, n) if kind == "geomspace" else np.linspace(a, b, n)
        return tuple(float(v) for v in vals)
    lv = parse_levels(where, doc, lo=0.0)
    if any(v <= 0 for v in lv.values):
        raise SpecError(f"'{where}' values must be > 0 m")
    return tuple(sorted(lv.values))


def _mismatch_design(doc: Any) -> tuple[tuple[str, ...], int]:
    """`campaign.mismatch_design`: a design or a list of designs -> (design names in order, LHS points)."""
    where = "campaign.mismatch_design"
    items = list(doc) if isinstance(doc, (list, tuple)) else [doc]
    if not items:
        raise SpecError(f"'{where}' must not be empty; designs: {', '.join(MISMATCH_DESIGNS)}")
    names: list[str] = []
    points = 0
    for item in items:
        if isinstance(item, Mapping):
            if len(item) != 1 or "latin_hypercube" not in item:
                keys = ", ".join(str(k) for k in item)
                raise SpecError(f"'{where}': a mapping must be {{latin_hypercube: n}}, got keys {keys}")
            points = int(_number(f"{where}.latin_hypercube", item["latin_hypercube"], integer=True))
            if points < 1:
                raise SpecError(f"'{where}.latin_hypercube' (number of points) must be >= 1")
            name = "latin_hypercube"
        else:
            name = str(item)
            if name not in MISMATCH_DESIGNS:
                raise SpecError(
                    f"'{where}' = {item!r} is unknown{_hint(name, MISMATCH_DESIGNS)}; "
                    f"designs: {', '.join(MISMATCH_DESIGNS)}"
                )
            if name == "latin_hypercube":
                raise SpecError(f"'{where}': latin_hypercube needs its number of points: {{latin_hypercube: n}}")
        if name in names:
            raise SpecError(f"'{where}' lists '{name}' twice")
        names.append(name)
    return tuple(names), points


def _model_params() -> dict[str, Any]:
    from eha_common.schema import default_params

    return {k: v for k, v in default_params("plant_sim").items() if k.startswith("model.")}


def load_spec(path: str | Path) -> CampaignSpec:
    """Read and check a campaign spec (module docstring); SpecError naming the file and the key."""
    p = Path(path)
    try:
        return _parse(p)
    except SpecError as exc:
        raise SpecError(f"campaign spec {p}: {exc}") from None


def _parse(p: Path) -> CampaignSpec:
    import yaml

    from eha_common.schema import _Loader
    from eha_plant_sim.faults import FAULT_KINDS

    try:
        doc = yaml.load(p.read_text(), Loader=_Loader)  # noqa: S506 - _Loader is a SafeLoader
    except OSError as exc:
        raise SpecError(f"cannot read it: {exc.strerror}") from None
    except yaml.YAMLError as exc:
        raise SpecError(f"not valid YAML: {exc}") from None
    if not isinstance(doc, Mapping):
        raise SpecError(f"must be a mapping of the keys {', '.join(TOP_KEYS)}")
    _check_keys("top level", doc, TOP_KEYS)
    meta = doc.get("campaign")
    if not isinstance(meta, Mapping):
        raise SpecError("needs a 'campaign:' section (duration, seed, ...)")
    _check_keys("campaign", meta, CAMPAIGN_KEYS)
    if "duration" not in meta:
        raise SpecError("'campaign.duration' (s of sim time per run) is required")
    duration = _number("campaign.duration", meta["duration"])
    if not 0 < duration <= 3600:
        raise SpecError(f"'campaign.duration' = {duration} must be in (0, 3600] s")
    seed = int(_number("campaign.seed", meta.get("seed", 0), integer=True))
    if seed < 0:
        raise SpecError("'campaign.seed' must be >= 0")
    sampling = str(meta.get("sampling", "grid"))
    if sampling not in ("grid", "random"):
        raise SpecError(f"'campaign.sampling' = {sampling!r}: grid | random{_hint(sampling, ('grid', 'random'))}")
    runs = 0
    if sampling == "random":
        if "runs" not in meta:
            raise SpecError("'campaign.runs' (number of Monte Carlo draws) is required with sampling: random")
        runs = int(_number("campaign.runs", meta["runs"], integer=True))
        if runs < 1:
            raise SpecError("'campaign.runs' must be >= 1")
    elif "runs" in meta:
        raise SpecError("'campaign.runs' is for sampling: random (a grid runs the product of its axes)")
    design, lhs_points = _mismatch_design(meta.get("mismatch_design", "product"))
    if design != ("product",) and sampling == "random":
        raise SpecError(
            f"'campaign.mismatch_design: {list(design)}' needs sampling: grid "
            "(random sampling draws every group's scale at once already)"
        )
    transient = _number("campaign.transient", meta.get("transient", 2.0))
    if not 0 <= transient < duration:
        raise SpecError(f"'campaign.transient' = {transient} must be in [0, duration)")

    seeds = parse_levels("seeds", doc.get("seeds", 1), kind="int", sampling=sampling, lo=0)

    # References (before the faults, which may pin one).
    refs_doc = doc.get("references", {"configured": {}})
    if not isinstance(refs_doc, Mapping) or not refs_doc:
        raise SpecError("'references' must map reference names to controller reference.* settings")
    references: dict[str, dict[str, Any]] = {}
    for name, sec in refs_doc.items():
        if not isinstance(sec, Mapping):
            raise SpecError(f"'references.{name}' must be a mapping of reference.* settings (e.g. {{type: saw}})")
        flat: dict[str, Any] = {}
        _flat("reference", sec, flat)
        references[str(name)] = flat
    ref_axis = parse_levels("reference", doc.get("reference", list(references)), kind="str").values
    for r in ref_axis:
        if r not in references:
            raise SpecError(f"'reference': '{r}' is not in 'references'{_hint(r, list(references))}")

    faults_doc = doc.get("faults")
    if not isinstance(faults_doc, Mapping) or not faults_doc:
        raise SpecError("'faults' must map class names to fault settings (kind: none for fault-free runs)")
    faults: list[FaultClass] = []
    kinds = (*FAULT_KINDS, NO_FAULT)
    for name, fd in faults_doc.items():
        where = f"faults.{name}"
        if not isinstance(fd, Mapping):
            raise SpecError(f"'{where}' must be a mapping (kind, sensor, magnitude, onset, ...)")
        _check_keys(where, fd, FAULT_KEYS)
        kind = fd.get("kind")
        if kind not in kinds:
            raise SpecError(
                f"'{where}.kind' = {kind!r} is unknown{_hint(str(kind), kinds)}; allowed: {', '.join(kinds)}"
            )
        ref = fd.get("reference")
        if ref is not None and ref not in references:
            raise SpecError(f"'{where}.reference': '{ref}' is not in 'references'{_hint(str(ref), list(references))}")
        weight = _number(f"{where}.weight", fd.get("weight", 1.0))
        if not weight > 0:
            raise SpecError(f"'{where}.weight' must be > 0")
        cls_seeds = (
            parse_levels(f"{where}.seeds", fd["seeds"], kind="int", sampling=sampling, lo=0) if "seeds" in fd else None
        )
        if kind == NO_FAULT:
            extra = sorted(set(fd) - {"kind", "reference", "weight", "seeds"})
            if extra:
                raise SpecError(f"'{where}': a fault-free class takes no {extra}")
            faults.append(FaultClass(str(name), NO_FAULT, reference=ref, weight=weight, seeds=cls_seeds))
            continue
        cls = FAULT_KINDS[str(kind)]
        sensor = fd.get("sensor", "position")
        if sensor not in SENSORS:
            raise SpecError(
                f"'{where}.sensor' = {sensor!r} is not a sensor{_hint(str(sensor), SENSORS)}; "
                f"allowed: {', '.join(SENSORS)}"
            )
        sensor = str(sensor)
        mkey = cls.KEYS[0].key if cls.KEYS else None
        magnitude = None
        if mkey is None:
            if "magnitude" in fd:
                raise SpecError(f"'{where}.magnitude': kind '{kind}' has no size")
        else:
            if "magnitude" not in fd:
                raise SpecError(f"'{where}.magnitude' (the fault's '{mkey}') is required for kind '{kind}'")
            magnitude = parse_levels(f"{where}.magnitude", fd["magnitude"], sampling=sampling)
        if "onset" not in fd:
            raise SpecError(f"'{where}.onset' (s of sim time) is required")
        onset = parse_levels(f"{where}.onset", fd["onset"], sampling=sampling, lo=0.0, hi=duration)
        end = _number(f"{where}.end", fd.get("end", math.inf))
        keys = fd.get("keys", {})
        if not isinstance(keys, Mapping):
            raise SpecError(f"'{where}.keys' must map further keys of kind '{kind}' to values")
        allowed = [k.key for k in cls.KEYS if k.key != mkey]
        _check_keys(f"{where}.keys", keys, allowed)
        faults.append(
            FaultClass(str(name), str(kind), sensor, mkey, magnitude, onset, end, ref, dict(keys), weight, cls_seeds)
        )
    if not any(f.kind == NO_FAULT or f.onset is not None for f in faults):
        raise SpecError("'faults' needs at least one class")

    model = _model_params()
    mis_doc = doc.get("mismatch", {}) or {}
    if not isinstance(mis_doc, Mapping):
        raise SpecError("'mismatch' must map group names to {params: [...], scale: levels}")
    groups: list[MismatchGroup] = []
    seen: dict[str, str] = {}
    for name, md in mis_doc.items():
        where = f"mismatch.{name}"
        if not isinstance(md, Mapping):
            raise SpecError(f"'{where}' must be a mapping {{params: [...], scale: levels}}")
        _check_keys(where, md, MISMATCH_KEYS)
        plist = md.get("params", [name])
        plist = [plist] if isinstance(plist, str) else list(plist)
        names: list[str] = []
        for pn in plist:
            full = str(pn) if str(pn).startswith("model.") else f"model.{pn}"
            if full not in model:
                raise SpecError(f"'{where}.params': '{pn}' is not a plant model parameter{_hint(full, list(model))}")
            if not isinstance(model[full], (int, float)) or isinstance(model[full], bool):
                raise SpecError(f"'{where}.params': '{full}' is not a scalar parameter (cannot be scaled)")
            if full in seen:
                raise SpecError(f"'{where}.params': '{full}' is scaled by group '{seen[full]}' already")
            seen[full] = str(name)
            names.append(full)
        if "scale" not in md:
            raise SpecError(f"'{where}.scale' (scale factors of the nominal values) is required")
        scale = parse_levels(f"{where}.scale", md["scale"], sampling=sampling, lo=1e-6)
        groups.append(MismatchGroup(str(name), tuple(names), scale))

    controllers = parse_levels("controllers", doc.get("controllers", "configured"), kind="str").values
    for c in controllers:
        if c not in ("configured", "belbic", "pid"):
            raise SpecError(f"'controllers': {c!r}{_hint(c, ('belbic', 'pid'))}; allowed: belbic, pid, configured")
    ftc = parse_levels("ftc", doc.get("ftc", True), kind="bool").values

    det = doc.get("detector")
    if not isinstance(det, Mapping) or "kappa" not in det:
        raise SpecError("'detector' needs 'kappa' (the thresholds to evaluate, m)")
    _check_keys("detector", det, DETECTOR_KEYS)
    kappas = _kappas(det["kappa"])
    pers = parse_levels("detector.persistence", det.get("persistence", 1), kind="int", lo=1).values
    target = _number("detector.target_false_alarm_rate", det.get("target_false_alarm_rate", 1.0))
    if not (target > 0 and math.isfinite(target)):
        raise SpecError("'detector.target_false_alarm_rate' must be > 0 (false alarms per hour)")

    params_doc = doc.get("params", {}) or {}
    if not isinstance(params_doc, Mapping):
        raise SpecError("'params' must map node names to parameter overrides")
    params: dict[str, dict[str, Any]] = {}
    for node, sec in params_doc.items():
        if node not in NODES:
            raise SpecError(f"'params': '{node}' is not a node{_hint(str(node), NODES)}; nodes: {', '.join(NODES)}")
        if not isinstance(sec, Mapping):
            raise SpecError(f"'params.{node}' must map parameter names to values")
        flat = {}
        _flat("", sec, flat)
        params[str(node)] = flat
    return CampaignSpec(
        name=p.stem,
        path=p,
        description=str(meta.get("description", "")),
        duration=duration,
        seed=seed,
        sampling=sampling,
        runs=runs,
        mismatch_design=design,
        transient=transient,
        seeds=seeds,
        faults=tuple(faults),
        mismatch=tuple(groups),
        references=references,
        reference_axis=tuple(ref_axis),
        controllers=tuple(controllers),
        ftc=tuple(ftc),
        detector=DetectorSweep(kappas, tuple(int(x) for x in pers), target),
        params=params,
        document=dict(doc),
        mismatch_points=lhs_points,
    )
