"""PickNet / PullNet: shapes, augmentation alignment, PullNet's rotation bookkeeping,
a tiny training run that lowers the loss, checkpoints that load, shipped weights."""

from __future__ import annotations

import json
import math
import re
from pathlib import Path

import numpy as np
import pytest
import torch

from conftest import bar_dataset
from untwine.collect.episode import write_shard
from untwine.collect.label import rotation_to_right
from untwine.errors import UntwineError
from untwine.learn.augment import Augment, AugmentConfig
from untwine.learn.checkpoint import load_network
from untwine.learn.data import load_arrays
from untwine.learn.infer import PullNetModel, rotate_about_centre
from untwine.learn.nets import PickNet, PullNet
from untwine.learn.train import (
    TrainConfig,
    balanced_accuracy,
    decision_counts,
    learning_rate,
    train,
)
from untwine.policies.learned import WEIGHTS
from untwine.vision.depth import DepthFrame


@pytest.mark.parametrize("size", [64, 96])
def test_output_shapes(size: int) -> None:
    x = torch.rand(2, 1, size, size)
    with torch.no_grad():
        p = PickNet().eval()(x)
        q = PullNet().eval()(x)
        old = PickNet(decision_head=False).eval()(x)
    assert p.maps.shape == (2, 2, size, size)
    assert float(p.maps.min()) >= 0 and float(p.maps.max()) <= 1
    assert p.liftable is not None and p.liftable.shape == (2,)
    assert old.maps.shape == (2, 2, size, size) and old.liftable is None
    assert q.shape == (2, 1, size, size)


@pytest.mark.parametrize("seed", range(4))
def test_augmentation_keeps_image_and_labels_aligned(seed: int) -> None:
    torch.manual_seed(seed)
    img = torch.zeros(1, 64, 64)
    img[0, 20:30, 10:50] = 1.0
    img[0, 30:50, 40:46] = 1.0
    lab = torch.stack([img[0], torch.zeros(64, 64)])
    aug = Augment(AugmentConfig(noise_std=0.0, gamma=(1.0, 1.0)))
    a, b = aug(img, lab)
    inter = ((a[0] > 0.5) & (b[0] > 0.5)).sum()
    union = ((a[0] > 0.5) | (b[0] > 0.5)).sum()
    assert float(inter) / float(union) > 0.8
    assert float(b[1].abs().max()) == 0.0  # the empty map stays empty


class _ArrowNet(torch.nn.Module):
    """A stand-in PullNet: high where a pixel's value plus the value 10 px to its right
    is highest, i.e. at the tail of an 'arrow' that points right."""

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        shifted = torch.zeros_like(x)
        shifted[..., :-10] = x[..., 10:]
        return 20.0 * (x + 0.5 * shifted) - 10.0


@pytest.mark.parametrize("k", range(8))
def test_pullnet_rotation_bookkeeping(k: int) -> None:
    """Only one of the eight directions is right; the choice must find it and map the
    point and the direction back to the unrotated image."""
    size = 64
    c = (size - 1) / 2
    # the direction that rotation k turns to +u, built like the training samples are
    inv = np.linalg.inv(np.vstack([rotate_about_centre(np.pi * k / 4, size), [0, 0, 1]]))
    d = inv[:2, :2] @ np.array([1.0, 0.0])
    d /= np.linalg.norm(d)
    np.testing.assert_allclose(
        rotation_to_right((d[0], d[1]), size), rotate_about_centre(np.pi * k / 4, size), atol=1e-9
    )
    tail = np.array([c - 8 * d[0], c - 8 * d[1]])
    head = tail + 10 * d
    h = np.zeros((size, size), np.float32)
    for p, value in ((tail, 0.05), (head, 0.025)):
        u, v = np.rint(p).astype(int)
        h[v - 1 : v + 2, u - 1 : u + 2] = value
    model = PullNetModel.__new__(PullNetModel)
    model.net, model.size, model.device = _ArrowNet(), size, torch.device("cpu")
    choice = model.choose(DepthFrame(h, pixel_size=0.001))
    assert choice.index == k
    np.testing.assert_allclose(choice.direction, d, atol=1e-6)
    assert np.hypot(choice.u - tail[0], choice.v - tail[1]) <= 2.5  # within the 3x3 marker


def _tiny(tmp_path, out: str, epochs: int) -> TrainConfig:
    """A PickNet run of a few seconds on ``conftest.bar_dataset`` in ``tmp_path / "data"``."""
    return TrainConfig(
        kind="picknet",
        data=str(tmp_path / "data"),
        out=str(tmp_path / out),
        epochs=epochs,
        batch=8,
        size=64,
        lr=3e-3,
        augment=False,
        val_fraction=0.34,
        threads=1,
    )


def test_tiny_training_lowers_the_loss_and_resumes(tmp_path) -> None:
    bar_dataset(tmp_path / "data")
    cfg = _tiny(tmp_path, "run", 3)
    result = train(cfg, show_progress=False)
    h = result["history"]
    assert h[-1]["train_loss"] < h[0]["train_loss"]
    model, meta = load_network(tmp_path / "run" / "picknet.safetensors")
    assert not model.training and meta["kind"] == "picknet" and meta["size"] == 64
    card = (tmp_path / "run" / "picknet.md").read_text()
    assert "--data DATA/data" in card and str(tmp_path) not in card  # no path of one machine
    cfg.epochs = 4
    again = train(cfg, resume=True, show_progress=False)
    assert len(again["history"]) == 4 and again["history"][:3] == h


def test_init_fine_tunes_given_weights_and_the_card_keeps_every_step(tmp_path) -> None:
    bar_dataset(tmp_path / "data")
    first = _tiny(tmp_path, "first", 2)
    a = train(first, show_progress=False)
    weights = tmp_path / "first" / "picknet.safetensors"
    second = TrainConfig(**{**first.__dict__, "out": str(tmp_path / "second"), "epochs": 1})
    second.init = str(weights)
    b = train(second, show_progress=False)
    _, meta = load_network(tmp_path / "second" / "picknet.safetensors")
    # the start is the first run's best epoch, evaluated on the same validation split
    best_a = max(a["history"], key=lambda h: (h["val_metric"], -h["val_loss"]))
    assert meta["initial"]["val_loss"] == pytest.approx(best_a["val_loss"], rel=1e-5)
    assert [s["weights"] for s in meta["lineage"]] == ["picknet.safetensors"]
    assert meta["lineage"][0]["command"].startswith("untwine train picknet --data DATA/data")
    card = (tmp_path / "second" / "picknet.md").read_text()
    assert "Fine-tuned from `picknet.safetensors`" in card and "## Earlier steps" in card
    assert "| 0 (start) |" in card and "--init picknet.safetensors" in card
    assert str(tmp_path) not in card and len(b["history"]) == 1
    # a third step keeps both earlier ones
    third = TrainConfig(**{**second.__dict__, "out": str(tmp_path / "third")})
    third.init = str(tmp_path / "second" / "picknet.safetensors")
    train(third, show_progress=False)
    _, meta3 = load_network(tmp_path / "third" / "picknet.safetensors")
    assert len(meta3["lineage"]) == 2 and "--init" in meta3["lineage"][1]["command"]
    wrong = TrainConfig(**{**second.__dict__, "out": str(tmp_path / "wrong"), "size": 96})
    with pytest.raises(UntwineError, match="--init: .* size 64 network"):
        train(wrong, show_progress=False)


def test_init_takes_the_maps_of_weights_with_or_without_a_decision_head(tmp_path) -> None:
    from safetensors.torch import save_file

    from untwine.learn.checkpoint import save_checkpoint
    from untwine.learn.nets import make_network
    from untwine.learn.train import _start_from

    torch.manual_seed(3)
    meta = {"kind": "picknet", "backbone": "resnet18", "stages": 3, "size": 64}
    x = torch.rand(1, 1, 64, 64)
    for head in (False, True):
        old = make_network("picknet", decision_head=head)
        save_checkpoint(tmp_path / "old.safetensors", old, dict(meta, decision_head=head))
        loaded, _ = load_network(tmp_path / "old.safetensors")
        with torch.no_grad():
            assert (loaded(x).liftable is None) == (not head)  # no head: pd compares maxima
        new = make_network("picknet", decision_head=False)  # as train() builds it
        _start_from(new, TrainConfig(size=64, init=str(tmp_path / "old.safetensors")))
        new.eval()
        with torch.no_grad():
            assert torch.equal(new(x).maps, loaded(x).maps)
    # weights that do not fit (a key this network lacks) are refused, not half-loaded
    tensors = {f"model.{k}": v for k, v in old.state_dict().items()}
    tensors["model.extra.weight"] = torch.zeros(1)
    odd = tmp_path / "odd.safetensors"
    save_file(tensors, str(odd), metadata={"untwine": json.dumps(meta)})
    with pytest.raises(UntwineError, match="does not fit this network .extra.weight"):
        _start_from(make_network("picknet"), TrainConfig(size=64, init=str(odd)))


def _bars(folder, n: int = 16, size: int = 64) -> None:
    """Shards whose label a depth image shows: two bars (one liftable) or one (tangled)."""
    rng = np.random.default_rng(5)
    for shard in range(3):
        depth = np.zeros((n, size, size), np.float32)
        maps = np.zeros((n, 2, size, size), np.uint8)
        for i in range(n):
            free = i % 2 == 0
            for k in range(2 if free else 1):
                u, v = rng.integers(4, size - 20), 6 + 28 * k + int(rng.integers(0, 8))
                depth[i, v : v + 5, u : u + 16] = 0.006
                maps[i, 0 if free else 1, v : v + 5, u : u + 16] = 1
        write_shard(
            folder / f"bars-{shard}.npz",
            {"pick_depth": depth, "pick_maps": maps, "pick_scene": maps},
            {"episode": shard},
        )


def test_the_decision_head_is_fitted_on_the_best_epoch_and_decides(tmp_path) -> None:
    """The maps are trained for one epoch only, so their maxima barely tell the scenes
    apart; the head, fitted on the finished network's image features (among them how much
    of the image is material), tells them apart on the validation scenes."""
    _bars(tmp_path / "data")
    cfg = _tiny(tmp_path, "run", 1)
    result = train(cfg, show_progress=False)
    model, meta = load_network(Path(result["best"]))
    assert meta["decision_head"] is True
    fitted = meta["decision"]
    assert fitted["train_balanced"] == 1.0 and fitted["val_balanced"] == 1.0
    assert fitted["val_scenes"] == 16 and fitted["train_scenes"] == 32
    card = Path(result["card"]).read_text()
    assert "| decision | decision head (logistic regression, L2 0.1): pick-or-separate" in card
    from untwine.learn.infer import PickNetModel
    from untwine.vision.depth import DepthFrame

    net = PickNetModel(result["best"])
    with np.load(tmp_path / "data" / "bars-0.npz") as z:
        depth = z["pick_depth"]
    for i in range(4):
        pred = net.predict(DepthFrame(depth[i], pixel_size=0.002))
        assert pred.liftable is not None and pred.picks() == (i % 2 == 0)
    # a folder of one label fits no head: the checkpoint decides by the maxima
    from untwine.learn.data import load_arrays
    from untwine.learn.train import fit_decision

    one = load_arrays(tmp_path / "data", "picknet")
    one = one.take(np.flatnonzero(one.labels.reshape(len(one), 2, -1)[:, 0].max(-1) > 0))
    assert fit_decision(Path(result["best"]), one, one, cfg, torch.device("cpu")) is None


def test_epochs_0_with_init_fits_the_head_and_keeps_the_maps(tmp_path) -> None:
    with pytest.raises(UntwineError, match="0 only for picknet with --init"):
        TrainConfig(epochs=0).check()
    _bars(tmp_path / "data")
    parent = train(_tiny(tmp_path, "parent", 1), show_progress=False)
    cfg = _tiny(tmp_path, "head", 0)
    cfg.init = parent["best"]
    result = train(cfg, show_progress=False)
    old, _ = load_network(Path(parent["best"]))
    new, meta = load_network(Path(result["best"]))
    x = torch.rand(2, 1, 64, 64)
    with torch.no_grad():
        assert torch.equal(old(x).maps, new(x).maps) and new(x).liftable is not None
    assert meta["history"] == [] and meta["best_epoch"] == 0
    assert meta["decision"]["val_balanced"] == 1.0
    card = Path(result["card"]).read_text()
    assert "unchanged (`--epochs 0`)" in card and "| 0 (start) |" in card
    assert "0 (the --init weights, not trained further)" in card


def test_bce_map_loss_trains_and_the_card_names_it(tmp_path) -> None:
    with pytest.raises(UntwineError, match="unknown --map-loss 'l1'"):
        TrainConfig(map_loss="l1").check()
    bar_dataset(tmp_path / "data")
    cfg = _tiny(tmp_path, "bce", 1)
    cfg.map_loss = "bce"
    result = train(cfg, show_progress=False)
    assert math.isfinite(result["history"][0]["val_loss"])
    assert "--map-loss bce" in (tmp_path / "bce" / "picknet.md").read_text()
    # a confident miss (0.01 on a labelled pixel) costs -ln(0.01) = 4.6 under BCE, 0.98 under MSE
    from untwine.learn.nets import PickOutput
    from untwine.learn.train import loss_fn

    target = torch.zeros(1, 2, 4, 4)
    target[0, 0, 1, 1] = 1
    maps = torch.full((1, 2, 4, 4), 0.01)
    out = PickOutput(maps, None)
    assert float(loss_fn("picknet", out, target, map_loss="bce")) > 4.5 * float(
        loss_fn("picknet", out, target)
    )


def test_cosine_schedule_decays_from_lr_to_five_percent() -> None:
    cfg = TrainConfig(lr=2e-3)
    rates = [learning_rate(cfg, step, 50) for step in range(50)]
    assert rates[0] == pytest.approx(2e-3) and rates[-1] == pytest.approx(1e-4)
    assert all(a >= b for a, b in zip(rates, rates[1:], strict=False))
    flat = TrainConfig(lr=2e-3, schedule="constant")
    assert {learning_rate(flat, step, 50) for step in range(50)} == {2e-3}
    with pytest.raises(UntwineError, match="schedule"):
        train(TrainConfig(schedule="step"), show_progress=False)


@pytest.mark.parametrize("kind", ["picknet", "pullnet"])
def test_shipped_weights_load_and_run(kind: str) -> None:
    path = WEIGHTS / f"{kind}.safetensors"
    assert path.is_file(), f"shipped {kind} weights are missing: {path}"
    model, meta = load_network(path)
    assert meta["kind"] == kind and not model.training
    s = int(meta["size"])
    with torch.no_grad():
        out = model(torch.zeros(1, 1, s, s))
    maps = out.maps if kind == "picknet" else out
    assert maps.shape[-2:] == (s, s) and torch.isfinite(maps).all()
    card = (WEIGHTS / f"{kind}.md").read_text()
    assert f"untwine train {kind}" in card and "untwine collect" in card
    assert not re.search(r"(^|[ `(])/(work|tmp|home|root)/", card), "a path of one machine"


@pytest.mark.parametrize(("parts", "seed"), [("s_hook:6", 3), ("c_ring:6", 5)])
def test_shipped_picknet_peaks_on_a_part_the_supervisor_would_lift(parts: str, seed: int) -> None:
    """On a fixed settled bin the shipped PickMap's maximum (inside the grasp region)
    lies on a part with no crossings. Networks of the same architecture with random
    weights (seeds 0-2) put it on the floor or on a tangled part in one of these bins."""
    from untwine.learn.infer import PickNetModel
    from untwine.oracle.supervisor import recog_tangle
    from untwine.sim import SimCell

    cell = SimCell()
    cell.reset([parts], seed=seed)
    obs = cell.observation("main")
    active = [i for i, where in enumerate(cell.part_locations()) if where == "main"]
    plan = recog_tangle(cell.part_skeletons(), None, active)
    assert plan.rule == "a"  # the bin holds parts that lie apart from the others
    pick = PickNetModel(WEIGHTS / "picknet.safetensors").predict(obs.height_map()).pick
    assert obs.roi is not None and obs.mask is not None
    v, u = np.unravel_index(np.argmax(np.where(obs.roi, pick, 0.0)), pick.shape)
    assert int(obs.mask[v, u]) in plan.candidates, (int(obs.mask[v, u]), plan.candidates)


def test_scene_labels_are_required_unless_outcome_labels_are_asked_for(tmp_path) -> None:
    depth = np.zeros((2, 32, 32), np.float32)
    maps = np.zeros((2, 2, 32, 32), np.uint8)
    maps[0, 0, 3:5, 3:9] = 1
    maps[1, 1, 9:12, 3:9] = 1
    write_shard(tmp_path / "old-0.npz", {"pick_depth": depth, "pick_maps": maps}, {})
    with pytest.raises(UntwineError, match="--labels outcome"):
        load_arrays(tmp_path, "picknet")
    assert len(load_arrays(tmp_path, "picknet", labels="outcome")) == 2
    empty = np.zeros_like(maps)
    empty[1] = maps[1]
    write_shard(
        tmp_path / "old-0.npz", {"pick_depth": depth, "pick_maps": maps, "pick_scene": empty}, {}
    )
    a = load_arrays(tmp_path, "picknet")  # a sample whose scene maps are empty is left out
    assert len(a) == 1 and a.labels[0, 1].any() and not a.labels[0, 0].any()


def test_decision_counts_read_the_head_or_else_compare_the_two_maxima() -> None:
    from untwine.learn.nets import PickOutput

    target = torch.zeros(4, 2, 8, 8)
    target[0, 0, 1, 1] = target[1, 0, 2, 2] = target[2, 1, 3, 3] = target[3, 1, 4, 4] = 1
    maps = torch.zeros(4, 2, 8, 8)
    maps[0, 0, 0, 0] = 0.9  # pick label, picks
    maps[1, 1, 0, 0] = 0.9  # pick label, separates
    maps[2, 1, 0, 0] = 0.9  # sep label, separates
    maps[3, 1, 0, 0] = 0.9  # sep label, separates
    counts = decision_counts(PickOutput(maps, None), target)
    assert counts.tolist() == [[1, 1], [0, 2]]
    assert balanced_accuracy(counts) == pytest.approx(0.75)
    # with the head, its logit decides whatever the maps say: pick, pick, pick, separate
    head = PickOutput(maps, torch.tensor([2.0, 0.5, 0.1, -1.0]))
    assert decision_counts(head, target).tolist() == [[2, 0], [1, 1]]


def test_limit_takes_whole_episodes_and_keeps_validation(tmp_path) -> None:
    from untwine.learn.data import limit_episodes, split

    bar_dataset(tmp_path, n=6)
    a = load_arrays(tmp_path, "picknet")
    train_a, val_a = split(a, 0.34, 0)
    small = limit_episodes(train_a, 7, 0)
    assert len(small) == 7 and set(small.shard) <= set(train_a.shard)
    assert len(limit_episodes(train_a, 10**6, 0)) == len(train_a)
    with pytest.raises(UntwineError):
        limit_episodes(train_a, 0, 0)


def test_train_command_passes_every_setting_to_the_config(monkeypatch, tmp_path) -> None:
    import untwine.learn.train as train_mod
    from untwine.cli import main

    seen = {}

    def fake_train(cfg, resume=False, show_progress=True):
        seen["cfg"] = cfg
        return {"history": [], "samples": {}, "wall_s": 0.0, "best": "b", "last": "l"}

    monkeypatch.setattr(train_mod, "train", fake_train)
    args = ["train", "picknet", "--data", str(tmp_path), "--stages", "4", "--schedule"]
    init = tmp_path / "w.safetensors"
    init.write_bytes(b"")  # only its existence is checked before training starts
    args += ["constant", "--size", "96", "--out", str(tmp_path / "run"), "--init", str(init)]
    assert main(args) == 0
    cfg = seen["cfg"]
    assert (cfg.stages, cfg.schedule, cfg.size, cfg.init) == (4, "constant", 96, str(init))
