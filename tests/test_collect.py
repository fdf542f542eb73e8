"""Data collection (Algorithm 1): labels, shards, kill -9 and resume, check and show."""

from __future__ import annotations

import json
import math
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest

from untwine.cli import main
from untwine.collect.dataset import check_dataset, check_shard, load_sample, sample_index
from untwine.collect.episode import shard_name
from untwine.collect.label import gaussian_map, rotation_to_right, scene_parts
from untwine.learn.samples import MANIFEST, Framing, shard_files

ARGS = ["--shapes", "u_bolt", "--parts", "3", "--max-attempts", "2", "--size", "64"]


def test_rotation_turns_the_pull_direction_right() -> None:
    for ang in np.linspace(-math.pi, math.pi, 9):
        d = (math.cos(ang), math.sin(ang))
        m = rotation_to_right(d, 64)
        np.testing.assert_allclose(m[:, :2] @ np.array(d), [1.0, 0.0], atol=1e-12)
        centre = np.array([31.5, 31.5, 1.0])
        np.testing.assert_allclose(m @ centre, centre[:2], atol=1e-12)


def test_framing_and_gaussian() -> None:
    f = Framing.of((40, 50), 100)
    assert (f.pad_x, f.pad_y, f.side) == (0, 5, 50)
    u, v = f.point(24.5, 19.5)  # the crop centre lands on the sample centre
    assert u == pytest.approx(49.5) and v == pytest.approx(49.5)
    g = gaussian_map(32, 10.0, 20.0, 2.0).astype(np.float32)
    assert g.dtype == np.float32 and g.max() == pytest.approx(1.0, abs=1e-3)
    assert np.unravel_index(g.argmax(), g.shape) == (20, 10)
    assert shard_name("u_bolt", 3) == "u_bolt-00003.npz"
    assert shard_name("parts/my part.json", 0) != shard_name("other/my part.json", 0)


def _wait_for_shard(out: Path, proc: subprocess.Popen, limit: float = 120.0) -> None:
    t0 = time.time()
    while time.time() - t0 < limit:
        if shard_files(out):
            return
        if proc.poll() is not None:
            raise AssertionError(
                f"collector ended early: {proc.stderr.read() if proc.stderr else ''}"
            )
        time.sleep(0.05)
    raise AssertionError("no shard appeared in time")


def test_kill_and_resume_loses_nothing_and_duplicates_nothing(tmp_path: Path) -> None:
    out = tmp_path / "ds"
    env = dict(os.environ, MUJOCO_GL=os.environ.get("MUJOCO_GL", "egl"))
    cmd = [
        sys.executable,
        "-m",
        "untwine.cli",
        "collect",
        *ARGS,
        "--episodes",
        "4",
        "--out",
        str(out),
        "--workers",
        "1",
    ]
    proc = subprocess.Popen(
        cmd, env=env, stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True
    )
    try:
        _wait_for_shard(out, proc)
        proc.send_signal(signal.SIGKILL)
    finally:
        proc.wait(timeout=30)
    first = shard_files(out)
    assert first and (out / MANIFEST).exists()
    for p in first:  # whatever is under a final name is complete
        check_shard(p)
    stamps = {p.name: p.stat().st_mtime_ns for p in first}
    assert main(["collect", "--out", str(out), "--resume", "--workers", "1"]) == 0
    shards = shard_files(out)
    assert [p.name for p in shards] == [f"u_bolt-{i:05d}.npz" for i in range(4)]  # no gaps
    for name, stamp in stamps.items():  # finished episodes were not redone
        assert (out / name).stat().st_mtime_ns == stamp
    keys = [check_shard(p)[0]["key"] for p in shards]
    assert len(set(keys)) == 4  # no duplicates
    assert not list(out.glob(".*.tmp-*"))
    rep = check_dataset(out)
    assert rep.ok and rep.shards == 4, rep.problems
    doc = json.loads((out / MANIFEST).read_text())
    assert doc["complete"] and len(doc["episodes"]) == 4
    assert doc["counts"] == rep.counts and doc["samples"] == sum(rep.counts.values())
    assert doc["config"]["code"]["untwine"] and "cell" in doc["config"]
    assert rep.counts["pick"] + rep.counts["sep"] > 0  # 3 loose parts: something came out
    # the resumed dataset cannot be collected over
    assert main(["collect", *ARGS, "--episodes", "1", "--out", str(out)]) == 2
    # and it is the dataset an uninterrupted run of the same seed collects, array for array
    whole = tmp_path / "whole"
    assert main(["collect", *ARGS, "--episodes", "4", "--out", str(whole), "--workers", "1"]) == 0
    assert [p.name for p in shard_files(whole)] == [p.name for p in shards]
    for p in shards:
        with np.load(p) as a, np.load(whole / p.name) as b:
            assert sorted(a.files) == sorted(b.files), p.name
            for k in a.files:
                if k == "meta":
                    ma, mb = json.loads(str(a[k])), json.loads(str(b[k]))
                    assert _no_timing(ma) == _no_timing(mb), p.name
                else:
                    np.testing.assert_array_equal(a[k], b[k], err_msg=f"{p.name}: {k}")
    assert json.loads((whole / MANIFEST).read_text())["counts"] == doc["counts"]


def _no_timing(meta: dict) -> dict:
    """Shard metadata without what differs between two runs of the same seed: wall times
    and the output folder."""
    out = {k: v for k, v in meta.items() if "time" not in k and not k.endswith("_s")}
    out["spec"] = {k: v for k, v in meta["spec"].items() if k != "out"}
    return out


def test_samples_check_and_show(tmp_path: Path) -> None:
    out = tmp_path / "ds"
    assert main(["collect", *ARGS, "--episodes", "1", "--out", str(out), "--workers", "1"]) == 0
    assert main(["data", "check", str(out)]) == 0
    items = sample_index(out)
    assert items
    s = load_sample(*items[0])
    assert s["depth"].shape == (64, 64) and s["depth"].dtype == np.float32
    assert s["pixel_size"] == pytest.approx(0.26 / 64, rel=0.1)
    if s["kind"] == "pick":
        assert (s["pickmap"].any()) != (s["sepmap"].any())  # exactly one map carries the mask
        assert s["scene"].shape == (2, 64, 64) and not (s["scene"][0].any() and s["scene"][1].any())
    png = tmp_path / "s.png"
    assert main(["data", "show", str(out), "--index", "0", "--out", str(png)]) == 0
    assert png.stat().st_size > 1000
    assert main(["data", "show", str(out), "--index", "999"]) == 2
    # a damaged shard is found; a temporary file is ignored
    shard = shard_files(out)[0]
    data = shard.read_bytes()
    (out / f".{shard.name}.tmp-1").write_bytes(data[:100])
    shard.write_bytes(data[: len(data) // 2])
    assert main(["data", "check", str(out)]) == 1
    assert main(["data", "check", str(tmp_path / "nowhere")]) == 2


def test_scene_labels_name_the_liftable_or_the_least_buried_parts() -> None:
    vertical = {"minus": {"0": 0, "1": 0, "2": 2}, "plus": {"0": 0, "1": 2, "2": 0}}
    plan = {"rule": "b", "candidates": [0, 1], "vertical": vertical}
    assert scene_parts(plan, target=1, moved=[1]) == ([0, 1], [])
    # the target's lift brought another part out: it was not free after all
    assert scene_parts(plan, target=1, moved=[1, 2]) == ([0], [])
    tangled = {"minus": {"0": 1, "1": 1, "2": 3}, "plus": {"0": 2, "1": 1, "2": 2}}
    plan = {"rule": "d", "candidates": [0, 1, 2], "vertical": tangled}
    assert scene_parts(plan, target=0, moved=[0, 2]) == ([], [0, 1])
    assert scene_parts(None, target=0, moved=[0]) == ([], [])


class _ClosesOnAir:
    """A simulated cell whose gripper never holds anything: every action moves nothing."""

    def __init__(self, cell: object) -> None:
        self._cell = cell

    def __getattr__(self, name: str) -> object:
        return getattr(self._cell, name)

    def execute(self, action: object) -> object:
        from untwine.cell import Outcome

        return Outcome(action, failure="A")  # type: ignore[arg-type]


def test_collection_remembers_a_grasp_that_moved_nothing(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    """Regression: collection handed the policy the Outcome instead of the attempt's record,
    so the supervisor never learnt that a grasp took nothing out and tried it again."""
    import untwine.collect.episode as ep
    from untwine.collect.dataset import plan_collection

    opened = ep.open_cell
    monkeypatch.setattr(ep, "open_cell", lambda *a, **k: _ClosesOnAir(opened(*a, **k)))
    col = plan_collection(tmp_path, ["u_bolt"], 6, 1, seed=2, size=64)
    summary = ep.collect_episode(col.specs[0])
    log = summary["log"]
    assert summary["valid"], summary["error"]
    assert len(log) == 5  # MAX_IDLE attempts that moved nothing end the episode
    tried = [(e["target"], tuple(e["grasp"])) for e in log]
    assert all(e["moved"] == [] and e["kind"] == "pick" for e in log)
    assert len(set(tried)) == len(tried), tried  # no grasp repeated in the same bin state
    assert len({t for t, _ in tried}) > 1  # a target that failed yields to the others


def test_collection_in_the_thesis_setting_records_it_and_old_shards_resume(
    tmp_path: Path,
) -> None:
    out = tmp_path / "ds"
    args = ["collect", *ARGS, "--episodes", "2", "--out", str(out), "--workers", "1"]
    assert main([*args, "--collision", "cuboid", "--physics", "thesis"]) == 0
    doc = json.loads((out / MANIFEST).read_text())
    assert doc["config"]["cell_settings"] == {"collision": "cuboid", "physics": "thesis"}
    assert doc["config"]["cell"]["collision"] == "cuboid"
    assert doc["config"]["cell"]["physics"]["part_density"] == 1000.0
    assert all(s["physics"] == "thesis" for s in doc["config"]["specs"])
    # a dataset of the default settings from before the fields existed still resumes
    plain = tmp_path / "plain"
    assert main(["collect", *ARGS, "--episodes", "1", "--out", str(plain), "--workers", "1"]) == 0
    doc = json.loads((plain / MANIFEST).read_text())
    for s in doc["config"]["specs"]:
        del s["collision"], s["physics"]
    (plain / MANIFEST).write_text(json.dumps(doc))
    (shard,) = shard_files(plain)
    with np.load(shard) as z:
        arrays = {k: z[k] for k in z.files}
    meta = json.loads(str(arrays["meta"][()]))
    del meta["spec"]["collision"], meta["spec"]["physics"]
    arrays["meta"] = np.array(json.dumps(meta))
    with open(shard, "wb") as f:
        np.savez(f, **arrays)
    stamp = shard.stat().st_mtime_ns
    assert main(["collect", "--out", str(plain), "--resume", "--workers", "1"]) == 0
    assert shard.stat().st_mtime_ns == stamp  # taken as finished, not redone
    assert main([*args[:-4], "--collision", "sphere", "--out", str(tmp_path / "x")]) == 2
