"""Wire harnesses: a trunk cable with branches, connectors at the free ends, junctions.

A harness is the second part type of the simulated cell, beside the rigid
parts of :mod:`untwine.sim.parts`. Each cable (the trunk and every branch) is
a MuJoCo 4 one-dimensional ``flexcomp``: a discrete elastic rod with bending
(``young``) and torsion (``shear``) stiffness, edge-length equality
constraints, one point-mass body per vertex and one twist hinge per edge. A
branch leaves the trunk at a small free *junction* body tied by ``connect``
constraints to the trunk vertices on either side and the branch's first two
vertices (a rigid Y); a *loop* rejoins the trunk at a second one. Every free
cable end carries a rigid *connector* box tied to the cable's last two vertices.

The rest shape: in top view the trunk bends with curvature ``curl`` (1/m),
and branches leave at ``BRANCH_ANGLE`` to the trunk, alternating sides,
curling like the trunk; out of that plane the trunk may climb ``rise``
metres per metre of cable (with ``curl`` a helix) and the branches climb or
fall from their junction, alternately. MuJoCo 4 keeps that shape
stress-free. With ``kink`` and ``kink_pitch`` (radians) every harness of a pile
is bent its own way, as real harnesses are once handled: along each cable a
correlated random turn (``kink``: its spread per edge) and slope out of the plane
(``kink_pitch``), the curl scaled and its sense drawn per harness
(:meth:`HarnessSpec.cables` with a ``variant``, the part's index in the cell).
The catalog's harnesses are planar and unkinked: coiled ones (rise 0.25) came up
alone from stacked piles as often, kinked ones (0.12 / 0.08 rad) as often too, and
in dumped piles FGE's top
grasp held nothing in 3 of 4 (docs/harness.md, "Dumped piles").

Users describe harnesses in JSON, accepted wherever a shape name is
(``my_harness.json:10``); a file is a harness when it has a ``"trunk"`` field::

    {"name": "h", "trunk": 0.74, "branches": [{"at": 0.25, "length": 0.18}],
     "radius": 0.005, "linear_density": 0.08, "young": 1.6e7, "shear": 1e7,
     "connectors": [[0.009, 0.02, 0.012]], "connector_mass": 0.006, "curl": 2.0}

``connectors`` lists half-sizes (metres) for the free ends in order (trunk
start, trunk end, then each branch's end); a shorter list repeats its last
entry. A branch with ``"to"`` (metres along the trunk) is a *loop*: its far end
rejoins the trunk at a second junction and has no connector.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from untwine.errors import UntwineError
from untwine.files import read_json_file

BRANCH_ANGLE = math.radians(60.0)
"""Angle between a branch's first edge and the trunk's tangent at the junction."""

MIN_RADIUS, MAX_RADIUS = 0.001, 0.015
MIN_SPACING_FACTOR = 2.4  # vertex spacing must exceed a diameter plus margin
MAX_TOTAL_LENGTH = 4.0
MAX_BRANCHES = 6
JUNCTION_MASS = 0.001  # kg, the rigid body at each branch's root (plus its cable stub)
CONNECTOR_GAP = 0.0015  # m between a connector's face and its cable's end vertex (plus a radius)
KINK_CORR = 0.8
"""Correlation of a kinked cable's random turn and slope from one edge to the next."""
KINK_CURL = (0.7, 1.0)
"""A kinked harness's curl is ``curl`` times a factor drawn from this range, either sense."""
MAX_KINK = 0.5  # rad
MAX_SLOPE = 0.8  # rad, steepest edge of a kinked cable (a connector's frame needs it not vertical)


@dataclass(frozen=True)
class Branch:
    """A branch leaving the trunk ``at`` metres from the trunk's start, ``length`` metres long.

    With ``to`` it is a *loop*: its far end joins the trunk again ``to`` metres from the
    trunk's start (a second junction) instead of ending in a connector."""

    at: float
    length: float
    to: float | None = None

    @property
    def is_loop(self) -> bool:
        return self.to is not None


@dataclass(frozen=True)
class HarnessSpec:
    """A wire harness (SI units). See the module docstring for the geometry."""

    name: str
    trunk: float
    branches: tuple[Branch, ...] = ()
    radius: float = 0.005
    linear_density: float = 0.08  # kg/m of cable
    young: float = 1.6e7  # Pa, bending
    shear: float = 1.0e7  # Pa, torsion
    damping: float = 0.005  # s, Rayleigh damping of the rod elasticity
    # m between rod vertices. 3 cm (2 cm before): 15 harness_74 have 2721 DOFs instead of
    # 3741; generating a pile took 31 instead of 47 CPU s with as many crossing and
    # interlocked pairs (docs/harness.md, Measured); 3 cm is 3 diameters of the 5 mm rod.
    spacing: float = 0.03
    connectors: tuple[tuple[float, float, float], ...] = ((0.009, 0.02, 0.012),)
    connector_mass: float = 0.006  # kg each
    curl: float = 2.0  # 1/m, rest curvature of the trunk
    rise: float = 0.0  # m out of the curl's plane per m of cable (0: planar)
    kink: float = 0.0  # rad, spread of each instance's random turn per edge (0: as drawn)
    kink_pitch: float = 0.0  # rad, spread of each instance's slope out of the plane
    cable_friction: float = 1.0
    connector_friction: float = 0.9
    twist_damping: float = 1e-3  # N m s/rad on every twist DOF
    twist_frictionloss: float = 1e-3  # N m on every twist DOF
    tags: frozenset[str] = field(default_factory=frozenset)

    def __post_init__(self) -> None:
        what = f"harness {self.name!r}"
        object.__setattr__(self, "branches", tuple(self.branches))
        object.__setattr__(
            self, "connectors", tuple(tuple(float(v) for v in c) for c in self.connectors)
        )
        object.__setattr__(self, "tags", frozenset(self.tags))
        nums = {
            "trunk": self.trunk,
            "radius": self.radius,
            "linear_density": self.linear_density,
            "young": self.young,
            "shear": self.shear,
            "damping": self.damping,
            "spacing": self.spacing,
            "connector_mass": self.connector_mass,
            "curl": self.curl,
            "rise": self.rise,
            "kink": self.kink,
            "kink_pitch": self.kink_pitch,
            "cable_friction": self.cable_friction,
            "connector_friction": self.connector_friction,
            "twist_damping": self.twist_damping,
            "twist_frictionloss": self.twist_frictionloss,
        }
        for key, v in nums.items():
            if not isinstance(v, int | float) or not math.isfinite(float(v)):
                raise UntwineError(f"{what}: {key} must be a finite number")
        if not MIN_RADIUS <= self.radius <= MAX_RADIUS:
            raise UntwineError(
                f"{what}: radius {self.radius} m is absurd (expected {MIN_RADIUS}..{MAX_RADIUS} m;"
                " the file is in metres)"
            )
        if not MIN_SPACING_FACTOR * self.radius <= self.spacing <= 0.1:
            raise UntwineError(
                f"{what}: vertex spacing {self.spacing} m must lie in "
                f"{MIN_SPACING_FACTOR * self.radius:.4f}..0.1 m (more than a diameter)"
            )
        if not 3 * self.spacing <= self.trunk <= MAX_TOTAL_LENGTH:
            raise UntwineError(
                f"{what}: trunk {self.trunk} m must lie in {3 * self.spacing:.2f}.."
                f"{MAX_TOTAL_LENGTH} m (the file is in metres)"
            )
        if len(self.branches) > MAX_BRANCHES:
            raise UntwineError(f"{what}: {len(self.branches)} branches (at most {MAX_BRANCHES})")
        for k, b in enumerate(self.branches):
            if not isinstance(b, Branch):
                raise UntwineError(f"{what}: branch {k} is not a Branch")
            if not 2 * self.spacing <= b.at <= self.trunk - 2 * self.spacing:
                raise UntwineError(
                    f"{what}: branch {k} at {b.at} m must leave the trunk at least "
                    f"{2 * self.spacing:g} m from its ends (trunk {self.trunk} m)"
                )
            if not 3 * self.spacing <= b.length <= MAX_TOTAL_LENGTH:
                raise UntwineError(
                    f"{what}: branch {k} length {b.length} m must be at least "
                    f"{3 * self.spacing:g} m"
                )
            if b.to is not None:
                if not isinstance(b.to, int | float) or not math.isfinite(float(b.to)):
                    raise UntwineError(f"{what}: loop {k}: 'to' must be a finite number")
                if not b.at + 3 * self.spacing <= b.to <= self.trunk - 2 * self.spacing:
                    raise UntwineError(
                        f"{what}: loop {k} must rejoin the trunk at least {3 * self.spacing:g} m "
                        f"after it leaves ({b.at} m) and {2 * self.spacing:g} m from its end"
                    )
                if b.length < 1.3 * (b.to - b.at) + 2 * self.spacing:
                    raise UntwineError(
                        f"{what}: loop {k} of {b.length} m is too short to span "
                        f"{b.to - b.at:.2f} m of trunk (at least "
                        f"{1.3 * (b.to - b.at) + 2 * self.spacing:.2f} m)"
                    )
        joints = sorted(
            self._junction_vertex(x)
            for b in self.branches
            for x in ((b.at,) if b.to is None else (b.at, b.to))
        )
        if any(j2 - j1 < 3 for j1, j2 in zip(joints, joints[1:], strict=False)):
            raise UntwineError(
                f"{what}: branches leave the trunk closer than {3 * self.spacing:g} m apart"
            )
        if self.total_length > MAX_TOTAL_LENGTH:
            raise UntwineError(f"{what}: {self.total_length:.2f} m of cable (at most 4 m)")
        if not 0.001 <= self.linear_density <= 1.0:
            raise UntwineError(f"{what}: linear_density {self.linear_density} kg/m is absurd")
        if not 1e5 <= self.young <= 1e11 or not 1e5 <= self.shear <= 1e11:
            raise UntwineError(f"{what}: young and shear must lie in 1e5..1e11 Pa")
        if not 0.0 <= self.damping <= 1.0:
            raise UntwineError(f"{what}: damping {self.damping} s must lie in 0..1")
        if not 0.0005 <= self.connector_mass <= 0.5:
            raise UntwineError(f"{what}: connector_mass {self.connector_mass} kg is absurd")
        if not self.connectors:
            raise UntwineError(f"{what}: give at least one connector size")
        for c in self.connectors:
            if len(c) != 3 or not all(0.002 <= v <= 0.05 for v in c):
                raise UntwineError(
                    f"{what}: connector half-sizes {list(c)} must be three numbers in 0.002..0.05 m"
                )
        if self.rise and self.n_loops:
            raise UntwineError(f"{what}: loops are planar; give rise 0 with loops")
        if not abs(self.rise) <= 1.0:
            raise UntwineError(f"{what}: rise {self.rise} m/m must lie in -1..1 (45 degrees)")
        if not (0.0 <= self.kink <= MAX_KINK and 0.0 <= self.kink_pitch <= MAX_KINK):
            raise UntwineError(f"{what}: kink and kink_pitch must lie in 0..{MAX_KINK} rad")
        if self.kinked and (self.rise or self.n_loops):
            raise UntwineError(f"{what}: a kinked harness has no rise and no loops")
        if not abs(self.curl) * self.spacing < 0.5:
            raise UntwineError(f"{what}: curl {self.curl} 1/m is too tight for the spacing")
        for key in ("cable_friction", "connector_friction"):
            if not 0.0 < float(nums[key]) <= 3.0:
                raise UntwineError(f"{what}: {key} must lie in 0..3")
        if not 0.0 <= self.twist_damping <= 1.0 or not 0.0 <= self.twist_frictionloss <= 1.0:
            raise UntwineError(f"{what}: twist damping and frictionloss must lie in 0..1")
        for c in self.cables():
            seg = np.linalg.norm(np.diff(c, axis=0), axis=1)
            if np.any(seg < 1e-4):
                raise UntwineError(f"{what}: rest shape has coinciding vertices")
        self._check_clearance()

    # ------------------------------------------------------------- geometry
    def _junction_vertex(self, at: float) -> int:
        return int(round(at / self.trunk * self._n_edges(self.trunk)))

    def _n_edges(self, length: float) -> int:
        return max(2, int(round(length / self.spacing)))

    @property
    def total_length(self) -> float:
        return float(self.trunk + sum(b.length for b in self.branches))

    @property
    def mass(self) -> float:
        """Cables, connectors and junction bodies (kg): the weight the wrist should read."""
        return (
            self.total_length * self.linear_density
            + self.n_connectors * self.connector_mass
            + (len(self.branches) + self.n_loops) * JUNCTION_MASS
        )

    @property
    def reach(self) -> float:
        """Longest path along the cables between two free ends, connectors included (m):
        how far below the grasp the harness can hang, wherever it is held."""
        # a loop hangs at most half its length below its middle on the trunk
        ends = [(0.0, 0.0), (self.trunk, 0.0)] + [
            (b.at, b.length) if b.to is None else (0.5 * (b.at + b.to), 0.5 * b.length)
            for b in self.branches
        ]
        longest = max(
            abs(a1 - a2) + l1 + l2 for k, (a1, l1) in enumerate(ends) for a2, l2 in ends[k + 1 :]
        )
        plug = max(2.0 * c[0] for c in self.connectors)
        return float(longest + 2.0 * plug + 2.0 * self.radius)

    # what the cell asks of every part model (rigid parts answer the same)
    closed = False

    @property
    def seen(self) -> bool:
        return "unseen" not in self.tags

    @property
    def bounding_radius(self) -> float:
        """Largest distance of a rest vertex from the rest centroid, plus the radius (m)."""
        pts = np.vstack(self.cables())
        return float(np.linalg.norm(pts - pts.mean(axis=0), axis=1).max() + self.radius)

    @property
    def n_connectors(self) -> int:
        """Connectors: one per free cable end (loops have none)."""
        return 2 + len(self.branches) - self.n_loops

    @property
    def n_loops(self) -> int:
        return sum(b.is_loop for b in self.branches)

    def loop_ends(self) -> list[tuple[int, int]]:
        """(branch index, trunk vertex) where each loop rejoins the trunk, in branch order."""
        return [
            (k, self._junction_vertex(b.to))
            for k, b in enumerate(self.branches)
            if b.to is not None
        ]

    def connector_size(self, k: int) -> tuple[float, float, float]:
        return self.connectors[min(k, len(self.connectors) - 1)]  # type: ignore[return-value]

    def junctions(self) -> list[int]:
        """Trunk vertex index where each branch leaves."""
        return [self._junction_vertex(b.at) for b in self.branches]

    @property
    def kinked(self) -> bool:
        """Whether each instance of this harness is bent its own way (``kink``, ``kink_pitch``)."""
        return self.kink > 0.0 or self.kink_pitch > 0.0

    def cables(self, variant: int | None = None) -> list[np.ndarray]:
        """Rest polylines (float64, harness frame, un-centred): the trunk, then each branch.

        ``variant`` (a kinked harness only; None: the shape as drawn): the instance, e.g. the
        part's index in the cell; each variant is its own seeded draw of bends whose cables
        keep clear of each other, the same every time."""
        if variant is None or not self.kinked:
            return self._cables(self.curl, None)
        rng = np.random.default_rng([0x6B1E, int(variant)])
        lo, hi = KINK_CURL
        for _ in range(200):
            curl = self.curl * float(rng.choice([-1.0, 1.0])) * float(rng.uniform(lo, hi))
            cables = self._cables(curl, np.random.default_rng(rng.integers(1 << 62)))
            if self._touching(cables, fine=True) is None and self._connectors_clear(cables):
                return cables
        raise UntwineError(
            f"harness {self.name!r}: no kinked shape of variant {variant} keeps its cables "
            "apart; reduce kink or kink_pitch"
        )

    def _cables(self, curl: float, rng: np.random.Generator | None) -> list[np.ndarray]:
        n = self._n_edges(self.trunk)
        k_xy = math.sqrt(1.0 + self.rise**2)  # the top view is shorter by this once climbed
        ds = self.trunk / n / k_xy
        bends = None if rng is None else (rng, self.kink, self.kink_pitch)
        trunk = _curve(np.zeros(3), 0.0, curl, ds, n, bends)
        out = [trunk]
        for k, b in enumerate(self.branches):
            j = self._junction_vertex(b.at)
            side = 1.0 if k % 2 == 0 else -1.0  # alternate sides of the trunk
            if b.is_loop:  # a loop bulges out of the trunk's curl
                side = -1.0 if self.curl >= 0 else 1.0
            t = trunk[min(j + 1, n)] - trunk[max(j - 1, 0)]
            h0 = math.atan2(t[1], t[0]) + side * BRANCH_ANGLE
            nb = self._n_edges(b.length)
            dsb = b.length / nb / k_xy
            start = trunk[j] + dsb * np.array([math.cos(h0), math.sin(h0), 0.0])
            if not b.is_loop:
                pts = _curve(start, h0, curl, dsb, nb - 1, bends)  # curling like the trunk
            else:  # an arc to the far junction, bulging to its side of the trunk
                je = self._junction_vertex(b.to)
                te = trunk[min(je + 1, n)] - trunk[max(je - 1, 0)]
                he = math.atan2(te[1], te[0]) + side * (math.pi - BRANCH_ANGLE)
                end = trunk[je, :2] + dsb * np.array([math.cos(he), math.sin(he)])
                pts = _arc(start[:2], end, dsb, nb - 2, side)
            out.append(pts)
        if self.rise:
            self._climb(out)
        return out

    def _climb(self, cables: list[np.ndarray]) -> None:
        """Lift the planar rest shape out of its plane (``rise``), in place: the trunk climbs
        by ``rise`` per metre of its top-view length (centred on its middle), branch k from
        its junction by ``rise`` per metre up (k even) or down (k odd). ``cables`` drew the
        top view shorter by ``sqrt(1 + rise^2)``, so the climbed edges keep the lengths."""
        trunk = cables[0]
        s = _arc_length(trunk)
        trunk[:, 2] = self.rise * (s - s[-1] / 2)
        for k, (b, j) in enumerate(zip(cables[1:], self.junctions(), strict=True)):
            sb = _arc_length(b) + float(np.linalg.norm(b[0, :2] - trunk[j, :2]))
            b[:, 2] = trunk[j, 2] + (1.0 if k % 2 == 0 else -1.0) * self.rise * sb

    def _check_clearance(self) -> None:
        """Cables at rest must not touch each other (or themselves) except at junctions."""
        pair = self._touching(self.cables())
        if pair is not None:
            raise UntwineError(
                f"harness {self.name!r}: at rest the cables touch (cable {pair[0]} and "
                f"{pair[1]}); move the branches or reduce curl"
            )

    def connector_ends(self, cables: list[np.ndarray]) -> list[tuple[int, int, int]]:
        """(cable, end vertex, the vertex before it) of each connector, in the order of
        ``connectors``: the trunk's start and end, then each branch's end that is no loop's."""
        ends = [(0, 0, 1), (0, len(cables[0]) - 1, len(cables[0]) - 2)]
        for k in range(1, len(cables)):
            if not self.branches[k - 1].is_loop:  # a loop's far end is a junction
                n = len(cables[k])
                ends.append((k, n - 1, n - 2))
        return ends

    def connector_offset(self, e: int) -> float:
        """How far connector ``e``'s centre lies past its cable's end vertex along the cable (m)."""
        return self.connector_size(e)[0] + self.radius + CONNECTOR_GAP

    def _connectors_clear(self, cables: list[np.ndarray]) -> bool:
        """Whether every connector box (taken as its bounding sphere, where the model puts it)
        keeps clear of the other cables (its own cable's last edges aside) and connectors."""
        sub = 5
        near = 3 * sub  # samples of its own cable's last three edges
        dense = [_densify(c, sub) for c in cables]
        spheres = []
        for e, (k, v, w) in enumerate(self.connector_ends(cables)):
            t = cables[k][v] - cables[k][w]
            t = t / np.linalg.norm(t)
            centre = cables[k][v] + self.connector_offset(e) * t
            rad = float(np.linalg.norm(self.connector_size(e)))
            for kb, pts in enumerate(dense):
                if kb == k:
                    pts = pts[:-near] if v > 0 else pts[near:]
                if len(pts) and np.min(np.linalg.norm(pts - centre, axis=1)) < rad + self.radius:
                    return False
            spheres.append((centre, rad))
        return all(
            np.linalg.norm(c1 - c2) > r1 + r2
            for n, (c1, r1) in enumerate(spheres)
            for c2, r2 in spheres[n + 1 :]
        )

    def _touching(self, cables: list[np.ndarray], fine: bool = False) -> tuple[int, int] | None:
        """The first two cables (or one cable twice) that come within 2.2 radii of each other
        at rest away from the junctions, or None. ``fine``: the edges are sampled every
        fifth of an edge (a kinked harness: its edges cross at any height), not the
        vertices alone."""
        sub = 5 if fine else 1
        dense = [_densify(c, sub) for c in cables]
        indexed = list(enumerate(dense))
        for ka, a in indexed:
            for kb, b in indexed:
                if kb < ka:
                    continue
                d = np.linalg.norm(a[:, None, :] - b[None, :, :], axis=2)
                if ka == kb:
                    i, j = np.triu_indices(len(a), k=3 * sub)
                    close = d[i, j] < 2.2 * self.radius
                else:
                    close_m = d < 2.2 * self.radius
                    if ka == 0 and kb > 0:  # the branch's root is near its junction
                        jv = self.junctions()[kb - 1]
                        close_m[max(jv - 2, 0) * sub : (jv + 3) * sub, : 2 * sub] = False
                        if self.branches[kb - 1].is_loop:  # and a loop's end
                            je = self._junction_vertex(float(self.branches[kb - 1].to))
                            close_m[max(je - 2, 0) * sub : (je + 3) * sub, -2 * sub :] = False
                    close = close_m.ravel()
                if np.any(close):
                    return ka, kb
        return None

    def to_dict(self) -> dict:
        return {
            "name": self.name,
            "trunk": self.trunk,
            "branches": [
                {"at": b.at, "length": b.length} | ({} if b.to is None else {"to": b.to})
                for b in self.branches
            ],
            "radius": self.radius,
            "linear_density": self.linear_density,
            "young": self.young,
            "shear": self.shear,
            "damping": self.damping,
            "spacing": self.spacing,
            "connectors": [list(c) for c in self.connectors],
            "connector_mass": self.connector_mass,
            "curl": self.curl,
            "rise": self.rise,
            "kink": self.kink,
            "kink_pitch": self.kink_pitch,
            "cable_friction": self.cable_friction,
            "connector_friction": self.connector_friction,
            "twist_damping": self.twist_damping,
            "twist_frictionloss": self.twist_frictionloss,
        }


def _curve(
    start: np.ndarray,
    heading: float,
    curl: float,
    ds: float,
    n: int,
    bends: tuple[np.random.Generator, float, float] | None = None,
) -> np.ndarray:
    """n + 1 points from ``start`` (x, y, z) with edges of ``ds`` turning by ``curl * ds``,
    level; with ``bends`` (rng, turn spread, slope spread) each edge also turns and slopes
    by a random amount correlated along the cable (``KINK_CORR``), its length still ``ds``."""
    pts = [np.asarray(start, dtype=np.float64)]
    h, turn, slope = heading, 0.0, 0.0
    keep = math.sqrt(1.0 - KINK_CORR**2)
    for _ in range(n):
        c = math.cos(slope)
        pts.append(pts[-1] + ds * np.array([math.cos(h) * c, math.sin(h) * c, math.sin(slope)]))
        h += curl * ds
        if bends is not None:
            rng, spread, pitch = bends
            turn = KINK_CORR * turn + keep * float(rng.normal(0.0, spread))
            slope = KINK_CORR * slope + keep * float(rng.normal(0.0, pitch))
            slope = min(max(slope, -MAX_SLOPE), MAX_SLOPE)
            h += turn
    return np.array(pts)


def _densify(p: np.ndarray, sub: int) -> np.ndarray:
    """The polyline with ``sub`` evenly spaced samples per edge (its vertices among them)."""
    if sub <= 1:
        return p
    t = np.arange(sub)[None, :, None] / sub
    mid = p[:-1, None, :] + t * (p[1:, None, :] - p[:-1, None, :])
    return np.vstack([mid.reshape(-1, 3), p[-1:]])


def _arc(start: np.ndarray, end: np.ndarray, ds: float, n: int, side: float) -> np.ndarray:
    """n + 1 points (z = 0) on a circular arc from ``start`` to ``end`` whose n chords are
    ``ds`` long, bulging to the left of ``end - start`` (``side`` +1) or to its right (-1)."""
    d = np.asarray(end, np.float64) - np.asarray(start, np.float64)
    c = float(np.linalg.norm(d))
    if not 1e-9 < c < n * ds:
        raise UntwineError(f"a loop of {n} edges of {ds:.3f} m cannot span {c:.3f} m")
    lo, hi = 1e-9, math.pi - 1e-9  # half the arc's angle: sin(phi) / sin(phi / n) = c / ds
    for _ in range(100):
        mid = 0.5 * (lo + hi)
        if math.sin(mid) / math.sin(mid / n) > c / ds:
            lo = mid
        else:
            hi = mid
    phi = 0.5 * (lo + hi)
    r = c / (2.0 * math.sin(phi))
    u = d / c
    nrm = side * np.array([-u[1], u[0]])  # towards the bulge
    centre = np.asarray(start) + 0.5 * d - nrm * r * math.cos(phi)
    a0 = math.atan2(*(np.asarray(start) - centre)[::-1])
    ang = a0 - side * 2.0 * phi * np.linspace(0.0, 1.0, n + 1)
    xy = centre + r * np.column_stack([np.cos(ang), np.sin(ang)])
    return np.column_stack([xy, np.zeros(len(xy))])


def _arc_length(p: np.ndarray) -> np.ndarray:
    """Top-view distance along a polyline from its first point, per point."""
    return np.concatenate([[0.0], np.cumsum(np.linalg.norm(np.diff(p[:, :2], axis=0), axis=1))])


# ------------------------------------------------------------------ catalog
# Half-sizes (m) along the cable, across it, up: every connector stands across its cable's
# end like the bar of a T, as a plug with its pins in a row does. Laid in line with the
# cable (the same boxes turned, "bullets", until the fourteenth session) they slipped
# through a tangle's gaps: a direct lift came up alone from 60 % of 20 piles, with T-ends
# from 35 % (docs/harness.md, "Kinks, dense bins and T-shaped connectors").
_BIG = (0.010, 0.022, 0.013)  # trunk-end connectors
_SMALL = (0.007, 0.014, 0.009)  # branch-end connectors
_CATALOG: dict[str, dict] = {
    # chapter 4's 74 cm harness (seen): two branches
    "harness_74": dict(
        trunk=0.74,
        branches=(Branch(0.24, 0.18), Branch(0.50, 0.14)),
        connectors=(_BIG, (0.008, 0.018, 0.011), _SMALL),
        curl=7.0,
        tags=("seen",),
    ),
    # chapter 5's long harness: three branches
    "harness_120": dict(
        trunk=1.20,
        branches=(Branch(0.30, 0.25), Branch(0.62, 0.20), Branch(0.92, 0.30)),
        connectors=(_BIG, _BIG, _SMALL, (0.006, 0.012, 0.008), _SMALL),
        curl=4.5,
        tags=("seen",),
    ),
    # table 4.5's unseen short (45 cm) and long (115 cm) harnesses
    "harness_45": dict(
        trunk=0.45,
        branches=(Branch(0.20, 0.12),),
        connectors=((0.008, 0.016, 0.010), (0.008, 0.016, 0.010), _SMALL),
        curl=6.0,
        tags=("unseen",),
    ),
    "harness_115": dict(
        trunk=1.15,
        branches=(Branch(0.34, 0.28), Branch(0.80, 0.22)),
        connectors=(_BIG, (0.012, 0.025, 0.015), _SMALL, _SMALL),
        curl=4.5,
        tags=("unseen",),
    ),
}
_CACHE: dict[str, HarnessSpec] = {}


def harness_names(tag: str | None = None) -> list[str]:
    return [n for n, d in _CATALOG.items() if tag is None or tag in d["tags"]]


def is_harness_name(name: str) -> bool:
    return name in _CATALOG


def get_harness(name: str) -> HarnessSpec:
    if name not in _CATALOG:
        raise UntwineError(f"unknown harness {name!r}; known: {', '.join(_CATALOG)}")
    if name not in _CACHE:
        kw = dict(_CATALOG[name])
        kw["tags"] = frozenset(kw["tags"])
        _CACHE[name] = HarnessSpec(name=name, **kw)
    return _CACHE[name]


def is_harness_dict(d: object) -> bool:
    return isinstance(d, dict) and "trunk" in d


def load_harness_json(path: str | Path) -> HarnessSpec:
    return harness_from_dict(read_json_file(path, "harness file"), source=str(path))


_FLOAT_FIELDS = (
    "radius",
    "linear_density",
    "young",
    "shear",
    "damping",
    "spacing",
    "connector_mass",
    "curl",
    "rise",
    "kink",
    "kink_pitch",
    "cable_friction",
    "connector_friction",
    "twist_damping",
    "twist_frictionloss",
)


def harness_from_dict(d: object, source: str = "harness") -> HarnessSpec:
    """A :class:`HarnessSpec` from a JSON object; bad input raises a one-line UntwineError."""
    if not isinstance(d, dict) or "trunk" not in d:
        raise UntwineError(f"{source}: expected a JSON object with at least 'trunk'")
    known = {"name", "trunk", "branches", "connectors", *_FLOAT_FIELDS}
    unknown = sorted(set(d) - known)
    if unknown:
        raise UntwineError(f"{source}: unknown field {unknown[0]!r}; known: {', '.join(known)}")
    kw: dict = {}
    try:
        kw["trunk"] = float(d["trunk"])
        for key in _FLOAT_FIELDS:
            if key in d:
                kw[key] = float(d[key])
    except (TypeError, ValueError, OverflowError):
        raise UntwineError(f"{source}: trunk and the other sizes must be numbers (SI)") from None
    branches = d.get("branches", [])
    if not isinstance(branches, list):
        raise UntwineError(f"{source}: 'branches' must be a list of {{'at', 'length'}}")
    out = []
    for k, b in enumerate(branches):
        if not isinstance(b, dict) or not {"at", "length"} <= set(b) <= {"at", "length", "to"}:
            raise UntwineError(
                f"{source}: branch {k} must be {{'at': m, 'length': m}} (and 'to': m for a loop)"
            )
        try:
            to = None if b.get("to") is None else float(b["to"])
            out.append(Branch(float(b["at"]), float(b["length"]), to))
        except (TypeError, ValueError, OverflowError):
            raise UntwineError(f"{source}: branch {k}: 'at' and 'length' must be numbers") from None
    kw["branches"] = tuple(out)
    if "connectors" in d:
        conns = d["connectors"]
        try:
            kw["connectors"] = tuple(tuple(float(v) for v in c) for c in conns)
        except (TypeError, ValueError, OverflowError):
            raise UntwineError(
                f"{source}: 'connectors' must be a list of [hx, hy, hz] half-sizes (m)"
            ) from None
    name = str(d.get("name") or Path(source).stem)
    return HarnessSpec(name=name, tags=frozenset({"user"}), **kw)
