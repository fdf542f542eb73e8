"""FGE: the fast detector held against the reference, hand cases, bad input, real images."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from conftest import REAL_HEIGHT_RANGE, REAL_PIXEL_SIZE, real_images
from untwine.errors import UntwineError
from untwine.vision import fge
from untwine.vision.depth import DepthFrame
from untwine.vision.draw import finger_corners
from untwine.vision.grasp import GripperModel
from untwine.vision.io import load_depth
from untwine.vision.synthetic import random_scene, render_tubes

CFG = fge.FGEConfig(work_pixel_size=None)


@pytest.fixture(autouse=True)
def _fresh_templates() -> None:
    """Every test builds its templates anew: the cache would otherwise carry templates
    from an earlier test (or, under mutation testing, from the unmutated code)."""
    fge._templates_cached.cache_clear()


def _rod(angle: float, size: int = 120, pixel_size: float = 0.001) -> DepthFrame:
    d = np.array([np.cos(angle), np.sin(angle)]) * 0.03
    h, _ = render_tubes([np.array([-d, d])], 0.003, pixel_size, (size, size), base=[0.0])
    return DepthFrame(h, pixel_size=pixel_size)


@pytest.mark.parametrize("seed", [0, 1])
def test_fast_matches_reference(seed: int) -> None:
    """Exact agreement away from the border (a template's reach), where the chained
    dilations of the fast version see fewer pixels than the correlation."""
    frame, _ = random_scene(seed, n_parts=5, size=(128, 128), pixel_size=0.001)
    fast, _, _ = fge.graspability(frame, config=CFG)
    ref, _, _ = fge.graspability_reference(frame, config=CFG)
    np.testing.assert_array_equal(fast.levels, ref.levels)
    reach = int(np.ceil((GripperModel().footprint / 2) / 0.001)) + 1
    inner = (slice(reach, -reach), slice(reach, -reach))
    np.testing.assert_array_equal(fast.score[inner] > 0, ref.score[inner] > 0)
    np.testing.assert_allclose(fast.score[inner], ref.score[inner], atol=1e-5)
    np.testing.assert_allclose(fast.level[inner], ref.level[inner], atol=1e-7)


@pytest.mark.parametrize("yaw", list(np.arange(8) * np.pi / 8))
def test_digital_templates_cover_the_rotated_rectangles(yaw: float) -> None:
    """The digital templates contain (almost all of) the ideal rotated rectangles, so
    the fast detector never misses material that the paper's templates would see."""
    g = fge._PixelGripper.of(GripperModel(), 0.001)
    t = fge.templates(yaw, g)
    r = 40
    contact = fge._mask(t.contact, r)
    ideal = fge.rect_mask(yaw, 0.0, g.opening - 1, g.width - 1, r)
    assert not (ideal & ~contact).any()
    assert (contact & ideal).sum() / (contact | ideal).sum() > 0.85
    fingers = fge._mask(t.fingers, r)
    ideal = fge.rect_mask(yaw, g.finger_centre, g.thickness - 1, g.width - 1, r) | fge.rect_mask(
        yaw, -g.finger_centre, g.thickness - 1, g.width - 1, r
    )
    assert (ideal & ~fingers).sum() <= 0.02 * ideal.sum()
    assert (fingers & ideal).sum() / (fingers | ideal).sum() > 0.55


@pytest.mark.parametrize("angle", [0.0, 0.4, 1.2, 2.0])
def test_single_rod_grasped_across_its_middle(angle: float) -> None:
    frame = _rod(angle)
    grasps = fge.detect_grasps(frame, config=CFG)
    assert grasps
    g = grasps[0]
    # the jaws close across the rod: closing direction perpendicular to it
    rod_yaw = angle % np.pi  # world yaw, like the grasp's
    diff = abs(((g.yaw - rod_yaw) % np.pi) - np.pi / 2)
    assert diff <= np.pi / 8 + 1e-9
    assert frame.data[int(round(g.v)), int(round(g.u))] > 0.003  # centre on the rod
    assert 0 < g.height < 0.006 and 0 < g.width <= GripperModel().max_opening
    assert 0 < g.score <= 1


def test_fingers_never_land_on_material() -> None:
    frame, _ = random_scene(3, n_parts=10, size=(200, 200), pixel_size=0.001)
    gripper = GripperModel()
    for g in fge.detect_grasps(frame, config=CFG):
        _assert_collision_free(frame, g, gripper, tolerance_px=1)


def test_mask_restricts_centres() -> None:
    frame, ids = random_scene(4, n_parts=8, size=(200, 200), pixel_size=0.001)
    mask = ids == 2
    grasps = fge.detect_grasps(frame, config=CFG, mask=mask)
    for g in grasps:
        assert mask[int(round(g.v)), int(round(g.u))]


def test_flat_image_has_no_grasp() -> None:
    assert fge.detect_grasps(DepthFrame(np.zeros((50, 50), np.float32), pixel_size=0.001)) == []


def test_work_resolution_reports_input_pixels() -> None:
    fine = _rod(0.3, size=240, pixel_size=0.0005)
    g = fge.detect_grasps(fine)[0]
    assert fine.data[int(round(g.v)), int(round(g.u))] > 0.003


def _assert_collision_free(frame: DepthFrame, g, gripper: GripperModel, tolerance_px: int) -> None:
    """No pixel under the open fingers is above the fingertips (shrunk by a pixel
    to allow for the detector's working resolution)."""
    import cv2

    h = np.nan_to_num(frame.data, nan=0.0)
    assert frame.pixel_size is not None
    open_g = type(g)(g.u, g.v, g.yaw, gripper.max_opening, g.height, g.score)
    for rect in finger_corners(open_g, gripper, frame.pixel_size):
        m = np.zeros(h.shape, np.uint8)
        cv2.fillPoly(m, [np.rint(rect).astype(np.int32)], 1)
        if tolerance_px:
            m = cv2.erode(m, np.ones((2 * tolerance_px + 1,) * 2, np.uint8))
        under = h[m > 0]
        assert under.size == 0 or under.max() <= g.height + 1e-6, (under.max(), g.height)


@pytest.mark.parametrize("path", real_images(), ids=lambda p: p.name)
def test_real_images_give_grasps_on_objects(path) -> None:
    frame = load_depth(path, pixel_size=REAL_PIXEL_SIZE, height_range=REAL_HEIGHT_RANGE)
    grasps = fge.detect_grasps(frame)
    assert grasps, path.name
    valid = frame.data[frame.data > 0]
    floor = float(np.percentile(valid, 5))
    gripper = GripperModel()
    good = 0
    for g in grasps:
        centre = frame.data[int(round(g.v)), int(round(g.u))]
        if centre > floor + 0.005:
            _assert_collision_free(frame, g, gripper, tolerance_px=2)
            good += 1
    assert good >= 1


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    arrays(
        np.float32,
        st.tuples(st.integers(1, 48), st.integers(1, 48)),
        elements=st.floats(-1.0, 1.0, width=32) | st.sampled_from([np.nan, np.inf, 0.0, 0.02]),
    ),
    st.sampled_from([0.0005, 0.001, 0.003]),
)
def test_random_arrays_give_list_or_own_error(data: np.ndarray, pixel_size: float) -> None:
    try:
        frame = DepthFrame(data, pixel_size=pixel_size)
        grasps = fge.detect_grasps(frame)
    except UntwineError:
        return
    assert isinstance(grasps, list)
    for g in grasps:
        assert np.isfinite([g.u, g.v, g.yaw, g.width, g.height, g.score]).all()


# ------------------------------------------- the gripper and sweep settings matter
def _post(height: float, size: int = 120, side: int = 10) -> DepthFrame:
    """A square post ``side`` mm wide and ``height`` tall in the middle of a flat floor."""
    h = np.zeros((size, size), np.float32)
    lo = size // 2 - side // 2
    h[lo : lo + side, lo : lo + side] = height
    return DepthFrame(h, pixel_size=0.001)


def test_the_palm_keeps_the_fingertips_within_insertion_depth_of_the_top() -> None:
    """A 40 mm post: the fingers could close at the floor around it, but the palm would
    hit its top; the fingertips stay within ``insertion_depth`` of it."""
    frame = _post(0.040)
    for depth in (0.010, 0.020, 0.030):
        grasps = fge.detect_grasps(frame, GripperModel(insertion_depth=depth), CFG)
        assert grasps, depth
        for g in grasps:
            assert 0.040 - depth - 1e-6 <= g.height <= 0.040 - CFG.min_contact, (depth, g.height)
    # a long finger (deeper than the post is tall) reaches the floor
    deep = fge.detect_grasps(frame, GripperModel(insertion_depth=0.050), CFG)[0]
    assert deep.height < 0.005


@pytest.mark.parametrize("impl", [fge.graspability, fge.graspability_reference])
def test_contact_needs_min_contact_of_material_between_the_jaws(impl) -> None:
    """A 6 mm rod: the jaws close at least ``min_contact`` below its top, and a
    ``min_contact`` taller than the rod leaves nothing to grasp."""
    frame = _rod(0.0, size=100)
    top = float(frame.data.max())
    values = (0.001, 0.003, 0.004) if impl is fge.graspability else (0.003,)  # the slow one once
    for min_contact in values:
        cfg = fge.FGEConfig(work_pixel_size=None, min_contact=min_contact)
        maps, _, _ = impl(frame, config=cfg)
        graspable = maps.score > 0
        assert graspable.any(), min_contact
        assert maps.level[graspable].max() <= top - min_contact + 1e-7
    cfg = fge.FGEConfig(work_pixel_size=None, min_contact=top + 0.001)
    assert not (impl(frame, config=cfg)[0].score > 0).any()


def test_the_sweep_starts_min_contact_under_the_top_and_stops_at_the_floor_margin() -> None:
    """Fingertip heights by hand: a 10 mm post, a 1.5 mm step: 6.25, 4.75, 3.25, 1.75 mm."""
    frame = _post(0.010)
    cfg = fge.FGEConfig(work_pixel_size=None, floor_margin=0.0005)
    maps, _, _ = fge.graspability(frame, config=cfg)
    np.testing.assert_allclose(maps.levels, [0.00625, 0.00475, 0.00325, 0.00175], atol=1e-7)
    cfg = fge.FGEConfig(work_pixel_size=None, floor_margin=0.002)
    np.testing.assert_allclose(
        fge.graspability(frame, config=cfg)[0].levels, [0.00625, 0.00475, 0.00325], atol=1e-7
    )
    cfg = fge.FGEConfig(work_pixel_size=None, min_contact=0.005)
    np.testing.assert_allclose(
        fge.graspability(frame, config=cfg)[0].levels, [0.00425, 0.00275, 0.00125], atol=1e-7
    )
    # a tall pile: the step widens so that max_thresholds levels reach (within a step) the floor
    tall = fge.graspability(_post(0.200), config=CFG)[0].levels
    assert len(tall) == CFG.max_thresholds
    assert tall[0] == pytest.approx(0.200 - CFG.min_contact - CFG.threshold_step / 2, abs=1e-6)
    step = (tall[0] - CFG.floor_margin) / CFG.max_thresholds
    np.testing.assert_allclose(np.diff(tall), -step, atol=1e-6)
    assert CFG.floor_margin <= tall[-1] <= CFG.floor_margin + step + 1e-6


def test_the_floor_margin_keeps_the_fingertips_off_the_floor() -> None:
    frame = _rod(0.5, size=100)
    for margin in (0.0005, 0.001, 0.002):
        cfg = fge.FGEConfig(work_pixel_size=None, floor_margin=margin)
        grasps = fge.detect_grasps(frame, config=cfg)
        assert grasps and min(g.height for g in grasps) >= margin - 1e-7
    too_high = fge.FGEConfig(work_pixel_size=None, floor_margin=0.004)
    assert fge.detect_grasps(frame, config=too_high) == []


def test_ranking_discounts_deep_grasps_by_prefer_high() -> None:
    score = np.array([[1.0, 1.0, 0.5]], np.float32)
    level = np.array([[0.02, 0.01, 0.02]], np.float32)
    height = np.array([[0.02, 0.0, 0.0]], np.float32)
    maps = fge.GraspabilityMaps(score, np.zeros((1, 3), int), level, fge._yaws(1), level, height, 1)
    np.testing.assert_allclose(maps.ranking(0.5), [[1.0, 0.75, 0.5]])
    np.testing.assert_allclose(maps.ranking(1.0), [[1.0, 0.5, 0.5]])
    np.testing.assert_allclose(maps.ranking(0.0), score)


def test_prefer_high_ranks_a_part_on_a_plinth_before_the_same_part_on_the_floor() -> None:
    """Two equal rods, one on a 20 mm plinth lower in the image (rows rank later on a tie)."""
    h = np.zeros((200, 160), np.float32)
    h[110:190, 40:120] = 0.020
    line = np.array([[-0.02, 0.0], [0.02, 0.0]])
    rods, _ = render_tubes(
        [line + (0.0, 0.07), line + (0.0, -0.05)], 0.003, 0.001, h.shape, base=[0.0, 0.020]
    )
    frame = DepthFrame(np.maximum(h, rods), pixel_size=0.001)
    first = fge.detect_grasps(frame, config=CFG)[0]
    assert first.height > 0.020 and first.v > 110
    flat = fge.detect_grasps(frame, config=fge.FGEConfig(work_pixel_size=None, prefer_high=0.0))
    low = [g for g in flat if g.height < 0.010]
    high = [g for g in flat if g.height > 0.020]
    assert low and high and low[0].score == pytest.approx(high[0].score, abs=1e-6)


# ------------------------------------------------- templates and opening, exactly
def test_rect_mask_is_closed_on_its_bounds() -> None:
    # yaw 0: closing along +u, jaw along +v; 2 x 2 px around u = 2: u in 1..3, v in -1..1
    m = fge.rect_mask(0.0, 2.0, 2.0, 2.0, 4)
    dv, du = np.nonzero(m)
    assert sorted(set((du - 4).tolist())) == [1, 2, 3]
    assert sorted(set((dv - 4).tolist())) == [-1, 0, 1] and m.sum() == 9
    # yaw 90 degrees: closing along -v, the jaw along +u
    m = fge.rect_mask(np.pi / 2, 2.0, 2.0, 0.0, 4)
    dv, du = np.nonzero(m)
    assert (du - 4).tolist() == [0, 0, 0] and sorted((dv - 4).tolist()) == [-3, -2, -1]


def _near_hand(du, dv, yaw: float, g, pad: float) -> np.ndarray:
    """Offsets (du, dv) within ``pad`` px (per axis) of the opening or a finger rectangle."""
    closing, jaw = fge._axes(yaw)
    a = du * closing[0] + dv * closing[1]
    b = du * jaw[0] + dv * jaw[1]
    hand = np.abs(a) <= g.opening / 2 + pad
    for c in (-g.finger_centre, g.finger_centre):
        hand |= np.abs(a - c) <= g.thickness / 2 + pad
    return hand & (np.abs(b) <= g.width / 2 + pad)


@pytest.mark.parametrize(
    ("opening", "thickness", "width"), [(45.0, 6.0, 10.0), (20.0, 20.0, 1.0), (9.0, 1.0, 30.0)]
)
def test_footprint_holds_every_pixel_the_open_hand_touches(
    opening: float, thickness: float, width: float
) -> None:
    """The kernel of pixels a missing pixel must not touch: every pixel that the opening
    or a finger overlaps is in it, and none whose centre is farther than 0.75 px."""
    from types import SimpleNamespace

    g = fge._PixelGripper(opening, thickness, width, 0.02, (opening + thickness) / 2)
    r = int(opening + thickness + width) + 4  # a frame around any hand
    d = np.arange(-r, r + 1, dtype=np.float64)
    du, dv = np.meshgrid(d, d)
    sub = np.linspace(-0.5, 0.5, 9)
    for yaw in map(float, fge._yaws(8)):
        small = fge._Sweep._footprint(SimpleNamespace(g=g), yaw)  # type: ignore[arg-type]
        k = small.shape[0] // 2
        kernel = np.zeros((2 * r + 1, 2 * r + 1), np.uint8)
        kernel[r - k : r + k + 1, r - k : r + k + 1] = small
        touched = np.zeros(kernel.shape, bool)
        for su in sub:
            for sv in sub:
                touched |= _near_hand(du + su, dv + sv, yaw, g, 0.0)
        assert not (touched & (kernel == 0)).any(), yaw
        assert not ((kernel > 0) & ~_near_hand(du, dv, yaw, g, 0.75)).any(), yaw


def test_opening_spans_the_material_between_the_jaws() -> None:
    """Jaws 45 px apart, 10 px wide, closing along +u at (row 30, col 40): the opening
    is twice the farthest material from the centre, plus a pixel and two margins."""
    g = fge._PixelGripper.of(GripperModel(), 0.001)
    cfg = fge.FGEConfig()

    def opening(cols: slice, rows: slice = slice(None)) -> float:
        h = np.zeros((60, 80), np.float32)
        h[rows, cols] = 0.01
        return fge._opening(h, 30, 40, 0.0, 0.0, g, 0.001, cfg, 0.1)

    def width(reach: int) -> float:
        return 2 * reach * 0.001 + 0.001 + 2 * cfg.width_margin

    assert opening(slice(37, 44)) == pytest.approx(width(3))  # 7 px centred
    assert opening(slice(35, 42)) == pytest.approx(width(5))  # off centre: the far edge
    assert opening(slice(45, 46)) == pytest.approx(width(5))  # a 1 px strip
    assert opening(slice(19, 20)) == pytest.approx(width(21))  # by the left finger
    assert opening(slice(59, 60)) == pytest.approx(width(19))
    # material beyond the jaws does not count: nothing between them, the full opening
    for beyond in (slice(10, 17), slice(63, 70)):
        assert opening(beyond) == 0.1
    # anywhere across the finger width counts
    for rows in (slice(25, 27), slice(33, 36), slice(34, 35), slice(31, 32)):
        assert opening(slice(37, 44), rows) == pytest.approx(width(3)), rows
    assert opening(slice(0, 0)) == 0.1


# ------------------------------------------------- settings, digital lines, sweep, peaks
@pytest.mark.parametrize(
    ("name", "ok", "bad"),
    [
        ("n_orientations", [1, 180], [0, 181]),
        ("max_thresholds", [1, 1000], [0, 1001]),
        ("threshold_step", [1e-6], [0.0, -0.001, float("nan"), float("inf")]),
        ("blur_sigma", [1e-6], [0.0, float("nan")]),
        ("nms_radius", [1e-6], [0.0, float("nan")]),
        ("work_pixel_size", [None, 1e-6, 0.999], [0.0, 1.0, 1.5]),
        ("prefer_high", [0.0, 1.0], [-0.01, 1.01, 1.5]),
        ("top_k", [1], [0]),
        ("object_height", [0.0, 0.004], [-0.001, float("nan")]),
        ("object_radius", [0.0, 0.002], [-0.001, float("nan")]),
    ],
)
def test_config_bounds_are_inclusive_where_documented(name: str, ok: list, bad: list) -> None:
    for v in ok:
        assert getattr(fge.FGEConfig(**{name: v}), name) == v
    for v in bad:
        with pytest.raises(UntwineError, match=name):
            fge.FGEConfig(**{name: v})


def test_ranking_of_an_empty_or_flat_map_is_the_score_itself() -> None:
    def maps(height: np.ndarray) -> fge.GraspabilityMaps:
        score = np.full(height.shape, 0.5, np.float32)
        level = np.zeros(height.shape, np.float32)
        z = np.zeros(0)
        return fge.GraspabilityMaps(score, level.astype(int), level, z, z, height, 0.001)

    for height in (np.zeros((0, 0), np.float32), np.zeros((4, 4), np.float32)):
        m = maps(height)
        with np.errstate(all="raise"):  # no division by a zero top
            assert m.ranking(0.5) is m.score
    m = maps(np.full((4, 4), 0.01, np.float32))
    assert m.ranking(0.0) is m.score
    np.testing.assert_allclose(m.ranking(0.5), 0.25)  # level 0 at a 1 cm top: half


def _four_connected(points: np.ndarray) -> bool:
    cells = {tuple(p) for p in points.tolist()}
    seen, todo = set(), [next(iter(cells))]
    while todo:
        c = todo.pop()
        if c in seen:
            continue
        seen.add(c)
        for du, dv in ((1, 0), (-1, 0), (0, 1), (0, -1)):
            if (c[0] + du, c[1] + dv) in cells:
                todo.append((c[0] + du, c[1] + dv))
    return seen == cells


@settings(max_examples=60, deadline=None)
@given(st.floats(0.0, np.pi), st.floats(0.0, 120.0))
def test_a_digital_line_is_the_rounded_segment_four_connected(angle: float, length: float) -> None:
    """The pixels of a segment of ``length`` px centred on 0: the pixels of its two ends,
    4-connected (its Minkowski sums have no holes), nothing farther than a pixel from the
    segment."""
    d = np.array([np.cos(angle), np.sin(angle)])
    pts = fge._line_points(d, length)
    assert pts.dtype.kind == "i" and pts.shape[1] == 2
    cells = {tuple(p) for p in pts.tolist()}
    assert len(cells) == len(pts)  # unique rows
    t = np.linspace(-length / 2, length / 2, max(int(length * 50), 1) + 1)
    dense = np.rint(np.outer(t, d)).astype(int)
    ends = {tuple(dense[0].tolist()), tuple(dense[-1].tolist())}
    assert ends <= cells
    assert _four_connected(pts)
    # each pixel centre within a pixel of the segment
    s = np.clip(pts @ d, -length / 2, length / 2)
    assert np.all(np.linalg.norm(pts - np.outer(s, d), axis=1) <= 1.0 + 1e-9)


def test_digital_lines_by_hand() -> None:
    assert fge._line_points(np.array([1.0, 0.0]), 4.0).tolist() == [[x, 0] for x in range(-2, 3)]
    assert fge._line_points(np.array([0.0, 1.0]), 0.0).tolist() == [[0, 0]]
    assert fge._line_points(np.array([0.0, 1.0]), 2.0).tolist() == [[0, -1], [0, 0], [0, 1]]
    # a diagonal step takes the corner pixel too
    diag = fge._line_points(np.array([1.0, 1.0]) / np.sqrt(2), 2 * np.sqrt(2))
    assert {tuple(p) for p in diag.tolist()} == {(-1, -1), (0, -1), (0, 0), (1, 0), (1, 1)}


def test_a_kernel_is_ones_at_the_offsets_anchored_at_its_centre() -> None:
    k = fge._kernel(np.array([[2, 0], [0, -1]]))
    assert k.shape == (5, 5) and k.dtype == np.uint8
    assert set(np.unique(k).tolist()) == {0, 1} and k.sum() == 2
    assert k[2, 4] == 1 and k[1, 2] == 1  # [dv + r, du + r]
    empty = fge._kernel(np.zeros((0, 2), int))
    assert empty.shape == (1, 1) and empty.sum() == 0


def test_the_sweep_takes_the_deepest_level_in_lo_to_hi() -> None:
    """Levels 10, 8.5, 7, 5.5 mm: each pixel gets the deepest level h with lo <= h < hi."""
    levels = np.float32([0.010, 0.0085, 0.007, 0.0055])
    lo = np.float32([0.0, 0.0085, 0.0086, 0.007, 0.011, 0.0, 0.0060])
    hi = np.float32([1.0, 1.0, 1.0, 0.0085, 1.0, 0.0055, 0.0070])
    ok, deepest = fge._sweep(lo, hi, levels)
    assert ok.tolist() == [True, True, True, True, False, False, False]
    np.testing.assert_allclose(deepest, [0.0055, 0.0085, 0.010, 0.007, 0, 0, 0], atol=1e-8)
    assert deepest.dtype == np.float32
    # every level, exactly: lo on the level takes it (>=), hi on it does not (<)
    ok, deepest = fge._sweep(levels, levels + np.float32(0.001), levels)
    assert ok.all()
    np.testing.assert_allclose(deepest, levels, atol=1e-8)
    ok, _ = fge._sweep(levels - np.float32(0.001), levels, levels)
    assert not ok.any()  # the deepest level at or above lo is the level hi sits on
    # two levels: the step is theirs
    two = levels[:2]
    ok, deepest = fge._sweep(np.float32([0.0, 0.009]), np.float32([1.0, 1.0]), two)
    assert ok.all()
    np.testing.assert_allclose(deepest, [two[1], two[0]], atol=1e-8)
    # no level: nothing, in the shapes and types of the inputs
    ok, deepest = fge._sweep(np.zeros((2, 3), np.float32), np.ones((2, 3), np.float32), levels[:0])
    assert ok.shape == (2, 3) and ok.dtype == bool and not ok.any()
    assert deepest.shape == (2, 3) and deepest.dtype == np.float32 and not deepest.any()


def _peak_map(points: dict[tuple[int, int], float], shape=(30, 40)) -> np.ndarray:
    s = np.zeros(shape, np.float32)
    for (r, c), v in points.items():
        s[r, c] = v
    return s


def test_peaks_are_local_maxima_within_the_radius_then_suppressed_greedily() -> None:
    """Radius 3 px: a pixel is a peak when nothing within 3 px is higher, and of equal
    peaks the first in row order keeps its 3 px."""
    along_row = {(10, 10): 0.9, (10, 13): 0.85, (10, 16): 0.8, (10, 24): 0.8, (10, 28): 0.7}
    along_col = {(r, c): v for (c, r), v in along_row.items()}
    for pts, key in ((along_row, lambda p: p), (along_col, lambda p: p[::-1])):
        peaks = fge._peaks(_peak_map(pts, (40, 40)), 3.0, 0.25, 20)
        # (13) and (16) have a higher pixel 3 px away; (24) and (28) are 4 px apart
        assert [key(tuple(p)) for p in peaks.tolist()] == [(10, 10), (10, 24), (10, 28)]
    # ties: the first keeps a disc of 3 px (d^2 <= 9), row-major order
    ties = {(5, 5): 0.5, (5, 8): 0.5, (5, 12): 0.5, (7, 14): 0.5, (9, 5): 0.5, (12, 12): 0.5}
    ties |= {(20, 20): 0.5, (20, 26): 0.5, (21, 21): 0.5}
    peaks = fge._peaks(_peak_map(ties), 3.0, 0.25, 20)
    assert [tuple(p) for p in peaks.tolist()] == [
        (5, 5), (5, 12), (9, 5), (12, 12), (20, 20), (20, 26)
    ]  # fmt: skip
    # (5, 8): 3 px from (5, 5); (7, 14): (2, 2) from (5, 12); (21, 21) near (20, 20) only
    # many ties keep row-major order; top_k cuts exactly
    grid = {(r, c): 0.5 for r in range(2, 30, 5) for c in range(2, 40, 5)}
    peaks = fge._peaks(_peak_map(grid), 1.0, 0.25, 100)
    assert [tuple(p) for p in peaks.tolist()] == sorted(grid)
    assert len(fge._peaks(_peak_map(grid), 1.0, 0.25, 7)) == 7
    # a radius under a pixel is one pixel: peaks 2 px apart both count
    assert len(fge._peaks(_peak_map({(5, 5): 0.9, (5, 7): 0.8}), 0.4, 0.25, 20)) == 2
    # min_score is inclusive; nothing above it: an empty (0, 2) int array
    assert fge._peaks(_peak_map({(5, 5): 0.25}), 3.0, 0.25, 20).tolist() == [[5, 5]]
    empty = fge._peaks(_peak_map({(5, 5): 0.2}), 3.0, 0.25, 20)
    assert empty.shape == (0, 2) and empty.dtype.kind == "i"


def _maps_with(score: np.ndarray, pixel_size: float) -> fge.GraspabilityMaps:
    height = np.where(score > 0, np.float32(0.01), np.float32(0.0)).astype(np.float32)
    level = np.where(score > 0, np.float32(0.004), np.float32(0.0)).astype(np.float32)
    return fge.GraspabilityMaps(
        score, np.zeros(score.shape, int), level, fge._yaws(8), level[:0], height, pixel_size
    )


def test_grasps_from_maps_map_work_pixels_to_input_pixels_and_the_world() -> None:
    """A peak at work pixel (row 7, col 12) of a grid at half the input resolution is
    input pixel (14.5, 24.5) (u = (col + 0.5) / scale - 0.5), at the frame's world
    position; equal peaks closer than nms_radius (10 mm = 5 work px) count once."""
    score = _peak_map({(7, 12): 0.9, (7, 16): 0.9, (20, 30): 0.6}, (30, 40))
    maps = _maps_with(score, 0.002)
    frame = DepthFrame(np.zeros((60, 80), np.float32), pixel_size=0.001, origin=(0.1, 0.2))
    cfg = fge.FGEConfig(prefer_high=0.0)
    grasps = fge.grasps_from_maps(maps, frame, 0.5, config=cfg)
    assert [(g.u, g.v) for g in grasps] == [(24.5, 14.5), (60.5, 40.5)]
    assert grasps[0].score == pytest.approx(0.9) and grasps[0].height == pytest.approx(0.004)
    for g in grasps:
        assert g.position == pytest.approx(tuple(frame.grasp_to_world(g.u, g.v, g.height)))
    # at the input resolution the pixel is the work pixel
    same = fge.grasps_from_maps(_maps_with(score, 0.001), frame, 1.0, config=cfg)
    assert (same[0].u, same[0].v) == (12.0, 7.0)
    # a score passed in ranks instead of the maps'
    other = _peak_map({(20, 30): 0.9}, (30, 40))
    assert [
        (g.u, g.v) for g in fge.grasps_from_maps(maps, frame, 0.5, config=cfg, score=other)
    ] == [(60.5, 40.5)]
    # a frame without a world (an unposed camera) gives grasps without positions
    from untwine.vision.depth import CameraIntrinsics

    cam = DepthFrame(
        np.full((60, 80), 0.5, np.float32), intrinsics=CameraIntrinsics.from_fov(1.0, 80, 60)
    )
    assert not cam.height_map().knows_world
    assert all(g.position is None for g in fge.grasps_from_maps(maps, cam, 0.5, config=cfg))


def test_graspability_reports_its_stages_in_milliseconds() -> None:
    import time

    frame, _ = random_scene(0, n_parts=3, size=(96, 96), pixel_size=0.001)
    t0 = time.perf_counter()
    maps, _, _ = fge.graspability(frame, config=CFG)
    total = (time.perf_counter() - t0) * 1e3
    assert set(maps.timing_ms) == {"prepare", "graspability"}
    assert 0.01 < maps.timing_ms["prepare"] < total and 0.1 < maps.timing_ms["graspability"] < total


def _inside_spec(sweep: fge._Sweep, yaw: float) -> np.ndarray:
    """Work centres whose open fingers' corners all lie inside the input image."""
    rows, cols = sweep.height.shape
    in_rows, in_cols = sweep.input_shape
    gm = sweep.gripper
    out = np.zeros((rows, cols), bool)
    for r in range(rows):
        for c in range(cols):
            u = (c + 0.5) * in_cols / cols - 0.5
            v = (r + 0.5) * in_rows / rows - 0.5
            g = fge.Grasp(u, v, yaw, gm.max_opening, 0.0, 1.0)
            pts = np.concatenate(finger_corners(g, gm, sweep.input_ps))
            out[r, c] = bool(
                (pts[:, 0] >= -0.5 - 1e-6).all()
                and (pts[:, 0] <= in_cols - 0.5 + 1e-6).all()
                and (pts[:, 1] >= -0.5 - 1e-6).all()
                and (pts[:, 1] <= in_rows - 0.5 + 1e-6).all()
            )
    return out


@pytest.mark.parametrize(("size", "pixel_size"), [((70, 90), 0.001), ((140, 180), 0.0005)])
def test_valid_centres_keep_the_open_fingers_inside_the_image(size, pixel_size) -> None:
    """Material everywhere: a centre is valid exactly where both open fingers (drawn as
    ``draw.finger_corners`` draws them) lie inside the image, at native and at a coarser
    working resolution."""
    frame = DepthFrame(np.full(size, 0.01, np.float32), pixel_size=pixel_size)
    sweep = fge._Sweep(frame, None, fge.FGEConfig(), None)
    for oi, yaw in enumerate(map(float, sweep.yaws)):
        expected = _inside_spec(sweep, yaw)
        assert expected.any() and not expected.all()
        np.testing.assert_array_equal(sweep.valid(oi), expected, err_msg=f"yaw {yaw:.3f}")


def test_a_missing_pixel_under_any_part_of_the_open_hand_invalidates_the_centre() -> None:
    """One NaN pixel at (35, 45): a centre with a finger on it is invalid, one 40 px away
    along the jaw's closing line is valid, and the border stays invalid."""
    h = np.full((70, 90), 0.01, np.float32)
    h[35, 45] = np.nan
    sweep = fge._Sweep(DepthFrame(h, pixel_size=0.001), None, fge.FGEConfig(), None)
    fc = int(round(sweep.g.finger_centre))  # yaw 0 closes along +u
    ok = sweep.valid(0)
    assert not ok[35, 45] and not ok[35, 45 - fc] and not ok[35, 45 + fc]
    far = _inside_spec(sweep, 0.0)
    far[25:46, 45 - fc - 8 : 45 + fc + 9] = False  # the hand's reach around the NaN
    np.testing.assert_array_equal(ok[far], True)
    assert not ok[0].any() and not ok[:, 0].any()


def test_the_reference_takes_the_gripper_and_the_mask_it_is_given() -> None:
    """A narrower gripper and a mask: the reference agrees with the fast version (which
    takes them) away from the border, and a plateau exactly at a level of the sweep is
    not above it (``height > level``, in both)."""
    # min_contact off the step's multiples: the plateau ties with the fingers' levels only
    cfg = fge.FGEConfig(work_pixel_size=None, min_contact=0.0035)
    frame, _ = random_scene(3, n_parts=3, size=(72, 72), pixel_size=0.001)
    h = np.nan_to_num(frame.data.copy())
    mask = np.zeros(h.shape, bool)
    mask[:, :50] = True
    levels = fge._levels(h, cfg, mask)
    h[5:12, 5:67] = levels[len(levels) // 2]  # a plateau on a level, under some fingers
    frame = DepthFrame(h, pixel_size=0.001)
    np.testing.assert_array_equal(fge._levels(h, cfg, mask), levels)
    gripper = GripperModel(finger_width=0.006, max_opening=0.03)
    fast, _, _ = fge.graspability(frame, gripper, cfg, mask)
    ref, _, _ = fge.graspability_reference(frame, gripper, cfg, mask)
    reach = int(np.ceil((gripper.footprint / 2) / 0.001)) + 1
    inner = (slice(reach, -reach), slice(reach, -reach))
    assert (fast.score[inner] > 0).any() and not fast.score[:, 51:].any()
    np.testing.assert_array_equal(fast.score[inner] > 0, ref.score[inner] > 0)
    np.testing.assert_allclose(fast.level[inner], ref.level[inner], atol=1e-7)
    wide, _, _ = fge.graspability_reference(frame, None, cfg, None)
    assert not np.array_equal(wide.score > 0, ref.score > 0)


def test_the_sweep_ignores_an_empty_mask_and_is_float32_even_when_empty() -> None:
    """A mask with no pixel set leaves the sweep as without a mask (not an empty sweep
    from an empty region); a map too flat for any level gives an empty float32 sweep."""
    cfg = fge.FGEConfig(work_pixel_size=None)
    h = np.zeros((30, 30), np.float32)
    h[10:20, 10:20] = 0.02
    levels = fge._levels(h, cfg)
    assert len(levels) > 0
    np.testing.assert_array_equal(fge._levels(h, cfg, np.zeros(h.shape, bool)), levels)
    flat = fge._levels(np.full((30, 30), 0.001, np.float32), cfg)
    assert flat.shape == (0,) and flat.dtype == np.float32


def test_a_map_at_exactly_three_quarters_of_the_grid_is_not_resampled() -> None:
    """Resampling starts below 0.75 of the work grid's pixel: at exactly 0.75 mm the map
    is used as it is."""
    h = np.zeros((40, 40), np.float32)
    h[10:30, 18:22] = 0.01
    at = fge._prepare(DepthFrame(h, pixel_size=0.00075), fge.FGEConfig(), None)
    assert at.scale == 1.0 and at.height.shape == (40, 40) and at.pixel_size == 0.00075
    below = fge._prepare(DepthFrame(h, pixel_size=0.00074), fge.FGEConfig(), None)
    assert below.scale < 1.0 and below.height.shape == (30, 30)


def test_detect_grasps_opens_the_gripper_it_is_given_no_wider() -> None:
    """Two 3 mm rods 19 mm apart under a 20 mm gripper: the jaws close on one rod, and
    the other lies beyond the fingers, so it does not widen the opening (measured with the
    45 mm default gripper's reach it would: 45 mm)."""
    h = np.zeros((80, 80), np.float32)
    h[10:70, 39:42] = 0.01
    h[10:70, 58:61] = 0.01
    gripper = GripperModel(max_opening=0.02)
    grasps = fge.detect_grasps(DepthFrame(h, pixel_size=0.001), gripper, CFG)
    assert grasps and max(g.width for g in grasps) < 0.017


def test_opening_at_a_slant_counts_the_band_between_the_fingers_only() -> None:
    """Yaw pi/8 and 3 pi/8 (neither axis): a pixel t px along the closing direction and s
    px along the jaw from the centre (row 40, col 40) widens the opening to 2 t px, a
    pixel and two margins when |s| is within the finger's half width, and not at all
    beyond it; the opening reaches the fingers' inner faces (t = 22 of 22.5)."""
    g = fge._PixelGripper.of(GripperModel(), 0.001)
    cfg = fge.FGEConfig()

    def opening(yaw: float, t: float, s: float) -> float:
        closing, jaw = fge._axes(yaw)
        u, v = np.rint(np.array([40.0, 40.0]) + t * closing + s * jaw).astype(int)
        h = np.zeros((81, 81), np.float32)
        h[v, u] = 0.01
        return fge._opening(h, 40, 40, yaw, 0.0, g, 0.001, cfg, 0.1)

    for yaw in (np.pi / 8, 3 * np.pi / 8, 5 * np.pi / 8):
        for t, s in ((8.0, 3.0), (-8.0, -3.0), (12.0, -2.0), (22.0, 1.0)):
            want = 2 * abs(t) * 0.001 + 0.001 + 2 * cfg.width_margin
            assert opening(yaw, t, s) == pytest.approx(want, abs=0.0011), (yaw, t, s)
        for s in (6.5, -6.5):  # beyond the finger's half width (5 px)
            assert opening(yaw, 8.0, s) == 0.1, (yaw, s)


def test_opening_ignores_what_lies_outside_the_image_and_what_only_touches_the_level() -> None:
    """A centre near the left edge: samples past the edge see nothing (no wrap to the
    right edge); material exactly min_contact above the fingertips is not above them."""
    g = fge._PixelGripper.of(GripperModel(), 0.001)
    cfg = fge.FGEConfig()
    h = np.zeros((60, 80), np.float32)
    h[:, -6:] = 0.01  # the right edge, where negative columns would wrap
    h[-6:, :] = 0.01  # and the bottom, where negative rows would
    for yaw in (0.0, np.pi / 2, np.pi / 4):
        assert fge._opening(h, 3, 3, yaw, 0.0, g, 0.001, cfg, 0.1) == 0.1, yaw
    h = np.zeros((60, 80), np.float32)
    h[:, 74:79] = 0.01  # near the far edges along u and v: samples run past them
    h[53:58, :] = 0.01
    want = 2 * 2 * 0.001 + 0.001 + 2 * cfg.width_margin  # within the half-pixel rounding
    assert fge._opening(h, 20, 76, 0.0, 0.0, g, 0.001, cfg, 0.1) == pytest.approx(want, abs=0.0011)
    assert fge._opening(h, 55, 20, np.pi / 2, 0.0, g, 0.001, cfg, 0.1) == pytest.approx(
        want, abs=0.0011
    )
    exact = fge.FGEConfig(min_contact=0.00390625)  # 2^-8: exact in float32 and float64
    h = np.zeros((60, 80), np.float32)
    h[:, 38:43] = np.float32(0.00390625)
    assert fge._opening(h, 30, 40, 0.0, 0.0, g, 0.001, exact, 0.1) == 0.1
    h[:, 38:43] = np.float32(0.0040)
    assert fge._opening(h, 30, 40, 0.0, 0.0, g, 0.001, exact, 0.1) < 0.1


def test_the_grid_check_bounds_the_resampling_and_the_cell_count() -> None:
    """At most 64 input pixels per 1 mm work pixel along a side, at least 8 work cells:
    both bounds inclusive, each refusal naming its reason."""
    ok_fine = DepthFrame(np.zeros((640, 640), np.float32), pixel_size=0.001 / 64)
    fge._check_grid(ok_fine, 0.001)
    with pytest.raises(UntwineError, match="too fine"):
        fge._check_grid(DepthFrame(np.zeros((700, 700), np.float32), pixel_size=0.0009 / 64), 0.001)
    fge._check_grid(DepthFrame(np.zeros((8, 9), np.float32), pixel_size=0.001), 0.001)
    for shape in ((7, 9), (9, 7)):
        with pytest.raises(UntwineError, match="fewer than 8 cells"):
            fge._check_grid(DepthFrame(np.zeros(shape, np.float32), pixel_size=0.001), 0.001)
    fge._check_grid(DepthFrame(np.zeros((2, 2), np.float32), pixel_size=1e-6), None)  # native


@pytest.mark.parametrize(
    ("pixel_size", "reach"), [(0.0005, 3.25), (0.00025, 7.25), (0.001, 1.25), (0.0016, 0.0)]
)
def test_near_object_is_a_disc_of_the_object_radius_less_three_quarters_of_a_pixel(
    pixel_size: float, reach: float
) -> None:
    """One pixel of material exactly ``object_height`` (4 mm) high: the pixels whose
    centres lie within 2 mm less 0.75 px of it are near an object (under 1 px of reach:
    the pixel itself); a pixel 1 um lower, or unknown, is no object."""
    h = np.zeros((41, 41), np.float32)
    h[20, 20] = np.float32(0.004)
    h[0, 0] = np.float32(0.004) - np.float32(1e-6)
    h[40, 40] = np.nan
    near = fge._near_object(h, pixel_size, fge.FGEConfig())
    assert near.dtype == bool and near.shape == h.shape
    r, c = np.mgrid[0:41, 0:41]
    np.testing.assert_array_equal(near, (r - 20) ** 2 + (c - 20) ** 2 <= reach**2)


def test_prepare_refuses_what_is_not_a_height_map_or_a_mask_of_its_shape() -> None:
    with pytest.raises(UntwineError, match="FGE needs a DepthFrame"):
        fge._prepare(np.zeros((20, 20), np.float32), fge.FGEConfig(), None)  # type: ignore[arg-type]
    frame = DepthFrame(np.zeros((20, 30), np.float32), pixel_size=0.001)
    with pytest.raises(
        UntwineError, match=r"grasp mask has shape \(30, 20\), the image \(20, 30\)"
    ):
        fge._prepare(frame, fge.FGEConfig(), np.ones((30, 20), bool))


def test_prepare_at_the_native_resolution_fills_and_clips_only() -> None:
    h = np.full((20, 30), 0.01, np.float32)
    h[3, 4] = -0.002  # below the floor: no material, not a hole
    h[5, 6] = np.nan
    mask = np.zeros(h.shape, bool)
    mask[:, :10] = True
    p = fge._prepare(DepthFrame(h, pixel_size=0.001), fge.FGEConfig(), mask)
    assert p.height.dtype == np.float32 and p.height.shape == (20, 30)
    assert p.height[3, 4] == 0.0 and p.height[5, 6] == 0.0 and p.height[0, 0] == np.float32(0.01)
    assert p.scale == 1.0 and p.pixel_size == 0.001 and p.input_pixel_size == 0.001
    assert p.input_shape == (20, 30)
    assert p.mask is not None and (p.mask == mask).all()
    assert p.missing is not None and p.missing.sum() == 1 and p.missing[5, 6]
    assert p.near_object.all()  # material all round, within 2 mm of every pixel
    clean = fge._prepare(DepthFrame(np.abs(np.nan_to_num(h)), pixel_size=0.001), CFG, None)
    assert clean.missing is None and clean.mask is None


@pytest.mark.parametrize("pixel_size", [0.0005, 0.0004, 0.0007])
def test_prepare_resamples_a_fine_map_conservatively(pixel_size: float) -> None:
    """A map finer than 0.75 of the 1 mm grid is resampled onto it: the grid's pixel size
    and scale, every work pixel exactly the highest input pixel its footprint overlaps
    (conservative for the fingers' collisions), a work pixel touching a hole missing, the
    mask by nearest pixel, and near-object judged at the input resolution (within 2 mm of
    material). A dilation and an area resize left a work pixel 18 % lower than an input
    pixel wholly inside it at 0.7 mm, and a nearest-pixel resize missed holes covered in
    part; ``_block_max`` takes the cover exactly. The mask is read at the input pixel nearest
    each work pixel's centre (OpenCV's nearest-pixel resize read half a pixel off)."""
    rng = np.random.default_rng(int(pixel_size * 1e5))
    H, W = 150, 175
    fine = np.zeros((H, W), np.float32)
    for _ in range(12):  # blocks of material, 2-12 input px a side, 2-20 mm high
        r, c = rng.integers(0, H - 12), rng.integers(0, W - 12)
        fine[r : r + rng.integers(2, 13), c : c + rng.integers(2, 13)] = rng.uniform(0.002, 0.02)
    fine[70, 90] = np.nan
    mask = rng.random((H, W)) < 0.5  # a speckled mask: every work pixel reads its own
    p = fge._prepare(DepthFrame(fine, pixel_size=pixel_size), fge.FGEConfig(), mask)
    h_, w_ = p.height.shape
    assert (h_, w_) == (round(H * pixel_size / 0.001), round(W * pixel_size / 0.001))
    assert p.scale == pytest.approx(w_ / W) and p.pixel_size == pytest.approx(0.001, rel=0.01)
    assert p.input_shape == (H, W) and p.input_pixel_size == pixel_size
    assert p.height.dtype == np.float32 and np.isfinite(p.height).all()
    filled = np.nan_to_num(fine)
    sy, sx = H / h_, W / w_  # input pixels per work pixel
    for R in range(h_):
        for C in range(w_):
            r0, r1 = int(np.floor(R * sy + 1e-9)), int(np.ceil((R + 1) * sy - 1e-9))
            c0, c1 = int(np.floor(C * sx + 1e-9)), int(np.ceil((C + 1) * sx - 1e-9))
            assert p.height[R, C] == filled[r0:r1, c0:c1].max(), (R, C)
            # a work pixel is missing exactly when it covers part of a hole
            assert p.missing is not None
            assert p.missing[R, C] == np.isnan(fine[r0:r1, c0:c1]).any(), (R, C)
            cu, cv = (C + 0.5) * sx - 0.5, (R + 0.5) * sy - 0.5  # centre, input pixels
            assert p.mask is not None  # the mask is resampled too, not dropped
            assert p.mask[R, C] == mask[int(round(cv)), int(round(cu))], (R, C)
    # near an object: within object_radius (2 mm) of material 4 mm high, at input resolution
    solid = np.argwhere(filled >= 0.004)
    for R in range(h_):
        for C in range(w_):
            cu, cv = (C + 0.5) * sx - 0.5, (R + 0.5) * sy - 0.5
            d = np.sqrt(((solid - [cv, cu]) ** 2).sum(axis=1)).min() * pixel_size
            if p.near_object[R, C]:
                assert d <= 0.002 + 1e-9, (R, C, d)
            elif d <= 0.002 - 1.5 * pixel_size:
                raise AssertionError((R, C, d))


def test_the_grid_check_says_what_it_measured() -> None:
    import re

    fine = DepthFrame(np.zeros((700, 700), np.float32), pixel_size=0.0009 / 64)
    want = (
        "pixel size 1.40625e-05 m is too fine: FGE works on a 1 mm grid and resamples at "
        "most 64 pixels into one (at least 1.5625e-05 m)"
    )
    with pytest.raises(UntwineError, match=f"^{re.escape(want)}$"):
        fge._check_grid(fine, 0.001)
    with pytest.raises(UntwineError, match="too fine"):  # and every detection checks it
        fge.detect_grasps(fine)
    small = DepthFrame(np.zeros((7, 9), np.float32), pixel_size=0.001)
    want = (
        "the image spans only 9 x 7 mm at 0.001 m per pixel: fewer than 8 cells of FGE's "
        "1 mm grid (is the pixel size in metres?)"
    )
    with pytest.raises(UntwineError, match=f"^{re.escape(want)}$"):
        fge._check_grid(small, 0.001)
    with pytest.raises(UntwineError, match=r"^FGE needs a DepthFrame \(height map\)$"):
        fge.detect_grasps(np.zeros((20, 20), np.float32))  # type: ignore[arg-type]


def test_a_mask_of_zeros_and_ones_is_a_mask() -> None:
    frame, _ = random_scene(2, n_parts=4, size=(96, 96), pixel_size=0.001)
    mask = np.zeros(frame.shape, bool)
    mask[:, 40:] = True
    as_bool = fge.detect_grasps(frame, config=CFG, mask=mask)
    as_int = fge.detect_grasps(frame, config=CFG, mask=mask.astype(np.int64))
    assert as_bool and as_bool == as_int


def test_the_gripper_in_pixels_is_at_least_a_pixel_thick_and_wide() -> None:
    g = fge._PixelGripper.of(GripperModel(), 0.001)
    assert (g.opening, g.thickness, g.width, g.insertion) == (45.0, 6.0, 10.0, 0.02)
    assert g.finger_centre == pytest.approx(25.5)
    coarse = fge._PixelGripper.of(GripperModel(), 0.008)
    assert coarse.thickness == 1.0 and coarse.width == 1.25
    assert coarse.finger_centre == pytest.approx((45 / 8 + 1.0) / 2)


@pytest.mark.parametrize("pixel_size", [0.00076, 0.001, 0.0012, 0.003])
def test_a_map_not_finer_than_three_quarters_of_the_grid_is_used_as_it_is(pixel_size) -> None:
    h = np.zeros((40, 50), np.float32)
    h[10:20, 10:30] = 0.01
    p = fge._prepare(DepthFrame(h, pixel_size=pixel_size), fge.FGEConfig(), None)
    assert p.scale == 1.0 and p.pixel_size == pixel_size and p.height.shape == (40, 50)
    np.testing.assert_array_equal(p.height, h)


def test_the_sweep_starts_under_the_highest_point_inside_the_mask() -> None:
    """A wall 20 cm high outside the mask (a bin's rim drawn solid) does not stretch the
    sweep: it starts min_contact and half a step under the part inside, 1.5 mm apart."""
    h = np.zeros((80, 80), np.float32)
    h[30:50, 38:43] = 0.006
    h[:, :6] = 0.2
    mask = np.zeros(h.shape, bool)
    mask[:, 10:] = True
    maps, _, _ = fge.graspability(DepthFrame(h, pixel_size=0.001), config=CFG, mask=mask)
    cfg = fge.FGEConfig()
    assert maps.levels[0] == pytest.approx(0.006 - cfg.min_contact - 0.5 * cfg.threshold_step)
    assert maps.levels[0] - maps.levels[1] == pytest.approx(cfg.threshold_step)
    unmasked, _, _ = fge.graspability(DepthFrame(h, pixel_size=0.001), config=CFG)
    assert unmasked.levels[0] > 0.19


def test_the_maps_have_the_documented_types() -> None:
    frame, _ = random_scene(1, n_parts=3, size=(80, 80), pixel_size=0.001)
    for impl in (fge.graspability, fge.graspability_reference):
        maps, _, _ = impl(frame, config=CFG)
        assert maps.score.dtype == np.float32 and maps.level.dtype == np.float32
        assert maps.orientation.dtype.kind == "i" and maps.height.dtype == np.float32
        assert maps.score.max() > 0


def test_peaks_are_maxima_within_a_disc_not_a_square() -> None:
    """Peaks 4 px apart in rows and columns (5.7 px) with a 5 px radius: both are local
    maxima of a disc (a square window would hide the lower one) and both are kept."""
    s = np.zeros((40, 40), np.float32)
    s[10, 10], s[14, 14] = 1.0, 0.9
    assert fge._peaks(s, 5.0, 0.25, 10).tolist() == [[10, 10], [14, 14]]


def test_equal_peaks_keep_their_row_order_among_many() -> None:
    """289 peaks of two scores, shuffled: the higher ones first, each score's peaks in row
    order (a stable sort; NumPy's default quicksort is not stable for so many)."""
    pts = [(r, c) for r in range(5, 200, 12) for c in range(5, 200, 12)]
    levels = np.random.default_rng(0).choice([1.0, 0.5], len(pts))
    s = np.zeros((200, 200), np.float32)
    for (r, c), level in zip(pts, levels, strict=True):
        s[r, c] = level
    want = [list(p) for p, lv in zip(pts, levels, strict=True) if lv == 1.0]
    want += [list(p) for p, lv in zip(pts, levels, strict=True) if lv == 0.5]
    assert fge._peaks(s, 3.0, 0.25, 1000).tolist() == want


@pytest.mark.parametrize(
    ("ps", "inside", "outside"), [(0.001, (26, 34), (25, 35)), (0.0005, (20, 40), (19, 41))]
)
def test_the_opening_s_band_across_the_jaw_ends_where_its_half_pixel_samples_round(
    ps: float, inside: tuple[int, int], outside: tuple[int, int]
) -> None:
    """The band across the jaw is sampled every half pixel from -(w - 1) / 2 to (w - 1) / 2
    and rounded to rows (ties to even): a 10 px finger (1 mm pixels) covers rows 30 +- 4,
    a 20 px one (0.5 mm) rows 30 +- 10. A one-row strip between the jaws counts inside the
    band and not beyond it."""
    g = fge._PixelGripper.of(GripperModel(), ps)
    cfg = fge.FGEConfig()

    def opening(row: int) -> float:
        h = np.zeros((60, 200), np.float32)
        h[row, 38:43] = 0.01
        return fge._opening(h, 30, 40, 0.0, 0.0, g, ps, cfg, 0.1)

    for row in inside:
        assert opening(row) < 0.1, row
    for row in outside:
        assert opening(row) == 0.1, row


def test_the_opening_counts_material_in_the_image_s_first_row_and_column() -> None:
    """Centres 3 px from the left and top edges, closing towards them: a strip in column 0
    (row 0) is met by the half-pixel sample 3.5 px out (it rounds to the edge pixel)."""
    g = fge._PixelGripper.of(GripperModel(), 0.001)
    cfg = fge.FGEConfig()
    width = 2 * 3.5 * 0.001 + 0.001 + 2 * cfg.width_margin
    h = np.zeros((60, 80), np.float32)
    h[28:33, 0] = 0.01
    assert fge._opening(h, 30, 3, 0.0, 0.0, g, 0.001, cfg, 0.1) == pytest.approx(width)
    h = np.zeros((60, 80), np.float32)
    h[0, 38:43] = 0.01
    assert fge._opening(h, 3, 40, np.pi / 2, 0.0, g, 0.001, cfg, 0.1) == pytest.approx(width)


def test_orientations_that_tie_keep_the_first() -> None:
    """A 15 mm square block is symmetric under the mirror that maps yaw pi/8 to 7 pi/8: both
    score alike at its best centre, and the first orientation of the sweep is kept (a later
    one that only equals it does not take its place)."""
    d = np.zeros((80, 80), np.float32)
    d[33:48, 33:48] = 0.01
    g = fge.detect_grasps(DepthFrame(d, pixel_size=0.001))[0]
    assert (g.u, g.v) == (40.0, 40.0) and g.yaw == pytest.approx(np.pi / 8)


def test_graspability_s_stages_are_the_clock_s_intervals_in_milliseconds(monkeypatch) -> None:
    """With a clock that reads 1.0 s, 1.5 s and 2.25 s at the stages' ends, the stages took
    exactly 500 and 750 ms."""
    frame, _ = random_scene(0, n_parts=3, size=(96, 96), pixel_size=0.001)
    import itertools

    ticks = itertools.chain([1.0, 1.5, 2.25], itertools.count(3.0))  # then on, for pytest
    monkeypatch.setattr(fge.time, "perf_counter", lambda: next(ticks))
    maps, _, _ = fge.graspability(frame, config=CFG)
    assert maps.timing_ms == {"prepare": 500.0, "graspability": 750.0}
