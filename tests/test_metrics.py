"""Metrics on hand-made attempt logs, including the edge cases."""

from __future__ import annotations

import pytest

from untwine.bench.metrics import AttemptRecord, compute_metrics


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
        rec(None, 0, duration=0.0),
    ]
    m = compute_metrics(log, parts_at_start=10)
    assert m.attempts == 6
    assert m.goal_attempts == 5  # picks, pulls and the attempt with no action; not the drop
    assert m.successes == 2
    assert m.success_rate == pytest.approx(2 / 5)
    assert m.completion == pytest.approx(2 / 10)
    assert m.action_efficiency == pytest.approx(2 / 6)
    assert m.failures == {"A": 2, "B": 1}
    assert m.actions == {"pick": 3, "drop": 1, "pull": 1, "none": 1}
    assert m.drop_rate == pytest.approx(1 / 6)
    assert m.pull_rate == pytest.approx(1 / 6)
    assert m.successful_pull_rate == pytest.approx(1 / 6)
    assert m.mpph == pytest.approx(2 / (50.0 / 3600))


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
