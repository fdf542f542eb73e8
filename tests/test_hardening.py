"""In-process checks of the hardening: the writer's rules on what it replaces, benchmark
logs that are not this run's, pictures that fail, training that cannot go on."""

from __future__ import annotations

import os
from pathlib import Path
from types import SimpleNamespace

import pytest

from conftest import bar_dataset
from untwine.errors import UntwineError
from untwine.files import atomic_write, check_destination, check_folder, write_json_atomic


def test_the_writer_replaces_only_regular_files(tmp_path: Path) -> None:
    fifo, folder = tmp_path / "fifo", tmp_path / "dir"
    os.mkfifo(fifo)
    folder.mkdir()
    (tmp_path / "to-fifo").symlink_to(fifo)
    for path, kind in ((fifo, "FIFO"), (folder, "directory"), (tmp_path / "to-fifo", "FIFO")):
        with pytest.raises(UntwineError, match=kind):
            write_json_atomic(path, {"a": 1})
        with pytest.raises(UntwineError, match=kind):
            check_destination(path)
    assert fifo.is_fifo() and folder.is_dir() and not list(folder.iterdir())
    assert sorted(p.name for p in tmp_path.iterdir()) == ["dir", "fifo", "to-fifo"]


def test_a_symlink_is_written_through(tmp_path: Path) -> None:
    target = tmp_path / "real.json"
    target.write_text("old")
    link = tmp_path / "link.json"
    link.symlink_to(target)
    write_json_atomic(link, {"new": True})
    assert link.is_symlink() and target.read_text() == '{\n "new": true\n}'
    dangling = tmp_path / "dangling.json"
    dangling.symlink_to(tmp_path / "made.json")
    with atomic_write(dangling) as tmp:
        tmp.write_text("x")
    assert dangling.is_symlink() and (tmp_path / "made.json").read_text() == "x"


def test_destinations_are_checked_before_work(tmp_path: Path) -> None:
    (tmp_path / "file").write_text("")
    with pytest.raises(UntwineError, match="(?i)not a directory"):
        check_destination(tmp_path / "file" / "out.json")
    with pytest.raises(UntwineError, match="not a directory"):
        check_folder(tmp_path / "file")
    with pytest.raises(UntwineError, match="not a directory"):
        check_folder(tmp_path / "file" / "deeper")
    assert check_folder(tmp_path / "new" / "deeper") == tmp_path / "new" / "deeper"
    assert not (tmp_path / "new").exists()  # checking creates nothing
    check_destination(tmp_path / "new" / "out.json")
    assert not (tmp_path / "new").exists()


def _bench_plan(parts: int) -> object:
    from untwine.bench.commands import BenchConfig, plan
    from untwine.runs import RunOptions

    cfg = BenchConfig(task="empty", policies=("fge",), shapes="u_bolt", parts=parts, attempts=2)
    return plan(cfg, RunOptions(workers=1))


def test_a_bench_log_is_replaced_only_when_it_is_this_runs(tmp_path: Path) -> None:
    from untwine.bench.commands import check_log_destination

    run, other = _bench_plan(3), _bench_plan(4)
    log = tmp_path / "log.json"
    check_log_destination(log, run)  # nothing there
    write_json_atomic(log, run.document())
    check_log_destination(log, run)  # the same run's log
    with pytest.raises(UntwineError, match="--force"):
        check_log_destination(log, other)
    check_log_destination(log, other, force=True)
    (tmp_path / "mine.json").write_text('{"my": "notes"}')
    with pytest.raises(UntwineError, match="--force"):
        check_log_destination(tmp_path / "mine.json", run)


def test_a_picture_that_cannot_be_written_changes_no_result(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    import untwine.bench.tasks as tasks

    calls = []

    def fails(*args: object) -> None:
        calls.append(args)
        raise UntwineError("cannot write pictures/x.png: no space left")

    monkeypatch.setattr(tasks, "_picture", fails)
    spec = SimpleNamespace(pictures=str(tmp_path / "pictures"))
    pictures = tasks.Pictures(spec)  # type: ignore[arg-type]
    step = SimpleNamespace(record=None, decision=None)
    pictures(step)  # type: ignore[arg-type]
    pictures(step)  # type: ignore[arg-type]
    assert pictures.error == "cannot write pictures/x.png: no space left"
    assert len(calls) == 1  # after the first failure no more tries


# ------------------------------------------------------------------ training
def _config(tmp_path: Path, **kw: object) -> object:
    from untwine.learn.config import TrainConfig

    base = dict(
        kind="picknet",
        data=str(tmp_path / "data"),
        out=str(tmp_path / "run"),
        epochs=1,
        batch=8,
        size=64,
        augment=False,
        val_fraction=0.34,
        threads=1,
    )
    return TrainConfig(**(base | kw))  # type: ignore[arg-type]


def test_a_non_finite_loss_stops_training_and_saves_nothing(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    import torch

    import untwine.learn.train as train_mod

    bar_dataset(tmp_path / "data", n=8, seed=1, stem="bar")
    monkeypatch.setattr(train_mod, "loss_fn", lambda kind, out, y, *_: out.maps.mean() * torch.nan)
    with pytest.raises(UntwineError, match="loss became nan"):
        train_mod.train(_config(tmp_path), show_progress=False)
    assert not list((tmp_path / "run").glob("*.safetensors"))


def test_resume_needs_a_checkpoint_of_the_same_network(tmp_path: Path) -> None:
    from untwine.learn.train import train

    bar_dataset(tmp_path / "data", n=8, seed=1, stem="bar")
    with pytest.raises(UntwineError, match="no checkpoint"):
        train(_config(tmp_path), resume=True, show_progress=False)
    train(_config(tmp_path), show_progress=False)
    with pytest.raises(UntwineError, match="stages"):
        train(_config(tmp_path, epochs=2, stages=4), resume=True, show_progress=False)
    with pytest.raises(UntwineError, match="backbone"):
        train(_config(tmp_path, epochs=2, backbone="resnet34"), resume=True, show_progress=False)


def test_weights_of_the_other_network_fail_at_load() -> None:
    from untwine.learn.infer import PickNetModel, PullNetModel
    from untwine.policies.learned import WEIGHTS

    with pytest.raises(UntwineError, match="holds pullnet weights, not picknet"):
        PickNetModel(WEIGHTS / "pullnet.safetensors")
    with pytest.raises(UntwineError, match="holds picknet weights, not pullnet"):
        PullNetModel(WEIGHTS / "picknet.safetensors")
