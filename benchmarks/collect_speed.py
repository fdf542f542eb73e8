"""Throughput of data collection: labelled samples per core-hour, 1 -> 2 workers, and Ray.

    python benchmarks/collect_speed.py [--shapes u_bolt,s_hook] [--parts 10] [--episodes 2]
                                       [--workers 1,2] [--ray] [--profile DIR]

Each configuration collects the same episodes (same seeds) into a fresh
temporary folder. Reported per configuration: samples, wall time, samples
per core-hour of wall time (samples / (wall x workers)), the speed-up in wall
time, and the CPU figures that do not depend on what else the machine runs:
CPU seconds per sample (the workers' episodes, all their threads) and the
CPU-normalised speed-up (workers x CPU per sample with one worker / CPU per
sample with these workers: what a quiet machine would reach if every worker
had its own core, stragglers aside); ``cores`` is the share of the workers'
cores they actually got (episode CPU / (wall x workers)): well below 1 on a
machine shared with other jobs. Where the workers' time went: reset = drop
and settle, observe = depth render, decide = supervisor + FGE, execute =
physics of the motion, label, write. ``--profile DIR`` profiles every episode
(cProfile, one file per episode) and prints the functions whose CPU time grew
most from the first to the last worker count.

A worker's first episode also pays the process's start (imports; in bench,
torch and torchvision for every worker, :func:`untwine.runs.preload_torch`),
so a short run understates what two workers give: on a quiet machine use
``--episodes 10`` or more for the figures to report.
"""

from __future__ import annotations

import argparse
import cProfile
import os
import pstats
import sys
import tempfile
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

os.environ.setdefault("MUJOCO_GL", "egl")


@dataclass(frozen=True)
class Profiled:
    """An item function that profiles each item into ``folder`` (picklable for workers)."""

    fn: Callable[[Any], dict[str, Any]]
    folder: str

    def __call__(self, item: Any) -> dict[str, Any]:
        prof = cProfile.Profile(time.process_time)  # CPU time, not wall: load-independent
        result = prof.runcall(self.fn, item)
        name = str(result["key"]).replace("|", "-").replace("/", "_")
        prof.dump_stats(os.path.join(self.folder, f"{name}.prof"))
        return result


def worker_configs(workers: str, ray: bool) -> list[tuple[str, int]]:
    """(backend, workers) to measure: ``--workers 1,2`` locally, plus Ray with the most."""
    configs = [("local", int(w)) for w in workers.split(",")]
    if ray:
        configs.append(("ray", max(w for _, w in configs)))
    return configs


def timed_execute(
    plan: Any,
    fn: Callable[[Any], dict[str, Any]],
    workers: int,
    backend: str = "local",
    profile: Path | None = None,
    torch: bool = True,
) -> dict[str, float]:
    """Run ``plan`` with ``fn``; wall time, and the CPU time of this process and its
    workers together (``os.times``: worker processes count once they ended). ``torch``:
    whether worker processes import torch first (``RunOptions.torch``)."""
    from untwine.runs import RunOptions, execute

    if profile is not None:
        profile.mkdir(parents=True, exist_ok=True)
        fn = Profiled(fn, str(profile))
    before = os.times()
    t0 = time.perf_counter()
    execute(plan, fn, RunOptions(workers=workers, backend=backend, progress=False, torch=torch))
    wall = time.perf_counter() - t0
    after = os.times()
    total = sum(after[:4]) - sum(before[:4])  # user, system, children user, children system
    episode_cpu = sum(float(e.get("cpu_s") or 0.0) for e in plan.episodes.values())
    return {"wall_s": wall, "total_cpu_s": total, "episode_cpu_s": episode_cpu}


def report(name: str, unit: str, r: dict[str, Any], base: dict[str, Any] | None) -> str:
    """One line of figures; ``base`` is the first configuration's result."""
    n, w = max(r["n"], 1), r["workers"]
    cpu_per = r["episode_cpu_s"] / n
    line = (
        f"{name} x{w}: {r['n']} {unit}s, {r['wall_s']:.1f} s wall -> "
        f"{3600 * r['n'] / (r['wall_s'] * w):.0f} {unit}s/core-hour; "
        f"CPU {cpu_per:.3f} s/{unit} (all processes {r['total_cpu_s'] / n:.3f}); "
        f"cores {r['episode_cpu_s'] / (r['wall_s'] * w):.2f}"
    )
    if base is not None:
        b_cpu = base["episode_cpu_s"] / max(base["n"], 1)
        wall_up = (r["n"] / r["wall_s"]) / (base["n"] / base["wall_s"])
        cpu_up = w * b_cpu / cpu_per / base["workers"]
        line += f"; speed-up wall {wall_up:.2f}x, CPU-normalised {cpu_up:.2f}x"
    return line


def profile_growth(first: Path, last: Path, top: int = 12) -> str:
    """The functions whose own CPU time per item grew most between two profiled runs."""

    def own(folder: Path) -> tuple[dict[str, float], float]:
        files = sorted(folder.glob("*.prof"))
        stats = pstats.Stats(*[str(f) for f in files])
        table: dict[str, float] = {}
        for (file, line, func), (_, _, tt, _, _) in stats.stats.items():  # type: ignore[attr-defined]
            key = f"{Path(file).name}:{line}({func})"
            table[key] = table.get(key, 0.0) + tt
        return table, sum(table.values())

    a, ta = own(first)
    b, tb = own(last)
    rows = sorted(((b.get(k, 0.0) - a.get(k, 0.0), k) for k in set(a) | set(b)), reverse=True)
    lines = [f"profiled CPU: {ta:.1f} s ({first.name}) -> {tb:.1f} s ({last.name})"]
    for d, k in rows[:top]:
        lines.append(f"  {d:+7.2f} s  {a.get(k, 0.0):7.2f} -> {b.get(k, 0.0):7.2f}  {k}")
    return "\n".join(lines)


def run(
    shapes: list[str],
    parts: int,
    episodes: int,
    workers: int,
    backend: str,
    profile: Path | None = None,
) -> dict:
    from untwine.collect.dataset import plan_collection
    from untwine.collect.episode import collect_episode

    with tempfile.TemporaryDirectory() as tmp:
        col = plan_collection(Path(tmp), shapes, parts, episodes)
        t = timed_execute(col, collect_episode, workers, backend, profile)
        totals = col.totals()
    timing: dict[str, float] = {}
    for e in col.episodes.values():
        for k, v in e["timing"].items():
            timing[k] = timing.get(k, 0.0) + v
    episode_s = sum(e["wall_s"] for e in col.episodes.values())
    attempts = sum(e["attempts"] for e in col.episodes.values())
    return t | {
        "backend": backend,
        "workers": workers,
        "n": totals["samples"],
        "counts": totals["counts"],
        "attempts": attempts,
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
    ap.add_argument("--profile", type=Path, default=None, metavar="DIR")
    args = ap.parse_args(argv)
    shapes = [s for s in args.shapes.split(",") if s]
    configs = worker_configs(args.workers, args.ray)
    print(
        f"cores: {os.cpu_count()}; {len(shapes)} shapes x {args.episodes} episodes, "
        f"{args.parts} parts"
    )
    base = None
    folders = []
    for backend, workers in configs:
        folder = None if args.profile is None else args.profile / f"{backend}-x{workers}"
        r = run(shapes, args.parts, args.episodes, workers, backend, folder)
        share = ", ".join(f"{k} {100 * v / r['episode_s']:.0f}%" for k, v in r["timing"].items())
        print(f"{report(backend, 'sample', r, base)}; {r['counts']} in {r['attempts']} attempts")
        print(f"    time: {share}")
        base = base or r
        if folder is not None:
            folders.append(folder)
        sys.stdout.flush()
    if len(folders) > 1:
        print(profile_growth(folders[0], folders[-1]))
    return 0


if __name__ == "__main__":
    sys.exit(main())
