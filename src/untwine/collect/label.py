"""Labelling one attempt of the supervisor (Algorithm 1, lines 7-13; thesis 3.4.2, fig. 3.7).

Every attempt that takes parts out of the main bin becomes samples in the
format of :mod:`untwine.learn.samples`:

* one part out after a pick -> a PickNet sample: PickMap = that part's mask,
  SepMap = 0;
* several parts out -> a PickNet sample: SepMap = the target's mask, PickMap = 0;
* one part out after a pull -> a PickNet sample (SepMap = the target's mask)
  and a PullNet sample: the height map rotated so that the pull points right
  (+u) and a 2-D Gaussian at the pull point;
* nothing out -> no sample.

Every PickNet sample also carries *scene labels* (``pick_scene``), dense maps
of the whole bin from the supervisor's full state rather than from the one
attempt: when RecogTangle finds liftable parts (rules a, b), PickMap = the
masks of all of them (less the target when its lift brought others out) and
SepMap = 0; when every part is tangled (rules c, d), SepMap = the masks of the
least buried parts (fewest ``-1`` crossings, the ones a drop or pull should
take) and PickMap = 0. One attempt thus teaches every part in view, and the
maps carry the scene's pick-or-separate label pd / pdp need: PickMap is
non-empty exactly when there is a part to pick (the target of PickNet's
decision head; older weights compare the two maps' maxima).

Samples hold the height map of the bin crop the policy saw (metres above the
floor, float32, missing pixels as 0) framed to ``size x size``
(:class:`~untwine.learn.samples.Framing`), with its pixel size; masks are
uint8 0/1, PullMaps float16.
"""

from __future__ import annotations

import math
from typing import Any

import cv2
import numpy as np

from untwine.learn.samples import LABELS, Framing, empty_rows, stack_rows

PICK, SEP = 0, 1
"""``pick_label`` values (:data:`untwine.learn.samples.PICK_LABELS`)."""


def image_direction(hmap: Any, u: float, v: float, angle: float) -> tuple[float, float]:
    """The unit pixel direction (du, dv) of the world direction ``angle`` (radians from +x)."""
    h = 0.0
    p0 = np.asarray(hmap.grasp_to_world(u, v, h), np.float64)[:2]
    pu = np.asarray(hmap.grasp_to_world(u + 1.0, v, h), np.float64)[:2] - p0
    pv = np.asarray(hmap.grasp_to_world(u, v + 1.0, h), np.float64)[:2] - p0
    jac = np.stack([pu, pv], axis=1)  # world delta = jac @ pixel delta
    d = np.linalg.solve(jac, np.array([math.cos(angle), math.sin(angle)]))
    return tuple((d / np.linalg.norm(d)).tolist())  # type: ignore[return-value]


def rotation_to_right(direction: tuple[float, float], size: int) -> np.ndarray:
    """The 2x3 affine map of sample pixels that turns ``direction`` to +u about the centre."""
    c, s = direction
    rot = np.array([[c, s], [-s, c]], dtype=np.float64)
    centre = np.array([(size - 1) / 2.0, (size - 1) / 2.0])
    return np.hstack([rot, (centre - rot @ centre)[:, None]])


def gaussian_map(size: int, u: float, v: float, sigma_px: float) -> np.ndarray:
    """A 2-D Gaussian with peak 1 at pixel (u, v), float16."""
    x = np.arange(size, dtype=np.float32)
    gx = np.exp(-0.5 * ((x - u) / sigma_px) ** 2)
    gy = np.exp(-0.5 * ((x - v) / sigma_px) ** 2)
    return np.outer(gy, gx).astype(np.float16)


class Samples:
    """The samples of one episode as they are labelled, in the shard format."""

    def __init__(self, size: int) -> None:
        self.size = size
        self.rows = empty_rows()

    def arrays(self) -> dict[str, np.ndarray]:
        return stack_rows(self.rows, self.size)

    def counts(self) -> dict[str, int]:
        labels = self.rows["pick_label"]
        return {
            "pick": int(sum(1 for x in labels if x == PICK)),
            "sep": int(sum(1 for x in labels if x == SEP)),
            "pull": len(self.rows["pull_depth"]),
        }


def _target_of(decision: Any, obs: Any) -> int:
    t = decision.info.get("target")
    if t is not None:
        return int(t)
    g = decision.grasp
    if g is not None and obs.mask is not None:
        v = min(max(int(round(g.v)), 0), obs.mask.shape[0] - 1)
        u = min(max(int(round(g.u)), 0), obs.mask.shape[1] - 1)
        return int(obs.mask[v, u])
    return -1


def scene_parts(plan: dict[str, Any] | None, target: int, moved: list[int]) -> tuple[list, list]:
    """The parts of the scene labels: (PickMap parts, SepMap parts) of one observed bin.

    ``plan`` is the supervisor's plan (:meth:`Plan.to_dict`); without one there
    are no scene labels. A liftable target whose lift brought others out was not
    free after all (the projection missed a hook): it leaves PickMap.
    """
    if not plan or plan.get("rule") is None or not plan.get("candidates"):
        return [], []
    cands = [int(c) for c in plan["candidates"]]
    if plan["rule"] in ("a", "b"):
        return [c for c in cands if not (c == target and len(moved) > 1)], []
    minus = {int(k): int(v) for k, v in (plan.get("vertical") or {}).get("minus", {}).items()}
    least = min(minus.get(c, 0) for c in cands)
    return [], [c for c in cands if minus.get(c, 0) == least]


def label_attempt(
    samples: Samples,
    sigma: float,
    index: int,
    obs: Any,
    decision: Any,
    action: Any,
    moved: list[int],
) -> list[str]:
    """Add the samples of one attempt (Algorithm 1, lines 7-13); returns their labels."""
    if not moved or obs.mask is None or decision.height_map is None:
        return []
    hmap = decision.height_map
    framing = Framing.of(hmap.shape, samples.size)
    depth = framing.heights(hmap.data)
    ps = float(hmap.pixel_size) / framing.scale
    target = _target_of(decision, obs)
    labels: list[str] = []
    zero = np.zeros((samples.size, samples.size), np.uint8)
    if len(moved) == 1 and action.kind == "pick":
        part, label = int(moved[0]), PICK
        maps = np.stack([framing.mask(obs.mask == part), zero])
    else:
        part, label = target, SEP
        maps = np.stack([zero, framing.mask(obs.mask == part)])
    rows = samples.rows
    rows["pick_depth"].append(depth)
    rows["pick_maps"].append(maps)
    pick_parts, sep_parts = scene_parts(decision.info.get("plan"), target, moved)
    rows["pick_scene"].append(
        np.stack(
            [
                framing.mask(np.isin(obs.mask, pick_parts)),
                framing.mask(np.isin(obs.mask, sep_parts)),
            ]
        )
    )
    rows["pick_pixel_size"].append(ps)
    rows["pick_attempt"].append(index)
    rows["pick_part"].append(part)
    rows["pick_label"].append(label)
    rows["pick_n_out"].append(len(moved))
    labels.append(LABELS[label])
    if len(moved) == 1 and action.kind == "pull" and decision.grasp is not None:
        g = decision.grasp
        du, dv = image_direction(hmap, g.u, g.v, action.pull_angle)
        m = rotation_to_right((du, dv), samples.size)
        rotated = cv2.warpAffine(
            depth, m, (samples.size, samples.size), flags=cv2.INTER_LINEAR, borderValue=0.0
        )
        pu, pv = framing.point(g.u, g.v)
        ru, rv = m @ np.array([pu, pv, 1.0])
        rows["pull_depth"].append(rotated.astype(np.float32))
        rows["pull_map"].append(gaussian_map(samples.size, float(ru), float(rv), sigma / ps))
        rows["pull_point"].append((float(ru), float(rv)))
        rows["pull_angle"].append(float(action.pull_angle))
        rows["pull_image_angle"].append(math.atan2(-dv, du))
        rows["pull_pixel_size"].append(ps)
        rows["pull_attempt"].append(index)
        rows["pull_part"].append(target)
        labels.append("pull")
    return labels
