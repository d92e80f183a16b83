"""Issue 26, small items: table commands write results, not tracked docs, by default; overlay titles and legends
tell runs apart; docs/campaign.md's onsets are the spec's; `eha bench --help` shows what a user needs."""

from __future__ import annotations

import json
import re
from pathlib import Path

import pytest
import yaml

from eha_bringup.cli import main
from eha_bringup.commands.bench import BENCH_TARGETS
from eha_bringup.results.plots import overlay_labels, overlay_title

REPO = Path(__file__).resolve().parents[1]


def test_compare_controllers_writes_results_not_docs(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch, capsys: pytest.CaptureFixture[str]
) -> None:
    doc = REPO / "docs" / "controller.md"
    before = doc.read_bytes()
    monkeypatch.chdir(tmp_path)
    assert main(["compare-controllers", "--duration", "2", "--trajectories", "sine"]) == 0
    printed = capsys.readouterr().out
    assert doc.read_bytes() == before  # the tracked doc is untouched without --write-docs
    (out,) = (tmp_path / "results").glob("compare-controllers-*")
    rows = json.loads((out / "rows.json").read_text())
    assert [(r["trajectory"], r["controller"]) for r in rows] == [("sine", "belbic"), ("sine", "pid")]
    table = (out / "table.md").read_text()
    assert table in printed and f"| sine | BELBIC | {rows[0]['rmse'] * 1e3:.2f} |" in table
    # --write-docs PATH refreshes exactly that file between its markers.
    mine = tmp_path / "mine.md"
    mine.write_text("a\n<!-- compare-controllers:begin -->\nold\n<!-- compare-controllers:end -->\nb\n")
    args = ["compare-controllers", "--duration", "2", "--trajectories", "sine", "-o", "r2", "--write-docs", str(mine)]
    assert main(args) == 0
    text = mine.read_text()
    assert "old" not in text and f"| sine | BELBIC | {rows[0]['rmse'] * 1e3:.2f} |" in text
    assert (tmp_path / "r2" / "table.md").read_text() in text


def test_faults_writes_results_not_docs(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    doc = REPO / "docs" / "faults.md"
    before = doc.read_bytes()
    monkeypatch.chdir(tmp_path)
    assert main(["faults", "--variant", "step", "--duration", "6", "--onset", "3"]) == 0
    assert doc.read_bytes() == before
    (out,) = (tmp_path / "results").glob("faults-*")
    (row,) = json.loads((out / "rows.json").read_text())
    assert row["variant"] == "step" and row["ok"] and 3.0 <= row["onset_s"] <= 3.002
    assert "| `step` | step +0.1 m | 3.000 |" in (out / "table.md").read_text()
    # --write-docs without its markers is refused before any run, naming the file.
    bare = tmp_path / "bare.md"
    bare.write_text("no markers\n")
    assert main(["faults", "--variant", "step", "--duration", "6", "--write-docs", str(bare)]) == 2
    assert bare.read_text() == "no markers\n"


def test_overlay_labels_tell_repeated_variants_apart() -> None:
    assert overlay_labels(["ftc_on", "ftc_off"], ["a__ftc_on", "a__ftc_off"]) == ["ftc_on", "ftc_off"]
    labels = overlay_labels(["ftc_on", "ftc_on"], ["additive_sine__ftc_on", "additive_sine__ftc_on_2"])
    assert labels == ["ftc_on (additive_sine__ftc_on)", "ftc_on (additive_sine__ftc_on_2)"]
    assert overlay_title("additive_sine", labels) == (
        "additive_sine: ftc_on (additive_sine__ftc_on), ftc_on (additive_sine__ftc_on_2)"
    )
    # Same variant and same bag name (two folders): still distinct.
    twins = overlay_labels(["ftc_on", "ftc_on"], ["run", "run"])
    assert len(set(twins)) == 2
    # A by-hand bag: no scenario, no variant -> titled and labelled by its bag name.
    assert overlay_labels([""], ["manual2"]) == ["manual2"]
    assert overlay_title("", ["manual2"]) == "manual2"
    with pytest.raises(ValueError, match="2 variants for 1 bag names"):
        overlay_labels(["a", "b"], ["x"])


def test_report_title_of_repeated_and_by_hand_runs() -> None:
    """The report's figure titles (results/report.py) come from these labels."""
    from types import SimpleNamespace

    from eha_bringup.results.report import _title

    runs = [SimpleNamespace(scenario="additive_sine", variant="ftc_on", name=n) for n in ("r1", "r2")]
    assert _title(runs) == "additive_sine: ftc_on (r1), ftc_on (r2)"  # type: ignore[arg-type]
    assert _title([SimpleNamespace(scenario="", variant="", name="manual2")]) == "manual2"  # type: ignore[list-item]


def test_campaign_doc_onsets_match_the_spec() -> None:
    spec = yaml.safe_load((REPO / "config" / "campaigns" / "seed_faults.yaml").read_text())
    onsets = {float(f["onset"]) for f in spec["faults"].values()}
    text = (REPO / "docs" / "campaign.md").read_text()
    section = text.split("## The shipped campaign", 1)[1].split("\n## ", 1)[0]
    stated = {float(x) for x in re.findall(r"from (\d+(?:\.\d+)?) s", section)}
    assert stated == onsets == {9.0}, (stated, onsets)


def test_bench_help_lists_targets_not_internals(capsys: pytest.CaptureFixture[str]) -> None:
    with pytest.raises(SystemExit) as exit_info:
        main(["bench", "--help"])
    assert exit_info.value.code == 0
    out = capsys.readouterr().out
    for internal in ("BENCH_TARGETS", "add_arguments", "target_args", "module path", "argparse"):
        assert internal not in out
    for name in BENCH_TARGETS:
        assert re.search(rf"^\s+{re.escape(name)}\s+\S", out, re.M), name
    # A target's own options still reach it.
    with pytest.raises(SystemExit) as exit_info:
        main(["bench", "plant", "--help"])
    assert exit_info.value.code == 0 and "--baseline-seconds" in capsys.readouterr().out
