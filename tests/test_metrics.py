"""Metrics on hand-made attempt logs, including the edge cases."""

from __future__ import annotations

import dataclasses

import pytest

from untwine.bench.metrics import AttemptRecord, compute_metrics
from untwine.cell import failure_label


def rec(kind: str | None, n: int, duration: float = 10.0, compute: float = 0.0) -> AttemptRecord:
    failure = None if kind == "drop" or n == 1 else ("A" if n == 0 else "B")
    return AttemptRecord("ep", 0, kind, n, failure, duration, compute)


def test_mixed_log() -> None:
    log = [
        rec("pick", 1),
        rec("pick", 0),
        rec("pick", 2),
        rec("drop", 3),
        rec("pull", 1),
        rec(None, 0, duration=0.0, compute=5.0),
    ]
    m = compute_metrics(log, parts_at_start=10)
    assert m.attempts == 6
    assert m.goal_attempts == 4  # picks and pulls (thesis 3.5.1): not the drop, not "no action"
    assert m.successes == 2
    assert m.success_rate == pytest.approx(2 / 4)
    assert m.completion == pytest.approx(2 / 10)
    assert m.action_efficiency == pytest.approx(2 / 5)  # over picks + drops + pulls
    assert m.failures == {"A": 1, "B": 1}
    assert m.actions == {"pick": 3, "drop": 1, "pull": 1, "none": 1}
    assert m.drop_rate == pytest.approx(1 / 5)
    assert m.pull_rate == pytest.approx(1 / 5)
    assert m.successful_pull_rate == pytest.approx(1 / 5)
    assert m.motion_s == pytest.approx(50.0) and m.compute_s == pytest.approx(5.0)
    assert m.mpph == pytest.approx(2 / (55.0 / 3600))  # the idle decision's time counts


def test_no_action_attempts_change_no_rate() -> None:
    """A policy that found nothing to do executed nothing: only completion and MPPH see it."""
    log = [rec("pick", 1), rec("pick", 0)]
    idle = [rec(None, 0, duration=0.0, compute=1.0)] * 3
    a, b = compute_metrics(log, 4), compute_metrics(log + idle, 4)
    assert (b.goal_attempts, b.success_rate, b.action_efficiency) == (2, 0.5, 0.5)
    assert (a.success_rate, a.action_efficiency, a.failures) == (0.5, 0.5, b.failures)
    assert b.attempts == 5 and b.actions["none"] == 3 and b.mpph < a.mpph


def test_completion_is_capped_at_one() -> None:
    """More successes than parts at the start (the replenish task drops parts back into
    the bin) never give a completion above 100 %."""
    m = compute_metrics([rec("pick", 1)] * 5, parts_at_start=3)
    assert m.completion == 1.0 and m.success_rate == 1.0
    assert compute_metrics([rec("pick", 1)] * 3, parts_at_start=4).completion == pytest.approx(0.75)


def test_zero_goal_attempts() -> None:
    m = compute_metrics([rec("drop", 2), rec("drop", 1)], parts_at_start=5)
    assert m.goal_attempts == 0
    assert m.success_rate is None  # nothing to divide by: not measured, not 0
    assert m.completion == 0.0 and m.action_efficiency == 0.0
    assert m.failures == {"A": 0, "B": 0}


def test_empty_log_has_null_rates() -> None:
    m = compute_metrics([], parts_at_start=0)
    assert m.attempts == 0
    assert (m.success_rate, m.completion, m.action_efficiency, m.mpph) == (None,) * 4
    assert (m.drop_rate, m.pull_rate, m.successful_pull_rate) == (None,) * 3


def test_invalid_attempts_are_counted_apart() -> None:
    bad = AttemptRecord("ep", 2, "pick", 0, None, 0.0, 0.1, valid=False)
    m = compute_metrics([rec("pick", 1), rec("pick", 0), bad], parts_at_start=4)
    assert m.attempts == 2 and m.invalid_attempts == 1
    assert m.success_rate == pytest.approx(0.5) and m.failures == {"A": 1, "B": 0}
    only_bad = compute_metrics([bad], parts_at_start=4)
    assert only_bad.success_rate is None and only_bad.invalid_attempts == 1


def test_all_failures() -> None:
    m = compute_metrics([rec("pick", 0), rec("pick", 3), rec("pull", 0)], parts_at_start=20)
    assert m.successes == 0 and m.success_rate == 0.0 and m.mpph == 0.0
    assert m.failures == {"A": 2, "B": 1}


def test_all_successes_and_compute_time_in_mpph() -> None:
    m = compute_metrics([rec("pick", 1, 9.0, 1.0)] * 4, parts_at_start=4)
    assert m.success_rate == 1.0 and m.completion == 1.0 and m.action_efficiency == 1.0
    assert m.mpph == pytest.approx(360.0)


def test_round_trip() -> None:
    r = rec("pull", 1)
    assert AttemptRecord.from_dict(r.to_dict()) == r


def test_counts_by_kind_and_the_dict_form() -> None:
    """Each failure and each pull counted once; a kind the metrics do not know (a new
    primitive) is counted under its own name; ``to_dict`` holds every field."""
    log = [rec("pull", 1), rec("pull", 0), rec("pick", 1), rec("pick", 1)]
    log += [rec("pick", 2), rec("pull", 3), rec("swing", 0)]
    m = compute_metrics(log, parts_at_start=9)
    assert m.failures == {"A": 1, "B": 2}
    assert m.actions == {"pick": 3, "drop": 0, "pull": 3, "none": 0, "swing": 1}
    assert m.successful_pull_rate == pytest.approx(1 / 7)
    assert m.parts_at_start == 9
    d = m.to_dict()
    assert d["parts_at_start"] == 9 and d["failures"] == m.failures
    assert set(d) == {f.name for f in dataclasses.fields(m)}


def test_failure_labels() -> None:
    assert [failure_label(n) for n in range(4)] == ["A", None, "B", "B"]


def test_harness_metrics_count_recoveries_grasps_dragged_out_parts_and_complexity() -> None:
    """Four harness attempts (each counted by hand): an a_dl success that dragged two
    harnesses out, an a_tfs that lifted two (B), an a_h whose load force recovery put back
    (not a goal attempt, but a grasp that took something), an a_f that took nothing (A)."""

    def rec(kind: str, n: int, **info: object) -> AttemptRecord:
        return AttemptRecord("e", 0, kind, n, None, 2.0, 0.5, info=dict(info))

    records = [
        rec("a_dl", 1, outside=2),
        rec("a_tfs", 2),
        rec("a_h", 2, recovered=True),
        rec("a_f", 0, outside=1),
    ]
    m = compute_metrics(records, parts_at_start=1)
    assert (m.goal_attempts, m.successes, m.recovered) == (3, 1, 1)
    assert m.grasp_successes == 1 + 2  # the recovered one, and the two goal attempts with a load
    assert m.dragged_out == 3 and m.failures == {"A": 1, "B": 1}
    assert m.successes_alone == 0  # the one success dragged two out
    alone = compute_metrics([*records, rec("a_hs", 1)], parts_at_start=2)
    assert (alone.successes, alone.successes_alone) == (2, 1)
    assert m.mean_complexity == pytest.approx((0 + 6 + 1 + 3) / 4)
    assert m.primitives == {"lift": 1, "circle": 3, "swing": 0, "regrasp": 0}
    assert m.loop_steps == {} and m.loop_failures == {
        "grasp": 1,
        "swing": 0,
        "regrasp": 0,
        "recovery": 1,
    }
    assert m.completion == 1.0
    assert compute_metrics(records, parts_at_start=0).completion is None
    assert compute_metrics(records[:1], parts_at_start=1).completion == 1.0
    assert compute_metrics([rec("pick", 1)], 1).mean_complexity is None


def test_loop_counts_without_a_primitive_s_key_mean_none_of_it() -> None:
    """Closed-loop records whose counts name only what they did: a plain lift ({}), a swing
    alone, a regrasp alone; failures by mode, two of each counted twice."""

    def loop(n: int, counts: dict) -> AttemptRecord:
        return AttemptRecord(
            "e", 0, "loop", n, None, 1.0, 0.0, info={"closed_loop": {"counts": counts}}
        )

    records = [
        loop(1, {}),
        loop(0, {"swing": 1}),
        loop(0, {"swing": 2}),
        loop(0, {"regrasp": 1}),
        loop(0, {"regrasp": 1}),
        loop(0, {}),
        loop(0, {}),
        loop(2, {}),
        loop(3, {}),
    ]
    m = compute_metrics(records, parts_at_start=9)
    assert m.primitives == {"lift": 5, "circle": 0, "swing": 2, "regrasp": 2}
    assert m.loop_failures == {"grasp": 2, "swing": 2, "regrasp": 2, "recovery": 2}
    assert m.loop_steps == {"swing": 3, "regrasp": 2}
