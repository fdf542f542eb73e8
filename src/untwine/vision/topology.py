"""Gauss linking integrals, writhe matrices and topology coordinates (thesis 2.2).

Gauss linking integral of two straight segments
-----------------------------------------------
Equation 2.1 of the thesis, for curves :math:`\\gamma_1, \\gamma_2`::

    GLI = 1/(4 pi) \\int\\int (d g1 x d g2) . (g1 - g2) / |g1 - g2|^3

Summed over all segment pairs of two closed polygons it is their linking
number. For two straight segments ``a(s) = a0 + s (a1 - a0)`` and
``b(t) = b0 + t (b1 - b0)``, ``s, t`` in [0, 1], the integrand is the signed
area element swept on the unit sphere by the relative direction
``r(s, t) = (b(t) - a(s)) / |b(t) - a(s)|``: the vectors ``b(t) - a(s)`` fill
the planar parallelogram with corners ``r00 = b0 - a0``, ``r01 = b1 - a0``,
``r11 = b1 - a1`` and ``r10 = b0 - a1`` (in that cyclic order), so ``|GLI|``
is the solid angle ``Omega`` of that parallelogram seen from the origin,
divided by 4 pi. Expanding the integrand's numerator, ``(a1 - a0) x (b1 - b0)``
dotted with ``a(s) - b(t) = -(b0 - a0) + s (a1 - a0) - t (b1 - b0)``, only the
constant term survives, so its sign is the same everywhere on the square:
``sign(((b1 - b0) x (a1 - a0)) . (b0 - a0))``.

The solid angle of the spherical quadrilateral with vertices ``r00, r01, r11,
r10`` follows from Gauss-Bonnet: with ``n_k`` the unit normal of the plane
through the origin and the k-th edge (``n1 ~ r00 x r01``, ``n2 ~ r01 x r11``,
``n3 ~ r11 x r10``, ``n4 ~ r10 x r00``), the interior angle at the vertex
shared by edges k and k+1 is ``pi - arccos(n_k . n_{k+1})``, and the area is
the sum of the interior angles minus 2 pi::

    Omega = sum_k (pi - arccos(n_k . n_{k+1})) - 2 pi = sum_k arcsin(n_k . n_{k+1})

which is the closed form of Klenin & Langowski (2000). Degenerate pairs
(parallel, touching, sharing an endpoint, intersecting, zero length, any
coplanar pair) have a vanishing triple product and give exactly 0.

Topology coordinates of a depth image
-------------------------------------
Edges of the height map are detected as straight line segments, lifted to
3-D in metres, and the writhe matrix ``T`` (pairwise GLI) gives the writhe
``w``, density ``d`` and centre ``c`` of section 2.2.2 (see
:func:`topology_coordinates` for how we aggregate, and why unsigned).
"""

from __future__ import annotations

from dataclasses import dataclass

import cv2
import numpy as np

from untwine.errors import UntwineError
from untwine.vision.depth import DepthFrame

FOUR_PI = 4.0 * np.pi

_REL_EPS = 1e-12
"""Pairs whose triple product is below this fraction of its scale count as coplanar."""

_NEAR = 1e-3
"""writhe_matrix recomputes directly the pairs whose endpoints come closer than
this fraction of the segments' extent, and those with a segment shorter than it (the
Gram-matrix path loses precision)."""


# --------------------------------------------------------------------------- GLI
def _unit(v: np.ndarray) -> np.ndarray:
    n = np.sqrt(np.einsum("...i,...i->...", v, v))
    with np.errstate(invalid="ignore", divide="ignore"):
        out = v / n[..., None]
    return np.where(n[..., None] > 0, out, 0.0)


def _dot(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    return np.einsum("...i,...i->...", a, b)


def _gli_core(a0: np.ndarray, a1: np.ndarray, b0: np.ndarray, b1: np.ndarray) -> np.ndarray:
    """GLI of broadcast (..., 3) float64 arrays; the closed form above."""
    r00 = b0 - a0
    r01 = b1 - a0
    r11 = b1 - a1
    r10 = b0 - a1
    da = a1 - a0
    db = b1 - b0
    triple = _dot(np.cross(db, da), r00)
    # scale of the triple product: |da| |db| times the largest vertex distance
    la = np.sqrt(_dot(da, da))
    lb = np.sqrt(_dot(db, db))
    lr = np.sqrt(np.maximum.reduce([_dot(r, r) for r in (r00, r01, r11, r10)]))
    planar = np.abs(triple) <= _REL_EPS * la * lb * lr
    n1 = _unit(np.cross(r00, r01))
    n2 = _unit(np.cross(r01, r11))
    n3 = _unit(np.cross(r11, r10))
    n4 = _unit(np.cross(r10, r00))
    omega = (
        np.arcsin(np.clip(_dot(n1, n2), -1.0, 1.0))
        + np.arcsin(np.clip(_dot(n2, n3), -1.0, 1.0))
        + np.arcsin(np.clip(_dot(n3, n4), -1.0, 1.0))
        + np.arcsin(np.clip(_dot(n4, n1), -1.0, 1.0))
    )
    # non-finite input gives a NaN triple product (never "coplanar"), so NaN comes out
    return np.where(planar, 0.0, np.sign(triple) * np.abs(omega) / FOUR_PI)


def gli(a0: np.ndarray, a1: np.ndarray, b0: np.ndarray, b1: np.ndarray) -> np.ndarray | float:
    """Gauss linking integral between segments a0->a1 and b0->b1 (thesis eq. 2.1).

    Arguments are arrays of shape ``(..., 3)`` that broadcast against each
    other; the result has the broadcast leading shape (a Python float for
    single segments). Signed and normalised by 1/(4 pi): summed over all
    segment pairs of two closed polygons it gives their linking number.
    Symmetric (``gli(a, b) == gli(b, a)``) and odd under reversing either
    segment. Degenerate pairs (parallel, touching, shared endpoint,
    intersecting, zero length, coplanar) give 0; non-finite coordinates give
    NaN. Computed in float64.
    """
    arrs = [np.asarray(x, dtype=np.float64) for x in (a0, a1, b0, b1)]
    for x in arrs:
        if x.ndim == 0 or x.shape[-1] != 3:
            raise UntwineError(f"gli: points must be arrays of shape (..., 3), got {x.shape}")
    out = _gli_core(*arrs)
    if out.ndim == 0:
        return float(out)
    return out


def gli_quadrature(
    a0: np.ndarray,
    a1: np.ndarray,
    b0: np.ndarray,
    b1: np.ndarray,
    nodes: int = 24,
    panels: int = 16,
) -> float:
    """Slow, obviously correct reference: eq. 2.1 by composite Gauss-Legendre.

    Integrates the double integral over [0, 1]^2 with ``panels`` sub-intervals
    of ``nodes`` Gauss-Legendre points on each axis. Single segments only.
    Accurate to ~1e-10 unless the segments nearly touch.
    """
    a0, a1, b0, b1 = (np.asarray(x, dtype=np.float64).reshape(3) for x in (a0, a1, b0, b1))
    x, wts = np.polynomial.legendre.leggauss(nodes)
    edges = np.linspace(0.0, 1.0, panels + 1)
    half = 0.5 * np.diff(edges)
    s = (edges[:-1, None] + half[:, None] * (x[None, :] + 1.0)).ravel()
    ws = (half[:, None] * wts[None, :]).ravel()
    da = a1 - a0
    db = b1 - b0
    ga = a0[None, :] + s[:, None] * da[None, :]  # (m, 3)
    gb = b0[None, :] + s[:, None] * db[None, :]
    diff = ga[:, None, :] - gb[None, :, :]  # g1 - g2, (m, m, 3)
    num = diff @ np.cross(da, db)
    den = np.linalg.norm(diff, axis=-1) ** 3
    integrand = num / den
    return float(ws @ integrand @ ws / FOUR_PI)


def writhe_matrix(segments: np.ndarray, block: int = 128) -> np.ndarray:
    """Pairwise GLI of ``segments`` (n, 2, 3) -> (n, n) float64 matrix.

    ``T[i, j] = gli(s_i, s_j)``: symmetric, zero diagonal. The fast path
    (held against :func:`gli` by the tests): endpoints are centred, every
    pairwise dot product of endpoints comes from four Gram matrices (BLAS),
    the triple product from the segments' Plucker coordinates
    (``(db x da) . (b0 - a0) = da . (b0 x b1) + db . (a0 x a1)``), and the
    solid angle of the relative-position parallelogram from its two triangles
    with the formula of Van Oosterom & Strackee (1983),
    ``tan(Omega / 2) = N / (|r1||r2||r3| + (r1.r2)|r3| + (r1.r3)|r2| + (r2.r3)|r1|)``.
    Only the upper triangle is computed, in row blocks of ``block`` rows;
    pairs whose endpoints nearly meet, or with a segment shorter than ``_NEAR`` of the
    extent, are recomputed with the direct form.
    Pairs within 1e-10 (relative to the segments' lengths and extent) of
    coplanarity count as coplanar (0), a slightly wider band than :func:`gli`'s,
    where the integral jumps anyway.
    """
    seg = np.asarray(segments, dtype=np.float64)
    if seg.ndim != 3 or seg.shape[1:] != (2, 3):
        raise UntwineError(f"writhe_matrix: segments must have shape (n, 2, 3), got {seg.shape}")
    n = seg.shape[0]
    out = np.zeros((n, n), dtype=np.float64)
    if n < 2:
        return out
    if not np.all(np.isfinite(seg)):
        raise UntwineError("writhe_matrix: segment coordinates must be finite")
    centre = seg.reshape(-1, 3).mean(axis=0)
    p0 = seg[:, 0] - centre
    p1 = seg[:, 1] - centre
    d = p1 - p0
    m = np.cross(p0, p1)
    q0 = np.einsum("ij,ij->i", p0, p0)
    q1 = np.einsum("ij,ij->i", p1, p1)
    c = np.einsum("ij,ij->i", p0, p1)
    length = np.sqrt(np.einsum("ij,ij->i", d, d))
    radius = float(np.sqrt(max(q0.max(), q1.max())))
    short = length < _NEAR * radius
    scale = 2.0 / FOUR_PI
    for s in range(0, n, block):
        e = min(n, s + block)
        rows = slice(s, e)
        cols = slice(s, n)  # upper triangle only (j >= s)
        a0, a1 = p0[rows], p1[rows]
        b0, b1 = p0[cols].T, p1[cols].T
        g00, g01, g11, g10 = a0 @ b0, a0 @ b1, a1 @ b1, a1 @ b0
        q0i, q1i, ci = q0[rows, None], q1[rows, None], c[rows, None]
        q0j, q1j, cj = q0[cols], q1[cols], c[cols]
        s00 = q0j + q0i - 2.0 * g00  # |b0 - a0|^2
        s01 = q1j + q0i - 2.0 * g01  # |b1 - a0|^2
        s11 = q1j + q1i - 2.0 * g11  # |b1 - a1|^2
        s10 = q0j + q1i - 2.0 * g10  # |b0 - a1|^2
        l00 = np.sqrt(np.maximum(s00, 0.0))
        l01 = np.sqrt(np.maximum(s01, 0.0))
        l11 = np.sqrt(np.maximum(s11, 0.0))
        l10 = np.sqrt(np.maximum(s10, 0.0))
        d00_01 = cj - g01 - g00 + q0i
        d01_11 = q1j - g11 - g01 + ci
        d11_10 = cj - g11 - g10 + q1i
        d10_00 = q0j - g00 - g10 + ci
        d00_11 = cj - g10 - g01 + ci
        den1 = l00 * l01 * l11 + d00_01 * l11 + d00_11 * l01 + d01_11 * l00
        den2 = l00 * l11 * l10 + d00_11 * l10 + d10_00 * l11 + d11_10 * l00
        triple = d[rows] @ m[cols].T + m[rows] @ d[cols].T
        # both triangles have numerator -triple; GLI = -Omega / (4 pi)
        omega = np.arctan2(-triple, den1) + np.arctan2(-triple, den2)
        reach = np.sqrt(np.maximum(np.maximum(s00, s01), np.maximum(np.maximum(s11, s10), 0.0)))
        tol = 1e-10 * length[rows, None] * length[None, cols] * (reach + radius)
        block_out = np.where(np.abs(triple) <= tol, 0.0, -scale * omega)
        # Gram-matrix distances lose precision when two endpoints nearly meet, and a short
        # segment's moment p0 x p1 when it lies far from the centre (a 4e-13 segment
        # touching another's middle read 0.97, above any GLI's 0.5): redo those (few) pairs
        # with the direct closed form
        near = np.minimum(np.minimum(s00, s01), np.minimum(s11, s10)) < (_NEAR * radius) ** 2
        near |= short[rows, None] | short[None, cols]
        if near.any():
            ii, jj = np.nonzero(near)
            ii, jj = ii + s, jj + s
            block_out[near] = _gli_core(p0[ii], p1[ii], p0[jj], p1[jj])
        out[rows, cols] = block_out
    out = np.triu(out, k=1)
    return out + out.T


# ------------------------------------------------------------ edge segments
@dataclass(frozen=True)
class SegmentConfig:
    """Edge line segments of a height map (all lengths in metres).

    ``min_length``: shorter detections are dropped. ``max_segments``: the
    longest ones are kept (bounds the writhe matrix's cost). ``sample_reach``:
    how far across the edge heights are sampled to find the object side.
    ``fill_holes``: missing pixels inside a disc of this diameter are filled
    from their neighbourhood (grey closing) before detection, so sensor
    speckle does not make edges. ``lsd_scale``: image scale at which OpenCV's
    line segment detector (LSD) runs (1 = full resolution).
    """

    min_length: float = 0.004
    max_segments: int = 400
    sample_reach: float = 0.0015
    fill_holes: float = 0.003
    lsd_scale: float = 0.6

    def __post_init__(self) -> None:
        for name in ("min_length", "sample_reach", "fill_holes"):
            v = float(getattr(self, name))
            if not np.isfinite(v) or v < 0:
                raise UntwineError(f"segment config: {name} must be >= 0 metres, got {v}")
        if not 0 < float(self.lsd_scale) <= 1:
            raise UntwineError(f"segment config: lsd_scale must be in (0, 1], got {self.lsd_scale}")
        if int(self.max_segments) < 0:
            raise UntwineError("segment config: max_segments must be >= 0")


@dataclass(frozen=True)
class EdgeSegments:
    """Straight edge segments of a height map.

    ``pixels`` (n, 2, 2) float32: endpoints (u, v) in pixels; ``points``
    (n, 2, 3) float64: the same endpoints in metres, x = u * pixel_size,
    y = -v * pixel_size (right-handed with z up, as in :class:`DepthFrame`),
    z = height above the floor on the object side of the edge. Ordered by
    midpoint in raster order (rows, then columns), so that nearby indices are
    nearby in the image.
    """

    pixels: np.ndarray
    points: np.ndarray

    def __len__(self) -> int:
        return int(self.pixels.shape[0])

    @property
    def midpoints(self) -> np.ndarray:
        """(n, 2) midpoints (u, v) in pixels."""
        return self.pixels.mean(axis=1)

    @classmethod
    def empty(cls) -> EdgeSegments:
        return cls(np.zeros((0, 2, 2), np.float32), np.zeros((0, 2, 3), np.float64))


_LSD_CACHE: dict[float, object] = {}


def _lsd(scale: float) -> object:
    """OpenCV's LSD at ``scale`` (opencv-python-headless >= 4.8 has it; OpenCV 4.1-4.5.0
    builds left it out)."""
    if scale in _LSD_CACHE:
        return _LSD_CACHE[scale]
    try:
        det: object = cv2.createLineSegmentDetector(cv2.LSD_REFINE_STD, scale)
    except (AttributeError, cv2.error):
        raise UntwineError(
            f"this OpenCV ({cv2.__version__}) has no line segment detector: install "
            "opencv-python-headless>=4.8 (`make setup` does)"
        ) from None
    _LSD_CACHE[scale] = det
    return det


def _detect_lines(grey: np.ndarray, cfg: SegmentConfig) -> np.ndarray | None:
    """Line segments (n, 4) u0, v0, u1, v1 in pixel-index coordinates (centres at integers).

    OpenCV's LSD at scale 1 reports index coordinates; at scale ``s`` it works
    on a down-sampled image whose pixel ``i`` is centred on ``(i + 0.5) / s - 0.5``
    of the original and maps back by ``/ s``, which puts every line
    ``0.5 / s - 0.5`` pixels short (measured on a 30 x 20 mm box: 0.36 px at
    0.6, 0.5 px at 0.5); that offset is added back.
    """
    scale = float(cfg.lsd_scale)
    det = _lsd(scale)
    try:
        lines = det.detect(grey)[0]  # type: ignore[attr-defined]
    except cv2.error:
        return None
    if lines is None:
        return None
    return np.asarray(lines, np.float32).reshape(-1, 4) + np.float32(0.5 / scale - 0.5)


def as_height_map(hmap: DepthFrame) -> DepthFrame:
    """The orthographic height map of ``hmap`` (converting a pinhole frame)."""
    if not isinstance(hmap, DepthFrame):
        raise UntwineError(f"expected a DepthFrame height map, got {type(hmap).__name__}")
    return hmap.height_map()


def height_grey(hmap: DepthFrame, fill_holes: float = 0.003) -> np.ndarray:
    """8-bit image of the heights for edge detection: 0 = floor (or lower), 255 = top.

    Missing pixels are filled by a grey closing with a disc of ``fill_holes``
    metres: sensor speckle inside an object takes its neighbours' heights,
    while holes larger than the disc stay at 0.
    """
    h = hmap.data
    valid = np.isfinite(h)
    if not valid.any():
        return np.zeros(h.shape, np.uint8)
    top = float(np.max(h[valid]))
    bottom = min(0.0, float(np.min(h[valid])))
    if not top > bottom:
        return np.zeros(h.shape, np.uint8)
    with np.errstate(invalid="ignore"):
        grey = np.clip((h - np.float32(bottom)) * np.float32(255.0 / (top - bottom)), 0, 255)
    grey = np.where(valid, grey, 0.0).astype(np.uint8)
    k = int(round(fill_holes / float(hmap.pixel_size)))  # type: ignore[arg-type]
    if k >= 2 and not valid.all():
        k |= 1
        kernel = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (k, k))
        closed = cv2.morphologyEx(grey, cv2.MORPH_CLOSE, kernel)
        grey = np.where(valid, grey, closed)
    return grey


def detect_edge_segments(hmap: DepthFrame, config: SegmentConfig | None = None) -> EdgeSegments:
    """Straight edge segments of a height map, lifted to 3-D in metres.

    The heights are mapped to 8 bits (:func:`height_grey`) and OpenCV's line
    segment detector (LSD) finds straight edges. Each endpoint's height is
    the highest valid height sampled across the edge within ``sample_reach``
    (the object side of a depth edge is the high side), NaN-safe; segments
    with no valid height at an end are dropped. Never fails on a valid
    frame: featureless or tiny images give no segments.
    """
    cfg = config or SegmentConfig()
    hmap = as_height_map(hmap)
    ps = float(hmap.pixel_size)  # type: ignore[arg-type]
    h = hmap.data
    rows, cols = h.shape
    if rows < 4 or cols < 4 or cfg.max_segments == 0:
        return EdgeSegments.empty()
    grey = height_grey(hmap, cfg.fill_holes)
    if not grey.any():
        return EdgeSegments.empty()
    lines = _detect_lines(grey, cfg)
    if lines is None or len(lines) == 0:
        return EdgeSegments.empty()
    px = np.asarray(lines, dtype=np.float32).reshape(-1, 2, 2)
    px = px[np.all(np.isfinite(px.reshape(-1, 4)), axis=1)]
    lengths = np.linalg.norm(px[:, 1] - px[:, 0], axis=1) * ps
    keep = lengths >= max(cfg.min_length, 1e-12)
    px, lengths = px[keep], lengths[keep]
    if len(px) > cfg.max_segments:
        px = px[np.argsort(-lengths, kind="stable")[: cfg.max_segments]]
    if len(px) == 0:
        return EdgeSegments.empty()
    z = _end_heights(h, px, max(1, int(round(cfg.sample_reach / ps))))
    ok = np.all(np.isfinite(z), axis=1)
    px, z = px[ok], z[ok]
    if len(px) == 0:
        return EdgeSegments.empty()
    mid = px.mean(axis=1)
    order = np.lexsort((mid[:, 0], np.floor(mid[:, 1])))
    px, z = px[order], z[order]
    pts = np.empty((len(px), 2, 3), dtype=np.float64)
    pts[..., 0] = px[..., 0] * ps
    pts[..., 1] = -px[..., 1] * ps
    pts[..., 2] = z
    return EdgeSegments(px.astype(np.float32), pts)


def _end_heights(h: np.ndarray, px: np.ndarray, reach: int) -> np.ndarray:
    """(n, 2) highest valid height near both ends, across the edge (NaN if none).

    Each end samples a small grid: 1..``reach`` pixels inwards along the
    segment (LSD ends often sit on corners, where one side is all floor)
    times -``reach``..``reach`` pixels across it; the maximum is the height
    of the object side of the edge.
    """
    n = len(px)
    d = px[:, 1] - px[:, 0]
    length = np.linalg.norm(d, axis=1, keepdims=True)
    d = d / np.maximum(length, 1e-9)
    normal = np.stack([-d[:, 1], d[:, 0]], axis=1)  # (n, 2)
    across = np.arange(-reach, reach + 1, dtype=np.float32)
    inward = np.arange(1, reach + 1, dtype=np.float32)[None, :]
    inward = np.minimum(inward, 0.5 * length)  # (n, k): never past the middle
    out = np.empty((n, 2), dtype=np.float64)
    rows, cols = h.shape
    for end, sign in ((0, 1.0), (1, -1.0)):
        base = px[:, end][:, None, :] + sign * inward[..., None] * d[:, None, :]  # (n, k, 2)
        pts = base[:, :, None, :] + across[None, None, :, None] * normal[:, None, None, :]
        u = np.clip(np.rint(pts[..., 0]).astype(np.intp), 0, cols - 1)
        v = np.clip(np.rint(pts[..., 1]).astype(np.intp), 0, rows - 1)
        vals = h[v, u].reshape(n, -1)
        vals = np.where(np.isfinite(vals), vals, -np.inf)
        out[:, end] = vals.max(axis=1)
    out[~np.isfinite(out)] = np.nan
    return out


# ---------------------------------------------------- topology coordinates
@dataclass(frozen=True)
class TopologyCoordinates:
    """Topology coordinates G = (w, d, c) of a height map (thesis 2.2.2).

    ``writhe`` w = sum over unordered segment pairs of |GLI| divided by the
    number of segments; ``density`` d = share of the non-zero |GLI| above their
    mean; ``centre`` = (i, j), i < j, the segment pair at the centre of mass
    of the upper triangle of |T| (None when there is no non-zero pair);
    ``centre_mask`` (H, W) bool: the filled convex hull of both centre
    segments.
    """

    writhe: float
    density: float
    centre: tuple[int, int] | None
    centre_mask: np.ndarray
    n_segments: int


ZERO_GLI = 1e-6
"""|GLI| at or below this counts as zero (for density: coplanar, far-apart pairs)."""


def writhe_density(abs_t: np.ndarray, zero: float = ZERO_GLI) -> tuple[float, float]:
    """Writhe (eq. 2.3) and density of a symmetric, zero-diagonal |T| (n, n).

    w = sum over unordered pairs of |T_ij| / n (the thesis's upper-triangle
    sum); d = share of the non-zero (> ``zero``) pairs above their mean. On
    the full symmetric matrix every pair counts twice, which leaves both the
    mean and the share unchanged.
    """
    n = abs_t.shape[0]
    if n < 2:
        return 0.0, 0.0
    w = 0.5 * float(abs_t.sum()) / n
    nz = abs_t[abs_t > zero]
    if nz.size == 0:
        return w, 0.0
    return w, float(np.count_nonzero(nz > nz.mean())) / nz.size


def centre_pair(abs_t: np.ndarray, zero: float = ZERO_GLI) -> tuple[int, int] | None:
    """The pair (i, j), i < j, at the centre of mass of the upper triangle of |T|."""
    n = abs_t.shape[0]
    if n < 2:
        return None
    upper = np.triu(np.where(abs_t > zero, abs_t, 0.0), k=1)
    total = upper.sum()
    if not total > 0:
        return None
    idx = np.arange(n, dtype=np.float64)
    ci = float(upper.sum(axis=1) @ idx) / total
    cj = float(upper.sum(axis=0) @ idx) / total
    i = int(np.clip(np.rint(ci), 0, n - 2))
    j = int(np.clip(np.rint(cj), i + 1, n - 1))
    return i, j


def centre_mask(
    segments: EdgeSegments, pair: tuple[int, int] | None, shape: tuple[int, int], thickness: int = 3
) -> np.ndarray:
    """Image-size binary mask covering both centre segments and the area between them."""
    mask = np.zeros(shape, dtype=np.uint8)
    if pair is None or len(segments) == 0:
        return mask.astype(bool)
    pts = segments.pixels[list(pair)].reshape(-1, 2)
    pts = np.rint(pts).astype(np.int32)
    hull = cv2.convexHull(pts)
    cv2.fillConvexPoly(mask, hull, 1)
    for a, b in segments.pixels[list(pair)]:
        cv2.line(
            mask,
            tuple(int(x) for x in np.rint(a)),
            tuple(int(x) for x in np.rint(b)),
            1,
            max(1, int(thickness)),
        )
    return mask.astype(bool)


def topology_coordinates(
    hmap: DepthFrame,
    config: SegmentConfig | None = None,
    segments: EdgeSegments | None = None,
    writhe: np.ndarray | None = None,
) -> TopologyCoordinates:
    """Topology coordinates (w, d, c) and the centre mask of a height map.

    Aggregation is **unsigned**: w = sum_{i<j} |T_ij| / n. The sign of the
    GLI of two open edge segments depends on their (arbitrary) orientation,
    and the two edges of one wire run in opposite directions, so a wire
    crossing over another contributes four edge pairs whose signed GLIs
    cancel; |T| measures how much edges wind around each other, which is
    what should be large for a tangle. T is the correctly normalised
    (1/(4 pi)) GLI, so w is in turns per segment. ``segments`` and ``writhe``
    (the segments' writhe matrix) may be passed when already computed.
    """
    hmap = as_height_map(hmap)
    if segments is None:
        segments = detect_edge_segments(hmap, config)
    if writhe is None:
        writhe = writhe_matrix(segments.points)
    abs_t = np.abs(writhe)
    w, d = writhe_density(abs_t)
    pair = centre_pair(abs_t)
    thickness = max(1, int(round(0.002 / float(hmap.pixel_size))))  # type: ignore[arg-type]
    mask = centre_mask(segments, pair, hmap.shape, thickness)
    return TopologyCoordinates(w, d, pair, mask, len(segments))
