"""The parallel-jaw primitive: pick (to the goal bin), drop (to the buffer bin) and pull.

The approach above the pile is teleported and timed; the descent, closing,
(pull,) lift, carry and release are simulated. A pull drags the closed jaws
along the floor before lifting (stopped short of the wall).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import TYPE_CHECKING

from untwine.cell import Action, needs_recovery
from untwine.sim.harness import HarnessSpec
from untwine.sim.primitives.motion import (
    Trace,
    Waypoint,
    approach_time,
    clip_to_workspace,
    engage_hold,
    gripping,
    hold,
    park_gripper,
    pinched_parts,
    pull_limit,
    release_holds,
    run_segment,
    set_arm,
    targets,
    wait_landed,
    wrap_yaw,
)

if TYPE_CHECKING:
    from untwine.sim.cell import SimCell


AfterGrasp = Callable[["SimCell", Trace], dict]
"""A motion run with the jaws closed before the lift (the helix and spin of the harness
actions); what it returns joins ``Outcome.info``."""


def jaw_grasp(
    cell: SimCell, a: Action, trace: Trace, after_grasp: AfterGrasp | None = None
) -> dict:
    """Grasp at ``a`` with the jaws and carry what they hold to the goal (or buffer) bin."""
    cfg = cell.cfg
    gm = cfg.gripper.model
    b = cfg.bin(a.bin)
    half_open = 0.5 * gm.max_opening
    width = gm.max_opening if a.width is None else min(max(a.width, 0.0), gm.max_opening)
    open_q = half_open - 0.5 * width
    z_grasp = max(a.z - cfg.gripper.extra_depth, 0.001)
    yaw = wrap_yaw(a.yaw)
    x, y, _ = clip_to_workspace(cfg, a.x, a.y, z_grasp)
    rim = b.inner[2]
    z_pre = min(max(z_grasp + 0.05, 0.07), rim + 0.05)
    # approach in free air (not simulated, timed)
    set_arm(cell, (x, y, z_pre, yaw), open_q)
    trace.modelled += approach_time(cfg, x, y, z_pre, yaw)
    descend_t = (z_pre - z_grasp) / 0.15
    run_segment(cell, trace, Waypoint(x, y, z_grasp, yaw, open_q, descend_t))
    squeeze = half_open + 0.02  # beyond closed: the force limit sets the grip
    with gripping(cell):
        info = _grip_and_carry(cell, trace, a, x, y, z_grasp, yaw, width, squeeze, after_grasp)
    wait_landed(cell, trace, 1.0)
    park_gripper(cell)
    dest = cfg.bin("buffer" if a.kind == "drop" else "goal")
    trace.modelled += approach_time(cfg, dest.center[0], dest.center[1], b.inner[2] + 0.08, 0.0)
    return info


def lift_height(cell: SimCell, rim: float) -> float:
    """Where a pick lifts to: ``lift_clearance`` above the rim, and with harnesses high
    enough that the longest one hangs free above the rims however it is held
    (``HarnessSpec.reach`` plus ``hang_clearance``); the workspace caps it."""
    gr = cell.cfg.gripper
    z = rim + gr.lift_clearance
    reach = [s.reach for s in cell.shapes if isinstance(s, HarnessSpec)]
    if reach and gr.hang_clearance is not None:
        z = max(z, rim + max(reach) + gr.hang_clearance)
    return min(z, gr.workspace[2][1])


def _grip_and_carry(
    cell: SimCell,
    trace: Trace,
    a: Action,
    x: float,
    y: float,
    z_grasp: float,
    yaw: float,
    width: float,
    squeeze: float,
    after_grasp: AfterGrasp | None = None,
) -> dict:
    """Close, (pull,) (``after_grasp``,) lift, carry to the goal or buffer bin and open."""
    d, idx = cell.data, cell.idx
    assert d is not None and idx is not None
    gr = cell.cfg.gripper
    b = cell.cfg.bin(a.bin)
    rim = b.inner[2]
    run_segment(cell, trace, Waypoint(x, y, z_grasp, yaw, squeeze, gr.close_time))
    hold(cell, trace, 0.08)
    info: dict = {"grasp": [x, y, z_grasp, yaw], "width": width}
    held = pinched_parts(cell)
    info["pinched"] = held
    if gr.hold_assist:
        for i in held:
            engage_hold(cell, i)
    if a.kind == "pull":
        ang = a.pull_angle
        dx, dy = math.cos(ang), math.sin(ang)
        dist = pull_limit(cell.cfg, b, x, y, yaw, dx, dy, a.pull_distance)
        info["pull_distance"] = dist
        pull_t = max(dist / 0.06, 8 * 0.2 / 1.5)
        run_segment(
            cell,
            trace,
            Waypoint(x + dx * dist, y + dy * dist, z_grasp + 0.002, yaw, squeeze, pull_t),
            wiggle=(0.1, 8),
        )
        x, y = x + dx * dist, y + dy * dist
        z_grasp += 0.002
    if after_grasp is not None:
        info.update(after_grasp(cell, trace))
        x, y, z_grasp, yaw = (float(v) for v in targets(cell)[:4])
    z_lift = lift_height(cell, rim)
    run_segment(
        cell, trace, Waypoint(x, y, z_lift, yaw, squeeze, abs(z_lift - z_grasp) / gr.vspeed)
    )
    held_fz = None
    if gr.lift_hold > 0:
        n0 = len(trace.force)
        hold(cell, trace, gr.lift_hold)
        held_fz = trace.force_array()[n0:, 3]
        rows = held_fz[len(held_fz) // 2 :]
        info["fz_lifted"] = float(rows.mean()) if len(rows) else float("nan")
    dest = cell.cfg.bin("buffer" if a.kind == "drop" else "goal")
    if a.place_limit is not None:  # force recovery (thesis 4.4.4), on the measured trace
        info["recovered"] = held_fz is not None and needs_recovery(held_fz, a.place_limit)
        if info["recovered"]:
            dest = b  # several harnesses hang on: back into the bin they came from
    carry = math.hypot(dest.center[0] - x, dest.center[1] - y)
    info["closure_lifted"] = float(d.qpos[idx.finger_qpos[0]])
    run_segment(
        cell,
        trace,
        Waypoint(dest.center[0], dest.center[1], z_lift, yaw, squeeze, carry / gr.speed + 0.05),
    )
    if gr.carry_hold > 0:  # let a long hanging load stop swinging before it goes down
        hold(cell, trace, gr.carry_hold)
    z_open = z_lift
    if gr.release_clearance is not None:
        z_open = min(z_lift, dest.inner[2] + gr.release_clearance)
        run_segment(
            cell,
            trace,
            Waypoint(
                dest.center[0], dest.center[1], z_open, yaw, squeeze, (z_lift - z_open) / gr.vspeed
            ),
        )
    release_holds(cell)
    run_segment(cell, trace, Waypoint(dest.center[0], dest.center[1], z_open, yaw, 0.0, 0.12))
    return info
