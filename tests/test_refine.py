"""Grasp refinement on constructed rods: across the rod, on its centre line, below it."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from untwine.cell import Observation
from untwine.errors import UntwineError
from untwine.policies import make_policy
from untwine.vision.depth import DepthFrame
from untwine.vision.grasp import Grasp, GripperModel
from untwine.vision.refine import RefineConfig, refine_grasp, rod_section
from untwine.vision.synthetic import SHAPES, render_tubes

PS = 0.0005
SIZE = (160, 160)
CENTRE = ((SIZE[1] - 1) / 2, (SIZE[0] - 1) / 2)  # (u, v) of world (0, 0)


def _rods(
    lines: list[np.ndarray], radius: float = 0.0025, base: list[float] | None = None
) -> DepthFrame:
    h, _ = render_tubes(lines, radius, PS, SIZE, base=base or [0.0] * len(lines))
    return DepthFrame(h, pixel_size=PS)


def _rod_line(angle: float, offset: float = 0.0, half: float = 0.035) -> np.ndarray:
    """A straight rod through the point ``offset`` metres across it from (0, 0)."""
    d = np.array([math.cos(angle), math.sin(angle)])
    n = np.array([-d[1], d[0]])
    return np.array([-half * d, half * d]) + offset * n


def _across(yaw: float, rod_angle: float) -> float:
    """Degrees between a closing direction and the rod's normal (0: straight across)."""
    return abs(math.degrees(math.remainder(yaw - rod_angle - math.pi / 2, math.pi)))


def _offset_px(g: Grasp, rod_angle: float, offset: float) -> float:
    """Pixels between the grasp centre and the rod's centre line."""
    x = (g.u - CENTRE[0]) * PS
    y = (CENTRE[1] - g.v) * PS
    n = np.array([-math.sin(rod_angle), math.cos(rod_angle)])
    return abs(float(np.dot([x, y], n)) - offset) / PS


def _fingers_clear(g: Grasp, frame: DepthFrame, gm: GripperModel) -> bool:
    """No pixel under either open finger is as high as the fingertips."""
    c, s = math.cos(g.yaw), math.sin(g.yaw)
    closing, jaw = np.array([c, -s]), np.array([s, c])
    half = 0.5 * g.width / PS
    t = np.arange(0.0, gm.finger_thickness / PS + 0.25, 0.5)
    q = np.arange(-0.5 * gm.finger_width / PS, 0.5 * gm.finger_width / PS + 0.25, 0.5)
    for side in (-1.0, 1.0):
        tt, qq = np.meshgrid(half + t, q)
        u = np.rint(g.u + side * tt * closing[0] + qq * jaw[0]).astype(int)
        v = np.rint(g.v + side * tt * closing[1] + qq * jaw[1]).astype(int)
        if (frame.data[v, u] >= g.height).any():
            return False
    return True


@settings(max_examples=25, deadline=None)
@given(
    angle=st.floats(0.0, math.pi),
    offset_px=st.floats(-3.0, 3.0),
    along=st.booleans(),
)
def test_closing_along_the_rod_turns_across(angle: float, offset_px: float, along: bool) -> None:
    """A grasp closing along the rod (or across it), a few pixels off its centre line, ends
    across the rod, on the centre line, with the fingers clear of it."""
    rod = _rods([_rod_line(angle)])
    yaw = angle if along else angle + math.pi / 2
    n = np.array([-math.sin(angle), math.cos(angle)])  # world, across the rod
    u = CENTRE[0] + offset_px * n[0]
    v = CENTRE[1] - offset_px * n[1]
    g = Grasp(u, v, yaw % math.pi, 0.04, 0.003, 0.8)
    r = refine_grasp(g, rod)
    assert r is not g
    assert _across(r.yaw, angle) < 6.0
    assert _offset_px(r, angle, 0.0) < 1.0
    assert 0.005 + 2 * 0.004 - 0.001 <= r.width <= 0.005 + 2 * 0.004 + 0.0015
    assert _fingers_clear(r, rod, GripperModel())
    assert 0.0 <= r.yaw < math.pi
    assert r.score == g.score


@pytest.mark.parametrize("base", [0.0, 0.006, 0.015])
def test_height_below_the_centre_line(base: float) -> None:
    """A rod resting ``base`` above the floor (on a slab): the fingertips close between a
    rod radius and a tenth of one below its centre line, wherever the grasp came in."""
    radius = 0.0025
    h, _ = render_tubes([_rod_line(0.4)], radius, PS, SIZE, base=[base])
    h = np.maximum(h, np.float32(base))  # the slab it lies on
    frame = DepthFrame(h, pixel_size=PS)
    centre_line = base + radius
    for height in (centre_line + 0.0015, centre_line - 0.002):
        g = Grasp(CENTRE[0], CENTRE[1], 0.4, 0.02, height, 0.5)
        r = refine_grasp(g, frame)
        sec = rod_section(frame, CENTRE[0], CENTRE[1])
        assert sec is not None
        assert abs(sec.centre_height - centre_line) < 0.0006
        assert centre_line - radius - 0.0006 <= r.height <= centre_line - 0.1 * radius
        assert r.height > base  # above the slab the fingers stand on


def test_s_hook_centre_grasp_closes_across_the_middle() -> None:
    """Two arcs meeting in an S: FGE's grasp at the middle, closing along the rod there
    (around the whole hook), becomes a grasp across the rod at the middle."""
    frame = _rods([SHAPES["s"](0.064)])  # arcs of 16 mm meeting at (0, 0) along x
    g = Grasp(CENTRE[0], CENTRE[1], 0.0, 0.038, 0.0012, 0.9)  # along the rod at (0, 0)
    out = refine_grasp(g, frame)
    assert _across(out.yaw, 0.0) < 12.0  # the polyline turns 21 degrees at its middle
    assert out.width < 0.016
    assert _fingers_clear(out, frame, GripperModel())


def test_crossing_rod_under_the_fingers_raises_the_tips() -> None:
    """A rod across another: closing across the top rod lands the fingers on the lower
    one, so the tips stay above it, still below the top rod's centre line."""
    lower = _rod_line(0.0)
    upper = _rod_line(math.pi / 2)
    radius = 0.003
    frame = _rods([lower, upper], radius=radius, base=[0.0, 2 * radius])
    g = Grasp(CENTRE[0] + 1, CENTRE[1], math.pi / 2, 0.03, 0.004, 0.7)
    r = refine_grasp(g, frame)
    assert _across(r.yaw, math.pi / 2) < 6.0
    assert 2 * radius < r.height < 3 * radius - 0.1 * radius
    assert _fingers_clear(r, frame, GripperModel())


def test_no_rod_keeps_the_grasp() -> None:
    """On a wide block, an empty floor, or a rod boxed in by walls, the grasp is kept."""
    block = np.zeros(SIZE, np.float32)
    block[50:110, 50:110] = 0.01
    g = Grasp(CENTRE[0], CENTRE[1], 0.3, 0.03, 0.005, 0.5)
    assert refine_grasp(g, DepthFrame(block, pixel_size=PS)) is g
    assert refine_grasp(g, DepthFrame(np.zeros(SIZE, np.float32), pixel_size=PS)) is g
    boxed = _rods([_rod_line(0.0)]).data.copy()
    v0 = int(CENTRE[1])
    boxed[: v0 - 8] = 0.05  # walls 4 mm from the rod on both sides: no finger fits
    boxed[v0 + 9 :] = 0.05
    assert refine_grasp(g, DepthFrame(boxed, pixel_size=PS)) is g


def test_palm_stays_off_a_wall_beside_the_rod() -> None:
    """A rod 20 mm from a wall along it: the fingers across the rod would clear the wall but
    the palm (the open hand's footprint plus 4 mm, 24 mm wide) would land on it, so the
    grasp along the rod is kept (in the cell the palm hit the wall and nothing was held)."""
    data = _rods([_rod_line(0.0)]).data.copy()
    wall = int(round(CENTRE[1] - 0.020 / PS))
    data[: wall + 1] = 0.05
    frame = DepthFrame(data, pixel_size=PS)
    g = Grasp(CENTRE[0], CENTRE[1], 0.0, 0.04, 0.0012, 0.5)
    assert refine_grasp(g, frame) is g
    data[: wall + 1] = 0.0  # no wall: turned across
    assert _across(refine_grasp(g, DepthFrame(data, pixel_size=PS)).yaw, 0.0) < 6.0


def test_missing_pixels_on_the_rod() -> None:
    """Depth dropouts on the rod's edges and top do not spoil the direction or centre."""
    frame = _rods([_rod_line(1.0)])
    data = frame.data.copy()
    rng = np.random.default_rng(3)
    edge = (data > 0) & (data < 0.002)
    data[edge & (rng.random(SIZE) < 0.6)] = np.nan
    data[rng.random(SIZE) < 0.01] = np.nan
    g = Grasp(CENTRE[0], CENTRE[1], 1.0, 0.04, 0.003, 0.5)
    r = refine_grasp(g, DepthFrame(data, pixel_size=PS))
    assert _across(r.yaw, 1.0) < 8.0
    assert _offset_px(r, 1.0, 0.0) < 1.5


def test_bad_config() -> None:
    with pytest.raises(UntwineError):
        RefineConfig(n_directions=1)
    with pytest.raises(UntwineError):
        RefineConfig(rod_depth=-1.0)
    with pytest.raises(UntwineError):
        RefineConfig(min_below_centre=0.9)


def test_every_policy_refines_its_grasp() -> None:
    """``Policy.act`` refines the decision's grasp (fge here); ``refine=False`` keeps
    Domae's grasp as FGE computed it."""
    angle = 0.7
    frame = _rods([_rod_line(angle)])
    obs = Observation(frame=frame)
    raw = make_policy("fge", refine=False)
    a0 = raw.act(obs)
    assert a0 is not None and raw.last.grasp is not None
    assert "detected_grasp" not in raw.last.info
    fine = make_policy("fge")
    a1 = fine.act(obs)
    assert a1 is not None and fine.last.grasp is not None
    assert _across(a1.yaw, angle) < 6.0
    assert fine.last.info["detected_grasp"] == raw.last.grasp.to_dict()
    assert a1.width == pytest.approx(fine.last.grasp.width)
    assert a1.z == pytest.approx(fine.last.grasp.height)


def test_isolated_s_hook_that_slipped_now_holds() -> None:
    """Seed 3: FGE's grasp closes along the rod at the middle of the S (around the whole
    hook) and the jaws close on nothing; refined, it closes across the rod and holds
    (benchmarks/sim_fidelity.py --perception-only measures 50 seeds per shape)."""
    from untwine.sim import SimCell

    cell = SimCell()
    try:
        results = []
        for refine in (False, True):
            cell.reset(["s_hook:1"], seed=3)
            policy = make_policy("fge", refine=refine)
            action = policy.act(cell.observation("main"))
            assert action is not None
            results.append(cell.execute(action).transported)
        assert results == [[], [0]]
    finally:
        cell.close()
