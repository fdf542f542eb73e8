"""The policy protocol: what the episode loop asks of every policy, and what it looked at.

One attempt, as :func:`untwine.episode.run_attempts` drives it::

    bin = policy.next_bin(cell.part_locations())
    action = policy.act(cell.observation(bin), cell if policy.needs_state else None)
    outcome = cell.execute(action)
    while (more := policy.follow_up(outcome)) is not None:   # force feedback, ch. 5
        outcome = cell.execute(more)
    policy.observe_outcome(record)                            # an AttemptRecord

A policy subclasses :class:`Policy` and implements :meth:`Policy.decide`;
everything else has a default that a single-bin, single-primitive policy keeps.
"""

from __future__ import annotations

import dataclasses
import math
import time
from abc import ABC, abstractmethod
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from untwine.cell import (
    GOAL_KINDS,
    LOOP_KIND,
    Action,
    AttemptRecord,
    Observation,
    Outcome,
    check_shake,
)
from untwine.errors import UntwineError
from untwine.vision.depth import DepthFrame
from untwine.vision.grasp import Grasp, GripperModel
from untwine.vision.refine import RefineConfig, pads_hold, refine_grasp


@dataclass
class Decision:
    """The last decision of a policy: its action, grasp, maps and compute time."""

    action: Action | None = None
    grasp: Grasp | None = None
    candidates: list[Grasp] = field(default_factory=list)
    maps: dict[str, np.ndarray] = field(default_factory=dict)
    height_map: DepthFrame | None = None
    roi: np.ndarray | None = None
    compute_s: float = 0.0
    info: dict[str, Any] = field(default_factory=dict)


JAW_KINDS = ("pick", "drop", "pull")
"""Actions whose grasp :meth:`Policy.act` refines (jaw grasps of rigid parts). Harness
policies refine their candidates themselves (:func:`untwine.policies.harness.candidates`),
before a network scores them."""

MISS_RADIUS = 0.01
"""Metres around a grasp that took nothing out in which no grasp is tried again until
something moves (a deterministic policy would otherwise repeat it forever)."""


class Policy(ABC):
    """The protocol of every policy. Subclasses implement :meth:`decide`; :meth:`act` times it.

    * ``name``: the registry name; ``needs_state``: ``act`` needs the simulated cell
      (full state: the supervisor); ``uses_buffer``: the policy works the buffer bin
      too (the empty task then waits for it to be empty);
    * :meth:`reset` at the start of an episode, :meth:`next_bin` before each attempt,
      :meth:`act` to decide, :meth:`follow_up` after each primitive of an attempt,
      :meth:`observe_outcome` with the attempt's record.

    Every policy remembers its misses: grasps (height-map pixels of a bin) whose
    attempt changed nothing (:attr:`AttemptRecord.disturbed`). Until an attempt does,
    :meth:`blocked` masks a disc of :data:`MISS_RADIUS` around each, and :meth:`allowed`
    rejects grasps inside one, so the next attempt tries elsewhere.

    Every policy's jaw grasp is refined in :meth:`act`, after :meth:`decide`
    (:func:`untwine.vision.refine.refine_grasp`: across the rod under it, on its centre
    line, fingertips below it), and a pick whose pads could not pinch what lies under it
    gives way to the next of the policy's candidates that can (:meth:`_refine`);
    ``refine=False`` keeps the grasp as detected (Domae's FGE as chapter 2 computes it), a
    :class:`~untwine.vision.refine.RefineConfig` tunes it.
    """

    name = "policy"
    needs_state = False
    uses_buffer = False

    def __init__(
        self,
        gripper: GripperModel | None = None,
        seed: int = 0,
        refine: bool | RefineConfig = True,
    ) -> None:
        self.gripper = gripper or GripperModel()
        self.refine: RefineConfig | None = (
            refine if isinstance(refine, RefineConfig) else RefineConfig() if refine else None
        )
        self.rng = np.random.default_rng(seed)
        self.last = Decision()
        self.misses: dict[str, list[tuple[float, float]]] = {}

    def reset(self, seed: int | None = None) -> None:
        """Start a new episode (policies with memory forget it here)."""
        if seed is not None:
            self.rng = np.random.default_rng(seed)
        self.misses = {}

    def next_bin(self, locations: list[str]) -> str:
        """The bin to observe next, given where every part is (default: the main bin)."""
        return "main"

    def follow_up(self, outcome: Outcome) -> Action | None:
        """Another primitive for the same attempt after ``outcome`` (its force trace), or
        ``None`` to end the attempt (default: one primitive per attempt)."""
        return None

    def observe_outcome(self, record: AttemptRecord) -> None:
        """Learn from an attempt's record: remember a grasp that moved nothing."""
        if record.kind is None:
            return
        if record.disturbed:
            self.misses.clear()  # a bin changed (a drop changes two): old misses say nothing
            return
        if record.grasp is not None:
            grasp = record.grasp
            self.misses.setdefault(record.bin, []).append((float(grasp["u"]), float(grasp["v"])))

    def _miss_radius_px(self, hmap: DepthFrame) -> float:
        return MISS_RADIUS / float(hmap.pixel_size or 0.001)

    def blocked(self, bin: str, hmap: DepthFrame) -> np.ndarray | None:
        """Pixels of ``hmap`` near this bin's misses (None when there are none)."""
        misses = self.misses.get(bin)
        if not misses:
            return None
        h, w = hmap.shape
        vv, uu = np.mgrid[0:h, 0:w]
        r2 = self._miss_radius_px(hmap) ** 2
        out = np.zeros((h, w), bool)
        for u, v in misses:
            out |= (uu - u) ** 2 + (vv - v) ** 2 <= r2
        return out

    def allowed(self, bin: str, grasp: Grasp, hmap: DepthFrame) -> bool:
        """False for a grasp within :data:`MISS_RADIUS` of a miss in ``bin``."""
        r2 = self._miss_radius_px(hmap) ** 2
        return all(
            (grasp.u - u) ** 2 + (grasp.v - v) ** 2 > r2 for u, v in self.misses.get(bin, ())
        )

    def act(self, obs: Observation, cell: Any = None) -> Action | None:
        t0 = time.perf_counter()
        decision = self.decide(obs, cell)
        if self.refine is not None:
            self._refine(decision, obs)
        decision.compute_s = time.perf_counter() - t0
        self.last = decision
        return decision.action

    def _refine(self, d: Decision, obs: Observation) -> None:
        """Turn the decision's jaw grasp across the rod under it (:mod:`untwine.vision.refine`);
        the detected grasp is kept in ``d.info["detected_grasp"]``. A refined grasp that
        moved into the disc of a miss is not taken (the detected one stays).

        When the pads could not pinch what lies under that grasp
        (:func:`~untwine.vision.refine.pads_hold`: a tilted connector's ridge, a box's top)
        and the policy picks the top of its own ranking, the next candidate whose grasp
        holds is taken instead (``d.info["passed_over"]`` counts those passed over); when
        none holds, the decided grasp stays."""
        a, g, hmap = d.action, d.grasp, d.height_map
        if a is None or g is None or hmap is None or a.kind not in JAW_KINDS:
            return
        r = self._refined(g, hmap, obs.bin)
        if a.kind == "pick" and not pads_hold(r, hmap, self.gripper, self.refine):
            ranked = d.candidates
            if ranked and ranked[0] is g:
                for k, c in enumerate(ranked[1:], 1):
                    rc = self._refined(c, hmap, obs.bin)
                    if self.allowed(obs.bin, rc, hmap) and pads_hold(
                        rc, hmap, self.gripper, self.refine
                    ):
                        d.info["passed_over"] = k
                        g, r = c, rc
                        break
        if r is g and g is d.grasp:
            return
        p = np.asarray(hmap.grasp_to_world(r.u, r.v, r.height), dtype=np.float64).ravel()
        d.action = dataclasses.replace(
            a, x=float(p[0]), y=float(p[1]), z=float(p[2]), yaw=r.yaw, width=r.width
        )
        if r is not g:
            d.info["detected_grasp"] = g.to_dict()
        d.grasp = r
        d.candidates = [r if c is g else c for c in d.candidates]

    def _refined(self, g: Grasp, hmap: DepthFrame, bin: str) -> Grasp:
        """``g`` refined, or ``g`` itself when the refined grasp lies in a miss's disc."""
        assert self.refine is not None
        r = refine_grasp(g, hmap, self.gripper, self.refine)
        return r if r is g or self.allowed(bin, r, hmap) else g

    @abstractmethod
    def decide(self, obs: Observation, cell: Any = None) -> Decision:
        """The decision on one observation (``cell``: the simulated cell, for
        ``needs_state`` policies)."""


MAX_DROPS = 3
"""Drops in a row after which a pick goes to the goal bin anyway (thesis 3.5.1)."""


class BufferPolicy(Policy):
    """A policy that also works the buffer bin (pd, pdp, oracle_pdp).

    It counts drops in a row (:data:`MAX_DROPS` of them end in a pick) and
    remembers the bins where it found no grasp: :meth:`next_bin` serves the buffer
    bin first while it holds parts, unless no grasp was found there (a part lying
    against its wall), then the main bin until an attempt moves something.

    Its drops shake their load :attr:`drop_shake` times at the top of the lift before
    the fall, and the goal attempts it takes against its own judgement, the pick that
    follows :data:`MAX_DROPS` drops in a row and every pull, shake :attr:`doubt_shake`
    times before they go to the goal bin (``Action.shake``; 0 and 0 are the thesis's
    motions): what three drops left together is mostly a pair threaded into each other,
    what a pull drags out may drag a neighbour along, and shaken while they hang, the
    extra part often falls back (docs/picknet.md, "A drop that shakes" and "Shaking what
    the policy doubts").
    """

    uses_buffer = True
    drop_shake = 4
    """Cycles of the shake at the top of every drop's lift (0: the thesis's drop)."""
    doubt_shake = 16
    """Cycles of the shake at the top of the lift of the pick after :data:`MAX_DROPS` drops
    in a row and of every pull (0: the thesis's motions)."""

    def __init__(
        self, drop_shake: int | None = None, doubt_shake: int | None = None, **kwargs: Any
    ) -> None:
        super().__init__(**kwargs)
        if drop_shake is not None:
            self.drop_shake = check_shake(drop_shake, "drop_shake")
        if doubt_shake is not None:
            self.doubt_shake = check_shake(doubt_shake, "doubt_shake")
        self.drops = 0
        self.stuck: set[str] = set()
        """Bins where the last decision found no grasp, until an attempt moves something."""

    def reset(self, seed: int | None = None) -> None:
        super().reset(seed)
        self.drops = 0
        self.stuck = set()

    def observe_outcome(self, record: AttemptRecord) -> None:
        super().observe_outcome(record)
        if record.kind is None:
            self.stuck.add(record.bin)
        elif record.disturbed:
            self.stuck.clear()
        if record.kind == "drop":
            self.drops += 1
        elif record.kind in ("pick", "pull"):
            self.drops = 0

    @property
    def must_pick(self) -> bool:
        """:data:`MAX_DROPS` drops in a row: the next attempt picks, whatever it sees."""
        return self.drops >= MAX_DROPS

    def act(self, obs: Observation, cell: Any = None) -> Action | None:
        action = super().act(obs, cell)
        if action is None:
            return action
        shake = 0
        if action.kind == "drop":
            shake = self.drop_shake
        elif action.kind == "pull" or (action.kind == "pick" and self.must_pick):
            shake = self.doubt_shake
        if shake != action.shake:
            action = dataclasses.replace(action, shake=shake)
            self.last.action = action
        return action

    def next_bin(self, locations: list[str]) -> str:
        if "buffer" in locations and ("buffer" not in self.stuck or "main" not in locations):
            return "buffer"
        return "main"


def check_part_weight(weight: float) -> float:
    """``weight`` (N, the weight of one part, as an operator enters it) as a float; a clear
    error when it is not a positive finite number."""
    if not (math.isfinite(weight) and weight > 0):
        raise UntwineError(f"a part weight is a positive number of newtons, got {weight}")
    return float(weight)


RECOVER_WEIGHTS = 1.5
"""Part weights above which the wrist says that more than one part hangs from the gripper
(between one part, 1.0, and two, 2.0)."""


class ForceRecovery:
    """A mixin (before a policy among the bases): weigh every pick before it goes to the
    goal bin. Each pick carries ``Action.place_limit`` = :data:`RECOVER_WEIGHTS` weights of
    one part; when the wrist F_z held still at the top of the lift reads more
    (:func:`untwine.cell.needs_recovery`, on the measured trace), the load goes into the
    buffer bin (a drop, for a policy that works the buffer bin) or back into the bin it
    came from, and the attempt is no place attempt (``info["recovered"]``).

    The part's weight is what an operator enters from the data sheet: ``part_weight`` (N)
    here or :meth:`set_part_weight` (a benchmark sets it from the part's specified mass),
    else :attr:`default_part_weight`; a pick without any is refused with a clear error.
    """

    default_part_weight: float | None = None
    """N, the weight of one part when neither ``part_weight`` nor :meth:`set_part_weight`
    gives one (None: none, every part differs)."""

    def __init__(
        self,
        part_weight: float | None = None,
        recover_weights: float = RECOVER_WEIGHTS,
        **kwargs: Any,
    ) -> None:
        super().__init__(**kwargs)  # the grasping policy's own settings
        if not (math.isfinite(recover_weights) and recover_weights > 1.0):
            raise UntwineError(f"recover_weights must be above 1 part, got {recover_weights}")
        self.recover_weights = float(recover_weights)
        self.place_limit: float | None = None
        weight = part_weight if part_weight is not None else self.default_part_weight
        if weight is not None:
            self.set_part_weight(weight)

    def set_part_weight(self, weight: float) -> None:
        """Weigh picks against ``weight`` N, the weight of one part."""
        self.place_limit = self.recover_weights * check_part_weight(weight)

    def act(self, obs: Observation, cell: Any = None) -> Action | None:
        action = super().act(obs, cell)  # type: ignore[misc]
        if action is None or action.kind not in GOAL_KINDS or action.kind == LOOP_KIND:
            return action  # a drop goes to the buffer anyway; the closed loop weighs itself
        if self.place_limit is None:
            raise UntwineError(
                f"{getattr(self, 'name', 'this policy')} weighs every pick and needs the "
                "weight of one part: pass part_weight=N or call set_part_weight(N)"
            )
        action = dataclasses.replace(
            action,
            place_limit=self.place_limit,
            recover_bin="buffer" if getattr(self, "uses_buffer", False) else None,
        )
        self.last.action = action  # type: ignore[attr-defined]
        return action
