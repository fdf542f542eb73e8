"""The first-ranked grasp, where a user looks: on an object, inside the image, on known data.

Both chapter-2 methods (FGE and the entanglement map), on every real bin image
in ``../shared/real-depth/`` (skipped when absent) and on synthetic scenes with
an empty border or parts running off the edge. The rules (thesis-agnostic, a
user's expectations): the grasp centre and both open finger rectangles lie
inside the image and on no missing pixel, and material at least 5 mm above
the floor lies within 2 mm of the centre.
"""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from conftest import REAL_DEPTH, REAL_HEIGHT_RANGE, REAL_PIXEL_SIZE
from untwine.vision.depth import DepthFrame
from untwine.vision.draw import finger_corners
from untwine.vision.emap import detect_emap_grasps
from untwine.vision.fge import FGEConfig, detect_grasps
from untwine.vision.grasp import Grasp, GripperModel
from untwine.vision.io import load_depth
from untwine.vision.synthetic import render_tubes

GRIPPER = GripperModel()


def first_grasp(frame: DepthFrame, method: str) -> Grasp:
    grasps = detect_grasps(frame) if method == "fge" else detect_emap_grasps(frame)[0]
    assert grasps, f"{method}: no grasp"
    return grasps[0]


def assert_on_object(frame: DepthFrame, g: Grasp, what: str) -> None:
    data = frame.data
    rows, cols = data.shape
    ps = float(frame.pixel_size)
    assert 0 <= g.u <= cols - 1 and 0 <= g.v <= rows - 1, (what, g.u, g.v)
    wide = Grasp(g.u, g.v, g.yaw, GRIPPER.max_opening, g.height, g.score)
    for rect in finger_corners(wide, GRIPPER, ps):
        assert rect[:, 0].min() >= -0.5 and rect[:, 0].max() <= cols - 0.5, (what, rect)
        assert rect[:, 1].min() >= -0.5 and rect[:, 1].max() <= rows - 0.5, (what, rect)
        m = np.zeros(data.shape, np.uint8)
        cv2.fillPoly(m, [np.rint(rect).astype(np.int32)], 1)
        assert np.isfinite(data[m > 0]).all(), (what, "a finger on missing data")
    vv, uu = np.mgrid[0:rows, 0:cols]
    near = (uu - g.u) ** 2 + (vv - g.v) ** 2 <= (0.002 / ps) ** 2
    top = float(np.nanmax(np.where(near, data, np.nan)))
    assert top >= 0.005, (what, f"highest material within 2 mm of the centre: {top * 1e3:.1f} mm")


def _real_images() -> list[Path]:
    return sorted(REAL_DEPTH.glob("*.png")) if REAL_DEPTH.is_dir() else []


@pytest.mark.parametrize("method", ["fge", "emap"])
@pytest.mark.parametrize("path", _real_images(), ids=lambda p: p.name)
def test_first_grasp_on_real_images_is_on_an_object(path: Path, method: str) -> None:
    frame = load_depth(path, pixel_size=REAL_PIXEL_SIZE, height_range=REAL_HEIGHT_RANGE)
    assert_on_object(frame, first_grasp(frame, method), f"{path.name} {method}")


def _bar_scene(offset_x: float, offset_y: float, angle: float, border: int) -> DepthFrame:
    """Three crossing bars in the middle of a wide empty floor."""
    c, s = np.cos(angle), np.sin(angle)
    lines = []
    for k in range(3):
        a = angle + k * np.pi / 3
        d = 0.04 * np.array([np.cos(a), np.sin(a)])
        centre = np.array([offset_x + 0.004 * k * c, offset_y + 0.004 * k * s])
        lines.append(np.stack([centre - d, centre + d]))
    size = (120 + 2 * border, 120 + 2 * border)
    height, _ = render_tubes(lines, 0.003, 0.001, size)
    return DepthFrame(height, pixel_size=0.001)


@settings(max_examples=12, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    st.floats(-0.02, 0.02),
    st.floats(-0.02, 0.02),
    st.floats(0.0, np.pi),
    st.integers(10, 80),
    st.sampled_from(["fge", "emap"]),
)
def test_first_grasp_on_a_scene_with_an_empty_border(
    x: float, y: float, angle: float, border: int, method: str
) -> None:
    frame = _bar_scene(x, y, angle, border)
    assert_on_object(frame, first_grasp(frame, method), "bars")


@pytest.mark.parametrize("method", ["fge", "emap"])
def test_parts_running_off_the_edge_are_grasped_inside(method: str) -> None:
    # a bar across the whole image and one that leaves it: no grasp with a finger outside
    lines = [np.array([[-0.2, 0.0], [0.2, 0.0]]), np.array([[0.02, -0.02], [0.2, 0.05]])]
    height, _ = render_tubes(lines, 0.003, 0.001, (100, 140))
    frame = DepthFrame(height, pixel_size=0.001)
    for g in detect_grasps(frame) if method == "fge" else detect_emap_grasps(frame)[0]:
        assert_on_object(frame, g, method)


def test_missing_data_is_never_under_a_finger() -> None:
    lines = [np.array([[-0.04, 0.0], [0.04, 0.0]])]
    height, _ = render_tubes(lines, 0.003, 0.001, (120, 120))
    height[:, 50:54] = np.nan  # a stripe of missing pixels through the middle of the bar
    frame = DepthFrame(height, pixel_size=0.001)
    grasps = detect_grasps(frame)
    assert grasps
    for g in grasps:
        assert_on_object(frame, g, "stripe")


def test_the_object_rule_has_settings() -> None:
    # a flat part 4.5 mm high: graspable by default, not when 5 mm of material are asked for
    lines = [np.array([[-0.04, 0.0], [0.04, 0.0]])]
    height, _ = render_tubes(lines, 0.00225, 0.001, (120, 120))
    frame = DepthFrame(height, pixel_size=0.001)
    assert detect_grasps(frame)
    assert not detect_grasps(frame, config=FGEConfig(object_height=0.005))
