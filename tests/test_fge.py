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
