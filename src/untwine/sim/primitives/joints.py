"""Joint-space motion of the harness cell's arms (:mod:`untwine.sim.arm`).

A move is planned by :func:`untwine.sim.arm.plan_move` (synchronised trapezoid, every
joint within its speed and acceleration limits, revolute joints also within a permitted
speed ``omega``) and followed by the position servos step by step, recording the main
wrist's wrench into the action's :class:`~untwine.sim.primitives.motion.Trace` as the
Cartesian segments of :mod:`~untwine.sim.primitives.motion` do. The generator enforces
the limits; the servos only follow.
"""

from __future__ import annotations

from collections.abc import Callable, Sequence
from typing import TYPE_CHECKING

import numpy as np

from untwine.errors import UntwineError
from untwine.sim.arm import JointLimit, JointMove, main_arm_limits, plan_move
from untwine.sim.primitives.motion import FT_DECIMATION, Trace, record

if TYPE_CHECKING:
    from untwine.sim.cell import SimCell


def main_limits(cell: SimCell) -> tuple[JointLimit, ...]:
    """The main arm's six joint limits (x, y, z, J3, J4, yaw); an error without a wrist."""
    gr = cell.cfg.gripper
    if gr.wrist is None:
        raise UntwineError("this cell's main arm has no wrist joints (harness cells only)")
    return main_arm_limits(gr.workspace, gr.wrist, gr.speed, gr.vspeed)


def main_targets(cell: SimCell) -> np.ndarray:
    """The main arm's joint targets in chain order (x, y, z, J3, J4, yaw)."""
    d, idx = cell.data, cell.idx
    assert d is not None and idx is not None
    return np.array([d.ctrl[a] for a in idx.main_act()])


def main_joints(cell: SimCell) -> np.ndarray:
    """The main arm's measured joint values in chain order."""
    d, idx = cell.data, cell.idx
    assert d is not None and idx is not None
    return d.qpos[idx.main_qpos()].copy()


def support_targets(cell: SimCell) -> np.ndarray:
    d, idx = cell.data, cell.idx
    assert d is not None and idx is not None and idx.support is not None
    return np.array([d.ctrl[a] for a in idx.support.act])


def run_move(
    cell: SimCell,
    trace: Trace,
    move: JointMove,
    acts: Sequence[int],
    fingers: tuple[Sequence[int], float] | None = None,
    until: Callable[[], bool] | None = None,
) -> bool:
    """Follow ``move`` on the actuators ``acts`` (``fingers``: actuators and a closure
    target held meanwhile). ``until`` is checked whenever the wrench is recorded; when it
    holds the move stops there (the targets stay where they were) and True is returned."""
    m, d = cell.model, cell.data
    assert m is not None and d is not None
    dt = float(m.opt.timestep)
    n = max(1, int(np.ceil(move.duration / dt)))
    qs = move.at(np.minimum(np.arange(1, n + 1) * dt, move.duration))
    if fingers is not None:
        for a in fingers[0]:
            d.ctrl[a] = fingers[1]
    for k in range(n):
        for a, v in zip(acts, qs[k], strict=True):
            d.ctrl[a] = v
        cell.step(1)
        if (k + 1) % FT_DECIMATION == 0:
            record(cell, trace)
            if until is not None and until():
                trace.modelled += (k + 1) * dt
                return True
    trace.modelled += move.duration
    return False


def move_main(
    cell: SimCell,
    trace: Trace,
    goal: Sequence[float],
    omega: float | None = None,
    until: Callable[[], bool] | None = None,
) -> JointMove:
    """Move the main arm from its current targets to joint values ``goal``; returns the
    move it followed."""
    assert cell.idx is not None
    mv = plan_move(main_targets(cell), goal, main_limits(cell), omega=omega)
    run_move(cell, trace, mv, cell.idx.main_act(), until=until)
    return mv


def move_support(
    cell: SimCell, trace: Trace, goal: Sequence[float], close: float | None = None
) -> JointMove:
    """Move the support arm from its targets to (x, y, z, yaw) ``goal`` (fingers held at
    ``close`` meanwhile, when given)."""
    idx, sup = cell.idx, cell.cfg.support
    assert idx is not None
    if idx.support is None or sup is None:
        raise UntwineError("this cell has no support arm (harness cells only)")
    mv = plan_move(support_targets(cell), goal, sup.limits())
    fingers = None if close is None else (idx.support.finger_act, close)
    run_move(cell, trace, mv, idx.support.act, fingers=fingers)
    return mv


def hold_still(cell: SimCell, trace: Trace, duration: float) -> None:
    """Keep every target for ``duration`` s, recording the wrench."""
    m = cell.model
    assert m is not None
    n = max(1, int(round(duration / float(m.opt.timestep))))
    for k in range(n):
        cell.step(1)
        if (k + 1) % FT_DECIMATION == 0:
            record(cell, trace)
    trace.modelled += duration
