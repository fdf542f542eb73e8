"""Tangle recognition and pull planning on full state (thesis 3.4.1, fig. 3.4, fig. 3.5).

:func:`recog_tangle` applies the four rules of RecogTangle to the vertical
projection of the parts still in the bin:

(a) a part with no crossings and (b) a part with only ``+1`` crossings are
    *liftable*: nothing lies on them; lift one of them;
(c) otherwise every part is tangled; with fewer than three parts left, plan a
    pull (:func:`plan_pull`);
(d) otherwise lift the part with the fewest ``-1`` (the least buried).

Pull planning projects the parts along 48 view directions with elevation in
``[pi/4, pi/2]``. A direction ``d`` is *feasible* for a part when the part
has no ``-1`` in that projection: nothing of the others is in front of it
along ``d``, so translating it along ``+d`` frees it. Among the feasible
(part, direction) pairs the part with the fewest ``-1`` in the vertical
projection is pulled.

The pull itself: the gripper grasps the part, slides it horizontally along the
horizontal component of ``d`` (``pull_angle = atan2(d_y, d_x)``) and then
lifts it; slide plus lift approximate the free motion along ``+d``, i.e. away
from the parts that pin it, in the direction in which the projection showed
nothing in the way. Of the part's feasible directions the planner takes the
most *robust* one, the one with the most feasible directions within
``robust_radius`` of it (the middle of the free cone rather than its edge,
where a small error in the motion would hit the neighbour), ties going to the
lower elevation (a longer horizontal component, so the slide does something).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field
from typing import Literal

import numpy as np

from untwine.errors import UntwineError
from untwine.oracle.crossings import VERTICAL, Annotation, annotate, view_directions

Rule = Literal["a", "b", "c", "d"]


@dataclass(frozen=True)
class SupervisorConfig:
    """Settings of the supervisor (angles in radians, lengths in metres)."""

    n_directions: int = 48
    """View directions of pull planning (fig. 3.5)."""
    min_elevation: float = math.pi / 4
    """Lowest elevation of a view direction above the bin plane."""
    pull_below: int = 3
    """Plan a pull (rule c) when fewer than this many parts are left and all are tangled."""
    pull_distance: float = 0.05
    """Length of the horizontal slide of a pull (the cell stops it before a wall)."""
    robust_radius: float = math.radians(25.0)
    """Neighbourhood in which a feasible pull direction counts its feasible neighbours."""
    include_self: bool = False
    """Count crossings of a part with itself (off: the thesis annotates crossings with others)."""

    def __post_init__(self) -> None:
        if self.n_directions < 1:
            raise UntwineError(f"n_directions must be at least 1, got {self.n_directions}")
        if not 0.0 <= self.min_elevation < math.pi / 2:
            raise UntwineError(f"min_elevation must be in [0, pi/2), got {self.min_elevation}")
        if not 0.0 <= self.pull_distance <= 1.0:
            raise UntwineError(f"pull_distance must be in [0, 1] m, got {self.pull_distance}")
        if self.pull_below < 0:
            raise UntwineError(f"pull_below must be >= 0, got {self.pull_below}")


@dataclass
class Plan:
    """What the supervisor wants: lift or pull which part, by which rule.

    ``candidates``: parts in the order the grasp should be tried (the first
    that has a grasp wins). For a pull, ``directions[i]`` is the view
    direction planned for ``candidates[i]`` and ``pull_angles[i]`` its
    horizontal pull direction (radians from +x).
    """

    kind: Literal["pick", "pull", "none"]
    rule: Rule | None
    candidates: list[int]
    vertical: Annotation | None = None
    directions: list[tuple[float, float, float]] = field(default_factory=list)
    pull_angles: list[float] = field(default_factory=list)
    feasible: dict[int, list[int]] = field(default_factory=dict)
    """Pull planning: for each part, the indices of its feasible view directions."""

    @property
    def part(self) -> int | None:
        return self.candidates[0] if self.candidates else None

    def to_dict(self) -> dict:
        return {
            "kind": self.kind,
            "rule": self.rule,
            "candidates": list(self.candidates),
            "directions": [list(d) for d in self.directions],
            "pull_angles": list(self.pull_angles),
            "feasible": {str(k): v for k, v in self.feasible.items()},
            "vertical": None if self.vertical is None else self.vertical.to_dict(),
        }


def recog_tangle(
    skeletons: Sequence[np.ndarray],
    closed: Sequence[bool] | None = None,
    active: Sequence[int] | None = None,
    config: SupervisorConfig | None = None,
) -> Plan:
    """RecogTangle: the action for the parts ``active`` (default all) in the bin."""
    config = config or SupervisorConfig()
    ids = list(range(len(skeletons))) if active is None else sorted({int(p) for p in active})
    if not ids:
        return Plan("none", None, [])
    vert = annotate(skeletons, closed, VERTICAL, ids, config.include_self)
    free = [p for p in ids if vert.minus[p] == 0 and vert.plus[p] == 0]  # rule (a)
    on_top = [p for p in ids if vert.minus[p] == 0 and vert.plus[p] > 0]  # rule (b)
    if free or on_top:
        # most exposed first: no crossings, then the parts lying on the most others
        on_top.sort(key=lambda p: -vert.plus[p])
        return Plan("pick", "a" if free else "b", free + on_top, vert)
    if len(ids) < config.pull_below:
        pull = plan_pull(skeletons, closed, ids, vert, config)
        if pull is not None:
            return pull
    # rule (d), also the fallback when no direction frees any part
    order = sorted(ids, key=lambda p: (vert.minus[p], -vert.plus[p], p))
    return Plan("pick", "d", order, vert)


def plan_pull(
    skeletons: Sequence[np.ndarray],
    closed: Sequence[bool] | None,
    active: Sequence[int],
    vertical: Annotation | None = None,
    config: SupervisorConfig | None = None,
) -> Plan | None:
    """Fig. 3.5: feasible (part, direction) pairs; ``None`` when no direction frees a part."""
    config = config or SupervisorConfig()
    ids = sorted({int(p) for p in active})
    vert = vertical or annotate(skeletons, closed, VERTICAL, ids, config.include_self)
    dirs = view_directions(config.n_directions, config.min_elevation)
    feasible: dict[int, list[int]] = {p: [] for p in ids}
    for k, d in enumerate(dirs):
        ann = annotate(skeletons, closed, d, ids, config.include_self)
        for p in ids:
            if ann.minus[p] == 0:
                feasible[p].append(k)
    movable = [p for p in ids if feasible[p]]
    if not movable:
        return None
    # fewest -1 in the vertical projection; ties: the freer part (more feasible directions)
    movable.sort(key=lambda p: (vert.minus[p], -len(feasible[p]), p))
    cos_r = math.cos(config.robust_radius)
    directions: list[tuple[float, float, float]] = []
    angles: list[float] = []
    for p in movable:
        f = dirs[feasible[p]]
        support = (f @ f.T >= cos_r).sum(axis=1)
        best = min(range(len(f)), key=lambda i: (-int(support[i]), float(f[i, 2])))
        d = f[best]
        directions.append((float(d[0]), float(d[1]), float(d[2])))
        angles.append(math.atan2(float(d[1]), float(d[0])))
    return Plan("pull", "c", movable, vert, directions, angles, feasible)
