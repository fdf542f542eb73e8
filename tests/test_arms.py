"""The harness cell's arms: the main arm's wrist (J3, J4, yaw), the support arm, their
forward kinematics against MuJoCo, and the limited joint-space trajectories."""

from __future__ import annotations

import math

import mujoco
import numpy as np
import pytest

from untwine.errors import UntwineError
from untwine.sim import arm
from untwine.sim.cell import SimCell
from untwine.sim.world import CellConfig


@pytest.fixture(scope="module")
def cell() -> SimCell:
    c = SimCell()
    c.reset_empty(["harness_45:1"])
    return c


def _site(c: SimCell, name: str) -> int:
    return int(mujoco.mj_name2id(c.model, mujoco.mjtObj.mjOBJ_SITE, name))


def test_main_arm_forward_kinematics_matches_mujoco(cell: SimCell) -> None:
    """For random joint values in range, ``main_tool_pose`` gives MuJoCo's tool site pose
    (fingertip centre, hand rotation) to 1e-9."""
    m, d, idx = cell.model, cell.data, cell.idx
    limits = cell_limits(cell)
    lo = np.array([lim.lower for lim in limits])
    hi = np.array([lim.upper for lim in limits])
    rng = np.random.default_rng(3)
    tool = _site(cell, "tool")
    state = d.qpos.copy()
    try:
        for _ in range(50):
            q = rng.uniform(lo, hi)
            d.qpos[idx.main_qpos()] = q
            mujoco.mj_kinematics(m, d)
            p, R = arm.main_tool_pose(q, cell.cfg.gripper.wrist.pivot)
            assert np.abs(p - d.site_xpos[tool]).max() < 1e-9
            assert np.abs(R - d.site_xmat[tool].reshape(3, 3)).max() < 1e-9
            # and the carriage that puts the tip there
            c = arm.main_carriage_for(p, q[3], q[4], cell.cfg.gripper.wrist.pivot)
            assert np.abs(c - q[:3]).max() < 1e-9
    finally:
        d.qpos[:] = state
        mujoco.mj_forward(m, d)


def test_support_arm_forward_kinematics_matches_mujoco(cell: SimCell) -> None:
    m, d, idx = cell.model, cell.data, cell.idx
    s = idx.support
    assert s is not None
    limits = cell.cfg.support.limits()
    rng = np.random.default_rng(4)
    tool = _site(cell, "sup_tool")
    state = d.qpos.copy()
    try:
        for _ in range(30):
            q = rng.uniform([lim.lower for lim in limits], [lim.upper for lim in limits])
            d.qpos[s.qpos] = q
            mujoco.mj_kinematics(m, d)
            p, R = arm.support_tool_pose(q)
            assert np.abs(p - d.site_xpos[tool]).max() < 1e-9
            assert np.abs(R - d.site_xmat[tool].reshape(3, 3)).max() < 1e-9
        # the support hand points sideways: tool axis (hand -z) along -x, jaws close along y
        _, R = arm.support_tool_pose((0.0, 0.0, 0.5, 0.0))
        assert np.allclose(-R[:, 2], [-1, 0, 0]) and np.allclose(np.abs(R[:, 0]), [0, 1, 0])
    finally:
        d.qpos[:] = state
        mujoco.mj_forward(m, d)


def cell_limits(cell: SimCell) -> tuple[arm.JointLimit, ...]:
    gr = cell.cfg.gripper
    return arm.main_arm_limits(gr.workspace, gr.wrist, gr.speed, gr.vspeed)


def test_at_zero_the_fingertips_are_at_the_carriage_and_the_support_is_parked() -> None:
    c = SimCell()
    c.reset_empty(["harness_45:1"])
    mujoco.mj_forward(c.model, c.data)
    q = c.data.qpos[c.idx.main_qpos()]
    assert np.allclose(q[3:5], 0.0)
    assert np.allclose(c.data.site_xpos[_site(c, "tool")], q[:3])
    sup = c.cfg.support
    assert np.allclose(c.data.site_xpos[_site(c, "sup_tool")], sup.park)
    # parked outside every bin, clear of the main bin by more than a hand
    for b in c.cfg.bins:
        assert abs(sup.park[0] - b.center[0]) > 0.5 * b.inner[0] + b.wall + 0.3


def test_rigid_cells_have_neither_wrist_nor_support() -> None:
    cfg = CellConfig()
    assert cfg.gripper.wrist is None and cfg.support is None
    c = SimCell()
    c.reset_empty(["u_bolt:1"])
    names = {c.model.joint(j).name for j in range(c.model.njnt)}
    assert {"arm_x", "arm_y", "arm_z", "arm_yaw"} <= names
    assert not names & {"arm_j3", "arm_j4", "sup_x"}
    assert c.idx.wrist_qpos == [] and c.idx.support is None
    # the yaw still sits on the carriage
    yaw = c.model.joint("arm_yaw")
    assert c.model.body(int(yaw.bodyid[0])).name == "carriage"


def test_a_tilted_empty_hand_reads_no_wrench(cell: SimCell) -> None:
    """The tare holds for any wrist pose: the hand's weight and its torque about the
    sensor are removed (upright the torque is zero by symmetry; tilted it is not)."""
    d, idx = cell.data, cell.idx
    state = cell.get_state()
    try:
        for q3, q4 in ((0.0, 0.0), (0.7, 0.0), (0.0, -1.0), (0.5, 0.9)):
            for k, v in enumerate((q3, q4)):
                d.qpos[idx.wrist_qpos[k]] = v
                d.ctrl[idx.wrist_act[k]] = v
            cell.step(200)
            assert np.abs(cell.wrench()).max() < 2e-3
    finally:
        cell.set_state(state)


# ---------------------------------------------------------------- trajectories
def test_a_move_keeps_every_joint_within_its_speed_and_acceleration() -> None:
    wrist = arm.WristSpec()
    limits = arm.main_arm_limits(((-0.2, 0.2), (-0.6, 0.6), (0.0, 1.6)), wrist, 0.5, 0.5)
    rng = np.random.default_rng(0)
    for omega in (None, math.pi / 2, 0.3):
        for _ in range(20):
            lo = np.array([lim.lower for lim in limits])
            hi = np.array([lim.upper for lim in limits])
            q0, q1 = rng.uniform(lo, hi), rng.uniform(lo, hi)
            if rng.random() < 0.3:  # short moves: triangular profiles
                q1 = q0 + 0.01 * (q1 - q0)
            mv = arm.plan_move(q0, q1, limits, omega=omega)
            t = np.linspace(0.0, mv.duration, 2001)
            q, v, a = mv.at(t), mv.velocity(t), mv.acceleration(t)
            assert np.allclose(q[0], q0) and np.allclose(q[-1], q1, atol=1e-12)
            for j, lim in enumerate(limits):
                vmax = lim.speed if omega is None or not lim.revolute else min(lim.speed, omega)
                assert np.abs(v[:, j]).max() <= vmax * (1 + 1e-9)
                assert np.abs(a[:, j]).max() <= lim.accel * (1 + 1e-9)
                assert lim.lower - 1e-9 <= q[:, j].min() and q[:, j].max() <= lim.upper + 1e-9
            # the velocity is the derivative of the position
            dq = np.gradient(q, t, axis=0)
            assert np.abs(dq[5:-5] - v[5:-5]).max() < 1e-2 * (1 + np.abs(v).max())
            # time-optimal for the profile: some joint is at its speed or acceleration limit
            ratios = []
            for j, lim in enumerate(limits):
                vmax = lim.speed if omega is None or not lim.revolute else min(lim.speed, omega)
                ratios += [np.abs(v[:, j]).max() / vmax, np.abs(a[:, j]).max() / lim.accel]
            assert max(ratios) == pytest.approx(1.0, rel=1e-6)


def test_move_duration_is_the_trapezoid_of_the_slowest_joint() -> None:
    lim = arm.JointLimit("j", -3.0, 3.0, speed=2.0, accel=4.0)
    mv = arm.plan_move([0.0], [2.0], [lim], omega=1.0)  # cruise at 1 rad/s
    assert mv.duration == pytest.approx(2.0 / 1.0 + 1.0 / 4.0)
    mv = arm.plan_move([0.0], [0.1], [lim])  # triangle: 2 sqrt(d / a)
    assert mv.duration == pytest.approx(2.0 * math.sqrt(0.1 / 4.0))


def test_bad_moves_are_one_line_errors() -> None:
    lim = arm.JointLimit("j", -1.0, 1.0, 1.0, 1.0)
    with pytest.raises(UntwineError, match="outside its range"):
        arm.plan_move([0.0], [2.0], [lim])
    with pytest.raises(UntwineError, match="omega"):
        arm.plan_move([0.0], [0.5], [lim], omega=-1.0)
    with pytest.raises(UntwineError, match="joint values"):
        arm.plan_move([0.0, 0.0], [0.5], [lim])
    with pytest.raises(UntwineError, match="positive speed"):
        arm.JointLimit("k", 0.0, 1.0, 0.0, 1.0)
    with pytest.raises(UntwineError, match="pivot"):
        arm.WristSpec(pivot=0.01)
