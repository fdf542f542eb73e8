"""Fast Graspability Evaluation (Domae et al. 2014) for a parallel-jaw gripper.

The method, on a height map above the bin floor:

* For each of N gripper orientations and each fingertip height ``h`` of a
  sweep from the top of the pile down to the floor, the *contact region* is
  the material that rises above ``h + min_contact`` inside the rectangle swept
  by the closing jaws, and the *collision region* is the material above ``h``
  under the two open fingers (or above ``h + insertion_depth`` anywhere under
  the gripper, where the palm would touch it).
* A centre is graspable at ``(orientation, h)`` when the contact template
  meets material and the collision template meets none; graspability is that
  binary map smoothed with a Gaussian, kept where the map is true.
* Peaks of graspability, after non-maximum suppression, are the ranked grasps.

Only *valid* centres count (:meth:`_Sweep.valid`), whatever the templates say:
the open fingers and the closing rectangle lie inside the image and on no
missing pixel (nothing is known there, so nothing can be ruled out), and
material at least ``object_height`` above the floor lies within
``object_radius`` of the centre (an object under the closing line). Without
these rules the empty border of a real image, where no finger ever collides,
wins: the first-ranked grasp lay on the frame of real bin images.

Two implementations share the sweep and the peak picking:

* :func:`graspability_reference` applies the templates by explicit binary
  correlation for every orientation and every height of the sweep, exactly
  as the paper describes it (slow, obviously correct);
* :func:`graspability` (used everywhere) uses that "a template meets material
  above h" is the same as "the grey-level dilation of the height map by the
  template exceeds h". One dilation per template and orientation then serves
  every height of the sweep, and each template is dilated as a chain of small
  factors (a digital line along the jaw, one along the closing direction, the
  two finger offsets) whose Minkowski sum it is by construction.

Both use the same templates (:func:`templates`), so they agree exactly away
from the image border (within a template's reach of the border the chained
dilation ignores pixels outside the image at each step); tests/test_fge.py
holds them together and checks that the digital templates cover the ideal
rotated rectangles.
"""

from __future__ import annotations

import functools
import time
from dataclasses import dataclass, field

import cv2
import numpy as np
from scipy import ndimage

from untwine.errors import UntwineError
from untwine.vision.depth import DepthFrame
from untwine.vision.grasp import Grasp, GripperModel


@dataclass(frozen=True)
class FGEConfig:
    """Settings of the graspability evaluation (lengths in metres)."""

    n_orientations: int = 8
    """Gripper orientations over a half turn (8: every 22.5 degrees)."""
    threshold_step: float = 0.0015
    """Spacing of the fingertip heights of the sweep."""
    max_thresholds: int = 24
    """At most this many heights; the step widens for tall piles."""
    min_contact: float = 0.003
    """Material must rise this far above the fingertips between the jaws (about the
    radius of a 6 mm rod: shallower pinches squeeze a round part out of the jaws)."""
    floor_margin: float = 0.0005
    """Fingertips stay at least this far above the bin floor."""
    work_pixel_size: float | None = 0.001
    """Finer height maps are down-sampled to this before detection (None: native)."""
    blur_sigma: float = 0.006
    """Gaussian smoothing of the binary graspable map."""
    nms_radius: float = 0.010
    """Two grasps are at least this far apart."""
    min_score: float = 0.25
    top_k: int = 20
    width_margin: float = 0.004
    """Opening beyond the material between the jaws, on each side."""
    prefer_high: float = 0.5
    """Rank weight of grasp height: score = graspability * (1 - w + w * h / top).

    FGE works top-down through the pile; 0 ranks by graspability alone."""
    object_height: float = 0.004
    """A grasp centre needs material this far above the floor within ``object_radius``.
    4 mm, not 5: a 5 mm rod lying flat on the floor (the catalog's s_hook) tops out at
    5.0 mm and must stay graspable."""
    object_radius: float = 0.002
    """How near the grasp centre that material must lie."""

    def __post_init__(self) -> None:
        if not 1 <= int(self.n_orientations) <= 180:
            raise UntwineError(f"n_orientations must be in 1..180, got {self.n_orientations}")
        if not 1 <= int(self.max_thresholds) <= 1000:
            raise UntwineError(f"max_thresholds must be in 1..1000, got {self.max_thresholds}")
        for name in ("threshold_step", "blur_sigma", "nms_radius"):
            v = getattr(self, name)
            if not np.isfinite(v) or v <= 0:
                raise UntwineError(f"FGE {name} must be a positive length, got {v}")
        if self.work_pixel_size is not None and not (0 < self.work_pixel_size < 1):
            raise UntwineError(f"work_pixel_size must be in (0, 1) m, got {self.work_pixel_size}")
        if not 0.0 <= self.prefer_high <= 1.0:
            raise UntwineError(f"prefer_high must be in [0, 1], got {self.prefer_high}")
        if self.top_k < 1:
            raise UntwineError(f"top_k must be at least 1, got {self.top_k}")
        for name in ("object_height", "object_radius"):
            v = getattr(self, name)
            if not np.isfinite(v) or v < 0:
                raise UntwineError(f"FGE {name} must be a length >= 0, got {v}")


@dataclass
class GraspabilityMaps:
    """Per-pixel best graspability over orientations and heights (work resolution)."""

    score: np.ndarray
    """(H, W) float32 in [0, 1]."""
    orientation: np.ndarray
    """(H, W) int index into ``yaws``."""
    level: np.ndarray
    """(H, W) fingertip height of the best grasp, metres."""
    yaws: np.ndarray
    levels: np.ndarray
    height: np.ndarray
    """The height map the maps were computed on (NaN filled with 0)."""
    pixel_size: float
    timing_ms: dict[str, float] = field(default_factory=dict)

    def ranking(self, prefer_high: float) -> np.ndarray:
        """Graspability discounted for deep grasps (see ``FGEConfig.prefer_high``)."""
        top = float(self.height.max()) if self.height.size else 0.0
        if top <= 0 or prefer_high == 0:
            return self.score
        return self.score * (1.0 - prefer_high + prefer_high * self.level / top)


# ---------------------------------------------------------------- templates
def _yaws(n: int) -> np.ndarray:
    return (np.arange(n) * np.pi / n).astype(np.float64)


def _axes(yaw: float) -> tuple[np.ndarray, np.ndarray]:
    """Closing and jaw directions of a yaw in pixel (u, v) coordinates."""
    c, s = np.cos(yaw), np.sin(yaw)
    closing = np.array([c, -s])
    jaw = np.array([s, c])
    return closing, jaw


def _mask(points: np.ndarray, radius: int) -> np.ndarray:
    """A (2r+1, 2r+1) bool template indexed [dv + r, du + r] from offsets (du, dv)."""
    m = np.zeros((2 * radius + 1, 2 * radius + 1), bool)
    m[points[:, 1] + radius, points[:, 0] + radius] = True
    return m


def rect_mask(yaw: float, centre: float, length: float, width: float, radius: int) -> np.ndarray:
    """Pixels whose centres lie in a rotated rectangle (pixel units).

    The rectangle spans ``centre +- length/2`` along the closing direction and
    ``+- width/2`` along the jaw. Returns a (2r+1, 2r+1) bool mask indexed
    [dv + r, du + r].
    """
    closing, jaw = _axes(yaw)
    d = np.arange(-radius, radius + 1, dtype=np.float64)
    du, dv = np.meshgrid(d, d)
    a = du * closing[0] + dv * closing[1]
    b = du * jaw[0] + dv * jaw[1]
    eps = 1e-9
    return (np.abs(a - centre) <= length / 2 + eps) & (np.abs(b) <= width / 2 + eps)


def _line_points(direction: np.ndarray, length: float) -> np.ndarray:
    """Offsets (n, 2) of a 4-connected digital line segment of ``length`` pixels centred on 0.

    4-connected (a diagonal step gets the pixel of its corner too) so that the
    Minkowski sum of two such lines is a solid parallelogram without holes.
    """
    n = max(int(np.ceil(length * 2)), 1)
    t = np.linspace(-length / 2, length / 2, n + 1) if length > 0 else np.zeros(1)
    pts = np.rint(np.outer(t, direction)).astype(int)
    corners = np.stack([pts[1:, 0], pts[:-1, 1]], axis=1)
    return np.unique(np.concatenate([pts, corners]), axis=0)


def _minkowski(a: np.ndarray, b: np.ndarray) -> np.ndarray:
    return np.unique((a[:, None, :] + b[None, :, :]).reshape(-1, 2), axis=0)


def _kernel(points: np.ndarray) -> np.ndarray:
    """A square uint8 kernel, anchor at its centre, with ones at the offsets (du, dv)."""
    r = int(np.abs(points).max()) if len(points) else 0
    k = np.zeros((2 * r + 1, 2 * r + 1), np.uint8)
    k[points[:, 1] + r, points[:, 0] + r] = 1
    return k


@dataclass(frozen=True)
class _Templates:
    """The gripper's templates at one orientation, as factors of Minkowski sums.

    contact = across (+) along;  fingers = across (+) finger (+) shifts.
    ``across`` runs along the jaw (finger width), ``along`` along the closing
    direction (the opening), ``finger`` is one finger's thickness, ``shifts``
    the two finger centres. Both implementations use exactly these sets.
    """

    across: np.ndarray
    along: np.ndarray
    finger: np.ndarray
    shifts: np.ndarray

    @property
    def contact(self) -> np.ndarray:
        return _minkowski(self.across, self.along)

    @property
    def fingers(self) -> np.ndarray:
        return _minkowski(_minkowski(self.across, self.finger), self.shifts)


@functools.lru_cache(maxsize=256)
def _templates_cached(
    yaw: float, opening: float, thickness: float, width: float, finger_centre: float
) -> _Templates:
    closing, jaw = _axes(yaw)
    shifts = np.rint(np.array([closing * finger_centre, -closing * finger_centre])).astype(int)
    return _Templates(
        _line_points(jaw, width - 1),
        _line_points(closing, opening - 1),
        _line_points(closing, thickness),
        shifts,
    )


def templates(yaw: float, g: _PixelGripper) -> _Templates:
    return _templates_cached(float(yaw), g.opening, g.thickness, g.width, g.finger_centre)


@dataclass(frozen=True)
class _PixelGripper:
    opening: float
    thickness: float
    width: float
    insertion: float
    finger_centre: float

    @classmethod
    def of(cls, gripper: GripperModel, pixel_size: float) -> _PixelGripper:
        o = gripper.max_opening / pixel_size
        t = max(gripper.finger_thickness / pixel_size, 1.0)
        w = max(gripper.finger_width / pixel_size, 1.0)
        return cls(o, t, w, gripper.insertion_depth, (o + t) / 2)


# ------------------------------------------------------------- preparation
MAX_RESAMPLE = 64
"""At most this many image pixels per working-grid pixel along a side (the resampling
kernel): a finer pixel size is no depth camera's, and would take minutes or all memory."""
MIN_CELLS = 8
"""The working grid must have at least this many cells along each side: fewer cannot hold
a gripper's footprint (a pixel size that small is most likely a wrong unit)."""


def _check_grid(hmap: DepthFrame, work: float | None) -> None:
    if work is None:
        return
    ps = float(hmap.pixel_size or 0.0)
    if ps * MAX_RESAMPLE < work:
        raise UntwineError(
            f"pixel size {ps:g} m is too fine: FGE works on a {work * 1e3:g} mm grid and "
            f"resamples at most {MAX_RESAMPLE} pixels into one (at least {work / MAX_RESAMPLE:g} m)"
        )
    cells = min(hmap.width, hmap.height) * ps / work
    if cells < MIN_CELLS:
        raise UntwineError(
            f"the image spans only {hmap.width * ps * 1e3:.3g} x {hmap.height * ps * 1e3:.3g} mm "
            f"at {ps:g} m per pixel: fewer than {MIN_CELLS} cells of FGE's {work * 1e3:g} mm "
            "grid (is the pixel size in metres?)"
        )


@dataclass
class _Prepared:
    """The height map at work resolution and what the validity rules need from the input."""

    height: np.ndarray
    pixel_size: float
    scale: float
    mask: np.ndarray | None
    missing: np.ndarray | None
    """Work pixels that touch a NaN input pixel (None: there is none)."""
    near_object: np.ndarray
    """Work pixels whose centre lies within ``object_radius`` of an input pixel at least
    ``object_height`` above the floor (judged at the input resolution)."""
    input_shape: tuple[int, int]
    input_pixel_size: float


def _near_object(height: np.ndarray, pixel_size: float, config: FGEConfig) -> np.ndarray:
    """Pixels with material within ``object_radius``; the disc is shrunk by 0.75 px so that
    the rule holds for any grasp centre inside the pixel (centres are not pixel-aligned)."""
    solid = (np.nan_to_num(height, nan=0.0) >= np.float32(config.object_height)).astype(np.uint8)
    reach = config.object_radius / pixel_size - 0.75
    if reach < 1.0:
        return solid > 0
    r = int(np.floor(reach))
    d = np.arange(-r, r + 1)
    disc = (d[:, None] ** 2 + d[None, :] ** 2 <= reach**2).astype(np.uint8)
    return cv2.dilate(solid, disc) > 0


def _block_max(fine: np.ndarray, rows: int, cols: int) -> np.ndarray:
    """(rows, cols) grid over the same extent as ``fine``: each cell the highest value of
    the input pixels its footprint overlaps by any area (bools: whether one is true).
    Exact at every ratio: a dilation followed by an area resize left a work pixel up to
    18 % lower than an input pixel wholly inside it at 0.7 mm, and a dilation with a
    nearest-pixel resize missed holes a cell covers only in part."""
    H, W = fine.shape
    out = fine
    for axis, n, size in ((0, rows, H), (1, cols, W)):
        k = np.arange(n)
        lo = (k * size) // n  # first input pixel the cell overlaps
        hi = -((-(k + 1) * size) // n)  # one past the last (integer ceil: exact)
        acc = np.take(out, lo, axis=axis)
        for step in range(1, int((hi - lo).max())):
            acc = np.maximum(acc, np.take(out, np.minimum(lo + step, hi - 1), axis=axis))
        out = acc
    return out


def _prepare(hmap: DepthFrame, config: FGEConfig, mask: np.ndarray | None) -> _Prepared:
    """Validate, fill missing pixels and down-sample to the work resolution."""
    if not isinstance(hmap, DepthFrame):
        raise UntwineError("FGE needs a DepthFrame (height map)")
    hmap = hmap.height_map()
    assert hmap.pixel_size is not None
    if mask is not None:
        mask = np.asarray(mask, dtype=bool)
        if mask.shape != hmap.shape:
            raise UntwineError(f"grasp mask has shape {mask.shape}, the image {hmap.shape}")
    scale = 1.0
    frame = hmap
    _check_grid(hmap, config.work_pixel_size)
    missing = ~np.isfinite(hmap.data)
    near = _near_object(hmap.data, float(hmap.pixel_size), config)
    if config.work_pixel_size is not None and hmap.pixel_size < 0.75 * config.work_pixel_size:
        scale = hmap.pixel_size / config.work_pixel_size
        w = max(int(round(hmap.width * scale)), 1)
        h = max(int(round(hmap.height * scale)), 1)
        # conservative for collisions: each work pixel the highest input pixel under it
        fine = np.nan_to_num(hmap.data, nan=0.0)
        frame = hmap.regridded(_block_max(fine, h, w))
        scale = w / hmap.width
        if missing.any():  # a work pixel that touches a NaN one is missing
            missing = _block_max(missing, h, w)
        # the input pixel nearest each work pixel's centre: the grasp mask and near-object
        # are read there
        rows = np.clip(np.rint((np.arange(h) + 0.5) * hmap.height / h - 0.5), 0, hmap.height - 1)
        cols = np.clip(np.rint((np.arange(w) + 0.5) * hmap.width / w - 0.5), 0, hmap.width - 1)
        at = np.ix_(rows.astype(int), cols.astype(int))
        if mask is not None:
            mask = mask[at]
        near = near[at]
    height = np.nan_to_num(frame.data, nan=0.0).astype(np.float32)
    height = np.maximum(height, 0.0)
    assert frame.pixel_size is not None
    return _Prepared(
        height,
        float(frame.pixel_size),
        scale,
        mask,
        missing if missing.any() else None,
        near,
        hmap.shape,
        float(hmap.pixel_size),
    )


def _levels(height: np.ndarray, config: FGEConfig, mask: np.ndarray | None = None) -> np.ndarray:
    """Fingertip heights of the sweep, from just under the top down to the floor.

    The top is the highest point where a grasp may be centred (``mask``): tall
    obstacles outside it (bin walls drawn solid up to the rim) would otherwise
    stretch the sweep's step past the thickness of a part lying on the floor.
    """
    region = height[mask] if mask is not None and mask.any() else height
    top = float(np.max(region)) if region.size else 0.0
    start = top - config.min_contact - 0.5 * config.threshold_step
    if start < config.floor_margin:
        return np.zeros(0, np.float32)
    step = max(config.threshold_step, (start - config.floor_margin) / config.max_thresholds)
    n = int(np.floor((start - config.floor_margin) / step)) + 1
    return (start - step * np.arange(min(n, config.max_thresholds))).astype(np.float32)


def _blur(binary: np.ndarray, sigma_px: float) -> np.ndarray:
    return cv2.GaussianBlur(binary.astype(np.float32), (0, 0), sigmaX=sigma_px, sigmaY=sigma_px)


def _sweep(lo: np.ndarray, hi: np.ndarray, levels: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    """Which pixels have a level of the sweep in [lo, hi), and the deepest such level.

    ``levels`` descend by a constant step, so the deepest level >= lo is found
    by arithmetic instead of a loop over the sweep.
    """
    if len(levels) == 0:
        return np.zeros(lo.shape, bool), np.zeros(lo.shape, np.float32)
    start = float(levels[0])
    step = float(levels[0] - levels[1]) if len(levels) > 1 else 1.0
    k = np.floor((start - lo) / step + 1e-6)
    k = np.clip(k, -1, len(levels) - 1)
    deepest = (start - k * step).astype(np.float32)
    ok = (k >= 0) & (deepest >= lo) & (deepest < hi)
    return ok, np.where(ok, deepest, 0.0).astype(np.float32)


class _Sweep:
    """What both implementations share: the prepared height map, the sweep of fingertip
    heights, the gripper in pixels, and the best graspability found so far."""

    def __init__(
        self,
        hmap: DepthFrame,
        gripper: GripperModel | None,
        config: FGEConfig | None,
        mask: np.ndarray | None,
    ) -> None:
        self.gripper = gripper or GripperModel()
        self.config = config or FGEConfig()
        prep = _prepare(hmap, self.config, mask)
        self.height, self.ps, self.scale, self.mask = (
            prep.height,
            prep.pixel_size,
            prep.scale,
            prep.mask,
        )
        self.missing, self.near_object = prep.missing, prep.near_object
        self.input_shape, self.input_ps = prep.input_shape, prep.input_pixel_size
        self.levels = _levels(self.height, self.config, self.mask)
        self.g = _PixelGripper.of(self.gripper, self.ps)
        self.yaws = _yaws(self.config.n_orientations)
        self.best = np.zeros(self.height.shape, np.float32)
        self.arg_o = np.zeros(self.height.shape, np.int32)
        self.arg_l = np.zeros(self.height.shape, np.float32)

    def valid(self, oi: int) -> np.ndarray:
        """Centres where a grasp at orientation ``oi`` may lie: its open fingers and closing
        rectangle inside the image and on no missing pixel, an object under the centre."""
        yaw = float(self.yaws[oi])
        gm = self.gripper
        # the open hand's footprint (fingers outside the opening, as wide as a finger) in
        # metres along u and v, from the centre
        along = 0.5 * gm.max_opening + gm.finger_thickness
        c, s = abs(np.cos(yaw)), abs(np.sin(yaw))
        ext_u, ext_v = c * along + s * 0.5 * gm.finger_width, s * along + c * 0.5 * gm.finger_width
        rows, cols = self.height.shape
        in_rows, in_cols = self.input_shape
        # work pixel centres in input pixel-edge coordinates: the image spans [0, size]
        x = (np.arange(cols) + 0.5) / self.scale
        y = (np.arange(rows) + 0.5) * in_rows / rows
        inside_u = (x - ext_u / self.input_ps >= -1e-6) & (
            x + ext_u / self.input_ps <= in_cols + 1e-6
        )
        inside_v = (y - ext_v / self.input_ps >= -1e-6) & (
            y + ext_v / self.input_ps <= in_rows + 1e-6
        )
        ok = inside_v[:, None] & inside_u[None, :]
        if self.missing is not None:
            ok &= cv2.dilate(self.missing.astype(np.uint8), self._footprint(yaw)) == 0
        return ok & self.near_object

    def _footprint(self, yaw: float) -> np.ndarray:
        """Kernel of the work pixels that the open fingers and the closing rectangle touch
        (their rectangles grown by half a pixel diagonal, so every touched pixel is in)."""
        g, grow = self.g, float(np.sqrt(2.0))
        radius = int(np.ceil(g.finger_centre + g.thickness + g.width + 2))
        hand = rect_mask(yaw, 0.0, g.opening + grow, g.width + grow, radius)
        for side in (-1.0, 1.0):
            hand |= rect_mask(
                yaw, side * g.finger_centre, g.thickness + grow, g.width + grow, radius
            )
        return hand.astype(np.uint8)

    def keep(self, b: np.ndarray, deepest: np.ndarray, oi: int) -> None:
        """Smooth the graspable map of one orientation and keep it where it beats the others."""
        if self.mask is not None:
            b = b & self.mask
        if not b.any():
            return
        g = _blur(b, self.config.blur_sigma / self.ps)
        # invalid centres score nothing, but still count in the smoothing (Domae's measure)
        b = b & self.valid(oi)
        g[~b] = 0.0
        better = g > self.best
        self.best[better] = g[better]
        self.arg_o[better] = oi
        self.arg_l[better] = deepest[better]

    def result(
        self, timing: dict[str, float] | None = None
    ) -> tuple[GraspabilityMaps, float, np.ndarray | None]:
        maps = GraspabilityMaps(
            self.best,
            self.arg_o,
            self.arg_l,
            self.yaws,
            self.levels,
            self.height,
            self.ps,
            timing or {},
        )
        return maps, self.scale, self.mask


# ------------------------------------------------------------ fast version
def graspability(
    hmap: DepthFrame,
    gripper: GripperModel | None = None,
    config: FGEConfig | None = None,
    mask: np.ndarray | None = None,
) -> tuple[GraspabilityMaps, float, np.ndarray | None]:
    """Graspability maps by grey-level dilation (the fast implementation)."""
    t0 = time.perf_counter()
    sw = _Sweep(hmap, gripper, config, mask)
    g, height = sw.g, sw.height
    t1 = time.perf_counter()
    if len(sw.levels):
        for oi, yaw in enumerate(sw.yaws):
            t = templates(yaw, g)
            across = cv2.dilate(height, _kernel(t.across))
            m_con = cv2.dilate(across, _kernel(t.along))
            m_fin = cv2.dilate(cv2.dilate(across, _kernel(t.finger)), _kernel(t.shifts))
            m_all = np.maximum(m_con, m_fin)
            # fingertip heights h that work: lo <= h < hi; take the deepest level of the sweep
            lo = np.maximum(m_fin, m_all - np.float32(g.insertion))
            hi = m_con - np.float32(sw.config.min_contact)
            sw.keep(*_sweep(lo, hi, sw.levels), oi)
    t2 = time.perf_counter()
    return sw.result({"prepare": (t1 - t0) * 1e3, "graspability": (t2 - t1) * 1e3})


# -------------------------------------------------------- reference version
def graspability_reference(
    hmap: DepthFrame,
    gripper: GripperModel | None = None,
    config: FGEConfig | None = None,
    mask: np.ndarray | None = None,
) -> tuple[GraspabilityMaps, float, np.ndarray | None]:
    """Graspability by explicit template correlation per orientation and height (slow)."""
    sw = _Sweep(hmap, gripper, config, mask)
    height, min_contact, insertion = sw.height, sw.config.min_contact, sw.gripper.insertion_depth

    def meets(threshold: float, template: np.ndarray) -> np.ndarray:
        """Where the template meets material above ``threshold``."""
        above = (height > threshold).astype(np.int32)
        return ndimage.correlate(above, template.astype(np.int32), mode="constant", cval=0) > 0

    for oi, yaw in enumerate(sw.yaws):
        t = templates(yaw, sw.g)
        radius = int(max(np.abs(t.contact).max(), np.abs(t.fingers).max()))
        contact = _mask(t.contact, radius)
        fingers = _mask(t.fingers, radius)
        whole = contact | fingers
        b = np.zeros(height.shape, bool)
        deepest = np.zeros(height.shape, np.float32)
        for level in sw.levels:  # from the top down: the last level that works is the deepest
            ok = (
                meets(level + min_contact, contact)
                & ~meets(level, fingers)
                & ~meets(level + insertion, whole)
            )
            b |= ok
            deepest[ok] = level
        sw.keep(b, deepest, oi)
    return sw.result()


# ----------------------------------------------------------- peak picking
def _peaks(score: np.ndarray, radius_px: float, min_score: float, top_k: int) -> np.ndarray:
    """Greedy non-maximum suppression: (k, 2) int array of (row, col), best first."""
    r = max(int(round(radius_px)), 1)
    kernel = cv2.getStructuringElement(cv2.MORPH_ELLIPSE, (2 * r + 1, 2 * r + 1))
    local_max = (score >= cv2.dilate(score, kernel)) & (score >= min_score)
    rows, cols = np.nonzero(local_max)
    if len(rows) == 0:
        return np.zeros((0, 2), int)
    order = np.argsort(-score[rows, cols], kind="stable")
    rows, cols = rows[order], cols[order]
    keep: list[int] = []
    taken = np.zeros(len(rows), bool)
    for i in range(len(rows)):
        if taken[i]:
            continue
        keep.append(i)
        if len(keep) >= top_k:
            break
        d2 = (rows - rows[i]) ** 2 + (cols - cols[i]) ** 2
        taken |= d2 <= r * r
    return np.stack([rows[keep], cols[keep]], axis=1)


def _opening(
    height: np.ndarray,
    row: int,
    col: int,
    yaw: float,
    level: float,
    g: _PixelGripper,
    ps: float,
    config: FGEConfig,
    max_opening: float,
) -> float:
    """Opening needed: the material between the jaws plus a margin on each side (metres)."""
    closing, jaw = _axes(yaw)
    # half-pixel steps across the jaw too: whole steps from a half-pixel offset (an even
    # finger width) round to every other row, as np.rint rounds ties to even
    t = np.arange(-g.opening / 2, g.opening / 2 + 0.5, 0.5)
    s = np.arange(-(g.width - 1) / 2, (g.width - 1) / 2 + 0.25, 0.5)
    tt, ss = np.meshgrid(t, s)
    u = np.rint(col + tt * closing[0] + ss * jaw[0]).astype(int)
    v = np.rint(row + tt * closing[1] + ss * jaw[1]).astype(int)
    inside = (u >= 0) & (u < height.shape[1]) & (v >= 0) & (v < height.shape[0])
    above = np.zeros_like(inside)
    above[inside] = height[v[inside], u[inside]] > level + config.min_contact
    if not above.any():
        return max_opening
    span = tt[above]
    width = 2 * max(abs(span.min()), abs(span.max())) * ps + 2 * config.width_margin + ps
    return float(min(width, max_opening))


def grasps_from_maps(
    maps: GraspabilityMaps,
    hmap: DepthFrame,
    scale: float,
    gripper: GripperModel | None = None,
    config: FGEConfig | None = None,
    score: np.ndarray | None = None,
) -> list[Grasp]:
    """Ranked grasps from graspability maps, in the pixel frame of ``hmap``.

    ``score`` replaces ``maps.score`` for ranking (the entanglement-avoiding
    detector passes a combined score); it must have the work resolution.
    """
    gripper = gripper or GripperModel()
    config = config or FGEConfig()
    s = maps.ranking(config.prefer_high) if score is None else score
    g = _PixelGripper.of(gripper, maps.pixel_size)
    peaks = _peaks(s, config.nms_radius / maps.pixel_size, config.min_score, config.top_k)
    hm = hmap.height_map()
    grasps = []
    for row, col in peaks:
        oi = int(maps.orientation[row, col])
        yaw = float(maps.yaws[oi])
        level = float(maps.level[row, col])
        width = _opening(
            maps.height, row, col, yaw, level, g, maps.pixel_size, config, gripper.max_opening
        )
        # work pixel centre -> input pixel centre
        u = (col + 0.5) / scale - 0.5
        v = (row + 0.5) / scale - 0.5
        pos = hm.grasp_to_world(u, v, level) if hm.knows_world else None
        grasps.append(
            Grasp(
                float(u),
                float(v),
                yaw,
                width,
                level,
                float(s[row, col]),
                None if pos is None else tuple(float(x) for x in pos),  # type: ignore[arg-type]
            )
        )
    return grasps


def detect_grasps(
    hmap: DepthFrame,
    gripper: GripperModel | None = None,
    config: FGEConfig | None = None,
    mask: np.ndarray | None = None,
) -> list[Grasp]:
    """Ranked FGE grasps on a height map (or top-down depth frame).

    ``mask`` (bool, the frame's shape) restricts grasp centres to True pixels.
    Returns an empty list when nothing is graspable.
    """
    maps, scale, _ = graspability(hmap, gripper, config, mask)
    return grasps_from_maps(maps, hmap, scale, gripper, config)
