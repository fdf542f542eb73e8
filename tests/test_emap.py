"""Entanglement map: window statistics vs brute force, weights, robustness, real images."""

from __future__ import annotations

from pathlib import Path

import cv2
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from untwine.errors import UntwineError
from untwine.vision.depth import DepthFrame
from untwine.vision.emap import (
    EmapConfig,
    _interp_matrix,
    _window_stats,
    emap_weights,
    entanglement_map,
    object_mask,
    rank_grasps,
    select_regions,
)
from untwine.vision.grasp import Grasp
from untwine.vision.topology import writhe_density

PS = 0.0005
REAL = Path(__file__).resolve().parents[1] / ".." / "shared" / "real-depth"


def bars(lines, levels, size=(400, 400), thick=0.008) -> DepthFrame:
    """Flat slabs drawn in order (later on top), each at its own height."""
    h = np.zeros(size, np.float32)
    for (p, q), z in zip(lines, levels, strict=True):
        m = np.zeros(size, np.uint8)
        cv2.line(m, p, q, 1, int(thick / PS))
        h[m > 0] = z
    return DepthFrame(h, pixel_size=PS)


def separated() -> DepthFrame:
    return bars(
        [
            ((40, 40), (160, 50)),
            ((240, 240), (360, 330)),
            ((50, 240), (80, 360)),
            ((240, 50), (360, 120)),
        ],
        [0.008] * 4,
    )


def pile_in_corner() -> DepthFrame:
    """Six bars crossing in the top-left quarter, one lone flat bar bottom-right."""
    lines = [
        ((20, 40), (190, 170)),
        ((30, 180), (180, 30)),
        ((100, 10), (105, 200)),
        ((10, 100), (200, 95)),
        ((40, 20), (170, 190)),
        ((20, 140), (195, 130)),
    ]
    levels = [0.008, 0.016, 0.024, 0.032, 0.040, 0.048]
    frame = bars(lines, levels)
    h = frame.data.copy()
    m = np.zeros(h.shape, np.uint8)
    cv2.line(m, (260, 300), (380, 320), 1, 16)
    h[m > 0] = 0.008
    return DepthFrame(h, pixel_size=PS)


def load_real(path: Path) -> DepthFrame:
    im = cv2.imread(str(path), cv2.IMREAD_UNCHANGED)
    if im.ndim == 3:
        im = im[..., 0]
    h = im.astype(np.float32) * np.float32(0.13 / 255)
    h[im == 0] = np.nan
    return DepthFrame(h, pixel_size=PS)


# ---------------------------------------------------------------- synthetic
def test_flat_separated_parts_are_not_tangled() -> None:
    r = entanglement_map(separated())
    assert len(r.segments) > 0
    assert r.topology.writhe == 0.0  # all edges coplanar
    assert not r.tangled
    assert r.emap.shape == (400, 400) and r.emap.dtype == np.float32
    assert float(r.emap.max()) == 0.0


def test_pile_is_tangled_and_hot_where_the_pile_is() -> None:
    frame = pile_in_corner()
    r = entanglement_map(frame)
    assert r.tangled
    assert r.topology.writhe > 0.1
    assert 0.0 < r.topology.density < 1.0
    pile = r.emap[:200, :200]
    lone = r.emap[280:340, 250:390]
    assert pile.max() > 0.7
    assert lone.max() < 0.2
    assert np.isclose(sum(r.weights), 1.0)
    # the centre mask lies on the pile
    ys, xs = np.nonzero(r.topology.centre_mask)
    assert ys.size > 0 and ys.max() < 220 and xs.max() < 220


def test_window_settings_in_metres_and_fractions() -> None:
    frame = pile_in_corner()
    r = entanglement_map(frame, EmapConfig(window=0.05, stride=0.025))
    assert r.windows[0, 2] - r.windows[0, 0] == 100
    # windows start at 0 and the last one touches the far border
    assert r.windows[:, 0].min() == 0 and r.windows[:, 2].max() == 400
    rf = entanglement_map(frame, EmapConfig(window_fraction=0.5, stride_fraction=0.25))
    assert rf.windows[0, 2] - rf.windows[0, 0] == 200
    assert rf.writhe_grid.shape == (3, 3)
    # a window larger than the image is clamped to it
    big = entanglement_map(frame, EmapConfig(window=10.0, stride=1.0))
    assert big.writhe_grid.shape == (1, 1)
    assert np.all(np.isfinite(big.emap))


def test_config_validation() -> None:
    with pytest.raises(UntwineError):
        EmapConfig(window=0.0)
    with pytest.raises(UntwineError):
        EmapConfig(sigma_w=0.9)
    with pytest.raises(UntwineError):
        EmapConfig(window_fraction=1.5)
    with pytest.raises(UntwineError):
        entanglement_map(np.zeros((10, 10)))  # type: ignore[arg-type]


# ------------------------------------------------------------ fast vs slow
def test_window_stats_match_brute_force() -> None:
    rng = np.random.default_rng(0)
    n = 40
    a = np.abs(rng.normal(size=(n, n))) * (rng.random((n, n)) < 0.7)
    a = np.triu(a, 1)
    a = a + a.T
    members = rng.random((25, n)) < 0.3
    members[3] = False  # an empty window
    members[4] = False
    members[4, 7] = True  # a window with one segment
    w, d, has = _window_stats(a, members, 1e-6)
    for k in range(25):
        idx = np.flatnonzero(members[k])
        sub = a[np.ix_(idx, idx)]
        pairs = [sub[i, j] for i in range(len(idx)) for j in range(i + 1, len(idx))]
        ref_w = sum(pairs) / len(idx) if len(idx) else 0.0
        nz = np.array([p for p in pairs if p > 1e-6])
        ref_d = np.count_nonzero(nz > nz.mean()) / nz.size if nz.size else 0.0
        assert w[k] == pytest.approx(ref_w, rel=1e-12, abs=1e-12)
        assert d[k] == pytest.approx(ref_d)
        assert has[k] == (nz.size > 0)
        assert writhe_density(sub)[0] == pytest.approx(ref_w, abs=1e-12)


def test_interpolation_matrix_is_bilinear() -> None:
    centres = np.array([10.0, 30.0, 50.0])
    m = _interp_matrix(centres, 64)
    np.testing.assert_allclose(m.sum(axis=1), 1.0, atol=1e-6)
    vals = np.array([0.0, 1.0, 4.0], np.float32)
    out = m @ vals
    assert out[10] == pytest.approx(0.0) and out[30] == pytest.approx(1.0)
    assert out[20] == pytest.approx(0.5) and out[40] == pytest.approx(2.5)
    assert out[0] == pytest.approx(0.0) and out[63] == pytest.approx(4.0)  # clamped
    assert _interp_matrix(np.array([5.0]), 8).tolist() == [[1.0]] * 8


def test_eq_2_4_weights() -> None:
    cfg = EmapConfig()
    assert emap_weights(0.1, 0.2, cfg) == pytest.approx((0.8, 0.15, 0.05))
    sw, sd, sc = emap_weights(0.3, 0.2, cfg)
    assert sd == pytest.approx(0.15 * 1.5) and sc == 0.05 and sw == pytest.approx(1 - sd - sc)
    # capped: sigma_W* never negative
    sw, sd, sc = emap_weights(100.0, 0.01, cfg)
    assert sw == pytest.approx(0.0) and sd == pytest.approx(0.95)
    assert emap_weights(0.5, 0.0, cfg) == pytest.approx((0.8, 0.15, 0.05))


# ---------------------------------------------------------------- robustness
@pytest.mark.parametrize(
    "data",
    [
        np.full((50, 60), np.nan, np.float32),
        np.zeros((50, 60), np.float32),
        np.full((50, 60), 0.02, np.float32),
        np.zeros((1, 1), np.float32),
        np.zeros((2, 3), np.float32),
        np.arange(12, dtype=np.float32).reshape(3, 4) * 0.01,
        np.linspace(0, 0.05, 80 * 80, dtype=np.float32).reshape(80, 80),  # a ramp: no edges
    ],
)
def test_degenerate_images_give_a_valid_map(data: np.ndarray) -> None:
    r = entanglement_map(DepthFrame(data, pixel_size=PS))
    assert r.emap.shape == data.shape
    assert np.all(np.isfinite(r.emap)) and r.emap.min() >= 0 and r.emap.max() <= 1
    assert not r.tangled


def test_one_step_edge_gives_one_or_few_segments_and_no_tangle() -> None:
    h = np.zeros((100, 100), np.float32)
    h[:, 50:] = 0.01
    r = entanglement_map(DepthFrame(h, pixel_size=PS))
    assert 1 <= len(r.segments) <= 3
    assert r.topology.writhe == pytest.approx(0.0, abs=1e-9)
    assert np.all((r.emap >= 0) & (r.emap <= 1))


def test_pinhole_frames_are_converted() -> None:
    from untwine.vision.depth import CameraIntrinsics

    frame = pile_in_corner()
    depth = (0.8 - frame.data).astype(np.float32)
    k = CameraIntrinsics(fx=1600.0, fy=1600.0, cx=200.0, cy=200.0, width=400, height=400)
    r = entanglement_map(DepthFrame(depth, intrinsics=k))
    assert r.emap.shape == (400, 400) and r.tangled


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(
    arrays(
        np.float32,
        st.tuples(st.integers(1, 48), st.integers(1, 48)),
        elements=st.one_of(
            st.floats(0.0, 0.25, width=32),
            st.just(np.nan),
            st.floats(-1048576.0, 1048576.0, width=32),
            st.just(np.inf),
        ),
    ),
    st.sampled_from([1e-4, 5e-4, 2e-3, 0.05]),
)
def test_property_emap_valid_or_untwine_error(data: np.ndarray, pixel_size: float) -> None:
    try:
        frame = DepthFrame(data, pixel_size=pixel_size)
        r = entanglement_map(frame)
    except UntwineError:
        return
    assert r.emap.shape == data.shape
    assert r.emap.dtype == np.float32
    assert np.all(np.isfinite(r.emap))
    assert r.emap.min() >= 0.0 and r.emap.max() <= 1.0


# ------------------------------------------------------------ grasp selection
def test_regions_avoid_the_pile() -> None:
    frame = pile_in_corner()
    cfg = EmapConfig(regions=1)
    r = entanglement_map(frame, cfg)
    boxes = select_regions(frame, r, cfg)
    assert len(boxes) == 1
    x0, y0, x1, y1 = boxes[0]
    # the calmest window holding parts is on the lone bar, not on the pile
    assert x1 > 260 and y1 > 300
    assert object_mask(frame, 0.005)[310, 300]


def test_rank_grasps_prefers_calm_places() -> None:
    emap = np.zeros((10, 10), np.float32)
    emap[:, :5] = 1.0
    hot = Grasp(2, 5, 0.0, 0.02, 0.01, 0.9)
    calm = Grasp(7, 5, 0.0, 0.02, 0.01, 0.6)
    ranked = rank_grasps([hot, calm], emap, 0.5)
    assert ranked[0].u == 7 and ranked[0].score == pytest.approx(0.8)
    assert ranked[1].score == pytest.approx(0.45)


def test_detect_emap_grasps_on_synthetic_scenes() -> None:
    pytest.importorskip("untwine.vision.fge")
    from untwine.vision.emap import detect_emap_grasps
    from untwine.vision.fge import detect_grasps

    # untangled: plain FGE, same grasps in the same order
    frame = separated()
    grasps, r = detect_emap_grasps(frame)
    assert not r.tangled and len(r.regions) == 0
    assert [g.to_dict() for g in grasps] == [g.to_dict() for g in detect_grasps(frame)]
    # tangled: the best grasp is on the lone bar, away from the pile
    frame = pile_in_corner()
    grasps, r = detect_emap_grasps(frame)
    assert r.tangled and len(r.regions) >= 1
    assert grasps, "no grasp found"
    best = grasps[0]
    assert best.u > 230 and best.v > 260
    assert all(0.0 <= g.score <= 1.0 for g in grasps)
    assert [g.score for g in grasps] == sorted((g.score for g in grasps), reverse=True)


# ------------------------------------------------------------ real images
REAL_IMAGES = sorted(REAL.glob("*.png")) if REAL.is_dir() else []


@pytest.mark.skipif(not REAL_IMAGES, reason="../shared/real-depth is absent")
@pytest.mark.parametrize("path", REAL_IMAGES, ids=lambda p: p.name)
def test_real_images(path: Path) -> None:
    frame = load_real(path)
    r = entanglement_map(frame)
    assert r.emap.shape == frame.shape
    assert np.all(np.isfinite(r.emap)) and r.emap.min() >= 0 and r.emap.max() <= 1
    assert len(r.segments) > 10
    # every one of these bins is tangled
    assert r.tangled
    # hot where the parts are: E is higher on object pixels than on the floor
    obj = object_mask(frame, 0.005)
    assert r.emap[obj].mean() > r.emap[~obj].mean()
