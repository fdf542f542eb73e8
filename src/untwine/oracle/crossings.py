"""Skeleton projection and crossing annotation (thesis 3.4.1, fig. 3.4).

Every part is a polyline skeleton in world coordinates. Projecting all of them
along a *view direction* ``d`` (a unit vector pointing from the bin towards the
viewer; ``(0, 0, 1)`` is the camera's top-down view) onto the plane normal to
``d`` gives a collection of planar graphs. Where two projected segments of
different parts intersect there is a *crossing*; the part whose segment is
nearer the viewer (larger ``p . d``) at that point gets ``+1``, the other
``-1``.

Meaning: a part with no ``-1`` in the projection along ``d`` has nothing of
the other parts in front of it along ``d``, so (for thin tubes) it can be
translated along ``+d`` without meeting them. Along the vertical that is
"liftable"; along an oblique ``d`` it is the pull of fig. 3.5.

Crossings of a part with itself (a coil seen from its side) are left out by
default: the thesis annotates the crossings a part forms *with others*, and a
self-crossing says nothing about being caught by a neighbour (it would give
the part both signs at once and make it look tangled forever).

:func:`find_crossings` is the fast version (bounding-box culling per pair of
parts, vectorised segment tests); :func:`find_crossings_reference` is the
obviously-correct double loop the tests hold it against.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np

from untwine.errors import UntwineError

VERTICAL = np.array([0.0, 0.0, 1.0])


@dataclass(frozen=True)
class Crossing:
    """One crossing of part ``a``'s segment ``seg_a`` with part ``b``'s segment ``seg_b``.

    ``point``: (2,) position in the projection plane; ``height_a``/``height_b``:
    distance of each skeleton towards the viewer at the crossing (metres).
    """

    a: int
    b: int
    seg_a: int
    seg_b: int
    point: tuple[float, float]
    height_a: float
    height_b: float

    @property
    def over(self) -> int:
        """The part nearer the viewer (annotated +1)."""
        return self.a if self.height_a >= self.height_b else self.b

    @property
    def under(self) -> int:
        """The part farther from the viewer (annotated -1)."""
        return self.b if self.height_a >= self.height_b else self.a

    def sign(self, part: int) -> int:
        """+1 when ``part`` passes above at this crossing, -1 below, 0 when not involved."""
        if part == self.over:
            return 1
        if part == self.under:
            return -1
        return 0


def view_basis(direction: Sequence[float]) -> np.ndarray:
    """(3, 3) rows ``e1, e2, d``: an orthonormal frame whose third axis is the view direction."""
    d = np.asarray(direction, dtype=np.float64).reshape(-1)
    if d.shape != (3,) or not np.all(np.isfinite(d)):
        raise UntwineError(f"a view direction is a finite 3-vector, got {direction!r}")
    n = float(np.linalg.norm(d))
    if n < 1e-9:
        raise UntwineError("a view direction must not be the zero vector")
    d = d / n
    # e1: the world x axis projected on the plane (world y when looking along x)
    ref = np.array([1.0, 0.0, 0.0]) if abs(d[0]) < 0.9 else np.array([0.0, 1.0, 0.0])
    e1 = ref - (ref @ d) * d
    e1 /= np.linalg.norm(e1)
    e2 = np.cross(d, e1)
    return np.stack([e1, e2, d])


def segments_of(skeleton: np.ndarray, closed: bool) -> tuple[np.ndarray, np.ndarray]:
    """Start and end points (S, 3) of a polyline's segments (closed: last joins the first)."""
    p = np.asarray(skeleton, dtype=np.float64)
    if p.ndim != 2 or p.shape[1] != 3 or len(p) < 2:
        raise UntwineError(f"a skeleton is a (P >= 2, 3) array, got shape {p.shape}")
    if closed:
        return p, np.roll(p, -1, axis=0)
    return p[:-1], p[1:]


def _project(
    skeletons: Sequence[np.ndarray], closed: Sequence[bool], direction: Sequence[float]
) -> list[tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]]:
    """Per part: projected segment starts/ends (S, 2) and their heights along the view (S,)."""
    if len(closed) != len(skeletons):
        raise UntwineError(f"{len(skeletons)} skeletons but {len(closed)} closed flags")
    basis = view_basis(direction)
    out = []
    for sk, c in zip(skeletons, closed, strict=True):
        a, b = segments_of(sk, bool(c))
        pa, pb = a @ basis.T, b @ basis.T
        out.append((pa[:, :2], pb[:, :2], pa[:, 2], pb[:, 2]))
    return out


def _pair_crossings(
    sa: np.ndarray,
    ea: np.ndarray,
    ha0: np.ndarray,
    ha1: np.ndarray,
    sb: np.ndarray,
    eb: np.ndarray,
    hb0: np.ndarray,
    hb1: np.ndarray,
    same: bool,
    closed: bool = False,
) -> list[tuple[int, int, float, float, float, float]]:
    """Crossings between two sets of projected segments: (i, j, x, y, height_i, height_j)."""
    r = (ea - sa)[:, None, :]  # (Na, 1, 2)
    s = (eb - sb)[None, :, :]  # (1, Nb, 2)
    qp = sb[None, :, :] - sa[:, None, :]
    denom = r[..., 0] * s[..., 1] - r[..., 1] * s[..., 0]
    with np.errstate(divide="ignore", invalid="ignore"):
        t = (qp[..., 0] * s[..., 1] - qp[..., 1] * s[..., 0]) / denom
        u = (qp[..., 0] * r[..., 1] - qp[..., 1] * r[..., 0]) / denom
    # half-open parameter ranges: a crossing exactly at a shared vertex counts once
    hit = (np.abs(denom) > 1e-15) & (t >= 0) & (t < 1) & (u >= 0) & (u < 1)
    if same:
        n = len(sa)
        i, j = np.meshgrid(np.arange(n), np.arange(n), indexing="ij")
        neighbours = (j <= i + 1) | (closed & (i == 0) & (j == n - 1))
        hit &= ~neighbours  # neighbours share a vertex, not a crossing
    ii, jj = np.nonzero(hit)
    out = []
    for i, j in zip(ii.tolist(), jj.tolist(), strict=True):
        tt, uu = float(t[i, j]), float(u[i, j])
        x, y = sa[i] + tt * (ea[i] - sa[i])
        out.append(
            (
                i,
                j,
                float(x),
                float(y),
                float(ha0[i] + tt * (ha1[i] - ha0[i])),
                float(hb0[j] + uu * (hb1[j] - hb0[j])),
            )
        )
    return out


def find_crossings(
    skeletons: Sequence[np.ndarray],
    closed: Sequence[bool] | None = None,
    direction: Sequence[float] = (0.0, 0.0, 1.0),
    parts: Sequence[int] | None = None,
    include_self: bool = False,
) -> list[Crossing]:
    """Crossings of the projected skeletons along ``direction`` (fast version).

    ``parts``: indices of the skeletons to consider (default all; the others,
    e.g. parts already out of the bin, are ignored). Part ids in the result are
    indices into ``skeletons``. Ordered by (a, b, seg_a, seg_b).
    """
    closed = [False] * len(skeletons) if closed is None else list(closed)
    proj = _project(skeletons, closed, direction)
    ids = list(range(len(skeletons))) if parts is None else sorted({int(p) for p in parts})
    for p in ids:
        if not 0 <= p < len(skeletons):
            raise UntwineError(f"part index {p} out of range (0..{len(skeletons) - 1})")
    lo = {p: np.minimum(proj[p][0], proj[p][1]).min(axis=0) for p in ids}
    hi = {p: np.maximum(proj[p][0], proj[p][1]).max(axis=0) for p in ids}
    out: list[Crossing] = []
    for k, a in enumerate(ids):
        for b in ids[k:] if include_self else ids[k + 1 :]:
            if np.any(hi[a] < lo[b]) or np.any(hi[b] < lo[a]):
                continue
            pairs = _pair_crossings(*proj[a], *proj[b], same=a == b, closed=bool(closed[a]))
            for i, j, x, y, h1, h2 in pairs:
                out.append(Crossing(a, b, i, j, (x, y), h1, h2))
    return out


def find_crossings_reference(
    skeletons: Sequence[np.ndarray],
    closed: Sequence[bool] | None = None,
    direction: Sequence[float] = (0.0, 0.0, 1.0),
    parts: Sequence[int] | None = None,
    include_self: bool = False,
) -> list[Crossing]:
    """The same as :func:`find_crossings`, one segment pair at a time (slow, for tests)."""
    closed = [False] * len(skeletons) if closed is None else list(closed)
    basis = view_basis(direction)
    ids = list(range(len(skeletons))) if parts is None else sorted({int(p) for p in parts})
    segs = {p: segments_of(skeletons[p], closed[p]) for p in ids}
    out: list[Crossing] = []
    for k, a in enumerate(ids):
        for b in ids[k:] if include_self else ids[k + 1 :]:
            for i in range(len(segs[a][0])):
                p0, p1 = basis @ segs[a][0][i], basis @ segs[a][1][i]
                for j in range(len(segs[b][0])):
                    if a == b and (
                        j <= i + 1 or (closed[a] and i == 0 and j == len(segs[a][0]) - 1)
                    ):
                        continue
                    q0, q1 = basis @ segs[b][0][j], basis @ segs[b][1][j]
                    # solve p0 + t (p1 - p0) = q0 + u (q1 - q0) in the plane
                    m = np.array([[p1[0] - p0[0], q0[0] - q1[0]], [p1[1] - p0[1], q0[1] - q1[1]]])
                    det = float(np.linalg.det(m))
                    if abs(det) <= 1e-15:
                        continue
                    t, u = np.linalg.solve(m, np.array([q0[0] - p0[0], q0[1] - p0[1]]))
                    if not (0 <= t < 1 and 0 <= u < 1):
                        continue
                    pt = p0 + t * (p1 - p0)
                    hq = q0[2] + u * (q1[2] - q0[2])
                    out.append(Crossing(a, b, i, j, (float(pt[0]), float(pt[1])), pt[2], hq))
    return out


@dataclass(frozen=True)
class Annotation:
    """The crossings of one projection, summed per part: how often above, how often below."""

    direction: tuple[float, float, float]
    parts: tuple[int, ...]
    plus: dict[int, int]
    minus: dict[int, int]
    crossings: tuple[Crossing, ...]

    def untangled(self, part: int) -> bool:
        """No crossings, or only +1 (rules (a) and (b) of 3.4.1)."""
        return self.minus.get(part, 0) == 0

    def signs(self, part: int) -> list[int]:
        """The annotation list of ``part`` (+1 / -1 per crossing), fig. 3.4."""
        return [c.sign(part) for c in self.crossings if c.sign(part) != 0]

    def to_dict(self) -> dict:
        return {
            "direction": list(self.direction),
            "plus": {str(k): v for k, v in self.plus.items()},
            "minus": {str(k): v for k, v in self.minus.items()},
            "n_crossings": len(self.crossings),
        }


def annotate(
    skeletons: Sequence[np.ndarray],
    closed: Sequence[bool] | None = None,
    direction: Sequence[float] = (0.0, 0.0, 1.0),
    parts: Sequence[int] | None = None,
    include_self: bool = False,
) -> Annotation:
    """Project, find the crossings and count each part's +1 and -1 annotations."""
    ids = tuple(range(len(skeletons))) if parts is None else tuple(sorted({int(p) for p in parts}))
    cs = find_crossings(skeletons, closed, direction, ids, include_self)
    plus = dict.fromkeys(ids, 0)
    minus = dict.fromkeys(ids, 0)
    for c in cs:
        if c.a == c.b:  # a self-crossing: the part is both above and below itself
            plus[c.a] += 1
            minus[c.a] += 1
            continue
        plus[c.over] += 1
        minus[c.under] += 1
    d = np.asarray(direction, dtype=np.float64)
    d = d / np.linalg.norm(d)
    return Annotation((float(d[0]), float(d[1]), float(d[2])), ids, plus, minus, tuple(cs))


def view_directions(n: int = 48, min_elevation: float = math.pi / 4) -> np.ndarray:
    """``n`` unit view directions spread evenly over the cap of elevation >= ``min_elevation``.

    A Fibonacci spiral on the cap (equal area per point: ``z`` uniform in
    ``[sin(min_elevation), 1]``, azimuth stepping by the golden angle), so the
    set is fixed and reproducible. (n, 3) float64, ``z > 0``.
    """
    if n < 1:
        raise UntwineError(f"need at least one view direction, got {n}")
    if not 0.0 <= min_elevation < math.pi / 2:
        raise UntwineError(f"min elevation must be in [0, pi/2), got {min_elevation}")
    z0 = math.sin(min_elevation)
    k = np.arange(n, dtype=np.float64)
    z = 1.0 - (k + 0.5) / n * (1.0 - z0)
    phi = k * math.pi * (3.0 - math.sqrt(5.0))
    rho = np.sqrt(np.maximum(1.0 - z * z, 0.0))
    return np.stack([rho * np.cos(phi), rho * np.sin(phi), z], axis=1)
