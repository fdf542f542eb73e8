"""Benchmark tasks: ``replenish`` (table 3.3), ``empty`` (table 3.4), and for wire
harnesses ``consecutive`` and ``randomized`` (table 4.4), ``emptying`` and ``standard``
(table 5.1).

One *episode* is one seeded bin worked by one policy:

* ``replenish``: a bin of ``n_parts`` (30) parts of one shape; after every
  attempt whatever left the main bin is dropped back in, so every attempt
  faces a full bin; ``attempts`` (50) attempts.
* ``empty``: a bin of ``n_parts`` (20) parts; attempts until the main bin
  (and the buffer bin, for policies that use it) is empty, or 5 consecutive
  attempts move nothing, or ``3 x n_parts`` attempts in total.
* ``consecutive`` (harnesses, 4.4.2): ``empty`` on a bin of 5, 10 or 15 harnesses.
* ``randomized`` (harnesses, 4.4.2): after every attempt the bin is reloaded and
  shuffled: all ``n_parts`` harnesses back in a new agitated pile (the cell's
  ``reset`` with a seed of the episode and the attempt), so every attempt meets a
  full, new pile of 18-25; ``attempts`` (20) attempts.
* ``emptying`` (harnesses, 5.3.1): ``empty`` on a bin of up to 40 harnesses (``harness_74``;
  8 of ``harness_120``), the closed loop's task.
* ``standard`` (harnesses, 5.3.1): after every success the bin is reloaded with the same
  number of harnesses and shuffled (a new agitated pile, seeded by the episode and the
  attempt); after a failure the pile stays as it is; ``attempts`` (30) attempts.

The bin of episode ``i`` of a shape depends only on the run's seed, the shape
and ``i``, never on the policy, so policies face the same bins.
"""

from __future__ import annotations

import dataclasses
import time
import zlib
from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from untwine.cell import AttemptRecord
from untwine.episode import (
    CellSettings,
    EmptyBin,
    EpisodeHooks,
    Step,
    bin_seed,
    open_cell,
    run_attempts,
)
from untwine.errors import UntwineError

TASKS = ("replenish", "empty", "consecutive", "randomized", "emptying", "standard")
LOOP_TASKS = ("emptying", "standard")
"""The tasks of chapter 5's closed loop (table 5.1)."""
HARNESS_TASKS = ("consecutive", "randomized", *LOOP_TASKS)
"""Tasks of wire harnesses only (tables 4.4 and 5.1)."""
LIFTS = ("weld", "gripper")
__all__ = [
    "HARNESS_TASKS",
    "LOOP_TASKS",
    "TASKS",
    "EpisodeSpec",
    "bin_seed",
    "default_counts",
    "run_episode",
]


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
    collision: str = "capsule"
    """The cell's part collision model (``CellSettings``)."""
    physics: str = "default"
    """The cell's physics preset (``CellSettings``)."""

    @property
    def settings(self) -> CellSettings:
        return CellSettings(self.collision, self.physics)

    @property
    def key(self) -> str:
        return f"{self.policy}|{self.task}|{self.shape}|{self.episode}"

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)


def part_name(shape: str, episodes: Iterable[dict[str, Any]] = ()) -> str:
    """What a report calls ``shape``: a part file by its ``name`` field (as the episodes
    recorded it, or read from the file), a catalog shape by its own name."""
    for e in episodes:
        if e.get("part"):
            return str(e["part"])
    if not shape.endswith(".json"):
        return shape
    from untwine.sim.parts import get_shape

    try:
        return get_shape(shape).name
    except UntwineError:  # the file is gone or changed since: its file name
        return Path(shape).stem


def default_counts(task: str) -> tuple[int, int]:
    """(parts, attempts) of the thesis's protocol for a task."""
    if task == "replenish":
        return 30, 50
    if task == "empty":
        return 20, 60
    if task == "consecutive":
        return 10, 30
    if task == "randomized":
        return 20, 20
    if task == "emptying":
        return 40, 120
    if task == "standard":
        return 40, 30
    raise UntwineError(f"unknown task {task!r}; known tasks: {', '.join(TASKS)}")


def run_episode(spec: EpisodeSpec) -> dict[str, Any]:
    """Run one episode in this process; returns a JSON-ready result.

    A physics failure marks the episode invalid (never counted); any other
    error is reported in the result rather than raised, so one bad episode
    does not stop a benchmark.
    """
    from untwine.episode import Ending, contained
    from untwine.policies import make_policy
    from untwine.runs import preload_torch

    preload_torch()
    t0, cpu0 = time.perf_counter(), time.process_time()
    result: dict[str, Any] = {
        "key": spec.key,
        "spec": spec.to_dict(),
        "attempts": [],
        "parts_at_start": 0,
        "valid": True,
        "error": None,
    }
    ending = Ending()
    cell = None
    with contained(ending):
        try:
            policy = make_policy(spec.policy, seed=spec.seed)
            policy.reset(spec.seed)
            cell = open_cell([f"{spec.shape}:{spec.n_parts}"], spec.seed, settings=spec.settings)
            if hasattr(policy, "set_part_weight"):  # the closed loop's thresholds (5.3.1)
                policy.set_part_weight(part_weight(cell))
            result["part"] = cell.shapes[0].name
            result["settle_s"] = cell.timing.get("settle_s", 0.0)
            result["parts_at_start"] = cell.part_locations().count("main")
            hooks = task_hooks(spec)
            records = run_attempts(cell, policy, hooks, spec.key, spec.attempts, spec.lift)
            result["attempts"] = [r.to_dict() for r in records]
            pictures = getattr(hooks, "pictures", None)
            if pictures is not None and pictures.error:
                result["picture_error"] = pictures.error
        finally:
            if cell is not None:
                cell.close()
    result["valid"], result["error"] = ending.valid, ending.error
    result["wall_s"] = time.perf_counter() - t0
    result["cpu_s"] = time.process_time() - cpu0  # this process, all its threads
    return result


class Pictures:
    """Saves the first success, failure, drop and pull of an episode, grasp drawn."""

    def __init__(self, spec: EpisodeSpec) -> None:
        self.spec = spec
        self.shots: dict[str, bool] = {}
        self.error: str | None = None
        """Why pictures stopped (a picture failing never changes the episode's result)."""

    def __call__(self, step: Step) -> None:
        if self.spec.pictures and self.error is None:
            try:
                _picture(self.spec, step.record, step.decision, self.shots)
            except (UntwineError, OSError) as exc:
                self.error = str(exc)


class Empty(EmptyBin):
    """``empty``: until the bins the policy works are empty (or it idles), pictures."""

    def __init__(self, spec: EpisodeSpec) -> None:
        self.pictures = Pictures(spec)

    def after_attempt(self, cell: Any, step: Step) -> None:
        self.pictures(step)


class Replenish(EpisodeHooks):
    """``replenish``: whatever left the main bin is dropped back in after every attempt."""

    def __init__(self, spec: EpisodeSpec) -> None:
        self.pictures = Pictures(spec)

    def after_attempt(self, cell: Any, step: Step) -> None:
        self.pictures(step)
        away = [i for i, where in enumerate(cell.part_locations()) if where != "main"]
        if away:
            cell.return_parts(away)


class Randomized(EpisodeHooks):
    """``randomized``: after every attempt every harness goes back into a new agitated pile
    (thesis 4.4.2: "we reload the bin and shuffle the wire harnesses")."""

    def __init__(self, spec: EpisodeSpec) -> None:
        self.spec = spec
        self.pictures = Pictures(spec)

    def after_attempt(self, cell: Any, step: Step) -> None:
        self.pictures(step)
        seed = bin_seed(self.spec.seed, f"{self.spec.shape}/reload", step.record.index)
        cell.reset([f"{self.spec.shape}:{self.spec.n_parts}"], seed=seed)


class Standard(EpisodeHooks):
    """``standard`` (thesis 5.3.1): "after each successful picking, we reload the bin with the
    same number of wire harnesses and randomly shuffle them" (and when the bin is empty)."""

    def __init__(self, spec: EpisodeSpec) -> None:
        self.spec = spec
        self.pictures = Pictures(spec)

    def after_attempt(self, cell: Any, step: Step) -> None:
        self.pictures(step)
        if step.record.success or "main" not in cell.part_locations():
            seed = bin_seed(self.spec.seed, f"{self.spec.shape}/reload", step.record.index)
            cell.reset([f"{self.spec.shape}:{self.spec.n_parts}"], seed=seed)


G = 9.81
"""m/s^2, to turn a part's specified mass into its weight."""


def part_weight(cell: Any) -> float:
    """N: the specified weight of the cell's first shape (its data sheet's mass, as an
    operator sets a threshold; never a measurement of the scene)."""
    return float(cell.shapes[0].mass) * G


def task_hooks(spec: EpisodeSpec) -> EpisodeHooks:
    """The episode hooks of ``spec.task``."""
    if spec.task == "replenish":
        return Replenish(spec)
    if spec.task in ("empty", "consecutive", "emptying"):
        return Empty(spec)
    if spec.task == "randomized":
        return Randomized(spec)
    if spec.task == "standard":
        return Standard(spec)
    raise UntwineError(f"unknown task {spec.task!r}; known tasks: {', '.join(TASKS)}")


def _picture(spec: EpisodeSpec, rec: AttemptRecord, decision: Any, shots: dict) -> None:
    """Save the first success, failure, drop and pull of an episode, grasp drawn; the part
    is named as the reports name it (a part file: its ``name`` field)."""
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
    label = part_name(spec.shape)
    title = (
        f"{spec.policy} on {label}, attempt {rec.index + 1}: {kind} "
        f"({rec.n_transported} transported)"
    )
    grasps = [decision.grasp] if decision.grasp else []
    # a part file: its name and a hash of its path (two files may share a name)
    stem = "".join(c if c.isalnum() or c in "_-" else "_" for c in label)
    if spec.shape.endswith(".json"):
        stem = f"{stem}-{zlib.crc32(spec.shape.encode()):08x}"
    name = f"{spec.policy}-{spec.task}-{stem}-{spec.episode}-{kind}.png"
    save_png(
        overlay(decision.height_map, grasps, side_map=side, title=title, roi=decision.roi),
        Path(spec.pictures) / name,
    )
