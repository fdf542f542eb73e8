"""Chapter 4's harness policies without a network: the baselines of table 4.4.

* ``dl``: the top FGE grasp, lifted directly (``a_dl``);
* ``tfs``: the top FGE grasp with the most complex action (``a_tfs``);
* ``rand``: the top FGE grasp with an action drawn at random (RAND).

:func:`candidates` is the one way a harness grasp is chosen from the depth
image: FGE's ranked grasps, each refined across the cable under it
(:func:`untwine.vision.refine.refine_grasp`), at least ``spacing`` apart. The
ASPNet policies (:mod:`untwine.policies.learned`) scores the same candidates and
the harness collector (``untwine collect --task harness``) tries them.
"""

from __future__ import annotations

import dataclasses
from typing import Any

import numpy as np

from untwine.cell import HARNESS_ACTIONS, Action, Observation
from untwine.policies.base import Decision, Policy
from untwine.vision.depth import DepthFrame
from untwine.vision.fge import FGEConfig, graspability, grasps_from_maps
from untwine.vision.grasp import Grasp, GripperModel
from untwine.vision.refine import (
    RefineConfig,
    pads_hold,
    refine_grasp,
    snug,
    typical_rod_width,
)

SPACING = 0.03
"""Metres between the centres of two harness grasp candidates."""
TYPICAL_OF = 20
"""FGE's best grasps whose rods give the image's typical rod width (their median)."""


def candidates(
    obs: Observation,
    n: int,
    gripper: GripperModel,
    config: FGEConfig | None = None,
    refine: RefineConfig | None = None,
    spacing: float = SPACING,
) -> tuple[DepthFrame, list[Grasp], list[Action], np.ndarray]:
    """(height map, grasps, their ``a_dl`` actions, FGE graspability map): the ``n`` best
    FGE grasps of the observed bin, refined, at least ``spacing`` apart, best first.

    With ``refine``, *snug* grasps come first (:func:`~untwine.vision.refine.snug`: refined
    onto one rod of about the width of the image's typical rod, no wider open than that
    rod needs, and the pads pinch it), then the others whose pads could pinch what lies
    under them (:func:`~untwine.vision.refine.pads_hold`: not a tilted connector's ridge
    or the top of a box), then the rest, each in FGE's order. Measured on 45 piles of
    `harness_74` in the harness cell (fingertips 8 mm under the grasp): the top grasp held
    exactly one harness on 44 (the ``fge`` policy's at 16 mm on 37; docs/harness.md,
    "T-ends in the catalog; what the top grasp holds")."""
    config = config or FGEConfig()
    hmap = obs.height_map()
    maps, scale, _ = graspability(hmap, gripper, config, obs.roi)
    ranked = grasps_from_maps(maps, hmap, scale, gripper, config)
    typical = typical_rod_width(ranked[:TYPICAL_OF], hmap, refine) if refine else None
    tiers: tuple[list[tuple[Grasp, Action]], ...] = ([], [], [])  # snug, pads hold, rest
    for g in ranked:
        r = refine_grasp(g, hmap, gripper, refine) if refine is not None else g
        a = Action.from_grasp(r, hmap, kind="a_dl", bin=obs.bin)
        if any(np.hypot(a.x - b.x, a.y - b.y) < spacing for t in tiers for _, b in t):
            continue
        if refine is None:
            tier = 0
        elif not pads_hold(r, hmap, gripper, refine):
            tier = 2
        else:
            tier = 0 if r is not g and snug(r, hmap, typical, refine) else 1
        tiers[tier].append((r, a))
        if len(tiers[0]) >= n:
            break
    chosen = (tiers[0] + tiers[1] + tiers[2])[:n]
    return hmap, [g for g, _ in chosen], [a for _, a in chosen], maps.ranking(config.prefer_high)


class _HarnessPolicy(Policy):
    """The top candidate with one action (``action``, or drawn per attempt)."""

    action: str | None = "a_dl"

    def __init__(self, config: FGEConfig | None = None, **kwargs: Any) -> None:
        super().__init__(**kwargs)
        self.config = config or FGEConfig()

    def choose_action(self) -> str:
        return self.action or "a_dl"

    def decide(self, obs: Observation, cell: Any = None) -> Decision:
        hmap, grasps, actions, rank = candidates(obs, 1, self.gripper, self.config, self.refine)
        d = Decision(candidates=grasps, height_map=hmap, roi=obs.roi, maps={"graspability": rank})
        if grasps:
            kind = self.choose_action()
            d.grasp = grasps[0]
            d.action = dataclasses.replace(actions[0], kind=kind)
            d.info["complexity"] = HARNESS_ACTIONS[kind].complexity
        return d


class DLPolicy(_HarnessPolicy):
    name = "dl"
    action = "a_dl"


class TFSPolicy(_HarnessPolicy):
    name = "tfs"
    action = "a_tfs"


class RandomActionPolicy(_HarnessPolicy):
    name = "rand"
    action = None

    def choose_action(self) -> str:
        kinds = list(HARNESS_ACTIONS)
        return kinds[int(self.rng.integers(len(kinds)))]


class LiftGPolicy(DLPolicy):
    """Lift-G (thesis 5.3.1): the top FGE grasp, lifted and transported without feedback
    (``a_dl``, table 5.1's open-loop baseline)."""

    name = "lift_g"
