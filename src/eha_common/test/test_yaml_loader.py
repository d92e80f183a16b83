"""eha_common.schema._Loader (libyaml's parser where PyYAML has it) reads every shipped YAML file exactly as
the pure-Python SafeLoader with the same float resolver does, and keeps the YAML 1.2 floats and the errors."""

from __future__ import annotations

from pathlib import Path

import pytest
import yaml

from eha_common.errors import ConfigFileError
from eha_common.schema import _Loader, load_params_file

ROOT = Path(__file__).resolve().parents[3]


class _PurePythonLoader(yaml.SafeLoader):
    """The reference: PyYAML's own parser, with _Loader's implicit resolvers (the float one included)."""


_PurePythonLoader.yaml_implicit_resolvers = {k: list(v) for k, v in _Loader.yaml_implicit_resolvers.items()}


def _shipped_yaml() -> list[Path]:
    files = sorted((ROOT / "config").rglob("*.yaml"))
    assert len(files) >= 10, files
    return files


def test_every_shipped_file_reads_the_same() -> None:
    for path in _shipped_yaml():
        text = path.read_text()
        assert yaml.load(text, Loader=_Loader) == yaml.load(text, Loader=_PurePythonLoader), path


def test_libyaml_parser_in_use_where_available() -> None:
    base = yaml.CSafeLoader if getattr(yaml, "__with_libyaml__", False) else yaml.SafeLoader
    assert issubclass(_Loader, base)


def test_yaml_12_floats_and_plain_strings() -> None:
    doc = yaml.load("a: 1.5e9\nb: -2E-3\nc: .inf\nd: 1_000\ne: 1e3x\nf: [1, 2.0]\n", Loader=_Loader)
    assert doc == {"a": 1.5e9, "b": -2e-3, "c": float("inf"), "d": 1000, "e": "1e3x", "f": [1, 2.0]}
    assert isinstance(doc["a"], float) and isinstance(doc["d"], int)


def test_bad_yaml_is_named(tmp_path: Path) -> None:
    bad = tmp_path / "bad.yaml"
    bad.write_text("plant_sim:\n  ros__parameters: {a: [1, 2\n")
    with pytest.raises(ConfigFileError, match=r"bad\.yaml is not valid YAML"):
        load_params_file(bad, "plant_sim")
