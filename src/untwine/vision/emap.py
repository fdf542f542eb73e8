"""Entanglement map (thesis 2.3.1) and entanglement-avoiding grasp detection (2.3.2).

The map is built from the writhe matrix of the image's edge segments,
computed **once**: each sliding window's writhe and density come from the
sub-matrix of the segments whose midpoints lie in the window.

* ``W_s``: per window, sum over its unordered segment pairs of |GLI| divided by
  its number of segments (eq. 2.3 restricted to the window); ``D_s``: per
  window, the share of its non-zero |GLI| above their mean. Both are divided
  by their maximum over the windows so that they span [0, 1].
* Weights (eq. 2.4, whose printed form ``(d/d)`` lost its bar): start from
  ``sigma_W = 0.8, sigma_D = 0.15, sigma_C = 0.05``; if the mean window
  density ``mean(D_s)`` (raw, over windows that hold a non-zero pair)
  exceeds the image's density ``d``, density matters more here:
  ``sigma_D* = (mean(D_s) / d) sigma_D`` (capped at ``1 - sigma_C``) and
  ``sigma_W* = 1 - sigma_D* - sigma_C``; ``sigma_C`` never changes.
* ``E = sigma_W* W_s + sigma_D* D_s + sigma_C C_mask`` (eq. 2.5), the window
  grids interpolated bilinearly from the window centres to every pixel
  (clamped beyond the outermost centres). The weights sum to one, so E is in
  [0, 1].

Windows are squares of ``window`` metres moved by ``stride`` metres (defaults
60 mm and 20 mm: about the size of one rigid part / a third of it at the
thesis's scale); ``window_fraction`` / ``stride_fraction`` set them instead as
fractions of the image's shorter side. The first and last windows touch the
image borders; a window never exceeds the image.
"""

from __future__ import annotations

import dataclasses
import time
from dataclasses import dataclass, field
from typing import TYPE_CHECKING

import cv2
import numpy as np

from untwine.errors import UntwineError
from untwine.vision.depth import DepthFrame
from untwine.vision.grasp import Grasp, GripperModel
from untwine.vision.topology import (
    ZERO_GLI,
    EdgeSegments,
    SegmentConfig,
    TopologyCoordinates,
    as_height_map,
    detect_edge_segments,
    topology_coordinates,
    writhe_matrix,
)

if TYPE_CHECKING:
    from untwine.vision.fge import FGEConfig


@dataclass(frozen=True)
class EmapConfig:
    """Settings of the entanglement map and of emap grasp detection (metres).

    ``window``/``stride``: sliding window side and step in metres, unless
    ``window_fraction``/``stride_fraction`` (of the image's shorter side) are
    set. ``sigma_w, sigma_d, sigma_c``: initial weights of eq. 2.4-2.5.
    ``tangled_writhe``: global writhe w (turns per segment, unsigned) at or
    above which the scene counts as tangled. ``regions``: how many
    low-entanglement windows grasps are searched in; ``object_height``: a
    pixel higher than this above the floor (5th percentile of heights) is
    an object pixel;
    ``min_object_fraction``: a region needs this share of object pixels and
    ``min_segments`` edge segments; ``region_object_weight``: how much a
    region's share of non-object pixels adds to its cost;
    ``graspability_weight``: final score = this * graspability +
    (1 - this) * (1 - E at the grasp centre).
    """

    window: float = 0.06
    stride: float = 0.02
    window_fraction: float | None = None
    stride_fraction: float | None = None
    sigma_w: float = 0.8
    sigma_d: float = 0.15
    sigma_c: float = 0.05
    segments: SegmentConfig = field(default_factory=SegmentConfig)
    tangled_writhe: float = 0.05
    regions: int = 3
    object_height: float = 0.005
    min_object_fraction: float = 0.1
    min_segments: int = 2
    region_object_weight: float = 0.25
    graspability_weight: float = 0.5

    def __post_init__(self) -> None:
        for name in ("window", "stride"):
            v = float(getattr(self, name))
            if not np.isfinite(v) or v <= 0 or v > 100:
                raise UntwineError(f"emap config: {name} must be a positive length in metres")
        for name in ("window_fraction", "stride_fraction"):
            v = getattr(self, name)
            if v is not None and not (np.isfinite(v) and 0 < float(v) <= 1):
                raise UntwineError(f"emap config: {name} must be in (0, 1], got {v}")
        weights = (self.sigma_w, self.sigma_d, self.sigma_c)
        if not all(np.isfinite(w) and w >= 0 for w in weights) or not np.isclose(sum(weights), 1):
            raise UntwineError(f"emap config: weights {weights} must be >= 0 and sum to 1")
        if int(self.regions) < 1:
            raise UntwineError("emap config: regions must be at least 1")
        if not 0 <= float(self.graspability_weight) <= 1:
            raise UntwineError("emap config: graspability_weight must be in [0, 1]")
        for name in ("tangled_writhe", "object_height", "min_object_fraction"):
            v = float(getattr(self, name))
            if not np.isfinite(v) or v < 0:
                raise UntwineError(f"emap config: {name} must be >= 0, got {v}")

    def window_px(self, shape: tuple[int, int], pixel_size: float) -> tuple[int, int]:
        """(window, stride) in pixels for an image of ``shape``, at least 1."""
        side = min(shape)
        win = self.window_fraction * side if self.window_fraction else self.window / pixel_size
        step = self.stride_fraction * side if self.stride_fraction else self.stride / pixel_size
        return max(1, int(round(win))), max(1, int(round(step)))


@dataclass(frozen=True)
class EmapResult:
    """The entanglement map and what it was made from.

    ``emap`` (H, W) float32 in [0, 1] (hot = entangled); ``writhe_grid`` and
    ``density_grid`` (ny, nx): normalised W_s and D_s at the windows;
    ``windows`` (ny * nx, 4) int boxes (x0, y0, x1, y1), x1/y1 exclusive, in
    raster order of the grids; ``weights`` the (sigma_W*, sigma_D*, sigma_C)
    used; ``topology`` the whole image's coordinates; ``tangled`` whether
    w reached ``tangled_writhe``; ``regions`` the boxes grasps were searched
    in (empty when plain FGE was used); ``timing_ms`` per stage.
    """

    emap: np.ndarray
    writhe_grid: np.ndarray
    density_grid: np.ndarray
    windows: np.ndarray
    weights: tuple[float, float, float]
    topology: TopologyCoordinates
    segments: EdgeSegments
    tangled: bool
    regions: np.ndarray = field(default_factory=lambda: np.zeros((0, 4), dtype=np.int64))
    timing_ms: dict[str, float] = field(default_factory=dict)


def _positions(size: int, win: int, step: int) -> np.ndarray:
    """Window starts along one axis: the first at 0, the last touching the end."""
    win = min(win, size)
    span = size - win
    count = int(np.ceil(span / step)) + 1 if span > 0 else 1
    return np.rint(np.linspace(0, span, count)).astype(np.int64)


def _holds(boxes: np.ndarray, midpoints: np.ndarray) -> np.ndarray:
    """(K, n) bool: box k (x0, y0, x1, y1; x1/y1 exclusive) holds segment i's midpoint.

    A midpoint at (u, v) lies in pixel (round-half-up u, v): pixel x covers
    [x - 0.5, x + 0.5), so the box's pixels cover [x0 - 0.5, x1 - 0.5).
    """
    b = boxes.astype(np.float64)[:, None, :] - 0.5
    u, v = midpoints[None, :, 0], midpoints[None, :, 1]
    return (u >= b[..., 0]) & (u < b[..., 2]) & (v >= b[..., 1]) & (v < b[..., 3])


def _interp_matrix(centres: np.ndarray, size: int) -> np.ndarray:
    """(size, k) weights interpolating values at ``centres`` linearly to 0..size-1."""
    k = len(centres)
    out = np.zeros((size, k), dtype=np.float32)
    x = np.arange(size, dtype=np.float64)
    if k == 1:
        out[:, 0] = 1.0
        return out
    idx = np.clip(np.searchsorted(centres, x, side="right") - 1, 0, k - 2)
    t = np.clip((x - centres[idx]) / (centres[idx + 1] - centres[idx]), 0.0, 1.0)
    rows = np.arange(size)
    out[rows, idx] = 1.0 - t
    out[rows, idx + 1] += t
    return out


def _window_stats(
    abs_t: np.ndarray, members: np.ndarray, zero: float
) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per-window (writhe, density, has-a-non-zero-pair) from |T| and membership (K, n)."""
    k = members.shape[0]
    w = np.zeros(k)
    d = np.zeros(k)
    has = np.zeros(k, dtype=bool)
    if abs_t.shape[0] < 2:
        return w, d, has
    m = members.astype(np.float64)
    count = m.sum(axis=1)
    # sums over the unordered pairs inside each window, all windows at once (BLAS)
    pair_sum = 0.5 * np.einsum("kn,kn->k", m @ abs_t, m)
    w = np.where(count > 0, pair_sum / np.maximum(count, 1.0), 0.0)
    nz = (abs_t > zero).astype(np.float64)
    nz_count = 0.5 * np.einsum("kn,kn->k", m @ nz, m)
    has = nz_count >= 0.5
    for i in np.flatnonzero(has):
        idx = np.flatnonzero(members[i])
        sub = abs_t[idx][:, idx]
        vals = sub[sub > zero]
        d[i] = np.count_nonzero(vals > vals.mean()) / vals.size
    return w, d, has


def emap_weights(
    mean_window_density: float, density: float, config: EmapConfig | None = None
) -> tuple[float, float, float]:
    """(sigma_W*, sigma_D*, sigma_C) of eq. 2.4.

    When the mean window density exceeds the image's density ``d``,
    ``sigma_D* = (mean / d) sigma_D`` (at most ``1 - sigma_C``) and
    ``sigma_W* = 1 - sigma_D* - sigma_C``; otherwise the initial weights.
    """
    cfg = config or EmapConfig()
    sigma_w, sigma_d, sigma_c = cfg.sigma_w, cfg.sigma_d, cfg.sigma_c
    if density > 0 and mean_window_density > density:
        sigma_d = min((mean_window_density / density) * cfg.sigma_d, 1.0 - sigma_c)
        sigma_w = 1.0 - sigma_d - sigma_c
    return float(sigma_w), float(sigma_d), float(sigma_c)


def entanglement_map(hmap: DepthFrame, config: EmapConfig | None = None) -> EmapResult:
    """Entanglement map of a height map (thesis 2.3.1); see the module doc.

    Returns a map of the frame's shape with finite values in [0, 1]; a scene
    with no edge segments (flat, constant, all missing, tiny) gives zeros.
    Raises :class:`UntwineError` only for input that is not a valid frame.
    """
    cfg = config or EmapConfig()
    t0 = time.perf_counter()
    hmap = as_height_map(hmap)
    ps = float(hmap.pixel_size)
    rows, cols = hmap.shape
    segs = detect_edge_segments(hmap, cfg.segments)
    t1 = time.perf_counter()
    t_mat = writhe_matrix(segs.points)
    t2 = time.perf_counter()
    topo = topology_coordinates(hmap, cfg.segments, segments=segs, writhe=t_mat)
    abs_t = np.abs(t_mat)

    win, step = cfg.window_px(hmap.shape, ps)
    xs = _positions(cols, win, step)
    ys = _positions(rows, win, step)
    wx, wy = min(win, cols), min(win, rows)
    bx, by = np.meshgrid(xs, ys)
    boxes = np.stack([bx.ravel(), by.ravel(), bx.ravel() + wx, by.ravel() + wy], axis=1)
    w_s, d_s, has = _window_stats(abs_t, _holds(boxes, segs.midpoints), ZERO_GLI)

    mean_d = float(d_s[has].mean()) if has.any() else 0.0
    sigma_w, sigma_d, sigma_c = emap_weights(mean_d, topo.density, cfg)
    w_max, d_max = float(w_s.max(initial=0.0)), float(d_s.max(initial=0.0))
    w_n = (w_s / w_max if w_max > 0 else w_s).reshape(len(ys), len(xs))
    d_n = (d_s / d_max if d_max > 0 else d_s).reshape(len(ys), len(xs))

    ry = _interp_matrix(ys + 0.5 * (wy - 1), rows)
    rx = _interp_matrix(xs + 0.5 * (wx - 1), cols)
    grid = (sigma_w * w_n + sigma_d * d_n).astype(np.float32)
    emap = ry @ grid @ rx.T
    if sigma_c > 0:
        emap += np.float32(sigma_c) * topo.centre_mask
    emap = np.clip(emap, 0.0, 1.0, out=emap).astype(np.float32, copy=False)
    t3 = time.perf_counter()
    return EmapResult(
        emap=emap,
        writhe_grid=w_n.astype(np.float32),
        density_grid=d_n.astype(np.float32),
        windows=boxes.astype(np.int64),
        weights=(float(sigma_w), float(sigma_d), float(sigma_c)),
        topology=topo,
        segments=segs,
        tangled=bool(topo.writhe >= cfg.tangled_writhe and topo.writhe > 0),
        timing_ms={
            "segments": 1e3 * (t1 - t0),
            "writhe_matrix": 1e3 * (t2 - t1),
            "windows": 1e3 * (t3 - t2),
            "emap": 1e3 * (t3 - t0),
        },
    )


# ------------------------------------------------------------ grasp detection
def object_mask(hmap: DepthFrame, object_height: float, floor_kernel: float = 0.03) -> np.ndarray:
    """Pixels more than ``object_height`` above the local floor.

    The floor is the grey opening of the heights (missing pixels as 0) with a square of
    ``floor_kernel`` metres: it removes parts narrower than the square and follows a
    sloped or warped bin floor. Parts wider than the square count as floor inside.
    """
    frame = as_height_map(hmap)
    h = frame.data
    valid = np.isfinite(h)
    if not valid.any():
        return np.zeros(h.shape, dtype=bool)
    filled = np.where(valid, h, np.float32(0.0)).astype(np.float32)
    k = max(1, int(round(floor_kernel / float(frame.pixel_size))))  # type: ignore[arg-type]
    # the opening: the highest of the minima over every k x k square holding the pixel (the
    # dilation's anchor mirrors the erosion's, so that an even square is not shifted)
    square, a = np.ones((k, k), np.uint8), k // 2
    floor = cv2.dilate(cv2.erode(filled, square, anchor=(a, a)), square, anchor=(k - 1 - a,) * 2)
    return valid & (filled > floor + np.float32(object_height))


def select_regions(
    hmap: DepthFrame, result: EmapResult, config: EmapConfig | None = None
) -> np.ndarray:
    """Boxes (x0, y0, x1, y1) of the least entangled windows that hold objects.

    A window qualifies when at least ``min_object_fraction`` of its pixels
    are object pixels (:func:`object_mask`) and it holds the midpoints of at
    least ``min_segments`` edge segments (a smooth floor has none); qualifying
    windows are ranked by the mean entanglement over their object pixels plus
    ``region_object_weight`` times their share of non-object pixels (prefer
    calm windows full of parts) and taken greedily, skipping any that
    overlaps a chosen one by more than half.
    """
    cfg = config or EmapConfig()
    obj = object_mask(hmap, cfg.object_height).astype(np.float64)
    e = result.emap.astype(np.float64) * obj
    # integral images for the per-window sums
    ii_o = np.pad(obj.cumsum(0).cumsum(1), ((1, 0), (1, 0)))
    ii_e = np.pad(e.cumsum(0).cumsum(1), ((1, 0), (1, 0)))
    b = result.windows
    x0, y0, x1, y1 = b[:, 0], b[:, 1], b[:, 2], b[:, 3]

    def box_sum(ii: np.ndarray) -> np.ndarray:
        return ii[y1, x1] - ii[y0, x1] - ii[y1, x0] + ii[y0, x0]

    n_obj = box_sum(ii_o)
    area = (x1 - x0) * (y1 - y0)
    n_seg = _holds(b, result.segments.midpoints).sum(axis=1)
    ok = (n_obj >= np.maximum(cfg.min_object_fraction * area, 1)) & (n_seg >= cfg.min_segments)
    mean_e = box_sum(ii_e) / np.maximum(n_obj, 1)
    cost = np.where(ok, mean_e + cfg.region_object_weight * (1.0 - n_obj / area), np.inf)
    chosen: list[int] = []
    for i in np.argsort(cost, kind="stable"):
        if not np.isfinite(cost[i]) or len(chosen) >= cfg.regions:
            break
        overlap = False
        for j in chosen:
            ix = max(0, min(x1[i], x1[j]) - max(x0[i], x0[j]))
            iy = max(0, min(y1[i], y1[j]) - max(y0[i], y0[j]))
            if ix * iy > 0.5 * area[i]:
                overlap = True
                break
        if not overlap:
            chosen.append(int(i))
    return b[chosen].reshape(-1, 4)


def rank_grasps(
    grasps: list[Grasp], emap: np.ndarray, graspability_weight: float = 0.5
) -> list[Grasp]:
    """Re-score grasps by ``a * graspability + (1 - a) * (1 - E(u, v))``, best first."""
    rows, cols = emap.shape
    out = []
    for g in grasps:
        u = int(np.clip(round(g.u), 0, cols - 1))
        v = int(np.clip(round(g.v), 0, rows - 1))
        score = graspability_weight * g.score + (1.0 - graspability_weight) * (
            1.0 - float(emap[v, u])
        )
        out.append(dataclasses.replace(g, score=float(np.clip(score, 0.0, 1.0))))
    out.sort(key=lambda g: -g.score)
    return out


def detect_emap_grasps(
    hmap: DepthFrame,
    gripper: GripperModel | None = None,
    fge_config: FGEConfig | None = None,
    emap_config: EmapConfig | None = None,
    roi: np.ndarray | None = None,
) -> tuple[list[Grasp], EmapResult]:
    """Entanglement-avoiding grasps (thesis 2.3.2) and the map behind them.

    Not tangled (global writhe below ``tangled_writhe``): plain FGE, in FGE's
    order. Tangled: FGE restricted to the least entangled regions
    (:func:`select_regions`), falling back to the whole image when they yield
    nothing, ranked by graspability and (1 - E) (:func:`rank_grasps`).
    ``fge_config`` is an :class:`untwine.vision.fge.FGEConfig`; ``roi`` (bool, the
    frame's shape) keeps every grasp centre inside it, e.g. inside a bin's walls.
    """
    from untwine.vision.fge import detect_grasps

    cfg = emap_config or EmapConfig()
    hmap = as_height_map(hmap)
    result = entanglement_map(hmap, cfg)
    t0 = time.perf_counter()
    regions = np.zeros((0, 4), dtype=np.int64)
    grasps: list[Grasp] = []
    if result.tangled:
        regions = select_regions(hmap, result, cfg)
        if len(regions):
            mask = np.zeros(hmap.shape, dtype=bool)
            for x0, y0, x1, y1 in regions:
                mask[y0:y1, x0:x1] = True
            if roi is not None:
                mask &= roi
            grasps = detect_grasps(hmap, gripper, fge_config, mask=mask)
        if not grasps:
            grasps = detect_grasps(hmap, gripper, fge_config, mask=roi)
        grasps = rank_grasps(grasps, result.emap, cfg.graspability_weight)
    else:
        grasps = detect_grasps(hmap, gripper, fge_config, mask=roi)
    timing = dict(result.timing_ms)
    timing["grasps"] = 1e3 * (time.perf_counter() - t0)
    return grasps, dataclasses.replace(result, regions=regions, timing_ms=timing)
