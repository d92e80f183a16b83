"""The identified model as a ROS params file that plant_sim (`--params-file`) and the observer
(`plant_params_file`) both accept.

The observer builds its model from the complete `plant_sim: ros__parameters: model:` block of the file it is
given (eha_observer.config.load_plant_params validates every model parameter), so the overlay carries the
whole block: the identified values and, for every other parameter, the base model's value (commented as
such). For plant_sim the same file is an ordinary params file laid over config/plant_sim.yaml.
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import asdict
from pathlib import Path

from eha_bringup.identification.errors import IdentificationError
from eha_plant_sim.config import MODEL_SCHEMA, PlantParams

PLANT_NODE = "plant_sim"


def _fmt(value: object) -> str:
    if isinstance(value, tuple | list):
        return "[" + ", ".join(repr(float(v)) for v in value) + "]"
    return repr(float(value))  # type: ignore[arg-type]


def overlay_text(
    params: PlantParams,
    identified: Mapping[str, tuple[float, float]],
    not_identifiable: Mapping[str, str],
    sources: list[str],
    poorly_determined: Mapping[str, tuple[float, float]] | None = None,
    base_values: Mapping[str, object] | None = None,
) -> str:
    """YAML text: identified entries carry their standard error, the others say where their value comes from.

    base_values : the base's full plant_sim values; its `sample_period` and `command.out_of_range` are carried
        over, because the observer reads both from its plant_params_file (the sample period must match its own,
        the command policy is the plant's guard it replays).
    """
    poor = dict(poorly_determined or {})
    lines = [
        "# Plant model identified by `eha identify` (docs/identification.md) from:",
        *(f"#   {s}" for s in sources),
        "# Use: plant_sim --ros-args --params-file config/plant_sim.yaml --params-file THIS_FILE",
        "#      observer  --ros-args -p plant_params_file:=THIS_FILE",
        f"{PLANT_NODE}:",
        "  ros__parameters:",
        "    model:",
    ]
    values = asdict(params)
    for name, spec in MODEL_SCHEMA.specs.items():
        v = values[name]
        if name in identified:
            val, se = identified[name]
            note = f"identified, std error {se:.3g} {spec.unit}".rstrip()
            v = val
        elif name in poor:
            v, se = poor[name]
            note = f"NOT identifiable to the precision limit: estimate kept, std error {se:.3g} {spec.unit}".rstrip()
        elif name in not_identifiable:
            note = "NOT identifiable from these data: base value kept (" + not_identifiable[name] + ")"
        else:
            note = "base value (not fitted)"
        lines.append(f"      {name}: {_fmt(v)}  # {note}")
    if base_values is not None:
        if "sample_period" in base_values:
            lines.append(
                f"    sample_period: {_fmt(base_values['sample_period'])}  # s, the base's (the observer checks it)"
            )
        if "command.out_of_range" in base_values:
            lines += [
                "    command:",
                f"      out_of_range: {base_values['command.out_of_range']}  # the base's command policy",
            ]
    return "\n".join(lines) + "\n"


def write_overlay(path: Path, text: str, force: bool = False) -> Path:
    if path.exists() and not force:
        raise IdentificationError(f"output {path} exists; pass --force to overwrite it")
    if not path.parent.is_dir():
        raise IdentificationError(f"output directory {path.parent} does not exist")
    path.write_text(text)
    return path
