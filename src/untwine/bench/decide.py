"""Decision-time benchmark: seconds per attempt of perception plus networks, per policy.

Each policy decides on the same observations of settled simulated bins (one
core: torch and OpenCV limited to one thread, as in benchmark workers). A
decision is everything between the observation and the action: height map,
FGE, networks, the grasp. ``pdp`` decides like ``pd`` in the main bin; its
slowest branch, the buffer bin's pull (PickNet, then PullNet over eight
rotations, then FGE at the pull point, :meth:`PDPPolicy.pull_decision`), is
timed on its own as ``pdp (pull branch)``.
"""

from __future__ import annotations

import statistics
from dataclasses import dataclass

from untwine.bench.perception import timings_ms
from untwine.errors import UntwineError


@dataclass
class DecisionTiming:
    policy: str
    median_ms: float
    max_ms: float
    n: int


def bench_decisions(
    policies: list[str],
    shapes: list[str],
    bins: int = 3,
    parts: int = 20,
    repeats: int = 3,
    seed: int = 0,
) -> list[DecisionTiming]:
    """Median and slowest decision per policy over ``bins`` bins of each shape."""
    import cv2
    import torch

    from untwine.bench.tasks import preload_torch
    from untwine.policies import make_policy

    preload_torch()
    from untwine.sim import SimCell
    from untwine.sim.bins import observe_bin

    if bins < 1 or repeats < 1:
        raise UntwineError("--episodes and --repeats must be at least 1")
    threads, cv_threads = torch.get_num_threads(), cv2.getNumThreads()
    torch.set_num_threads(1)
    cv2.setNumThreads(1)
    made = {name: make_policy(name, seed=seed) for name in policies}
    times: dict[str, list[float]] = {name: [] for name in policies}
    if "pdp" in made:
        times["pdp (pull branch)"] = []
    cell = SimCell()
    try:
        for shape in shapes:
            for b in range(bins):
                cell.reset([f"{shape}:{parts}"], seed=seed * 1000 + b)
                obs = observe_bin(cell, "main")
                for name, policy in made.items():
                    policy.reset(seed)
                    state = cell if policy.needs_state else None
                    times[name] += timings_ms(lambda p=policy, o=obs, s=state: p.act(o, s), repeats)
                    if name == "pdp":
                        times["pdp (pull branch)"] += timings_ms(
                            lambda p=policy, o=obs: p.pull_decision(o), repeats
                        )
    finally:
        cell.close()
        torch.set_num_threads(threads)
        cv2.setNumThreads(cv_threads)
    return [
        DecisionTiming(name, statistics.median(t), max(t), len(t)) for name, t in times.items() if t
    ]
