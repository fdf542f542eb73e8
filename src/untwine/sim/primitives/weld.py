"""The weld lift: pick the part under a grasp directly, without the gripper.

The part the jaws would close on (found by vertical rays) is welded to the
mocap ``lifter``, raised above the rim, carried to the goal bin and let go
(the thesis's simulated picking, for benchmarks; the simulator only). The
ray queries are also useful on their own (``part_under``, ``part_between_jaws``).
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import mujoco
import numpy as np

from untwine.cell import Action
from untwine.errors import UntwineError
from untwine.sim.primitives.motion import FT_DECIMATION, Trace, approach_time, landed, record
from untwine.sim.world import PART_GROUP

if TYPE_CHECKING:
    from untwine.sim.cell import SimCell


def part_under(
    cell: SimCell, x: float, y: float, forward: bool = True
) -> tuple[int, np.ndarray] | None:
    """The part hit by a vertical ray down through (x, y), and the hit point."""
    m, d, idx = cell.model, cell.data, cell.idx
    assert m is not None and d is not None and idx is not None
    if forward:
        mujoco.mj_forward(m, d)
    groups = np.zeros(6, dtype=np.uint8)
    groups[PART_GROUP] = 1
    gid = np.array([-1], dtype=np.int32)
    top = 0.6
    dist = mujoco.mj_ray(
        m, d, np.array([x, y, top]), np.array([0.0, 0.0, -1.0]), groups, 0, -1, gid
    )
    if dist < 0 or gid[0] < 0 or idx.geom_part[gid[0]] < 0:
        return None
    return int(idx.geom_part[gid[0]]), np.array([x, y, top - dist])


def part_between_jaws(
    cell: SimCell,
    x: float,
    y: float,
    yaw: float,
    width: float | None = None,
    z: float | None = None,
    step: float = 0.0005,
) -> tuple[int, np.ndarray] | None:
    """The part a parallel-jaw grasp at (x, y, yaw) would close on, and the point hit.

    Vertical rays over the band the closing jaws sweep (``width`` along the
    closing direction, the finger width across it), from the centre
    outwards. With a fingertip height ``z``, parts whose top there is above
    the fingertips come first (those are what the jaws close on); then, or
    without ``z``, the hit nearest the centre.
    """
    mujoco.mj_forward(cell.model, cell.data)
    gm = cell.cfg.gripper.model
    half = 0.5 * (gm.max_opening if width is None else min(max(width, 0.0), gm.max_opening))
    c, s = math.cos(yaw), math.sin(yaw)
    along = sorted(np.arange(-half, half + 1e-9, step), key=abs)
    across = (
        0.0,
        0.25 * gm.finger_width,
        -0.25 * gm.finger_width,
        0.5 * gm.finger_width,
        -0.5 * gm.finger_width,
    )
    fallback = None
    for t in along:
        for w in across:
            hit = part_under(cell, x + t * c - w * s, y + t * s + w * c, forward=False)
            if hit is None:
                continue
            if z is None or hit[1][2] > z:
                return hit
            if fallback is None:
                fallback = hit
    return fallback


def weld_lift(cell: SimCell, a: Action, trace: Trace) -> dict:
    """Weld the part between the jaws of ``a`` to the lifter and carry it to the goal bin."""
    m, d, idx = cell.model, cell.data, cell.idx
    assert m is not None and d is not None and idx is not None
    gr = cell.cfg.gripper
    b = cell.cfg.bin(a.bin)
    hit = part_between_jaws(cell, a.x, a.y, a.yaw, a.width, z=a.z)
    trace.modelled += approach_time(cell.cfg, a.x, a.y, a.z, 0.0)
    if hit is None:
        trace.modelled += 0.5
        return {"weld_part": None}
    part, p = hit
    if idx.welds[part] < 0:
        raise UntwineError("the weld lift takes rigid parts only; lift a harness with the jaws")
    body = idx.part_bodies[part]
    eq = idx.welds[part]
    # the lifter takes the part's pose: weld with zero anchor and identity relative pose
    d.mocap_pos[idx.lifter_mocap] = d.xpos[body]
    d.mocap_quat[idx.lifter_mocap] = d.xquat[body]
    m.eq_data[eq, :] = 0.0
    m.eq_data[eq, 6] = 1.0
    m.eq_data[eq, 10] = 1.0
    d.eq_active[eq] = 1
    start = d.mocap_pos[idx.lifter_mocap].copy()
    z_lift = b.inner[2] + 0.08
    dz = z_lift - float(p[2])
    _run_mocap(cell, trace, start, start + np.array([0, 0, dz]), dz / gr.vspeed)
    dest = cell.cfg.bin("goal")
    cur = d.mocap_pos[idx.lifter_mocap].copy()
    off = np.array([dest.center[0] - p[0], dest.center[1] - p[1], 0.0])
    _run_mocap(cell, trace, cur, cur + off, math.hypot(off[0], off[1]) / gr.speed + 0.05)
    d.eq_active[eq] = 0
    landed(cell, trace)  # the weld lift takes rigid parts only
    d.mocap_pos[idx.lifter_mocap] = (0.0, 0.0, 1.5)
    return {"weld_part": part, "weld_point": [float(v) for v in p]}


def _run_mocap(
    cell: SimCell, trace: Trace, p0: np.ndarray, p1: np.ndarray, duration: float
) -> None:
    """Move the lifter from ``p0`` to ``p1`` over ``duration`` (cosine profile)."""
    m, d, idx = cell.model, cell.data, cell.idx
    assert m is not None and d is not None and idx is not None
    n = max(1, int(round(duration / m.opt.timestep)))
    trace.modelled += duration
    for k in range(1, n + 1):
        s = 0.5 - 0.5 * math.cos(math.pi * k / n)
        d.mocap_pos[idx.lifter_mocap] = p0 + (p1 - p0) * s
        cell.step(1)
        if k % FT_DECIMATION == 0:
            record(cell, trace)
