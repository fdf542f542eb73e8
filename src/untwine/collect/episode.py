"""One episode of self-supervised data collection (Algorithm 1, thesis 3.4.2, fig. 3.7).

One *episode* is one drop of ``n_parts`` parts of one shape into the main bin,
worked by the supervisor (``oracle`` or ``oracle_pull``) through the one
episode loop (:func:`untwine.episode.run_attempts`) until the bin is empty,
or :data:`~untwine.episode.MAX_IDLE` consecutive attempts take nothing out,
or the supervisor finds nothing to do, or ``max_attempts`` attempts. Every
attempt is labelled from what left the main bin (:mod:`untwine.collect.label`).

On disk (see :mod:`untwine.collect.dataset`): one compressed npz shard per
episode, written by the worker under a hidden staged name and renamed into
place by the run's parent when it records the episode, and a
``manifest.json`` rewritten atomically after every finished episode.
"""

from __future__ import annotations

import dataclasses
import json
import os
import time
import zlib
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from untwine.collect.label import Samples, label_attempt
from untwine.episode import (
    CellSettings,
    EmptyBin,
    Ending,
    Step,
    contained,
    open_cell,
    run_attempts,
)
from untwine.errors import UntwineError
from untwine.files import atomic_write


@dataclass(frozen=True)
class CollectSpec:
    """One episode of data collection; everything a worker needs to run and store it."""

    shape: str
    episode: int
    seed: int
    n_parts: int
    max_attempts: int
    out: str
    size: int = 256
    lift: str = "gripper"
    sigma: float = 0.006
    """Standard deviation of the PullMap Gaussian, metres."""
    supervisor: str = "oracle"
    """The full-state policy that acts: ``oracle`` (thesis rules) or ``oracle_pull``
    (pulls whenever every part is tangled: more PullNet samples)."""
    collision: str = "capsule"
    """The cell's part collision model (``CellSettings``)."""
    physics: str = "default"
    """The cell's physics preset (``CellSettings``)."""

    @property
    def key(self) -> str:
        return f"{self.shape}|{self.episode}"

    @property
    def shard(self) -> str:
        return shard_name(self.shape, self.episode)

    def to_dict(self) -> dict[str, Any]:
        return dataclasses.asdict(self)


def shard_name(shape: str, episode: int) -> str:
    """``<shape>-<episode>.npz``; part files add a hash of their path (no collisions)."""
    stem = Path(shape).stem if shape.endswith(".json") else shape
    stem = "".join(c if c.isalnum() or c in "_-" else "_" for c in stem)
    if shape.endswith(".json") or stem != shape:
        stem = f"{stem}-{zlib.crc32(shape.encode()):08x}"
    return f"{stem}-{int(episode):05d}.npz"


class Labelling(EmptyBin):
    """The collection's hooks: empty the main bin, label every attempt, log it."""

    stop_on_no_action = True  # nothing to do in this bin: re-drop

    def __init__(self, samples: Samples, sigma: float) -> None:
        self.samples = samples
        self.sigma = sigma
        self.log: list[dict[str, Any]] = []

    def after_attempt(self, cell: Any, step: Step) -> None:
        rec, decision = step.record, step.decision
        if not step.actions:
            self.log.append({"attempt": rec.index, "kind": None, "moved": []})
            return
        action = step.actions[0]
        moved = [int(i) for i in rec.moved]
        labels = label_attempt(
            self.samples, self.sigma, rec.index, step.observation, decision, action, moved
        )
        self.log.append(
            {
                "attempt": rec.index,
                "kind": action.kind,
                "rule": decision.info.get("rule"),
                "target": decision.info.get("target"),
                "fallback": decision.info.get("fallback"),
                "grasp": None if rec.grasp is None else [rec.grasp["u"], rec.grasp["v"]],
                "moved": moved,
                "transported": [int(i) for o in step.outcomes for i in o.transported],
                "labels": labels,
                "valid": rec.valid,
            }
        )


def collect_episode(spec: CollectSpec) -> dict[str, Any]:
    """Run one episode, write its shard atomically; returns the episode's summary.

    A physics failure ends the episode: the samples labelled before it are
    kept (they came from valid states), and the summary says what happened.
    """
    from untwine.policies import make_policy

    t_start, cpu_start = time.perf_counter(), time.process_time()
    timing: dict[str, float] = {"reset": 0.0}
    hooks = Labelling(Samples(spec.size), spec.sigma)
    ending = Ending()
    parts_at_start = 0
    cell = None
    with contained(ending):
        try:
            t0 = time.perf_counter()
            policy = make_policy(spec.supervisor, seed=spec.seed)
            policy.reset(spec.seed)
            settings = CellSettings(spec.collision, spec.physics)
            cell = open_cell([f"{spec.shape}:{spec.n_parts}"], spec.seed, settings=settings)
            parts_at_start = cell.part_locations().count("main")
            timing["reset"] += time.perf_counter() - t0
            run_attempts(cell, policy, hooks, spec.key, spec.max_attempts, spec.lift, timing)
        finally:
            if cell is not None:
                cell.close()
    timing["label"] = timing.pop("hooks", 0.0)
    samples = hooks.samples
    summary: dict[str, Any] = {
        "key": spec.key,
        "shard": spec.shard,
        "spec": spec.to_dict(),
        "counts": samples.counts(),
        "attempts": len(hooks.log),
        "parts_at_start": parts_at_start,
        "valid": ending.valid,
        "error": ending.error,
        "log": hooks.log,
    }
    t0 = time.perf_counter()
    staged = f".{spec.shard}.tmp-{os.getpid()}.staged"  # the parent moves it into place
    try:
        write_shard(Path(spec.out) / staged, samples.arrays(), summary)
        summary["staged"] = staged
    except (OSError, UntwineError) as exc:
        summary["valid"] = False
        summary["error"] = f"cannot write shard: {exc}"
        summary["shard"] = None
    timing["write"] = time.perf_counter() - t0
    summary["timing"] = timing
    summary["wall_s"] = time.perf_counter() - t_start
    summary["cpu_s"] = time.process_time() - cpu_start  # this process, all its threads
    return summary


def write_shard(path: Path, arrays: dict[str, np.ndarray], meta: dict[str, Any]) -> None:
    """Write ``path`` atomically (:func:`untwine.files.atomic_write`)."""
    with atomic_write(path) as tmp, open(tmp, "wb") as f:
        np.savez_compressed(f, meta=np.array(json.dumps(meta)), **arrays)
