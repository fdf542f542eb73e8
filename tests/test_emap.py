"""Entanglement map: window statistics vs brute force, weights, robustness, real images."""

from __future__ import annotations

import dataclasses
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
    EmapResult,
    _interp_matrix,
    _positions,
    _window_stats,
    emap_weights,
    entanglement_map,
    object_mask,
    rank_grasps,
    select_regions,
)
from untwine.vision.grasp import Grasp
from untwine.vision.topology import EdgeSegments, SegmentConfig, writhe_density, writhe_matrix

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


# ------------------------------------------------------------ settings, exactly
@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"window": 100.5}, "window must be a positive length"),
        ({"stride": 0.0}, "stride must be a positive length"),
        ({"window_fraction": 0.0}, r"window_fraction must be in \(0, 1\]"),
        ({"stride_fraction": 1.01}, r"stride_fraction must be in \(0, 1\]"),
        ({"sigma_w": 1.1, "sigma_d": -0.15}, r"weights .* must be >= 0 and sum to 1"),
        ({"sigma_w": float("nan")}, r"weights .* must be >= 0 and sum to 1"),
        ({"regions": 0}, "regions must be at least 1"),
        ({"graspability_weight": 1.5}, r"graspability_weight must be in \[0, 1\]"),
        ({"graspability_weight": -0.1}, r"graspability_weight must be in \[0, 1\]"),
        ({"tangled_writhe": -0.01}, "tangled_writhe must be >= 0"),
        ({"object_height": float("nan")}, "object_height must be >= 0"),
        ({"min_object_fraction": float("inf")}, "min_object_fraction must be >= 0"),
    ],
)
def test_config_errors_name_the_setting(kwargs: dict, message: str) -> None:
    with pytest.raises(UntwineError, match=f"^emap config: {message}"):
        EmapConfig(**kwargs)


def test_config_accepts_its_bounds() -> None:
    EmapConfig(window=100.0, stride=100.0)
    EmapConfig(window_fraction=1.0, stride_fraction=1.0)
    EmapConfig(sigma_w=0.8, sigma_d=0.2, sigma_c=0.0)
    EmapConfig(graspability_weight=0.0)
    EmapConfig(graspability_weight=1.0)
    EmapConfig(tangled_writhe=0.0, object_height=0.0, min_object_fraction=0.0)


def test_window_px_and_positions() -> None:
    # 60 mm / 20 mm at 0.5 mm per pixel; fractions of the shorter side; at least 1 px
    assert EmapConfig().window_px((400, 300), 0.0005) == (120, 40)
    assert EmapConfig(window_fraction=0.5, stride_fraction=0.1).window_px((400, 300), 1.0) == (
        150,
        30,
    )
    assert EmapConfig(window=1e-4, stride=1e-4).window_px((10, 10), 0.001) == (1, 1)
    starts = _positions(400, 120, 40)
    assert starts.tolist() == [0, 40, 80, 120, 160, 200, 240, 280]
    assert starts.dtype.kind == "i"
    assert _positions(11, 10, 5).tolist() == [0, 1]  # one pixel to spare: two windows
    assert _positions(50, 80, 20).tolist() == [0]


def test_window_stats_small_cases() -> None:
    # two segments: the one pair counts once, divided by the two segments
    a = np.array([[0.0, 0.3], [0.3, 0.0]])
    w, d, has = _window_stats(a, np.array([[True, True], [True, False]]), 1e-6)
    assert w.tolist() == pytest.approx([0.15, 0.0])
    assert has.tolist() == [True, False] and d.tolist() == [0.0, 0.0]
    # fewer than two segments: nothing anywhere, and ``has`` is still a mask
    w, d, has = _window_stats(np.zeros((1, 1)), np.ones((3, 1), bool), 1e-6)
    assert has.dtype == bool and not has.any() and w.tolist() == [0.0] * 3
    # |GLI| exactly at the zero level counts as zero; a lone value is not above its mean
    a = np.zeros((6, 6))
    for (i, j), v in {(0, 1): 1e-6, (2, 3): 0.4, (2, 4): 0.5, (3, 4): 1.0, (4, 5): 1e-6}.items():
        a[i, j] = a[j, i] = v
    members = np.zeros((3, 6), bool)
    members[0, [0, 1]] = True
    members[1, [2, 3]] = True
    members[2, [2, 3, 4, 5]] = True
    w, d, has = _window_stats(a, members, 1e-6)
    assert has.tolist() == [False, True, True]
    assert d.tolist() == pytest.approx([0.0, 0.0, 1 / 3])  # 0.4, 0.5, 1.0 around 0.633
    assert w.tolist() == pytest.approx([0.5e-6, 0.2, (1.9 + 1e-6) / 4])


def test_eq_2_4_weights_follow_the_config() -> None:
    cfg = EmapConfig(sigma_w=0.5, sigma_d=0.3, sigma_c=0.2)
    assert emap_weights(0.1, 0.2, cfg) == pytest.approx((0.5, 0.3, 0.2))
    assert emap_weights(0.3, 0.2, cfg) == pytest.approx((0.35, 0.45, 0.2))


# ------------------------------------------------------------ the map, exactly
@pytest.mark.parametrize(("window", "stride"), [(0.0205, 0.0025), (0.0405, 0.005)])
def test_window_grids_match_a_window_by_window_computation(window: float, stride: float) -> None:
    """W_s and D_s per window from the segments whose midpoint pixel lies in it,
    normalised; the weights from their mean density; E at each window's centre."""
    frame = pile_in_corner()
    # odd windows (41, 81 px) centre on a pixel; 5 and 10 px strides put many window
    # edges next to segment midpoints
    cfg = EmapConfig(window=window, stride=stride, sigma_w=0.6, sigma_d=0.3, sigma_c=0.1)
    r = entanglement_map(frame, cfg)
    assert r.writhe_grid.dtype == np.float32 and r.density_grid.dtype == np.float32
    pix = np.floor(r.segments.midpoints.astype(np.float64) + 0.5)
    abs_t = np.abs(writhe_matrix(r.segments.points))
    w_ref, d_ref, has = [], [], []
    for x0, y0, x1, y1 in r.windows:
        inside = (pix[:, 0] >= x0) & (pix[:, 0] < x1) & (pix[:, 1] >= y0) & (pix[:, 1] < y1)
        sub = abs_t[np.ix_(inside, inside)]
        w, d = writhe_density(sub)
        w_ref.append(w)
        d_ref.append(d)
        has.append(bool((sub > 1e-6).any()))
    w_ref, d_ref, has = np.array(w_ref), np.array(d_ref), np.array(has)
    assert 0 < d_ref.max() < 1 and has.any() and not has.all()
    np.testing.assert_allclose(r.writhe_grid.ravel(), w_ref / w_ref.max(), atol=1e-6)
    np.testing.assert_allclose(r.density_grid.ravel(), d_ref / d_ref.max(), atol=1e-6)
    assert r.weights == pytest.approx(emap_weights(d_ref[has].mean(), r.topology.density, cfg))
    if window > 0.04:  # here the windows are denser than the image: eq. 2.4 shifts weight
        assert r.weights[1] > 0.3
    half = (r.windows[0, 2] - r.windows[0, 0]) // 2
    cx = r.windows[:, 0] + half
    cy = r.windows[:, 1] + half
    sw, sd, sc = r.weights
    expect = sw * r.writhe_grid.ravel() + sd * r.density_grid.ravel()
    expect = np.clip(expect + sc * r.topology.centre_mask[cy, cx], 0, 1)
    np.testing.assert_allclose(r.emap[cy, cx], expect, atol=1e-5)


def test_centre_mask_term_alone() -> None:
    frame = pile_in_corner()
    r = entanglement_map(frame, EmapConfig(sigma_w=0.0, sigma_d=0.0, sigma_c=1.0))
    assert r.topology.centre_mask.any()
    np.testing.assert_array_equal(r.emap, r.topology.centre_mask.astype(np.float32))


def test_tangled_at_the_threshold_and_never_without_writhe() -> None:
    frame = pile_in_corner()
    w = entanglement_map(frame).topology.writhe
    assert entanglement_map(frame, EmapConfig(tangled_writhe=w)).tangled
    assert not entanglement_map(frame, EmapConfig(tangled_writhe=np.nextafter(w, 1))).tangled
    assert not entanglement_map(separated(), EmapConfig(tangled_writhe=0.0)).tangled


def test_segment_settings_reach_the_detector(monkeypatch: pytest.MonkeyPatch) -> None:
    """The segments come from ``config.segments``, and are detected and their
    writhe matrix computed once per map (the topology reuses them)."""
    from untwine.vision import emap as emap_module
    from untwine.vision import topology

    calls: list[str] = []

    def counted(name: str):
        real = getattr(topology, name)

        def wrapper(*args, **kwargs):
            calls.append(name)
            return real(*args, **kwargs)

        return wrapper

    for name in ("detect_edge_segments", "writhe_matrix"):
        wrapped = counted(name)
        monkeypatch.setattr(topology, name, wrapped)
        monkeypatch.setattr(emap_module, name, wrapped)
    frame = pile_in_corner()
    r = entanglement_map(frame, EmapConfig(segments=SegmentConfig(max_segments=5)))
    assert sorted(calls) == ["detect_edge_segments", "writhe_matrix"]
    assert 2 <= len(r.segments) <= 5
    assert len(entanglement_map(frame).segments) > 5


class _Clock:
    """perf_counter stand-in: 10, 12, 16, 24, ... (each step twice the last)."""

    def __init__(self) -> None:
        self.t, self.step = 10.0, 2.0

    def perf_counter(self) -> float:
        t = self.t
        self.t += self.step
        self.step *= 2
        return t


def test_stage_timings_in_milliseconds(monkeypatch: pytest.MonkeyPatch) -> None:
    pytest.importorskip("untwine.vision.fge")
    from untwine.vision import emap as emap_module

    monkeypatch.setattr(emap_module, "time", _Clock())
    r = entanglement_map(pile_in_corner())
    assert r.timing_ms == {
        "segments": 2000.0,
        "writhe_matrix": 4000.0,
        "windows": 8000.0,
        "emap": 14000.0,
    }
    monkeypatch.setattr(emap_module, "time", _Clock())
    _, r = emap_module.detect_emap_grasps(separated())
    # map stages at 10..24, the grasp stage from 40 to 72
    assert r.timing_ms == {
        "segments": 2000.0,
        "writhe_matrix": 4000.0,
        "windows": 8000.0,
        "emap": 14000.0,
        "grasps": 32000.0,
    }


# ------------------------------------------------------------ object pixels
def test_object_mask_floor_and_parts() -> None:
    h = np.zeros((200, 200), np.float32)
    h[40:160, 50:150] = 0.01  # a 50 mm slab: wider than the 30 mm floor square
    h[20:180, 170:186] = 0.008  # an 8 mm bar
    mask = object_mask(DepthFrame(h, pixel_size=PS), 0.005)
    assert mask.dtype == bool and mask.shape == h.shape
    assert mask[20:180, 170:186].all()
    assert not mask[h == 0].any()  # the floor is no object
    assert not mask[50:150, 60:140].any()  # the slab counts as floor 5 mm inside its edges
    # a larger floor square takes the slab for a part
    assert object_mask(DepthFrame(h, pixel_size=PS), 0.005, floor_kernel=0.08)[100, 100]
    # "more than" object_height: a part exactly that high is floor
    h = np.zeros((120, 120), np.float32)
    h[20:100, 50:66] = np.float32(0.005)
    assert not object_mask(DepthFrame(h, pixel_size=PS), 0.005).any()
    assert object_mask(DepthFrame(h, pixel_size=PS), 0.0049)[20:100, 50:66].all()


def test_object_mask_s_floor_square_is_exactly_the_kernel() -> None:
    """At 1 mm pixels the 30 mm square is 30 px: a plateau 29 px wide is a part (no square
    fits on it), one 30 px wide is floor; so are both with a 29 mm square, and neither with
    a 31 mm one. The whole plateau, to its last pixel: the opening is taken at the map's own
    resolution, an even square not shifted."""
    h = np.zeros((120, 120), np.float32)
    h[20:100, 10:39] = 0.01  # 29 px
    h[20:100, 60:90] = 0.01  # 30 px
    frame = DepthFrame(h, pixel_size=0.001)
    mask = object_mask(frame, 0.005)
    assert mask[20:100, 10:39].all() and not mask[:, 60:90].any()
    assert mask.sum() == 80 * 29
    assert not object_mask(frame, 0.005, floor_kernel=0.029).any()
    odd = object_mask(frame, 0.005, floor_kernel=0.031)  # 31 px: both plateaus are parts
    assert odd[20:100, 10:39].all() and odd[20:100, 60:90].all()


def test_object_mask_missing_pixels() -> None:
    # a bar right beside a wide band of missing pixels is still an object
    h = np.zeros((200, 200), np.float32)
    h[:, :80] = np.nan
    h[20:180, 80:96] = 0.008
    mask = object_mask(DepthFrame(h, pixel_size=PS), 0.005)
    assert mask[20:180, 80:96].all() and not mask[:, :80].any()
    # missing pixels are never objects, even above a floor below zero
    h = np.full((120, 120), -0.02, np.float32)
    h[57:63, 57:63] = np.nan
    assert not object_mask(DepthFrame(h, pixel_size=PS), 0.005).any()
    nothing = object_mask(DepthFrame(np.full((30, 40), np.nan, np.float32), pixel_size=PS), 0.0)
    assert nothing.shape == (30, 40) and nothing.dtype == bool and not nothing.any()


# ------------------------------------------------------------ regions, exactly
def _segments_at(midpoints: list[tuple[float, float]]) -> EdgeSegments:
    """Zero-length segments whose midpoints are the given (u, v) pixels."""
    px = np.repeat(np.array(midpoints, np.float32)[:, None, :], 2, axis=1)
    return EdgeSegments(px, np.zeros((len(midpoints), 2, 3)))


def test_regions_match_a_box_by_box_ranking() -> None:
    frame = pile_in_corner()
    r = entanglement_map(frame)
    rng = np.random.default_rng(3)
    x0, y0 = rng.integers(0, 360, 150), rng.integers(0, 360, 150)
    x1 = np.minimum(x0 + rng.integers(10, 140, 150), 400)
    y1 = np.minimum(y0 + rng.integers(10, 140, 150), 400)
    boxes = np.stack([x0, y0, x1, y1], axis=1)
    cfg = EmapConfig(regions=6, min_object_fraction=0.1, min_segments=3, region_object_weight=0.4)
    got = select_regions(frame, dataclasses.replace(r, windows=boxes), cfg)
    obj = object_mask(frame, cfg.object_height)
    pix = np.floor(r.segments.midpoints + 0.5)
    cost = np.full(len(boxes), np.inf)
    for k, (a, b, c, d) in enumerate(boxes):
        o = obj[b:d, a:c]
        n_seg = np.count_nonzero(
            (pix[:, 0] >= a) & (pix[:, 0] < c) & (pix[:, 1] >= b) & (pix[:, 1] < d)
        )
        if o.sum() >= max(0.1 * o.size, 1) and n_seg >= 3:
            cost[k] = r.emap[b:d, a:c][o].mean() + 0.4 * (1 - o.mean())
    chosen: list[int] = []
    skipped = 0
    for k in np.argsort(cost, kind="stable"):
        if not np.isfinite(cost[k]) or len(chosen) == 6:
            break
        a = (boxes[k, 2] - boxes[k, 0]) * (boxes[k, 3] - boxes[k, 1])
        shared = [
            max(0, min(boxes[k, 2], boxes[j, 2]) - max(boxes[k, 0], boxes[j, 0]))
            * max(0, min(boxes[k, 3], boxes[j, 3]) - max(boxes[k, 1], boxes[j, 1]))
            for j in chosen
        ]
        if all(s <= 0.5 * a for s in shared):
            chosen.append(int(k))
        else:
            skipped += 1
    assert len(chosen) == 6 and skipped > 0 and np.isinf(cost).any()
    assert got.tolist() == boxes[chosen].tolist()


def _blocks_frame() -> DepthFrame:
    """Square parts (10 mm high, narrower than the floor square) on a flat floor."""
    h = np.zeros((100, 200), np.float32)
    h[10:50, 10:50] = 0.01
    h[60:80, 40:60] = 0.01
    h[60:80, 80:100] = 0.01
    h[60:80, 120:140] = 0.01
    h[60:70, 160:170] = 0.01  # 100 pixels
    h[60:69, 180:191] = 0.01  # 99 pixels
    return DepthFrame(h, pixel_size=PS)


def _with(frame: DepthFrame, windows, emap=None, midpoints=None) -> EmapResult:
    r = entanglement_map(frame)
    return dataclasses.replace(
        r,
        windows=np.array(windows, np.int64),
        emap=np.zeros(frame.shape, np.float32) if emap is None else emap,
        segments=_segments_at(midpoints) if midpoints else EdgeSegments.empty(),
    )


def test_regions_need_the_object_share_and_segments() -> None:
    frame = _blocks_frame()
    obj = object_mask(frame, 0.005)
    np.testing.assert_array_equal(obj, frame.data > 0.005)
    # 100 and 99 object pixels in 20 x 20 windows: a quarter is enough, 99 is not
    r = _with(frame, [(155, 55, 175, 75), (175, 55, 195, 75)])
    cfg = EmapConfig(regions=5, min_object_fraction=0.25, min_segments=0)
    assert select_regions(frame, r, cfg).tolist() == [[155, 55, 175, 75]]
    # a midpoint on a pixel's lower or left edge lies in that pixel
    windows = [(40, 60, 60, 80), (80, 60, 100, 80), (120, 60, 140, 80)]
    mids = [(39.5, 70.0), (99.5, 70.0), (90.0, 79.5), (130.0, 59.5)]
    r = _with(frame, windows, midpoints=mids)
    cfg = EmapConfig(regions=5, min_segments=1)
    assert select_regions(frame, r, cfg).tolist() == [[40, 60, 60, 80], [120, 60, 140, 80]]
    # segments without objects do not qualify a window
    r = _with(frame, [(60, 10, 80, 30), (40, 60, 60, 80)], midpoints=[(70, 20), (50, 70)])
    assert select_regions(frame, r, cfg).tolist() == [[40, 60, 60, 80]]
    # E is averaged over the object pixels: one calm-ish pixel ranks after a full window
    emap = np.zeros(frame.shape, np.float32)
    emap[60:80, 40:60] = 1.0
    emap[60, 160] = 0.8
    r = _with(frame, [(141, 41, 161, 61), (40, 60, 60, 80)], emap=emap)  # 1 and 400 px
    cfg = EmapConfig(regions=5, min_object_fraction=0.0, min_segments=0)
    assert select_regions(frame, r, cfg).tolist() == [[40, 60, 60, 80], [141, 41, 161, 61]]


def test_regions_skip_windows_overlapping_a_chosen_one_by_more_than_half() -> None:
    frame = _blocks_frame()
    v, u = np.mgrid[0:100, 0:200]
    emap = ((u + 0.3 * v) / 1000).astype(np.float32)  # calmer to the top left
    a, b, c = (10, 10, 30, 30), (20, 10, 40, 30), (14, 14, 34, 34)
    e, f = (30, 10, 50, 30), (10, 30, 30, 50)
    # costs: a < c < f < b < e; c shares 16 x 16 > 200 px with a; b shares exactly
    # half with a and with e; e and f only touch a
    r = _with(frame, [b, e, c, f, a], emap=emap)
    cfg = EmapConfig(regions=10, min_segments=0)
    assert select_regions(frame, r, cfg).tolist() == [list(w) for w in (a, f, b, e)]
    assert select_regions(frame, r, dataclasses.replace(cfg, regions=3)).tolist() == [
        list(w) for w in (a, f, b)
    ]


def test_regions_of_equal_cost_are_taken_in_window_order() -> None:
    """A hundred 4 x 4 px windows on one part, each E 0.1 or 0.2 (a seeded mix): the 30
    calmest chosen are the first 30 of the 0.1 ones in the windows' order (a stable sort;
    an unstable one reorders equal costs among others on arrays this long)."""
    frame = _blocks_frame()
    windows = [
        (10 + 4 * i, 10 + 4 * j, 14 + 4 * i, 14 + 4 * j) for j in range(10) for i in range(10)
    ]
    calm = np.random.default_rng(0).random(100) < 0.5
    emap = np.zeros(frame.shape, np.float32)
    for (x0, y0, x1, y1), c in zip(windows, calm, strict=True):
        emap[y0:y1, x0:x1] = 0.1 if c else 0.2
    r = _with(frame, windows, emap=emap)
    cfg = EmapConfig(regions=30, min_object_fraction=0.0, min_segments=0)
    want = [list(w) for w, c in zip(windows, calm, strict=True) if c][:30]
    assert select_regions(frame, r, cfg).tolist() == want


def test_object_mask_s_square_of_one_pixel_is_the_heights_themselves() -> None:
    """A floor square under 1.5 px rounds to one pixel: the opening changes nothing, so
    nothing stands above the floor (a 2 px square would leave a lone raised pixel out of the
    floor: an object)."""
    h = np.zeros((20, 20), np.float32)
    h[10, 10] = 0.01
    assert not object_mask(DepthFrame(h, pixel_size=0.001), 0.005, floor_kernel=0.0012).any()


def test_rank_grasps_reads_e_at_the_clamped_centre() -> None:
    emap = (np.arange(120, dtype=np.float32).reshape(12, 10) / 200).astype(np.float32)
    for (u, v), cell in {
        (0, 0): (0, 0),
        (9, 11): (11, 9),
        (-3, -2): (0, 0),
        (14, 15): (11, 9),
        (3.4, 5.6): (6, 3),
    }.items():
        (g,) = rank_grasps([Grasp(u, v, 0.0, 0.02, 0.01, 0.6)], emap)  # weight 0.5
        assert g.score == pytest.approx(0.3 + 0.5 * (1 - emap[cell]), abs=1e-6), (u, v)
    # the score stays in [0, 1] whatever the detector's scores
    (hi,) = rank_grasps([Grasp(5, 5, 0.0, 0.02, 0.01, 3.0)], emap, 0.5)
    (lo,) = rank_grasps([Grasp(5, 5, 0.0, 0.02, 0.01, -3.0)], emap, 0.5)
    assert hi.score == 1.0 and lo.score == 0.0


def test_detect_emap_grasps_passes_its_settings_on() -> None:
    pytest.importorskip("untwine.vision.fge")
    from untwine.vision.emap import detect_emap_grasps
    from untwine.vision.fge import FGEConfig, detect_grasps
    from untwine.vision.grasp import GripperModel

    grip = GripperModel(max_opening=0.03, finger_width=0.008)
    fcfg = FGEConfig(n_orientations=4, top_k=3, width_margin=0.007)

    def same(x: list[Grasp], y: list[Grasp]) -> bool:
        return [g.to_dict() for g in x] == [g.to_dict() for g in y]

    # not tangled: plain FGE with the gripper, settings and roi given
    frame = separated()
    roi = np.zeros(frame.shape, bool)
    roi[:, 200:] = True
    grasps, r = detect_emap_grasps(frame, grip, fcfg, roi=roi)
    assert r.regions.shape == (0, 4) and r.regions.dtype == np.int64
    assert grasps and same(grasps, detect_grasps(frame, grip, fcfg, mask=roi))
    assert not same(grasps, detect_grasps(frame, mask=roi))
    # tangled: FGE inside the regions and the roi, ranked with the config's weight
    frame = pile_in_corner()
    ecfg = EmapConfig(window=0.05, regions=2, graspability_weight=0.8)
    ref = entanglement_map(frame, ecfg)
    regions = select_regions(frame, ref, ecfg)
    roi = np.zeros(frame.shape, bool)
    roi[:, :320] = True
    grasps, r = detect_emap_grasps(frame, grip, fcfg, ecfg, roi=roi)
    assert r.tangled and r.windows.tolist() == ref.windows.tolist()
    assert r.regions.tolist() == regions.tolist()
    inside = np.zeros(frame.shape, bool)
    for x0, y0, x1, y1 in regions:
        inside[y0:y1, x0:x1] = True
    expect = rank_grasps(detect_grasps(frame, grip, fcfg, mask=inside & roi), r.emap, 0.8)
    assert grasps and same(grasps, expect)
    # no grasp in the regions (the roi, the pile's side, excludes them): FGE over the roi
    roi = ~inside
    roi[:, 200:] = False
    grasps, r = detect_emap_grasps(frame, grip, fcfg, ecfg, roi=roi)
    expect = rank_grasps(detect_grasps(frame, grip, fcfg, mask=roi), r.emap, 0.8)
    assert grasps and same(grasps, expect) and all(g.u < 200 for g in grasps)
