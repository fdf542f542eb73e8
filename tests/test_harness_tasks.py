"""Table 4.4's tasks: consecutive and randomized picking of harnesses, their metrics and
the thesis's figures beside ours."""

from __future__ import annotations

import json
from pathlib import Path

import pytest

from untwine.bench.metrics import compute_metrics
from untwine.bench.thesis import table_4_4_column, thesis_value
from untwine.cell import AttemptRecord
from untwine.cli import main


def _rec(kind: str, n: int, recovered: bool | None = None, outside: int = 0) -> AttemptRecord:
    info: dict = {}
    if recovered is not None:
        info["recovered"] = recovered
    if outside:
        info["outside"] = outside
    failure = None if n == 1 else ("A" if n == 0 else "B")
    return AttemptRecord("ep", 0, kind, n, failure, 8.0, 0.1, info=info)


def test_a_recovered_attempt_is_no_place_attempt() -> None:
    log = [
        _rec("a_dl", 1),
        _rec("a_tfs", 1, recovered=False),
        _rec("a_tfs", 0, recovered=True),  # two hung on: put back
        _rec("a_h", 2, outside=1),
        _rec("a_hs", 0),
    ]
    m = compute_metrics(log, parts_at_start=5)
    assert m.goal_attempts == 4 and m.successes == 2
    assert m.success_rate == pytest.approx(2 / 4)
    assert m.recovered == 1 and m.dragged_out == 1
    assert m.grasp_successes == 4  # everything that lifted something, the put-back too
    assert m.action_efficiency == pytest.approx(2 / 5)  # every executed attempt
    assert m.mean_complexity == pytest.approx((0 + 6 + 6 + 1 + 2) / 5)
    assert m.failures == {"A": 1, "B": 1}
    rigid = compute_metrics([AttemptRecord("ep", 0, "pick", 1, None, 5.0, 0.1)], 1)
    assert rigid.mean_complexity is None and rigid.recovered == 0


@pytest.mark.parametrize(
    ("task", "parts", "column"),
    [
        ("consecutive", 5, "5"),
        ("consecutive", 10, "10"),
        ("consecutive", 12, None),
        ("randomized", 19, "18-20"),
        ("randomized", 21, "20-22"),
        ("randomized", 25, "22-25"),
        ("randomized", 30, None),
    ],
)
def test_table_4_4_columns(task: str, parts: int, column: str | None) -> None:
    assert table_4_4_column(task, parts) == column


def test_table_4_4_values() -> None:
    assert thesis_value("consecutive", "success_rate", "dl", "harness_74", 15) == 56.0
    assert thesis_value("consecutive", "mpph", "asp_fm", "harness_74", 10) == 140.0
    assert thesis_value("randomized", "mean_complexity", "asp_fm_r", "x", 23) == 4.6
    assert thesis_value("randomized", "success_rate", "tfs", "x", 23) is None  # not run there
    assert thesis_value("consecutive", "success_rate", "dl", "x", None) is None


@pytest.mark.parametrize("task", ["consecutive", "randomized"])
def test_harness_task_runs_and_reports(task: str, tmp_path: Path, capsys) -> None:  # noqa: ANN001
    out = tmp_path / "run.json"
    args = ["bench", "--task", task, "--policy", "dl", "--shapes", "harness_45", "--parts",
            "2", "--attempts", "2", "--workers", "1", "--seed", "1", "--json", str(out),
            "--report", str(tmp_path / "report")]  # fmt: skip
    assert main(args) == 0
    doc = json.loads(out.read_text())
    (row,) = doc["results"]
    assert row["task"] == task and row["parts"] == 2 and row["attempts"] >= 1
    assert row["mean_complexity"] == 0.0  # dl lifts directly
    assert all(a["kind"] == "a_dl" for a in doc["attempts"])
    if task == "randomized":  # every attempt meets the full bin again
        assert row["attempts"] == 2
    report = (tmp_path / "report" / "README.md").read_text()
    assert f"### {task}: Average action complexity" in report
    assert "Success rate (%)" in capsys.readouterr().out


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["--task", "consecutive", "--shapes", "u_bolt"], "works on wire harnesses"),
        (["--task", "empty", "--shapes", "u_bolt", "--policy", "tfs"], "acts on wire harnesses"),
    ],
)
def test_harness_tasks_refuse_rigid_parts(args: list[str], message: str, capsys) -> None:  # noqa: ANN001
    assert main(["bench", *args, "--workers", "1"]) == 2
    assert message in capsys.readouterr().err
