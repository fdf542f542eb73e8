"""Table 5.1's tasks (issue 14): emptying and standard with the closed loop, the attempts
per primitive and the failure modes of table 5.3, the thesis's figures beside ours."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import numpy as np
import pytest

from untwine.bench.metrics import compute_metrics
from untwine.bench.report import table_5_1_rows, table_5_3_rows
from untwine.bench.tasks import EpisodeSpec, Standard, default_counts, task_hooks
from untwine.bench.thesis import TABLE_5_3, table_5_1, thesis_value
from untwine.cell import AttemptRecord, Observation
from untwine.cli import main
from untwine.episode import EmptyBin, Step
from untwine.policies.base import Decision
from untwine.vision.depth import DepthFrame


def _loop(n: int, swing: int = 0, regrasp: int = 0) -> AttemptRecord:
    counts = {"lift": 1, "stop": swing, "swing": swing, "regrasp": regrasp, "spin": 1}
    info = {"closed_loop": {"counts": {**counts, "transport": 1}, "result": "finish"}}
    return AttemptRecord("ep", 0, "loop", n, None if n == 1 else "A", 20.0, 0.1, info=info)


def test_primitives_and_failure_modes_are_counted_per_attempt() -> None:
    log = [
        _loop(1),  # a clean lift
        _loop(1, swing=2),
        _loop(1, swing=1, regrasp=1),
        _loop(0),  # the grasp took nothing: (A) grasp
        _loop(0, swing=3),  # (B) swing
        _loop(0, swing=1, regrasp=1),  # (C) regrasp
        _loop(2, swing=1),  # (D) two through the force monitoring: recovery
        AttemptRecord("ep", 0, "a_dl", 1, None, 5.0, 0.1),
        AttemptRecord("ep", 0, "a_tfs", 1, None, 9.0, 0.1),
    ]
    m = compute_metrics(log, parts_at_start=8)
    assert m.goal_attempts == 9 and m.successes == 5
    assert m.primitives == {"lift": 3, "circle": 1, "swing": 5, "regrasp": 2}
    assert m.loop_failures == {"grasp": 1, "swing": 1, "regrasp": 1, "recovery": 1}
    assert m.loop_steps["swing"] == 8 and m.loop_steps["regrasp"] == 2
    assert m.loop_steps["lift"] == 7


def test_table_5_1_and_5_3_figures() -> None:
    row = table_5_1("emptying", "harness_74", "ours_g")
    assert row is not None and row["success_rate"] == pytest.approx(94.7, abs=0.05)
    assert (row["lift"], row["swing"], row["regrasp"], row["circle"]) == (10, 29, 7, None)
    assert thesis_value("standard", "success_rate", "ours_a", "harness_120") == 65.0
    assert thesis_value("emptying", "success_rate", "circle_a", "harness_120") == 0.0
    assert thesis_value("emptying", "success_rate", "ours_g", "harness_120") is None
    assert TABLE_5_3["harness_74"]["recovery"] == (5, 127)
    rows = [
        {
            "policy": "ours_g",
            "task": "emptying",
            "shape": "harness_74",
            "parts": 3,
            "successes": 2,
            "goal_attempts": 3,
            "successes_alone": 1,
            "dragged_out": 2,
            "primitives": {"lift": 1, "circle": 0, "swing": 2, "regrasp": 0},
            "loop_failures": {"grasp": 0, "swing": 1, "regrasp": 0, "recovery": 0},
        }
    ]
    (t1,) = table_5_1_rows(rows, "emptying")
    assert t1 == ["ours_g", "harness_74", "3 (40)", "66.7 (94.7)", "2/3 (36/38)", "1/3", "2",
                  "1 (10)", "0 (-)", "2 (29)", "0 (7)"]  # fmt: skip
    (t3,) = table_5_3_rows(rows, "emptying")
    assert t3 == ["ours_g", "harness_74", "3", "0/3 (2/127)", "1/3 (1/127)", "0/3 (4/127)",
                  "0/3 (5/127)"]  # fmt: skip


class _Cell:
    def __init__(self, locations: list[str]) -> None:
        self.locations, self.reloads = locations, []

    def part_locations(self) -> list[str]:
        return self.locations

    def reshuffle(self, indices: list[int]) -> None:
        self.reloads.append(indices)


def _step(n: int) -> Step:
    frame = DepthFrame(np.zeros((4, 4), np.float32), pixel_size=0.001)
    rec = AttemptRecord("ep", 3, "loop", n, None, 1.0, 0.1)
    return Step(rec, Observation(frame=frame), Decision())


def test_standard_reloads_after_every_success_only() -> None:
    spec = EpisodeSpec("ours_g", "standard", "harness_74", 0, 7, 40, 30)
    assert default_counts("standard") == (40, 30) and default_counts("emptying") == (40, 120)
    hooks = task_hooks(spec)
    assert isinstance(hooks, Standard)
    cell = _Cell(["main", "main", "goal", "outside"])
    hooks.after_attempt(cell, _step(0))  # a failure: the pile stays
    assert cell.reloads == []
    hooks.after_attempt(cell, _step(1))  # a success: what left the bin goes back, shuffled
    assert cell.reloads == [[2, 3]]
    randomized = task_hooks(dataclasses.replace(spec, task="randomized"))
    randomized.after_attempt(cell, _step(0))  # randomized: after a failure too
    assert cell.reloads == [[2, 3], [2, 3]]
    assert isinstance(task_hooks(dataclasses.replace(spec, task="emptying")), EmptyBin)


def test_a_tiny_emptying_episode_runs_and_writes_its_tables(tmp_path: Path, capsys) -> None:  # noqa: ANN001
    """Two harness_74 in the bin, ours_g: the closed loop empties it (or tries), the log
    has loop actions with the thresholds scaled to the harness weight, the tables print,
    the report and fig. 5.5's plot are written."""
    out = tmp_path / "run.json"
    args = ["bench", "--task", "emptying", "--policy", "ours_g", "--shapes", "harness_74",
            "--objects", "2", "--attempts", "3", "--workers", "1", "--seed", "3", "--json",
            str(out), "--report", str(tmp_path / "report")]  # fmt: skip
    assert main(args) == 0
    doc = json.loads(out.read_text())
    (row,) = doc["results"]
    assert row["task"] == "emptying" and row["parts"] == 2 and row["attempts"] >= 1
    # the episode checkpointed every attempt (one progress line each), and the runner
    # deleted the checkpoints with the episode in the log
    captured = capsys.readouterr()
    assert "ours_g|emptying|harness_74|0: attempt 1:" in captured.err
    from untwine.bench.checkpoint import checkpoint_folder

    assert not checkpoint_folder(out).exists()
    assert all(a["kind"] == "loop" for a in doc["attempts"])
    first = doc["attempts"][0]
    assert first["action"]["loop"]["f_stop"] == pytest.approx(1.5 * 0.1108 * 9.81, rel=1e-3)
    assert "counts" in first["info"]["closed_loop"]
    printed = captured.out
    assert "table 5.1" in printed and "table 5.3" in printed and "(94.7)" in printed
    assert (tmp_path / "run-tuning.png").stat().st_size > 0
    report = (tmp_path / "report" / "README.md").read_text()
    assert "### emptying: table 5.1" in report and "emptying-tuning.png" in report
    assert "(36/38)" in report and "(2/127)" in report
    # figs. 5.6-5.7: the first attempt of each kind the loop showed, drawn with its data
    from untwine.bench.report import trace_kind

    kinds = {trace_kind(a) for a in doc["attempts"]} - {None}
    assert kinds, "the episode should show at least one of the three traces"
    pictures = tmp_path / "report" / "pictures"
    for kind in kinds:
        (png,) = pictures.glob(f"ours_g-emptying-harness_74-0-trace-{kind}.png")
        rows = png.with_suffix(".csv").read_text().splitlines()
        assert rows[0].startswith("t_s,fx_n,fy_n,fz_n") and len(rows) > 100
        assert f"trace-{kind}.png" in report


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["--task", "emptyng", "--policy", "ours_g"], "unknown --task 'emptyng'; known tasks:"),
        (["--task", "emptying", "--policy", "ours_x"], "unknown policy 'ours_x'; known"),
        (["--task", "emptying", "--policy", "lift_g,"], "--policy has an empty name"),
        (["--task", "standard", "--objects", "0"], "--parts (--objects) must be in 1..200"),
        (["--task", "emptying", "--shapes", "u_bolt"], "works on wire harnesses"),
    ],
)
def test_bad_loop_bench_input_is_one_line(args: list[str], message: str, capsys) -> None:  # noqa: ANN001
    base = ["--shapes", "harness_74", "--policy", "ours_g"]
    assert main(["bench", *base, *args, "--workers", "1"]) == 2
    err = capsys.readouterr().err
    assert message in err and len(err.strip().splitlines()) == 1
