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
  shuffled: every harness out of the main bin goes back onto its pile and the closed
  bin is tumbled (``SimCell.reshuffle``), so every attempt meets a full pile of 18-25
  that keeps what earlier attempts and shuffles tangled; ``attempts`` (20) attempts.
* ``emptying`` (harnesses, 5.3.1): ``empty`` on a bin of up to 40 harnesses (``harness_74``;
  8 of ``harness_120``), the closed loop's task.
* ``standard`` (harnesses, 5.3.1): after every success the bin is reloaded with the same
  number of harnesses and shuffled (``SimCell.reshuffle``, as ``randomized``); after a
  failure the pile stays as it is; ``attempts`` (30) attempts.

The bin of episode ``i`` of a shape depends only on the run's seed, the shape
and ``i``, never on the policy, so policies face the same bins (first bins: what a
reload puts back, and where, follows from what the policy did, as on the real robot).
"""

from __future__ import annotations

import dataclasses
import sys
import time
import zlib
from collections.abc import Iterable
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from untwine.bench.checkpoint import (
    Checkpoint,
    checkpoint_path,
    read_checkpoint,
    write_checkpoint,
)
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
from untwine.files import atomic_write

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


def run_episode(spec: EpisodeSpec, checkpoints: str | None = None) -> dict[str, Any]:
    """Run one episode in this process; returns a JSON-ready result.

    A physics failure marks the episode invalid (never counted); any other
    error is reported in the result rather than raised, so one bad episode
    does not stop a benchmark. ``checkpoints``: a folder where the episode saves
    itself after every attempt and from which it resumes
    (:mod:`untwine.bench.checkpoint`); None: no checkpoints.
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
    saved = None
    with contained(ending):
        try:
            policy = make_policy(spec.policy, seed=spec.seed)
            policy.reset(spec.seed)
            parts = [f"{spec.shape}:{spec.n_parts}"]
            ck_path = None if checkpoints is None else checkpoint_path(checkpoints, spec.key)
            saved = _resumable(ck_path, spec)
            if saved is None:
                cell = open_cell(parts, spec.seed, settings=spec.settings)
                result["part"] = cell.shapes[0].name
                result["settle_s"] = cell.timing.get("settle_s", 0.0)
                result["parts_at_start"] = cell.part_locations().count("main")
            else:
                assert ck_path is not None
                cell = _restore(saved, ck_path, parts, spec, policy, result)
            if hasattr(policy, "set_part_weight"):  # the closed loop's thresholds (5.3.1)
                policy.set_part_weight(part_weight(cell))
            done = [] if saved is None else saved.records
            for r in done:  # the policy's memory of the attempts before the checkpoint
                policy.observe_outcome(r)
            hooks = task_hooks(spec)
            if ck_path is not None:
                hooks = Checkpointing(hooks, ck_path, spec, policy, result, t0, cpu0, saved)
                hooks.save(cell, done)  # the pile, before the first attempt
                if saved is None:
                    _warn(
                        f"{spec.key}: {result['parts_at_start']} in the bin after "
                        f"{time.perf_counter() - t0:.0f} s"
                    )
            records = run_attempts(
                cell, policy, hooks, spec.key, spec.attempts, spec.lift, done=done
            )
            result["attempts"] = [r.to_dict() for r in records]
            pictures = getattr(hooks, "pictures", None)
            if pictures is not None and pictures.error:
                result["picture_error"] = pictures.error
        finally:
            if cell is not None:
                cell.close()
    result["valid"], result["error"] = ending.valid, ending.error
    before = saved.meta if saved is not None else {}
    result["wall_s"] = float(before.get("wall_s", 0.0)) + time.perf_counter() - t0
    # this process, all its threads (and the processes before a resume)
    result["cpu_s"] = float(before.get("cpu_s", 0.0)) + time.process_time() - cpu0
    if saved is not None:
        result["resumed_at"] = len(saved.records)
    return result


KEPT_FIELDS = ("part", "settle_s", "parts_at_start")
"""The fields of an episode's result that its pile sets, kept in its checkpoint."""


def _resumable(path: Path | None, spec: EpisodeSpec) -> Checkpoint | None:
    """The episode's checkpoint when there is one of this same episode; a damaged one or
    one of another configuration is set aside with a warning and the episode starts
    afresh."""
    if path is None or not path.exists():
        return None
    try:
        ck = read_checkpoint(path)
    except UntwineError as exc:
        _warn(f"{spec.key}: {exc}; starting the episode afresh")
        return None
    if ck.key != spec.key or ck.spec != spec.to_dict():
        _warn(f"{spec.key}: the checkpoint {path} is of another configuration; starting afresh")
        return None
    return ck


def _restore(
    ck: Checkpoint,
    path: Path,
    parts: list[str],
    spec: EpisodeSpec,
    policy: Any,
    result: dict[str, Any],
) -> Any:
    """The cell, the policy's generator and the result's fields as the checkpoint left them."""
    from untwine.sim.piles import model_fingerprint

    changed = UntwineError(
        f"{spec.key}: its checkpoint {path} was saved from another model (the parts or the "
        "cell's physics changed since): delete it to run the episode again"
    )
    try:
        cell = open_cell(parts, spec.seed, state=ck.state, settings=spec.settings)
    except UntwineError:  # a state of another size
        raise changed from None
    if model_fingerprint(cell.model) != ck.model:
        cell.close()
        raise changed
    if "cell" in ck.rngs:
        cell.rng_state = ck.rngs["cell"]
    if "policy" in ck.rngs and hasattr(policy, "rng"):
        policy.rng.bit_generator.state = ck.rngs["policy"]
    for name in KEPT_FIELDS:
        if name in ck.meta:
            result[name] = ck.meta[name]
    _warn(f"{spec.key}: resumed after attempt {len(ck.records)} from its checkpoint")
    return cell


def _warn(message: str) -> None:
    print(message, file=sys.stderr, flush=True)


class Checkpointing(EpisodeHooks):
    """Another task's hooks, and after each attempt a checkpoint of the episode (and one
    line on stderr: long episodes show their progress in the run's log)."""

    def __init__(
        self,
        inner: EpisodeHooks,
        path: Path,
        spec: EpisodeSpec,
        policy: Any,
        result: dict[str, Any],
        t0: float,
        cpu0: float,
        saved: Checkpoint | None,
    ) -> None:
        self.inner, self.path, self.spec = inner, path, spec
        self.policy, self.result = policy, result
        self.t0, self.cpu0 = t0, cpu0
        self.before = dict(saved.meta) if saved is not None else {}
        self.records: list[AttemptRecord] = list(saved.records) if saved is not None else []
        self.stop_on_no_action = inner.stop_on_no_action
        self.pictures = getattr(inner, "pictures", None)
        if self.pictures is not None:  # the kinds already pictured before the checkpoint
            self.pictures.seen(self.records)
        self.failed: str | None = None

    def finished(self, locations: list[str], policy: Any, idle: int) -> bool:
        return self.inner.finished(locations, policy, idle)

    def after_attempt(self, cell: Any, step: Step) -> None:
        self.inner.after_attempt(cell, step)
        self.records.append(step.record)
        self.save(cell, self.records)
        r = step.record
        outcome = "success" if r.success else r.failure or ("moved" if r.moved else "moved nothing")
        left = cell.part_locations().count("main")
        _warn(
            f"{self.spec.key}: attempt {r.index + 1}: {outcome}, {left} left in the bin, "
            f"{self._wall():.0f} s"
        )

    def _wall(self) -> float:
        return float(self.before.get("wall_s", 0.0)) + time.perf_counter() - self.t0

    def save(self, cell: Any, records: list[AttemptRecord]) -> None:
        """Write the checkpoint; a failure to write it warns once and the episode goes on
        (it then cannot resume past the last checkpoint written)."""
        if self.failed is not None:
            return
        from untwine.sim.piles import model_fingerprint

        rngs: dict[str, Any] = {"cell": cell.rng_state}
        if hasattr(self.policy, "rng"):
            rngs["policy"] = self.policy.rng.bit_generator.state
        meta = {name: self.result[name] for name in KEPT_FIELDS if name in self.result}
        meta["wall_s"] = self._wall()
        meta["cpu_s"] = float(self.before.get("cpu_s", 0.0)) + time.process_time() - self.cpu0
        ck = Checkpoint(
            self.spec.key,
            self.spec.to_dict(),
            model_fingerprint(cell.model),
            cell.get_state(),
            list(records),
            rngs,
            meta,
        )
        try:
            write_checkpoint(self.path, ck)
        except UntwineError as exc:
            self.failed = str(exc)
            _warn(f"{self.spec.key}: no more checkpoints: {exc}")


class Pictures:
    """Saves the first success, failure, drop and pull of an episode, grasp drawn."""

    def __init__(self, spec: EpisodeSpec) -> None:
        self.spec = spec
        self.shots: dict[str, bool] = {}
        self.error: str | None = None
        """Why pictures stopped (a picture failing never changes the episode's result)."""

    def __call__(self, step: Step, cell: Any = None) -> None:
        if self.spec.pictures and self.error is None:
            try:
                _picture(self.spec, step.record, step.decision, self.shots)
                _force_trace(self.spec, step, cell, self.shots)
            except (UntwineError, OSError) as exc:
                self.error = str(exc)

    def seen(self, records: Iterable[AttemptRecord]) -> None:
        """The attempts before a checkpoint: their kinds are pictured already."""
        from untwine.bench.report import trace_kind

        for r in records:
            self.shots[picture_kind(r)] = True
            kind = trace_kind(r.to_dict())
            if kind is not None:
                self.shots[f"trace-{kind}"] = True


class Empty(EmptyBin):
    """``empty``: until the bins the policy works are empty (or it idles), pictures."""

    def __init__(self, spec: EpisodeSpec) -> None:
        self.pictures = Pictures(spec)

    def after_attempt(self, cell: Any, step: Step) -> None:
        self.pictures(step, cell)


class Replenish(EpisodeHooks):
    """``replenish``: whatever left the main bin is dropped back in after every attempt."""

    def __init__(self, spec: EpisodeSpec) -> None:
        self.pictures = Pictures(spec)

    def after_attempt(self, cell: Any, step: Step) -> None:
        self.pictures(step, cell)
        away = [i for i, where in enumerate(cell.part_locations()) if where != "main"]
        if away:
            cell.return_parts(away)


def reload(cell: Any) -> None:
    """Every harness out of the main bin back onto its pile, and the bin shuffled (thesis
    4.4.2: "we reload the bin and shuffle the wire harnesses"; ``SimCell.reshuffle``).
    Until the twentieth session (2026-12-24) a reload was a new pile (``reset``): its
    harnesses fell in apart and tangled only in one tumble, where the real bin kept what
    earlier attempts knotted."""
    cell.reshuffle([i for i, where in enumerate(cell.part_locations()) if where != "main"])


class Randomized(EpisodeHooks):
    """``randomized``: after every attempt the bin is reloaded and shuffled (``reload``)."""

    def __init__(self, spec: EpisodeSpec) -> None:
        self.pictures = Pictures(spec)

    def after_attempt(self, cell: Any, step: Step) -> None:
        self.pictures(step, cell)
        reload(cell)


class Standard(EpisodeHooks):
    """``standard`` (thesis 5.3.1): "after each successful picking, we reload the bin with the
    same number of wire harnesses and randomly shuffle them" (and when the bin is empty)."""

    def __init__(self, spec: EpisodeSpec) -> None:
        self.pictures = Pictures(spec)

    def after_attempt(self, cell: Any, step: Step) -> None:
        self.pictures(step, cell)
        if step.record.success or "main" not in cell.part_locations():
            reload(cell)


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


def _force_trace(spec: EpisodeSpec, step: Step, cell: Any, shots: dict) -> None:
    """Figs. 5.6-5.7: the first clean pick, snag and regrasp of a closed-loop episode, its
    wrist trace drawn (``report.force_trace_plot``) and written beside it as CSV (t, F_x,
    F_y, F_z, T_x, T_y, T_z)."""
    import numpy as np

    from untwine.bench.report import force_trace_plot, trace_kind

    rec = step.record.to_dict()
    kind = trace_kind(rec)
    if kind is None or shots.get(f"trace-{kind}") or not step.outcomes:
        return
    force = step.outcomes[-1].force
    if force is None or len(force) < 2:
        return
    shots[f"trace-{kind}"] = True
    label = part_name(spec.shape)
    name = f"{_picture_stem(spec)}-trace-{kind}"
    folder = Path(str(spec.pictures))
    weight = part_weight(cell) if cell is not None else None
    n = rec.get("n_transported", 0)
    title = (
        f"{spec.policy} on {label}, attempt {step.record.index + 1}: {kind} ({n} in the goal bin)"
    )
    force_trace_plot(force, rec, weight, title, folder / f"{name}.png")
    with atomic_write(folder / f"{name}.csv") as tmp:
        np.savetxt(
            tmp,
            np.asarray(force, dtype=np.float64).reshape(-1, 7),
            delimiter=",",
            fmt="%.5f",
            header="t_s,fx_n,fy_n,fz_n,tx_nm,ty_nm,tz_nm",
            comments="",
        )


def _picture_stem(spec: EpisodeSpec) -> str:
    """``policy-task-part-episode`` of an episode's picture files; a part file is named by
    its ``name`` field and a hash of its path (two files may share a name)."""
    stem = "".join(c if c.isalnum() or c in "_-" else "_" for c in part_name(spec.shape))
    if spec.shape.endswith(".json"):
        stem = f"{stem}-{zlib.crc32(spec.shape.encode()):08x}"
    return f"{spec.policy}-{spec.task}-{stem}-{spec.episode}"


def picture_kind(rec: AttemptRecord) -> str:
    """Which of an episode's pictures an attempt is: drops and pulls are neither success nor
    failure (they do not aim at the goal bin)."""
    return rec.kind if rec.kind in ("drop", "pull") else ("success" if rec.success else "failure")


def _picture(spec: EpisodeSpec, rec: AttemptRecord, decision: Any, shots: dict) -> None:
    """Save the first success, failure, drop and pull of an episode, grasp drawn; the part
    is named as the reports name it (a part file: its ``name`` field)."""
    kind = picture_kind(rec)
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
    name = f"{_picture_stem(spec)}-{kind}.png"
    save_png(
        overlay(decision.height_map, grasps, side_map=side, title=title, roi=decision.roi),
        Path(spec.pictures) / name,
    )
