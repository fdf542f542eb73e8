"""The model-free policies of chapter 2: ``fge``, ``emap`` and the ``random`` floor."""

from __future__ import annotations

from typing import Any

from untwine.cell import Action, Observation
from untwine.policies.base import Decision, ForceRecovery, Policy
from untwine.vision.emap import detect_emap_grasps
from untwine.vision.fge import FGEConfig, detect_grasps, graspability, grasps_from_maps
from untwine.vision.grasp import Grasp


def _pick(obs: Observation, grasp: Grasp, hmap: Any) -> Action:
    return Action.from_grasp(grasp, hmap, kind="pick", bin=obs.bin)


class FGEPolicy(Policy):
    """Top FGE grasp (Domae et al. 2014), picked."""

    name = "fge"

    def __init__(self, config: FGEConfig | None = None, **kwargs: Any) -> None:
        super().__init__(**kwargs)
        self.config = config or FGEConfig()

    def decide(self, obs: Observation, cell: Any = None) -> Decision:
        hmap = obs.height_map()
        maps, scale, _ = graspability(hmap, self.gripper, self.config, obs.roi)
        grasps = grasps_from_maps(maps, hmap, scale, self.gripper, self.config)
        grasps = [g for g in grasps if self.allowed(obs.bin, g, hmap)]
        d = Decision(
            candidates=grasps,
            height_map=hmap,
            roi=obs.roi,
            maps={"graspability": maps.ranking(self.config.prefer_high)},
        )
        if grasps:
            d.grasp = grasps[0]
            d.action = _pick(obs, grasps[0], hmap)
        return d


class FGERecoveryPolicy(ForceRecovery, FGEPolicy):
    """``fge`` weighing its picks: a load of several parts goes back into the main bin
    (:class:`~untwine.policies.base.ForceRecovery`)."""

    name = "fge_r"


class EmapPolicy(Policy):
    """Top grasp of the entanglement map's low-entanglement regions (thesis 2.3), picked."""

    name = "emap"

    def __init__(self, config: FGEConfig | None = None, **kwargs: Any) -> None:
        super().__init__(**kwargs)
        self.config = config or FGEConfig()

    def decide(self, obs: Observation, cell: Any = None) -> Decision:
        hmap = obs.height_map()
        grasps, result = detect_emap_grasps(hmap, self.gripper, self.config, roi=obs.roi)
        grasps = [g for g in grasps if self.allowed(obs.bin, g, hmap)]
        d = Decision(
            candidates=grasps,
            height_map=hmap,
            roi=obs.roi,
            maps={"entanglement": result.emap},
            info={"writhe": float(result.topology.writhe), "tangled": bool(result.tangled)},
        )
        if grasps:
            d.grasp = grasps[0]
            d.action = _pick(obs, grasps[0], hmap)
        return d


class RandomPolicy(Policy):
    """A uniformly random FGE candidate, picked."""

    name = "random"

    def __init__(self, config: FGEConfig | None = None, **kwargs: Any) -> None:
        super().__init__(**kwargs)
        self.config = config or FGEConfig(top_k=50, min_score=0.1)

    def decide(self, obs: Observation, cell: Any = None) -> Decision:
        hmap = obs.height_map()
        grasps = detect_grasps(hmap, self.gripper, self.config, obs.roi)
        grasps = [g for g in grasps if self.allowed(obs.bin, g, hmap)]
        d = Decision(candidates=grasps, height_map=hmap)
        if grasps:
            g = grasps[int(self.rng.integers(len(grasps)))]
            d.grasp = g
            d.action = _pick(obs, g, hmap)
        return d
