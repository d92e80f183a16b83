"""`eha bench recorder`: one JSON line with the recorder's throughput against the count-only baseline."""

from __future__ import annotations

import json

import pytest

from eha_bringup.cli import main

pytestmark = pytest.mark.ros


def test_recorder_bench_prints_one_json_line(capfd: pytest.CaptureFixture[str]) -> None:
    # capfd, not capsys: EventsExecutor enables faulthandler, which needs a real stderr file descriptor.
    assert main(["bench", "recorder", "--messages", "400", "--topics", "2", "--burst", "100"]) == 0
    lines = capfd.readouterr().out.splitlines()
    assert len(lines) == 1
    r = json.loads(lines[0])
    assert r["target"] == "recorder" and r["messages"] == 800  # every message recorded
    assert r["recorder_msgs_per_s"] > 0 and r["baseline_msgs_per_s"] > 0 and r["overhead_ratio"] > 0
    # JointState ['piston'] pos + vel: 60-byte CDR + 31-byte MCAP message record + index/summary share
    assert 90 < r["bag_bytes_per_message"] < 200


def test_recorder_bench_checks_its_options(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["bench", "recorder", "--messages", "0"]) == 2
    assert "--messages must be >= 1" in capsys.readouterr().err
