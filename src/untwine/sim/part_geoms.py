"""The collision geoms of a rigid part: capsules along its skeleton, or cuboids.

``capsule`` (the default) puts one capsule of the tube's radius on every
skeleton segment. ``cuboid`` is the thesis's approximation (3.4.3, fig. 3.9:
each part a set of rigid cuboids): one box per segment, square cross-section
of the rod's diameter, its faces turned so that a planar part lies on a
face. At a bend both boxes reach to the outer corner (the mitre length
``r tan(theta / 2)``, at most ``r``), so a bent rod has no notch on its outer
side; an open end reaches ``r`` past its skeleton point, as a capsule's cap
does, so both models have the same extent.

Mass: density times the volume of the tube along the skeleton, joints
counted once: ``pi r^2 L`` for capsules, ``(2 r)^2 L`` for cuboids.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from untwine.errors import UntwineError
from untwine.sim.parts import PartShape

COLLISIONS = ("capsule", "cuboid")
"""Names of the part collision models (``CellConfig.collision``)."""


def check_collision(name: str) -> str:
    if name not in COLLISIONS:
        raise UntwineError(f"unknown collision model {name!r}; known: {', '.join(COLLISIONS)}")
    return name


def cross_section(radius: float, collision: str) -> float:
    """Area (m^2) of the rod's cross-section in a collision model."""
    check_collision(collision)
    return math.pi * radius**2 if collision == "capsule" else (2.0 * radius) ** 2


def part_volume(shape: PartShape, collision: str = "capsule") -> float:
    """Volume (m^3) of the part's tube, joints counted once (the mass divided by density)."""
    return cross_section(shape.radius, collision) * shape.length


@dataclass(frozen=True)
class SegmentBox:
    """One cuboid of a part: centre, rotation (columns: box x, y, z axes), half sizes."""

    center: np.ndarray
    rotation: np.ndarray
    half: np.ndarray
    length: float
    """Skeleton length the box stands for (its mass share), without the extensions."""

    @property
    def quat(self) -> np.ndarray:
        """(w, x, y, z) of ``rotation``."""
        import mujoco

        q = np.zeros(4)
        mujoco.mju_mat2Quat(q, np.ascontiguousarray(self.rotation, dtype=np.float64).ravel())
        return q


def _part_normal(pts: np.ndarray) -> np.ndarray:
    """The direction in which the skeleton spreads least (a planar part's normal)."""
    c = pts - pts.mean(axis=0)
    _, _, vt = np.linalg.svd(c, full_matrices=False)
    if vt.shape[0] < 3:  # two points: any direction across the rod
        d = c[-1] - c[0]
        helper = np.eye(3)[int(np.argmin(np.abs(d)))]
        n = np.cross(d, helper)
        return n / np.linalg.norm(n)
    return vt[2]


def segment_boxes(shape: PartShape) -> list[SegmentBox]:
    """The cuboids of ``shape`` in its part frame, one per skeleton segment."""
    seg = shape.segments.astype(np.float64)
    r = float(shape.radius)
    a, b = seg[:, 0], seg[:, 1]
    lengths = np.linalg.norm(b - a, axis=1)
    dirs = (b - a) / lengths[:, None]
    n = len(seg)
    # mitre extension at both ends of every segment
    ext_start = np.full(n, r)
    ext_end = np.full(n, r)
    joints = range(n) if shape.closed else range(1, n)
    for j in joints:  # joint between segment j - 1 and j
        i = (j - 1) % n
        cos_t = float(np.clip(dirs[i] @ dirs[j], -1.0, 1.0))
        theta = math.acos(cos_t)
        e = min(r * math.tan(0.5 * theta), r) if theta < math.pi - 1e-6 else r
        ext_end[i] = e
        ext_start[j] = e
    normal = _part_normal(shape.skeleton.astype(np.float64))
    out = []
    for k in range(n):
        z = dirs[k]
        x = normal - (normal @ z) * z
        if np.linalg.norm(x) < 1e-6:  # the segment runs along the normal
            helper = np.eye(3)[int(np.argmin(np.abs(z)))]
            x = np.cross(z, helper)
        x /= np.linalg.norm(x)
        y = np.cross(z, x)
        p0 = a[k] - ext_start[k] * z
        p1 = b[k] + ext_end[k] * z
        out.append(
            SegmentBox(
                center=0.5 * (p0 + p1),
                rotation=np.stack([x, y, z], axis=1),
                half=np.array([r, r, 0.5 * float(np.linalg.norm(p1 - p0))]),
                length=float(lengths[k]),
            )
        )
    return out
