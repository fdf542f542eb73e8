"""The benchmark runner: same seeds, same results on every backend; interrupt and resume."""

from __future__ import annotations

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from untwine.bench.commands import BenchConfig, plan
from untwine.bench.runner import BenchRun, load_run
from untwine.bench.tasks import run_episode
from untwine.cli import main
from untwine.files import write_json_atomic
from untwine.runs import RunOptions
from untwine.runs import execute as run_plan

CONFIG = BenchConfig(
    task="empty", policies=("fge", "random"), shapes="u_bolt", lift="weld", parts=3, attempts=2
)


def _plan() -> BenchRun:
    return plan(CONFIG, RunOptions(seed=4, workers=1))


def execute(run: BenchRun, on_done=None, **options) -> None:  # noqa: ANN001
    run_plan(run, run_episode, RunOptions(**options), on_done=on_done)


def _fingerprint(run: BenchRun) -> dict:
    out = {}
    for key, e in sorted(run.episodes.items()):
        assert e["valid"], e["error"]
        out[key] = [
            (
                a["kind"],
                a["n_transported"],
                tuple(a["moved"]),
                None
                if a["grasp"] is None
                else (round(a["grasp"]["u"], 3), round(a["grasp"]["v"], 3)),
            )
            for a in e["attempts"]
        ]
    return out


@pytest.fixture(scope="module")
def reference() -> dict:
    run = _plan()
    execute(run, workers=1)
    return _fingerprint(run)


def test_same_bins_for_every_policy() -> None:
    run = _plan()
    seeds = {s.policy: s.seed for s in run.specs}
    assert seeds["fge"] == seeds["random"]


def test_two_workers_match_one(reference: dict) -> None:
    run = _plan()
    execute(run, workers=2)
    assert _fingerprint(run) == reference


def test_ray_backend_matches_local(reference: dict) -> None:
    pytest.importorskip("ray")
    run = _plan()
    execute(run, backend="ray")
    assert _fingerprint(run) == reference


def test_resume_runs_only_what_is_missing(tmp_path: Path, reference: dict) -> None:
    run = _plan()
    first = run.specs[0]
    partial = BenchRun(run.config, [first])
    execute(partial, workers=1)
    doc = BenchRun(run.config, run.specs, dict(partial.episodes)).document()
    assert doc["complete"] is False
    write_json_atomic(tmp_path / "log.json", doc)
    resumed = load_run(tmp_path / "log.json")
    assert [s.key for s in resumed.missing] == [s.key for s in run.specs[1:]]
    ran: list[str] = []
    execute(resumed, workers=1, on_done=lambda r: ran.append(r["key"]))
    assert ran == [s.key for s in run.specs[1:]]
    assert _fingerprint(resumed) == reference


def test_json_shape_and_report(tmp_path: Path) -> None:
    out = tmp_path / "b.json"
    rc = main(
        [
            "bench",
            "--task",
            "replenish",
            "--policy",
            "fge",
            "--policy",
            "random",
            "--shapes",
            "u_bolt",
            "--parts",
            "4",
            "--attempts",
            "3",
            "--lift",
            "weld",
            "--workers",
            "1",
            "--json",
            str(out),
            "--report",
            str(tmp_path / "rep"),
        ]
    )
    assert rc == 0
    doc = json.loads(out.read_text())
    assert [r["policy"] for r in doc["results"]] == ["fge", "random"]
    for row in doc["results"]:
        _assert_row_matches_its_attempts(row, doc)
    assert len(doc["attempts"]) == 6 and doc["config"]["lift"] == "weld"
    assert (tmp_path / "rep" / "README.md").exists() and (
        tmp_path / "rep" / "replenish.png"
    ).exists()
    assert list((tmp_path / "rep" / "pictures").glob("*.png"))


def test_bad_arguments_exit_2(capsys: pytest.CaptureFixture[str]) -> None:
    assert main(["bench", "--task", "empty", "--policy", "nope"]) == 2
    assert "known policies" in capsys.readouterr().err
    assert main(["bench", "--task", "empty", "--shapes", "no_such_shape"]) == 2
    assert main(["bench", "--task", "empty", "--collision", "box"]) == 2
    assert "known: capsule, cuboid" in capsys.readouterr().err
    assert main(["bench", "--task", "empty", "--physics", "physx"]) == 2
    assert main(["bench", "--resume", "/nonexistent/log.json"]) == 2
    assert main(["bench"]) == 2


def test_ctrl_c_keeps_finished_episodes_and_resume_finishes(tmp_path: Path) -> None:
    out = tmp_path / "run.json"
    cmd = [
        sys.executable,
        "-m",
        "untwine.cli",
        "bench",
        "--task",
        "empty",
        "--policy",
        "fge",
        "--shapes",
        "u_bolt,s_hook,c_ring",
        "--parts",
        "3",
        "--attempts",
        "2",
        "--lift",
        "weld",
        "--workers",
        "1",
        "--json",
        str(out),
    ]
    env = dict(os.environ, MUJOCO_GL="egl")
    proc = subprocess.Popen(
        cmd,
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        env=env,
        text=True,
        # Ctrl-C at its default even when the suite runs in a background job (which ignores it)
        preexec_fn=lambda: signal.signal(signal.SIGINT, signal.SIG_DFL),
    )
    deadline = time.time() + 120
    while time.time() < deadline and proc.poll() is None:
        if out.exists() and json.loads(out.read_text())["episodes"]:
            break
        time.sleep(0.2)
    proc.send_signal(signal.SIGINT)
    _, err = proc.communicate(timeout=60)
    doc = json.loads(out.read_text())
    if proc.returncode == 0:  # it finished before the signal arrived
        assert doc["complete"]
        return
    assert proc.returncode == 130, err
    assert "--resume" in err
    assert 1 <= len(doc["episodes"]) < 3 and not doc["complete"]
    assert main(["bench", "--resume", str(out)]) == 0
    doc = json.loads(out.read_text())
    assert doc["complete"] and len(doc["episodes"]) == 3


def test_decision_time_benchmark_times_every_policy(capsys: pytest.CaptureFixture[str]) -> None:
    from untwine.bench.decide import bench_decisions

    rows = bench_decisions(["fge", "pdp"], ["u_bolt"], bins=1, parts=3, repeats=1)
    assert [r.policy for r in rows] == ["fge", "pdp", "pdp (pull branch)"]
    assert all(0 < r.median_ms <= r.max_ms and r.n == 1 for r in rows)
    assert (
        main(
            [
                "bench",
                "decide",
                "--policy",
                "fge",
                "--shapes",
                "u_bolt",
                "--parts",
                "2",
                "--repeats",
                "1",
            ]
        )
        == 0
    )
    assert "decision time per attempt" in capsys.readouterr().out


def _assert_row_matches_its_attempts(row: dict, doc: dict) -> None:
    """A results row, recomputed by hand from the attempts and episodes it summarises."""
    mine = [
        a for a in doc["attempts"] if (a["policy"], a["shape"]) == (row["policy"], row["shape"])
    ]
    episodes = [e for e in doc["episodes"] if e["spec"]["policy"] == row["policy"]]
    assert len(mine) == 3 and row["episodes"] == len(episodes) == 1
    parts = sum(e["parts_at_start"] for e in episodes)
    kinds = [a["kind"] for a in mine]
    goal = [a for a in mine if a["kind"] in ("pick", "pull")]
    ok = sum(a["n_transported"] == 1 for a in goal)
    executed = sum(k is not None for k in kinds)
    seconds = sum(a["duration_s"] + a["compute_s"] for a in mine)
    assert row["parts_at_start"] == parts == 4
    assert row["attempts"] == 3 and row["goal_attempts"] == len(goal) and row["successes"] == ok
    assert row["success_rate"] == pytest.approx(ok / len(goal) if goal else 0.0)
    assert row["completion"] == pytest.approx(min(ok / parts, 1.0))
    assert row["action_efficiency"] == pytest.approx(ok / executed if executed else 0.0)
    assert row["mpph"] == pytest.approx(ok / (seconds / 3600) if seconds else 0.0)
    assert row["failures"] == {
        "A": sum(a["n_transported"] == 0 for a in goal),
        "B": sum(a["n_transported"] > 1 for a in goal),
    }
    assert row["actions"]["pick"] == kinds.count("pick")
    assert row["actions"]["none"] == kinds.count(None)


def test_a_part_file_is_named_by_its_name_and_the_cell_settings_are_recorded(
    tmp_path: Path,
) -> None:
    part = tmp_path / "upload_7f3a.json"
    skeleton = [[-0.03, 0.0, 0.0], [0.0, 0.02, 0.0], [0.03, 0.0, 0.0]]
    part.write_text(json.dumps({"name": "my_hook", "skeleton": skeleton, "radius": 0.003}))
    out = tmp_path / "b.json"
    args = ["bench", "--task", "replenish", "--policy", "fge", "--shapes", str(part)]
    args += ["--parts", "3", "--attempts", "2", "--lift", "weld", "--workers", "1"]
    args += ["--collision", "cuboid", "--physics", "thesis"]
    rc = main([*args, "--json", str(out), "--report", str(tmp_path / "rep")])
    assert rc == 0
    doc = json.loads(out.read_text())
    (row,) = doc["results"]
    assert row["name"] == "my_hook" and row["shape"] == str(part)
    assert (doc["config"]["collision"], doc["config"]["physics"]) == ("cuboid", "thesis")
    assert doc["episodes"][0]["spec"]["collision"] == "cuboid"
    readme = (tmp_path / "rep" / "README.md").read_text()
    tables = readme[: readme.index("## Configuration")]
    assert "my_hook" in tables and "upload_7f3a" not in tables
    assert "cuboid parts, thesis physics" in readme
    assert all("upload_7f3a" not in p.name for p in (tmp_path / "rep" / "pictures").glob("*"))
