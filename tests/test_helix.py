"""Helix and spin primitives (thesis sec. 4.2, 4.4.2) against their closed forms, and the
seven harness actions of table 4.1."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from untwine.cell import ACTION_KINDS, GOAL_KINDS, HARNESS_ACTIONS, Action
from untwine.sim.cell import SimCell
from untwine.sim.primitives.helix import helix_and_spin, helix_path, spin_yaws, start_angle
from untwine.sim.primitives.motion import Trace, set_arm, targets
from untwine.sim.world import HelixSpec


def test_the_seven_actions_of_table_4_1() -> None:
    assert list(HARNESS_ACTIONS) == ["a_dl", "a_h", "a_hs", "a_f", "a_fs", "a_tf", "a_tfs"]
    theta_h = [a.theta_h / math.pi for a in HARNESS_ACTIONS.values()]
    theta_s = [a.theta_s / (math.pi / 2) for a in HARNESS_ACTIONS.values()]
    assert theta_h == [0, 1, 1, 2, 2, 4, 4] and theta_s == [0, 0, 1, 0, 1, 0, 1]
    assert [a.complexity for a in HARNESS_ACTIONS.values()] == list(range(7))
    assert [a.thesis_success for a in HARNESS_ACTIONS.values()] == [31, 47, 60, 65, 66, 70, 72]
    assert all(k in ACTION_KINDS for k in HARNESS_ACTIONS)
    assert Action(kind="a_tfs", x=0, y=0, z=0, yaw=0).kind in GOAL_KINDS


@settings(max_examples=40, deadline=None)
@given(
    phi0=st.floats(-math.pi, math.pi),
    theta=st.sampled_from([math.pi, 2 * math.pi, 4 * math.pi]),
    cx=st.floats(-0.1, 0.1),
    cy=st.floats(-0.1, 0.1),
)
def test_helix_path_is_the_rising_ellipse(phi0: float, theta: float, cx: float, cy: float) -> None:
    spec = HelixSpec(h0=0.32)  # the thesis's robot-frame value
    p = helix_path(spec, (cx, cy), phi0, theta, 200)
    # start, radii, end angle and height in closed form
    assert p[0] == pytest.approx([cx + 0.1 * math.cos(phi0), cy + 0.225 * math.sin(phi0), 0.32])
    u, v = (p[:, 0] - cx) / spec.r_x, (p[:, 1] - cy) / spec.r_y
    assert np.allclose(u**2 + v**2, 1.0)
    swept = np.unwrap(np.arctan2(v, u))
    assert swept[-1] - swept[0] == pytest.approx(theta)
    assert np.all(np.diff(swept) > 0)  # one way round
    assert p[-1, 2] == pytest.approx(0.32 + 0.14 * theta / (4 * math.pi))
    assert np.all(np.diff(p[:, 2]) > 0)


def test_start_angle_points_at_the_grasp() -> None:
    spec = HelixSpec()
    phi = start_angle(spec, (0.0, 0.0), 0.05, -0.2)
    p = helix_path(spec, (0.0, 0.0), phi, 0.0, 1)[0]
    assert math.atan2(p[1], p[0]) == pytest.approx(math.atan2(-0.2, 0.05), abs=0.35)
    assert np.sign(p[:2]).tolist() == [1.0, -1.0]


def test_spin_turns_and_comes_back() -> None:
    y = spin_yaws(0.3, math.pi / 2, 8)
    assert y[0] == pytest.approx(0.3) and y[-1] == pytest.approx(0.3)
    assert y.max() == pytest.approx(0.3 + math.pi / 2)
    assert int(np.argmax(y)) == 8


def test_the_gripper_follows_the_helix_and_spins() -> None:
    """Simulated, with nothing held: the carriage tracks the closed form within 1 cm."""
    cell = SimCell()
    cell.reset_empty(["harness_45:1"])
    spec = cell.cfg.helix
    set_arm(cell, (0.05, -0.1, 0.05, 0.0), 0.0)
    trace = Trace.start(cell)
    seen: list[np.ndarray] = []

    def grab(c: SimCell) -> None:
        seen.append(c.data.qpos[c.idx.arm_qpos].copy())

    cell.frame_callback, cell.frame_every = grab, 5
    info = helix_and_spin(cell, trace, spec, 2 * math.pi, math.pi / 2)
    cell.frame_callback = None
    q = np.array(seen)
    on = q[q[:, 2] > spec.h0 + 0.003]  # on the helix (above the first rise)
    u, v = on[:, 0] / spec.r_x, on[:, 1] / spec.r_y
    assert np.abs(np.hypot(u, v) - 1).max() < 0.1  # within 1 cm of r_x = 0.1 m
    assert q[-1, 2] == pytest.approx(spec.h0 + spec.h / 2, abs=0.005)
    assert info["helix_end"][2] == pytest.approx(spec.h0 + spec.h / 2)
    # the spin out (the yaw servo lags its 3 rad/s target by about 0.13 rad)...
    assert q[:, 3].max() == pytest.approx(math.pi / 2, abs=0.2)
    assert targets(cell)[3] == pytest.approx(0.0)  # ...and back
    cell.step(100)
    assert abs(cell.data.qpos[cell.idx.arm_qpos[3]]) < 0.05
    assert trace.modelled > 2 * math.pi * 0.16 / spec.speed  # at least the ellipse's length


# ------------------------------------------------------------ the waypoints, exactly
def test_start_angle_of_a_point_on_the_ellipse() -> None:
    spec = HelixSpec(c=(0.01, -0.02))
    centre = (0.3, 0.1)
    for phi in (-2.5, -0.4, 0.0, 1.0, 3.0):
        x = 0.3 + 0.01 + spec.r_x * math.cos(phi)
        y = 0.1 - 0.02 + spec.r_y * math.sin(phi)
        assert start_angle(spec, centre, x, y) == pytest.approx(phi)
    # straight left of and above the centre; at (within a nanometre of) the centre: 0
    assert start_angle(spec, centre, 0.2, 0.08) == pytest.approx(math.pi)
    assert start_angle(spec, centre, 0.31, 0.5) == pytest.approx(math.pi / 2)
    assert start_angle(spec, centre, 0.31, 0.08) == 0.0
    assert start_angle(spec, centre, 0.31 - 1e-12, 0.08) == 0.0
    # the helix starts there, about the offset centre
    p = helix_path(spec, centre, math.pi / 2, 0.0, 1)
    assert p[0] == pytest.approx([0.31, 0.08 + spec.r_y, spec.h0])


def test_spin_yaws_by_hand() -> None:
    np.testing.assert_allclose(
        spin_yaws(0.3, 1.0, 4), [0.3, 0.55, 0.8, 1.05, 1.3, 1.05, 0.8, 0.55, 0.3]
    )


def _recorded(monkeypatch: pytest.MonkeyPatch, start: list[float]) -> list:
    """Stand-ins for the simulation: the targets follow each segment's waypoint."""
    from untwine.sim.primitives import helix

    q = np.array(start)
    segments: list = []

    def run_segment(cell, trace, wp, smooth=True) -> None:
        nonlocal q
        segments.append((wp, smooth))
        q = np.array([wp.x, wp.y, wp.z, wp.yaw, wp.close])

    monkeypatch.setattr(helix, "run_segment", run_segment)
    monkeypatch.setattr(helix, "targets", lambda cell: q.copy())
    return segments


def test_helix_and_spin_waypoints(monkeypatch: pytest.MonkeyPatch) -> None:
    """Rise to h0, out to the ellipse at 0.3 m/s, along it at ``speed`` (one linear
    segment per 0.05 rad), then spin out and back in eight steps each way."""
    from types import SimpleNamespace

    from untwine.sim.world import CellConfig

    cfg = CellConfig()
    cell = SimpleNamespace(cfg=cfg)
    spec = HelixSpec(c=(0.01, -0.02), h0=0.32, speed=0.2, spin_speed=2.0)
    centre = cfg.bin("main").center
    segments = _recorded(monkeypatch, [0.05, -0.1, 0.04, 0.3, 0.7])
    info = helix_and_spin(cell, None, spec, math.pi, math.pi / 2)  # type: ignore[arg-type]
    wps = [(w.x, w.y, w.z, w.yaw, w.close, w.duration) for w, _ in segments]
    assert wps[0] == pytest.approx((0.05, -0.1, 0.32, 0.3, 0.7, 0.28 / cfg.gripper.vspeed))
    path = helix_path(spec, centre, start_angle(spec, centre, 0.05, -0.1), math.pi, 62)
    reach = math.hypot(path[0, 0] - 0.05, path[0, 1] + 0.1)
    assert wps[1] == pytest.approx((*path[0], 0.3, 0.7, reach / 0.3))
    steps = np.linalg.norm(np.diff(path, axis=0), axis=1) / 0.2
    assert len(wps) == 2 + 62 + 16
    for k in range(62):
        assert wps[2 + k] == pytest.approx((*path[k + 1], 0.3, 0.7, steps[k]))
    assert info == {"theta_h": math.pi, "theta_s": math.pi / 2, "helix_end": list(path[-1])}
    yaws = spin_yaws(0.3, math.pi / 2, 8)[1:]
    for k, yaw in enumerate(yaws):
        assert wps[64 + k] == pytest.approx((*path[-1], yaw, 0.7, math.pi / 2 / 8 / 2.0))
    assert [s for _, s in segments] == [True, True] + [False] * 78
    # no helix, no spin: only the rise
    segments.clear()
    info = helix_and_spin(cell, None, spec, 0.0, 0.0)  # type: ignore[arg-type]
    assert len(segments) == 1 and info == {"theta_h": 0.0, "theta_s": 0.0}
    # a spin of less than a radian is a spin too
    segments.clear()
    helix_and_spin(cell, None, spec, 0.0, 0.5)  # type: ignore[arg-type]
    assert len(segments) == 1 + 16
    # a short helix still takes eight segments
    segments.clear()
    helix_and_spin(cell, None, spec, 0.1, 0.0)  # type: ignore[arg-type]
    assert len(segments) == 2 + 8


def test_harness_action_runs_its_table_entry(monkeypatch: pytest.MonkeyPatch) -> None:
    from types import SimpleNamespace

    from untwine.sim.primitives import helix
    from untwine.sim.world import CellConfig

    calls: list = []

    def jaw_grasp(cell, a, trace, after_grasp):
        calls.append(("grasp", cell, a, trace))
        return after_grasp(cell, trace)

    def helix_and_spin(cell, trace, spec, theta_h, theta_s):
        calls.append(("helix", cell, trace, spec, theta_h, theta_s))
        return {"done": True}

    monkeypatch.setattr(helix, "helix_and_spin", helix_and_spin)
    monkeypatch.setattr(helix.grasp, "jaw_grasp", jaw_grasp)
    cell, trace = SimpleNamespace(cfg=CellConfig()), object()
    for kind, spec in HARNESS_ACTIONS.items():
        calls.clear()
        a = Action(kind=kind, x=0, y=0, z=0, yaw=0)
        assert helix.harness_action(cell, a, trace) == {"done": True}  # type: ignore[arg-type]
        assert calls == [
            ("grasp", cell, a, trace),
            ("helix", cell, trace, cell.cfg.helix, spec.theta_h, spec.theta_s),
        ]
