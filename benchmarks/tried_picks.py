"""Tried picks: does PickNet's image tell which pick will take exactly one part out?

    python benchmarks/tried_picks.py collect --seed S [--shapes seen] [--episodes 2]
                                     [--parts 20] --out ROWS.json
    python benchmarks/tried_picks.py fit --train ROWS.json [ROWS.json ...]
                                     --test ROWS.json [ROWS.json ...]

``collect``: ``pdp`` empties ``--episodes`` bins of every shape (the empty task's bins of
seed ``S``), and before every decision the cell is saved, PickNet's own pick (PickMap times
FGE graspability, as the policies grasp) is executed, whether exactly one part reached the
goal bin is recorded, and the cell is restored; then pdp acts as it would have. Each row:
the decision head's 535 input features (``PickNet.image_features``), its probability of a
liftable part, the bin, the shape, and how many parts the tried pick took to the goal bin
(-1: the physics failed). The file is rewritten after every bin.

``fit``: for each bin, how well the head's probability ranks the tried picks' outcomes
(ROC AUC on the test rows), against a class-weighted logistic regression fitted on the
training rows' outcomes (standardised features, L2 over a few strengths), and, in the main
bin, the success of the picks that each ranking would make at the share of scenes the
shipped threshold (0.7) picks in (the regression's L2 chosen on halves of the training
rows).
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

import numpy as np

os.environ.setdefault("MUJOCO_GL", "egl")
SEEN = "u_bolt,s_hook,c_ring,square_ring,bent_hook,coil"
STRENGTHS = (0.01, 0.03, 0.1, 0.3, 1.0)
"""L2 weights (beside the mean loss) of the fitted logistic regressions."""


def collect(args: argparse.Namespace) -> None:
    import torch

    from untwine.episode import EmptyBin, bin_seed, open_cell, run_attempts
    from untwine.learn.infer import _input
    from untwine.learn.samples import Framing
    from untwine.policies.base import Decision
    from untwine.policies.learned import PDPPolicy
    from untwine.runs import preload_torch

    preload_torch()
    torch.set_num_threads(1)
    rows: list[dict] = []
    shape = ""

    class Trying(PDPPolicy):
        needs_state = True

        def act(self, obs, cell=None):  # noqa: ANN001, ANN202
            hmap = obs.height_map()
            net = self.picknet
            framing = Framing.of(hmap.shape, net.size)
            with torch.no_grad():
                _, f = net.net.image_features(_input(framing.heights(hmap.data), net.size))
            pred = net.predict(hmap)
            pick = pred.pick if obs.roi is None else np.where(obs.roi, pred.pick, 0.0)
            d = self._grasp(obs, hmap, pick, Decision(), "pick")
            if d.action is not None and cell is not None:
                state, rng = cell.get_state(), cell.rng_state
                try:
                    out = cell.execute(d.action)
                    n = len(out.transported) if out.valid else -1
                except Exception:  # noqa: BLE001 - a blown-up trial is recorded as -1
                    n = -1
                cell.set_state(state)
                cell.rng_state = rng
                rows.append(
                    {
                        "f": f[0].numpy().tolist(),
                        "liftable": pred.liftable,
                        "bin": obs.bin,
                        "shape": shape,
                        "n": n,
                    }
                )
            return super().act(obs, None)

    t0 = time.perf_counter()
    for shape in args.shapes.split(","):
        for e in range(args.episodes):
            cell = open_cell([f"{shape}:{args.parts}"], bin_seed(args.seed, shape, e))
            policy = Trying(seed=args.seed)
            policy.reset(args.seed)
            records = run_attempts(cell, policy, EmptyBin(), f"tried|{shape}|{e}", 60)
            cell.close()
            args.out.write_text(json.dumps(rows))
            print(
                f"{shape} bin {e}: {len(records)} attempts, {len(rows)} tried picks, "
                f"{time.perf_counter() - t0:.0f} s",
                flush=True,
            )


def _load(files: list[Path]) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    rows = [r for f in files for r in json.loads(f.read_text()) if r["n"] >= 0]
    if not rows or rows[0]["liftable"] is None:
        names = ", ".join(map(str, files))
        raise SystemExit(f"no rows with a decision head's probability in {names}")
    return (
        np.array([r["f"] for r in rows], np.float64),
        np.array([r["liftable"] for r in rows], np.float64),
        np.array([r["n"] == 1 for r in rows]),
        np.array([r["bin"] for r in rows]),
    )


def auc(y: np.ndarray, score: np.ndarray) -> float:
    """ROC AUC: the chance that a success scores above a failure (ties count half)."""
    pos, neg = score[y], score[~y]
    if len(pos) == 0 or len(neg) == 0:
        return float("nan")
    above = (pos[:, None] > neg[None, :]).sum() + 0.5 * (pos[:, None] == neg[None, :]).sum()
    return float(above / (len(pos) * len(neg)))


def _logistic(x: np.ndarray, y: np.ndarray, l2: float):  # noqa: ANN202
    """The decision head's regression (``train.fit_logistic``) of ``y`` on standardised
    ``x``; returns a scorer."""
    import torch

    from untwine.learn.train import fit_logistic

    mean, scale = x.mean(0), x.std(0) + 1e-6
    w, b = fit_logistic(torch.tensor((x - mean) / scale), torch.tensor(y), l2)
    wn, bn = w.numpy(), float(b)
    return lambda xs: ((xs - mean) / scale) @ wn + bn


def _halves(x: np.ndarray, y: np.ndarray, l2: float) -> float:
    """The mean AUC of a regression fitted on one half of the training rows (alternate
    rows), scored on the other: how an L2 strength is chosen without the test rows."""
    a, b = np.arange(len(y)) % 2 == 0, np.arange(len(y)) % 2 == 1
    return 0.5 * (
        auc(y[b], _logistic(x[a], y[a], l2)(x[b])) + auc(y[a], _logistic(x[b], y[b], l2)(x[a]))
    )


def fit(args: argparse.Namespace) -> None:
    tr, te = _load(args.train), _load(args.test)
    print(
        f"train {len(tr[2])} tried picks ({tr[2].mean():.1%} took one part out), "
        f"test {len(te[2])} ({te[2].mean():.1%})"
    )
    for b in ("main", "buffer"):
        mtr, mte = tr[3] == b, te[3] == b
        if not mtr.any() or not mte.any():
            continue
        y, lift = te[2][mte], te[1][mte]
        line = f"{b:6s}: train {mtr.sum()}, test {mte.sum()}, one part out {y.mean():.1%}; "
        line += f"AUC of the head's liftable {auc(y, lift):.3f}; fitted on the outcomes"
        scorers = {}
        for l2 in STRENGTHS:
            scorers[l2] = _logistic(tr[0][mtr], tr[2][mtr], l2)
            line += f" (L2 {l2}) {auc(y, scorers[l2](te[0][mte])):.3f}"
        print(line)
        if b == "main":
            share = float((lift >= 0.7).mean())
            if share > 0:
                best = max(STRENGTHS, key=lambda k: _halves(tr[0][mtr], tr[2][mtr], k))
                fitted = scorers[best](te[0][mte])
                top = fitted >= np.quantile(fitted, 1 - share)
                print(
                    f"        picking in {share:.0%} of the main-bin scenes: by liftable >= 0.7 "
                    f"{y[lift >= 0.7].mean():.1%} take one part out, by the fitted ranking "
                    f"(L2 {best}) {y[top].mean():.1%}"
                )


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    sub = ap.add_subparsers(dest="command", required=True)
    c = sub.add_parser("collect")
    c.add_argument("--seed", type=int, required=True)
    c.add_argument("--shapes", default=SEEN)
    c.add_argument("--episodes", type=int, default=2)
    c.add_argument("--parts", type=int, default=20)
    c.add_argument("--out", type=Path, required=True)
    f = sub.add_parser("fit")
    f.add_argument("--train", type=Path, nargs="+", required=True)
    f.add_argument("--test", type=Path, nargs="+", required=True)
    args = ap.parse_args(argv)
    if args.command == "collect":
        collect(args)
    else:
        missing = [p for p in args.train + args.test if not p.is_file()]
        if missing:
            print(f"no such file: {missing[0]}", file=sys.stderr)
            return 2
        fit(args)
    return 0


if __name__ == "__main__":
    sys.exit(main())
