"""README's topic table covers every topic of eha_common.topics (the hardware-driver contract)."""

from __future__ import annotations

from pathlib import Path

from eha_common import topics


def test_readme_lists_every_topic_with_type_and_qos() -> None:
    readme = (Path(__file__).resolve().parents[3] / "README.md").read_text()
    section = readme.split("## Topics", 1)[1].split("\n## ", 1)[0]
    rows = {line.split("|")[1].strip().strip("`"): line for line in section.splitlines() if line.startswith("| `/")}
    names = {v for k, v in vars(topics).items() if k.isupper() and isinstance(v, str) and v.startswith("/")}
    assert names <= set(rows), sorted(names - set(rows))
    for name in (topics.POSITION, *topics.PRESSURES):
        assert "| sensor |" in rows[name] and "1 kHz" in rows[name]
    assert "| reliable |" in rows[topics.COMMAND] and "| reliable |" in rows[topics.TRUTH]
