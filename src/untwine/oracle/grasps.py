"""Grasps planned on a part's known skeleton (the full-state supervisor's own grasps).

Pure geometry: the skeleton polyline in world coordinates, the gripper's
dimensions and the box of the bin the part lies in. The supervisor falls back
on these when FGE finds no grasp on its target (a part hidden under others,
or too steep for the jaws); physics tests use them as known-good grasps.
"""

from __future__ import annotations

import math

import numpy as np

from untwine.cell import Action, ActionKind
from untwine.errors import UntwineError
from untwine.vision.grasp import GripperModel


def hand_wall_clearance(
    gripper: GripperModel,
    bin_center: tuple[float, float],
    bin_inner: tuple[float, float, float],
    x: float,
    y: float,
    yaw: float,
    width: float,
) -> float:
    """Room (m) between the hand's footprint at (x, y, yaw), fingers open to ``width``, and
    the nearest wall of the bin (negative: the palm or a finger would be on the wall)."""
    gm = gripper
    along = max(0.5 * width + gm.finger_thickness, 0.5 * gm.footprint + 0.004)  # palm
    across = max(0.5 * gm.finger_width, 0.012)
    c, s = abs(math.cos(yaw)), abs(math.sin(yaw))
    hx, hy = along * c + across * s, along * s + across * c
    return min(
        0.5 * bin_inner[0] - abs(x - bin_center[0]) - hx,
        0.5 * bin_inner[1] - abs(y - bin_center[1]) - hy,
    )


def skeleton_grasp(
    skeleton: np.ndarray,
    closed: bool,
    radius: float,
    gripper: GripperModel,
    bin_center: tuple[float, float],
    bin_inner: tuple[float, float, float],
    kind: ActionKind = "pick",
) -> Action:
    """A grasp across the rod of a part from its skeleton ``(P, 3)`` in world coordinates.

    Candidates are the skeleton's segment midpoints; the jaws close across the
    local tangent. A candidate is refused when other stretches of the same
    part pass under either finger above the fingertips, or when the hand (open
    fingers and palm) would not clear the walls of the part's bin; among the
    rest the one nearest the part's centre in x-y (least torque in the grasp)
    wins, higher points and then more room to the walls breaking ties (on a
    ring every point is as near the centre). ``radius``: the rod's radius;
    ``closed``: the skeleton is a loop.
    """
    gm = gripper
    sk = np.asarray(skeleton, dtype=np.float64)
    seg = np.stack([sk[:-1], sk[1:]], axis=1)
    if closed:
        seg = np.vstack([seg, np.stack([sk[-1:], sk[:1]], axis=1)])
    mids = seg.mean(axis=1)
    centre = sk.mean(axis=0)
    r = radius
    width = 2 * r + 0.012
    dense = np.vstack([np.linspace(a, b, 6) for a, b in seg])
    best: tuple[float, Action] | None = None
    for k, p in enumerate(mids):
        t = seg[k, 1] - seg[k, 0]
        if math.hypot(t[0], t[1]) < 0.3 * np.linalg.norm(t):
            continue  # the rod runs steeply: no horizontal closing across it
        yaw = math.atan2(t[1], t[0]) + math.pi / 2
        c, s = math.cos(yaw), math.sin(yaw)
        rel = dense - p
        along = rel[:, 0] * c + rel[:, 1] * s
        across = -rel[:, 0] * s + rel[:, 1] * c
        tip = max(p[2] - 0.5 * r, 0.0015)
        under_finger = (
            (
                np.abs(np.abs(along) - 0.5 * width - 0.5 * gm.finger_thickness)
                < 0.5 * gm.finger_thickness + r
            )
            & (np.abs(across) < 0.5 * gm.finger_width + r)
            & (rel[:, 2] + p[2] + r > tip)
        )
        if under_finger.any():
            continue
        room = hand_wall_clearance(gm, bin_center, bin_inner, float(p[0]), float(p[1]), yaw, width)
        if room < 0.002:
            continue  # the palm or a finger would land on the wall
        score = -math.hypot(p[0] - centre[0], p[1] - centre[1]) + 0.2 * p[2] + 0.1 * min(room, 0.02)
        if best is None or score > best[0]:
            best = (score, Action(kind, float(p[0]), float(p[1]), float(tip), yaw=yaw, width=width))
    if best is None:
        raise UntwineError("no clear grasp across the part's skeleton")
    return best[1]
