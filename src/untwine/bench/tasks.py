"""Benchmark tasks: ``replenish`` (table 3.3) and ``empty`` (table 3.4).

One *episode* is one seeded bin worked by one policy:

* ``replenish``: a bin of ``n_parts`` (30) parts of one shape; after every
  attempt whatever left the main bin is dropped back in, so every attempt
  faces a full bin; ``attempts`` (50) attempts.
* ``empty``: a bin of ``n_parts`` (20) parts; attempts until the main bin
  (and the buffer bin, for policies that use it) is empty, or 5 consecutive
  attempts move nothing, or ``3 x n_parts`` attempts in total.

The bin of episode ``i`` of a shape depends only on the run's seed, the shape
and ``i``, never on the policy, so policies face the same bins.
"""

from __future__ import annotations

import dataclasses
import time
import traceback
import zlib
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from untwine.bench.metrics import AttemptRecord
from untwine.errors import PhysicsError, UntwineError

TASKS = ("replenish", "empty")
LIFTS = ("weld", "gripper")
MAX_IDLE = 5
"""The empty task stops after this many consecutive attempts that move nothing."""


@dataclass(frozen=True)
class EpisodeSpec:
    policy: str
    task: str
    shape: str
    episode: int
    seed: int
    n_parts: int
    attempts: int
    lift: str = "gripper"
    pictures: str | None = None
    """Folder for overlay pictures of this episode's first success and failure."""

    @property
    def key(self) -> str:
        return f"{self.policy}|{self.task}|{self.shape}|{self.episode}"

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)


def bin_seed(seed: int, shape: str, episode: int) -> int:
    """The seed of a bin: the same for every policy."""
    return (int(seed) * 1_000_003 + zlib.crc32(f"{shape}/{episode}".encode())) % (2**31)


def default_counts(task: str) -> tuple[int, int]:
    """(parts, attempts) of the thesis's protocol for a task."""
    if task == "replenish":
        return 30, 50
    if task == "empty":
        return 20, 60
    raise UntwineError(f"unknown task {task!r}; known tasks: {', '.join(TASKS)}")


def preload_torch() -> None:
    """Import torch and torchvision before any OpenGL context exists in this process.

    torchvision loads triton's LLVM, which segfaults once Mesa's software
    renderer (llvmpipe, behind MuJoCo's EGL rendering here) is loaded. Worker
    processes run many episodes, so the first one imports them up front
    whatever its policy.
    """
    try:
        import torchvision.models  # noqa: F401
        import torchvision.transforms.v2  # noqa: F401
    except ImportError:  # a vision-only install has no learned policies
        pass


def run_episode(spec: EpisodeSpec) -> dict[str, Any]:
    """Run one episode in this process; returns a JSON-ready result.

    A physics failure marks the episode invalid (never counted); any other
    error is reported in the result rather than raised, so one bad episode
    does not stop a benchmark.
    """
    preload_torch()
    t0 = time.perf_counter()
    result: dict[str, Any] = {
        "key": spec.key,
        "spec": spec.to_dict(),
        "attempts": [],
        "parts_at_start": 0,
        "valid": True,
        "error": None,
    }
    cell = None
    try:
        from untwine.policies import make_policy
        from untwine.sim import SimCell

        policy = make_policy(spec.policy, seed=spec.seed)
        policy.reset(spec.seed)
        cell = SimCell()
        cell.reset([f"{spec.shape}:{spec.n_parts}"], seed=spec.seed)
        result["settle_s"] = cell.timing.get("settle_s", 0.0)
        result["parts_at_start"] = cell.part_locations().count("main")
        result["attempts"] = _loop(spec, cell, policy)
    except PhysicsError as exc:
        result["valid"] = False
        result["error"] = f"physics: {exc}"
    except UntwineError as exc:
        result["valid"] = False
        result["error"] = str(exc)
    except Exception as exc:  # a bug: keep the run going, keep the evidence
        result["valid"] = False
        result["error"] = f"{type(exc).__name__}: {exc}\n{traceback.format_exc()}"
    finally:
        if cell is not None:
            cell.close()
    result["wall_s"] = time.perf_counter() - t0
    return result


def _loop(spec: EpisodeSpec, cell: Any, policy: Any) -> list[dict[str, Any]]:
    from untwine.sim.bins import observe_bin

    records: list[dict[str, Any]] = []
    budget = spec.attempts
    idle = 0
    shots = {"success": False, "failure": False}
    for index in range(budget):
        locations = cell.part_locations()
        uses_buffer = getattr(policy, "uses_buffer", False)
        if spec.task == "empty":
            left = locations.count("main") + (locations.count("buffer") if uses_buffer else 0)
            if left == 0 or idle >= MAX_IDLE:
                break
        bin_name = policy.next_bin(locations) if hasattr(policy, "next_bin") else "main"
        obs = observe_bin(cell, bin_name)
        action = policy.act(obs, cell if policy.needs_state else None)
        decision = policy.last
        if action is None:
            rec = AttemptRecord(spec.key, index, None, 0, "A", 0.0, decision.compute_s, bin_name)
        else:
            if action.kind == "pick" and spec.lift == "weld":
                action = dataclasses.replace(action, lift="weld")
            outcome = cell.execute(action)
            if not outcome.valid:
                raise PhysicsError("physics became invalid during the attempt")
            n = len(outcome.transported)
            rec = AttemptRecord(
                spec.key,
                index,
                action.kind,
                n,
                outcome.failure if action.kind != "drop" else None,
                outcome.duration_s,
                decision.compute_s,
                bin_name,
                grasp=decision.grasp.to_dict() if decision.grasp else None,
                action=action.to_dict(),
                moved=list(outcome.moved),
            )
        if hasattr(policy, "observe_outcome"):
            policy.observe_outcome(rec)
        idle = idle + 1 if not rec.moved else 0
        records.append(rec.to_dict())
        if spec.pictures:
            _picture(spec, rec, decision, shots)
        if spec.task == "replenish":
            away = [i for i, where in enumerate(cell.part_locations()) if where != "main"]
            if away:
                cell.return_parts(away)
    return records


def _picture(spec: EpisodeSpec, rec: AttemptRecord, decision: Any, shots: dict) -> None:
    """Save the first success, failure, drop and pull of an episode, grasp drawn."""
    # drops and pulls are neither success nor failure: they do not aim at the goal bin
    kind = rec.kind if rec.kind in ("drop", "pull") else ("success" if rec.success else "failure")
    if shots.get(kind) or decision.height_map is None:
        return
    from untwine.vision.draw import overlay, save_png

    shots[kind] = True
    side = next(iter(decision.maps.values()), None)
    if side is not None and side.shape != decision.height_map.shape:
        side = None
    if side is not None:
        top = float(side.max())
        side = side / top if top > 0 else side
    title = (
        f"{spec.policy} on {spec.shape}, attempt {rec.index + 1}: {kind} "
        f"({rec.n_transported} transported)"
    )
    grasps = [decision.grasp] if decision.grasp else []
    name = f"{spec.policy}-{spec.task}-{Path(spec.shape).stem}-{spec.episode}-{kind}.png"
    save_png(
        overlay(decision.height_map, grasps, side_map=side, title=title, roi=decision.roi),
        Path(spec.pictures) / name,
    )
