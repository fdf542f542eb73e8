"""The swing primitive (thesis 5.2.1): joint-space, speed-limited, repeated, and what it
does to a hooked pair of harnesses."""

from __future__ import annotations

import math

import numpy as np
import pytest

from conftest import across_trunk
from untwine.cell import Action
from untwine.errors import UntwineError
from untwine.sim import arm, scene
from untwine.sim.cell import SimCell
from untwine.sim.harness import get_harness
from untwine.sim.primitives import grasp, joints, motion
from untwine.sim.primitives.swing import SPIN_HAT, THESIS_SWING, Swing, spin_swing, swing

LIMITS = arm.main_arm_limits(((-0.2, 0.2), (-0.6, 0.6), (0.0, 1.6)), arm.WristSpec(), 0.5, 0.5)


def _plan(q0: np.ndarray, spec: Swing) -> list[arm.JointMove]:
    pts = arm.swing_targets(q0, spec.theta, spec.n, LIMITS, spec.bilateral)
    moves, q = [], q0
    for p in pts:
        moves.append(arm.plan_move(q, p, LIMITS, omega=spec.omega))
        q = p
    return moves


def test_the_thesis_swing_stays_within_the_limits_and_takes_the_time_omega_gives() -> None:
    """theta = (pi/4, pi/3, pi/3), omega = pi/2, n = 2: four half swings, each limited by
    theta_4's (and theta_5's) pi/3 at pi/2 rad/s and J4's 12 rad/s^2: pi/3 / (pi/2) +
    (pi/2) / 12 s each; every joint within its range, speed (and omega) and acceleration;
    back at the start."""
    q0 = np.array([0.05, -0.1, 0.9, 0.0, 0.0, 0.4])
    moves = _plan(q0, THESIS_SWING)
    assert len(moves) == 4
    half = (math.pi / 3) / (math.pi / 2) + (math.pi / 2) / 12.0
    assert sum(m.duration for m in moves) == pytest.approx(4 * half)
    peak = np.zeros(6)
    for mv in moves:
        t = np.linspace(0.0, mv.duration, 801)
        q, v, a = mv.at(t), mv.velocity(t), mv.acceleration(t)
        peak = np.maximum(peak, np.abs(q - q0).max(axis=0))
        for j, lim in enumerate(LIMITS):
            assert lim.lower <= q[:, j].min() and q[:, j].max() <= lim.upper
            assert np.abs(v[:, j]).max() <= min(lim.speed, math.pi / 2) * (1 + 1e-9)
            assert np.abs(a[:, j]).max() <= lim.accel * (1 + 1e-9)
    assert np.allclose(peak, [0, 0, 0, math.pi / 4, math.pi / 3, math.pi / 3])
    assert np.allclose(moves[-1].q1, q0)


def test_a_swing_stops_at_the_joint_limits_and_a_bilateral_one_goes_both_ways() -> None:
    q0 = np.array([0.0, 0.0, 0.9, 1.8, 0.0, 0.0])
    pts = arm.swing_targets(q0, (math.pi / 4, 0.0, 0.0), 1, LIMITS, bilateral=True)
    assert [round(p[3], 6) for p in pts] == [2.0, round(1.8 - math.pi / 4, 6), 1.8]
    with pytest.raises(UntwineError, match="whole number"):
        arm.swing_targets(q0, (0.1, 0.1, 0.1), 0, LIMITS)
    with pytest.raises(UntwineError, match="omega"):
        Swing(omega=0.0)
    with pytest.raises(UntwineError, match="theta_5 only"):
        spin_swing(SimCell(), motion.Trace(0.0), Swing(theta=(0.1, 0.0, 0.5)))


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"theta": (0.1, 0.2)}, r"^swing angles are three finite radians, got \(0.1, 0.2\)$"),
        ({"theta": (0.1, 0.2, math.nan)}, "^swing angles are three finite radians"),
        ({"theta": (0.1, 0.2, 0.3, 0.4)}, "^swing angles are three finite radians"),
        ({"omega": 0.0}, r"^swing speed omega must be positive, got 0.0$"),
        ({"omega": -1.0}, "^swing speed omega must be positive"),
        ({"omega": math.inf}, "^swing speed omega must be positive"),
        ({"n": 0}, r"^a swing repeats a positive whole number of times, got 0$"),
        ({"n": 1.5}, "^a swing repeats a positive whole number of times, got 1.5$"),
        ({"n": 2.0}, "^a swing repeats a positive whole number of times"),
    ],
)
def test_a_swing_refuses_what_is_not_three_angles_a_speed_and_a_count(
    kwargs: dict, message: str
) -> None:
    with pytest.raises(UntwineError, match=message):
        Swing(**kwargs)


@pytest.mark.parametrize("kwargs", [{"omega": 0.5}, {"n": 1}, {"theta": (0.0, 0.0, 0.0)}])
def test_a_slow_single_or_still_swing_is_valid(kwargs: dict) -> None:
    """The smallest valid values: omega under 1 rad/s, a single repetition, no angle."""
    Swing(**kwargs)


def test_a_spin_swing_names_its_rule_and_reports_its_settings() -> None:
    with pytest.raises(
        UntwineError, match=r"^a spin swing turns theta_5 only: theta_3 = theta_4 = 0$"
    ):
        spin_swing(SimCell(), motion.Trace(0.0), Swing(theta=(0.0, 0.1, 0.5)))


def test_the_simulated_wrist_follows_the_swing_and_comes_back() -> None:
    """Nothing held: the servos follow the planned swing (J3, J4 within 0.02 rad of their
    peaks, the yaw, a softer servo, within 0.08 rad; no joint faster than omega by more
    than 10 %), the modelled time is the plan's, and 0.3 s after the last half swing every
    joint is back within 0.01 rad (m)."""
    cell = SimCell()
    cell.reset_empty(["harness_45:1"])
    motion.set_arm(cell, (0.05, -0.1, 0.9, 0.4), 0.0)
    q0 = joints.main_targets(cell)
    seen: list[np.ndarray] = []

    def grab(c: SimCell) -> None:
        seen.append(np.r_[c.data.qpos[c.idx.main_qpos()], c.data.qvel[c.idx.main_dofs()]])

    cell.frame_callback, cell.frame_every = grab, 1
    trace = motion.Trace.start(cell)
    info = swing(cell, trace, THESIS_SWING)["swing"]
    cell.frame_callback = None
    s = np.array(seen)
    peak = (s[:, :6] - q0).max(axis=0)
    assert peak[3] == pytest.approx(math.pi / 4, abs=0.02)
    assert peak[4] == pytest.approx(math.pi / 3, abs=0.02)
    assert peak[5] == pytest.approx(math.pi / 3, abs=0.08)
    assert np.abs(s[:, 9:12]).max() < 1.1 * math.pi / 2
    assert set(info) == {"theta", "omega", "n", "bilateral", "duration", "end_error"}
    assert info["omega"] == pytest.approx(math.pi / 2) and info["n"] == 2
    assert not info["bilateral"] and info["end_error"] < 0.05
    assert info["duration"] == pytest.approx(4 * ((1 / 1.5) + (math.pi / 2) / 12.0), rel=1e-3)
    assert trace.modelled == pytest.approx(info["duration"])
    joints.hold_still(cell, trace, 0.3)
    assert np.abs(joints.main_joints(cell) - q0).max() < 0.01
    # the spin before transport turns theta_5 alone, both ways (algorithm 3's two-way spin)
    seen.clear()
    cell.frame_callback = grab
    before = trace.modelled
    spin = spin_swing(cell, trace, SPIN_HAT)["spin"]
    assert before > 0.0 and spin["duration"] == pytest.approx(trace.modelled - before)
    cell.frame_callback = None
    assert spin["theta"] == [0.0, 0.0, pytest.approx(math.pi / 2)] and spin["bilateral"]
    s = np.array(seen)[:, :6] - q0
    assert np.abs(s[:, :5]).max() < 0.02
    assert s[:, 5].max() == pytest.approx(math.pi / 2, abs=0.1)
    assert s[:, 5].min() == pytest.approx(-math.pi / 2, abs=0.1)


@pytest.mark.slow
def test_a_swing_shakes_off_a_hooked_harness() -> None:
    """The hooked pair (``scene.hook_pair``, grasped 4 cm from the crossing) lifted by the
    first harness: both hang (the wrist reads two weights) through a hold, a tiny
    two-way swing (pi/40, pi/30, 0) and a still hold as long as the thesis swing; the
    two-way thesis swing then drops the second (one weight), and the first goes to the
    goal alone.

    Measured on an AMD EPYC machine (2026-12-23): this hook holds through 6.5 s of
    hanging still and through the one-way thesis swing repeated four times; only the
    two-way swing sheds it. Grasped 6 cm from the crossing the hook is marginal there: it
    slid off after 2 s of hanging still (the earlier sessions' machine had kept it), so a test on it
    could not tell the swing's work from the hook's own slipping."""

    def hooked() -> tuple[SimCell, Action]:
        cell = SimCell()
        cell.reset_empty(["harness_74:2"])
        info = scene.hook_pair(cell, grasp_offset=0.04)
        return cell, across_trunk(cell, info["grasp_vertex"])

    weight = get_harness("harness_74").mass * 9.81
    seen: dict[str, float] = {}
    big = Swing(bilateral=True)  # the thesis's angles, speed and repetitions, both ways

    def load(c: SimCell, tr: motion.Trace, duration: float = 1.0) -> float:
        n0 = len(tr.force)
        joints.hold_still(c, tr, duration)
        return float(tr.force_array()[n0:][-100:, 3].mean()) / weight

    def lift(c: SimCell, tr: motion.Trace) -> None:
        x, y, z, yw, close = motion.targets(c)
        zl = grasp.lift_height(c, c.cfg.bin("main").inner[2])
        wp = motion.Waypoint(x, y, zl, yw, close, abs(zl - z) / c.cfg.gripper.vspeed)
        motion.run_segment(c, tr, wp)

    def lift_and_swing(c: SimCell, tr: motion.Trace) -> dict:
        lift(c, tr)
        seen["lifted"] = load(c, tr)
        swing(c, tr, Swing(theta=(math.pi / 40, math.pi / 30, 0.0), bilateral=True))
        seen["tiny"] = load(c, tr)
        t0 = tr.modelled
        swing(c, tr, big)
        seen["big_duration"] = tr.modelled - t0
        seen["swung"] = load(c, tr)
        seen["top_of_1"] = float(c.part_skeletons()[1][:, 2].max())
        return {}

    def lift_and_hold(c: SimCell, tr: motion.Trace) -> dict:
        lift(c, tr)
        seen["held"] = load(c, tr, 1.0 + seen["big_duration"] + 1.0)
        return {}

    cell, action = hooked()
    grasp.jaw_grasp(cell, action, motion.Trace.start(cell), after_grasp=lift_and_swing)
    assert seen["lifted"] == pytest.approx(2.0, abs=0.1)
    # the tiny swing does not shake it off (the second swings a while after it)
    assert seen["tiny"] > 1.5
    assert seen["big_duration"] > 5.0
    assert seen["swung"] == pytest.approx(1.0, abs=0.1)
    assert seen["top_of_1"] < 0.5  # falling (it hung 0.6-0.9 m up from the hook)
    # the first alone reaches the goal bin (the second fell from 0.6 m: into the main bin
    # or across its rim)
    locations = cell.part_locations()
    assert locations[0] == "goal" and locations[1] != "goal"
    # the control: the same hook, made again, hanging still as long as the swing keeps both
    cell, action = hooked()
    grasp.jaw_grasp(cell, action, motion.Trace.start(cell), after_grasp=lift_and_hold)
    assert seen["held"] == pytest.approx(2.0, abs=0.1)
