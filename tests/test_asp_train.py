"""ASPNet itself and its training on synthetic harness trials (torch): the network's
pairs, the grasp-local features, full training with resume, active learning, the CLI."""

from __future__ import annotations

import json

import numpy as np
import pytest

from untwine.learn.asp import COMPLEXITY
from untwine.learn.asp_data import UNTRIED, write_shard


# ------------------------------------------------------------------ synthetic harness trials
def synthetic_trials(folder, scenes=24, grasps=4, seed=0, protocol="all"):
    """Scenes where a grasp needs complexity >= 4 in the middle half of the bin's width and
    >= 1 outside it, +2 where a tall block stands in the scene (clipped to 6); the rule is
    symmetric under the 180 degree turn the training augments with."""
    rng = np.random.default_rng(seed)
    for sc in range(scenes):
        h = np.zeros((48, 64), np.float32)
        tall = sc % 2 == 0
        if tall:
            h[20:28, 28:36] = 0.09
        g = np.stack([rng.uniform(2, 61, grasps), rng.uniform(2, 45, grasps)], axis=1)
        o = np.zeros((grasps, 7), np.int8)
        for k, (u, _) in enumerate(g):
            need = min(6, (4 if abs(u - 31.5) < 16 else 1) + (2 if tall else 0))
            o[k] = need <= COMPLEXITY
        if protocol == "one":
            keep = rng.integers(0, 7, grasps)
            o = np.where(np.arange(7)[None, :] == keep[:, None], o, UNTRIED).astype(np.int8)
        write_shard(
            folder / f"syn-{sc:03d}.npz",
            h,
            0.002,
            g,
            np.zeros((grasps, 4)),
            rng.uniform(0.5, 1.0, grasps),
            o,
            {"name": f"syn-{sc:03d}", "protocol": protocol},
        )
    return folder


torch = pytest.importorskip("torch")


def test_aspnet_pairs_equal_forward_per_pair():
    from untwine.learn.aspnet import ASPNet

    torch.manual_seed(0)
    net = ASPNet(width=8).eval()
    x = torch.rand(1, 1, 64, 64)
    uv = torch.tensor([[0.2, 0.3], [0.8, 0.5]])
    p = net.pairs(x, uv)
    assert p.shape == (2, 7)
    with torch.no_grad():
        one = torch.sigmoid(net(x, uv[1:2], torch.tensor([5])))
    assert float(one) == pytest.approx(float(p[1, 5]), abs=1e-6)


def test_aspnet_local_features_see_under_the_grasp():
    """With local features, the score depends on what lies under the grasp; the thesis's
    pooled network cannot tell two grasps apart by the image alone."""
    from untwine.learn.aspnet import ASPNet

    torch.manual_seed(0)
    x = torch.zeros(1, 1, 64, 64)
    x[..., 0:16, 0:16] = 1.0
    uv = torch.tensor([[0.1, 0.1], [0.9, 0.9]])
    for local in (True, False):
        net = ASPNet(width=8, grasp_units=1, local=local).eval()
        # silence the grasp branch: any difference must come from the image features
        torch.nn.init.zeros_(net.grasp_fc[0].weight)
        p = net.pairs(x, uv)
        assert (not torch.allclose(p[0], p[1])) == local


def test_the_card_names_the_collection_command(tmp_path):
    """From the trials folder's collection.json, with the folder as a placeholder."""
    from untwine.learn.asp_train import harness_collect_commands

    folder = tmp_path / "trials-v1"
    folder.mkdir()
    (folder / "collection.json").write_text(json.dumps({
        "format": "untwine-harness-collection-1", "out": str(folder), "shapes": ["harness_74"],
        "piles": 80, "seed": 0, "harnesses": [10, 15], "grasps": 3, "spacing": 0.03,
        "protocol": "all", "actions": ["a_dl", "a_tfs"],
    }))  # fmt: skip
    (cmd,) = harness_collect_commands(str(folder))
    assert cmd == (
        "`untwine collect --task harness --shapes harness_74 --piles 80 --seed 0 "
        "--harnesses 10-15 --grasps 3 --spacing 0.03 --protocol all --actions a_dl,a_tfs "
        "--out DATA/trials-v1`"
    )
    assert str(tmp_path) not in cmd


def test_train_full_learns_the_rule_and_resumes(tmp_path):
    from untwine.learn.asp_train import AspConfig, train_aspnet
    from untwine.learn.aspnet import load_aspnet

    data = synthetic_trials(tmp_path / "data")
    cfg = AspConfig(
        data=str(data), out=str(tmp_path / "run"), epochs=12, batch=32, size=32, width=8,
        lr=3e-3, device="cpu", threads=1,
    )  # fmt: skip
    half = AspConfig(**{**cfg.__dict__, "epochs": 6})
    train_aspnet(half, show_progress=False)
    result = train_aspnet(cfg, resume=True, show_progress=False)
    h = result["history"]
    assert [r["epoch"] for r in h] == list(range(1, 13))
    best = min(h, key=lambda r: r["val_loss"])
    assert best["val_accuracy"] >= 0.85
    pol = best["policy"]
    assert pol["aspnet_success"] >= pol["dl_success"] + 0.3  # a_dl fails everywhere here
    assert pol["aspnet_complexity"] < 6  # it does not just play a_tfs
    net, meta = load_aspnet(tmp_path / "run" / "aspnet.safetensors")
    assert meta["kind"] == "aspnet" and meta["size"] == 32
    card = (tmp_path / "run" / "aspnet.md").read_text()
    assert "untwine train aspnet --data DATA/data --mode full" in card
    assert "| collected by | `DATA/data`: no readable collection.json |" in card
    # an uninterrupted run gives the same history
    again = train_aspnet(
        AspConfig(**{**cfg.__dict__, "out": str(tmp_path / "run2")}), show_progress=False
    )
    assert [round(r["val_loss"], 5) for r in again["history"]] == [
        round(r["val_loss"], 5) for r in h
    ]


def test_train_active_runs_algorithm_2(tmp_path):
    from untwine.learn.asp_train import AspConfig, train_aspnet

    data = synthetic_trials(tmp_path / "data", scenes=16, protocol="one")
    cfg = AspConfig(
        data=str(data), out=str(tmp_path / "run"), mode="active", epochs=4,
        fine_tune_epochs=2, batch=32, size=32, width=8, device="cpu", threads=1,
        init_per_action=3, max_rounds=3, patience=3,
    )  # fmt: skip
    result = train_aspnet(cfg, show_progress=False)
    rounds = result["rounds"]
    assert rounds[0]["round"] == 0 and rounds[0]["train"] <= 7 * 3
    for prev, r in zip(rounds, rounds[1:], strict=False):
        assert r["train"] == prev["train"] + r["moved"] and r["moved"] > 0
    meta = json.loads(
        __import__("safetensors")
        .safe_open(str(tmp_path / "run" / "last.safetensors"), framework="pt")
        .metadata()["untwine"]
    )
    assert len(meta["active"]["rounds"]) == len(rounds)
    assert "Active learning (table 4.2)" in (tmp_path / "run" / "aspnet.md").read_text()
    assert (tmp_path / "run" / "aspnet_initial.safetensors").is_file()  # Ours-IM


def test_train_cli_errors(tmp_path, capsys):
    from untwine.cli import main

    assert main(["train", "aspnet", "--data", str(tmp_path / "none")]) == 2
    assert "no such dataset folder" in capsys.readouterr().err
    assert main(["train", "aspnet", "--data", str(tmp_path), "--backbone", "resnet18"]) == 2
    assert "--backbone does not apply to aspnet" in capsys.readouterr().err
    assert main(["train", "picknet", "--data", str(tmp_path), "--ratio", "0.4"]) == 2
    assert "--ratio does not apply to picknet" in capsys.readouterr().err
    assert main(["train", "aspnet", "--data", str(tmp_path), "--mode", "active", "--ratio",
                 "2"]) == 2  # fmt: skip
    assert "--ratio must be in (0, 1]" in capsys.readouterr().err
    assert main(["train", "picknet", "--data", str(tmp_path), "--success", "alone"]) == 2
    assert "--success does not apply to picknet" in capsys.readouterr().err
    synthetic_trials(tmp_path / "syn", scenes=2)  # shards without trial records
    out = str(tmp_path / "run")
    assert main(["train", "aspnet", "--data", str(tmp_path / "syn"), "--success", "alone",
                 "--out", out]) == 2  # fmt: skip
    assert "no trial records in meta; --success alone needs them" in capsys.readouterr().err
