"""`eha bench graph`'s lockstep rate from the plant's step reports (ROS-free): hand-computed windows."""

from __future__ import annotations

import pytest

from eha_bringup.bench.graph import steady_rate

S = 1_000_000_000  # ns


def test_rate_between_the_first_and_last_report_of_the_running_loop() -> None:
    # 0 (not started yet), 150 and 650 steps 0.25 s apart, then the report that saw the end (1000 = steps),
    # which may include idle time after it: (650 - 150) / 0.25 s = 2000 steps/s
    reports = [(0, 0), (S // 10, 150), (S // 10 + S // 4, 650), (S, 1000)]
    assert steady_rate(reports, 1000) == pytest.approx(2000.0)


def test_reports_out_of_order_are_sorted_by_time() -> None:
    reports = [(3 * S, 900), (S, 100), (2 * S, 500)]
    assert steady_rate(reports, 1000) == pytest.approx(400.0)  # (900 - 100) / 2 s


@pytest.mark.parametrize(
    "reports",
    [
        [],
        [(S, 100)],  # one report: no window
        [(0, 0), (S, 1000)],  # only the start and the end
        [(S, 100), (S, 200)],  # no time between them
    ],
)
def test_no_window_gives_none(reports: list[tuple[int, int]]) -> None:
    assert steady_rate(reports, 1000) is None
