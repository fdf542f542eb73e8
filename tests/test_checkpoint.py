"""Attempt-level episode checkpoints: an interrupted episode goes on from its last attempt."""

from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest

from untwine.bench.checkpoint import (
    Checkpoint,
    checkpoint_folder,
    checkpoint_path,
    read_checkpoint,
    write_checkpoint,
)
from untwine.bench.tasks import Empty, EpisodeSpec, run_episode
from untwine.cell import AttemptRecord
from untwine.errors import UntwineError

# six u_bolts, weld lifts (fast): random grasps take one out at a time
SPEC = EpisodeSpec("random", "empty", "u_bolt", 0, 11, 6, 4, lift="weld")


def _timeless(record: dict) -> dict:
    """An attempt's record without the measured compute time."""
    return {k: v for k, v in record.items() if k != "compute_s"}


def _interrupt_after(monkeypatch: pytest.MonkeyPatch, n: int) -> None:
    """The process dies (KeyboardInterrupt, as a kill would) in the hooks of attempt ``n``:
    before that attempt's checkpoint is written."""
    calls = {"n": 0}
    original = Empty.after_attempt

    def after_attempt(self, cell, step) -> None:  # noqa: ANN001
        calls["n"] += 1
        if calls["n"] == n:
            raise KeyboardInterrupt
        original(self, cell, step)

    monkeypatch.setattr(Empty, "after_attempt", after_attempt)


def test_an_interrupted_episode_resumes_after_its_last_finished_attempt(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    folder = tmp_path / "run.episodes"
    whole = run_episode(SPEC)  # the same episode, never interrupted, no checkpoints
    assert whole["valid"], whole["error"]
    assert len(whole["attempts"]) >= 3
    with monkeypatch.context() as m:
        _interrupt_after(m, 3)
        with pytest.raises(KeyboardInterrupt):
            run_episode(SPEC, checkpoints=str(folder))
    ck = read_checkpoint(checkpoint_path(folder, SPEC.key))
    assert ck.key == SPEC.key and len(ck.records) == 2  # attempt 3 was in flight
    assert ck.meta["parts_at_start"] == whole["parts_at_start"] and ck.meta["cpu_s"] > 0
    resumed = run_episode(SPEC, checkpoints=str(folder))
    assert resumed["valid"], resumed["error"]
    assert resumed["resumed_at"] == 2
    attempts = resumed["attempts"]
    assert [a["index"] for a in attempts] == list(range(len(attempts)))
    # the attempts before the checkpoint are the uninterrupted run's, to the record
    for a, b in zip(attempts[:2], whole["attempts"][:2], strict=True):
        assert _timeless(a) == _timeless(b)
    # the same pile and the policy's draws going on where they stopped: the next grasp is
    # the uninterrupted run's (a fresh generator drew another one on this seed); later
    # attempts may differ, the restored pile being all awake (SimCell.set_state)
    assert attempts[2]["grasp"] == whole["attempts"][2]["grasp"]
    assert resumed["parts_at_start"] == whole["parts_at_start"]
    assert resumed["cpu_s"] > ck.meta["cpu_s"]


def test_rigid_part_episodes_run_whole_without_checkpoints(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    """Minutes long, they rerun whole, so that a resumed run is the uninterrupted one
    exactly (tests/test_faults.py); harness episodes checkpoint (tests/test_loop_tasks.py)."""
    from untwine.cli import main

    out = tmp_path / "run.json"
    args = ["bench", "--task", "empty", "--policy", "random", "--shapes", "u_bolt",
            "--lift", "weld", "--parts", "2", "--attempts", "2", "--workers", "1",
            "--json", str(out)]  # fmt: skip
    assert main(args) == 0
    assert out.exists() and not checkpoint_folder(out).exists()
    assert "attempt 1:" not in capsys.readouterr().err  # no checkpointed attempt


def test_a_checkpoint_of_another_configuration_is_set_aside(
    tmp_path: Path, capsys: pytest.CaptureFixture[str]
) -> None:
    folder = tmp_path / "eps"
    other = dataclasses.replace(SPEC, attempts=1)  # same key, another budget
    rec = AttemptRecord(SPEC.key, 0, "pick", 1, None, 1.0, 0.1, "main")
    write_checkpoint(
        checkpoint_path(folder, SPEC.key),
        Checkpoint(SPEC.key, other.to_dict(), "x", np.zeros(3), [rec], {}, {}),
    )
    result = run_episode(dataclasses.replace(SPEC, attempts=1), checkpoints=None)
    fresh = run_episode(SPEC, checkpoints=str(folder))
    assert "another configuration" in capsys.readouterr().err
    assert fresh["valid"] and "resumed_at" not in fresh
    assert _timeless(fresh["attempts"][0]) == _timeless(result["attempts"][0])


def test_a_checkpoint_from_another_model_is_refused_in_one_line(tmp_path: Path) -> None:
    folder = tmp_path / "eps"
    write_checkpoint(
        checkpoint_path(folder, SPEC.key),
        Checkpoint(SPEC.key, SPEC.to_dict(), "not-this-model", np.zeros(7), [], {}, {}),
    )
    result = run_episode(SPEC, checkpoints=str(folder))
    assert not result["valid"]
    assert "saved from another model" in result["error"] and "\n" not in result["error"]


def test_a_damaged_checkpoint_reads_as_one_line(tmp_path: Path) -> None:
    bad = tmp_path / "bad.npz"
    bad.write_bytes(b"not a checkpoint")
    with pytest.raises(UntwineError, match="cannot read episode checkpoint"):
        read_checkpoint(bad)
