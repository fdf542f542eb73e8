"""Grasp refinement: turn a detected grasp across the rod under it, centred and deep enough.

FGE (Domae 2014, :mod:`untwine.vision.fge`) asks only that *some* material
lie between the open jaws and none under the fingers. On thin rods that
admits grasps that do not hold: jaws closing *along* the rod (they push it
sideways out of the 10 mm jaw, or close on the outer sides of a whole hook,
which then turns out), and fingertips whose level of the height sweep lies
near or above the rod's centre line (round rods squeeze out downwards). The
refinement keeps FGE's choice of *where* (the rod nearest the grasp centre)
and fixes *how*, from the local height profile alone:

1. the rod's top: the highest pixel within ``seed_radius`` of the centre;
2. its cross-section: along each of ``n_directions`` lines through that
   pixel, the run of pixels within ``rod_depth`` of the top; the shortest run
   is the direction across the rod, and its length the rod's width;
3. the new centre is the middle of that run (the rod's centre line), the
   closing direction runs along it, the opening is the rod's width plus
   ``width_margin`` on each side (wider, or turned by a few degrees, when a
   finger would land on something), and the fingertips go
   ``tip_below_centre`` rod radii below the centre line (the top less half
   the width; as deep as the detected grasp when that is deeper), never lower than
   the material under the fingers allows, and with the palm clear of everything
   ``insertion_depth`` above the tips; each pad must meet a face at least
   ``min_face_slope_deg`` steep at that height (:func:`pads_hold`: the ridge of a
   tilted connector looks like a rod from above, but its faces slope, and a pinch on
   them squeezes it out);
4. when no such grasp is free of collisions, or the material is no rod
   (wider than ``max_rod_width``), the detected grasp is returned unchanged.

:func:`pads_hold` is also the test by which a policy passes over a grasp, refined or
not, for the next of its candidates (``Policy.act``, the harness candidates).

A pure function of the height map: it runs on a robot PC like FGE itself,
and every policy applies it to the grasp it chose (``Policy.act``).
"""

from __future__ import annotations

import dataclasses
import math
from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
from scipy import ndimage

from untwine.errors import UntwineError
from untwine.vision.depth import DepthFrame
from untwine.vision.grasp import Grasp, GripperModel


@dataclass(frozen=True)
class RefineConfig:
    """Settings of the grasp refinement (lengths in metres)."""

    n_directions: int = 36
    """Closing directions tried over a half turn (36: every 5 degrees)."""
    seed_radius: float = 0.003
    """The rod's top is searched this near the detected grasp centre."""
    axis_radius: float = 0.006
    """The rod's direction is that of its pixels within this of its top."""
    rod_depth: float = 0.003
    """Pixels within this of the rod's top belong to its cross-section (the chord of a
    5-6 mm rod 3 mm under its top is its diameter)."""
    max_rod_width: float = 0.016
    """A wider cross-section is no rod (a blob, a crossing): the grasp is kept."""
    min_top: float = 0.002
    """The rod's top must be this far above the floor."""
    width_margin: float = 0.004
    """Opening beyond the rod on each side (FGE's own margin)."""
    width_step: float = 0.002
    """Openings tried beyond the snug one, in steps of this."""
    yaw_offsets_deg: tuple[float, ...] = (0.0, 10.0, -10.0, 20.0, -20.0)
    """Turns away from the rod's normal tried when the fingers would collide."""
    yaw_cost: float = 0.0002
    """Metres of extra opening one degree of turn is worth when choosing among free grasps."""
    tip_below_centre: float = 0.5
    """Fingertips this many rod radii below the rod's centre line."""
    min_below_centre: float = 0.1
    """At least this many radii below it (higher, the rod squeezes out): else no grasp."""
    palm_margin: float = 0.004
    """The palm reaches this far beyond the fully open fingers along the closing direction."""
    palm_width: float = 0.024
    """The palm's extent along the jaw (wider than the fingers). Palm and margin are the
    simulated hand's (``untwine.sim.world``); a grasp turned near a wall must clear it: with
    the fingers' footprint alone, the palm landed on the bin wall."""
    clearance: float = 0.0005
    """Fingertips this far above the material under the fingers."""
    floor_margin: float = 0.0005
    """Fingertips this far above the bin floor."""
    min_face_slope_deg: float = 55.0
    """The surface each pad meets first when the jaws close at the fingertips' height must
    rise at least this steeply (degrees from horizontal), or the part squeezes out upwards:
    the ridge of a tilted connector, the top face of a box wider than the jaw. A rigid pad
    holds a face whose normal lies in its friction cone (45 degrees at a friction of 1;
    the simulated pinch, ``untwine.sim.primitives.motion.FACE_NORMAL``, uses that cone);
    55 is what separated the grasps that held from those that did not on 85 simulated
    closes on harness piles (docs/grasping.md, "The pads' faces")."""
    face_rise: float = 0.003
    """The face's steepness is measured over this much rise above the fingertips (or three
    quarters of the material's height above them, when that is less)."""
    snug_slack: float = 0.008
    """A refined grasp is *snug* (:func:`snug`) when it opens at most this much wider than
    its rod's snug opening: wider, the refinement widened it to clear neighbours and the
    fingers go down into clutter."""
    thin_rod: float = 0.75
    """A snug grasp's rod is at least this share of the typical rod in the image (narrower,
    the section is the edge of a box or of a connector, not a cable)."""

    def __post_init__(self) -> None:
        if not 2 <= int(self.n_directions) <= 360:
            raise UntwineError(f"n_directions must be in 2..360, got {self.n_directions}")
        for name in ("seed_radius", "axis_radius", "rod_depth", "max_rod_width", "width_step"):
            v = getattr(self, name)
            if not math.isfinite(v) or v <= 0:
                raise UntwineError(f"refine {name} must be a positive length, got {v}")
        if not 0.0 <= self.min_below_centre <= self.tip_below_centre:
            raise UntwineError("refine needs 0 <= min_below_centre <= tip_below_centre")
        if not 0.0 < self.min_face_slope_deg < 90.0:
            raise UntwineError(
                f"refine min_face_slope_deg must be in (0, 90), got {self.min_face_slope_deg}"
            )
        if not math.isfinite(self.face_rise) or self.face_rise <= 0:
            raise UntwineError(f"refine face_rise must be a positive length, got {self.face_rise}")
        if not math.isfinite(self.snug_slack) or self.snug_slack < 0:
            raise UntwineError(f"refine snug_slack must be a length >= 0, got {self.snug_slack}")
        if not 0.0 <= self.thin_rod <= 1.0:
            raise UntwineError(f"refine thin_rod must be in 0..1, got {self.thin_rod}")


@dataclass(frozen=True)
class RodSection:
    """The rod under a grasp as the height map shows it (pixels of the map, metres)."""

    u: float
    v: float
    """Centre of the cross-section (on the rod's centre line)."""
    yaw: float
    """Direction across the rod (a closing direction, radians, :mod:`grasp` convention)."""
    width: float
    """Width of the cross-section, metres."""
    top: float
    """Highest point of the cross-section above the floor, metres."""

    @property
    def centre_height(self) -> float:
        """Height of the rod's centre line: the top less half the width (a round rod)."""
        return self.top - 0.5 * self.width


def _sample(data: np.ndarray, u: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Heights at pixel positions (nearest pixel); NaN outside the image."""
    h, w = data.shape
    iu, iv = np.rint(u).astype(int), np.rint(v).astype(int)
    inside = (iu >= 0) & (iu < w) & (iv >= 0) & (iv < h)
    out = np.full(iu.shape, np.nan, np.float32)
    out[inside] = data[iv[inside], iu[inside]]
    return out


def _bilinear(data: np.ndarray, u: np.ndarray, v: np.ndarray) -> np.ndarray:
    """Heights at sub-pixel positions, interpolated between the four nearest pixels (a
    slope's crossings of a level are found to a fraction of a pixel); NaN outside the image
    or next to an unknown pixel."""
    h, w = data.shape
    u0, v0 = np.floor(u).astype(int), np.floor(v).astype(int)
    fu, fv = u - u0, v - v0
    out = np.full(u0.shape, np.nan, np.float64)
    inside = (u0 >= 0) & (u0 + 1 < w) & (v0 >= 0) & (v0 + 1 < h)
    a, b = u0[inside], v0[inside]
    x, y = fu[inside], fv[inside]
    out[inside] = (
        data[b, a] * (1 - x) * (1 - y)
        + data[b, a + 1] * x * (1 - y)
        + data[b + 1, a] * (1 - x) * y
        + data[b + 1, a + 1] * x * y
    )
    return out


def _axes(yaw: float) -> tuple[np.ndarray, np.ndarray]:
    """Closing and jaw directions of ``yaw`` in pixel (u, v) coordinates."""
    c, s = math.cos(yaw), math.sin(yaw)
    return np.array([c, -s]), np.array([s, c])


def _run(profile: np.ndarray, threshold: float, max_gap: int = 2) -> int:
    """Samples from the start of ``profile`` that stay above ``threshold`` (NaN gaps of at
    most ``max_gap`` samples are crossed; the run ends at its last sample above)."""
    last, gap = 0, 0
    for k in range(1, len(profile)):
        x = profile[k]
        if np.isnan(x):
            gap += 1
            if gap > max_gap:
                break
            continue
        if x < threshold:
            break
        last, gap = k, 0
    return last


def _axis_yaw(data: np.ndarray, u: float, v: float, threshold: float, r: float) -> float | None:
    """The closing direction across the rod through pixel (u, v): normal to the principal
    axis of the rod's pixels (above ``threshold``, connected to (u, v)) within ``r`` px;
    None when they are not elongated (a blob, a crossing)."""
    h, w = data.shape
    v0, v1 = max(int(math.floor(v - r)), 0), min(int(math.ceil(v + r)) + 1, h)
    u0, u1 = max(int(math.floor(u - r)), 0), min(int(math.ceil(u + r)) + 1, w)
    vv, uu = np.mgrid[v0:v1, u0:u1]
    patch = np.nan_to_num(data[v0:v1, u0:u1], nan=-np.inf)
    disc = (uu - u) ** 2 + (vv - v) ** 2 <= r * r
    labels, _ = ndimage.label(disc & (patch >= threshold))
    mine = labels == labels[int(round(v)) - v0, int(round(u)) - u0]
    if mine.sum() < 5:
        return None
    du, dv = uu[mine] - uu[mine].mean(), vv[mine] - vv[mine].mean()
    cov = np.array([[du @ du, du @ dv], [du @ dv, dv @ dv]]) / mine.sum()
    evals, evecs = np.linalg.eigh(cov)
    if evals[1] < 2.0 * max(evals[0], 1e-9):
        return None
    axis = evecs[:, 1]  # along the rod, (du, dv)
    normal = np.array([-axis[1], axis[0]])
    return float(math.atan2(-normal[1], normal[0]) % math.pi)


def rod_section(
    hmap: DepthFrame, u: float, v: float, config: RefineConfig | None = None
) -> RodSection | None:
    """The cross-section of the rod nearest pixel ``(u, v)`` of a height map, or None when
    there is no rod there (nothing high enough, or wider than ``max_rod_width``)."""
    cfg = config or RefineConfig()
    hm = hmap.height_map()
    data = hm.data
    ps = float(hm.pixel_size or 0.0)
    if ps <= 0:
        raise UntwineError("grasp refinement needs a height map with a pixel size")
    r = cfg.seed_radius / ps
    h, w = data.shape
    v0, v1 = max(int(math.floor(v - r)), 0), min(int(math.ceil(v + r)) + 1, h)
    u0, u1 = max(int(math.floor(u - r)), 0), min(int(math.ceil(u + r)) + 1, w)
    if v0 >= v1 or u0 >= u1:
        return None
    vv, uu = np.mgrid[v0:v1, u0:u1]
    patch = data[v0:v1, u0:u1].astype(np.float64)
    near = ((uu - u) ** 2 + (vv - v) ** 2 <= r * r) & np.isfinite(patch)
    if not near.any():
        return None
    top = float(patch[near].max())
    # the rod's top nearest the centre (a rod's top is flat along it: the centre stays put)
    high = near & (patch >= top - 0.0005)
    d2 = np.where(high, (uu - u) ** 2 + (vv - v) ** 2, np.inf)
    k = int(np.argmin(d2))
    su, sv = float(uu.flat[k]), float(vv.flat[k])
    if top < cfg.min_top:
        return None
    threshold = top - cfg.rod_depth
    reach = int(math.ceil(cfg.max_rod_width / ps * 2)) + 2  # half-pixel steps
    steps = np.arange(reach + 1) * 0.5

    def runs(yaw: float) -> tuple[int, int]:
        closing, _ = _axes(yaw)
        fwd = _run(_sample(data, su + steps * closing[0], sv + steps * closing[1]), threshold)
        back = _run(_sample(data, su - steps * closing[0], sv - steps * closing[1]), threshold)
        return fwd, back

    yaw = _axis_yaw(data, su, sv, threshold, cfg.axis_radius / ps)
    if yaw is None:
        yaws = np.arange(cfg.n_directions) * math.pi / cfg.n_directions
        lengths = np.array([0.5 * sum(runs(float(y))) for y in yaws])  # pixels
        yaw = float(yaws[int(np.argmin(lengths))])
    fwd, back = runs(yaw)
    length, mid = 0.5 * (fwd + back), 0.25 * (fwd - back)
    width = (length + 1.0) * ps  # the run's end pixels count whole
    if width > cfg.max_rod_width:
        return None
    closing, jaw = _axes(yaw)
    cu, cv = su + mid * closing[0], sv + mid * closing[1]
    # slide along the rod back to the detected centre: only the offset across it changes
    along = (u - cu) * jaw[0] + (v - cv) * jaw[1]
    cu, cv = cu + along * jaw[0], cv + along * jaw[1]
    profile = _sample(
        data, cu + (steps - 0.5 * length) * closing[0], cv + (steps - 0.5 * length) * closing[1]
    )[: int(2 * length) + 1]
    if np.isfinite(profile).any():
        top = max(top, float(np.nanmax(profile)))
    return RodSection(float(cu), float(cv), yaw, float(width), top)


def snug(
    grasp: Grasp,
    hmap: DepthFrame,
    typical: float | None,
    config: RefineConfig | None = None,
) -> bool:
    """Whether ``grasp`` (refined) closes snugly on one rod: a rod lies under its centre,
    at least ``thin_rod`` times as wide as ``typical`` (the image's usual rod width, m;
    None: no floor), and the opening is at most ``snug_slack`` wider than the rod's snug
    opening (the rod plus ``width_margin`` on each side). Judged on the height map alone.

    On 20 piles of `harness_74` (FGE's 8 best grasps each, every one closed in the
    simulator, fingertips 8 mm under the grasp) the rule this was made from (refined, pads
    holding, opened 15-27 mm around a 10 mm cable) held exactly one harness in 110 of 112
    closes and the other closes in 26 of 48 (docs/harness.md, "T-ends in the catalog;
    what the top grasp holds")."""
    cfg = config or RefineConfig()
    rod = rod_section(hmap, grasp.u, grasp.v, cfg)
    if rod is None:
        return False
    if typical is not None and rod.width < cfg.thin_rod * typical:
        return False
    return float(grasp.width) <= rod.width + 2.0 * cfg.width_margin + cfg.snug_slack + 1e-9


def typical_rod_width(
    grasps: Sequence[Grasp], hmap: DepthFrame, config: RefineConfig | None = None
) -> float | None:
    """The median width (m) of the rods under ``grasps`` (None when no rod is under any)."""
    widths = [r.width for g in grasps if (r := rod_section(hmap, g.u, g.v, config)) is not None]
    return float(np.median(widths)) if widths else None


def _rect_max(
    data: np.ndarray,
    u: float,
    v: float,
    yaw: float,
    offset: float,
    length: float,
    width: float,
) -> float:
    """Highest pixel of a rectangle centred ``offset`` px along the closing direction from
    (u, v), ``length`` px along it and ``width`` px along the jaw; NaN when it leaves the
    image or holds no known pixel."""
    closing, jaw = _axes(yaw)
    t = np.arange(-0.5 * length, 0.5 * length + 0.25, 0.5) + offset
    s = np.arange(-0.5 * width, 0.5 * width + 0.25, 0.5)
    tt, ss = np.meshgrid(t, s)
    pu = u + tt * closing[0] + ss * jaw[0]
    pv = v + tt * closing[1] + ss * jaw[1]
    h, w = data.shape
    if pu.min() < -0.5 or pv.min() < -0.5 or pu.max() > w - 0.5 or pv.max() > h - 0.5:
        return math.nan
    x = _sample(data, pu, pv)
    return float(np.nanmax(x)) if np.isfinite(x).any() else math.nan


def pads_hold(
    grasp: Grasp,
    hmap: DepthFrame,
    gripper: GripperModel | None = None,
    config: RefineConfig | None = None,
) -> bool:
    """Whether the jaws, closing at ``grasp``'s fingertip height, meet on both sides a face
    steep enough to pinch (``min_face_slope_deg``), judged on the height map alone.

    Each pad sweeps in from its open position (``grasp.width``; fully open when None) to
    the centre; where the profile under it (the highest point across the pad's width,
    interpolated) first reaches the fingertips' height, the pad meets the material. From
    there inwards the profile must rise by ``face_rise`` (at most three quarters of the
    material's height above the tips) within that rise over the tangent of the slope, plus
    half a pixel. A rod's side is a step in the height map and passes; the ridge of a
    tilted box rises at its faces' slope, the top of a box wider than the jaw not at all.
    False as well when a pad meets nothing at the fingertips' height before the centre.
    """
    cfg = config or RefineConfig()
    gm = gripper or GripperModel()
    hm = hmap.height_map()
    ps = float(hm.pixel_size or 0.0)
    if ps <= 0:
        raise UntwineError("the pad test needs a height map with a pixel size")
    data = hm.data  # read in place: refine_grasp and the policies call this per option
    closing, jaw = _axes(float(grasp.yaw))
    opening = float(grasp.width) if grasp.width is not None else gm.max_opening
    step = 0.25  # px
    ts = np.arange(0.5 * opening / ps, -0.5 * step, -step)  # the pad's face, inwards
    half_w = 0.5 * gm.finger_width / ps
    ss = np.arange(-half_w, half_w + 1e-9, 0.5)
    tip = float(grasp.height)
    profiles = []
    for side in (-1.0, 1.0):
        tt, sg = np.meshgrid(side * ts, ss, indexing="ij")
        x = _bilinear(
            data, grasp.u + tt * closing[0] + sg * jaw[0], grasp.v + tt * closing[1] + sg * jaw[1]
        )
        profiles.append(np.max(np.nan_to_num(x, nan=-np.inf), axis=1))
    top = max(float(p.max()) for p in profiles)
    rise = min(cfg.face_rise, 0.75 * (top - tip))
    if not rise > 0:
        return False
    allowed = rise / math.tan(math.radians(cfg.min_face_slope_deg)) + 0.5 * ps
    for prof in profiles:
        hit = np.flatnonzero(prof >= tip)
        if not len(hit):
            return False
        up = np.flatnonzero(prof[hit[0] :] >= tip + rise)
        if not len(up) or up[0] * step * ps > allowed:
            return False
    return True


def refine_grasp(
    grasp: Grasp,
    hmap: DepthFrame,
    gripper: GripperModel | None = None,
    config: RefineConfig | None = None,
) -> Grasp:
    """``grasp`` turned across the rod under it, centred on the rod's centre line, opened
    to the rod plus a margin, with the fingertips below the centre line (module doc).

    Returns ``grasp`` itself when there is no rod under it or no refined grasp is free of
    collisions. The score is kept; the world position follows the new centre and height.
    """
    cfg = config or RefineConfig()
    gm = gripper or GripperModel()
    hm = hmap.height_map()
    rod = rod_section(hm, grasp.u, grasp.v, cfg)
    if rod is None:
        return grasp
    ps = float(hm.pixel_size or 0.0)
    data = hm.data
    radius = 0.5 * rod.width
    centre = rod.centre_height
    wanted = max(centre - cfg.tip_below_centre * radius, cfg.floor_margin)
    highest = centre - cfg.min_below_centre * radius
    snug = rod.width + 2 * cfg.width_margin
    if snug > gm.max_opening:
        return grasp
    n_widths = int(math.floor((gm.max_opening - snug) / cfg.width_step + 1e-9)) + 1
    widths = [snug + k * cfg.width_step for k in range(n_widths)]
    # as deep as the detected grasp when that is deeper (a rod rising out of the pile is
    # held over more of its length), but never above the wanted height
    deepest = min(wanted, max(float(grasp.height), cfg.floor_margin))
    best: Grasp | None = None  # the trial that passed at the lowest cost
    best_cost = math.inf
    thick, fw = gm.finger_thickness / ps, gm.finger_width / ps
    palm_len = (gm.footprint + 2 * cfg.palm_margin) / ps
    palm_w = max(gm.finger_width, cfg.palm_width) / ps
    for off in cfg.yaw_offsets_deg:
        yaw = rod.yaw + math.radians(off)
        for width in widths:
            cost = width + cfg.yaw_cost * abs(off)
            if cost >= best_cost:
                break
            half = 0.5 * width / ps
            fingers = [
                _rect_max(data, rod.u, rod.v, yaw, side * (half + 0.5 * thick), thick, fw)
                for side in (-1.0, 1.0)
            ]
            # either finger off the image or over unknown pixels: no grasp here (max() alone
            # would drop a NaN that comes second)
            if any(math.isnan(x) for x in fingers):
                continue
            under = max(fingers)
            tip = max(deepest, under + cfg.clearance)
            if tip > highest:
                continue
            hand = _rect_max(data, rod.u, rod.v, yaw, 0.0, palm_len, palm_w)
            if math.isnan(hand) or hand >= tip + gm.insertion_depth:
                continue
            trial = dataclasses.replace(grasp, u=rod.u, v=rod.v, yaw=yaw, width=width, height=tip)
            if not pads_hold(trial, hm, gm, cfg):
                continue
            best, best_cost = trial, cost
            break
    if best is None:
        return grasp
    # the grasp is the trial whose fingers, palm and pads were checked, its yaw in [0, pi)
    yaw = math.fmod(best.yaw, math.pi)
    if yaw < 0:
        yaw += math.pi
    pos = hm.grasp_to_world(best.u, best.v, best.height) if hm.knows_world else None
    return dataclasses.replace(
        best,
        yaw=yaw,
        position=None if pos is None else tuple(float(x) for x in pos),  # type: ignore[arg-type]
    )
