"""``untwine bench --task actions`` (table 4.1): plan, resume, pile reuse, the report."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from untwine import trials
from untwine.bench import actions as act
from untwine.bench.actions import ActionsConfig, plan_actions, run_actions
from untwine.bench.actions_report import (
    COLUMNS,
    cells,
    markdown,
    pile_patterns,
    rich_table,
    spearman,
    table_4_1,
    write_report,
)
from untwine.cell import HARNESS_ACTIONS, Action
from untwine.cli import main
from untwine.errors import PhysicsError, UntwineError
from untwine.runs import RunOptions
from untwine.sim.piles import read_pile

ACTIONS = ("a_dl", "a_h")


def _config(out: Path, **kw) -> ActionsConfig:  # noqa: ANN003
    base = dict(
        out=out, shapes="harness_45", piles=1, seed=3, actions=ACTIONS, harnesses=(2, 2), frames=1
    )
    base.update(kw)
    return ActionsConfig(**base)


OPTIONS = RunOptions(seed=3, workers=1, progress=False)


@pytest.fixture(scope="module")
def done_run(tmp_path_factory) -> Path:  # noqa: ANN001
    """One pile of two harness_45, a_dl and a_h, worked in this process."""
    out = tmp_path_factory.mktemp("actions")
    assert run_actions(_config(out), OPTIONS) == 0
    return out


# ------------------------------------------------------------------ simulated runs
def test_a_run_writes_pile_log_report_and_frames(done_run: Path) -> None:
    pile = done_run / "piles" / "harness_45-000.npz"
    log = trials.read_log(done_run / "piles" / "harness_45-000.jsonl")
    assert pile.is_file() and log is not None
    head, *attempts = log
    assert head["harnesses"] == 2 and head["grasp"] is not None and head["generated"]
    assert [a["action"] for a in attempts] == list(ACTIONS)
    for a in attempts:
        assert a["valid"], a["error"]
        assert a["success"] == (len(a["goal"]) == 1)
        assert sorted(a["goal"] + a["main"] + a["outside"]) == [0, 1]
        assert a["modelled_s"] > 0 and a["cpu_s"] > 0 and a["peak_fz"] is not None
        assert set(a["jaws"]) <= {0, 1}
        spilled = a["spilled"]["floor"] + a["spilled"]["rim"]
        assert set(spilled) <= set(a["outside"])  # (outside counts the buffer bin too)
    report = (done_run / "report" / "README.md").read_text()
    assert "(31/80)" in report and "(47/80)" in report
    assert "frames/harness_45-000-a_dl.png" in report
    assert (done_run / "report" / "success_vs_complexity.png").stat().st_size > 1000
    doc = json.loads((done_run / "report" / "table_4_1.json").read_text())
    assert [r["action"] for r in doc["shapes"]["harness_45"]["rows"]] == list(ACTIONS)


def test_a_rerun_does_nothing_new(done_run: Path, capsys, monkeypatch) -> None:  # noqa: ANN001
    files = {p: p.read_bytes() for p in (done_run / "piles").iterdir()}
    run = plan_actions(_config(done_run))
    assert run.missing == [] and list(run.episodes) == ["harness_45|0"]
    calls = []
    monkeypatch.setattr(act, "run_pile", calls.append)
    assert run_actions(_config(done_run), OPTIONS) == 0
    assert calls == []
    assert {p: p.read_bytes() for p in (done_run / "piles").iterdir()} == files
    assert "a_dl" in capsys.readouterr().out  # the table is shown again


def test_a_killed_pile_resumes_with_only_its_missing_action(done_run: Path, tmp_path) -> None:  # noqa: ANN001
    """The log cut after the first action (a kill): the rerun keeps that line, runs the
    second action on the same saved pile and gets the same outcome as the first run."""
    import shutil

    out = tmp_path / "resumed"
    shutil.copytree(done_run, out)
    log_path = out / "piles" / "harness_45-000.jsonl"
    lines = log_path.read_text().splitlines()
    log_path.write_text("\n".join(lines[:2]) + "\n")
    run = plan_actions(_config(out))
    assert [s.key for s in run.missing] == ["harness_45|0"]
    assert run_actions(_config(out, frames=0), OPTIONS) == 0
    again = log_path.read_text().splitlines()
    assert again[1] == lines[1]  # the finished action is kept as written
    first, second = json.loads(lines[2]), json.loads(again[2])
    for k in ("goal", "main", "outside", "moved", "modelled_s", "peak_fz"):
        assert first[k] == second[k], k


def test_saved_pile_gives_the_same_grasp_as_the_generated_one(done_run: Path) -> None:
    """Generating the pile again by its seed gives the saved state, and the policy's
    grasp on the generating cell is the grasp taken on the restored file."""
    from untwine.policies import make_policy
    from untwine.sim import SimCell

    spec = plan_actions(_config(done_run)).specs[0]
    saved = read_pile(spec.pile_path)
    cell = SimCell()
    cell.reset(spec.parts, seed=spec.seed)
    assert np.array_equal(cell.get_state(), saved.state)
    policy = make_policy(spec.policy, seed=spec.seed)
    policy.reset(spec.seed)
    fresh = policy.act(cell.observation("main"))
    cell.close()
    loaded, state, _ = trials.open_pile(spec)
    restored = act.grasp_action(loaded, state, spec)
    loaded.close()
    head = trials.read_log(spec.log_path)[0]
    assert fresh is not None and restored is not None
    assert fresh.to_dict() == restored.to_dict() == head["grasp"]


def test_a_rerun_with_another_seed_into_the_same_folder_fails(done_run: Path) -> None:
    with pytest.raises(UntwineError, match="seed"):
        plan_actions(_config(done_run, seed=4))


# ------------------------------------------------------------------ no simulation
class _FailingCell:
    def set_state(self, state: np.ndarray) -> None:
        pass

    def execute(self, action: Action) -> None:
        raise PhysicsError("qacc is NaN")


def test_a_physics_failure_makes_the_attempt_invalid_not_the_pile(tmp_path: Path) -> None:
    spec = plan_actions(_config(tmp_path, frames=0)).specs[0]
    grasp = Action(kind="pick", x=0.0, y=0.0, z=0.02)
    rec = trials.attempt(_FailingCell(), np.zeros(3), grasp, "a_dl", spec)
    assert rec["valid"] is False and rec["error"].startswith("physics: qacc")
    fig = table_4_1([{"pile": {"harnesses": 2}, "attempts": [rec]}], ["a_dl"])
    row = fig["rows"][0]
    assert row["invalid"] == 1 and row["attempts"] == 0 and row["rate"] is None


def _attempt(kind: str, goal: list[int], valid: bool = True) -> dict:
    rec = {"type": "attempt", "action": kind, "valid": valid, "wall_s": 2.0, "cpu_s": 1.0}
    if valid:
        rec.update(
            success=len(goal) == 1, goal=goal, main=[9], outside=[], modelled_s=3.0, peak_fz=1.5
        )
    return rec


def _piles(table: dict[str, list[int]]) -> list[dict]:
    """Piles with, per action, how many harnesses ended in the goal bin on each pile."""
    n = len(next(iter(table.values())))
    return [
        {
            "pile": {"shape": "harness_74", "index": i, "harnesses": 12, "grasp": {}},
            "attempts": [
                _attempt(k, list(range(goals[i]))) for k, goals in table.items() if goals[i] >= 0
            ],
        }
        for i in range(n)
    ]


def test_report_counts_a_constructed_log_and_shows_the_thesis(tmp_path: Path) -> None:
    names = list(HARNESS_ACTIONS)
    # harnesses in the goal bin after each action on each of 4 piles
    goals = ([0, 1, 2, 0], [1, 1, 0, 0], [1, 1, 0, 2], [1, 1, 1, 0], [1, 0, 1, 1], [1, 1, 1, 3])
    table = dict(zip(names, [*goals, [1, 1, 1, 1]], strict=True))
    fig = table_4_1(_piles(table), names)
    want = {k: sum(g == 1 for g in v) for k, v in table.items()}
    assert {r["action"]: r["successes"] for r in fig["rows"]} == want
    assert all(r["attempts"] == 4 for r in fig["rows"])
    a_dl = fig["rows"][0]
    assert a_dl["goal_0"] + a_dl["goal_1"] + a_dl["goal_many"] == 4
    assert a_dl["thesis_successes"] == 31 and a_dl["thesis_time_s"] == 1.2
    rates = [100 * want[k] / 4 for k in names]
    assert fig["spearman"] == pytest.approx(spearman(range(7), rates))
    text = markdown(fig)
    for k, thesis in zip(names, (31, 47, 60, 65, 66, 70, 72), strict=True):
        row = next(line for line in text.splitlines() if line.startswith(f"| {k} |"))
        assert f"{want[k]}/4 ({thesis}/80)" in row
    assert "(8.7)" in text and "(1.2)" in text
    path = write_report(
        {"harness_74": fig}, {"policy": "fge", "harnesses": [10, 15], "shapes": ["h"]}, tmp_path
    )
    assert "Spearman" in path.read_text()


def test_pile_patterns_sort_the_piles_by_how_their_outcomes_follow_complexity(
    tmp_path: Path,
) -> None:
    # goal-bin counts per pile; 1 is a success. Piles: all succeed, all fail (0 and 2
    # harnesses), failure then success, success then failure, a pile missing a_h
    table = {
        "a_dl": [1, 0, 0, 1, 1],
        "a_h": [1, 2, 0, 1, -1],
        "a_tfs": [1, 0, 1, 0, 1],
    }
    piles = _piles(table)
    pat = pile_patterns(piles, ["a_tfs", "a_dl", "a_h"])  # order of the list is not used
    assert pat == {
        "piles": 4,
        "all_succeed": 1,
        "all_fail": 1,
        "monotone": 1,
        "no_order": 1,
        "any_success": 3,
        "any_success_rate": 75.0,
        "simplest_complexity": pytest.approx((0 + 6 + 0) / 3),
    }
    piles[0]["attempts"][1]["valid"] = False  # an invalid attempt leaves the pile out
    assert pile_patterns(piles, ["a_dl", "a_h", "a_tfs"])["piles"] == 3
    fig = table_4_1(_piles(table), list(table))
    assert fig["patterns"]["no_order"] == 1
    cfg = {"policy": "dl", "harnesses": [10, 15], "shapes": ["harness_74"]}
    report = write_report({"harness_74": fig}, cfg, tmp_path).read_text()
    assert "no order of complexity on 1; some action succeeded on 3 (75.0 %" in report
    assert pile_patterns(_piles({"a_dl": [1]}), ["a_dl"])["piles"] == 0


def test_a_narrow_console_prints_the_compact_table_uncut() -> None:
    from rich.console import Console

    fig = table_4_1(_piles({k: [1, 1, 0] for k in HARNESS_ACTIONS}), list(HARNESS_ACTIONS))
    for width, columns in ((80, 6), (200, len(COLUMNS))):
        console = Console(width=width, record=True)
        console.print(rich_table(fig, "harness_74", console.width))
        text = console.export_text()
        assert "2/3 (31/80)" in text and "66.7 (38.8)" in text  # no number cut
        assert "…" not in text
        assert len(rich_table(fig, "", width).columns) == columns
        assert ("every column in the report" in " ".join(text.split())) == (width < 180)


def test_a_constant_column_gives_nan_spearman(tmp_path: Path) -> None:
    fig = table_4_1(_piles({k: [1, 0] for k in HARNESS_ACTIONS}), list(HARNESS_ACTIONS))
    assert fig["spearman"] is None
    assert all(r["rate"] == 50.0 for r in fig["rows"])
    cfg = {"policy": "fge", "harnesses": [10, 15], "shapes": ["harness_74"]}
    report = write_report({"harness_74": fig}, cfg, tmp_path).read_text()
    assert "correlation of success with complexity: nan" in report
    doc = json.loads((tmp_path / "table_4_1.json").read_text())
    assert doc["shapes"]["harness_74"]["spearman"] is None
    one = table_4_1(_piles({"a_dl": [1]}), ["a_dl"])
    assert one["spearman"] is None  # a single action: undefined


def test_alone_counts_the_successes_that_left_nothing_outside() -> None:
    """A success that dragged another harness out of the bins is not 'alone'; a failure
    is never alone; rates and the Spearman of 'alone' follow."""
    piles = _piles({"a_dl": [1, 1, 1, 2], "a_tfs": [1, 1, 1, 1]})
    piles[0]["attempts"][0]["outside"] = [4]  # a_dl: a success, one harness on the floor
    piles[1]["attempts"][0]["outside"] = [5]
    piles[3]["attempts"][0]["outside"] = [6]  # a failure with one outside
    piles[2]["attempts"][1]["outside"] = [7]  # a_tfs: one success not alone
    fig = table_4_1(piles, ["a_dl", "a_tfs"])
    dl, tfs = fig["rows"]
    assert (dl["successes"], dl["alone"], dl["alone_rate"]) == (3, 1, 25.0)
    assert (tfs["successes"], tfs["alone"], tfs["alone_rate"]) == (4, 3, 75.0)
    assert dl["outside"] == 3 and tfs["outside"] == 1
    assert fig["spearman"] == pytest.approx(1.0) and fig["spearman_alone"] == pytest.approx(1.0)
    row = next(line for line in markdown(fig).splitlines() if line.startswith("| a_dl |"))
    assert "| 25.0 |" in row
    assert table_4_1(_piles({"a_dl": [1]}), ["a_dl"])["spearman_alone"] is None


@settings(max_examples=40, deadline=None)
@given(st.lists(st.lists(st.integers(-1, 3), min_size=7, max_size=7), min_size=1, max_size=6))
def test_report_counts_match_any_log(goals: list[list[int]]) -> None:
    names = list(HARNESS_ACTIONS)
    table = {k: [pile[j] for pile in goals] for j, k in enumerate(names)}
    fig = table_4_1(_piles(table), names)
    for r in fig["rows"]:
        g = [x for x in table[r["action"]] if x >= 0]
        assert r["attempts"] == len(g)
        assert r["successes"] == sum(x == 1 for x in g)
        assert r["goal_many"] == sum(x > 1 for x in g)
        assert r["alone"] == r["successes"]  # nothing was left outside
        assert (r["rate"] is None) == (not g)


@settings(max_examples=60, deadline=None)
@given(st.lists(st.floats(0, 100, allow_nan=False), min_size=2, max_size=9))
def test_spearman_against_scipy(rates: list[float]) -> None:
    stats = pytest.importorskip("scipy.stats")
    x = np.arange(len(rates))
    ours = spearman(x, rates)
    if len(set(rates)) == 1:
        assert math.isnan(ours)
    else:
        assert ours == pytest.approx(float(stats.spearmanr(x, rates).statistic), abs=1e-9)


def test_a_corrupt_pile_log_fails_the_plan_with_one_line(tmp_path: Path) -> None:
    spec = plan_actions(_config(tmp_path, frames=0)).specs[0]
    spec.log_path.parent.mkdir(parents=True, exist_ok=True)
    spec.log_path.write_text('{"type": "pile", "grasp": null}\n{not json\n')
    with pytest.raises(UntwineError, match="line 2 is not JSON") as exc:
        plan_actions(_config(tmp_path, frames=0))
    assert "\n" not in str(exc.value)


def test_ctrl_c_stops_cleanly(tmp_path: Path, monkeypatch, capsys) -> None:  # noqa: ANN001
    import untwine.runs

    def interrupted(*args, **kw) -> None:  # noqa: ANN002, ANN003
        raise KeyboardInterrupt

    monkeypatch.setattr(untwine.runs, "execute", interrupted)
    assert run_actions(_config(tmp_path, frames=0), OPTIONS) == 130
    assert "run the same command again" in " ".join(capsys.readouterr().err.split())
    assert (tmp_path / "config.json").is_file()


@pytest.mark.parametrize(
    "argv, message",
    [
        (["--shapes", "u_bolt"], "rigid part"),
        (["--actions", "a_dl,a_spin"], "unknown action 'a_spin'"),
        (["--actions", ","], "--actions is empty"),
        (["--piles", "0"], "--piles must be"),
        (["--harnesses", "9-3"], "--harnesses must be"),
        (["--harnesses", "x"], "--harnesses wants"),
        (["--policy", "fge", "--policy", "emap"], "one --policy"),
        (["--policy", "nope"], "nope"),
        (["--json", "x.json"], "--json is not used"),
        (["--lift", "weld"], "gripper"),
        (["--seed", "-1"], "--seed"),
        (["--frames", "-1"], "--frames"),
    ],
)
def test_bad_arguments_give_one_line_and_exit_2(
    tmp_path: Path,
    capsys,  # noqa: ANN001
    argv: list[str],
    message: str,
) -> None:
    code = main(["bench", "--task", "actions", "--out", str(tmp_path / "o"), *argv])
    err = capsys.readouterr().err.strip()
    assert code == 2 and message in err and "\n" not in err and "Traceback" not in err


def test_actions_options_need_the_actions_task(capsys) -> None:  # noqa: ANN001
    assert main(["bench", "--task", "empty", "--piles", "3"]) == 2
    assert "--piles is for --task actions" in capsys.readouterr().err
    assert main(["bench", "--task", "actions"]) == 2
    assert "needs --out" in capsys.readouterr().err


def test_lifted_alone_counts_one_weight_at_the_top() -> None:
    w = 1.0
    pile = {"pile": {"shape": "harness_74"}, "attempts": []}
    for fz, goal in ((1.1, []), (0.8, [0]), (2.0, [0, 1]), (None, []), (0.7, [])):
        pile["attempts"].append(
            {
                "action": "a_dl",
                "valid": True,
                "success": len(goal) == 1,
                "goal": goal,
                "outside": [],
                "modelled_s": 1.0,
                "wall_s": 1.0,
                "cpu_s": 1.0,
                "peak_fz": 1.0,
                "fz_lifted": fz,
            }  # fmt: skip
        )
    (row,) = table_4_1([pile], ["a_dl"], weight=w)["rows"]
    assert row["lifted_alone"] == 2 and row["successes"] == 1
    (row,) = table_4_1([pile], ["a_dl"])["rows"]  # the shape's weight, 1.09 N: 0.82-1.36 N
    assert row["lifted_alone"] == 1


def test_two_in_the_jaws_counts_double_grasps_and_is_unknown_for_old_logs() -> None:
    def attempt(jaws: list[int] | None) -> dict:
        a = {
            "action": "a_tfs",
            "valid": True,
            "success": False,
            "goal": [],
            "outside": [],
            "modelled_s": 1.0,
            "wall_s": 1.0,
            "cpu_s": 1.0,
            "peak_fz": 1.0,
            "fz_lifted": 0.0,
        }
        if jaws is not None:
            a["jaws"] = jaws
        return a

    pile = {
        "pile": {"shape": "harness_74"},
        "attempts": [attempt(j) for j in ([], [3], [3, 5], [1, 2, 4])],
    }
    (row,) = table_4_1([pile], ["a_tfs"], weight=1.0)["rows"]
    assert row["jaws_many"] == 2
    old = {"pile": {"shape": "harness_74"}, "attempts": [attempt(None), attempt(None)]}
    (row,) = table_4_1([old], ["a_tfs"], weight=1.0)["rows"]
    assert row["jaws_many"] is None
    assert cells(row)[COLUMNS.index("2+ in jaws")] == "-"


def test_the_report_counts_where_the_harnesses_outside_lay() -> None:
    piles = _piles({"a_dl": [1, 1, 0]})
    a, b, c = (p["attempts"][0] for p in piles)
    a.update(outside=[3], spilled={"floor": [3], "rim": []})
    b.update(outside=[4, 5], spilled={"floor": [5], "rim": [4]})
    c.update(outside=[], spilled={"floor": [], "rim": []})
    row = table_4_1(piles, ["a_dl"])["rows"][0]
    assert (row["outside"], row["outside_floor"], row["outside_rim"]) == (2, 2, 1)
    assert cells(row)[COLUMNS.index("outside")] == "2 (2 floor, 1 rim)"
    del c["spilled"]  # a run from before where was recorded: the count alone
    row = table_4_1(piles, ["a_dl"])["rows"][0]
    assert row["outside_floor"] is None and cells(row)[COLUMNS.index("outside")] == "2"
