"""Grasp refinement on constructed rods: across the rod, on its centre line, below it."""

from __future__ import annotations

import dataclasses
import math
import warnings

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from conftest import ridge_and_rod
from untwine.cell import Observation
from untwine.errors import UntwineError
from untwine.policies import make_policy
from untwine.vision.depth import DepthFrame
from untwine.vision.grasp import Grasp, GripperModel
from untwine.vision.refine import (
    RefineConfig,
    RodSection,
    _axis_yaw,
    _bilinear,
    _rect_max,
    _run,
    _sample,
    pads_hold,
    refine_grasp,
    rod_section,
    snug,
    typical_rod_width,
)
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


@settings(max_examples=20, deadline=None)
@given(angle=st.floats(0.0, math.pi), radius=st.floats(0.002, 0.006))
def test_a_refined_grasp_on_a_lone_rod_is_snug(angle: float, radius: float) -> None:
    """Refined onto a lone rod, the grasp is snug; opened 1 cm wider than the refinement
    chose, or against an image whose typical rod is twice as wide, it is not."""
    frame = _rods([_rod_line(angle)], radius=radius)
    g = Grasp(CENTRE[0], CENTRE[1], (angle + math.pi / 2) % math.pi, 0.04, radius, 0.8)
    r = refine_grasp(g, frame)
    assert r is not g
    sec = rod_section(frame, r.u, r.v)
    assert sec is not None
    assert snug(r, frame, None) and snug(r, frame, sec.width)
    assert not snug(dataclasses.replace(r, width=r.width + 0.01), frame, sec.width)
    assert not snug(r, frame, 2.0 * sec.width)
    assert typical_rod_width([r, g], frame) == pytest.approx(sec.width, abs=2 * PS)


def test_no_rod_is_never_snug_and_has_no_typical_width() -> None:
    """On a block wider than any rod, or the bare floor, nothing is snug and the typical
    rod width is None."""
    block = np.zeros(SIZE, np.float32)
    block[50:110, 50:110] = 0.01
    g = Grasp(CENTRE[0], CENTRE[1], 0.3, 0.03, 0.005, 0.5)
    for frame in (
        DepthFrame(block, pixel_size=PS),
        DepthFrame(np.zeros(SIZE, np.float32), pixel_size=PS),
    ):
        assert not snug(g, frame, None)
        assert typical_rod_width([g], frame) is None


def test_bad_config() -> None:
    with pytest.raises(UntwineError):
        RefineConfig(n_directions=1)
    with pytest.raises(UntwineError):
        RefineConfig(snug_slack=-0.001)
    with pytest.raises(UntwineError):
        RefineConfig(thin_rod=1.5)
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


# ---------------------------------------------------------------------------
# Exact cases on flat-topped bars (issue 18: tests that kill the mutants of refine.py).
#
# A bar along u over rows 75..85 is 11 px (5.5 mm) wide; its edges lie at rows 74.5 and
# 85.5, half-pixel samples that round (to even) outside it, so a cross-section measured
# from row 80 in half-pixel steps ends at rows 75 and 85: 10 px plus the two end pixels,
# 11 px. As high as it is wide, its "centre line" lies 2.75 mm above the floor, and the
# fingertips go half a radius (1.375 mm) below that: 1.375 mm above the floor.

BAR_W = 11 * PS  # 0.0055
BAR_TIP = 0.5 * BAR_W - 0.5 * (0.5 * BAR_W)  # centre line less half a radius: 0.001375
SNUG = BAR_W + 2 * 0.004  # the opening: the bar plus 4 mm on each side, 0.0135


def _bar(height: float = BAR_W, rows: tuple[int, int] = (75, 85)) -> np.ndarray:
    """A flat-topped bar along u (all columns) over ``rows`` (inclusive)."""
    data = np.zeros(SIZE, np.float32)
    data[rows[0] : rows[1] + 1] = height
    return data


def _section(data: np.ndarray, u: float, v: float, **cfg: float) -> RodSection | None:
    return rod_section(DepthFrame(data, pixel_size=PS), u, v, RefineConfig(**cfg))


def _refined(data: np.ndarray, u: float = 80.0, v: float = 80.0, **kw: object) -> Grasp:
    g = Grasp(u, v, 0.0, 0.04, 0.003, 0.6)
    return refine_grasp(g, DepthFrame(data, pixel_size=PS), **kw)  # type: ignore[arg-type]


def test_sample_reads_the_nearest_pixel_and_nan_outside() -> None:
    data = (10 * np.arange(3)[:, None] + np.arange(4)[None, :]).astype(np.float32)  # 3 x 4
    u = np.array([0.0, 3.0, 1.4, 1.6, -0.4, 3.4, -1.0, 4.0, 1.0, 1.0, -1.0, 1.0])
    v = np.array([0.0, 2.0, 0.6, 1.4, 2.4, -0.4, 1.0, 1.0, -1.0, 3.0, -1.0, 1.0])
    out = _sample(data, u, v)
    want = [0, 23, 11, 12, 20, 3] + [math.nan] * 5 + [11]
    np.testing.assert_array_equal(out, np.array(want, np.float32))
    assert out.shape == u.shape


@pytest.mark.parametrize(
    ("profile", "expected"),
    [
        ([5, 5, 5, 0, 5], 2),  # ends before the first sample below
        ([0, 5, 0], 1),  # the first sample (the start) is not tested
        ([5, 0], 0),
        ([5, 1, 0], 1),  # a sample at the threshold stays in
        ([5, 5, 5], 2),  # the run may end with the profile
        ([5, math.nan, 5, 0], 2),
        ([5, math.nan, math.nan, 5, 0], 3),  # a gap of two is crossed
        ([5, math.nan, math.nan, math.nan, 5], 0),  # a gap of three is not
        ([5, 5, math.nan, math.nan], 1),  # the run ends at its last sample above
        ([5, math.nan, math.nan, 5, math.nan, math.nan, 5, 0], 6),  # gaps are counted apart
    ],
)
def test_run_counts_the_samples_above_the_threshold(profile: list[float], expected: int) -> None:
    assert _run(np.array(profile, np.float64), 1.0) == expected


def test_run_gap_is_a_parameter() -> None:
    p = np.array([5, math.nan, math.nan, math.nan, 5, 0], np.float64)
    assert _run(p, 1.0, max_gap=3) == 4
    assert _run(p, 1.0, max_gap=2) == 0


def _patch(points: list[tuple[int, int]], size: int = 21) -> np.ndarray:
    data = np.zeros((size, size), np.float32)
    for u, v in points:
        data[v, u] = 1.0
    return data


def test_axis_yaw_is_normal_to_the_elongated_pixels() -> None:
    """A closing direction across a 3 px stripe through (10, 10), in the grasp convention
    (closing (cos, -sin) in pixels): u-stripe pi/2, v-stripe 0, the diagonals pi/4, 3pi/4."""
    pts = range(21)
    along_u = _patch([(u, v) for u in pts for v in (9, 10, 11)])
    along_v = _patch([(u, v) for v in pts for u in (9, 10, 11)])
    diag = _patch([(u, v) for u in pts for v in pts if abs(u - v) <= 1])
    anti = _patch([(u, v) for u in pts for v in pts if abs(u + v - 20) <= 1])
    for data, want in ((along_u, math.pi / 2), (along_v, 0.0), (diag, math.pi / 4)):
        assert _axis_yaw(data, 10.0, 10.0, 0.5, 6.0) == pytest.approx(want, abs=1e-9)
    # pixels at the threshold are the rod's
    assert _axis_yaw(along_u, 10.0, 10.0, 1.0, 6.0) == pytest.approx(math.pi / 2, abs=1e-9)
    assert _axis_yaw(anti, 10.0, 10.0, 0.5, 6.0) == pytest.approx(3 * math.pi / 4, abs=1e-9)
    # off the patch's centre and near the image's corner (the patch is clipped)
    assert _axis_yaw(along_v, 10.0, 2.0, 0.5, 6.0) == pytest.approx(0.0, abs=1e-9)
    assert _axis_yaw(along_u, 2.0, 10.0, 0.5, 6.0) == pytest.approx(math.pi / 2, abs=1e-9)
    assert _axis_yaw(diag, 18.0, 18.0, 0.5, 6.0) == pytest.approx(math.pi / 4, abs=1e-9)


def test_axis_yaw_counts_the_connected_pixels_in_its_disc() -> None:
    """Five pixels in a row, the end ones exactly ``r`` from the centre, are a rod (five is
    enough, however thin); four are not, nor is a square, nor pixels not connected."""
    line5 = _patch([(u, 10) for u in range(8, 13)])
    assert _axis_yaw(line5, 10.0, 10.0, 0.5, 2.0) == pytest.approx(math.pi / 2, abs=1e-9)
    assert _axis_yaw(line5, 10.0, 10.0, 0.5, 1.9) is None  # the end pixels drop out
    assert _axis_yaw(line5.T, 10.0, 10.0, 0.5, 2.0) == pytest.approx(0.0, abs=1e-9)
    top = _patch([(10, v) for v in range(5)])  # from the image's first row
    assert _axis_yaw(top, 10.0, 2.0, 0.5, 2.0) == pytest.approx(0.0, abs=1e-9)
    assert _axis_yaw(top.T, 2.0, 10.0, 0.5, 2.0) == pytest.approx(math.pi / 2, abs=1e-9)
    assert _axis_yaw(_patch([(u, 10) for u in range(8, 12)]), 10.0, 10.0, 0.5, 2.0) is None
    square = _patch([(u, v) for u in range(6, 15) for v in range(6, 15)])
    assert _axis_yaw(square, 10.0, 10.0, 0.5, 6.0) is None
    # a vertical line through the centre, a long horizontal one 2 px away (not connected)
    apart = _patch([(10, v) for v in range(6, 15)] + [(u, 12) for u in range(21)])
    apart[11, 10] = 0.0
    assert _axis_yaw(apart, 10.0, 8.0, 0.5, 6.0) == pytest.approx(0.0, abs=1e-9)


def test_axis_yaw_needs_twice_the_variance_along_the_rod() -> None:
    """A 7 x 5 px rectangle has variances (49 - 1) / 12 = 4 and (25 - 1) / 12 = 2 along its
    sides: exactly twice, elongated; a 7 x 6 one (4 and 35/12) is not."""
    r75 = _patch([(u, v) for u in range(7, 14) for v in range(8, 13)])
    assert _axis_yaw(r75, 10.0, 10.0, 0.5, 10.0) == pytest.approx(math.pi / 2, abs=1e-9)
    r57 = _patch([(u, v) for u in range(8, 13) for v in range(7, 14)])
    assert _axis_yaw(r57, 10.0, 10.0, 0.5, 10.0) == pytest.approx(0.0, abs=1e-9)
    r76 = _patch([(u, v) for u in range(7, 14) for v in range(8, 14)])
    assert _axis_yaw(r76, 10.0, 10.0, 0.5, 10.0) is None


def test_axis_yaw_ignores_missing_pixels() -> None:
    """Missing pixels (NaN) are not the rod's, even where the threshold is below zero."""
    data = np.full((21, 21), np.nan, np.float32)
    data[9:12] = 1.0
    assert _axis_yaw(data, 10.0, 10.0, 0.5, 6.0) == pytest.approx(math.pi / 2, abs=1e-9)
    assert _axis_yaw(data, 10.0, 10.0, -0.5, 6.0) == pytest.approx(math.pi / 2, abs=1e-9)


def _rect_pixels(
    u: float, v: float, yaw: float, offset: float, length: float, width: float
) -> set[tuple[int, int]]:
    """The pixels (u, v) whose height ``_rect_max`` takes: one marked pixel at a time."""
    seen = set()
    for pv in range(20):
        for pu in range(20):
            data = np.zeros((20, 20), np.float32)
            data[pv, pu] = 1.0
            if _rect_max(data, u, v, yaw, offset, length, width) == 1.0:
                seen.add((pu, pv))
    return seen


def test_rect_max_covers_the_rectangle_and_no_more() -> None:
    """From (10, 10), 3 px along the closing direction, 4 px long and 2 px wide: with
    half-pixel samples rounded to the nearest pixel, the pixels 1..5 px along and up to
    1 px across (ties round to even: 12.5 -> 12, 9.5 -> 10)."""
    assert _rect_pixels(10, 10, 0.0, 3.0, 4.0, 2.0) == {
        (u, v) for u in range(11, 16) for v in range(9, 12)
    }
    # half-pixel extents: every pixel the samples (half a pixel apart) fall in
    assert _rect_pixels(10, 10, 0.0, 0.0, 3.0, 3.0) == {
        (u, v) for u in range(8, 13) for v in range(8, 13)
    }
    # closing along -v (yaw pi/2), the jaw along +u
    assert _rect_pixels(10, 10, math.pi / 2, 3.0, 4.0, 2.0) == {
        (u, v) for u in range(9, 12) for v in range(5, 10)
    }


def test_rect_max_is_nan_off_the_image_or_on_unknown_pixels() -> None:
    """Samples may reach half a pixel beyond the outer pixels' centres, not more."""
    data = np.ones((20, 20), np.float32)
    ok = [(1.5, 10.0, 0.0), (17.5, 10.0, 0.0), (10.0, 1.5, math.pi / 2), (10.0, 17.5, math.pi / 2)]
    for u, v, yaw in ok:  # 4 px long along the closing direction: to -0.5 or 19.5
        assert _rect_max(data, u, v, yaw, 0.0, 4.0, 0.0) == 1.0
    out = [(1.0, 10.0, 0.0), (18.0, 10.0, 0.0), (10.0, 1.0, math.pi / 2), (10.0, 18.0, math.pi / 2)]
    for u, v, yaw in out:
        assert math.isnan(_rect_max(data, u, v, yaw, 0.0, 4.0, 0.0))
    for u, v in ((10.0, 1.5), (10.0, 17.5)):  # 4 px wide along the jaw (v at yaw 0)
        assert _rect_max(data, u, v, 0.0, 0.0, 0.0, 4.0) == 1.0
    for u, v in ((10.0, 1.0), (10.0, 18.0)):
        assert math.isnan(_rect_max(data, u, v, 0.0, 0.0, 0.0, 4.0))
    data[5:15, 5:15] = np.nan
    with warnings.catch_warnings():
        warnings.simplefilter("error")  # no "All-NaN slice" warning either
        assert math.isnan(_rect_max(data, 10.0, 10.0, 0.3, 0.0, 6.0, 6.0))
    data[14, 14] = 0.25
    assert _rect_max(data, 10.0, 10.0, 0.0, 0.0, 8.0, 8.0) == 0.25


def test_config_bounds() -> None:
    """The config checks accept their bounds and reject what lies beyond them."""
    for n in (2, 360):
        assert RefineConfig(n_directions=n).n_directions == n
    for n in (1, 361):
        with pytest.raises(UntwineError, match="n_directions must be in 2..360"):
            RefineConfig(n_directions=n)
    for name in ("seed_radius", "axis_radius", "rod_depth", "max_rod_width", "width_step"):
        assert getattr(RefineConfig(**{name: 1e-6}), name) == 1e-6
        for bad in (0.0, -0.001, math.nan, math.inf):
            with pytest.raises(UntwineError, match=f"refine {name} must be a positive length"):
                RefineConfig(**{name: bad})
    RefineConfig(min_below_centre=0.0)
    RefineConfig(min_below_centre=0.5, tip_below_centre=0.5)
    msg = r"^refine needs 0 <= min_below_centre <= tip_below_centre$"
    for lo, hi in ((-0.1, 0.5), (0.6, 0.5)):
        with pytest.raises(UntwineError, match=msg):
            RefineConfig(min_below_centre=lo, tip_below_centre=hi)


def _same_section(got: RodSection | None, want: RodSection) -> None:
    assert got is not None
    assert (got.u, got.v) == pytest.approx((want.u, want.v), abs=1e-9)
    assert got.yaw == pytest.approx(want.yaw, abs=1e-9)
    assert got.width == pytest.approx(want.width, rel=1e-12)
    assert got.top == pytest.approx(want.top, rel=1e-6)


def test_rod_section_of_a_bar_is_its_centre_line_and_width() -> None:
    """Grasps on the bar, off its centre line, and off the bar (its edge within the seed
    radius): the section is centred on row 80 at the grasp's column, across the bar."""
    across_u, across_v = math.pi / 2, 0.0  # bars along u and along v
    for u, v in ((80, 80), (70, 78), (90, 83), (80, 70), (100, 91)):
        _same_section(_section(_bar(), u, v), RodSection(u, 80, across_u, BAR_W, BAR_W))
    for u, v in ((80, 80), (78, 70), (83, 90), (70, 80), (91, 100)):  # the same, transposed
        _same_section(_section(_bar().T, u, v), RodSection(80, v, across_v, BAR_W, BAR_W))


@pytest.mark.parametrize("transpose", [False, True])
def test_rod_section_reaches_exactly_the_seed_radius(transpose: bool) -> None:
    """The rod's edge 6 px (the 3 mm seed radius) from the grasp, on either side: found;
    7 px: no rod."""

    def at(u: float, v: float) -> RodSection | None:
        return _section(_bar().T, v, u) if transpose else _section(_bar(), u, v)

    for v in (69, 91):  # rows 75 and 85 are 6 px away
        sec = at(80, v)
        assert sec is not None and sec.width == pytest.approx(BAR_W)
        assert (sec.v if not transpose else sec.u) == pytest.approx(80.0, abs=1e-9)
    for v in (68, 92):
        assert at(80, v) is None
    for v in (68.5, 91.5):  # 6.5 px
        assert at(80, v) is None


def test_rod_section_sees_the_first_row_and_column() -> None:
    """A 1 px rod in the image's first row (column), 6 px from the grasp."""
    data = np.zeros(SIZE, np.float32)
    data[0] = BAR_W
    sec = _section(data, 80, 6)
    assert sec is not None and sec.v == pytest.approx(0.0, abs=1e-9)
    assert sec.width == pytest.approx(2 * PS)  # the run reaches the image's edge
    sec = _section(data.T, 6, 80)
    assert sec is not None and sec.u == pytest.approx(0.0, abs=1e-9)


@pytest.mark.parametrize("transpose", [False, True])
def test_rod_section_slides_back_along_the_rod(transpose: bool) -> None:
    """The top nearest the grasp is a bump 6 px along the rod from it: the section is
    measured there and slid back along the rod to the grasp's position along it."""
    data = _bar()
    data[80, 74] = 0.0065  # on the bar's centre line, 6 px to the left of (80, 80)
    if transpose:
        data = data.T
    want = RodSection(80, 80, 0.0 if transpose else math.pi / 2, BAR_W, 0.0065)
    _same_section(_section(data, 80, 80), want)


def test_rod_section_top_ends_with_the_section() -> None:
    """Measured at a bump 5 px along the rod and slid back to the grasp (80, 81): the top is
    the section's highest point there, not that of a pixel just beyond its edge (row 74;
    one at column 70 as well keeps the pixels symmetric about the bump)."""
    data = _bar()
    data[80, 75] = 0.0065
    data[74, 70] = data[74, 80] = 0.007
    _same_section(_section(data, 80, 81), RodSection(80, 80, math.pi / 2, BAR_W, 0.0065))


@pytest.mark.parametrize("transpose", [False, True])
def test_rod_section_top_is_the_highest_point_of_the_cross_section(transpose: bool) -> None:
    """A bar 4 mm high with a 5 mm ridge on its centre line: seen from a grasp 10 px off
    the centre line (the seed disc reaches only the bar's edge) the top is the ridge's,
    and rods beside the bar beyond its edges do not count; nor does the seed disc alone
    find a highest point on the bar's far edge."""

    def check(data: np.ndarray, u: float, v: float, top: float) -> None:
        if transpose:
            sec = _section(data.T, v, u)
            _same_section(sec, RodSection(80, u, 0.0, BAR_W, top))
        else:
            _same_section(_section(data, u, v), RodSection(u, 80, math.pi / 2, BAR_W, top))

    data = _bar(0.004)
    data[80] = 0.005
    check(data, 80, 70, 0.005)
    data[70:73] = 0.02  # 2 px beyond the edges, on both sides
    data[88:91] = 0.02
    check(data, 80, 80, 0.005)
    edge = _bar()
    edge[75] = 0.006  # the highest point is on the far edge
    check(edge, 80, 84, 0.006)


def test_rod_section_top_of_a_diagonal_rod() -> None:
    """A rod along the image's diagonal, 17 diagonals (12 px) wide, raised along one edge;
    from a grasp on the other edge (10 px away: outside the seed disc) the top is the
    raised edge's, the section runs across the rod through its centre line."""
    vv, uu = np.mgrid[0 : SIZE[0], 0 : SIZE[1]]
    data = np.where(np.abs(uu - vv) <= 8, 0.005, 0.0).astype(np.float32)
    data[(uu - vv <= -7) & (uu - vv >= -8)] = 0.007
    sec = _section(data, 84, 77)
    assert sec is not None
    assert sec.top == pytest.approx(0.007, rel=1e-6)
    assert sec.yaw == pytest.approx(math.pi / 4, abs=1e-9)
    assert abs(sec.u - sec.v) / math.sqrt(2) < 0.75  # on the centre line u = v
    assert abs(sec.width / PS - 17 / math.sqrt(2)) <= 1.0


def test_rod_section_is_measured_at_the_grasp() -> None:
    """A rod along v, 11 px wide from row 77 on and 7 px above: measured at the grasp (row
    80), not where the seed disc reaches the narrow part (row 74)."""
    data = np.zeros(SIZE, np.float32)
    data[77:, 75:86] = BAR_W
    data[:77, 77:84] = BAR_W
    _same_section(_section(data, 80, 80), RodSection(80, 80, 0.0, BAR_W, BAR_W))


def test_rod_section_of_a_short_piece_tries_every_direction() -> None:
    """A piece 14 px long and 11 px wide is not elongated enough for its principal axis
    (variances 16.25 and 10): of the 36 directions the shortest run is across it."""
    data = np.zeros(SIZE, np.float32)
    data[75:86, 73:87] = BAR_W
    _same_section(_section(data, 80, 80), RodSection(80, 80, math.pi / 2, BAR_W, BAR_W))
    _same_section(_section(data.T, 80, 80), RodSection(80, 80, 0.0, BAR_W, BAR_W))


def test_rod_section_width_and_height_limits() -> None:
    """``max_rod_width`` and ``min_top`` are inclusive bounds; a 41 px (20.5 mm) bar and a
    block are no rods."""
    assert _section(_bar(), 80, 80, max_rod_width=11 * PS) is not None
    assert _section(_bar(), 80, 80, max_rod_width=10.5 * PS) is None
    assert _section(_bar(rows=(60, 100)), 80, 80) is None
    block = np.zeros(SIZE, np.float32)
    block[20:140, 20:140] = 0.01
    assert _section(block, 80, 80) is None
    block[:21] = 0.0  # on its edge: the run across is one-sided, and still too long
    assert _section(block, 80, 21) is None
    top = float(np.float32(BAR_W))
    assert _section(_bar(), 80, 80, min_top=top) is not None
    assert _section(_bar(), 80, 80, min_top=math.nextafter(top, 1.0)) is None
    assert _section(np.zeros(SIZE, np.float32), 80, 80) is None


def _same_grasp(
    got: Grasp, yaw: float, width: float, height: float, u: float = 80.0, v: float = 80.0
) -> None:
    assert (got.u, got.v) == pytest.approx((u, v), abs=1e-9)
    assert got.yaw == pytest.approx(yaw, abs=1e-9)
    assert got.width == pytest.approx(width, rel=1e-9)
    assert got.height == pytest.approx(height, abs=1e-7)
    assert got.score == 0.6


def test_refine_grasp_on_a_bar_is_exact() -> None:
    """Across the bar, on its centre line, open to the bar plus 4 mm each side, the tips half
    a radius below the centre line; the world position follows (origin at pixel (0, 0))."""
    r = _refined(_bar())
    _same_grasp(r, math.pi / 2, SNUG, BAR_TIP)
    assert r.position == pytest.approx((80 * PS, -80 * PS, BAR_TIP))
    t = _refined(_bar().T, 70, 60)
    _same_grasp(t, 0.0, SNUG, BAR_TIP, u=80, v=60)
    assert t.position == pytest.approx((80 * PS, -60 * PS, BAR_TIP))
    # a detected grasp deeper than that is kept as deep, down to the floor margin
    frame = DepthFrame(_bar(), pixel_size=PS)
    for height, want in ((0.001, 0.001), (0.0001, 0.0005)):
        g = refine_grasp(Grasp(80, 80, 0.0, 0.04, height, 0.6), frame)
        _same_grasp(g, math.pi / 2, SNUG, want)


def test_refine_grasp_uses_the_given_config_and_gripper() -> None:
    _same_grasp(
        _refined(_bar(), config=RefineConfig(width_margin=0.003)),
        math.pi / 2,
        BAR_W + 0.006,
        BAR_TIP,
    )
    g = Grasp(80, 80, 0.0, 0.04, 0.003, 0.6)
    frame = DepthFrame(_bar(), pixel_size=PS)
    assert refine_grasp(g, frame, config=RefineConfig(max_rod_width=0.005)) is g  # no rod
    # tips at exactly the highest allowed level (min_below_centre == tip_below_centre)
    cfg = RefineConfig(min_below_centre=0.3, tip_below_centre=0.3)
    _same_grasp(_refined(_bar(), config=cfg), math.pi / 2, SNUG, 0.5 * BAR_W * 0.7)
    # a gripper that opens exactly to the snug width, and one that opens less
    exact = GripperModel(max_opening=11 * PS + 2 * 0.004)
    _same_grasp(_refined(_bar(), gripper=exact), math.pi / 2, SNUG, BAR_TIP)
    narrow = GripperModel(max_opening=SNUG - 0.0001)
    assert refine_grasp(g, frame, gripper=narrow) is g


@pytest.mark.parametrize(
    ("rows", "cols"),
    [((55, 59), (86, 91)), ((102, 106), (70, 75))],  # under the -v finger, under the +v one
)
def test_refine_grasp_tips_clear_what_lies_under_one_finger(
    rows: tuple[int, int], cols: tuple[int, int]
) -> None:
    """A 1.5 mm object under the outer corner of one snug finger (which spans rows 54..66 or
    94..106 and columns 70..90): the tips stay 0.5 mm above it."""
    data = _bar()
    data[rows[0] : rows[1], cols[0] : cols[1]] = 0.0015
    _same_grasp(_refined(data), math.pi / 2, SNUG, 0.0015 + 0.0005)


@pytest.mark.parametrize(("slab", "refined"), [(0.0019, True), (0.0022, False)])
def test_refine_grasp_tips_stay_below_the_centre_line(slab: float, refined: bool) -> None:
    """The bar in a trench in a slab: the fingers stand on the slab, 0.5 mm above it, which
    is allowed up to a tenth of a radius below the centre line (2.475 mm)."""
    data = _bar()
    data[:70] = slab
    data[91:] = slab
    g = Grasp(80, 80, 0.0, 0.04, 0.003, 0.6)
    r = refine_grasp(g, DepthFrame(data, pixel_size=PS))
    if refined:
        _same_grasp(r, math.pi / 2, SNUG, slab + 0.0005)
    else:
        assert r is g


def test_refine_grasp_opens_wider_to_clear_a_strip_beside_the_rod() -> None:
    """A strip over rows 65..66 (inside the snug finger, rows 54..66; the next opening's
    finger spans rows 52..64): one width step wider, straight across. A gripper that opens
    only to the snug width finds no grasp (every turn lands on the strip too)."""
    data = _bar()
    data[65:67] = 0.01
    _same_grasp(_refined(data), math.pi / 2, SNUG + 0.002, BAR_TIP)
    g = Grasp(80, 80, 0.0, 0.04, 0.003, 0.6)
    snug_only = GripperModel(max_opening=11 * PS + 2 * 0.004)
    assert refine_grasp(g, DepthFrame(data, pixel_size=PS), gripper=snug_only) is g


@pytest.mark.parametrize("rows", [(54, 67), (94, 107)])
def test_refine_grasp_keeps_the_fingers_off_unknown_pixels(rows: tuple[int, int]) -> None:
    """No known pixel under the snug finger on either side (a depth dropout): one width step
    wider, where the finger has known pixels at its outer edge. (The finger on the +v side
    over unknown pixels was once accepted: ``max`` of the two fingers dropped its NaN.)"""
    data = _bar()
    data[rows[0] : rows[1], 70:91] = np.nan
    _same_grasp(_refined(data), math.pi / 2, SNUG + 0.002, BAR_TIP)


@pytest.mark.parametrize(("wall", "refined"), [(15, False), (14, True)])
@pytest.mark.parametrize("side", ["-v", "+v"])
def test_refine_grasp_palm_reaches_the_footprint_plus_the_margin(
    wall: int, refined: bool, side: str
) -> None:
    """The palm reaches 57 mm / 2 + 4 mm = 65 px from the centre along the closing direction
    (row 15 or 145): a wall up to that row stops every grasp, one a pixel short does not."""
    data = _bar()
    if side == "-v":
        data[: wall + 1] = 0.05
    else:
        data[160 - wall :] = 0.05
    g = Grasp(80, 80, 0.0, 0.04, 0.003, 0.6)
    r = refine_grasp(g, DepthFrame(data, pixel_size=PS))
    if refined:
        _same_grasp(r, math.pi / 2, SNUG, BAR_TIP)
    else:
        assert r is g


def test_refine_grasp_palm_is_wider_than_the_fingers() -> None:
    """A post beside the jaw (columns 96..103; the fingers span 70..90, the 24 mm palm
    56..104) stops the grasp, at every turn."""
    data = _bar()
    data[56:65, 96:104] = 0.05
    g = Grasp(80, 80, 0.0, 0.04, 0.003, 0.6)
    assert refine_grasp(g, DepthFrame(data, pixel_size=PS)) is g


def test_refine_grasp_palm_on_unknown_ground_keeps_the_grasp() -> None:
    """The bar 40 px from the image's edge: the fingers fit, the palm (65 px) leaves it."""
    data = _bar(rows=(35, 45))
    frame = DepthFrame(data, pixel_size=PS)
    assert rod_section(frame, 80, 40) is not None
    g = Grasp(80, 40, 0.0, 0.04, 0.003, 0.6)
    assert refine_grasp(g, frame) is g


def test_refine_grasp_turns_when_straight_across_collides() -> None:
    """A post at columns 90..91, rows 46..54, under the outer corner of the straight finger
    at every opening: turned by 10 degrees either way the snug fingers clear it, and the
    first turn tried, +10 degrees, is taken (it costs as much as -10)."""
    data = _bar()
    data[46:55, 90:92] = 0.01
    _same_grasp(_refined(data), math.pi / 2 + math.radians(10), SNUG, BAR_TIP)


def test_refine_grasp_turn_is_returned_in_zero_to_pi() -> None:
    """The bar along v (across: yaw 0) and a post over rows 90..91, columns 40..66: straight
    and turned by +10 degrees the fingers land on it, by -10 they clear it: yaw 170 deg."""
    data = _bar()
    data[40:67, 90:92] = 0.01
    _same_grasp(_refined(data.T), math.pi - math.radians(10), SNUG, BAR_TIP)


def test_refine_grasp_without_world_coordinates() -> None:
    """A pinhole frame without a pose (no world coordinates): the grasp has no position."""
    from untwine.vision.depth import CameraIntrinsics

    k = CameraIntrinsics(fx=1000.0, fy=1000.0, cx=80.0, cy=80.0, width=160, height=160)
    frame = DepthFrame(np.float32(0.5) - _bar(), intrinsics=k)  # 0.5 mm per pixel at 0.5 m
    r = refine_grasp(Grasp(80, 80, 0.0, 0.04, 0.003, 0.6), frame)
    _same_grasp(r, math.pi / 2, SNUG, BAR_TIP)
    assert r.position is None


@pytest.mark.parametrize(("post", "refined"), [(34.75, False), (34.5, True)])
def test_refine_grasp_palm_touching_counts_as_a_collision(post: float, refined: bool) -> None:
    """In binary-exact units (pixels of 2**-11 m, a 2**-6 m insertion depth) the tips lie
    11 * 0.25 px above the floor; a post beside the jaw exactly an insertion depth above
    them (34.75 px) stops the palm, 0.25 px lower it does not."""
    ps = 2.0**-11
    data = _bar(11 * ps)
    data[56:65, 96:104] = post * ps
    frame = DepthFrame(data, pixel_size=ps)
    gm = GripperModel(insertion_depth=2.0**-6)
    g = Grasp(80, 80, 0.0, 0.04, 0.003, 0.6)
    r = refine_grasp(g, frame, gripper=gm)
    if refined:
        _same_grasp(r, math.pi / 2, 11 * ps + 0.008, 2.75 * ps)
    else:
        assert r is g


# ---------------------------------------------------------------------------
# The pads' faces (pads_hold): a tilted connector's ridge looks like a rod from above.


def _ridge(slope_deg: float, top: float = 0.012, rows: int | None = None) -> np.ndarray:
    """A ridge along u through row 80: its faces fall at ``slope_deg`` from ``top`` to the
    floor (a box lying on an edge, seen from above)."""
    v = np.arange(SIZE[0], dtype=np.float64)[:, None]
    h = top - np.abs(v - 80.0) * PS * math.tan(math.radians(slope_deg))
    return np.broadcast_to(np.clip(h, 0.0, None), SIZE).astype(np.float32)


def _across_ridge(tip: float, width: float = 0.02) -> Grasp:
    return Grasp(80.0, 80.0, math.pi / 2, width, tip, 0.7)


def test_bilinear_interpolates_between_pixels_and_is_nan_at_the_edge() -> None:
    data = np.array([[0.0, 1.0], [2.0, 3.0]], np.float32)
    x = _bilinear(data, np.array([0.0, 0.5, 0.25, 1.0]), np.array([0.0, 0.5, 0.0, 0.0]))
    assert x[:3] == pytest.approx([0.0, 1.5, 0.25])
    assert math.isnan(x[3])  # no pixel to the right of column 1
    data[1, 1] = np.nan
    assert math.isnan(_bilinear(data, np.array([0.5]), np.array([0.5]))[0])


@pytest.mark.parametrize(
    ("slope", "holds"), [(25.0, False), (45.0, False), (65.0, True), (80.0, True)]
)
def test_pads_hold_only_on_faces_steeper_than_the_cone(slope: float, holds: bool) -> None:
    """Closing across a ridge 4 mm below its crest: the pads meet its faces, held only when
    they are steeper than the default 55 degrees."""
    frame = DepthFrame(_ridge(slope), pixel_size=PS)
    assert pads_hold(_across_ridge(0.008), frame) is holds


def test_pads_hold_follows_the_configured_slope() -> None:
    frame = DepthFrame(_ridge(35.0), pixel_size=PS)
    g = _across_ridge(0.008)
    assert pads_hold(g, frame, config=RefineConfig(min_face_slope_deg=30.0))
    assert not pads_hold(g, frame, config=RefineConfig(min_face_slope_deg=40.0))


def test_pads_hold_on_a_round_rod_below_its_centre_line() -> None:
    """A 5 mm rod: its sides are a step in the height map wherever the tips go below its
    top; tips above everything meet nothing."""
    frame = _rods([_rod_line(0.0)])
    for tip in (0.0005, 0.0015, 0.0035):
        assert pads_hold(Grasp(CENTRE[0], CENTRE[1], math.pi / 2, 0.014, tip, 0.7), frame)
    assert not pads_hold(Grasp(CENTRE[0], CENTRE[1], math.pi / 2, 0.014, 0.0051, 0.7), frame)


def test_pads_do_not_hold_on_the_top_of_a_box_wider_than_the_jaw() -> None:
    """A box's top tilted by 10 degrees across the jaw and wider than it: one pad meets the
    top face itself, not a side."""
    v = np.arange(SIZE[0], dtype=np.float64)[:, None]
    top = 0.02 + (v - 80.0) * PS * math.tan(math.radians(10.0))
    data = np.broadcast_to(top, SIZE).astype(np.float32)
    assert not pads_hold(_across_ridge(0.0195, width=0.03), DepthFrame(data, pixel_size=PS))


def test_pads_hold_looks_across_the_whole_pad() -> None:
    """Closing along v with a 10 mm pad: a rod along u that starts 3 mm to the side of the
    closing line (its end 0.5 mm from it) runs under the pad's edge and is met; one that
    starts 8.5 mm to the side (its end 6 mm off) is missed, and the pads meet nothing."""
    for start, holds in ((0.003, True), (0.0085, False)):
        frame = _rods([np.array([[start, 0.0], [start + 0.02, 0.0]])])
        g = Grasp(CENTRE[0], CENTRE[1], math.pi / 2, 0.014, 0.0015, 0.7)
        assert pads_hold(g, frame) is holds


def test_refine_grasp_does_not_take_a_shallow_ridge_for_a_rod() -> None:
    """From above, a 35-degree ridge's top 3 mm is 8.6 mm wide, as narrow as a rod; the
    refinement finds no grasp whose pads meet a steep face and keeps the detected grasp,
    which the pad test refuses too. A 70-degree ridge is refined as a rod."""
    g = Grasp(80.0, 80.0, math.pi / 2 + 0.2, 0.03, 0.008, 0.6)  # about across the ridge
    shallow = DepthFrame(_ridge(35.0), pixel_size=PS)
    assert rod_section(shallow, 80.0, 80.0) is not None
    assert refine_grasp(g, shallow) is g
    assert not pads_hold(g, shallow)
    steep = DepthFrame(_ridge(70.0), pixel_size=PS)
    r = refine_grasp(g, steep)
    assert r is not g and pads_hold(r, steep)
    assert _across(r.yaw, 0.0) < 25.0


def test_policy_passes_over_a_grasp_whose_pads_cannot_hold() -> None:
    """FGE ranks a grasp on the ridge's face first; refined, no grasp there holds, so the
    policy takes the next candidate that does: the rod, closed across. ``refine=False``
    keeps Domae's first grasp."""
    obs = Observation(frame=ridge_and_rod())
    raw = make_policy("fge", refine=False)
    raw.act(obs)
    first = raw.last.grasp
    assert first is not None and first.v < 90  # on the ridge
    fine = make_policy("fge")
    a = fine.act(obs)
    g = fine.last.grasp
    assert a is not None and g is not None
    assert abs(g.u - 119.5) < 2 and g.v > 130  # on the rod
    assert _across(g.yaw, math.pi / 2) < 6.0
    k = fine.last.info["passed_over"]
    assert k >= 1 and fine.last.candidates[k] is g
    assert all(
        not pads_hold(refine_grasp(c, obs.frame), obs.frame) for c in raw.last.candidates[:k]
    )
    assert a.z == pytest.approx(g.height)


# Exact cases for the pad test's mutants (issue 18).


def test_pad_test_config_bounds() -> None:
    for ok in (0.5, 89.5):
        assert RefineConfig(min_face_slope_deg=ok).min_face_slope_deg == ok
    for bad in (0.0, 90.0, -10.0, float("nan")):
        with pytest.raises(UntwineError, match="min_face_slope_deg"):
            RefineConfig(min_face_slope_deg=bad)
    assert RefineConfig(face_rise=1e-4).face_rise == 1e-4
    for bad in (0.0, -0.001, float("inf"), float("nan")):
        with pytest.raises(UntwineError, match="face_rise"):
            RefineConfig(face_rise=bad)


def test_bilinear_matches_an_independent_interpolation_inside_and_is_nan_at_the_far_edge() -> None:
    from scipy.ndimage import map_coordinates

    rng = np.random.default_rng(5)
    data = rng.random((6, 7)).astype(np.float32)
    u = rng.uniform(0.0, 5.99, 40)
    v = rng.uniform(0.0, 4.99, 40)
    want = map_coordinates(data.astype(np.float64), [v, u], order=1)
    assert _bilinear(data, u, v) == pytest.approx(want, abs=1e-6)
    # a sample on the last column or row has no neighbour beyond it
    edge = _bilinear(data, np.array([6.0, 2.5, -0.1]), np.array([2.5, 5.0, 1.0]))
    assert np.isnan(edge).all()


def _two_faced_ridge(left: float, right: float) -> np.ndarray:
    """A ridge along u through row 80 whose face toward lower v falls at ``left`` degrees and
    the one toward higher v at ``right`` degrees."""
    v = np.arange(SIZE[0], dtype=np.float64)[:, None]
    slope = np.where(v < 80.0, math.tan(math.radians(left)), math.tan(math.radians(right)))
    h = 0.012 - np.abs(v - 80.0) * PS * slope
    return np.broadcast_to(np.clip(h, 0.0, None), SIZE).astype(np.float32)


def test_pads_hold_needs_both_faces_steep() -> None:
    g = _across_ridge(0.008)
    assert pads_hold(g, DepthFrame(_two_faced_ridge(80.0, 80.0), pixel_size=PS))
    for left, right in ((80.0, 30.0), (30.0, 80.0)):
        assert not pads_hold(g, DepthFrame(_two_faced_ridge(left, right), pixel_size=PS))


def test_pads_hold_along_u_as_along_v() -> None:
    """Closing along u (yaw 0): a rod along v holds, a shallow ridge along v does not."""
    assert pads_hold(Grasp(80.0, 80.0, 0.0, 0.014, 0.0015, 0.7), _rods([_rod_line(math.pi / 2)]))
    ridge = DepthFrame(np.ascontiguousarray(_ridge(35.0).T), pixel_size=PS)
    assert not pads_hold(Grasp(80.0, 80.0, 0.0, 0.02, 0.008, 0.7), ridge)


def test_pads_start_at_the_opening_and_fully_open_without_one() -> None:
    """A rod in the middle and, 12-20 mm to one side, a shallow ramp as high as the tips:
    pads opened 14 mm start inside the ramp's reach and meet the rod; fully open (45 mm,
    ``width=None``) they meet the ramp first."""
    data = _rods([_rod_line(0.0)]).data.copy()
    v = np.arange(SIZE[0], dtype=np.float64)
    ramp = np.clip((v - (CENTRE[1] + 24.0)) * PS * math.tan(math.radians(20.0)), 0.0, 0.004)
    ramp[v > CENTRE[1] + 40.0] = 0.0
    data = np.maximum(data, ramp[:, None].astype(np.float32))
    frame = DepthFrame(data, pixel_size=PS)
    assert pads_hold(Grasp(CENTRE[0], CENTRE[1], math.pi / 2, 0.014, 0.0015, 0.7), frame)
    assert not pads_hold(Grasp(CENTRE[0], CENTRE[1], math.pi / 2, None, 0.0015, 0.7), frame)


def test_unknown_pixels_are_no_material_for_the_pads() -> None:
    """Depth dropouts beside a shallow ridge are not a face: the pads pass them and meet
    the ridge's faces, which do not hold."""
    data = _ridge(35.0).copy()
    data[:50] = np.nan
    data[111:] = np.nan
    assert not pads_hold(_across_ridge(0.008, width=0.04), DepthFrame(data, pixel_size=PS))


def test_tips_level_with_the_top_meet_no_face() -> None:
    """A flat bar 5.5 mm high: tips at its top leave nothing to rise (False), 1 mm lower
    the bar's sides are met (True)."""
    frame = DepthFrame(_bar(), pixel_size=PS)
    assert not pads_hold(Grasp(80.0, 80.0, math.pi / 2, 0.014, BAR_W, 0.7), frame)
    assert pads_hold(Grasp(80.0, 80.0, math.pi / 2, 0.014, BAR_W - 0.001, 0.7), frame)


def test_pads_hold_sees_a_rod_under_either_edge_of_the_pad() -> None:
    for sign in (1.0, -1.0):
        frame = _rods([np.array([[sign * 0.003, 0.0], [sign * 0.023, 0.0]])])
        assert pads_hold(Grasp(CENTRE[0], CENTRE[1], math.pi / 2, 0.014, 0.0015, 0.7), frame)


# Exact cases for the pad test's survivors of the 2026-12-23 run (issue 18): where the
# pads start and stop, the band's edges, levels met at float equality.


def _flat_map(data: np.ndarray) -> DepthFrame:
    return DepthFrame(np.asarray(data, np.float32), pixel_size=PS)


def _pads(u: float = 50.0, v: float = 30.0, width: float = 0.02, tip: float = 0.002) -> Grasp:
    """Closing along u (yaw 0), the pads' band along v."""
    return Grasp(u=u, v=v, yaw=0.0, width=width, height=tip, score=1.0)


def test_a_pad_that_meets_nothing_before_the_centre_cannot_pinch() -> None:
    """A wall whose face lies one pixel past the centre (pixels u >= 51): the pad on the
    other side sweeps to the centre over bare floor, so nothing is pinched; the wall on the
    near side of the centre is the mirror case."""
    d = np.zeros((60, 100))
    d[:, 51:] = 0.010
    assert not pads_hold(_pads(), _flat_map(d))
    d = np.zeros((60, 100))
    d[:, :50] = 0.010
    assert not pads_hold(_pads(), _flat_map(d))


def test_the_pads_meet_a_wall_exactly_under_the_centre() -> None:
    """A one-pixel wall at the centre (10 mm, tips at 8 mm): both pads reach it only at the
    centre itself, where the profile is already 1.5 mm over the tips."""
    d = np.zeros((60, 100))
    d[:, 50] = 0.010
    assert pads_hold(_pads(tip=0.008), _flat_map(d))


@pytest.mark.parametrize(("row", "held"), [(40, True), (41, False), (20, True), (19, False)])
def test_the_pads_band_reaches_half_a_finger_either_side(row: int, held: bool) -> None:
    """A 10 mm finger's band spans v = 30 +- 10 px inclusive: a bar along u in row 40 or 20
    is under the pads, one in row 41 or 19 is not."""
    d = np.zeros((60, 100))
    d[row, :] = 0.010
    assert pads_hold(_pads(tip=0.007), _flat_map(d)) is held


def _bar_between_ridges(
    shape: tuple[int, int], bar: tuple[int, int], ridges: list[float], slope: float = 35.0
) -> np.ndarray:
    """A 5 mm flat-topped bar along v over columns ``bar`` (end exclusive) between ridges
    4 mm high along v at columns ``ridges``, their faces ``slope`` degrees steep."""
    u = np.arange(float(shape[1]))[None, :]
    d = np.zeros(shape)
    for c in ridges:
        d = np.maximum(
            d, np.clip(0.004 - np.abs(u - c) * PS * math.tan(math.radians(slope)), 0.0, None)
        )
    d[:, bar[0] : bar[1]] = np.maximum(d[:, bar[0] : bar[1]], 0.005)
    return d


def test_the_pads_start_at_the_grasp_s_opening() -> None:
    """Opened 13 mm around the bar the pads start clear of the ridges 15 mm to either side
    and meet the bar's faces; opened 45 mm they meet the ridges' 35-degree faces first."""
    frame = _flat_map(_bar_between_ridges((60, 100), (45, 56), [20.0, 80.0]))
    assert pads_hold(_pads(width=0.013, tip=0.001), frame)
    assert not pads_hold(_pads(width=0.045, tip=0.001), frame)


def test_the_refined_grasp_is_tested_at_its_own_opening() -> None:
    """Between ridges 20 mm to either side the bar (5.5 mm) is refined from a fully open
    grasp to the snug opening, 13.5 mm, at which the pads pinch it; fully open they would
    not."""
    frame = _flat_map(_bar_between_ridges((160, 160), (75, 86), [40.0, 120.0]))
    g = refine_grasp(_pads(u=81.0, v=80.0, width=0.045), frame)
    assert (g.u, g.v, g.yaw, g.width) == (80.0, 80.0, 0.0, pytest.approx(0.0135))
    assert g.height == pytest.approx(0.000875, abs=1e-6)
    assert pads_hold(g, frame) and not pads_hold(dataclasses.replace(g, width=0.045), frame)


def test_a_grasp_closing_along_the_rod_is_turned_across_it() -> None:
    """The rod of ``ridge_and_rod`` (along v at u = 119.5): a grasp closing along it, 1.25 px
    off its centre line, comes out closing across it (yaw 0), centred, snug."""
    g = Grasp(u=121.0, v=170.0, yaw=math.pi / 2, width=0.02, height=0.001, score=0.8)
    r = refine_grasp(g, ridge_and_rod())
    assert (r.u, r.v, r.yaw) == (pytest.approx(119.75), 170.0, 0.0)
    assert r.width == pytest.approx(0.01325) and r.height == pytest.approx(0.001)


def test_a_plateau_level_with_the_tips_gives_the_pads_nothing_to_rise_on() -> None:
    top = float(np.float32(0.005))
    assert not pads_hold(_pads(tip=top), _flat_map(np.full((60, 100), top)))


def _stair(step: float) -> np.ndarray:
    """A wall 8 mm high over |u - 50| <= 5 px on a step of ``step`` m over 5 < |u - 50| <= 12."""
    u = np.abs(np.arange(100.0) - 50.0)[None, :]
    d = np.where(u <= 5, 0.008, np.where(u <= 12, step, 0.0))
    return np.broadcast_to(d, (60, 100)).copy()


def test_a_step_exactly_at_the_tips_height_is_where_the_pads_meet_material() -> None:
    """The pads meet the step (level with the tips) 7 px before the wall: the profile then
    rises 3 mm only 3.5 mm further in, too shallow to pinch."""
    tip = float(np.float32(0.002))
    assert not pads_hold(_pads(tip=tip), _flat_map(_stair(tip)))


def test_a_step_exactly_at_the_rise_counts_as_the_face() -> None:
    """Tips at 2^-9 m with a face rise of 2^-9 m: a step at exactly 2^-8 m is the rise,
    reached half a pixel after the pads meet it (exact floats)."""
    cfg = RefineConfig(face_rise=2.0**-9)
    assert pads_hold(_pads(tip=2.0**-9), _flat_map(_stair(2.0**-8)), config=cfg)


def test_the_refinement_s_pad_test_uses_its_own_settings_and_gripper() -> None:
    """Ridges 12.5 mm either side of the bar: with 30-degree faces allowed the pads may
    close on the ridges' 35-degree faces, and a 35.5 mm grasp takes bar and ridges; under
    the default 55 degrees no opening holds. With 50-degree ridges 10 mm either side, a
    gripper of 4 mm fingers finds no opening whose pads pinch (judged with 10 mm pads,
    its 29.5 mm opening would pass)."""
    g = _pads(u=81.0, v=80.0)
    frame = _flat_map(_bar_between_ridges((160, 160), (75, 86), [55.0, 105.0]))
    lax = refine_grasp(g, frame, config=RefineConfig(min_face_slope_deg=30.0))
    assert lax is not g and lax.width == pytest.approx(0.0355)
    assert refine_grasp(g, frame) is g
    frame = _flat_map(_bar_between_ridges((160, 160), (75, 86), [60.0, 100.0], slope=50.0))
    assert refine_grasp(g, frame, gripper=GripperModel(finger_width=0.004)) is g


def test_a_grasp_at_the_bar_s_edge_is_tested_on_the_centre_line() -> None:
    """Detected 6 px off the bar's centre line (row 86, its edge), the grasp is refined onto
    the centre line (row 80) straight across, its pads tested there: where it was detected
    the far pad would meet nothing before the grasp's centre."""
    d = np.zeros(SIZE, np.float32)
    d[75:86] = 0.0055  # rows 75-85
    g = Grasp(80.0, 86.0, math.pi / 2, 0.04, 0.003, 0.6)
    r = refine_grasp(g, DepthFrame(d, pixel_size=PS))
    assert (r.u, r.v, r.yaw) == (80.0, 80.0, pytest.approx(math.pi / 2))
    assert r.width == pytest.approx(SNUG)


def test_a_trial_whose_pads_fail_goes_on_to_wider_openings() -> None:
    """A bar along v (columns 75-85) with a shallow wedge (2 mm over 4.5 mm: 24 degrees)
    leaning on its right side and a 4 mm wall at columns 110-112: straight across, the snug
    opening's right pad meets the wedge's shallow face, openings that put a finger on the
    wall collide, and the first opening past the wall (32.25 mm) pinches bar, wedge and wall.
    Only the straight turn is allowed here."""
    u = np.arange(float(SIZE[1]))[None, :]
    d = np.zeros(SIZE)
    d[:, 75:86] = 0.005
    wedge = np.clip(0.002 * (95 - u) / 9.0, 0.0, 0.002)
    wedge[:, :86] = 0.0
    d = np.maximum(d, np.broadcast_to(wedge, SIZE))
    d[:, 110:113] = 0.004
    g = Grasp(80.0, 80.0, 0.0, 0.045, 0.003, 0.6)
    r = refine_grasp(g, _flat_map(d), config=RefineConfig(yaw_offsets_deg=(0.0,)))
    assert r is not g and r.yaw == 0.0 and r.width == pytest.approx(0.03225)
    assert not pads_hold(dataclasses.replace(r, width=SNUG), _flat_map(d))


def test_a_palm_that_collides_at_one_opening_may_clear_at_a_wider_one() -> None:
    """Posts 21.4 mm high 58-63 px either side of the bar, in the palm's reach (65 px) but
    beyond every finger (57 px): at the snug opening the tips sit at 1.375 mm and the palm,
    20 mm above them, would hit the posts; at 15.5 mm both fingers stand on 1 mm plateaus
    (from 27 px out), the tips rise to 1.5 mm, and the palm clears them (21.5 mm)."""
    d = _bar()  # rows 75-85
    d[:53], d[108:] = 0.001, 0.001
    d[17:21, 70:90] = d[140:144, 70:90] = 0.0214
    g = Grasp(80.0, 80.0, 0.0, 0.04, 0.003, 0.6)
    r = refine_grasp(g, DepthFrame(d, pixel_size=PS))
    assert r is not g and r.yaw == pytest.approx(math.pi / 2)
    assert r.width == pytest.approx(SNUG + 0.002) and r.height == pytest.approx(0.0015)
