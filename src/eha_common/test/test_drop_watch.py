"""DropWatch (ROS-free): a topic whose samples are all dropped for one reason is reported, and cleared again."""

from __future__ import annotations

import pytest

from eha_common.drop_watch import (
    FOREIGN,
    NOT_ON_GRAPH,
    UNTAGGED,
    DropContext,
    DropWatch,
    Systematic,
    explain,
)

A = "/eha/ftc/feedback"


def test_the_docstring_example_enters_holds_through_silence_and_clears() -> None:
    w = DropWatch(window_s=0.5, min_drops=5, share=0.9)
    assert w.update(0.0, {A: {"off_grid": 0}}, {A: 0}) == ([], [])
    new, cleared = w.update(0.25, {A: {"off_grid": 250}}, {A: 0})
    assert new == [Systematic(A, "off_grid", 250, 250, 0.25)] and cleared == []
    assert w.update(0.5, {A: {"off_grid": 500}}, {A: 0}) == ([], [])
    assert w.active[A] == Systematic(A, "off_grid", 500, 500, 0.5)  # baseline t = 0: the window spans 0.5 s
    assert w.update(1.0, {A: {"off_grid": 500}}, {A: 0}) == ([], [])  # silent since 0.5 s: kept
    assert A in w.active
    assert w.update(1.5, {A: {"off_grid": 500}}, {A: 250}) == ([], [A])
    assert w.active == {}


def test_a_working_topic_with_some_drops_is_not_systematic() -> None:
    w = DropWatch(window_s=0.5, min_drops=5, share=0.9)
    w.update(0.0, {}, {A: 0})
    # 89 of 100 dropped: below the share. 4 of 4 dropped: below min_drops.
    assert w.update(0.25, {A: {FOREIGN: 89}}, {A: 11}) == ([], [])
    w2 = DropWatch(window_s=0.5, min_drops=5, share=0.9)
    w2.update(0.0, {}, {A: 0})
    assert w2.update(0.25, {A: {"old": 4}}, {A: 0}) == ([], [])
    # then nothing delivered: since t = 0, 180 of 191 (>= 90 %) dropped as foreign is systematic; two reasons
    # of 50 each are not (no single cause).
    assert w.update(0.5, {A: {FOREIGN: 180}}, {A: 11}) == ([Systematic(A, FOREIGN, 180, 191, 0.5)], [])
    w3 = DropWatch(window_s=0.5, min_drops=5, share=0.9)
    w3.update(0.0, {}, {A: 0})
    assert w3.update(0.25, {A: {FOREIGN: 50, "off_grid": 50}}, {A: 0}) == ([], [])


def test_a_change_of_reason_is_reported_again() -> None:
    w = DropWatch(window_s=0.5, min_drops=5, share=0.9)
    w.update(0.0, {}, {})
    assert w.update(0.25, {A: {FOREIGN: 100}}, {})[0][0].reason == FOREIGN
    w.update(0.5, {A: {FOREIGN: 200}}, {})
    # window from 0.5 s: only off_grid drops now
    new, _ = w.update(1.0, {A: {FOREIGN: 200, "off_grid": 300}}, {})
    assert new == [Systematic(A, "off_grid", 300, 300, 0.5)]


def test_bad_settings_are_refused() -> None:
    with pytest.raises(ValueError, match="window_s"):
        DropWatch(window_s=0.0)
    with pytest.raises(ValueError, match="min_drops"):
        DropWatch(min_drops=0)
    with pytest.raises(ValueError, match="share"):
        DropWatch(share=0.5)


def test_explanations_name_topic_reason_cause_and_fix() -> None:
    lock = DropContext(lockstep=True, dt_s=1e-3, tolerance_s=1.0, node="controller")
    text = explain(Systematic(A, "off_grid", 400, 400, 0.5), lock)
    assert text.startswith(f"{A}: 400 of 400 samples in the last 0.50 s dropped as off_grid")
    assert "not on the lockstep grid" in text and "clock_mode:=realtime" in text and "(controller)" in text
    rt = DropContext(lockstep=False, dt_s=1e-3, tolerance_s=1.0, node="observer")
    assert "clock_mode:=lockstep" in explain(Systematic(A, "ahead", 9, 9), rt)
    pinned = DropContext(
        lockstep=True,
        dt_s=1e-3,
        tolerance_s=1.0,
        node="controller",
        expected="/ftc_switch",
        source_key="sources.ftc_switch",
        foreign="/rogue",
    )
    text = explain(Systematic(A, FOREIGN, 10, 10), pinned)
    assert "publisher /rogue is not the configured source /ftc_switch" in text
    assert "set sources.ftc_switch:=rogue on this node (controller)" in text
    replay = explain(Systematic(A, FOREIGN, 10, 10), DropContext(**{**pinned.__dict__, "foreign": NOT_ON_GRAPH}))
    assert "not on this node's graph" in replay and "eha play --node-name" in replay and "not discovered yet" in replay
    untagged = explain(Systematic(A, FOREIGN, 10, 10), DropContext(**{**pinned.__dict__, "foreign": UNTAGGED}))
    assert "untagged samples" in untagged and "sources.ftc_switch:=" in untagged
