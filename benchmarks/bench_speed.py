"""Throughput of the benchmark: attempts per core-hour of ``untwine bench``, 1 -> 2 workers.

    python benchmarks/bench_speed.py [--task empty] [--policy fge] [--shapes u_bolt,s_hook]
                                     [--parts 10] [--episodes 2] [--lift gripper]
                                     [--workers 1,2] [--ray] [--profile DIR]

The bench equivalent of ``collect_speed.py`` (same figures, same columns: see
its docstring): every configuration runs the same episodes (same seeds) of
``--task`` with ``--policy``; reported are attempts, wall time, attempts per
core-hour, CPU seconds per attempt, the wall and CPU-normalised speed-ups, the
share of the cores the workers got, and where the episodes' time went
(settle = drop and settle, compute = observe + decide, the rest = the motion's
physics and the hooks). Each worker's first episode pays its torch import
(about 9 s CPU under cProfile on a busy 2-core machine, the other episodes
3-5 s each): short runs understate the scaling.
"""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path

from collect_speed import profile_growth, report, timed_execute, worker_configs

os.environ.setdefault("MUJOCO_GL", "egl")


def run(args: argparse.Namespace, workers: int, backend: str, profile: Path | None) -> dict:
    from untwine.bench.commands import BenchConfig, plan
    from untwine.bench.tasks import run_episode
    from untwine.policies.registry import needs_torch
    from untwine.runs import RunOptions

    cfg = BenchConfig(
        task=args.task,
        policies=tuple(args.policy),
        shapes=args.shapes,
        lift=args.lift,
        parts=args.parts,
        episodes=args.episodes,
    )
    bench = plan(cfg, RunOptions(workers=workers, backend=backend))
    torch = any(needs_torch(p) for p in cfg.policies)  # as untwine bench decides
    t = timed_execute(bench, run_episode, workers, backend, profile, torch)
    eps = list(bench.episodes.values())
    bad = [e["key"] for e in eps if not e["valid"]]
    attempts = [a for e in eps for a in e["attempts"]]
    return t | {
        "workers": workers,
        "n": len(attempts),
        "invalid": bad,
        "settle_s": sum(float(e.get("settle_s") or 0.0) for e in eps),
        "compute_s": sum(float(a.get("compute_s") or 0.0) for a in attempts),
        "episode_s": sum(float(e.get("wall_s") or 0.0) for e in eps),
        "goal": sum(1 for a in attempts if a["kind"] in ("pick", "pull")),
        "success": sum(1 for a in attempts if a["n_transported"] == 1),
    }


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--task", choices=("empty", "replenish"), default="empty")
    ap.add_argument("--policy", action="append", default=None, help="repeat for several")
    ap.add_argument("--shapes", default="u_bolt,s_hook")
    ap.add_argument("--parts", type=int, default=10)
    ap.add_argument("--episodes", type=int, default=2, help="per policy and shape")
    ap.add_argument("--lift", choices=("gripper", "weld"), default="gripper")
    ap.add_argument("--workers", default="1,2")
    ap.add_argument("--ray", action="store_true", help="also run on Ray with the most workers")
    ap.add_argument("--profile", type=Path, default=None, metavar="DIR")
    args = ap.parse_args(argv)
    args.policy = args.policy or ["fge"]
    configs = worker_configs(args.workers, args.ray)
    print(
        f"cores: {os.cpu_count()}; bench --task {args.task} --policy {','.join(args.policy)} "
        f"--shapes {args.shapes} --parts {args.parts} --episodes {args.episodes} "
        f"--lift {args.lift}"
    )
    base = None
    folders = []
    for backend, workers in configs:
        folder = None if args.profile is None else args.profile / f"{backend}-x{workers}"
        r = run(args, workers, backend, folder)
        es = max(r["episode_s"], 1e-9)
        print(
            f"{report(backend, 'attempt', r, base)}; {r['success']} successes"
            + (f"; invalid episodes {r['invalid']}" if r["invalid"] else "")
        )
        print(
            f"    time: settle {100 * r['settle_s'] / es:.0f}%, observe+decide "
            f"{100 * r['compute_s'] / es:.0f}%, "
            f"motion+hooks {100 * (1 - (r['settle_s'] + r['compute_s']) / es):.0f}%"
        )
        base = base or r
        if folder is not None:
            folders.append(folder)
        sys.stdout.flush()
    if len(folders) > 1:
        print(profile_growth(folders[0], folders[-1]))
    return 0


if __name__ == "__main__":
    sys.exit(main())
