"""The parallel-jaw primitive: pick (to the goal bin), drop (to the buffer bin) and pull.

The approach above the pile is teleported and timed; the descent, closing,
(pull,) lift, carry and release are simulated. A pull drags the closed jaws
along the floor before lifting (stopped short of the wall).
"""

from __future__ import annotations

import math
from collections.abc import Callable
from typing import TYPE_CHECKING

import numpy as np

from untwine.cell import Action, needs_recovery
from untwine.sim.harness import HarnessSpec
from untwine.sim.primitives.motion import (
    Trace,
    Waypoint,
    approach_time,
    clip_to_workspace,
    engage_hold,
    engage_pinch,
    gripping,
    hold,
    landed,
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
from untwine.sim.world import BinSpec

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
    b = cfg.bin(a.bin)
    x, y, z_grasp, yaw, width, squeeze = descend(cell, a, trace)
    with gripping(cell):
        info = _grip_and_carry(cell, trace, a, x, y, z_grasp, yaw, width, squeeze, after_grasp)
    if harness_mode(cell):
        wait_landed(cell, trace, 1.0)
    else:
        landed(cell, trace)
    park_gripper(cell)
    dest = cfg.bin("buffer" if a.kind == "drop" else "goal")
    trace.modelled += approach_time(cfg, dest.center[0], dest.center[1], b.inner[2] + 0.08, 0.0)
    return info


RECOVERY_HOLD = 0.6
"""s a pick holds still at the top of its lift to weigh the load when its action asks for
force recovery and the cell has no ``lift_hold`` of its own: twelve readings of the 20 Hz
sensor, enough for its median of 11 (:func:`untwine.cell.sensor_fz`)."""


def descend(
    cell: SimCell, a: Action, trace: Trace
) -> tuple[float, float, float, float, float, float]:
    """The open jaws put above ``a`` (in free air, timed) and lowered to the grasp height
    (``a.z`` less the cell's ``extra_depth``, simulated); returns (x, y, z, yaw, opening,
    the finger target that closes them: beyond closed, so the force limit sets the grip)."""
    cfg = cell.cfg
    gm = cfg.gripper.model
    half_open = 0.5 * gm.max_opening
    width = gm.max_opening if a.width is None else min(max(a.width, 0.0), gm.max_opening)
    open_q = half_open - 0.5 * width
    z_grasp = max(a.z - cfg.gripper.extra_depth, 0.001)
    yaw = wrap_yaw(a.yaw)
    x, y, _ = clip_to_workspace(cfg, a.x, a.y, z_grasp)
    z_pre = min(max(z_grasp + 0.05, 0.07), cfg.bin(a.bin).inner[2] + 0.05)
    set_arm(cell, (x, y, z_pre, yaw), open_q)
    trace.modelled += approach_time(cfg, x, y, z_pre, yaw)
    descend_t = (z_pre - z_grasp) / 0.15
    run_segment(cell, trace, Waypoint(x, y, z_grasp, yaw, open_q, descend_t))
    return x, y, z_grasp, yaw, width, half_open + 0.02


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


HANG_MODE = 1.2024
"""The lowest pendulum mode of a chain of length L hanging from one end: omega = HANG_MODE *
sqrt(g / L) (the first zero of J0, 2.4048, halved)."""


def carry_time(cell: SimCell, distance: float) -> float:
    """How long a pick's carry over ``distance`` takes (a cosine velocity profile).

    Rigid parts: ``distance / speed``. With harnesses the load is a pendulum as long as the
    longest ``reach`` (period P); a cosine move that lasts 1.5 P leaves it at rest at the
    end (its acceleration has no component at the swing's frequency), and shorter hangs
    (higher frequencies) keep a small residual swing. Moved faster, a 1.2 m harness arrived
    over the goal swinging by ~0.2 m and was lowered onto the rim."""
    gr = cell.cfg.gripper
    t = distance / gr.speed + 0.05
    if harness_mode(cell):
        reach = [s.reach for s in cell.shapes if isinstance(s, HarnessSpec)]
        g = float(np.linalg.norm(cell.model.opt.gravity)) if cell.model is not None else 9.81
        period = 2.0 * math.pi / (HANG_MODE * math.sqrt(g / max(reach)))
        t = max(t, 1.5 * period)
    return t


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
    if gr.pinch:
        info["pinch_tied"] = engage_pinch(cell, held)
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
    if a.shake:
        shake_held(cell, trace, x, y, z_lift, yaw, squeeze, a.shake)
    info["lifted"] = bool(pinched_parts(cell))
    held = None
    hold_s = gr.lift_hold if gr.lift_hold > 0 or a.place_limit is None else RECOVERY_HOLD
    if hold_s > 0:
        n0 = len(trace.force)
        hold(cell, trace, hold_s)
        held = trace.force_array()[n0:]
        rows = held[len(held) // 2 :, 3]
        info["fz_lifted"] = float(rows.mean()) if len(rows) else float("nan")
    dest = cell.cfg.bin("buffer" if a.kind == "drop" else "goal")
    if a.place_limit is not None:  # force recovery (thesis 4.4.4), on the measured trace
        info["recovered"] = held is not None and needs_recovery(
            held[:, 0], held[:, 3], a.place_limit
        )
        if info["recovered"]:  # several parts hang on: not to the goal bin
            dest = cell.cfg.bin(a.recover_bin or a.bin)
    carry = math.hypot(dest.center[0] - x, dest.center[1] - y)
    info["closure_lifted"] = float(d.qpos[idx.finger_qpos[0]])
    run_segment(
        cell,
        trace,
        Waypoint(dest.center[0], dest.center[1], z_lift, yaw, squeeze, carry_time(cell, carry)),
    )
    if gr.carry_hold > 0:  # let a long hanging load stop swinging before it goes down
        hold(cell, trace, gr.carry_hold)
    z_open = z_lift
    cx, cy = dest.center
    if gr.release_clearance is not None:
        z_open = min(z_lift, dest.inner[2] + gr.release_clearance)
        fz = info.get("fz_lifted", 0.0)
        touch = None
        if harness_mode(cell) and fz > 0:  # stop when the load starts resting on the floor

            def touch() -> bool:
                return float(cell.wrench()[2]) < TOUCH_DOWN * fz

        lower = Waypoint(cx, cy, z_open, yaw, squeeze, (z_lift - z_open) / gr.vspeed)
        if run_segment(cell, trace, lower, until=touch):
            lay_down(cell, trace, dest, z_open, yaw, squeeze)
    info["pinch_slipped"] = [[round(t, 3), i] for t, i in cell.pinch_slipped]
    release_holds(cell)
    run_segment(cell, trace, Waypoint(*targets(cell)[:2], z_open, yaw, 0.0, 0.12))
    return info


SHAKE_AMPLITUDE = 0.03
"""m either side of the lift point along world x that a shake moves the load."""
SHAKE_HALF_PERIOD = 0.15
"""s for each sweep of a shake from one side to the other (a cosine profile: peak
acceleration about pi^2/2 * 2 A / T^2, 13 m/s^2 at 3 cm and 0.15 s)."""


def shake_held(
    cell: SimCell,
    trace: Trace,
    x: float,
    y: float,
    z: float,
    yaw: float,
    squeeze: float,
    cycles: int,
) -> None:
    """Shake the held load side to side ``cycles`` times at (x, y, z), then come back.

    A drop's fall parts loose tangles, but a pair threaded into each other (two coil
    springs) came down as it went up; shaken while it hangs, more of them part before the
    fall, and a pick or a pull shaken before the carry lets a dragged extra part fall back
    (measured on the empty task: docs/picknet.md, "A drop that shakes" and "Shaking what
    the policy doubts")."""
    for _ in range(cycles):
        for side in (1.0, -1.0):
            wp = Waypoint(x + side * SHAKE_AMPLITUDE, y, z, yaw, squeeze, SHAKE_HALF_PERIOD)
            run_segment(cell, trace, wp)
    run_segment(cell, trace, Waypoint(x, y, z, yaw, squeeze, 0.1))


TOUCH_DOWN = 0.75
"""A harness being lowered touches the floor when the wrist reads less than this share of
what hung at the top (the lowering's own deceleration takes up to ~9 %)."""
LAY_SPEED = 0.2
"""m/s, along the path and down at once while a harness is laid into the bin."""


def harness_mode(cell: SimCell) -> bool:
    """Whether picks treat their load as a hanging harness (see ``lift_height``)."""
    return cell.cfg.gripper.hang_clearance is not None and any(
        isinstance(s, HarnessSpec) for s in cell.shapes
    )


def lay_down(
    cell: SimCell, trace: Trace, dest: BinSpec, z_open: float, yaw: float, squeeze: float
) -> None:
    """Lay the rest of a hanging harness onto the floor of ``dest``: go down to ``z_open``
    while moving along an ellipse from the bin's centre, as fast along it as down, so that
    the cable lies along the path instead of buckling up into loops (lowered straight down,
    a 1.2 m harness stood in arches 30-40 cm tall that came to rest across the rims)."""
    gm = cell.cfg.gripper.model
    x0, y0, z0 = (float(v) for v in targets(cell)[:3])
    clear = 0.5 * gm.footprint + 0.03  # the jaws stay this far from the walls
    a = 0.5 * dest.inner[0] - clear - abs(x0 - dest.center[0])
    b = 0.5 * (0.5 * dest.inner[1] - clear - abs(y0 - dest.center[1]))
    if a <= 0.0 or b <= 0.0 or z0 <= z_open:
        return
    side = -1.0 if y0 <= dest.center[1] else 1.0  # the ellipse lies on the bin's far side
    length = z0 - z_open
    # path length of a step of the ellipse (x0 + a sin t, y0 + side * b (1 - cos t))
    n = max(8, int(length / 0.02))
    t = np.linspace(0.0, 2.0 * math.pi * 4, 4000)
    ds = np.hypot(a * np.cos(t), b * np.sin(t)) * (t[1] - t[0])
    s = np.concatenate([[0.0], np.cumsum(ds[:-1])])
    for k in range(1, n + 1):
        theta = float(np.interp(length * k / n, s, t))
        wp = Waypoint(
            x0 + a * math.sin(theta),
            y0 + side * b * (1.0 - math.cos(theta)),
            z0 - length * k / n,
            yaw,
            squeeze,
            length / n / LAY_SPEED,
        )
        run_segment(cell, trace, wp, smooth=False)
