"""Throughput of data collection: labelled samples per core-hour, 1 -> 2 workers, and Ray.

    python benchmarks/collect_speed.py [--shapes u_bolt,s_hook] [--parts 10] [--episodes 2]
                                       [--workers 1,2] [--ray]

Each configuration collects the same episodes (same seeds) into a fresh
temporary folder. Reported per configuration: samples, wall time, samples
per core-hour of wall time (samples / (wall x workers)), and where the
workers' time went (reset = drop and settle, observe = depth render,
decide = supervisor + FGE, execute = physics of the motion, label, write).
"""

from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")


def run(shapes: list[str], parts: int, episodes: int, workers: int, backend: str) -> dict:
    from untwine.collect.dataset import plan_collection
    from untwine.collect.episode import collect_episode
    from untwine.runs import RunOptions, execute

    with tempfile.TemporaryDirectory() as tmp:
        col = plan_collection(Path(tmp), shapes, parts, episodes)
        t0 = time.perf_counter()
        execute(col, collect_episode, RunOptions(workers=workers, backend=backend))
        wall = time.perf_counter() - t0
        totals = col.totals()
    timing: dict[str, float] = {}
    for e in col.episodes.values():
        for k, v in e["timing"].items():
            timing[k] = timing.get(k, 0.0) + v
    episode_s = sum(e["wall_s"] for e in col.episodes.values())
    attempts = sum(e["attempts"] for e in col.episodes.values())
    return {
        "backend": backend,
        "workers": workers,
        "samples": totals["samples"],
        "counts": totals["counts"],
        "attempts": attempts,
        "wall_s": wall,
        "per_core_hour": 3600 * totals["samples"] / (wall * workers),
        "per_episode_hour": 3600 * totals["samples"] / episode_s if episode_s else 0.0,
        "timing": timing,
        "episode_s": episode_s,
    }


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--shapes", default="u_bolt,s_hook")
    ap.add_argument("--parts", type=int, default=10)
    ap.add_argument("--episodes", type=int, default=2, help="per shape")
    ap.add_argument("--workers", default="1,2")
    ap.add_argument("--ray", action="store_true", help="also run on Ray with the most workers")
    args = ap.parse_args(argv)
    shapes = [s for s in args.shapes.split(",") if s]
    configs = [("local", int(w)) for w in args.workers.split(",")]
    if args.ray:
        configs.append(("ray", max(w for _, w in configs)))
    print(
        f"cores: {os.cpu_count()}; {len(shapes)} shapes x {args.episodes} episodes, "
        f"{args.parts} parts"
    )
    base = None
    for backend, workers in configs:
        r = run(shapes, args.parts, args.episodes, workers, backend)
        base = base or r["per_core_hour"] * r["workers"]
        t = r["timing"]
        share = ", ".join(f"{k} {100 * v / r['episode_s']:.0f}%" for k, v in t.items())
        print(
            f"{backend:5s} x{workers}: {r['samples']} samples {r['counts']} in "
            f"{r['attempts']} attempts, {r['wall_s']:.1f} s wall -> "
            f"{r['per_core_hour']:.0f} samples/core-hour "
            f"(speed-up {r['per_core_hour'] * workers / base:.2f}x); time: {share}"
        )
        sys.stdout.flush()
    return 0


if __name__ == "__main__":
    sys.exit(main())
