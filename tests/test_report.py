"""The benchmark report: the thesis's figures as the thesis prints them, beside ours."""

from __future__ import annotations

import re
from pathlib import Path

import pytest

from untwine.bench.report import grid, markdown
from untwine.bench.thesis import TABLE_3_3, TABLE_3_4, thesis_value

THESIS = (
    Path(__file__).resolve().parents[1].parent
    / "shared"
    / "thesis"
    / "zhang2023-robotic-bin-picking-for-entangled-objects.txt"
)
NAMES = {"FGE": "fge", "EMap": "emap", "PickNet": "picknet", "PD": "pd", "PDP": "pdp"}
COLUMNS = {"u_bolt": 0, "s_hook": 1, "seen": 3, "unseen": 7}  # U, S, seen avg., unseen avg.


def _rows(text: str) -> list[tuple[str, list[float]]]:
    """Lines ``NAME<tab>n1<tab>...``: a policy and its figures, in the order of the text."""
    out = []
    for line in text.splitlines():
        cells = line.split("\t")
        if cells[0] in NAMES and len(cells) > 1:
            nums = [c for c in cells[1:] if c.strip()]
            if all(re.fullmatch(r"\d+(\.\d+)?", c) for c in nums):
                out.append((NAMES[cells[0]], [float(c) for c in nums]))
    return out


def test_thesis_tables_match_the_thesis_text() -> None:
    if not THESIS.is_file():
        pytest.skip("../shared/thesis is not present")
    text = THESIS.read_text()
    t33 = text[text.index("In the simulation, we conduct") : text.index("Table 3.3: Results")]
    t34 = text[text.index("3) Does Pulling Help?") : text.index("Table 3.4: Results")]
    rows33 = _rows(t33)
    assert [p for p, _ in rows33] == ["fge", "emap", "picknet"]
    for policy, nums in rows33:
        for col, i in COLUMNS.items():
            assert TABLE_3_3["success_rate"][policy][col] == nums[i], (policy, col)
    rows34 = _rows(t34)
    metrics = ["success_rate", "completion", "action_efficiency"]
    full = [r for r in rows34 if len(r[1]) == 8]
    assert len(full) == 12
    for k, (policy, nums) in enumerate(full):
        metric = metrics[k // 4]
        for col, i in COLUMNS.items():
            assert TABLE_3_4[metric][policy][col] == nums[i], (metric, policy, col)
    # MPPH: one figure a policy, some printed with its digits apart ("1 71")
    mpph = {p: float("".join(str(int(n)) for n in nums)) for p, nums in rows34 if len(nums) < 8}
    assert mpph == {p: v["all"] for p, v in TABLE_3_4["mpph"].items()}


def _row(policy: str, shape: str, sr: float, mpph: float) -> dict:
    return {
        "policy": policy,
        "task": "empty",
        "shape": shape,
        "episodes": 2,
        "attempts": 10,
        "success_rate": sr,
        "completion": sr / 2,
        "action_efficiency": sr * 0.8,
        "mpph": mpph,
        "failures": {"A": 3, "B": 1},
        "actions": {"pick": 8, "drop": 2, "pull": 0, "none": 0},
    }


def test_report_puts_the_thesis_figure_beside_ours() -> None:
    rows = [_row("fge", "u_bolt", 0.5, 120.0), _row("fge", "s_hook", 0.25, 80.0)]
    rows += [_row("pdp", "u_bolt", 1.0, 250.0), _row("fge", "j_hook", 0.75, 90.0)]
    policies, columns, cells = grid(rows, "empty", "success_rate")
    assert policies == ["fge", "pdp"]
    assert columns == ["u_bolt", "s_hook", "j_hook", "seen avg", "unseen avg"]
    assert cells[("fge", "j_hook")] == (75.0, None)  # the thesis names no unseen shape
    assert cells[("fge", "unseen avg")] == (75.0, 59.0)
    assert cells[("fge", "u_bolt")] == (50.0, 67.5)
    assert cells[("fge", "s_hook")] == (25.0, 60.0)
    assert cells[("fge", "seen avg")] == (pytest.approx(37.5), 65.0)
    assert cells[("pdp", "s_hook")] == (None, 85.2)
    md = markdown(rows, "empty")
    assert "| fge | 50.0 (67.5) | 25.0 (60.0) | 75.0 | 37.5 (65.0) | 75.0 (59.0) |" in md
    assert "| pdp | 100.0 (95.1) | - (85.2) | - | 100.0 (90.7) | - (88.7) |" in md
    assert "| fge | 25.0 (54.0) | 12.5 (30.0) | 37.5 | 18.8 (40.8) | 37.5 (44.4) |" in md
    assert "| fge | 120 (171) | 80 (171) | 90 (171) | 100 (171) | 90 (171) |" in md  # MPPH
    assert "| fge | u_bolt | 10 | 3 | 1 | 8 | 2 | 0 | 0 |" in md
    assert thesis_value("replenish", "success_rate", "picknet", "unseen") == 68.3
    assert thesis_value("empty", "success_rate", "random", "u_bolt") is None


def test_force_traces_are_chosen_by_what_the_loop_did_and_drawn(tmp_path: Path) -> None:
    """Figs. 5.6-5.7: a regrasp, a snag (a stop, no regrasp) and a clean single pick are
    told apart on the loop log; a hand-made trace with its steps is drawn."""
    import numpy as np

    from untwine.bench.report import force_trace_plot, trace_kind

    def rec(steps: list[str], n: int = 1, result: str = "finish") -> dict:
        log = [{"step": s, "t": 1.0 + i} for i, s in enumerate(steps)]
        return {"n_transported": n, "action": {"loop": {"f_stop": 1.6, "f_fail": 1.4}},
                "info": {"closed_loop": {"log": log, "result": result}}}  # fmt: skip

    assert trace_kind(rec(["stop", "swing", "lifted", "regrasp", "spin", "transport"])) == "regrasp"
    assert trace_kind(rec(["stop", "swing", "lifted", "spin", "transport"], n=2)) == "snag"
    assert trace_kind(rec(["lifted", "spin", "transport"])) == "clean"
    assert trace_kind(rec(["lifted", "spin", "transport"], n=2)) is None  # two: not clean
    assert trace_kind(rec(["lifted"], n=0, result="empty")) is None
    assert trace_kind({"n_transported": 1, "info": {}}) is None  # not a loop attempt
    t = np.linspace(0.0, 6.0, 1500, dtype=np.float32)
    force = np.zeros((t.size, 7), np.float32)
    force[:, 0] = t
    force[:, 3] = np.where(t > 1.0, 1.09, 0.0) + np.where((t > 1.5) & (t < 2.0), 1.2, 0.0)
    r = rec(["stop", "swing", "lifted", "spin", "transport"])
    path = force_trace_plot(force, r, 1.087, "a snag", tmp_path / "trace.png")
    assert path.stat().st_size > 10_000


def test_harness_tasks_print_table_4_4_in_detail() -> None:
    """Consecutive / randomized picking count successes, grasp successes, place and total
    attempts (thesis 4.4.4), not the rigid task's picks, drops and pulls."""
    row = _row("asp_fm_r", "harness_74", 0.8, 150.0) | {
        "task": "consecutive",
        "attempts": 12,
        "goal_attempts": 10,
        "successes": 8,
        "grasp_successes": 11,
        "successes_alone": 6,
        "recovered": 2,
        "dragged_out": 3,
        "invalid_attempts": 1,
        "decision_ms_median": 91.4,
        "failures": {"A": 1, "B": 1},
        "actions": {"pick": 0, "drop": 0, "pull": 0, "none": 0, "a_tfs": 12},
    }
    md = markdown([row], "consecutive")
    assert "### consecutive: table 4.4 in detail" in md
    assert (
        "| policy | harness | successes | grasp successes | place attempts | total attempts "
        "| alone | A | B | recovered | dragged out | invalid | decision (ms) |"
    ) in md
    assert "| asp_fm_r | harness_74 | 8 | 11 | 10 | 12 | 6 | 1 | 1 | 2 | 3 | 1 | 91 |" in md
    assert "| picks |" not in md and "drops" not in md
