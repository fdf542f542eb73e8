"""The ``oracle`` policies: the algorithmic supervisor acting on the simulator's full state.

Per attempt: RecogTangle on the skeletons of the parts in the observed bin
(:mod:`untwine.oracle.supervisor`) names the part(s) to lift or pull; the
grasp is the FGE detector's best grasp whose centre lies on that part's
pixels (``mask == part`` within the grasp region). The graspability maps are
computed once per attempt and restricted per candidate, so trying several
candidates costs only a peak search each.

Among liftable parts (rules a, b) the one with the best grasp wins; for rule
(d) and pulls the supervisor's order is kept and the first candidate with a
grasp wins. When no candidate has an FGE grasp (a part hidden under others,
or too steep for the jaws) the policy falls back to the cell's skeleton grasp
on the first candidate, and ``info['fallback']`` says so.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any

import cv2
import numpy as np

from untwine.cell import Action, ActionKind, AttemptRecord, Observation
from untwine.errors import UntwineError
from untwine.oracle.grasps import skeleton_grasp
from untwine.oracle.supervisor import Plan, SupervisorConfig, recog_tangle
from untwine.policies.base import BufferPolicy, Decision, Policy
from untwine.vision.fge import FGEConfig, GraspabilityMaps, graspability, grasps_from_maps
from untwine.vision.grasp import Grasp


def state_of(cell: Any, bin: str) -> tuple[list[np.ndarray], list[bool], list[int]]:
    """Skeletons, closed flags and the parts currently in ``bin`` of a simulated cell."""
    skeletons = cell.part_skeletons()
    closed = [bool(s.closed) for s in cell.shapes]
    active = [i for i, where in enumerate(cell.part_locations()) if where == bin]
    return skeletons, closed, active


def part_skeleton_grasp(cell: Any, part: int, kind: ActionKind = "pick") -> Action:
    """:func:`~untwine.oracle.grasps.skeleton_grasp` on part ``part`` of a simulated cell,
    in the bin it lies in (the main bin when it lies outside every bin)."""
    shape = cell.shapes[part]
    loc = cell.part_locations()[part]
    box = cell.cfg.bin(loc if loc != "outside" else "main")
    try:
        return skeleton_grasp(
            cell.part_skeletons()[part],
            bool(shape.closed),
            float(shape.radius),
            cell.cfg.gripper.model,
            box.center,
            box.inner,
            kind,
        )
    except UntwineError:
        raise UntwineError(f"no clear grasp across part {part} ({shape.name})") from None


def _work_mask(mask: np.ndarray, shape: tuple[int, int]) -> np.ndarray:
    if mask.shape == shape:
        return mask
    return cv2.resize(mask.astype(np.uint8), (shape[1], shape[0]), cv2.INTER_NEAREST) > 0


def clip_walls(hmap: Any, roi: np.ndarray) -> Any:
    """The height map with everything outside ``roi`` cut down to the pile's top.

    Walls stay obstacles (no fingertip level reaches the top of the pile), but
    they no longer stretch FGE's height sweep: with 22 cm walls in view its 24
    levels lie 9 mm apart and miss every fingertip height that closes on a
    part lying flat on the floor.
    """
    data = hmap.data
    inside = roi & np.isfinite(data)
    if not inside.any():
        return hmap
    top = float(np.nanmax(data[inside]))
    return hmap.replace(data=np.where(roi, data, np.minimum(data, top)).astype(np.float32))


def grasp_purity(
    grasp: Grasp, hmap: Any, mask: np.ndarray, part: int, gripper: Any, min_contact: float
) -> float:
    """Share of the material between the jaws (above the fingertips) that is ``part``.

    The jaws close on everything that rises above the fingertip level inside
    the closing rectangle; a grasp centred on the target but deep enough to
    reach a neighbour lifts the neighbour too (or instead).
    """
    ps = float(hmap.pixel_size)
    c, s = math.cos(grasp.yaw), math.sin(grasp.yaw)
    closing, jaw = np.array([c, -s]), np.array([s, c])
    half_t = 0.5 * grasp.width / ps
    half_s = 0.5 * gripper.finger_width / ps
    t = np.arange(-half_t, half_t + 0.5, 0.5)
    q = np.arange(-half_s, half_s + 0.5, 0.5)
    tt, qq = np.meshgrid(t, q)
    u = np.rint(grasp.u + tt * closing[0] + qq * jaw[0]).astype(int)
    v = np.rint(grasp.v + tt * closing[1] + qq * jaw[1]).astype(int)
    h, w = mask.shape
    inside = (u >= 0) & (u < w) & (v >= 0) & (v < h)
    u, v = u[inside], v[inside]
    data = np.nan_to_num(hmap.data[v, u], nan=0.0)
    above = data > grasp.height + min_contact
    if not above.any():
        return 0.0
    return float((mask[v[above], u[above]] == part).mean())


def part_grasps(
    maps: GraspabilityMaps,
    hmap: Any,
    scale: float,
    part_mask: np.ndarray,
    policy: Policy,
    config: FGEConfig,
) -> list[Grasp]:
    """FGE grasps whose centres lie on ``part_mask`` (input resolution, bool).

    The fingertips must close below the part's top: a grasp whose level is
    higher closes on something else (at the edge of the crop, a bin wall that
    the detector saw between the jaws with the outer finger beyond the image).
    """
    wm = _work_mask(part_mask, maps.score.shape)
    if not wm.any():
        return []
    top = float(maps.height[wm].max())
    ok = wm & (maps.level <= top - 0.5 * config.min_contact)
    score = np.where(ok, maps.ranking(config.prefer_high), 0.0).astype(np.float32)
    return grasps_from_maps(maps, hmap, scale, policy.gripper, config, score=score)


class OraclePolicy(Policy):
    """RecogTangle + pull planning on the simulator's skeletons, FGE grasp on the target."""

    name = "oracle"
    needs_state = True

    def __init__(
        self,
        config: SupervisorConfig | None = None,
        fge: FGEConfig | None = None,
        **kwargs: Any,
    ) -> None:
        super().__init__(**kwargs)
        self.config = config or SupervisorConfig()
        self.fge = fge or FGEConfig(top_k=8, min_score=0.1)
        self._fails: dict[int, int] = {}
        self._target: int | None = None

    def reset(self, seed: int | None = None) -> None:
        super().reset(seed)
        self._fails = {}
        self._target = None

    def observe_outcome(self, record: AttemptRecord) -> None:
        """Remember a target whose attempt took nothing out: try others (or another grasp) first."""
        if self._target is not None and record.kind and not record.moved:
            self._fails[self._target] = self._fails.get(self._target, 0) + 1
        self._target = None

    def decide(self, obs: Observation, cell: Any = None) -> Decision:
        if cell is None or obs.mask is None:
            raise UntwineError("the oracle policy needs the simulated cell and its part mask")
        skeletons, closed, active = state_of(cell, obs.bin)
        plan = recog_tangle(skeletons, closed, active, self.config)
        hmap = obs.height_map()
        d = Decision(height_map=hmap, roi=obs.roi, info={"plan": plan.to_dict()})
        if plan.kind == "none":
            return d
        roi = obs.roi if obs.roi is not None else np.ones(obs.mask.shape, bool)
        maps, scale, _ = graspability(clip_walls(hmap, roi), self.gripper, self.fge, roi)
        radii = {i: float(sh.radius) for i, sh in enumerate(cell.shapes)}
        chosen = self._choose(plan, maps, hmap, scale, obs.mask, roi, radii)
        if chosen is None:
            return self._fallback(d, plan, cell, obs)
        i, grasp = chosen
        part = plan.candidates[i]
        self._target = part
        d.grasp = grasp
        d.candidates = [grasp]
        d.maps = {"target": (obs.mask == part).astype(np.float32)}
        d.info.update(target=part, rule=plan.rule, kind=plan.kind)
        if plan.kind == "pull":
            d.info["pull_direction"] = list(plan.directions[i])
            d.action = Action.from_grasp(
                grasp,
                hmap,
                kind="pull",
                bin=obs.bin,
                pull_angle=plan.pull_angles[i],
                pull_distance=self.config.pull_distance,
            )
        else:
            d.action = Action.from_grasp(grasp, hmap, kind="pick", bin=obs.bin)
        return d

    def _choose(
        self,
        plan: Plan,
        maps: GraspabilityMaps,
        hmap: Any,
        scale: float,
        mask: np.ndarray,
        roi: np.ndarray,
        radii: dict[int, float],
    ) -> tuple[int, Grasp] | None:
        best: tuple[tuple[int, float], int, Grasp] | None = None
        # parts that failed before go last (stable: the supervisor's order otherwise)
        order = sorted(
            range(len(plan.candidates)), key=lambda i: self._fails.get(plan.candidates[i], 0)
        )
        for i in order:
            part = plan.candidates[i]
            grasps = part_grasps(maps, hmap, scale, (mask == part) & roi, self, self.fge)
            if not grasps:
                continue
            fails = self._fails.get(part, 0)
            ranked = self._rank(grasps, hmap, mask, part, radii.get(part, 0.003))
            g = ranked[fails % len(ranked)]  # after a failure, the next grasp on the part
            if plan.rule not in ("a", "b"):
                return i, g
            key = (-fails, g.score)
            if best is None or key > best[0]:
                best = (key, i, g)
        return None if best is None else (best[1], best[2])

    def _rank(
        self, grasps: list[Grasp], hmap: Any, mask: np.ndarray, part: int, radius: float
    ) -> list[Grasp]:
        """Grasps on the target, best first: clean (only the target between the jaws), narrow."""
        snug = 2 * radius + 2 * self.fge.width_margin

        def quality(g: Grasp) -> float:
            purity = grasp_purity(g, hmap, mask, part, self.gripper, self.fge.min_contact)
            excess = max(g.width - snug, 0.0)
            return g.score * purity**4 * max(1.0 - excess / 0.03, 0.2)

        return sorted(grasps, key=quality, reverse=True)

    def _fallback(self, d: Decision, plan: Plan, cell: Any, obs: Observation) -> Decision:
        order = sorted(
            range(len(plan.candidates)), key=lambda i: self._fails.get(plan.candidates[i], 0)
        )
        for i in order:
            part = plan.candidates[i]
            try:
                a = part_skeleton_grasp(cell, part, kind=plan.kind)  # type: ignore[arg-type]
            except UntwineError:
                continue
            if plan.kind == "pull":
                a = Action(
                    "pull",
                    a.x,
                    a.y,
                    a.z,
                    yaw=a.yaw,
                    width=a.width,
                    bin=obs.bin,
                    pull_angle=plan.pull_angles[i],
                    pull_distance=self.config.pull_distance,
                )
            else:
                a = Action("pick", a.x, a.y, a.z, yaw=a.yaw, width=a.width, bin=obs.bin)
            d.action = a
            d.maps = {"target": (obs.mask == part).astype(np.float32)}  # type: ignore[union-attr]
            d.info.update(target=part, rule=plan.rule, kind=plan.kind, fallback="skeleton")
            self._target = part
            return d
        d.info["fallback"] = "none"
        return d


class OraclePullPolicy(OraclePolicy):
    """Like ``oracle`` but rule (c) applies at any number of parts (rule (d) only as fallback).

    Not the thesis's rule set: with a single bin (no buffer bin to drop into)
    lifting the least-buried tangled part carries its neighbours along; a pull
    along a direction in which it is free separates it instead.
    """

    name = "oracle_pull"

    def __init__(self, config: SupervisorConfig | None = None, **kwargs: Any) -> None:
        super().__init__(config=config or SupervisorConfig(pull_below=10**6), **kwargs)


class OraclePDPPolicy(OraclePolicy, BufferPolicy):
    """The supervisor with pdp's actions: the upper bound of ``pd`` / ``pdp`` in this cell.

    Rules (a) / (b) pick; where rule (d) would lift the least buried of tangled parts
    the part is dropped into the buffer bin instead (in the buffer bin: dropped again),
    and after :data:`~untwine.policies.base.MAX_DROPS` drops in a row it is picked
    anyway. Rule (c) pulls when fewer than three tangled parts are left in a bin, as
    pdp pulls in the buffer bin (fig. 3.2). The bin order is pd's.
    """

    name = "oracle_pdp"

    def decide(self, obs: Observation, cell: Any = None) -> Decision:
        d = super().decide(obs, cell)
        a = d.action
        tangled = d.info.get("rule") == "d" and not self.must_pick
        if a is not None and a.kind == "pick" and tangled:
            d.action = dataclasses.replace(a, kind="drop")
            d.info["kind"] = "drop"
        return d

    def observe_outcome(self, record: AttemptRecord) -> None:
        OraclePolicy.observe_outcome(self, record)
        BufferPolicy.observe_outcome(self, record)
