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


# ------------------------------------------------------- exact cases (mutation survivors)
def test_the_support_arm_has_three_slides_and_a_yaw_named_as_its_joints() -> None:
    spec = arm.SupportSpec()
    lims = spec.limits()
    assert tuple(lim.name for lim in lims) == arm.SUPPORT_JOINTS
    assert [lim.revolute for lim in lims] == [False, False, False, True]
    assert [(lim.lower, lim.upper) for lim in lims] == [
        (-0.30, 0.75), (-0.70, 0.70), (0.10, 1.60), (-math.pi, math.pi)
    ]  # fmt: skip
    assert [(lim.speed, lim.accel) for lim in lims] == [(0.5, 2.0)] * 3 + [(math.pi, 12.0)]


def test_a_move_holds_its_ends_outside_its_time_and_returns_one_pose_for_one_time() -> None:
    lim = arm.JointLimit("j", -3.0, 3.0, speed=2.0, accel=4.0)
    mv = arm.plan_move([0.0, 1.0], [2.0, -1.0], [lim, lim])
    assert mv.at(-1.0).tolist() == [0.0, 1.0] and mv.at(mv.duration + 1.0).tolist() == [2.0, -1.0]
    assert mv.at(0.3).shape == (2,) and mv.at(np.array([0.3])).shape == (1, 2)
    assert mv.at(np.array([0.1, 0.2, 0.3])).shape == (3, 2)
    assert mv.q0.dtype == mv.q1.dtype == np.float64
    ints = arm.plan_move([0, 1], [2, -1], [lim, lim])
    assert ints.q0.dtype == ints.q1.dtype == np.float64 and ints.duration == mv.duration


def test_the_profile_accelerates_cruises_and_decelerates_exactly() -> None:
    """2 rad at 2 rad/s^2 up to 1 rad/s: 0.5 s up, 1.5 s cruise, 0.5 s down (2.5 s)."""
    lim = arm.JointLimit("j", -3.0, 3.0, speed=1.0, accel=2.0)
    mv = arm.plan_move([0.0], [2.0], [lim])
    assert mv.duration == pytest.approx(2.5)
    t = np.array([0.25, 1.0, 2.25])
    assert mv.acceleration(t)[:, 0] == pytest.approx([2.0, 0.0, -2.0])
    assert mv.velocity(t)[:, 0] == pytest.approx([0.5, 1.0, 0.5])
    assert mv.at(t)[:, 0] == pytest.approx([0.0625, 0.75, 2.0 - 0.0625])


def test_a_profile_too_short_for_its_speed_is_a_triangle() -> None:
    """A move whose V cannot be reached in its duration (V = 10, A = 1, 2 s): half the time
    up, half down, peak speed A * T / 2."""
    mv = arm.JointMove(np.zeros(1), np.ones(1), V=10.0, A=1.0, duration=2.0)
    t = np.array([0.5, 1.0, 1.5, 2.0])
    assert mv.at(t)[:, 0] == pytest.approx([0.125, 0.5, 0.875, 1.0])
    assert mv.velocity(t)[:, 0] == pytest.approx([0.5, 1.0, 0.5, 0.0])
    assert mv.acceleration(np.array([0.5, 1.5]))[:, 0] == pytest.approx([1.0, -1.0])


def test_a_move_of_no_time_is_at_its_target_and_still() -> None:
    mv = arm.JointMove(np.zeros(2), np.array([1.0, 2.0]), V=1.0, A=1.0, duration=0.0)
    assert mv.at(0.0).tolist() == [1.0, 2.0]
    assert mv.velocity(np.array([0.0, 1.0])).tolist() == [[0.0, 0.0], [0.0, 0.0]]
    assert mv.acceleration(np.array([0.0])).tolist() == [[0.0, 0.0]]
    lim = arm.JointLimit("j", -3.0, 3.0, 1.0, 1.0)
    still = arm.plan_move([0.5], [0.5], [lim])
    assert still.duration == 0.0 and still.at(0.0).tolist() == [0.5]


def test_plan_move_and_clip_check_every_joint_value() -> None:
    lim = arm.JointLimit("j", -1.0, 1.0, 1.0, 1.0)
    with pytest.raises(UntwineError, match=r"^a move needs 1 joint values at each end"):
        arm.plan_move([0.0, 0.0], [0.5, 0.5], [lim])  # both ends the same wrong length
    with pytest.raises(UntwineError, match=r"^joint speed omega must be positive, got 0.0$"):
        arm.plan_move([0.0], [0.5], [lim], omega=0.0)
    with pytest.raises(UntwineError, match="omega"):
        arm.plan_move([0.0], [0.5], [lim], omega=math.inf)
    assert arm.plan_move([0.0], [1.0 + 1e-10], [lim]).q1.tolist() == [1.0 + 1e-10]
    assert arm.clip_to_limits([2.0, -3.0], [lim, lim]).tolist() == [1.0, -1.0]
    with pytest.raises(ValueError):  # one value per joint, never silently fewer
        arm.clip_to_limits([0.5], [lim, lim])


def test_swing_targets_default_to_one_way_and_check_their_angles() -> None:
    limits = arm.main_arm_limits(((-1.0, 1.0), (-1.0, 1.0), (0.0, 2.0)), arm.WristSpec(), 1, 1)
    pts = arm.swing_targets([0, 0, 1, 0, 0, 0], (0.1, 0.2, 0.3), 2, limits)
    assert len(pts) == 4 and all(p.dtype == np.float64 for p in pts)
    assert pts[0].tolist() == pytest.approx([0, 0, 1, 0.1, 0.2, 0.3]) and pts[1].tolist() == [
        0,
        0,
        1,
        0,
        0,
        0,
    ]
    with pytest.raises(
        UntwineError,
        match=r"^swing angles are \(theta_3, theta_4, theta_5\) in rad, got \(0.1, 0.2\)$",
    ):
        arm.swing_targets([0, 0, 1, 0, 0, 0], (0.1, 0.2), 1, limits)
    with pytest.raises(UntwineError, match="swing angles"):
        arm.swing_targets([0, 0, 1, 0, 0, 0], (0.1, 0.2, math.nan), 1, limits)


def test_the_main_arm_has_three_slides_then_the_wrist_named_as_its_joints() -> None:
    wrist = arm.WristSpec()
    lims = arm.main_arm_limits(((-0.2, 0.2), (-0.6, 0.6), (0.0, 1.6)), wrist, 0.5, 0.25)
    assert tuple(lim.name for lim in lims) == arm.MAIN_JOINTS
    assert [lim.revolute for lim in lims] == [False, False, False, True, True, True]
    assert [(lim.lower, lim.upper, lim.speed, lim.accel) for lim in lims[:3]] == [
        (-0.2, 0.2, 0.5, 2.0), (-0.6, 0.6, 0.5, 2.0), (0.0, 1.6, 0.25, 2.0)
    ]  # fmt: skip
    assert lims[3:] == (wrist.j3, wrist.j4, wrist.yaw)
    # J3, J4: +-2 rad (about 115 degrees), pi rad/s, 12 rad/s^2
    assert wrist.j3 == arm.JointLimit("arm_j3", -2.0, 2.0, math.pi, 12.0)
    assert wrist.j4 == arm.JointLimit("arm_j4", -2.0, 2.0, math.pi, 12.0)


def test_joint_limits_and_the_wrist_pivot_are_checked_at_their_bounds() -> None:
    for bad in ((1.0, 1.0, 1.0, 1.0), (0.0, 1.0, 1.0, 0.0), (0.0, 1.0, -1.0, 1.0)):
        with pytest.raises(UntwineError, match=r"^joint k: need lower < upper and positive"):
            arm.JointLimit("k", *bad)
    for ok in (0.07, 0.5):
        assert arm.WristSpec(pivot=ok).pivot == ok
    for bad in (0.0699, 0.5001, 1.0):
        with pytest.raises(
            UntwineError,
            match=r"^wrist pivot .* m must lie 0.07..0.5 m above the fingertips "
            r"\(above the palm, below the carriage\)$",
        ):
            arm.WristSpec(pivot=bad)


def test_plan_move_accepts_targets_within_a_nanometre_of_the_range() -> None:
    lim = arm.JointLimit("j", -1.0, 1.0, 1.0, 1.0)
    for v in (-1.0, 1.0, -1.0 - 1e-9, 1.0 + 1e-9):
        arm.plan_move([0.0], [v], [lim])
    for v in (-1.0 - 3e-9, 1.0 + 3e-9):
        with pytest.raises(UntwineError, match=r"^joint j target .* outside its range -1..1$"):
            arm.plan_move([0.0], [v], [lim])
    # a joint that moves 1e-12 still moves (below that it is taken as still)
    assert arm.plan_move([0.0], [1e-12], [lim]).duration > 0.0
    assert arm.plan_move([0.0], [0.9e-12], [lim]).duration == 0.0
