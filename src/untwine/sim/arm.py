"""The harness cell's arms as data: joint limits, the main arm's wrist, the support arm,
forward kinematics and time-optimal joint-space trajectories under speed and acceleration
limits. Pure numpy (no MuJoCo): ``world.py`` builds the bodies from these numbers and the
primitives (:mod:`untwine.sim.primitives.joints`) follow the trajectories.

The main arm is a six-axis gantry: three prismatic axes ``arm_x``, ``arm_y``, ``arm_z``
carry the *wrist pivot*, ``pivot`` metres above the fingertips, and three revolute wrist
joints turn the hand about it: ``arm_j3`` (theta_3, about the carriage's x axis),
``arm_j4`` (theta_4, about the y axis that J3 has turned) and ``arm_yaw`` (theta_5, about
the tool axis). With J3 = J4 = 0 the fingertip centre is at the carriage's (x, y, z) and the
yaw turns the hand about the vertical, as in the rigid-part cell (which has no J3, J4).
Thesis 5.2.1: the swing drives the last three joints (theta_3, theta_4 whip the load,
theta_5 spins it).

The support arm is a simpler carriage (x, y, z slides and a yaw hinge about the vertical)
whose parallel gripper points sideways (its tool axis horizontal, along -x at yaw 0, its
jaws closing along y): it grasps a cable hanging below the main gripper.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np

from untwine.errors import UntwineError


@dataclass(frozen=True)
class JointLimit:
    """One joint's range (m or rad), its speed limit (m/s or rad/s) and its acceleration
    limit (m/s^2 or rad/s^2)."""

    name: str
    lower: float
    upper: float
    speed: float
    accel: float
    revolute: bool = True

    def __post_init__(self) -> None:
        if not (self.lower < self.upper and self.speed > 0 and self.accel > 0):
            raise UntwineError(
                f"joint {self.name}: need lower < upper and positive speed and acceleration "
                f"limits, got {self.lower}..{self.upper}, {self.speed}, {self.accel}"
            )

    def clip(self, q: float) -> float:
        return min(max(float(q), self.lower), self.upper)


def _wrist_limit(name: str) -> JointLimit:
    # +-115 degrees (a six-axis arm's wrist pitch reaches +-120), 180 deg/s, 12 rad/s^2
    return JointLimit(name, -2.0, 2.0, math.pi, 12.0)


@dataclass(frozen=True)
class WristSpec:
    """The main arm's J3 and J4 (and its yaw, J5, about the tool axis below them).

    ``pivot``: m from the fingertips up to the J3/J4 axes (a whip swings the load about
    it). Servo gains per wrist joint: ``kp`` N m/rad, ``damping`` N m s/rad, ``armature``
    kg m^2 (a geared joint's reflected inertia; about 77 rad/s, critically damped), and
    ``torque`` N m enough to overcome the damping at 6 rad/s. The yaw keeps the rigid
    cell's gains (``world.py``: kp 60, damping 4, armature 0.02). J3, J4 are stiff
    on purpose: with kp 300 and armature 0.05 the straight wrist gave a little to the load
    swinging below it, and the hooked pair of ``tests/test_harness.py`` came up together
    but lost the second harness on the way to the goal bin (F_z at the top 2.09 N instead
    of 2.26 N); with these gains it reaches the goal as without the wrist."""

    pivot: float = 0.12
    j3: JointLimit = field(default_factory=lambda: _wrist_limit("arm_j3"))
    j4: JointLimit = field(default_factory=lambda: _wrist_limit("arm_j4"))
    yaw: JointLimit = field(
        default_factory=lambda: JointLimit("arm_yaw", -2 * math.pi, 2 * math.pi, 2 * math.pi, 20.0)
    )
    kp: float = 3000.0
    damping: float = 80.0
    armature: float = 0.5
    torque: float = 500.0  # N m, servo torque limit

    def __post_init__(self) -> None:
        if not 0.07 <= self.pivot <= 0.5:
            raise UntwineError(
                f"wrist pivot {self.pivot} m must lie 0.07..0.5 m above the fingertips "
                "(above the palm, below the carriage)"
            )


MAIN_JOINTS = ("arm_x", "arm_y", "arm_z", "arm_j3", "arm_j4", "arm_yaw")
"""The main arm's joints in chain order: q = (x, y, z, theta_3, theta_4, theta_5)."""
SUPPORT_JOINTS = ("sup_x", "sup_y", "sup_z", "sup_yaw")


def main_arm_limits(
    workspace: Sequence[tuple[float, float]],
    wrist: WristSpec,
    speed: float,
    vspeed: float,
    accel: float = 2.0,
) -> tuple[JointLimit, ...]:
    """The main arm's six joint limits: the slides over ``workspace`` at ``speed``
    (horizontal) and ``vspeed`` (vertical) m/s, then the wrist's."""
    (x0, x1), (y0, y1), (z0, z1) = workspace
    return (
        JointLimit("arm_x", x0, x1, speed, accel, revolute=False),
        JointLimit("arm_y", y0, y1, speed, accel, revolute=False),
        JointLimit("arm_z", z0, z1, vspeed, accel, revolute=False),
        wrist.j3,
        wrist.j4,
        wrist.yaw,
    )


@dataclass(frozen=True)
class SupportSpec:
    """The support arm of the harness cell (thesis 5.2.1's left arm).

    ``park``: where its fingertip centre waits (x, y, z), outside the bins and the cameras'
    views, clear of any harness hanging from the main gripper over the bins; ``workspace``
    its slides' ranges; its gripper is the main gripper's geometry with ``grip_force`` N per
    finger."""

    park: tuple[float, float, float] = (0.66, 0.0, 0.40)
    workspace: tuple[tuple[float, float], tuple[float, float], tuple[float, float]] = (
        (-0.30, 0.75),
        (-0.70, 0.70),
        (0.10, 1.60),
    )
    speed: float = 0.5  # m/s, every slide
    accel: float = 2.0  # m/s^2
    yaw_speed: float = math.pi  # rad/s
    yaw_accel: float = 12.0
    grip_force: float = 10.0
    kp: float = 20000.0  # slides, N/m

    def limits(self) -> tuple[JointLimit, ...]:
        (x0, x1), (y0, y1), (z0, z1) = self.workspace
        return (
            JointLimit("sup_x", x0, x1, self.speed, self.accel, revolute=False),
            JointLimit("sup_y", y0, y1, self.speed, self.accel, revolute=False),
            JointLimit("sup_z", z0, z1, self.speed, self.accel, revolute=False),
            JointLimit("sup_yaw", -math.pi, math.pi, self.yaw_speed, self.yaw_accel),
        )


# ------------------------------------------------------------------ kinematics
def rot_x(a: float) -> np.ndarray:
    c, s = math.cos(a), math.sin(a)
    return np.array([[1.0, 0.0, 0.0], [0.0, c, -s], [0.0, s, c]])


def rot_y(a: float) -> np.ndarray:
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, 0.0, s], [0.0, 1.0, 0.0], [-s, 0.0, c]])


def rot_z(a: float) -> np.ndarray:
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])


def main_tool_pose(q: Sequence[float], pivot: float) -> tuple[np.ndarray, np.ndarray]:
    """Forward kinematics of the main arm: joint values (x, y, z, theta_3, theta_4,
    theta_5) to the tool pose: the fingertip centre (3,) and the hand's rotation (3, 3)
    (its z axis points from the fingertips up the tool axis, its x axis along the jaws'
    closing direction)."""
    x, y, z, t3, t4, t5 = (float(v) for v in q)
    R = rot_x(t3) @ rot_y(t4) @ rot_z(t5)
    up = np.array([0.0, 0.0, pivot])
    return np.array([x, y, z]) + up - R @ up, R


def main_carriage_for(tip: Sequence[float], t3: float, t4: float, pivot: float) -> np.ndarray:
    """Inverse of :func:`main_tool_pose` for the slides: the carriage (x, y, z) that puts
    the fingertip centre at ``tip`` with the wrist at (theta_3, theta_4)."""
    up = np.array([0.0, 0.0, pivot])
    R = rot_x(t3) @ rot_y(t4)
    return np.asarray(tip, dtype=np.float64) - up + R @ up


SUPPORT_TOOL = rot_z(0.0) @ rot_y(math.pi / 2) @ rot_z(math.pi / 2)
"""The support hand's rotation at yaw 0: its tool axis (hand -z) along world -x, its
closing axis (hand x) along world y, its pads' width (hand y) vertical."""


def support_tool_pose(q: Sequence[float]) -> tuple[np.ndarray, np.ndarray]:
    """Forward kinematics of the support arm: (x, y, z, yaw) to its fingertip centre and
    hand rotation (the yaw turns the hand about the vertical through the fingertips)."""
    x, y, z, yaw = (float(v) for v in q)
    return np.array([x, y, z]), rot_z(yaw) @ SUPPORT_TOOL


# ---------------------------------------------------------------- trajectories
@dataclass(frozen=True)
class JointMove:
    """A synchronised point-to-point move from ``q0`` to ``q1``: every joint follows one
    trapezoidal profile s(t) (accelerate at ``A``, cruise at ``V``, decelerate; a triangle
    when the move is too short to reach ``V``), so they start and stop together, at rest.
    ``V`` and ``A`` (1/s, 1/s^2 of s) are the largest the slowest joint allows."""

    q0: np.ndarray
    q1: np.ndarray
    V: float
    A: float
    duration: float

    def _s(self, t: np.ndarray) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """Normalised position, speed and acceleration of the profile at times ``t``."""
        t = np.clip(np.asarray(t, dtype=np.float64), 0.0, self.duration)
        if self.duration <= 0.0:
            z = np.zeros_like(t)
            return np.ones_like(t), z, z
        ta = self.V / self.A  # time to cruise speed (the triangle's peak: duration / 2)
        T = self.duration
        ta = min(ta, 0.5 * T)
        vp = self.A * ta
        acc = t < ta
        dec = t > T - ta
        s = np.where(
            acc,
            0.5 * self.A * t**2,
            np.where(dec, 1.0 - 0.5 * self.A * (T - t) ** 2, 0.5 * self.A * ta**2 + vp * (t - ta)),
        )
        v = np.where(acc, self.A * t, np.where(dec, self.A * (T - t), vp))
        a = np.where(acc, self.A, np.where(dec, -self.A, 0.0))
        return s, v, a

    def at(self, t: float | np.ndarray) -> np.ndarray:
        """Joint positions at ``t`` (s from the start): (n,) or (len(t), n)."""
        s, _, _ = self._s(np.atleast_1d(t))
        q = self.q0 + (self.q1 - self.q0) * s[:, None]
        return q[0] if np.ndim(t) == 0 else q

    def velocity(self, t: np.ndarray) -> np.ndarray:
        _, v, _ = self._s(np.atleast_1d(t))
        return (self.q1 - self.q0) * v[:, None]

    def acceleration(self, t: np.ndarray) -> np.ndarray:
        _, _, a = self._s(np.atleast_1d(t))
        return (self.q1 - self.q0) * a[:, None]


def plan_move(
    q0: Sequence[float],
    q1: Sequence[float],
    limits: Sequence[JointLimit],
    omega: float | None = None,
) -> JointMove:
    """The fastest synchronised trapezoidal move from ``q0`` to ``q1`` within each joint's
    speed and acceleration limits, with revolute joints also no faster than ``omega``
    rad/s (the swing's permitted joint speed). Targets outside a joint's range are an
    error (clip them first: :func:`clip_to_limits`)."""
    a = np.asarray(q0, dtype=np.float64)
    b = np.asarray(q1, dtype=np.float64)
    if a.shape != (len(limits),) or b.shape != a.shape:
        raise UntwineError(
            f"a move needs {len(limits)} joint values at each end, got {a.shape} and {b.shape}"
        )
    if omega is not None and not (math.isfinite(omega) and omega > 0):
        raise UntwineError(f"joint speed omega must be positive, got {omega}")
    for lim, v in zip(limits, b, strict=True):
        if not lim.lower - 1e-9 <= v <= lim.upper + 1e-9:
            raise UntwineError(
                f"joint {lim.name} target {v:.4g} outside its range "
                f"{lim.lower:.4g}..{lim.upper:.4g}"
            )
    dq = np.abs(b - a)
    V, A = math.inf, math.inf
    for lim, d in zip(limits, dq, strict=True):
        if d < 1e-12:
            continue
        vmax = lim.speed if omega is None or not lim.revolute else min(lim.speed, omega)
        V = min(V, vmax / d)
        A = min(A, lim.accel / d)
    if not math.isfinite(V):
        return JointMove(a, b, 1.0, 1.0, 0.0)
    if V * V / A >= 1.0:  # a triangle: never reaches V
        duration = 2.0 * math.sqrt(1.0 / A)
        V = math.sqrt(A)
    else:
        duration = 1.0 / V + V / A
    return JointMove(a, b, V, A, duration)


def clip_to_limits(q: Sequence[float], limits: Sequence[JointLimit]) -> np.ndarray:
    return np.array([lim.clip(v) for lim, v in zip(limits, q, strict=True)])


def swing_targets(
    q0: Sequence[float],
    theta: Sequence[float],
    n: int,
    limits: Sequence[JointLimit],
    bilateral: bool = False,
) -> list[np.ndarray]:
    """The waypoints of a swing (thesis 5.2.1) from the main arm's pose ``q0`` (six joint
    values): ``n`` times out to ``q0 + theta`` on the last three joints and back to ``q0``
    (two half swings each); ``bilateral`` goes out to ``q0 - theta`` too before returning.
    Targets beyond a joint's range stop at it."""
    if not isinstance(n, int | np.integer) or n < 1:
        raise UntwineError(f"a swing repeats a positive whole number of times, got {n}")
    th = np.asarray(theta, dtype=np.float64)
    if th.shape != (3,) or not np.all(np.isfinite(th)):
        raise UntwineError(f"swing angles are (theta_3, theta_4, theta_5) in rad, got {theta}")
    base = np.asarray(q0, dtype=np.float64)
    off = np.concatenate([np.zeros(3), th])
    out: list[np.ndarray] = []
    for _ in range(int(n)):
        out.append(clip_to_limits(base + off, limits))
        if bilateral:
            out.append(clip_to_limits(base - off, limits))
        out.append(base.copy())
    return out
