"""GLI closed form vs eq. 2.1, linking numbers, symmetries, degenerate pairs, topology."""

from __future__ import annotations

import numpy as np
import pytest
from hypothesis import assume, given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays
from scipy import integrate

from untwine.errors import UntwineError
from untwine.vision.topology import FOUR_PI, gli, gli_quadrature, writhe_matrix


def _min_distance(a0, a1, b0, b1, m: int = 201) -> float:
    s = np.linspace(0.0, 1.0, m)
    pa = a0 + s[:, None] * (a1 - a0)
    pb = b0 + s[:, None] * (b1 - b0)
    return float(np.min(np.linalg.norm(pa[:, None] - pb[None], axis=-1)))


def _random_pairs(seed: int, count: int) -> list[np.ndarray]:
    rng = np.random.default_rng(seed)
    out = []
    while len(out) < count:
        p = rng.normal(size=(4, 3))
        lengths = (np.linalg.norm(p[1] - p[0]), np.linalg.norm(p[3] - p[2]))
        if _min_distance(*p) > 0.1 * max(lengths) and min(lengths) > 0.1:
            out.append(p)
    return out


def _square(centre, normal_axis: int, half: float = 1.0) -> np.ndarray:
    """Corners of an axis-aligned square in the plane normal to ``normal_axis``."""
    u, v = [k for k in range(3) if k != normal_axis]
    pts = []
    for a, b in [(-1, -1), (1, -1), (1, 1), (-1, 1)]:
        p = np.array(centre, dtype=float)
        p[u] += a * half
        p[v] += b * half
        pts.append(p)
    return np.array(pts)


def _edges(poly: np.ndarray) -> np.ndarray:
    return np.stack([poly, np.roll(poly, -1, axis=0)], axis=1)


def _linking(pa: np.ndarray, pb: np.ndarray) -> float:
    ea, eb = _edges(pa), _edges(pb)
    return float(np.sum(gli(ea[:, None, 0], ea[:, None, 1], eb[None, :, 0], eb[None, :, 1])))


# ------------------------------------------------------------- eq. 2.1 parity
@pytest.mark.parametrize("seed", [0, 1, 2])
def test_gli_matches_gauss_legendre_double_integral(seed: int) -> None:
    for p in _random_pairs(seed, 20):
        assert gli(*p) == pytest.approx(gli_quadrature(*p), abs=1e-6)


def test_gli_matches_scipy_dblquad() -> None:
    for p in _random_pairs(7, 4):
        a0, a1, b0, b1 = p
        da, db = a1 - a0, b1 - b0
        cr = np.cross(da, db)

        def f(t: float, s: float, a0, da, b0, db, cr) -> float:
            diff = (a0 + s * da) - (b0 + t * db)
            return float(cr @ diff / np.linalg.norm(diff) ** 3)

        val, _ = integrate.dblquad(
            f, 0.0, 1.0, 0.0, 1.0, args=(a0, da, b0, db, cr), epsabs=1e-11, epsrel=1e-11
        )
        assert gli(*p) == pytest.approx(val / FOUR_PI, abs=1e-6)


def test_quadrature_reference_is_itself_converged() -> None:
    p = _random_pairs(3, 1)[0]
    assert gli_quadrature(*p, nodes=16, panels=8) == pytest.approx(
        gli_quadrature(*p, nodes=32, panels=32), abs=1e-10
    )


# ------------------------------------------------------------ linking numbers
def test_interlocked_squares_link_once_and_mirror_flips_sign() -> None:
    a = _square([0.0, 0.0, 0.0], normal_axis=2)  # in the x-y plane
    b = _square([1.0, 0.0, 0.0], normal_axis=1)  # in the x-z plane, through a's interior
    lk = _linking(a, b)
    assert abs(lk) == pytest.approx(1.0, abs=1e-9)
    mirror = np.array([1.0, 1.0, -1.0])
    assert _linking(a * mirror, b * mirror) == pytest.approx(-lk, abs=1e-9)
    # reversing one loop's orientation flips the sign too
    assert _linking(a[::-1], b) == pytest.approx(-lk, abs=1e-9)


def test_linking_is_invariant_under_rigid_motion_and_scale() -> None:
    a = _square([0.0, 0.0, 0.0], normal_axis=2)
    b = _square([1.0, 0.0, 0.0], normal_axis=1)
    lk = _linking(a, b)
    rng = np.random.default_rng(5)
    q, _ = np.linalg.qr(rng.normal(size=(3, 3)))
    q *= np.sign(np.linalg.det(q))  # proper rotation
    t = rng.normal(size=3)
    assert _linking(0.01 * a @ q.T + t, 0.01 * b @ q.T + t) == pytest.approx(lk, abs=1e-9)


def test_separated_and_unlinked_loops_have_zero_linking() -> None:
    a = _square([0.0, 0.0, 0.0], normal_axis=2)
    far = _square([5.0, 0.0, 0.0], normal_axis=1)
    assert _linking(a, far) == pytest.approx(0.0, abs=1e-9)
    # b passes beside a (not through it): unlinked even though the loops are close
    beside = _square([3.1, 0.0, 0.0], normal_axis=1)
    assert _linking(a, beside) == pytest.approx(0.0, abs=1e-9)
    # stacked squares (one above the other): overlapping in projection, unlinked
    above = _square([0.3, 0.2, 0.5], normal_axis=2)
    assert _linking(a, above) == pytest.approx(0.0, abs=1e-9)


def test_doubly_linked_polygon() -> None:
    # a square-ish helix loop winding twice through a square gives |Lk| = 2
    a = _square([0.0, 0.0, 0.0], normal_axis=2, half=1.0)
    t = np.linspace(0.0, 4.0 * np.pi, 80, endpoint=False)
    # torus knot-like loop around the edge x = 1 of square a: winds twice around it
    r, big = 0.3, 0.0
    b = np.stack([1.0 + r * np.cos(t), big + 0.8 * np.sin(t / 2.0), r * np.sin(t)], axis=-1)
    assert abs(_linking(a, b)) == pytest.approx(2.0, abs=1e-6)


# --------------------------------------------------------------- symmetries
def test_symmetry_and_orientation() -> None:
    for p in _random_pairs(11, 10):
        a0, a1, b0, b1 = p
        g = gli(a0, a1, b0, b1)
        assert gli(b0, b1, a0, a1) == pytest.approx(g, abs=1e-14)
        assert gli(a1, a0, b0, b1) == pytest.approx(-g, abs=1e-14)
        assert gli(a0, a1, b1, b0) == pytest.approx(-g, abs=1e-14)
        assert abs(g) <= 0.5


def test_gli_broadcasts_over_leading_dims() -> None:
    rng = np.random.default_rng(2)
    a0, a1 = rng.normal(size=(2, 5, 1, 3))
    b0, b1 = rng.normal(size=(2, 1, 7, 3))
    g = gli(a0, a1, b0, b1)
    assert isinstance(g, np.ndarray) and g.shape == (5, 7)
    assert g[3, 4] == pytest.approx(gli(a0[3, 0], a1[3, 0], b0[0, 4], b1[0, 4]), abs=0)
    assert isinstance(gli(a0[0, 0], a1[0, 0], b0[0, 0], b1[0, 0]), float)


def test_gli_rejects_wrong_shapes() -> None:
    with pytest.raises(UntwineError):
        gli(np.zeros(2), np.ones(2), np.zeros(2), np.ones(2))


# --------------------------------------------------------------- degenerate
@pytest.mark.parametrize(
    "pts",
    [
        # parallel (non-coplanar lines can't be parallel: parallel pairs are coplanar)
        [[0, 0, 0], [1, 0, 0], [0, 1, 1], [2, 1, 1]],
        # antiparallel
        [[0, 0, 0], [1, 0, 0], [2, 1, 1], [0, 1, 1]],
        # shared endpoint
        [[0, 0, 0], [1, 0, 0], [1, 0, 0], [1, 1, 1]],
        # touching: endpoint of b on the interior of a
        [[0, 0, 0], [2, 0, 0], [1, 0, 0], [1, 1, 1]],
        # crossing through each other
        [[-1, 0, 0], [1, 0, 0], [0, -1, 0], [0, 1, 0]],
        # zero-length a
        [[0.5, 0.5, 0.5], [0.5, 0.5, 0.5], [0, 0, 1], [1, 0, 0]],
        # both zero length
        [[0, 0, 0], [0, 0, 0], [0, 0, 0], [0, 0, 0]],
        # coplanar, apart
        [[0, 0, 0], [1, 0, 0], [3, 1, 0], [4, 3, 0]],
        # collinear
        [[0, 0, 0], [1, 0, 0], [2, 0, 0], [3, 0, 0]],
        # identical
        [[0, 0, 0], [1, 2, 3], [0, 0, 0], [1, 2, 3]],
    ],
)
def test_degenerate_pairs_give_zero(pts) -> None:
    p = np.array(pts, dtype=float)
    assert gli(*p) == 0.0
    seg = np.stack([p[:2], p[2:]])
    assert np.array_equal(writhe_matrix(seg), np.zeros((2, 2)))


def test_nearly_degenerate_pairs_are_finite_and_small() -> None:
    p = np.array([[0, 0, 0], [1, 0, 0], [0, 1, 1e-13], [2, 1, 0]], dtype=float)
    g = gli(*p)
    assert np.isfinite(g) and abs(g) < 1e-9


# ----------------------------------------------------------- writhe matrix
def test_writhe_matrix_matches_gli() -> None:
    rng = np.random.default_rng(3)
    seg = rng.normal(size=(60, 2, 3)) * 0.02 + np.array([0.3, -0.2, 0.05])  # metres, off-origin
    seg[5] = seg[4][::-1]  # a reversed copy (degenerate pair with 4)
    seg[7, 0] = seg[6, 1]  # a shared endpoint
    t = writhe_matrix(seg)
    ref = gli(seg[:, None, 0], seg[:, None, 1], seg[None, :, 0], seg[None, :, 1])
    np.fill_diagonal(ref, 0.0)
    assert t.shape == (60, 60)
    np.testing.assert_allclose(t, ref, atol=1e-9, rtol=0)
    np.testing.assert_array_equal(t, t.T)
    assert np.all(np.diag(t) == 0.0)
    assert t[4, 5] == 0.0 and t[6, 7] == 0.0


def test_writhe_matrix_small_and_bad_inputs() -> None:
    assert writhe_matrix(np.zeros((0, 2, 3))).shape == (0, 0)
    assert writhe_matrix(np.ones((1, 2, 3))).tolist() == [[0.0]]
    with pytest.raises(UntwineError):
        writhe_matrix(np.zeros((3, 3)))
    with pytest.raises(UntwineError):
        writhe_matrix(np.full((3, 2, 3), np.nan))


def test_writhe_matrix_sums_to_linking_number() -> None:
    a = _square([0.0, 0.0, 0.0], normal_axis=2)
    b = _square([1.0, 0.0, 0.0], normal_axis=1)
    seg = np.concatenate([_edges(a), _edges(b)])
    t = writhe_matrix(seg)
    assert abs(t[:4, 4:].sum()) == pytest.approx(1.0, abs=1e-9)


# ----------------------------------------------------------- properties
coords = st.floats(min_value=-10.0, max_value=10.0, allow_nan=False, allow_infinity=False)
points = arrays(np.float64, (4, 3), elements=coords)


@settings(max_examples=200, deadline=None)
@given(points)
def test_property_gli_is_finite_bounded_and_symmetric(p: np.ndarray) -> None:
    a0, a1, b0, b1 = p
    g = gli(a0, a1, b0, b1)
    assert np.isfinite(g)
    assert abs(g) <= 0.5 + 1e-12
    assert gli(b0, b1, a0, a1) == pytest.approx(g, abs=1e-12)
    assert gli(a1, a0, b0, b1) == pytest.approx(-g, abs=1e-12)


@settings(max_examples=100, deadline=None)
@given(points)
def test_property_gli_matches_quadrature_when_well_separated(p: np.ndarray) -> None:
    a0, a1, b0, b1 = p
    la, lb = np.linalg.norm(a1 - a0), np.linalg.norm(b1 - b0)
    assume(min(la, lb) > 0.5)
    assume(_min_distance(a0, a1, b0, b1) > 0.2 * max(la, lb))
    assert gli(*p) == pytest.approx(gli_quadrature(*p), abs=1e-6)


@settings(max_examples=50, deadline=None)
@given(arrays(np.float64, (6, 2, 3), elements=coords))
def test_property_writhe_matrix_agrees_with_gli(seg: np.ndarray) -> None:
    t = writhe_matrix(seg)
    ref = gli(seg[:, None, 0], seg[:, None, 1], seg[None, :, 0], seg[None, :, 1])
    np.fill_diagonal(ref, 0.0)
    assert np.all(np.isfinite(t))
    # the fast path counts pairs within 1e-10 (relative) of coplanarity as coplanar, where
    # the integral jumps (e.g. an endpoint 1e-9 off the other segment): skip those
    a0, a1 = seg[:, None, 0], seg[:, None, 1]
    b0, b1 = seg[None, :, 0], seg[None, :, 1]
    da, db = a1 - a0, b1 - b0
    triple = np.abs(np.einsum("...i,...i", np.cross(db, da), b0 - a0))
    size = np.linalg.norm(da, axis=-1) * np.linalg.norm(db, axis=-1) * (np.abs(seg).max() + 1e-300)
    clear = triple > 1e-8 * size
    np.testing.assert_allclose(t[clear], ref[clear], atol=1e-7, rtol=0)
    assert np.all(np.abs(t[~clear]) <= 0.5)


# ------------------------------------------------ edge segments and coordinates
def _frame(h: np.ndarray, ps: float = 5e-4):
    from untwine.vision.depth import DepthFrame

    return DepthFrame(h.astype(np.float32), pixel_size=ps)


def test_edge_segments_are_lifted_on_the_object_side() -> None:
    from untwine.vision.topology import detect_edge_segments

    h = np.zeros((120, 120), np.float32)
    h[30:90, 40:80] = 0.02  # a 20 mm high box
    h[50:52, 55:57] = np.nan  # speckle inside
    segs = detect_edge_segments(_frame(h))
    assert 4 <= len(segs) <= 8
    assert np.all(np.isfinite(segs.points))
    np.testing.assert_allclose(segs.points[..., 2], 0.02)  # the high side, not the floor
    np.testing.assert_allclose(segs.points[..., 0], segs.pixels[..., 0] * 5e-4, rtol=1e-6)
    np.testing.assert_allclose(segs.points[..., 1], -segs.pixels[..., 1] * 5e-4, rtol=1e-6)
    mids = segs.midpoints
    assert np.all(np.diff(np.floor(mids[:, 1])) >= 0)  # raster order
    # the edges lie on the box outline (within 1.5 px)
    u, v = segs.pixels[..., 0], segs.pixels[..., 1]
    on_x = (np.abs(u - 39.5) < 1.5) | (np.abs(u - 79.5) < 1.5)
    on_y = (np.abs(v - 29.5) < 1.5) | (np.abs(v - 89.5) < 1.5)
    assert np.all(on_x | on_y)


def test_edge_segments_caps() -> None:
    from untwine.vision.topology import SegmentConfig, detect_edge_segments

    h = np.zeros((120, 120), np.float32)
    h[30:90, 40:80] = 0.02
    assert len(detect_edge_segments(_frame(h), SegmentConfig(max_segments=2))) <= 2
    assert len(detect_edge_segments(_frame(h), SegmentConfig(min_length=1.0))) == 0
    with pytest.raises(UntwineError):
        SegmentConfig(lsd_scale=0.0)


@pytest.mark.parametrize(
    "h", [np.zeros((30, 30)), np.full((30, 30), np.nan), np.ones((2, 2)), np.zeros((1, 1))]
)
def test_edge_segments_of_featureless_images_are_empty(h: np.ndarray) -> None:
    from untwine.vision.topology import detect_edge_segments, topology_coordinates

    frame = _frame(h)
    assert len(detect_edge_segments(frame)) == 0
    tc = topology_coordinates(frame)
    assert (tc.writhe, tc.density, tc.centre, tc.n_segments) == (0.0, 0.0, None, 0)
    assert tc.centre_mask.shape == h.shape and not tc.centre_mask.any()


def test_writhe_density_and_centre_of_a_known_matrix() -> None:
    from untwine.vision.topology import centre_pair, writhe_density

    a = np.zeros((5, 5))
    a[0, 1] = 0.3
    a[2, 3] = 0.1
    a[1, 2] = 0.1
    a = a + a.T
    w, d = writhe_density(a)
    assert w == pytest.approx(0.5 / 5)  # sum over unordered pairs / n
    assert d == pytest.approx(1 / 3)  # one of three non-zero pairs above their mean
    i, j = centre_pair(a)
    # centre of mass of the upper triangle: rows (0*.3 + 2*.1 + 1*.1)/.5, cols (1*.3+3*.1+2*.1)/.5
    assert (i, j) == (1, 2)
    assert centre_pair(np.zeros((4, 4))) is None
    assert writhe_density(np.zeros((1, 1))) == (0.0, 0.0)


def test_topology_of_crossing_bars() -> None:
    from untwine.vision.topology import topology_coordinates

    h = np.zeros((200, 200), np.float32)
    h[90:110, 20:180] = 0.01  # lower bar
    h[20:180, 90:110] = 0.02  # upper bar crossing it
    tc = topology_coordinates(_frame(h))
    assert tc.writhe > 0.05 and 0 < tc.density < 1
    assert tc.centre is not None and tc.centre[0] < tc.centre[1]
    ys, xs = np.nonzero(tc.centre_mask)
    assert ys.size > 0
    # the centre is at the crossing
    assert 60 < ys.mean() < 140 and 60 < xs.mean() < 140
    # signed vs unsigned: the signed sum nearly cancels, |T| does not
    from untwine.vision.topology import detect_edge_segments

    t = writhe_matrix(detect_edge_segments(_frame(h)).points)
    assert abs(np.triu(t, 1).sum()) < 0.5 * np.triu(np.abs(t), 1).sum()


def test_segment_config_bounds_and_the_empty_segment_set() -> None:
    from untwine.vision.topology import EdgeSegments, SegmentConfig

    for ok in (
        dict(min_length=0.0),
        dict(sample_reach=0.0),
        dict(fill_holes=0.0),
        dict(lsd_scale=1.0),
        dict(max_segments=0),
    ):
        SegmentConfig(**ok)  # type: ignore[arg-type]
    for bad, message in (
        (dict(min_length=-0.001), "min_length must be >= 0 metres, got -0.001"),
        (dict(fill_holes=float("nan")), "fill_holes must be >= 0 metres"),
        (dict(lsd_scale=0.0), r"lsd_scale must be in \(0, 1\], got 0.0"),
        (dict(lsd_scale=1.5), "lsd_scale must be in"),
        (dict(max_segments=-1), "^segment config: max_segments must be >= 0$"),
    ):
        with pytest.raises(UntwineError, match=message):
            SegmentConfig(**bad)  # type: ignore[arg-type]
    e = EdgeSegments.empty()
    assert e.pixels.shape == (0, 2, 2) and e.pixels.dtype == np.float32
    assert e.points.shape == (0, 2, 3) and e.points.dtype == np.float64


# ------------------------------------------------ precision, blocks and thresholds
def _rotated_pairs(seed: int, count: int, scale: float, offset: float) -> np.ndarray:
    """(count, 4, 3) well-separated random pairs, scaled to ``scale`` metres around ``offset``."""
    return np.array(_random_pairs(seed, count)) * scale + offset


def test_gli_computes_in_float64_whatever_the_input_dtype() -> None:
    p = _rotated_pairs(21, 12, 0.01, 0.3)
    p32 = p.astype(np.float32)
    exact = gli(*[p32[:, k].astype(np.float64) for k in range(4)])
    from_32 = gli(*[p32[:, k] for k in range(4)])
    np.testing.assert_allclose(from_32, exact, atol=1e-13, rtol=0)
    seg = p32.reshape(-1, 2, 3)
    np.testing.assert_allclose(
        writhe_matrix(seg), writhe_matrix(seg.astype(np.float64)), atol=1e-13, rtol=0
    )


def test_writhe_matrix_of_one_non_degenerate_pair_is_its_gli() -> None:
    p = _random_pairs(4, 1)[0]
    t = writhe_matrix(p.reshape(2, 2, 3))
    assert t[0, 1] == t[1, 0] == pytest.approx(gli(*p), abs=1e-12)
    assert abs(t[0, 1]) > 1e-3


@pytest.mark.parametrize("block", [1, 7, 128])
def test_writhe_matrix_row_blocks_cover_every_pair(block: int) -> None:
    rng = np.random.default_rng(8)
    seg = rng.normal(size=(300, 2, 3)) * 0.01 + np.array([0.2, 0.1, 0.05])
    seg[150, 0] = seg[149, 1]  # shared endpoints in later blocks: the near-pair path
    seg[290, 1] = seg[7, 0]
    seg[200] = seg[5] + np.array([0.0, 0.0, 1e-9])  # nearly the same segment as 5
    ref = gli(seg[:, None, 0], seg[:, None, 1], seg[None, :, 0], seg[None, :, 1])
    np.fill_diagonal(ref, 0.0)
    t = writhe_matrix(seg, block=block)
    np.testing.assert_allclose(t, ref, atol=1e-9, rtol=0)
    assert np.count_nonzero(np.abs(t) > 1e-6) > 0.5 * t.size


def test_writhe_matrix_is_exact_far_from_the_origin() -> None:
    # metres-sized workcell coordinates, millimetre segments: the Gram-matrix path must
    # centre the points first or lose every digit
    p = _rotated_pairs(9, 20, 0.003, np.array([120.0, -80.0, 45.0]))
    seg = p.reshape(-1, 2, 3)
    ref = gli(seg[:, None, 0], seg[:, None, 1], seg[None, :, 0], seg[None, :, 1])
    np.fill_diagonal(ref, 0.0)
    np.testing.assert_allclose(writhe_matrix(seg), ref, atol=1e-7, rtol=0)


def test_coplanarity_band_is_relative_to_lengths_and_extent() -> None:
    # a 10 mm and a 5.4 mm segment about 20 mm apart in a plane, the second one's end
    # lifted off it by ``lift``: the triple product is 2e-4 m^2 * lift, and writhe_matrix
    # counts as coplanar |triple| <= 1e-10 |da| |db| (reach + radius) = 1.7e-16, i.e.
    # lift <= 8.7e-13. Outside the band it follows eq. 2.1 to 1e-3 even for tiny GLIs.
    # (gli's closed form rounds such pairs to about 0 by itself: its band only decides
    # between an exact 0 and a value far below ZERO_GLI.)
    a0, a1 = np.array([0.0, 0.0, 0.0]), np.array([0.01, 0.0, 0.0])
    b0 = np.array([0.004, 0.02, 0.0])
    for lift, coplanar in ((1e-16, True), (5e-13, True), (1e-12, False), (1e-9, False)):
        b1 = np.array([0.006, 0.015, lift])
        t = writhe_matrix(np.stack([[a0, a1], [b0, b1]]))[0, 1]
        ref = gli_quadrature(a0, a1, b0, b1)
        assert (t == 0.0) == coplanar, lift
        if not coplanar:
            assert t == pytest.approx(ref, rel=1e-3)
        assert abs(gli(a0, a1, b0, b1) - ref) < 1e-11
    assert gli(a0, a1, b0, np.array([0.006, 0.015, 1e-16])) == 0.0


def test_writhe_matrix_recomputes_nearly_touching_pairs() -> None:
    # endpoints 1e-14 .. 1e-6 m apart: the Gram-matrix distances lose every digit there
    rng = np.random.default_rng(17)
    for k in range(60):
        seg = rng.normal(size=(12, 2, 3)) * 0.02 + np.array([0.3, 0.2, 0.1])
        seg[1, 0] = seg[0, 1] + rng.normal(size=3) * 10.0 ** rng.uniform(-14, -6)
        ref = gli(seg[:, None, 0], seg[:, None, 1], seg[None, :, 0], seg[None, :, 1])
        np.fill_diagonal(ref, 0.0)
        np.testing.assert_allclose(writhe_matrix(seg), ref, atol=1e-9, rtol=0, err_msg=str(k))


def test_near_coplanar_pairs_never_give_nan() -> None:
    # normals of nearly coplanar pairs meet at dot products that round past +-1
    rng = np.random.default_rng(13)
    p = rng.normal(size=(4000, 4, 3))
    p[:, :, 2] = rng.normal(size=(4000, 4)) * 10.0 ** rng.uniform(-14, -6, size=(4000, 1))
    g = gli(p[:, 0], p[:, 1], p[:, 2], p[:, 3])
    assert np.all(np.isfinite(g)) and np.all(np.abs(g) <= 0.5)
    seg = p[:200].reshape(-1, 2, 3)
    assert np.all(np.isfinite(writhe_matrix(seg)))


def test_gli_and_writhe_matrix_errors_name_the_shape() -> None:
    with pytest.raises(
        UntwineError, match=r"gli: points must be arrays of shape \(\.\.\., 3\), got \(2,\)"
    ):
        gli(np.zeros(2), np.ones(2), np.zeros(2), np.ones(2))
    with pytest.raises(
        UntwineError, match=r"segments must have shape \(n, 2, 3\), got \(3, 3, 3\)"
    ):
        writhe_matrix(np.zeros((3, 3, 3)))
    with pytest.raises(UntwineError, match="^writhe_matrix: segment coordinates must be finite$"):
        writhe_matrix(np.full((3, 2, 3), np.nan))


def test_gli_of_non_finite_points_is_nan() -> None:
    p = _random_pairs(6, 1)[0]
    for bad in (np.nan, np.inf):
        q = p.copy()
        q[2, 1] = bad
        assert np.isnan(gli(*q))


# ------------------------------------------- height grey, edge ends, detectors, centre
def test_height_grey_maps_floor_to_0_and_top_to_255() -> None:
    from untwine.vision.topology import height_grey

    h = np.array([[0.0, 0.01, 0.02, np.nan], [-0.01, 0.005, 0.02, 0.0]], np.float32)
    np.testing.assert_array_equal(
        height_grey(_frame(h), fill_holes=0.0), [[85, 170, 255, 0], [0, 127, 255, 85]]
    )
    up = np.array(
        [[0.01, 0.02], [0.03, 0.05]], np.float32
    )  # all above the floor: 0 stays the bottom
    np.testing.assert_array_equal(height_grey(_frame(up), fill_holes=0.0), [[51, 102], [153, 255]])
    for flat in (np.zeros((3, 3)), np.full((3, 3), np.nan), np.full((3, 3), -0.01)):
        g = height_grey(_frame(flat))
        assert g.dtype == np.uint8 and g.shape == (3, 3) and not g.any()


def test_height_grey_fills_holes_smaller_than_the_disc_only() -> None:
    from untwine.vision.topology import height_grey

    h = np.zeros((40, 40), np.float32)
    h[5:35, 5:35] = 0.02
    h[10:13, 10:13] = np.nan  # 1.5 mm speckle
    h[20:31, 20:31] = np.nan  # 5.5 mm hole
    g = height_grey(_frame(h), fill_holes=0.003)  # 6 px disc at 0.5 mm/px
    assert np.all(g[10:13, 10:13] == 255)
    assert np.all(g[24:28, 24:28] == 0)
    assert not height_grey(_frame(h), fill_holes=0.0)[10:13, 10:13].any()
    one = h.copy()
    one[10:13, 10:13] = 0.02
    one[11, 11] = np.nan
    assert height_grey(_frame(one), fill_holes=0.001)[11, 11] == 255  # 2 px: a 3 px disc
    # the disc is in metres: at 1 mm/px the same 3 mm disc is 3 px and the speckle stays
    coarse = height_grey(_frame(h, ps=1e-3), fill_holes=0.003)
    assert not coarse[11, 11]
    assert np.all(height_grey(_frame(h, ps=1e-3), fill_holes=0.005)[10:13, 10:13] == 255)
    # a complete image is left as it is
    full = np.where(np.isfinite(h), h, 0.0).astype(np.float32)
    np.testing.assert_array_equal(height_grey(_frame(full)), height_grey(_frame(full), 0.0))


def test_end_heights_sample_inwards_and_across_on_the_high_side() -> None:
    from untwine.vision.topology import _end_heights

    h = np.zeros((30, 30), np.float32)
    h[:, 15:] = 0.02  # a step: high for u >= 15
    h[0:4, 18] = 0.05  # a spike 3 px beyond the step, at the top end only
    px = np.array([[[14.5, 1.0], [14.5, 28.0]]], np.float32)  # on the step, top to bottom
    np.testing.assert_allclose(_end_heights(h, px, 1), [[0.02, 0.02]])
    np.testing.assert_allclose(_end_heights(h, px, 3), [[0.05, 0.02]])  # reach 3 finds the spike
    # the same edge drawn the other way, and a diagonal edge: high side found either way
    np.testing.assert_allclose(_end_heights(h, px[:, ::-1], 3), [[0.02, 0.05]])
    d = np.zeros((30, 30), np.float32)
    vv, uu = np.mgrid[0:30, 0:30]
    d[uu > vv] = 0.01
    diag = np.array([[[5.0, 5.0], [25.0, 25.0]], [[20.0, 20.0], [8.0, 8.0]]], np.float32)
    np.testing.assert_allclose(_end_heights(d, diag, 2), [[0.01, 0.01], [0.01, 0.01]])
    # NaN pixels are skipped, an end with nothing valid is NaN
    n = h.copy()
    n[:, 14:17] = np.nan
    np.testing.assert_allclose(_end_heights(n, px, 3), [[0.05, 0.02]])
    assert np.isnan(_end_heights(np.full((30, 30), np.nan, np.float32), px, 2)).all()


def test_end_heights_reach_the_first_and_last_rows_and_columns() -> None:
    from untwine.vision.topology import _end_heights

    h = np.zeros((20, 20), np.float32)
    h[:, 0] = 0.01  # one-pixel stripes on the image border
    h[:, 19] = 0.02
    h[0, 5:15] = 0.03
    h[19, 5:15] = 0.04
    segs = np.array(
        [
            [[0.5, 4.0], [0.5, 15.0]],
            [[18.5, 4.0], [18.5, 15.0]],
            [[6.0, 0.5], [13.0, 0.5]],
            [[6.0, 18.5], [13.0, 18.5]],
        ],
        np.float32,
    )
    np.testing.assert_allclose(
        _end_heights(h, segs, 1), [[0.01] * 2, [0.02] * 2, [0.03] * 2, [0.04] * 2]
    )
    # samples past the border are clipped onto it, never wrap round
    w = np.zeros((20, 20), np.float32)
    w[:, 0] = 0.01
    w[:, 15:18] = 0.09
    np.testing.assert_allclose(_end_heights(w, segs[:1], 4), [[0.01, 0.01]])


def test_end_heights_of_a_short_segment_stay_on_its_own_half() -> None:
    from untwine.vision.topology import _end_heights

    h = np.zeros((20, 40), np.float32)
    h[8:12, 10:30] = 0.01
    h[8:12, 21:23] = 0.03  # a bump just past the middle of the segment below
    seg = np.array([[[18.0, 12.0], [22.0, 12.0]]], np.float32)  # 4 px along the bar's edge
    out = _end_heights(h, seg, 6)
    assert out[0, 0] == pytest.approx(0.01)  # the start end never samples past u = 20
    assert out[0, 1] == pytest.approx(0.03)
    two = np.array([[[18.0, 12.0], [22.0, 12.0]], [[2.0, 12.0], [38.0, 12.0]]], np.float32)
    np.testing.assert_allclose(_end_heights(h, two, 6)[0], out[0])  # per segment, not global


def _box(ps: float = 5e-4):
    h = np.zeros((120, 120), np.float32)
    h[30:90, 40:80] = 0.02  # 30 mm x 20 mm
    return _frame(h, ps)


@pytest.mark.parametrize("scale", [1.0, 0.8, 0.6, 0.5])
def test_edge_segments_lie_on_the_outline(scale: float) -> None:
    from untwine.vision.topology import SegmentConfig, detect_edge_segments

    # the box's sides lie between pixel centres 29|30, 89|90 (rows), 39|40, 79|80 (columns)
    segs = detect_edge_segments(_box(), SegmentConfig(lsd_scale=scale))
    u, v = segs.pixels[..., 0], segs.pixels[..., 1]
    along_v = np.abs(u[:, 0] - u[:, 1]) < np.abs(v[:, 0] - v[:, 1])
    side = np.where(along_v[:, None], u, v)
    truth = np.where(along_v[:, None], np.where(u < 60, 39.5, 79.5), np.where(v < 60, 29.5, 89.5))
    assert np.abs(side - truth).mean() <= 0.15, (scale, side)
    assert segs.pixels.dtype == np.float32 and segs.points.dtype == np.float64
    mids = segs.midpoints
    key = np.floor(mids[:, 1]) * 1e4 + mids[:, 0]
    assert np.all(np.diff(key) >= 0)  # raster order: rows, then columns


def test_edge_segment_lengths_filter_and_cap_keep_the_longest() -> None:
    from untwine.vision.topology import SegmentConfig, detect_edge_segments

    def lengths(cfg: SegmentConfig) -> np.ndarray:
        segs = detect_edge_segments(_box(), cfg)
        return np.linalg.norm(segs.points[:, 1, :2] - segs.points[:, 0, :2], axis=1)

    all_sides = lengths(SegmentConfig())
    assert len(all_sides) == 4 and np.sum(all_sides > 0.025) == 2
    long_sides = lengths(SegmentConfig(min_length=0.025))
    assert len(long_sides) == 2 and np.all(long_sides > 0.025)
    capped = lengths(SegmentConfig(max_segments=2))
    assert len(capped) == 2 and np.all(capped > 0.025)
    assert len(lengths(SegmentConfig(max_segments=1))) == 1
    assert len(lengths(SegmentConfig(min_length=0.05))) == 0


def test_edge_segments_use_the_configured_hole_filling_and_reach() -> None:
    from untwine.vision.topology import SegmentConfig, detect_edge_segments

    h = _box().data.copy()
    h[50:62, 50:62] = np.nan  # a 6 mm hole inside the box
    assert len(detect_edge_segments(_frame(h), SegmentConfig(fill_holes=0.008))) == 4
    assert len(detect_edge_segments(_frame(h), SegmentConfig(fill_holes=0.0))) > 4
    # a 2 mm wide, 5 mm high step around the box: LSD sees one edge in the middle of it;
    # 1 px across reaches only the step, 1.5 mm (3 px) the top
    s = np.zeros((120, 120), np.float32)
    s[26:94, 36:84] = 0.005
    s[30:90, 40:80] = 0.02
    for reach, top in ((0.0, 0.005), (0.0015, 0.02)):
        segs = detect_edge_segments(_frame(s), SegmentConfig(sample_reach=reach, min_length=0.02))
        assert len(segs) == 4
        np.testing.assert_allclose(segs.points[..., 2].max(axis=1), top)


def test_edge_segments_of_thin_images() -> None:
    from untwine.vision.topology import SegmentConfig, detect_edge_segments

    cfg = SegmentConfig(min_length=0.0)
    for shape, found in (((4, 60), True), ((60, 4), True), ((3, 60), False), ((60, 3), False)):
        h = np.zeros(shape, np.float32)
        if shape[0] > shape[1]:  # a step along the long side
            h[:, : shape[1] // 2] = 0.02
        else:
            h[: shape[0] // 2] = 0.02
        assert (len(detect_edge_segments(_frame(h), cfg)) > 0) == found, shape


def test_an_opencv_without_lsd_says_what_to_install(monkeypatch) -> None:
    import untwine.vision.topology as topo

    def missing(*args, **kwargs):
        raise AttributeError("createLineSegmentDetector")

    monkeypatch.setattr(topo, "_LSD_CACHE", {})
    monkeypatch.setattr(topo.cv2, "createLineSegmentDetector", missing)
    with pytest.raises(UntwineError, match=r"no line segment detector: install opencv-python"):
        topo.detect_edge_segments(_box())


def test_as_height_map_names_what_it_got() -> None:
    from untwine.vision.topology import as_height_map

    with pytest.raises(UntwineError, match="^expected a DepthFrame height map, got ndarray$"):
        as_height_map(np.zeros((4, 4)))  # type: ignore[arg-type]


def test_writhe_density_counts_only_pairs_above_zero_and_strictly_above_the_mean() -> None:
    from untwine.vision.topology import ZERO_GLI, centre_pair, writhe_density

    assert writhe_density(np.zeros((3, 3))) == (0.0, 0.0)
    even = np.full((4, 4), 0.25)
    np.fill_diagonal(even, 0.0)
    assert writhe_density(even)[1] == 0.0  # none is above the mean of equal values
    at_zero = np.zeros((3, 3))
    at_zero[0, 1] = at_zero[1, 0] = ZERO_GLI
    assert writhe_density(at_zero)[1] == 0.0
    assert centre_pair(at_zero) is None
    at_zero[0, 2] = at_zero[2, 0] = 0.1  # one pair above zero: never above its own mean
    assert writhe_density(at_zero)[1] == 0.0
    assert centre_pair(at_zero) == (0, 2)


@pytest.mark.parametrize(
    ("pair", "value"), [((0, 3), 0.2), ((2, 3), 1.0), ((0, 1), 0.05), ((1, 3), 0.5)]
)
def test_centre_pair_of_a_single_pair_is_that_pair(pair: tuple[int, int], value: float) -> None:
    from untwine.vision.topology import centre_pair

    t = np.zeros((4, 4))
    t[pair] = t[pair[::-1]] = value
    assert centre_pair(t) == pair


def test_centre_mask_covers_both_segments_with_the_given_thickness() -> None:
    from untwine.vision.topology import EdgeSegments, centre_mask

    px = np.array([[[10, 50], [40, 50]], [[60, 50], [90, 50]], [[10, 10], [10, 30]]], np.float32)
    segs = EdgeSegments(px, np.zeros((3, 2, 3)))
    rows = {}
    for thickness in (1, 3, 5):
        m = centre_mask(segs, (0, 1), (100, 100), thickness)
        assert m.dtype == bool
        rows[thickness] = np.count_nonzero(m[:, 25])
        assert np.count_nonzero(m[:, 75]) == rows[thickness]
        assert m[50, 50]  # the gap between the two segments is covered (convex hull)
        assert not m[:, :5].any() and not m[20].any()  # the third segment is not in the pair
    assert rows[1] == 1 < rows[3] < rows[5]
    assert np.count_nonzero(centre_mask(segs, (0, 1), (100, 100))[:, 25]) == rows[3]  # default
    assert not centre_mask(segs, None, (100, 100)).any()
    assert not centre_mask(EdgeSegments.empty(), (0, 1), (100, 100)).any()


def test_topology_coordinates_use_the_config_and_a_2_mm_mask(monkeypatch) -> None:
    import untwine.vision.topology as topo

    h = np.zeros((200, 200), np.float32)
    h[90:110, 20:180] = 0.01
    h[20:180, 90:110] = 0.02
    assert topo.topology_coordinates(_frame(h), topo.SegmentConfig(max_segments=3)).n_segments == 3
    seen = []
    real = topo.centre_mask

    def spy(segments, pair, shape, thickness=3):
        seen.append(thickness)
        return real(segments, pair, shape, thickness)

    monkeypatch.setattr(topo, "centre_mask", spy)
    topo.topology_coordinates(_frame(h, ps=5e-4))
    topo.topology_coordinates(_frame(h, ps=2.5e-4))
    topo.topology_coordinates(_frame(h, ps=4e-3))
    assert seen == [4, 8, 1]


def test_edge_segments_come_in_raster_order_of_their_midpoints(monkeypatch) -> None:
    import untwine.vision.topology as topo

    # midpoints (u, v): rows by floor(v) first, then columns; v's fraction never decides
    lines = np.array(
        [
            [40, 20.9, 60, 20.9],  # (50, 20.9)
            [10, 20.1, 30, 20.1],  # (20, 20.1)
            [10, 5.0, 30, 5.0],  # (20, 5)
            [70, 20.0, 90, 20.0],  # (80, 20)
            [10, 40.0, 10, 60.0],  # (10, 50)
        ],
        np.float32,
    )
    monkeypatch.setattr(topo, "_detect_lines", lambda grey, cfg: lines)
    segs = topo.detect_edge_segments(_frame(np.full((80, 100), 0.01)))
    np.testing.assert_allclose(
        segs.midpoints, [[20, 5], [20, 20.1], [50, 20.9], [80, 20], [10, 50]]
    )


def test_two_segments_have_a_writhe_a_density_and_a_centre() -> None:
    from untwine.vision.topology import centre_pair, writhe_density

    t = np.array([[0.0, 0.3], [0.3, 0.0]])
    assert writhe_density(t) == (pytest.approx(0.15), 0.0)
    assert centre_pair(t) == (0, 1)


def test_end_heights_never_wrap_round_the_top_border() -> None:
    from untwine.vision.topology import _end_heights

    h = np.zeros((20, 20), np.float32)
    h[0, :] = 0.01
    h[15:18, :] = 0.09  # where a negative row index would wrap to
    seg = np.array([[[4.0, 0.5], [15.0, 0.5]]], np.float32)
    np.testing.assert_allclose(_end_heights(h, seg, 4), [[0.01, 0.01]])


def test_hole_filling_leaves_gaps_between_objects_open() -> None:
    from untwine.vision.topology import height_grey

    h = np.zeros((30, 30), np.float32)
    h[5:25, 5:14] = 0.02
    h[5:25, 16:25] = 0.02  # a 2 px gap between two plateaus
    h[10, 8] = np.nan  # one missing pixel elsewhere switches the filling on
    g = height_grey(_frame(h), fill_holes=0.003)
    assert g[10, 8] == 255 and not g[5:25, 14:16].any()


def test_a_single_raised_pixel_gives_no_segments() -> None:
    from untwine.vision.topology import SegmentConfig, centre_mask, detect_edge_segments

    h = np.zeros((30, 30), np.float32)
    h[15, 15] = 0.02  # a single raised pixel: no line anywhere
    assert len(detect_edge_segments(_frame(h), SegmentConfig())) == 0
    from untwine.vision.topology import EdgeSegments

    assert centre_mask(EdgeSegments.empty(), None, (4, 4)).dtype == bool


def test_a_detector_that_finds_nothing_gives_no_segments(monkeypatch) -> None:
    import untwine.vision.topology as topo

    for nothing in (None, np.zeros((0, 4), np.float32)):
        monkeypatch.setattr(topo, "_detect_lines", lambda grey, cfg, r=nothing: r)
        assert len(topo.detect_edge_segments(_box())) == 0


# Exact cases for the survivors of the 2026-12-24 run of vision/topology.py.


def test_a_tiny_segment_touching_another_s_middle_links_nothing() -> None:
    """The example hypothesis found: a segment 4e-13 long whose end lies on another's
    middle (and 4e-13 off every other coordinate). Both forms must give no linking (the
    fast path read -0.97 before short segments were recomputed directly)."""
    from untwine.vision.topology import writhe_matrix

    e = 3.87332356e-13
    seg = np.full((6, 2, 3), e)
    seg[0, 0, 1], seg[1, 0, 1], seg[2, 1, 2] = 7.75, 0.0, 1.5
    seg[4, 0, 0], seg[4, 1, 0] = -1.0, 1.0
    assert np.abs(writhe_matrix(seg)).max() == 0.0


def test_end_heights_sample_exactly_their_grid() -> None:
    """A segment along u from (10, 20) to (30, 20), reach 3: each end samples 1..3 px
    inwards times -3..3 px across (v 17..23). Tall pixels just outside the start's grid
    (4 px across, the end pixel itself, 4 px inwards) are not seen."""
    from untwine.vision.topology import _end_heights

    h = np.zeros((40, 40), np.float32)
    h[20, 12] = 0.001  # inward 2, across 0: in the start's grid
    h[17, 28] = 0.002  # the far end: inward 2, across -3
    h[24, 12] = 0.009  # across +4
    h[22, 10] = 0.008  # inward 0
    h[20, 14] = 0.007  # inward 4
    seg = np.array([[[10.0, 20.0], [30.0, 20.0]]], np.float32)
    np.testing.assert_array_equal(_end_heights(h, seg, 3), [[np.float32(0.001), np.float32(0.002)]])


def test_end_heights_of_a_segment_under_a_pixel_sample_across_by_whole_pixels() -> None:
    """Half a pixel long, the segment's direction is still a unit vector: 3 px across from
    it lies row 23 (a direction of length 0.5 would reach row 21.5)."""
    from untwine.vision.topology import _end_heights

    h = np.zeros((40, 40), np.float32)
    h[23, 20] = 0.005
    seg = np.array([[[20.0, 20.0], [20.5, 20.0]]], np.float32)
    np.testing.assert_array_equal(_end_heights(h, seg, 3), [[np.float32(0.005)] * 2])


def test_the_longest_segments_kept_are_the_first_detected_among_equals(monkeypatch) -> None:
    """A hundred segments 20 or 10 px long (a seeded mix), 25 kept: the first 25 of the
    long ones in the order detected (a stable sort; an unstable one reorders equal keys
    among others on arrays this long)."""
    import untwine.vision.topology as topo

    long = np.random.default_rng(0).random(100) < 0.5
    lines = np.array(
        [[5.0, 2.0 * k + 1, 25.0 if long[k] else 15.0, 2.0 * k + 1] for k in range(100)],
        np.float32,
    )
    monkeypatch.setattr(topo, "_detect_lines", lambda grey, cfg: lines)
    segs = topo.detect_edge_segments(
        _frame(np.full((210, 40), 0.01)), topo.SegmentConfig(max_segments=25)
    )
    first = [2.0 * k + 1 for k in np.flatnonzero(long)[:25]]
    assert sorted(segs.midpoints[:, 1].tolist()) == first


def test_height_grey_fills_holes_up_to_its_odd_disc() -> None:
    """3 mm at 0.5 mm is 6 px, made odd: a 7 px disc closes a 6 px wide stripe of missing
    pixels across a plateau, not a 7 px one; and, a disc and not a square, not a diagonal
    channel 8 px wide either (a 7 x 7 square would not fit in it, and would fill it). The
    default fills 3 mm."""
    from untwine.vision.topology import height_grey

    for width, filled in ((6, True), (7, False)):
        h = np.full((60, 60), 0.01, np.float32)
        h[:, 20 : 20 + width] = np.nan
        g = height_grey(_frame(h), fill_holes=0.003)
        assert (g[30, 20 + width // 2] == 255) == filled, width
        np.testing.assert_array_equal(height_grey(_frame(h)), g)
    vv, uu = np.mgrid[0:80, 0:80]
    h = np.full((80, 80), 0.01, np.float32)
    h[np.abs(uu - vv) < 4 * np.sqrt(2)] = np.nan  # 8 px across the channel
    assert height_grey(_frame(h), fill_holes=0.003)[40, 40] == 0
