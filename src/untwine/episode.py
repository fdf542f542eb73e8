"""The one episode loop: observe -> decide -> act -> record, for benchmarks and collection.

An *episode* is one bin worked by one policy. Each *attempt* of it::

    locations = cell.part_locations()
    hooks.finished(...)                        # the task says when the episode is over
    bin = policy.next_bin(locations)
    obs = cell.observation(bin)                # what the policy sees of that bin
    action = policy.act(obs, cell if policy.needs_state else None)
    outcome = cell.execute(action)             # one primitive ...
    while (more := policy.follow_up(outcome)) is not None:
        outcome = cell.execute(more)           # ... or a sequence, decided between steps
    record = AttemptRecord(...)                # what the attempt did, all steps together
    policy.observe_outcome(record)
    hooks.after_attempt(cell, step)            # replenish the bin, label samples, pictures

Benchmark tasks (:mod:`untwine.bench.tasks`) and data collection
(:mod:`untwine.collect`) differ only in their :class:`EpisodeHooks`. The loop
works on whatever state the cell is in, so an episode can start from a
freshly dropped bin or from a saved simulator state (:func:`open_cell`).
"""

from __future__ import annotations

import dataclasses
import math
import time
import traceback
import zlib
from collections.abc import Iterator, Sequence
from contextlib import contextmanager
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from untwine.cell import Action, AttemptRecord, Cell, Observation, Outcome, failure_label
from untwine.errors import PhysicsError, UntwineError
from untwine.policies.base import Decision, Policy

MAX_IDLE = 5
"""An emptying episode ends after this many consecutive attempts that move nothing."""
MAX_STEPS = 16
"""Primitives in one attempt at most (a policy's follow-ups end there)."""


def bin_seed(seed: int, shape: str, episode: int) -> int:
    """The seed of episode ``episode``'s bin of ``shape``: the same for every policy."""
    return (int(seed) * 1_000_003 + zlib.crc32(f"{shape}/{episode}".encode())) % (2**31)


@dataclass
class Step:
    """One finished attempt, everything the hooks may need."""

    record: AttemptRecord
    observation: Observation
    decision: Decision
    actions: list[Action] = field(default_factory=list)
    outcomes: list[Outcome] = field(default_factory=list)


class EpisodeHooks:
    """What makes one kind of episode: when it ends, what happens after each attempt.

    The defaults run ``max_attempts`` attempts and do nothing in between.
    """

    stop_on_no_action = False
    """End the episode when the policy finds nothing to do (otherwise: an attempt that
    moved nothing, counted as such)."""

    def finished(self, locations: list[str], policy: Policy, idle: int) -> bool:
        """Before each attempt: is the episode over? ``idle``: attempts in a row that
        moved nothing."""
        return False

    def after_attempt(self, cell: Any, step: Step) -> None:
        """After each attempt (the policy has seen its record)."""


class EmptyBin(EpisodeHooks):
    """Until the bins the policy works are empty, or :data:`MAX_IDLE` idle attempts."""

    def finished(self, locations: list[str], policy: Policy, idle: int) -> bool:
        left = locations.count("main") + (locations.count("buffer") if policy.uses_buffer else 0)
        return left == 0 or idle >= MAX_IDLE


def run_attempts(
    cell: Cell,
    policy: Policy,
    hooks: EpisodeHooks,
    key: str,
    max_attempts: int,
    lift: str = "gripper",
    timing: dict[str, float] | None = None,
    done: Sequence[AttemptRecord] = (),
) -> list[AttemptRecord]:
    """Run attempts on ``cell`` until ``hooks`` end the episode or the budget is spent.

    ``lift="weld"`` turns every pick into a weld lift (the thesis's simulated
    picking). ``timing`` accumulates seconds spent observing, deciding,
    executing and in the hooks. ``done``: the records of the episode's attempts so
    far, when it resumes from a checkpoint (the cell in the state after the last of
    them, the policy having seen them); the episode goes on from attempt
    ``len(done)`` and returns all its records.

    A physics failure costs the attempt in flight only, on a cell that can save
    and restore its state (``get_state`` / ``set_state``, as the simulated cell
    does): the cell goes back to the state before the attempt, the attempt is
    recorded with ``valid=False`` and, having moved nothing, is one the policy
    will not repeat. Elsewhere it raises :class:`PhysicsError`.
    """
    timing = timing if timing is not None else {}
    for k in ("observe", "decide", "execute", "hooks"):
        timing.setdefault(k, 0.0)
    records: list[AttemptRecord] = list(done)
    idle = 0
    for r in records:
        idle = idle + 1 if not r.disturbed else 0
    for index in range(len(records), max_attempts):
        locations = cell.part_locations()
        if hooks.finished(locations, policy, idle):
            break
        t0 = time.perf_counter()
        bin_name = policy.next_bin(locations)
        obs = cell.observation(bin_name)
        t1 = time.perf_counter()
        action = policy.act(obs, cell if policy.needs_state else None)
        decision = policy.last
        t2 = time.perf_counter()
        step = Step(
            AttemptRecord(key, index, None, 0, None, 0.0, decision.compute_s, bin_name),
            obs,
            decision,
        )
        if action is not None:
            if action.kind == "pick" and lift == "weld":
                action = dataclasses.replace(action, lift="weld")
            before = cell.get_state() if hasattr(cell, "get_state") else None
            try:
                step.actions, step.outcomes = _execute(cell, policy, action)
                step.record = _record(key, index, bin_name, decision, step.outcomes)
            except PhysicsError as exc:
                if before is None:
                    raise
                cell.set_state(before)
                step.actions, step.outcomes = [action], []
                step.record = AttemptRecord(
                    key,
                    index,
                    action.kind,
                    0,
                    None,
                    0.0,
                    decision.compute_s,
                    bin_name,
                    grasp=decision.grasp.to_dict() if decision.grasp else None,
                    action=action.to_dict(),
                    info={"error": f"physics: {exc}"},
                    valid=False,
                )
        t3 = time.perf_counter()
        policy.observe_outcome(step.record)
        idle = idle + 1 if not step.record.disturbed else 0
        records.append(step.record)
        hooks.after_attempt(cell, step)
        timing["observe"] += t1 - t0
        timing["decide"] += t2 - t1
        timing["execute"] += t3 - t2
        timing["hooks"] += time.perf_counter() - t3
        if action is None and hooks.stop_on_no_action:
            break
    return records


def _execute(cell: Cell, policy: Policy, action: Action) -> tuple[list[Action], list[Outcome]]:
    """One attempt: the action, then the policy's follow-ups, each on the last outcome."""
    actions, outcomes = [action], []
    while True:
        outcome = cell.execute(actions[-1])
        if not outcome.valid:
            raise PhysicsError("physics became invalid during the attempt")
        outcomes.append(outcome)
        nxt = policy.follow_up(outcome) if len(actions) < MAX_STEPS else None
        if nxt is None:
            return actions, outcomes
        actions.append(nxt)


def _record(
    key: str, index: int, bin_name: str, decision: Decision, outcomes: list[Outcome]
) -> AttemptRecord:
    first = outcomes[0].action
    if len(outcomes) == 1:
        out = outcomes[0]
        moved, transported, failure = list(out.moved), out.transported, out.failure
    else:  # a sequence: everything any step moved or transported
        moved = list(dict.fromkeys(i for o in outcomes for i in o.moved))
        transported = list(dict.fromkeys(i for o in outcomes for i in o.transported))
        failure = failure_label(len(transported))
    return AttemptRecord(
        key,
        index,
        first.kind,
        len(transported),
        failure if first.kind != "drop" else None,
        sum(o.duration_s for o in outcomes),
        decision.compute_s,
        bin_name,
        grasp=decision.grasp.to_dict() if decision.grasp else None,
        action=first.to_dict(),
        moved=moved,
        info=_record_info(outcomes, decision),
        follow_ups=[o.action.to_dict() for o in outcomes[1:]],
    )


def decision_scalars(info: dict[str, Any]) -> dict[str, Any]:
    """The entries of a decision's ``info`` a JSON log can hold as they are: numbers,
    strings, booleans and None (finite floats only; the rest, plans and arrays, stay out)."""
    out: dict[str, Any] = {}
    for k, v in info.items():
        finite = isinstance(v, float) and math.isfinite(v)
        if isinstance(v, bool | int | str) or v is None or finite:
            out[k] = v
        elif isinstance(v, np.floating | np.integer) and np.isfinite(v):
            out[k] = v.item()
    return out


def _record_info(outcomes: list[Outcome], decision: Decision | None = None) -> dict[str, Any]:
    """What the metrics need beyond counts: whether force recovery put the load back
    (``recovered``), whether a drop held a load at the top of its lift (``lifted``: one
    into its own bin moved no part out, but changed the pile), how many of the parts the
    attempt moved out of their bin ended outside every bin (``outside``, when any), and a
    closed-loop attempt's log (``closed_loop``: its steps, result, final F_z and how many of
    each primitive it used; tables 5.1 and 5.3 read it); and why the policy chose the action
    (``decision``: the scalars of its decision's info, e.g. PickNet's ``liftable``,
    PullNet's ``pull_score``)."""
    info: dict[str, Any] = {}
    why = {} if decision is None else decision_scalars(decision.info)
    if why:
        info["decision"] = why
    rec = [o.info["recovered"] for o in outcomes if "recovered" in o.info]
    if rec:
        info["recovered"] = bool(rec[-1])
    if outcomes[0].action.kind == "drop" and any(o.info.get("lifted") for o in outcomes):
        info["lifted"] = True  # a drop into its own bin changed the pile without moving a part out
    loops = [o.info["closed_loop"] for o in outcomes if "closed_loop" in o.info]
    if loops:
        info["closed_loop"] = loops[-1]
    # the parts this attempt took out of their bin that lie outside every bin after it; a
    # part lying outside since an earlier attempt is not counted again (until 2026-12-24 it
    # was, in every later attempt of the episode, and ``dragged_out`` summed the repeats)
    moved = {i for o in outcomes for i in o.moved}
    final = outcomes[-1].destinations
    outside = {i for i in moved if final.get(i) == "outside"}
    if outside:
        info["outside"] = len(outside)
    return info


COLLISIONS = ("capsule", "cuboid")
"""Part collision models of the simulated cell (``untwine.sim.part_geoms``)."""
PHYSICS = ("default", "thesis")
"""Physics presets of the simulated cell (``untwine.sim.world.physics_preset``)."""


@dataclass(frozen=True)
class CellSettings:
    """The named settings of the simulated cell a run uses: the parts' collision model
    (``capsule``; ``cuboid``: thesis 3.4.3's boxes) and the physics (``default``: steel,
    stiff damped contacts; ``thesis``: table 3.2)."""

    collision: str = "capsule"
    physics: str = "default"

    def __post_init__(self) -> None:
        if self.collision not in COLLISIONS:
            raise UntwineError(
                f"unknown --collision {self.collision!r}; known: {', '.join(COLLISIONS)}"
            )
        if self.physics not in PHYSICS:
            raise UntwineError(f"unknown --physics {self.physics!r}; known: {', '.join(PHYSICS)}")

    @property
    def is_default(self) -> bool:
        return self == CellSettings()

    @classmethod
    def from_args(cls, args: Any) -> CellSettings:
        return cls(getattr(args, "collision", "capsule"), getattr(args, "physics", "default"))

    def to_dict(self) -> dict[str, str]:
        return {"collision": self.collision, "physics": self.physics}


def add_cell_arguments(p: Any) -> None:
    """``--collision`` and ``--physics`` on an argparse parser (values checked by
    :class:`CellSettings`, one line on a bad one)."""
    p.add_argument(
        "--collision",
        default="capsule",
        metavar="|".join(COLLISIONS),
        help="rigid parts' collision model: capsule (default) or cuboid (the thesis's "
        "boxes of the rod's diameter, 3.4.3)",
    )
    p.add_argument(
        "--physics",
        default="default",
        metavar="|".join(PHYSICS),
        help="default (steel parts) or thesis (table 3.2: 1 g/cm^3, restitution 0.4 / 0.05)",
    )


def open_cell(
    parts: list[str],
    seed: int,
    state: np.ndarray | None = None,
    settings: CellSettings | None = None,
) -> Any:
    """A simulated cell holding ``parts``: dropped and settled by ``seed``, or restored to
    a saved simulator ``state`` (:meth:`untwine.sim.SimCell.get_state` of the same parts).
    ``settings``: the collision model and physics (None: the defaults)."""
    from untwine.sim import CellConfig, SimCell

    settings = settings or CellSettings()
    config = (
        None
        if settings.is_default
        else CellConfig().with_settings(settings.collision, settings.physics)
    )
    cell = SimCell(config)
    if state is None:
        cell.reset(parts, seed=seed)
    else:
        cell.reset_empty(parts)
        cell.set_state(state)
    return cell


@dataclass
class Ending:
    """How an episode ended: ``valid`` unless the physics failed or an error stopped it."""

    valid: bool = True
    error: str | None = None


@contextmanager
def contained(ending: Ending) -> Iterator[Ending]:
    """Run an episode's body; a failure ends the episode instead of the whole run.

    A physics failure or a user error marks the episode invalid with a one-line
    reason; any other exception is a bug: the reason keeps its traceback.
    """
    try:
        yield ending
    except PhysicsError as exc:
        ending.valid, ending.error = False, f"physics: {exc}"
    except UntwineError as exc:
        ending.valid, ending.error = False, str(exc)
    except Exception as exc:  # a bug: keep the run going, keep the evidence
        ending.valid = False
        ending.error = f"{type(exc).__name__}: {exc}\n{traceback.format_exc()}"
