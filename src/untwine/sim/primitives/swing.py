"""The swing primitive of thesis 5.2.1: ``a = (theta, omega, n)`` in joint space.

From the main arm's current pose the last three joints turn together by ``theta =
(theta_3, theta_4, theta_5)`` and back, ``n`` times, every joint no faster than ``omega``
rad/s (and within its own speed and acceleration limits, :mod:`untwine.sim.arm`): theta_3,
theta_4 whip the hanging load about the wrist pivot, theta_5 spins it about the tool axis.
Each half swing is one synchronised trapezoidal move, at rest at both ends, so the load
is jerked at every turn. ``bilateral`` swings to ``-theta`` too before each return.

Initial values (5.3.1): theta = (pi/4, pi/3, pi/3), omega = pi/2 rad/s, n = 2
(:data:`THESIS_SWING`). Before transport algorithm 3 adds a two-way spin
``Swing((0, 0, theta5_hat), omega_hat, 2)`` (:func:`spin_swing`); the thesis gives no
values for theta5_hat and omega_hat: :data:`SPIN_HAT` takes the author's plugin spin of
+90 degrees and the swing's omega, turned both ways (``bilateral``), as "two-way" says.
The swing after a stop goes out and back: in the loop it shed the firm hook of
``scene.hook_pair`` at the first stop either way (docs/closed_loop.md); hung clear of
everything only the two-way swing did (tests/test_swing.py).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import TYPE_CHECKING

import numpy as np

from untwine.errors import UntwineError
from untwine.sim.arm import swing_targets
from untwine.sim.primitives.joints import main_joints, main_limits, main_targets, move_main
from untwine.sim.primitives.motion import Trace

if TYPE_CHECKING:
    from untwine.sim.cell import SimCell


@dataclass(frozen=True)
class Swing:
    """Swing parameters: joint offsets (rad), permitted joint speed (rad/s), repetitions."""

    theta: tuple[float, float, float] = (math.pi / 4, math.pi / 3, math.pi / 3)
    omega: float = math.pi / 2
    n: int = 2
    bilateral: bool = False

    def __post_init__(self) -> None:
        if len(self.theta) != 3 or not all(math.isfinite(float(t)) for t in self.theta):
            raise UntwineError(f"swing angles are three finite radians, got {self.theta}")
        if not (math.isfinite(self.omega) and self.omega > 0):
            raise UntwineError(f"swing speed omega must be positive, got {self.omega}")
        if not isinstance(self.n, int) or self.n < 1:
            raise UntwineError(f"a swing repeats a positive whole number of times, got {self.n}")


THESIS_SWING = Swing()
SPIN_HAT = Swing(theta=(0.0, 0.0, math.pi / 2), omega=math.pi / 2, n=2, bilateral=True)
"""The two-way spin before transport (algorithm 3, line 9): to +theta_5, to -theta_5 and
back (the author's plugin spins +90 then -60 degrees), twice."""


def swing(cell: SimCell, trace: Trace, spec: Swing = THESIS_SWING) -> dict:
    """Swing the main arm's wrist from its current targets and come back to them."""
    q0 = main_targets(cell)
    waypoints = swing_targets(q0, spec.theta, spec.n, main_limits(cell), spec.bilateral)
    t0 = trace.modelled
    for q in waypoints:
        move_main(cell, trace, q, omega=spec.omega)
    reached = main_joints(cell)
    return {
        "swing": {
            "theta": [float(t) for t in spec.theta],
            "omega": float(spec.omega),
            "n": int(spec.n),
            "bilateral": bool(spec.bilateral),
            "duration": float(trace.modelled - t0),
            "end_error": float(np.abs(reached - q0).max()),
        }
    }


def spin_swing(cell: SimCell, trace: Trace, spec: Swing = SPIN_HAT) -> dict:
    """The two-way spin ``Swing((0, 0, theta5_hat), omega_hat, 2)`` before transport."""
    if spec.theta[0] or spec.theta[1]:
        raise UntwineError("a spin swing turns theta_5 only: theta_3 = theta_4 = 0")
    return {"spin": swing(cell, trace, spec)["swing"]}
