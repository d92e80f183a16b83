"""What `eha tune` is asked to do, from the command line and/or a YAML file (ROS-free, validated).

YAML (every key optional; command-line options override it; unknown keys are rejected by name):

    bags: [bags/run_nofault, bags/run_step]        # used when no BAG is given on the command line
    kappa: auto                                    # or [0.01, 0.02, 0.03] or {start: 0.005, stop: 0.05, num: 50,
                                                   #    spacing: log}   (m)
    persistence: [1, 5, 20]                        # samples
    q_scale: [0.5, 1.0, 2.0]                       # x Q_c^a of the observer parameters
    r_scale: [1.0]                                 # x R_k
    margin: 0.2                                    # seed rule: kappa = bound (1 + margin)
    target_rate: 1.0                               # false alarms per hour
    settle: 0.5                                    # s after a fault ends that are not fault-free evidence
    merge_gap: 0.1                                 # s: faults closer than this are one fault
    initial: auto                                  # replay start: auto | config | recording (sweep.segment_start)
    params_file: config/observer.yaml              # observer parameters (ROS params file)
    params: {calibration_time: 1.0}                # observer parameter overrides
    labels:                                        # per bag (directory name): user windows, s since its
      hw_run_3: {fault_free: [[0, 120]], faults: [[130, 140]]}   # first sample; replace the ground truth

Command-line forms: kappa 'auto' | 'a,b,c' | 'start:stop:num' (with --kappa-spacing lin|log); lists 'a,b,c';
windows '[BAG=]START:END[,START:END...]' (no BAG= : every bag given).
"""

from __future__ import annotations

import difflib
import math
from collections.abc import Mapping, Sequence
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import numpy as np

from eha_bringup.tuning.sweep import INITIAL_RULES, LabelSpec, TuningError, Window

YAML_KEYS = (
    "bags",
    "kappa",
    "persistence",
    "q_scale",
    "r_scale",
    "margin",
    "target_rate",
    "settle",
    "merge_gap",
    "initial",
    "params_file",
    "params",
    "labels",
)


def _float(text: Any, what: str) -> float:
    if isinstance(text, bool):
        raise TuningError(f"{what}: {text!r} is not a number")
    try:
        v = float(text)
    except (TypeError, ValueError):
        raise TuningError(f"{what}: {text!r} is not a number") from None
    if not math.isfinite(v):
        raise TuningError(f"{what}: {text!r} is not finite")
    return v


def kappa_range(start: float, stop: float, num: int, spacing: str = "lin") -> tuple[float, ...]:
    if not (0 < start < stop) or num < 2:
        raise TuningError(f"kappa range needs 0 < start < stop and num >= 2, got {start}:{stop}:{num}")
    if spacing not in ("lin", "log"):
        raise TuningError(f"kappa spacing must be 'lin' or 'log', got {spacing!r}")
    vals = np.geomspace(start, stop, num) if spacing == "log" else np.linspace(start, stop, num)
    return tuple(float(v) for v in vals)


def parse_kappas(spec: Any, spacing: str = "lin") -> tuple[float, ...] | None:
    """None for 'auto'; a tuple of thresholds (m) otherwise (module docstring for the forms)."""
    if spec is None or (isinstance(spec, str) and spec.strip().lower() == "auto"):
        return None
    if isinstance(spec, Mapping):
        extra = set(spec) - {"start", "stop", "num", "spacing"}
        if extra:
            raise TuningError(f"kappa range: unknown key(s) {sorted(extra)}; allowed: start, stop, num, spacing")
        try:
            return kappa_range(
                _float(spec["start"], "kappa start"),
                _float(spec["stop"], "kappa stop"),
                int(spec["num"]),
                str(spec.get("spacing", spacing)),
            )
        except KeyError as exc:
            raise TuningError(f"kappa range: missing key {exc}") from None
    if isinstance(spec, str) and ":" in spec:
        parts = spec.split(":")
        if len(parts) != 3:
            raise TuningError(f"kappa range '{spec}' must be START:STOP:NUM (m, m, count)")
        num = _float(parts[2], "kappa range count")
        if not num.is_integer():
            raise TuningError(f"kappa range count '{parts[2]}' must be an integer")
        return kappa_range(_float(parts[0], "kappa start"), _float(parts[1], "kappa stop"), int(num), spacing)
    items = spec.split(",") if isinstance(spec, str) else list(spec) if isinstance(spec, Sequence) else [spec]
    vals = tuple(_float(v, "kappa") for v in items if not (isinstance(v, str) and not v.strip()))
    if not vals or not all(v > 0 for v in vals):
        raise TuningError(f"kappa values must be > 0 m, got {spec!r}")
    return vals


def parse_floats(spec: Any, what: str) -> tuple[float, ...]:
    items = spec.split(",") if isinstance(spec, str) else list(spec) if isinstance(spec, Sequence) else [spec]
    vals = tuple(_float(v, what) for v in items if not (isinstance(v, str) and not v.strip()))
    if not vals:
        raise TuningError(f"{what}: empty list")
    return vals


def parse_ints(spec: Any, what: str) -> tuple[int, ...]:
    vals = parse_floats(spec, what)
    if not all(v.is_integer() and v >= 1 for v in vals):
        raise TuningError(f"{what}: values must be integers >= 1, got {spec!r}")
    return tuple(int(v) for v in vals)


def parse_windows(spec: str) -> tuple[str | None, tuple[Window, ...]]:
    """'[BAG=]S:E[,S:E]' -> (bag name or None, windows)."""
    bag: str | None = None
    body = spec
    if "=" in spec:
        bag, body = spec.split("=", 1)
        bag = bag.strip() or None
    wins = []
    for part in body.split(","):
        if not part.strip():
            continue
        se = part.split(":")
        if len(se) != 2:
            raise TuningError(f"time window '{part}' must be START:END in s (e.g. 2:30)")
        wins.append(Window(_float(se[0], "window start"), _float(se[1], "window end") if se[1].strip() else math.inf))
    if not wins:
        raise TuningError(f"no time window in '{spec}'")
    return bag, tuple(wins)


def _yaml_windows(value: Any, what: str) -> tuple[Window, ...]:
    if not isinstance(value, Sequence) or isinstance(value, str):
        raise TuningError(f"{what}: expected a list of [start, end] pairs (s)")
    out = []
    for w in value:
        if not isinstance(w, Sequence) or isinstance(w, str) or len(w) != 2:
            raise TuningError(f"{what}: window {w!r} is not a [start, end] pair")
        out.append(Window(_float(w[0], what), _float(w[1], what)))
    return tuple(out)


@dataclass
class TuneSpec:
    """Merged YAML + command line (None = use the default)."""

    bags: list[str] = field(default_factory=list)
    kappa: Any = None
    persistence: tuple[int, ...] | None = None
    q_scale: tuple[float, ...] | None = None
    r_scale: tuple[float, ...] | None = None
    margin: float | None = None
    target_rate: float | None = None
    settle: float | None = None
    merge_gap: float | None = None
    initial: str | None = None
    params_file: str | None = None
    params: dict[str, Any] = field(default_factory=dict)
    labels: dict[str, LabelSpec] = field(default_factory=dict)


def load_yaml(path: str | Path) -> TuneSpec:
    """Read a tune YAML file (module docstring); TuningError naming the file and the offending key."""
    import yaml

    p = Path(path)
    try:
        doc = yaml.safe_load(p.read_text())
    except OSError as exc:
        raise TuningError(f"cannot read tune file {p}: {exc.strerror}") from None
    except yaml.YAMLError as exc:
        raise TuningError(f"tune file {p} is not valid YAML: {exc}") from None
    if doc is None:
        doc = {}
    if not isinstance(doc, Mapping):
        raise TuningError(f"tune file {p} must be a mapping of the keys {', '.join(YAML_KEYS)}")
    for key in doc:
        if key not in YAML_KEYS:
            close = difflib.get_close_matches(str(key), YAML_KEYS, n=1)
            hint = f" (did you mean '{close[0]}'?)" if close else ""
            raise TuningError(f"tune file {p}: unknown key '{key}'{hint}; known: {', '.join(YAML_KEYS)}")
    spec = TuneSpec()
    try:
        if "bags" in doc:
            spec.bags = [str(b) for b in doc["bags"]]
        if "kappa" in doc:
            spec.kappa = parse_kappas(doc["kappa"]) if doc["kappa"] != "auto" else "auto"
        if "persistence" in doc:
            spec.persistence = parse_ints(doc["persistence"], "persistence")
        if "q_scale" in doc:
            spec.q_scale = parse_floats(doc["q_scale"], "q_scale")
        if "r_scale" in doc:
            spec.r_scale = parse_floats(doc["r_scale"], "r_scale")
        for key in ("margin", "target_rate", "settle", "merge_gap"):
            if key in doc and doc[key] is not None:
                setattr(spec, key, _float(doc[key], key))
        if "initial" in doc:
            if doc["initial"] not in INITIAL_RULES:
                raise TuningError(f"'initial' must be one of {', '.join(INITIAL_RULES)}; got {doc['initial']!r}")
            spec.initial = str(doc["initial"])
        if "params_file" in doc:
            spec.params_file = str(doc["params_file"])
        if "params" in doc:
            if not isinstance(doc["params"], Mapping):
                raise TuningError("'params' must map observer parameter names to values")
            spec.params = dict(doc["params"])
        for name, lab in (doc.get("labels") or {}).items():
            if not isinstance(lab, Mapping) or set(lab) - {"fault_free", "faults"}:
                raise TuningError(f"labels of '{name}': expected a mapping with 'fault_free' and/or 'faults'")
            spec.labels[str(name)] = LabelSpec(
                _yaml_windows(lab["fault_free"], f"labels.{name}.fault_free") if "fault_free" in lab else None,
                _yaml_windows(lab["faults"], f"labels.{name}.faults") if "faults" in lab else None,
            )
    except TuningError as exc:
        raise TuningError(f"tune file {p}: {exc}") from None
    return spec


def add_window_labels(
    labels: dict[str, LabelSpec], specs: Sequence[str], names: Sequence[str], kind: str
) -> dict[str, LabelSpec]:
    """Merge '--fault-free' / '--fault-window' options (kind 'fault_free' / 'faults') into per-bag labels."""
    out = dict(labels)
    for s in specs:
        bag, wins = parse_windows(s)
        targets = [bag] if bag is not None else list(names)
        for name in targets:
            if name not in names:
                raise TuningError(f"window '{s}': no bag named '{name}' (bags: {', '.join(names)})")
            cur = out.get(name, LabelSpec())
            prev = getattr(cur, kind) or ()
            out[name] = LabelSpec(
                fault_free=(prev + wins) if kind == "fault_free" else cur.fault_free,
                faults=(prev + wins) if kind == "faults" else cur.faults,
            )
    return out
