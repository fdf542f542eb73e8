"""The helix and spin primitives of thesis ch. 4 and the seven actions of table 4.1.

Helix ``psi_H = (H, theta_H)``, ``H = (c_H, r_x, r_y, h_0, h)``: after the
grasp the gripper rises to ``h_0``, moves out to the ellipse of radii ``r_x``,
``r_y`` about ``c_H`` (in the direction of the grasp from ``c_H``), and
follows it for ``theta_H`` rad while rising; ``h`` is the rise over the
longest action's angle (``full_angle`` = two turns), so the pitch is the same
for every action. Spin ``psi_S = (c_S, theta_S)``: where the helix ended, the
gripper turns by ``theta_S`` about the vertical and back. Then the load is
lifted clear, carried to the goal bin and released, as a pick does.

The thesis's values (sec. 4.4.2, robot frame): ``c_H = (0.525, 0.065) m``
(the parts bin), ``r_x = 0.1 m``, ``r_y = 0.225 m``, ``h_0 = 0.32 m``,
``h = 0.14 m``. In the cell ``c_H`` is the main bin's centre and heights are
above its floor; ``h_0`` is 0.75 m there (``HelixSpec.h0`` says why).

``helix_path`` and ``spin_yaws`` are closed forms (tested against their
definitions); ``harness_action`` runs one of ``cell.HARNESS_ACTIONS``.
"""

from __future__ import annotations

import math
from typing import TYPE_CHECKING

import numpy as np

from untwine.cell import HARNESS_ACTIONS, Action
from untwine.sim.primitives import grasp
from untwine.sim.primitives.motion import Trace, Waypoint, run_segment, targets
from untwine.sim.world import HelixSpec

if TYPE_CHECKING:
    from untwine.sim.cell import SimCell


def start_angle(spec: HelixSpec, centre: tuple[float, float], x: float, y: float) -> float:
    """Ellipse angle in the direction of the grasp point (x, y) from the helix centre."""
    cx, cy = centre[0] + spec.c[0], centre[1] + spec.c[1]
    if math.hypot(x - cx, y - cy) < 1e-9:
        return 0.0
    return math.atan2((y - cy) / spec.r_y, (x - cx) / spec.r_x)


def helix_path(
    spec: HelixSpec, centre: tuple[float, float], phi0: float, theta: float, n: int
) -> np.ndarray:
    """(n + 1, 3) points of the helix from angle ``phi0`` over ``theta`` rad (closed form)."""
    cx, cy = centre[0] + spec.c[0], centre[1] + spec.c[1]
    phi = np.linspace(0.0, theta, n + 1)
    return np.stack(
        [
            cx + spec.r_x * np.cos(phi0 + phi),
            cy + spec.r_y * np.sin(phi0 + phi),
            spec.height(phi),
        ],
        axis=1,
    )


def spin_yaws(yaw0: float, theta_s: float, n: int) -> np.ndarray:
    """(2 n + 1,) yaw targets of a two-way spin: ``yaw0`` to ``yaw0 + theta_s`` and back."""
    out = yaw0 + theta_s * np.linspace(0.0, 1.0, n + 1)
    return np.concatenate([out, out[-2::-1]])


def helix_and_spin(
    cell: SimCell, trace: Trace, spec: HelixSpec, theta_h: float, theta_s: float
) -> dict:
    """From a closed grasp: rise to ``h0``, helix ``theta_h``, spin ``theta_s``."""
    b = cell.cfg.bin("main")
    x, y, z, yaw, close = (float(v) for v in targets(cell))
    gr = cell.cfg.gripper
    run_segment(cell, trace, Waypoint(x, y, spec.h0, yaw, close, abs(spec.h0 - z) / gr.vspeed))
    info: dict = {"theta_h": theta_h, "theta_s": theta_s}
    if theta_h > 0:
        phi0 = start_angle(spec, b.center, x, y)
        path = helix_path(spec, b.center, phi0, theta_h, max(8, int(theta_h / 0.05)))
        p0 = path[0]
        run_segment(
            cell,
            trace,
            Waypoint(p0[0], p0[1], p0[2], yaw, close, math.hypot(p0[0] - x, p0[1] - y) / 0.3),
        )
        for p, q in zip(path[:-1], path[1:], strict=True):
            run_segment(
                cell,
                trace,
                Waypoint(q[0], q[1], q[2], yaw, close, float(np.linalg.norm(q - p)) / spec.speed),
                smooth=False,
            )
        info["helix_end"] = [float(v) for v in path[-1]]
    if theta_s > 0:
        x, y, z, yaw, close = (float(v) for v in targets(cell))
        yaws = spin_yaws(yaw, theta_s, 8)
        dt = theta_s / 8 / spec.spin_speed
        for a in yaws[1:]:
            run_segment(cell, trace, Waypoint(x, y, z, float(a), close, dt), smooth=False)
    return info


def harness_action(cell: SimCell, a: Action, trace: Trace) -> dict:
    """One of the seven actions of table 4.1 at the grasp of ``a``, then to the goal bin."""
    spec = HARNESS_ACTIONS[a.kind]
    helix = cell.cfg.helix

    def after_grasp(cell: SimCell, trace: Trace) -> dict:
        return helix_and_spin(cell, trace, helix, spec.theta_h, spec.theta_s)

    return grasp.jaw_grasp(cell, a, trace, after_grasp=after_grasp)
