"""Part catalog: tangle-prone rigid parts described by a skeleton polyline and a tube radius.

Each part becomes one rigid MuJoCo body made of capsules along its skeleton
(or cuboids: ``CellConfig.collision``, :mod:`untwine.sim.part_geoms`).
Dimensions are real (5-10 cm across, 4-8 mm thick). Density defaults to steel
(7850 kg/m^3) rather than table 3.2's 1 g/cm^3: real U-bolts and hooks are
steel, and their weight is what the wrist force sensor must tell apart; the
cell's ``thesis`` physics (``--physics thesis``) gives every part 1 g/cm^3.
A part's smallest principal inertia is raised to ``world.MIN_INERTIA_RATIO``
of its largest when it is below (thin straight rods: see docs/benchmarks.md).

Shapes live in one registry with tags: ``seen`` shapes are for training,
``unseen`` ones are held apart for generalisation tests; ``planar`` /
``nonplanar`` say whether the skeleton lies in a plane. Users add parts with a
JSON file ``{"name", "skeleton": [[x, y, z], ...], "radius", "closed",
"density"?}``, accepted wherever a shape name is (``my_part.json:10``).

Wire harnesses (:mod:`untwine.sim.harness`) are the other part type: their
catalog names (``harness_74``...) and harness JSON files (a ``"trunk"``
field) are accepted here too, so every function below returns a
``PartModel``: a ``PartShape`` or a ``HarnessSpec``.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Iterable, Sequence
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from untwine.errors import UntwineError
from untwine.files import read_json_file
from untwine.sim.harness import (
    HarnessSpec,
    get_harness,
    harness_from_dict,
    is_harness_dict,
    is_harness_name,
)

STEEL_DENSITY = 7850.0
"""kg/m^3, the default part density."""

MIN_RADIUS, MAX_RADIUS = 0.0005, 0.02
MIN_EXTENT, MAX_EXTENT = 0.01, 0.20
MIN_DENSITY, MAX_DENSITY = 50.0, 25000.0
MAX_POINTS = 400


@dataclass(frozen=True)
class PartShape:
    """A tube of ``radius`` metres along the ``skeleton`` polyline (metres, part frame).

    ``closed`` joins the last point back to the first. The skeleton is
    re-centred on its length-weighted centroid when the shape is built.
    """

    name: str
    skeleton: np.ndarray
    radius: float
    closed: bool = False
    density: float = STEEL_DENSITY
    tags: frozenset[str] = field(default_factory=frozenset)

    def __post_init__(self) -> None:
        pts = np.asarray(self.skeleton, dtype=np.float64)
        pts = validate_skeleton(self.name, pts, float(self.radius), bool(self.closed))
        d = float(self.density)
        if not math.isfinite(d) or not (MIN_DENSITY <= d <= MAX_DENSITY):
            raise UntwineError(
                f"part {self.name!r}: density {d} kg/m^3 is absurd "
                f"(expected {MIN_DENSITY:g}..{MAX_DENSITY:g})"
            )
        seg = self._segments(pts, bool(self.closed))
        lengths = np.linalg.norm(seg[:, 1] - seg[:, 0], axis=1)
        centroid = (0.5 * (seg[:, 0] + seg[:, 1]) * lengths[:, None]).sum(0) / lengths.sum()
        object.__setattr__(self, "skeleton", (pts - centroid).astype(np.float32))
        object.__setattr__(self, "radius", float(self.radius))
        object.__setattr__(self, "density", d)
        object.__setattr__(self, "tags", frozenset(self.tags))

    @staticmethod
    def _segments(pts: np.ndarray, closed: bool) -> np.ndarray:
        a = pts[:-1]
        b = pts[1:]
        if closed:
            a = np.vstack([a, pts[-1:]])
            b = np.vstack([b, pts[:1]])
        return np.stack([a, b], axis=1)

    @property
    def segments(self) -> np.ndarray:
        """(S, 2, 3) float32 capsule end points in the part frame."""
        return self._segments(self.skeleton.astype(np.float64), self.closed).astype(np.float32)

    @property
    def length(self) -> float:
        s = self.segments
        return float(np.linalg.norm(s[:, 1] - s[:, 0], axis=1).sum())

    @property
    def extent(self) -> float:
        """Largest side of the skeleton's bounding box plus the tube diameter (metres)."""
        return float(np.ptp(self.skeleton, axis=0).max() + 2 * self.radius)

    @property
    def bounding_radius(self) -> float:
        return float(np.linalg.norm(self.skeleton, axis=1).max() + self.radius)

    @property
    def mass(self) -> float:
        """Mass of the tube (kg), without double-counting at the joints."""
        return self.density * math.pi * self.radius**2 * self.length

    @property
    def seen(self) -> bool:
        return "unseen" not in self.tags

    def to_dict(self) -> dict:
        return {
            "name": self.name,
            "skeleton": np.round(self.skeleton.astype(np.float64), 6).tolist(),
            "radius": self.radius,
            "closed": self.closed,
            "density": self.density,
        }


PartModel = PartShape | HarnessSpec
"""What a part of the cell is: a rigid shape or a wire harness."""


# ----------------------------------------------------------------- validation
def _seg_seg_distance(p1: np.ndarray, q1: np.ndarray, p2: np.ndarray, q2: np.ndarray) -> float:
    """Shortest distance between segments [p1, q1] and [p2, q2] (clamped closest points)."""
    d1, d2, r = q1 - p1, q2 - p2, p1 - p2
    a, e, f = float(d1 @ d1), float(d2 @ d2), float(d2 @ r)
    c, b = float(d1 @ r), float(d1 @ d2)
    denom = a * e - b * b
    s = min(max((b * f - c * e) / denom, 0.0), 1.0) if denom > 1e-18 else 0.0
    t = (b * s + f) / e
    if t < 0.0:
        t, s = 0.0, min(max(-c / a, 0.0), 1.0)
    elif t > 1.0:
        t, s = 1.0, min(max((b - c) / a, 0.0), 1.0)
    return float(np.linalg.norm(p1 + d1 * s - (p2 + d2 * t)))


def validate_skeleton(name: str, pts: np.ndarray, radius: float, closed: bool) -> np.ndarray:
    """Check a skeleton and radius; return the points, or raise a one-line UntwineError."""
    what = f"part {name!r}"
    if pts.ndim != 2 or pts.shape[1] != 3:
        raise UntwineError(f"{what}: skeleton must be a list of [x, y, z] points")
    if not np.all(np.isfinite(pts)):
        raise UntwineError(f"{what}: skeleton has non-finite coordinates")
    need = 3 if closed else 2
    if len(pts) < need:
        raise UntwineError(f"{what}: skeleton needs at least {need} points, got {len(pts)}")
    if len(pts) > MAX_POINTS:
        raise UntwineError(f"{what}: skeleton has {len(pts)} points (at most {MAX_POINTS})")
    if not math.isfinite(radius) or not (MIN_RADIUS <= radius <= MAX_RADIUS):
        raise UntwineError(
            f"{what}: radius {radius} m is absurd (expected {MIN_RADIUS}..{MAX_RADIUS} m; "
            "the file is in metres)"
        )
    seg = PartShape._segments(pts, closed)
    lengths = np.linalg.norm(seg[:, 1] - seg[:, 0], axis=1)
    if np.any(lengths < 1e-5):
        i = int(np.argmin(lengths))
        raise UntwineError(f"{what}: skeleton points {i} and {i + 1} coincide")
    extent = float(np.ptp(pts, axis=0).max() + 2 * radius)
    if not (MIN_EXTENT <= extent <= MAX_EXTENT):
        raise UntwineError(
            f"{what}: size {extent * 100:.1f} cm is absurd (expected "
            f"{MIN_EXTENT * 100:g}..{MAX_EXTENT * 100:g} cm across; the file is in metres)"
        )
    # self-intersection: two stretches of tube that are far apart along the
    # skeleton but closer than a diameter in space
    cum = np.concatenate([[0.0], np.cumsum(lengths)])
    total = float(cum[-1])
    n = len(seg)
    for i in range(n):
        for j in range(i + 2, n):
            # skeleton length between the nearer ends of the two segments
            gap = cum[j] - cum[i + 1]
            if closed:
                gap = min(gap, total - cum[j + 1] + cum[i])
            if gap <= math.pi * radius * 1.05:
                continue
            d = _seg_seg_distance(seg[i, 0], seg[i, 1], seg[j, 0], seg[j, 1])
            if d < 2.0 * radius * 0.98:
                raise UntwineError(
                    f"{what}: the tube intersects itself (segments {i} and {j} are "
                    f"{d * 1000:.1f} mm apart, less than the {2000 * radius:.1f} mm diameter)"
                )
    return pts


# ------------------------------------------------------------- shape builders
def _arc(cx: float, cy: float, r: float, a0: float, a1: float, step: float = 0.008) -> np.ndarray:
    n = max(2, int(math.ceil(abs(a1 - a0) * r / step)) + 1)
    a = np.linspace(a0, a1, n)
    return np.stack([cx + r * np.cos(a), cy + r * np.sin(a), np.zeros(n)], axis=1)


def _line(p: Sequence[float], q: Sequence[float], step: float = 0.015) -> np.ndarray:
    p_, q_ = np.asarray(p, float), np.asarray(q, float)
    n = max(2, int(math.ceil(np.linalg.norm(q_ - p_) / step)) + 1)
    return np.linspace(p_, q_, n)


def _join(*pieces: np.ndarray) -> np.ndarray:
    out = [pieces[0]]
    for p in pieces[1:]:
        skip = 1 if np.linalg.norm(p[0] - out[-1][-1]) < 1e-9 else 0
        out.append(p[skip:])
    return np.vstack(out)


def _u_bolt() -> tuple[np.ndarray, float, bool]:
    r = 0.02  # bend radius: legs 4 cm apart
    leg = 0.055
    a = _line((-r, leg, 0), (-r, 0, 0))
    b = _arc(0, 0, r, math.pi, 2 * math.pi)
    c = _line((r, 0, 0), (r, leg, 0))
    return _join(a, b, c), 0.003, False


def _s_hook() -> tuple[np.ndarray, float, bool]:
    r = 0.016
    # upper hook traversed clockwise into the centre, lower hook counter-clockwise out of it
    top = _arc(0, r, r, -math.pi / 2, math.pi * 1.1)[::-1]
    bottom = _arc(0, -r, r, math.pi / 2, math.pi / 2 + math.pi * 1.6)
    return _join(top, bottom), 0.0025, False


def _c_ring() -> tuple[np.ndarray, float, bool]:
    gap = math.radians(50)
    return _arc(0, 0, 0.028, gap / 2, 2 * math.pi - gap / 2), 0.003, False


def _square_ring() -> tuple[np.ndarray, float, bool]:
    h = 0.028
    g = 0.009  # half gap in the middle of the bottom side
    pts = _join(
        _line((g, -h, 0), (h, -h, 0)),
        _line((h, -h, 0), (h, h, 0)),
        _line((h, h, 0), (-h, h, 0)),
        _line((-h, h, 0), (-h, -h, 0)),
        _line((-h, -h, 0), (-g, -h, 0)),
    )
    return pts, 0.003, False


def _bent_hook() -> tuple[np.ndarray, float, bool]:
    # a shank along x, a hook curling up in the x-z plane, and a tip bent out along y
    shank = _line((-0.05, 0, 0), (0.02, 0, 0))
    a = np.linspace(-math.pi / 2, math.pi * 0.75, 14)
    rh = 0.018
    hook = np.stack([0.02 + rh * np.cos(a), np.zeros(len(a)), rh + rh * np.sin(a)], axis=1)
    tip_dir = np.array([-0.3, 1.0, 0.0]) / math.hypot(0.3, 1.0)
    tip = _line(hook[-1], hook[-1] + 0.025 * tip_dir, step=0.01)
    return _join(shank, hook, tip), 0.003, False


def _coil() -> tuple[np.ndarray, float, bool]:
    turns, r, pitch = 1.6, 0.025, 0.016
    n = 44
    a = np.linspace(0, 2 * math.pi * turns, n)
    pts = np.stack([r * np.cos(a), r * np.sin(a), pitch * a / (2 * math.pi)], axis=1)
    return pts, 0.0025, False


def _j_hook() -> tuple[np.ndarray, float, bool]:
    r = 0.016
    shank = _line((-r, 0.06, 0), (-r, 0, 0))
    hook = _arc(0, 0, r, math.pi, math.pi * 2.2)
    return _join(shank, hook), 0.003, False


def _zigzag() -> tuple[np.ndarray, float, bool]:
    pts = np.array(
        [[-0.04, 0.02, 0], [-0.02, -0.02, 0], [0.0, 0.02, 0], [0.02, -0.02, 0], [0.04, 0.02, 0]]
    )
    dense = _join(*[_line(pts[i], pts[i + 1], step=0.012) for i in range(len(pts) - 1)])
    return dense, 0.003, False


def _twisted_u() -> tuple[np.ndarray, float, bool]:
    pts, radius, _ = _u_bolt()
    # bend the two legs out of plane in opposite directions
    out = pts.copy()
    legs = np.clip(out[:, 1], 0, None)
    out[:, 2] = np.sign(out[:, 0]) * 0.5 * legs
    return out, radius, False


_BUILDERS: dict[str, tuple[Callable[[], tuple[np.ndarray, float, bool]], tuple[str, ...]]] = {
    "u_bolt": (_u_bolt, ("seen", "planar")),
    "s_hook": (_s_hook, ("seen", "planar")),
    "c_ring": (_c_ring, ("seen", "planar")),
    "square_ring": (_square_ring, ("seen", "planar")),
    "bent_hook": (_bent_hook, ("seen", "nonplanar")),
    "coil": (_coil, ("seen", "nonplanar")),
    "j_hook": (_j_hook, ("unseen", "planar")),
    "zigzag": (_zigzag, ("unseen", "planar")),
    "twisted_u": (_twisted_u, ("unseen", "nonplanar")),
}

_CACHE: dict[str, PartShape] = {}


def shape_names(tag: str | None = None) -> list[str]:
    """Catalog shape names, optionally only those carrying ``tag`` (seen, unseen, planar...)."""
    return [n for n, (_, tags) in _BUILDERS.items() if tag is None or tag in tags]


def get_shape(name: str) -> PartModel:
    """A catalog shape or harness by name, or a user part or harness from a ``.json`` file."""
    if name.endswith(".json"):
        return load_part_json(name)
    if is_harness_name(name):
        return get_harness(name)
    if name not in _BUILDERS:
        raise UntwineError(
            f"unknown part shape {name!r}; known: {', '.join(_BUILDERS)}, "
            "harness_74, harness_120, harness_45, harness_115 (or a .json file)"
        )
    if name not in _CACHE:
        build, tags = _BUILDERS[name]
        pts, radius, closed = build()
        _CACHE[name] = PartShape(name, pts, radius, closed, tags=frozenset(tags))
    return _CACHE[name]


MAX_PART_FILE = 1 << 20
"""Bytes of a part file at most (a skeleton of MAX_POINTS points takes a few kB)."""


def load_part_json(path: str | Path) -> PartModel:
    """A rigid part or a wire harness from its JSON file (a harness has a ``trunk``)."""
    p = Path(path)
    d = read_json_file(p, "part file", MAX_PART_FILE)
    if is_harness_dict(d):
        return harness_from_dict(d, source=str(p))
    return part_from_dict(d, source=str(p))


def part_from_dict(d: object, source: str = "part") -> PartShape:
    if not isinstance(d, dict):
        raise UntwineError(f"{source}: expected a JSON object with name, skeleton, radius")
    for key in ("skeleton", "radius"):
        if key not in d:
            raise UntwineError(f"{source}: missing field {key!r}")
    try:
        pts = np.asarray(d["skeleton"], dtype=np.float64)
        radius = float(d["radius"])
        density = float(d.get("density", STEEL_DENSITY))
    except (TypeError, ValueError, OverflowError):
        raise UntwineError(f"{source}: skeleton and radius must be numbers (metres)") from None
    name = str(d.get("name") or Path(source).stem)
    closed = d.get("closed", False)
    if not isinstance(closed, bool):
        raise UntwineError(f"{source}: 'closed' must be true or false")
    return PartShape(name, pts, radius, closed, density, tags=frozenset({"user"}))


def parse_part_spec(spec: str) -> tuple[PartModel, int]:
    """``"u_bolt:20"`` -> (shape, 20); ``"u_bolt"`` -> (shape, 1); ``"x.json:5"`` works too."""
    name, _, count_s = spec.rpartition(":") if ":" in spec else (spec, "", "1")
    if not name:
        raise UntwineError(f"bad part spec {spec!r}: expected NAME or NAME:COUNT")
    try:
        count = int(count_s)
    except ValueError:
        raise UntwineError(f"bad part spec {spec!r}: the count must be an integer") from None
    if not (0 <= count <= 200):
        raise UntwineError(f"bad part spec {spec!r}: count must be in 0..200")
    return get_shape(name), count


def expand_parts(parts: Iterable[object] | str) -> list[PartModel]:
    """Turn specs (``"u_bolt:20"``), shapes, or (shape, count) pairs into one shape per part."""
    if isinstance(parts, str | PartShape | HarnessSpec):
        parts = [parts]
    out: list[PartModel] = []
    for item in parts:
        if isinstance(item, PartShape | HarnessSpec):
            out.append(item)
        elif isinstance(item, str):
            shape, n = parse_part_spec(item)
            out.extend([shape] * n)
        elif isinstance(item, tuple) and len(item) == 2:
            shape = (
                item[0] if isinstance(item[0], PartShape | HarnessSpec) else get_shape(str(item[0]))
            )
            out.extend([shape] * int(item[1]))
        else:
            raise UntwineError(f"cannot read part {item!r}: use 'name:count' or a PartShape")
    return out


def resolve_shapes(text: str) -> list[str]:
    """A ``--shapes`` value: comma-separated catalog names or part files, ``seen`` or
    ``unseen`` for the catalog's groups; each is checked (clear errors), duplicates go."""
    out: list[str] = []
    for item in (s.strip() for s in text.split(",")):
        if not item:
            continue
        if item in ("seen", "unseen"):
            out.extend(shape_names(item))
            continue
        expand_parts([f"{item}:1"])  # validates names and part files, clear errors
        out.append(item)
    if not out:
        raise UntwineError("--shapes is empty")
    return list(dict.fromkeys(out))
