"""``untwine collect --task harness``: ASPNet's trials on saved piles, resumable, one shard
per pile in the format ASPNet trains from."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import numpy as np
import pytest

from untwine.cli import main
from untwine.collect.harness import HarnessCollectConfig, plan_harness_collection, planned_trials
from untwine.errors import UntwineError
from untwine.learn.asp import ACTIONS
from untwine.learn.asp_data import UNTRIED, load_dataset, read_shard
from untwine.trials import read_log

ARGS = ["--shapes", "harness_45", "--piles", "1", "--harnesses", "1", "--seed", "2",
        "--actions", "a_dl,a_h", "--grasps", "2", "--workers", "1"]  # fmt: skip


@pytest.fixture(scope="module")
def collected(tmp_path_factory) -> Path:  # noqa: ANN001
    out = tmp_path_factory.mktemp("harness-trials")
    assert main(["collect", "--task", "harness", "--out", str(out), *ARGS]) == 0
    return out


def test_a_pile_becomes_one_shard_of_every_tried_pair(collected: Path) -> None:
    shard = collected / "harness_45-000.npz"
    arrays, meta = read_shard(shard)
    g = len(arrays["grasps"])
    assert 1 <= g <= 2
    o = arrays["outcome"]
    tried = [ACTIONS.index("a_dl"), ACTIONS.index("a_h")]
    assert np.all(o[:, tried] >= 0)  # both actions from every grasp
    assert np.all(np.delete(o, tried, axis=1) == UNTRIED)
    assert len(meta["trials"]) == 2 * g
    for t in meta["trials"]:
        assert t["valid"], t["error"]
        assert t["success"] == (len(t["goal"]) == 1)
        assert o[t["grasp"], ACTIONS.index(t["action"])] == int(t["success"])
    assert arrays["height"].max() > 0.005  # the harness is in the picture
    # the pile file is the one `untwine sim --load-pile` reads, and the log is complete
    assert (collected / "piles" / meta["pile_file"]).is_file()
    log = read_log(collected / "piles" / "harness_45-000.jsonl")
    assert log is not None and len(log) == 1 + 2 * g
    data = load_dataset(collected, 32)
    assert len(data.samples) == 2 * g


def test_running_again_does_nothing_new(collected: Path, capsys) -> None:  # noqa: ANN001
    before = (collected / "harness_45-000.npz").stat().st_mtime_ns
    assert main(["collect", "--task", "harness", "--out", str(collected), *ARGS]) == 0
    assert (collected / "harness_45-000.npz").stat().st_mtime_ns == before
    assert "1 of 1 piles collected" in capsys.readouterr().out


def test_other_plan_in_the_same_folder_is_refused(collected: Path, capsys) -> None:  # noqa: ANN001
    args = [a if a != "2" else "3" for a in ARGS]  # --seed 3 --grasps 3
    assert main(["collect", "--task", "harness", "--out", str(collected), *args]) == 2
    assert "holds a harness collection with seed 2, not 3" in capsys.readouterr().err


def test_protocol_one_draws_one_action_per_pile(tmp_path: Path) -> None:
    col = plan_harness_collection(
        HarnessCollectConfig(out=tmp_path, piles=4, protocol="one", shapes="harness_45")
    )
    drawn = [planned_trials(s, 3) for s in col.specs]
    assert all(len(t) == 1 and t[0][0] == 0 for t in drawn)
    assert len({t[0][1] for t in drawn}) > 1  # not the same action everywhere
    assert col.config["grasps"] == 1
    assert planned_trials(col.specs[0], 0) == []


@pytest.mark.parametrize(
    ("extra", "message"),
    [
        (["--shapes", "u_bolt"], "rigid part"),
        (["--grasps", "0"], "--grasps must be in 1..20"),
        (["--parts", "5"], "--parts does not apply to --task harness"),
        (["--resume"], "resumes by itself"),
        (["--actions", "a_xx"], "unknown action"),
    ],
)
def test_bad_options_fail_with_one_line(tmp_path: Path, capsys, extra, message) -> None:  # noqa: ANN001
    assert main(["collect", "--task", "harness", "--out", str(tmp_path / "o"), *extra]) == 2
    err = capsys.readouterr().err
    assert message in err and len(err.strip().splitlines()) == 1


def test_harness_options_are_refused_for_parts(tmp_path: Path, capsys) -> None:  # noqa: ANN001
    assert main(["collect", "--out", str(tmp_path / "o"), "--piles", "3"]) == 2
    assert "--piles does not apply to --task parts" in capsys.readouterr().err


def test_plan_errors_before_any_work(tmp_path: Path) -> None:
    with pytest.raises(UntwineError, match="--spacing"):
        plan_harness_collection(HarnessCollectConfig(out=tmp_path, spacing=-1.0))
    assert not (tmp_path / "collection.json").exists()
    json.dumps(plan_harness_collection(HarnessCollectConfig(out=tmp_path)).config)


def test_kill_9_mid_pile_then_rerun_equals_the_uninterrupted_run(
    collected: Path, tmp_path: Path
) -> None:
    """A pile killed after its first trial keeps that trial; the rerun does only the rest
    and ends with the shard an uninterrupted run wrote, outcome for outcome."""
    import os
    import signal
    import subprocess
    import sys
    import time

    out = tmp_path / "killed"
    log = out / "piles" / "harness_45-000.jsonl"
    env = dict(os.environ, MUJOCO_GL=os.environ.get("MUJOCO_GL", "egl"))
    cmd = [sys.executable, "-m", "untwine.cli", "collect", "--task", "harness", "--out",
           str(out), *ARGS]  # fmt: skip
    proc = subprocess.Popen(cmd, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
    try:
        deadline = time.monotonic() + 240
        while time.monotonic() < deadline and proc.poll() is None:
            if log.exists() and len(log.read_text().splitlines()) >= 2:  # header + 1 trial
                break
            time.sleep(0.05)
        assert proc.poll() is None, "the collection ended before it could be killed"
        proc.send_signal(signal.SIGKILL)
    finally:
        proc.wait(timeout=30)
    kept = read_log(log)
    assert kept is not None and len(kept) >= 2
    assert not (out / "harness_45-000.npz").exists()
    first = {(r["grasp"], r["action"]): r["cpu_s"] for r in kept[1:]}
    assert main(["collect", "--task", "harness", "--out", str(out), *ARGS]) == 0
    done = read_log(log)
    assert {(r["grasp"], r["action"]): r["cpu_s"] for r in done[1:] if (r["grasp"], r["action"])
            in first} == first  # fmt: skip
    a, meta_a = read_shard(out / "harness_45-000.npz")
    b, meta_b = read_shard(collected / "harness_45-000.npz")
    for key in ("outcome", "grasps", "fge", "height"):
        np.testing.assert_array_equal(a[key], b[key])
    strip = ("wall_s", "cpu_s")
    assert [{k: v for k, v in t.items() if k not in strip} for t in meta_a["trials"]] == [
        {k: v for k, v in t.items() if k not in strip} for t in meta_b["trials"]
    ]


def _bench(out: Path, actions: str) -> None:
    """A one-pile table 4.1 run on the collection's pile (the same seed and count)."""
    args = ["bench", "--task", "actions", "--shapes", "harness_45", "--piles", "1",
            "--harnesses", "1", "--seed", "2", "--actions", actions, "--frames", "0",
            "--workers", "1", "--out", str(out)]  # fmt: skip
    assert main(args) == 0


def test_reuse_takes_a_table_4_1_runs_pile_and_top_grasp_trials(
    collected: Path, tmp_path: Path, capsys
) -> None:  # noqa: ANN001
    """A collection of the top grasp's a_dl on the bench's pile runs nothing: it copies the
    pile and takes the bench's a_dl and (not asked for, but tried already) a_h, which equal
    what the collector computed itself (the ``collected`` fixture's grasp 0)."""
    bench = tmp_path / "bench"
    _bench(bench, "a_dl,a_h")
    pile = bench / "piles" / "harness_45-000.npz"
    before = pile.read_bytes()
    capsys.readouterr()
    out = tmp_path / "trials"
    args = [*ARGS[:-6], "--actions", "a_dl", "--grasps", "1", "--workers", "1"]
    assert ARGS[-6:-4] == ["--actions", "a_dl,a_h"]  # the collected fixture's, replaced
    assert main(["collect", "--task", "harness", "--out", str(out), *args,
                 "--reuse", str(bench)]) == 0  # fmt: skip
    said = capsys.readouterr().out
    assert ", 2 reused from" in said and "per core-hour" not in said  # nothing run
    assert (out / "piles" / "harness_45-000.npz").read_bytes() == before == pile.read_bytes()
    log = read_log(out / "piles" / "harness_45-000.jsonl")
    assert log is not None and not log[0]["generated"]
    assert sorted((r["grasp"], r["action"]) for r in log[1:] if "reused" in r) == [
        (0, "a_dl"),
        (0, "a_h"),
    ]
    a, meta_a = read_shard(out / "harness_45-000.npz")
    b, _ = read_shard(collected / "harness_45-000.npz")
    for key in ("grasps", "fge"):
        np.testing.assert_array_equal(a[key], b[key][:1])
    np.testing.assert_array_equal(a["height"], b["height"])
    np.testing.assert_array_equal(a["outcome"], b["outcome"][:1])  # a_dl and a_h, grasp 0
    assert len(meta_a["trials"]) == 2


def test_reuse_of_another_run_is_refused_before_any_work(tmp_path: Path) -> None:
    cfg = HarnessCollectConfig(out=tmp_path / "o", shapes="harness_45", seed=2,
                               harnesses=(1, 1), reuse=tmp_path / "none")  # fmt: skip
    with pytest.raises(UntwineError, match="no config.json"):
        plan_harness_collection(cfg)
    bench = tmp_path / "bench"
    bench.mkdir()
    base = {"task": "actions", "format": "untwine-actions-1", "seed": 2,
            "harnesses": [1, 1], "policy": "dl"}  # fmt: skip
    for change, message in [
        ({"format": "x"}, "not a table 4.1 run's"),
        ({"policy": "fge"}, "only a run with the dl policy"),
        ({"seed": 3}, "that run has seed 3, this collection 2"),
        ({"harnesses": [10, 15]}, "that run has harnesses"),
    ]:
        (bench / "config.json").write_text(json.dumps({**base, **change}))
        with pytest.raises(UntwineError, match=message):
            plan_harness_collection(dataclasses.replace(cfg, reuse=bench))
    (bench / "config.json").write_text(json.dumps(base))
    plan_harness_collection(dataclasses.replace(cfg, reuse=bench))
    assert not list((tmp_path / "o").rglob("*.npz"))  # planning did no work


def test_reuse_skips_a_run_whose_grasp_differs(collected: Path, tmp_path: Path) -> None:
    """A log whose grasp is not this pile's grasp 0 gives no trials."""
    from untwine.collect.harness import reused_trials

    log = read_log(collected / "piles" / "harness_45-000.jsonl")
    assert log is not None
    folder = tmp_path / "piles"
    folder.mkdir()
    head = {"type": "pile", "grasp": log[0]["grasps"][0]}
    rec = {"type": "attempt", "action": "a_dl", "valid": True, "success": True}
    bad = {**rec, "action": "a_h", "valid": False}
    (folder / "p.jsonl").write_text("\n".join(json.dumps(r) for r in (head, rec, bad)))
    assert [r["action"] for r in reused_trials(str(folder), "p", log[0]["grasps"][0])] == ["a_dl"]
    other = {**log[0]["grasps"][0], "x": log[0]["grasps"][0]["x"] + 0.01}
    assert reused_trials(str(folder), "p", other) == []
    assert reused_trials(str(folder), "missing", other) == []
