"""Decision time of chapter 4's policies on harness piles, one core (issue 13's <= 0.3 s).

    python benchmarks/aspnet_decide.py [--shape harness_74] [--harnesses 12] [--bins 3]
                                       [--size 128] [--width 16] [--grasps 10] [--repeats 5]

A decision is everything between the observation and the action: height map, FGE and
its refined candidates, and for ``asp_fm`` ASPNet over every (grasp, action) pair and
action-grasp inference. ASPNet's time does not depend on what its weights learned, so
the network is one of the given size and width, freshly initialised (no trained weights
are needed to time it). Prints median and slowest CPU ms per decision and policy.
"""

from __future__ import annotations

import argparse
import os
import statistics
import tempfile
import time
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--shape", default="harness_74")
    ap.add_argument("--harnesses", type=int, default=12)
    ap.add_argument("--bins", type=int, default=3)
    ap.add_argument("--size", type=int, default=128)
    ap.add_argument("--width", type=int, default=16)
    ap.add_argument("--grasps", type=int, default=10)
    ap.add_argument("--repeats", type=int, default=5)
    args = ap.parse_args()

    from untwine.runs import limit_threads, preload_torch

    limit_threads()
    preload_torch()
    import cv2
    import torch

    from untwine.learn.aspnet import KIND, ASPNet
    from untwine.learn.checkpoint import save_checkpoint
    from untwine.policies import make_policy
    from untwine.sim import SimCell

    torch.set_num_threads(1)
    cv2.setNumThreads(1)
    weights = Path(tempfile.mkdtemp()) / "aspnet.safetensors"
    net = ASPNet(width=args.width)
    save_checkpoint(weights, net, {"kind": KIND, "size": args.size, "network": net.config})
    policies = {
        "fge": make_policy("fge"),
        "dl": make_policy("dl"),
        "asp_fm": make_policy("asp_fm", aspnet=weights, grasps=args.grasps),
    }
    times: dict[str, list[float]] = {k: [] for k in policies}
    cell = SimCell()
    try:
        for b in range(args.bins):
            cell.reset([f"{args.shape}:{args.harnesses}"], seed=b)
            obs = cell.observation("main")
            for name, p in policies.items():
                p.act(obs)  # warm
                for _ in range(args.repeats):
                    c0 = time.process_time()
                    p.act(obs)
                    times[name].append(1e3 * (time.process_time() - c0))
    finally:
        cell.close()
    print(
        f"{args.shape} x {args.harnesses}, {args.bins} piles x {args.repeats}; ASPNet "
        f"{args.size} px, width {args.width}, {args.grasps} grasps x 7 actions; one core"
    )
    for name, t in times.items():
        print(f"{name:8s} median {statistics.median(t):6.0f} ms   max {max(t):6.0f} ms CPU")


if __name__ == "__main__":
    main()
