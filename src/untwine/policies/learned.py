"""Chapter 3's learned policies: ``picknet``, ``pd`` (pick or drop) and ``pdp`` (pick, drop, pull).

* ``picknet``: PickMap's best pixel, grasped with FGE's orientation there, picked.
* ``pd``: main bin: pick where PickNet says a part is liftable (its decision head's
  probability at least 0.7, 0.5 in the buffer bin; weights without a head: where
  PickMap's maximum beats SepMap's), otherwise grasp
  at SepMap's best pixel and drop into the buffer bin. Buffer bin: PickNet
  again (pick, or drop once more); after three drops in a row without
  untangling, pick to the goal bin anyway (thesis 3.5.1).
* ``pdp``: as ``pd``, but in the buffer bin a losing PickMap triggers
  PullNet's pull (position and one of eight directions) instead of a drop
  (fig. 3.2).

"Best pixel" is the peak of the map weighted by FGE's graspability there
(:func:`grasp_on_affordance`); FGE also gives the orientation, opening and height.
Weights default to the checkpoints shipped in ``untwine/data/weights``.
"""

from __future__ import annotations

import dataclasses
import math
from pathlib import Path
from typing import TYPE_CHECKING, Any

import cv2
import numpy as np

from untwine.cell import Action, Observation
from untwine.errors import UntwineError
from untwine.policies.base import BufferPolicy, Decision, ForceRecovery, Policy
from untwine.policies.closed_loop import LoopTuning
from untwine.vision.depth import DepthFrame
from untwine.vision.fge import FGEConfig, GraspabilityMaps, graspability, grasps_from_maps
from untwine.vision.grasp import Grasp

if TYPE_CHECKING:
    from untwine.learn.infer import PickPrediction

WEIGHTS = Path(__file__).resolve().parents[1] / "data" / "weights"


def _weights(path: str | Path | None, kind: str, file: str | None = None) -> Path:
    p = Path(path) if path is not None else WEIGHTS / f"{file or kind}.safetensors"
    if not p.is_file():
        raise UntwineError(
            f"no trained {kind} weights at {p}: train them with "
            f"`untwine train {kind} --data DIR` or pass {kind}=PATH"
        )
    return p


def _threads() -> None:
    import torch

    torch.set_num_threads(1)  # benchmark workers run one per core


def grasp_on_affordance(
    hmap: DepthFrame,
    affordance: np.ndarray,
    roi: np.ndarray | None,
    gripper: Any,
    config: FGEConfig,
    blocked: np.ndarray | None = None,
) -> tuple[Grasp | None, GraspabilityMaps]:
    """The grasp where the affordance map, weighted by FGE graspability, peaks.

    The affordance (on ``hmap``'s pixels) decides where; FGE decides the
    orientation, opening and fingertip height there, and vetoes pixels where
    no collision-free grasp exists. Pixels rank by affordance times FGE's
    graspability: within a part the affordance covers evenly, the grasp the
    jaws can best close on wins (grasps that took nothing out in pd on the empty
    task: 20 of 148 attempts before, 13 of 156 with it). ``blocked`` pixels
    (earlier misses) are out.
    """
    if blocked is not None:
        affordance = np.where(blocked, 0.0, affordance)
    maps, scale, _ = graspability(hmap, gripper, config, roi)
    h, w = maps.score.shape
    a = cv2.resize(
        np.nan_to_num(affordance, nan=0.0).astype(np.float32), (w, h), interpolation=cv2.INTER_AREA
    )
    rank = np.where(maps.score > 0, a * maps.score, -1.0)
    if rank.max() <= 0:
        return None, maps
    grasps = grasps_from_maps(
        maps,
        hmap,
        scale,
        gripper,
        FGEConfig(**{**config.__dict__, "top_k": 1, "min_score": 0.0}),
        score=np.maximum(rank, 0.0),
    )
    return (grasps[0] if grasps else None), maps


class _Learned(Policy):
    def __init__(
        self,
        picknet: str | Path | None = None,
        pullnet: str | Path | None = None,
        config: FGEConfig | None = None,
        **kwargs: Any,
    ) -> None:
        super().__init__(**kwargs)
        from untwine.learn.infer import PickNetModel

        _threads()
        self.config = config or FGEConfig()
        self.picknet = PickNetModel(_weights(picknet, "picknet"))
        self.pullnet_path = pullnet

    def _grasp(
        self, obs: Observation, hmap: DepthFrame, affordance: np.ndarray, d: Decision, kind: str
    ) -> Decision:
        g, _ = grasp_on_affordance(
            hmap, affordance, obs.roi, self.gripper, self.config, self.blocked(obs.bin, hmap)
        )
        if g is not None:
            d.grasp = g
            d.candidates = [g]
            d.action = Action.from_grasp(g, hmap, kind=kind, bin=obs.bin)  # type: ignore[arg-type]
        return d

    def _pick_or_sep(self, obs: Observation) -> tuple[DepthFrame, PickPrediction, Decision]:
        hmap = obs.height_map()
        pred = self.picknet.predict(hmap)
        if obs.roi is not None:
            pred.pick = np.where(obs.roi, pred.pick, 0.0)
            pred.sep = np.where(obs.roi, pred.sep, 0.0)
        d = Decision(
            height_map=hmap,
            roi=obs.roi,
            maps={"pick": pred.pick, "sep": pred.sep},
            info={
                "pick_max": float(pred.pick.max()),
                "sep_max": float(pred.sep.max()),
                "liftable": pred.liftable,
            },
        )
        return hmap, pred, d


class PickNetPolicy(_Learned):
    """PickNet alone, main bin only."""

    name = "picknet"

    def decide(self, obs: Observation, cell: Any = None) -> Decision:
        hmap, pred, d = self._pick_or_sep(obs)
        return self._grasp(obs, hmap, pred.pick, d, "pick")


def _set_probabilities(policy: Policy, **settings: float | None) -> None:
    """Set each given setting of ``policy`` (None keeps the class's), refusing values
    outside [0, 1]."""
    for name, value in settings.items():
        if value is None:
            continue
        if not (math.isfinite(value) and 0.0 <= value <= 1.0):
            raise UntwineError(f"{name} is a probability in [0, 1], got {value}")
        setattr(policy, name, float(value))


class PDPolicy(_Learned, BufferPolicy):
    """Pick or drop with PickNet; three drops in a row end in a pick.

    The main bin picks only where the decision head gives a liftable part at least
    :attr:`main_pick_threshold`, the buffer bin from :attr:`buffer_pick_threshold`: a wrong
    pick in the main bin is a failed place attempt, a wrong drop there costs one attempt and
    hands the parts to the buffer bin, whose picks succeed more often at the same score.
    Measured on the empty task (pdp, seen shapes, seeds 0-4, after the landing fix): with
    0.5 in both bins, main-bin picks took exactly one part out in 75 % of the attempts
    scored 0.5-0.7 and 84-100 % above, buffer-bin picks in 92-97 % above 0.7; with 0.7 in
    the main bin pdp's success rate rose from 78.6 to 82.7 % (every seed, +0.2 to +5.5).
    Weights without the head decide by the maps' maxima in both bins.

    Drops, the pick after three drops and pulls shake their load (:class:`BufferPolicy`'s
    ``drop_shake``, ``doubt_shake``): threaded pairs, coils above all, part that the fall
    alone left together (docs/picknet.md, "A drop that shakes").
    """

    name = "pd"
    main_pick_threshold = 0.7
    buffer_pick_threshold = 0.5

    def __init__(
        self,
        main_pick_threshold: float | None = None,
        buffer_pick_threshold: float | None = None,
        **kwargs: Any,
    ) -> None:
        super().__init__(**kwargs)
        _set_probabilities(
            self,
            main_pick_threshold=main_pick_threshold,
            buffer_pick_threshold=buffer_pick_threshold,
        )

    def decide(self, obs: Observation, cell: Any = None) -> Decision:
        hmap, pred, d = self._pick_or_sep(obs)
        threshold = self.main_pick_threshold if obs.bin == "main" else self.buffer_pick_threshold
        if pred.picks(threshold) or self.must_pick:
            return self._grasp(obs, hmap, pred.pick if pred.pick.max() > 0 else pred.sep, d, "pick")
        return self._separate(obs, hmap, pred.sep, d)

    def _separate(
        self, obs: Observation, hmap: DepthFrame, sep: np.ndarray, d: Decision
    ) -> Decision:
        return self._grasp(obs, hmap, sep, d, "drop")


class PDPPolicy(PDPolicy):
    """Pick, drop into the buffer bin, pull there.

    A pull needs a part that one pull can free: where PickNet's decision head gives a
    liftable part less than :attr:`pull_min_liftable`, the buffer bin is dropped again
    (shaken, as pd does) instead. Measured on the empty task (seen shapes, seeds 0-4, 349
    pulls with the gate at 0.25): a pull took exactly one part out in 28 % of the attempts
    scored 0.25-0.3 and 55-66 % above; PullNet's own score told nothing (44-56 % in every
    quartile). With the gate at 0.35 pdp's success rose from 82.7 to 83.7 % on those seeds
    and from 81.2 to 83.1 % on seeds 5-9 (docs/picknet.md, "When to pull, again").
    """

    name = "pdp"
    pull_min_liftable = 0.35

    def __init__(self, pull_min_liftable: float | None = None, **kwargs: Any) -> None:
        super().__init__(**kwargs)
        _set_probabilities(self, pull_min_liftable=pull_min_liftable)
        from untwine.learn.infer import PullNetModel

        self.pullnet = PullNetModel(_weights(self.pullnet_path, "pullnet"))

    def _separate(
        self, obs: Observation, hmap: DepthFrame, sep: np.ndarray, d: Decision
    ) -> Decision:
        liftable = d.info.get("liftable")
        worth = liftable is None or liftable >= self.pull_min_liftable
        if obs.bin == "buffer" and worth and self._pull(obs, hmap, d):
            return d
        return self._grasp(obs, hmap, sep, d, "drop")

    def pull_decision(self, obs: Observation) -> Decision:
        """The buffer bin's pull on its own, whatever PickNet's maps say (pdp's slowest
        branch, for timing): PickNet, PullNet over eight rotations, FGE at the pull point."""
        hmap, _, d = self._pick_or_sep(obs)
        self._pull(obs, hmap, d)
        return d

    def _pull(self, obs: Observation, hmap: DepthFrame, d: Decision) -> bool:
        """Fill ``d`` with PullNet's pull; False when FGE finds no grasp at its point."""
        blocked = self.blocked(obs.bin, hmap)
        region = obs.roi if blocked is None else ~blocked & (True if obs.roi is None else obs.roi)
        choice = self.pullnet.choose(hmap, region)
        spot = np.zeros(hmap.shape, np.float32)
        r = max(2, int(round(0.004 / (hmap.pixel_size or 0.001))))
        cv2.circle(spot, (int(round(choice.u)), int(round(choice.v))), r, 1.0, -1)
        d.maps["pull"] = spot
        d.info.update(pull_index=choice.index, pull_score=choice.score)
        g, _ = grasp_on_affordance(hmap, spot, obs.roi, self.gripper, self.config, blocked)
        if g is None:
            return False
        p0 = np.asarray(hmap.grasp_to_world(g.u, g.v, g.height))
        p1 = np.asarray(
            hmap.grasp_to_world(g.u + choice.direction[0], g.v + choice.direction[1], g.height)
        )
        angle = math.atan2(p1[1] - p0[1], p1[0] - p0[0])
        d.grasp = g
        d.candidates = [g]
        d.action = Action.from_grasp(g, hmap, kind="pull", bin=obs.bin, pull_angle=angle)
        return True


class PDRecoveryPolicy(ForceRecovery, PDPolicy):
    """``pd`` weighing its picks: a load of several parts is dropped into the buffer bin
    instead of the goal bin (:class:`~untwine.policies.base.ForceRecovery`)."""

    name = "pd_r"


class PDPRecoveryPolicy(ForceRecovery, PDPPolicy):
    """``pdp`` weighing its picks: a load of several parts is dropped into the buffer bin
    instead of the goal bin (:class:`~untwine.policies.base.ForceRecovery`)."""

    name = "pdp_r"


HARNESS_74_WEIGHT = 0.111 * 9.81
"""N: the weight of the seen harness (``harness_74``, 111 g), the default load that force
recovery compares against."""


class ASPNetPolicy(Policy):
    """Chapter 4's policy (Ours-FM, ``asp_fm``): ASPNet scores every (grasp, action) pair of
    the FGE candidates; action-grasp inference picks the simplest action expected to
    succeed (:func:`untwine.learn.asp.action_grasp_inference`). Weights:
    ``aspnet.safetensors`` (``untwine train aspnet``)."""

    name = "asp_fm"
    weights_file = "aspnet"

    def __init__(
        self,
        aspnet: str | Path | None = None,
        config: FGEConfig | None = None,
        grasps: int = 10,
        p_thld: float = 0.5,
        **kwargs: Any,
    ) -> None:
        super().__init__(**kwargs)
        from untwine.learn.aspnet import load_aspnet

        _threads()
        if grasps < 1:
            raise UntwineError(f"the ASPNet policy needs at least 1 grasp candidate, not {grasps}")
        self.net, self.meta = load_aspnet(_weights(aspnet, "aspnet", self.weights_file))
        self.size = int(self.meta["size"])
        self.config = config or FGEConfig()
        self.n_grasps = grasps
        self.p_thld = p_thld

    def scores(self, hmap: DepthFrame, grasps: list[Grasp]) -> np.ndarray:
        """(G, 7) predicted success of each candidate with each action of table 4.1."""
        import torch

        from untwine.learn.asp_data import frame_uv
        from untwine.learn.aspnet import as_input
        from untwine.learn.samples import Framing

        framing = Framing.of(hmap.shape, self.size)
        x = as_input(framing.heights(hmap.data)[None])
        uv = torch.from_numpy(frame_uv(framing, np.array([[g.u, g.v] for g in grasps])))
        device = next(self.net.parameters()).device
        return self.net.pairs(x.to(device), uv.to(device)).cpu().numpy()

    def decide(self, obs: Observation, cell: Any = None) -> Decision:
        from untwine.learn.asp import action_grasp_inference
        from untwine.policies.harness import candidates

        hmap, grasps, actions, rank = candidates(
            obs, self.n_grasps, self.gripper, self.config, self.refine
        )
        d = Decision(candidates=grasps, height_map=hmap, roi=obs.roi, maps={"graspability": rank})
        if not grasps:
            return d
        p = self.scores(hmap, grasps)
        c = action_grasp_inference(p, np.array([g.score for g in grasps]), self.p_thld)
        d.grasp = grasps[c.grasp]
        d.action = dataclasses.replace(
            actions[c.grasp],
            kind=c.action,  # type: ignore[arg-type]
        )
        d.info.update(
            action=c.action,
            complexity=c.complexity,
            score=c.score,
            fallback=c.fallback,
            scores=np.round(p, 4).tolist(),
        )
        return d


class ASPInitialPolicy(ASPNetPolicy):
    """Ours-IM (``asp_im``): the initial model of active learning (round 0), weights
    ``aspnet_initial.safetensors``."""

    name = "asp_im"
    weights_file = "aspnet_initial"


class ASPRecoveryPolicy(ForceRecovery, ASPNetPolicy):
    """Ours-FM-R (``asp_fm_r``, thesis 4.4.4): ``asp_fm`` with force recovery: when the
    wrist still reads more than ``recover_weights`` harness weights after the lift
    (:func:`untwine.cell.needs_recovery`), the load goes back into the parts bin
    (:class:`~untwine.policies.base.ForceRecovery`; one harness weighs ``harness_74``'s
    111 g unless ``part_weight`` or a benchmark says otherwise)."""

    name = "asp_fm_r"
    default_part_weight = HARNESS_74_WEIGHT


class CircleAPolicy(ASPNetPolicy):
    """Circle-A (thesis 5.3.1): chapter 4's policy as chapter 5's baseline: ASPNet's
    lowest-complexity grasp with its circling (helix) action, no feedback."""

    name = "circle_a"


class OursAPolicy(LoopTuning, ASPNetPolicy):
    """Ours-A (thesis 5.3.1): ASPNet's lowest-complexity grasp as a closed-loop attempt
    (algorithm 3 in the cell), tuned online across the episode (algorithm 4)."""

    name = "ours_a"
