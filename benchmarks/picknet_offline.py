"""PickNet against FGE on collected scenes, without physics: is the first-ranked grasp
on a part the supervisor calls liftable?

For every PickNet sample of the dataset folders (``pick_scene``: the supervisor's
masks of every liftable part, or, when every part is tangled, of the least buried
ones in SepMap) this takes the first-ranked grasp of

* ``fge``: FGE's top grasp on the sample's height map;
* ``picknet``: the grasp at PickMap's peak weighted by FGE graspability, as the
  ``picknet`` policy grasps (``policies.learned.grasp_on_affordance``);

and counts it a hit when its centre lies within ``--radius`` metres of a liftable
part's mask. Only scenes with a liftable part count for the hit rates (in the others
every pick is a B failure). It also scores pd's pick-or-separate decision (the
decision head's probability of a liftable part >= 0.5, or for weights without the
head PickMap's maximum beats SepMap's) against whether a liftable part exists, by
balanced accuracy, and two sweeps: the maps' maxima with a margin (pick when
``pick_max - sep_max >= m``) and, with a head, its probability against other thresholds.

Scenes from episodes the weights were trained on flatter the network: evaluate on a
dataset collected with another seed, or (``--held-out 0.15``) on the episodes a training
run on the same folders, in the same order, held out.

Run: python benchmarks/picknet_offline.py DATA [DATA ...] [--weights W] [--held-out F]
     [--rank product,square,gate] [--limit N] [--json OUT]
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

import cv2
import numpy as np

from untwine.learn.data import load_arrays, split
from untwine.learn.infer import PickNetModel
from untwine.learn.samples import SCENE_KEY, shard_files
from untwine.policies.learned import WEIGHTS, grasp_on_affordance
from untwine.vision.depth import DepthFrame
from untwine.vision.fge import FGEConfig, detect_grasps, graspability, grasps_from_maps
from untwine.vision.grasp import GripperModel

MATERIAL = 0.005
"""Metres above the floor that count as material (the chance column: a grasp anywhere on
material lands on a liftable part with the share of material that is liftable)."""
MARGINS = (-0.2, -0.1, -0.05, 0.0, 0.05, 0.1, 0.2)
THRESHOLDS = (0.3, 0.4, 0.5, 0.6, 0.7)


def _near(mask: np.ndarray, u: float, v: float, r_px: int) -> bool:
    h, w = mask.shape
    iu, iv = int(round(u)), int(round(v))
    lo_v, hi_v = max(iv - r_px, 0), min(iv + r_px + 1, h)
    lo_u, hi_u = max(iu - r_px, 0), min(iu + r_px + 1, w)
    if lo_v >= hi_v or lo_u >= hi_u:
        return False
    return bool(mask[lo_v:hi_v, lo_u:hi_u].any())


def _grasp(hmap: DepthFrame, pick: np.ndarray, gripper, config: FGEConfig, rule: str):
    """The grasp a PickMap gives under ``rule``: ``product`` (the policies' rule: PickMap
    times FGE graspability), ``square`` (PickMap squared times graspability), ``gate``
    (the most graspable pixel where PickMap is within 80 % of its maximum), ``veto``
    (PickMap's peak among the pixels where FGE finds a grasp)."""
    if rule == "product":
        return grasp_on_affordance(hmap, pick, None, gripper, config)[0]
    if rule == "square":
        return grasp_on_affordance(hmap, pick * pick, None, gripper, config)[0]
    if rule == "veto":  # PickMap alone, FGE only vetoes pixels without a grasp
        maps, scale, _ = graspability(hmap, gripper, config, None)
        h, w = maps.score.shape
        a = cv2.resize(pick.astype(np.float32), (w, h), interpolation=cv2.INTER_AREA)
        rank = np.where(maps.score > 0, a + 1e-3 * maps.score, 0.0).astype(np.float32)
        if rank.max() <= 0:
            return None
        one = FGEConfig(**{**config.__dict__, "top_k": 1, "min_score": 0.0})
        grasps = grasps_from_maps(maps, hmap, scale, gripper, one, score=rank)
        return grasps[0] if grasps else None
    if rule == "gate":
        a = np.where(pick >= 0.8 * float(pick.max()), 1.0, 0.0).astype(np.float32)
        return grasp_on_affordance(hmap, a, None, gripper, config)[0]
    raise SystemExit(f"unknown --rank {rule!r}")


def _balanced(free: np.ndarray, pick: np.ndarray) -> float:
    rates = []
    if free.any():
        rates.append(float(pick[free].mean()))
    if (~free).any():
        rates.append(float((~pick[~free]).mean()))
    return sum(rates) / len(rates) if rates else float("nan")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("data", nargs="+", type=Path)
    ap.add_argument("--weights", type=Path, default=WEIGHTS / "picknet.safetensors")
    ap.add_argument("--radius", type=float, default=0.002, help="metres (default 2 mm)")
    ap.add_argument("--limit", type=int, default=0, help="at most this many shards")
    ap.add_argument("--json", type=Path, help="write the per-shape figures here")
    ap.add_argument(
        "--held-out",
        type=float,
        default=None,
        metavar="FRACTION",
        help="only the episodes a training run on the same folders held out (0.15)",
    )
    ap.add_argument("--split-seed", type=int, default=0, help="that run's --seed")
    ap.add_argument(
        "--rank",
        default="product",
        help="comma-separated grasp rules to compare: product (the policies'), square, gate, veto",
    )
    args = ap.parse_args()
    args.rank = args.rank.split(",")

    import torch

    torch.set_num_threads(1)
    cv2.setNumThreads(1)
    model = PickNetModel(args.weights)
    gripper, config = GripperModel(), FGEConfig()
    files = [f for d in args.data for f in shard_files(d)]
    if args.held_out:
        # the episodes `untwine train --data D1 --data D2 ...` validated on (same folders,
        # same order, its --seed; its default --val-fraction is 0.15)
        arrays = load_arrays(list(args.data), "picknet")
        _, val = split(arrays, args.held_out, args.split_seed)
        files = [files[i] for i in np.unique(val.shard)]
    if args.limit:
        files = files[: args.limit]
    rows: dict[str, dict[str, list]] = {}
    t0 = time.process_time()
    n = 0
    for path in files:
        shape = path.stem.rsplit("-", 1)[0]
        with np.load(path, allow_pickle=False) as z:
            if SCENE_KEY not in z or len(z["pick_depth"]) == 0:
                continue
            depth, scene, px = z["pick_depth"], z[SCENE_KEY], z["pick_pixel_size"]
        keys = (
            "free",
            "chance",
            "fge",
            "margin",
            "picks",
            "liftable",
            *(f"net:{rule}" for rule in args.rank),
        )
        r = rows.setdefault(shape, {k: [] for k in keys})
        for i in range(len(depth)):
            liftable = scene[i, 0] > 0
            if not (liftable.any() or scene[i, 1].any()):
                continue
            hmap = DepthFrame(depth[i].astype(np.float32), pixel_size=float(px[i]))
            r_px = max(1, int(round(args.radius / float(px[i]))))
            grasps = detect_grasps(hmap, gripper, config)
            pred = model.predict(hmap)
            pick = pred.pick
            free = bool(liftable.any())
            r["free"].append(free)
            r["margin"].append(float(pick.max() - pred.sep.max()))
            r["picks"].append(pred.picks())
            r["liftable"].append(np.nan if pred.liftable is None else pred.liftable)
            if free:
                material = depth[i] > MATERIAL
                r["chance"].append(float((liftable & material).sum()) / max(material.sum(), 1))
                r["fge"].append(bool(grasps) and _near(liftable, grasps[0].u, grasps[0].v, r_px))
                for rule in args.rank:
                    g = _grasp(hmap, pick, gripper, config, rule)
                    r[f"net:{rule}"].append(g is not None and _near(liftable, g.u, g.v, r_px))
            n += 1
    cpu = time.process_time() - t0

    print(
        f"{n} scenes from {len(files)} shards, weights {args.weights.name} "
        f"({model.size} px), {cpu / max(n, 1) * 1000:.0f} ms CPU a scene"
    )
    head = f"{'shape':12s} {'scenes':>6s} {'free %':>6s} {'chance %':>8s} {'fge hit %':>9s}"
    head += f" {'net hit %':>9s}"
    head += f" {'pd bal':>6s}" + "".join(f" {f'm{m:+.2f}':>7s}" for m in MARGINS)
    has_head = bool(rows) and not np.isnan(next(iter(rows.values()))["liftable"]).all()
    if has_head:
        head += "".join(f" {f't{t:.1f}':>5s}" for t in THRESHOLDS)
    print(head)
    out: dict[str, dict] = {}
    tot: dict[str, list] = {}
    for shape, r in sorted(rows.items()) + [("all", tot)]:
        if shape != "all":
            for k, v in r.items():
                tot.setdefault(k, []).extend(v)
        hits = {rule: r.get(f"net:{rule}", []) for rule in args.rank}
        free = np.array(r["free"], bool)
        margin = np.array(r["margin"], np.float32)
        bal = {m: _balanced(free, margin >= m) for m in MARGINS}
        decision = _balanced(free, np.array(r["picks"], bool))
        prob = np.array(r["liftable"], np.float32)
        by_t = {t: _balanced(free, prob >= t) for t in THRESHOLDS} if has_head else {}
        fge = float(np.mean(r["fge"])) if r["fge"] else float("nan")
        by_rule = {rule: float(np.mean(h)) if h else float("nan") for rule, h in hits.items()}
        net = by_rule[args.rank[0]]
        chance = float(np.mean(r["chance"])) if r["chance"] else float("nan")
        out[shape] = {
            "scenes": int(len(free)),
            "free": float(free.mean()) if len(free) else float("nan"),
            "chance": chance,
            "fge_hit": fge,
            "picknet_hit": net,
            "picknet_hit_by_rule": by_rule,
            "decision_balanced": decision,
            "maxima_balanced_by_margin": {f"{m:+.2f}": b for m, b in bal.items()},
            "head_balanced_by_threshold": {f"{t:.1f}": b for t, b in by_t.items()},
        }
        line = f"{shape:12s} {len(free):6d} {100 * free.mean():6.1f} {100 * chance:8.1f} "
        line += f"{100 * fge:9.1f} "
        line += f"{100 * net:9.1f} {decision:6.3f}" + "".join(f" {bal[m]:7.3f}" for m in MARGINS)
        line += "".join(f" {by_t[t]:5.3f}" for t in by_t)
        print(line)
    if len(args.rank) > 1:
        for rule in args.rank:
            print(
                f"net hit % with --rank {rule}: {100 * out['all']['picknet_hit_by_rule'][rule]:.1f}"
            )
    if args.json:
        args.json.write_text(json.dumps({"weights": str(args.weights.name), "rows": out}, indent=1))


if __name__ == "__main__":
    main()
