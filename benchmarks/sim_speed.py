"""Speed of the simulated cell: settling, one pick attempt, depth rendering.

Run: MUJOCO_GL=egl python benchmarks/sim_speed.py [--seeds 3]
"""

from __future__ import annotations

import argparse
import os
import statistics
import time

os.environ.setdefault("MUJOCO_GL", "egl")

from untwine.policies import make_policy  # noqa: E402
from untwine.sim import SimCell  # noqa: E402


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--seeds", type=int, default=3)
    ap.add_argument("--shape", default="u_bolt")
    args = ap.parse_args()
    cell = SimCell()
    for n in (20, 30):
        walls, sims = [], []
        for seed in range(args.seeds):
            cell.reset([f"{args.shape}:{n}"], seed=seed)
            walls.append(cell.timing["place_s"] + cell.timing["settle_s"])
            sims.append(cell.timing["settle_sim_s"])
        print(
            f"settle {n} parts: {statistics.median(walls):.2f} s wall "
            f"(median of {args.seeds}; {statistics.median(sims):.2f} s simulated)"
        )
    picks = []
    for seed in range(args.seeds):
        cell.reset([f"{args.shape}:20"], seed=seed)
        t = time.perf_counter()
        action = make_policy("fge").act(cell.observation("main", with_mask=False))
        if action is not None:
            out = cell.execute(action)
            _ = len(out.transported)
        picks.append(time.perf_counter() - t)
    print(
        f"pick attempt, 20 parts (observe + FGE + execute + count): "
        f"{statistics.median(picks):.2f} s wall (median of {args.seeds})"
    )
    cam = cell._cam()
    for with_mask in (False, True):
        ts = []
        for _ in range(10):
            t = time.perf_counter()
            cam.render(cell.data, cell.idx.cameras["main"], with_mask=with_mask)
            ts.append(time.perf_counter() - t)
        what = "depth + part mask" if with_mask else "depth"
        print(f"render 512x512 {what}: {1000 * statistics.median(ts):.1f} ms")


if __name__ == "__main__":
    main()
