"""Scene generation: random collision-free poses for the parts of a ``SimCell``.

``drop_parts`` fills the main bin for a reset (lowest free layer first),
``return_parts`` drops chosen parts back into it from above the pile, and
``reshuffle_harnesses`` puts harnesses back onto a pile and tumbles it. All
draw from the cell's seeded generator, so a seed fixes the scene.
"""

from __future__ import annotations

import contextlib
import math
from collections.abc import Iterable, Iterator, Sequence
from typing import TYPE_CHECKING

import mujoco
import numpy as np

from untwine.errors import UntwineError
from untwine.sim.harness_model import HarnessIndex, pose_harness, vertex_positions
from untwine.sim.world import CONES

if TYPE_CHECKING:
    from untwine.sim.cell import SimCell

TUMBLE_TIME = 3.0
"""s of tumbling after the drop (1 rev/s, Raymer & Smith's rate)."""
TUMBLE_RATE = 1.0  # rev/s


def uniform_quat(rng: np.random.Generator) -> np.ndarray:
    """A rotation drawn uniformly at random (unit quaternion)."""
    u1, u2, u3 = rng.random(3)
    a, b = math.sqrt(1 - u1), math.sqrt(u1)
    return np.array(
        [
            a * math.sin(2 * math.pi * u2),
            a * math.cos(2 * math.pi * u2),
            b * math.sin(2 * math.pi * u3),
            b * math.cos(2 * math.pi * u3),
        ]
    )


def set_part_pose(
    cell: SimCell, i: int, pos: Sequence[float], quat: Sequence[float] = (1, 0, 0, 0)
) -> None:
    """Pose part ``i`` at ``pos`` with orientation ``quat`` (normalised), at rest.

    A harness takes its rest shape, rotated by ``quat`` about its vertex centroid."""
    assert cell.data is not None and cell.idx is not None
    if i in cell.idx.harnesses:
        R = np.zeros(9)
        q = np.asarray(quat, dtype=np.float64)
        mujoco.mju_quat2Mat(R, q / np.linalg.norm(q))
        pose_harness(cell.model, cell.data, cell.idx.harnesses[i], np.asarray(pos), R.reshape(3, 3))
        return
    a = cell.idx.part_qpos[i]
    cell.data.qpos[a : a + 3] = pos
    q = np.asarray(quat, dtype=np.float64)
    cell.data.qpos[a + 3 : a + 7] = q / np.linalg.norm(q)
    b = cell.idx.part_dofs[i]
    cell.data.qvel[b : b + 6] = 0.0


def rest_harness_on_floor(
    cell: SimCell,
    i: int,
    xy: Sequence[float] = (0.0, 0.0),
    quat: Sequence[float] = (1, 0, 0, 0),
    clearance: float = 0.003,
) -> None:
    """Pose harness ``i`` in its rest shape (rotated by ``quat``) over ``xy``, its lowest
    point (a cable's surface or a connector's corner) ``clearance`` m above the bins' floor
    (z = 0). A harness that climbs out of its plane (``rise``) is as tall as it climbs."""
    m, d, idx = cell.model, cell.data, cell.idx
    assert m is not None and d is not None and idx is not None
    hi = idx.harnesses[i]
    set_part_pose(cell, i, (xy[0], xy[1], 1.0), quat)
    mujoco.mj_kinematics(m, d)
    low = min(float(d.xpos[b, 2]) for c in hi.cable_bodies for b in c) - hi.spec.radius
    for b in hi.rigid_bodies:
        for g in range(int(m.body_geomadr[b]), int(m.body_geomadr[b] + m.body_geomnum[b])):
            if m.geom_type[g] == mujoco.mjtGeom.mjGEOM_BOX:
                R = d.geom_xmat[g].reshape(3, 3)
                low = min(low, float(d.geom_xpos[g, 2] - np.abs(R[2]) @ m.geom_size[g]))
    set_part_pose(cell, i, (xy[0], xy[1], 1.0 - low + clearance), quat)  # bin floors: z = 0


def park_far(cell: SimCell, i: int) -> None:
    """Put part ``i`` far outside the cell, out of the way of the others."""
    assert cell.idx is not None
    if i in cell.idx.harnesses:  # where it was built, a harness's own spot
        set_part_pose(cell, i, cell.idx.harnesses[i].centre)
        return
    set_part_pose(cell, i, (5.0 + 0.3 * i, 5.0, 1.0))


def part_collides(cell: SimCell, i: int) -> bool:
    """Whether part ``i`` touches (or is within 1 mm of) anything in its current pose."""
    m, d, idx = cell.model, cell.data, cell.idx
    assert m is not None and d is not None and idx is not None
    if idx.harnesses:  # flex vertices and their bounding boxes come from the position stage
        mujoco.mj_fwdPosition(m, d)
    else:
        mujoco.mj_kinematics(m, d)
        mujoco.mj_collision(m, d)
    if d.ncon == 0:
        return False
    parts = idx.contact_parts(d.contact.geom[: d.ncon], d.contact.flex[: d.ncon])
    dist = d.contact.dist[: d.ncon]
    mine = (parts[:, 0] == i) | (parts[:, 1] == i)
    return bool(np.any(mine & (dist < 0.001)))


def place_part(
    cell: SimCell, rng: np.random.Generator, i: int, level: float, bin: str = "main"
) -> float:
    """Pose part ``i`` at random, collision-free, above ``bin`` from height ``level`` up.

    Returns the height it was placed at (it rises 15 mm every 25 failed tries).
    """
    b = cell.cfg.bin(bin)
    shape = cell.shapes[i]
    r = shape.bounding_radius
    hx = max(0.5 * b.inner[0] - r - 0.003, 0.0)
    hy = max(0.5 * b.inner[1] - r - 0.003, 0.0)
    z = max(level, r + 0.002)
    for attempt in range(400):
        pos = (b.center[0] + rng.uniform(-hx, hx), b.center[1] + rng.uniform(-hy, hy), z)
        set_part_pose(cell, i, pos, uniform_quat(rng))
        if not part_collides(cell, i):
            return z
        if attempt % 25 == 24:
            z += 0.015
    raise UntwineError(f"could not place part {i} ({shape.name}) without collisions")


def drop_parts(cell: SimCell, rng: np.random.Generator) -> None:
    """Random collision-free poses above the main bin, lowest free layer first (harnesses:
    ``drop_harnesses``)."""
    assert cell.idx is not None
    if cell.idx.harnesses:
        drop_harnesses(cell, rng)
        return
    for i in range(cell.n_parts):  # park everything far away first
        park_far(cell, i)
    level = 0.0
    for i in range(cell.n_parts):
        z = place_part(cell, rng, i, level)
        level = max(level, z - 0.03)


def tumble(cell: SimCell, duration: float, rate: float = TUMBLE_RATE) -> None:
    """Tumble the main bin with a lid on: gravity turns about the bin's x axis at ``rate``
    rev/s for ``duration`` s (the bin's own frame, without the fictitious forces), then
    points down again and the pile settles. Sleeping is off meanwhile."""
    m, d, idx = cell.model, cell.data, cell.idx
    assert m is not None and d is not None and idx is not None
    lid_body = int(mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_BODY, "bin_main_lid"))
    if lid_body < 0:
        raise UntwineError("this cell's main bin has no lid to tumble with")
    lid = int(m.body_mocapid[lid_body])
    g = float(np.linalg.norm(m.opt.gravity))
    flags = int(m.opt.enableflags)
    parked = d.mocap_pos[lid].copy()
    m.opt.enableflags = flags & ~int(mujoco.mjtEnableBit.mjENBL_SLEEP)
    try:
        _close_lid(cell, lid)
        n = int(round(duration / m.opt.timestep))
        t0 = d.time
        for _ in range(n):
            a = 2 * math.pi * rate * (d.time - t0)
            m.opt.gravity[:] = (0.0, g * math.sin(a), -g * math.cos(a))
            cell.step(1)
    finally:
        m.opt.gravity[:] = (0.0, 0.0, -g)
        m.opt.enableflags = flags
        d.mocap_pos[lid] = parked
    cell.settle(cell.cfg.settle_time)


LID_SPEED = 0.2
"""m/s at which the lid comes down onto the rim before a tumble."""


def _close_lid(cell: SimCell, lid: int) -> None:
    """Lower the main bin's lid (mocap ``lid``) from just above the highest part over the
    bin onto the rim at ``LID_SPEED``, pressing down what stands above the rim (a full
    bin's top harness, a harness draped over a wall) instead of appearing inside it, which
    threw such a harness out of the cell."""
    m, d, idx = cell.model, cell.data, cell.idx
    assert m is not None and d is not None and idx is not None
    b = cell.cfg.bin("main")
    rim = b.inner[2] + b.wall / 2
    half = 0.5 * np.asarray(b.inner[:2]) + b.wall
    centre = np.asarray(b.center)
    top = 0.0  # the highest surface over the bin: cable vertices plus their radius, and
    for h in idx.harnesses.values():  # the connectors' and junctions' geoms
        v = np.vstack(vertex_positions(d, h))
        over = np.all(np.abs(v[:, :2] - centre) <= half, axis=1)
        if np.any(over):
            top = max(top, float(v[over, 2].max()) + h.spec.radius)
        for g in np.flatnonzero(np.isin(m.geom_bodyid, h.rigid_bodies)):
            if np.all(np.abs(d.geom_xpos[g, :2] - centre) <= half):
                top = max(top, float(d.geom_xpos[g, 2]) + _half_height(m, d, int(g)))
    z = max(rim, top + b.wall / 2 + 0.002)  # the lid's underside 2 mm above that
    step = LID_SPEED * m.opt.timestep
    while True:
        d.mocap_pos[lid] = (b.center[0], b.center[1], z)
        if z <= rim:
            break
        cell.step(1)
        z = max(rim, z - step)


def _half_height(m: mujoco.MjModel, d: mujoco.MjData, g: int) -> float:
    """How far geom ``g`` reaches above its centre: a box's exact vertical half extent in
    its current orientation, any other geom's bounding sphere."""
    if m.geom_type[g] == mujoco.mjtGeom.mjGEOM_BOX:
        return float(np.abs(d.geom_xmat[g].reshape(3, 3)[2]) @ m.geom_size[g])
    return float(m.geom_rbound[g])


def return_parts(
    cell: SimCell, rng: np.random.Generator, indices: Sequence[int], settle_time: float
) -> float:
    """Drop parts ``indices`` back into the main bin from collision-free poses, then settle.

    The replenish task calls this after every attempt so that every attempt faces a
    full bin. Parts are placed above the pile (from 12 cm up, or higher where the pile
    is in the way) in the order given; returns the simulated settling time.
    """
    if cell.model is None or cell.data is None:
        raise UntwineError("the cell is empty: call reset(parts, seed) first")
    for i in indices:
        if not 0 <= i < cell.n_parts:
            raise UntwineError(f"no part {i}: the cell holds {cell.n_parts}")
        park_far(cell, i)  # out of the way while placing
    for i in indices:
        place_part(cell, rng, i, 0.12)
    return cell.settle(settle_time)


# ------------------------------------------------------------------ harness piles


def _tilted_rotation(rng: np.random.Generator, tilt: float) -> np.ndarray:
    """A random yaw, then a tilt of up to ``tilt`` rad about a random horizontal axis."""
    yaw = rng.uniform(-math.pi, math.pi)
    a = rng.uniform(-math.pi, math.pi)
    t = rng.uniform(-tilt, tilt)
    q_yaw = np.array([math.cos(yaw / 2), 0.0, 0.0, math.sin(yaw / 2)])
    q_tilt = np.array(
        [math.cos(t / 2), math.cos(a) * math.sin(t / 2), math.sin(a) * math.sin(t / 2), 0.0]
    )
    q = np.zeros(4)
    mujoco.mju_mulQuat(q, q_tilt, q_yaw)
    return q


def _harness_spot(
    cell: SimCell, i: int, quat: np.ndarray, z: float, rng: np.random.Generator
) -> tuple[float, float, float] | None:
    """A centroid position at height ``z`` where harness ``i`` turned by ``quat`` lies
    within the main bin's walls (3 cm kept around the connectors' centres), or None where it cannot.
    Above the rim any spot over the bin will do (the harness drapes when it falls)."""
    assert cell.idx is not None
    b = cell.cfg.bin("main")
    h = cell.idx.harnesses[i]
    R = np.zeros(9)
    mujoco.mju_quat2Mat(R, quat)
    pts = np.vstack([h.rest_vert, h.rest_rigid_pos]) - h.centre
    rot = pts @ R.reshape(3, 3).T
    xy = rot[:, :2]
    z = max(z, 0.03 - float(rot[:, 2].min()))
    lo = np.array(b.center) - 0.5 * np.array(b.inner[:2]) + 0.03 - xy.min(axis=0)
    hi = np.array(b.center) + 0.5 * np.array(b.inner[:2]) - 0.03 - xy.max(axis=0)
    if z > b.inner[2]:
        lo, hi = np.minimum(lo, b.center), np.maximum(hi, b.center)
    if np.any(lo > hi):
        return None
    x, y = rng.uniform(lo, hi)
    return float(x), float(y), z


@contextlib.contextmanager
def pile_physics(cell: SimCell) -> Iterator[None]:
    """The friction cone a harness pile is generated with (``PhysicsSpec.pile_cone``),
    then the cell's own again."""
    m = cell.model
    assert m is not None
    ph = cell.cfg.physics
    cone = int(m.opt.cone)
    if ph.pile_cone is not None:
        m.opt.cone = CONES[ph.pile_cone]
    try:
        yield
    finally:
        m.opt.cone = cone


def drop_harnesses(
    cell: SimCell, rng: np.random.Generator, tumble_time: float = TUMBLE_TIME
) -> None:
    """A harness pile: every harness posed at random (yaw, tilt up to 0.3 rad, position in
    the middle of the main bin) in a collision-free stack above it, dropped, settled, then
    tumbled in the closed bin (``tumble``) and settled again. A pile *dumped* instead (each
    harness at any orientation anywhere in the bin's volume where it touches nothing) was
    tried on 2026-12-15 and not kept: as many direct lifts came up alone, and FGE's top
    grasp held nothing four times as often (docs/harness.md, "Dumped piles")."""
    assert cell.idx is not None
    for i in range(cell.n_parts):
        park_far(cell, i)
    _stack_harnesses(cell, rng, range(cell.n_parts), 0.03)
    with pile_physics(cell):
        cell.settle(1.5)
        if tumble_time > 0:
            tumble(cell, tumble_time)


def reshuffle_harnesses(
    cell: SimCell,
    rng: np.random.Generator,
    indices: Sequence[int],
    tumble_time: float = TUMBLE_TIME,
) -> None:
    """The operator's reload and shuffle (thesis 4.4.2 and 5.3.1: "we reload the bin and
    shuffle the wire harnesses"): harnesses ``indices`` (wherever they are: goal bin, floor)
    go back onto the main bin's pile in their rest shapes, stacked collision-free above it
    as ``drop_harnesses`` stacks a new pile, and the closed bin is tumbled (``tumble``).
    The harnesses already in the bin stay as they are, tangles included: a real bin that is
    reloaded keeps what earlier shuffles and lifts knotted, where a new pile starts from
    separate harnesses."""
    assert cell.idx is not None and cell.data is not None
    for i in indices:
        if i not in cell.idx.harnesses:
            raise UntwineError(f"part {i} is not a harness: reshuffle takes harnesses")
    returning = set(indices)
    staying = [i for i in cell.idx.harnesses if i not in returning]
    for i in indices:
        park_far(cell, i)
    top = 0.03
    for i in staying:
        pts = np.vstack(vertex_positions(cell.data, cell.idx.harnesses[i]))
        top = max(top, float(pts[:, 2].max()) + 0.02)
    _stack_harnesses(cell, rng, indices, top)
    with pile_physics(cell):
        cell.settle(1.5)
        if tumble_time > 0:
            tumble(cell, tumble_time)


def _stack_harnesses(
    cell: SimCell, rng: np.random.Generator, indices: Iterable[int], level: float
) -> None:
    """Pose harnesses ``indices`` at random (yaw, tilt up to 0.3 rad, within the main bin's
    walls where they fit), one above the other from height ``level`` up, each touching
    nothing."""
    for i in indices:
        z = level
        for attempt in range(800):
            q = _tilted_rotation(rng, 0.3)
            pos = _harness_spot(cell, i, q, z, rng)
            if pos is not None:
                set_part_pose(cell, i, pos, q)
                if not part_collides(cell, i):
                    break
            if attempt % 20 == 19:
                z += 0.02  # higher up (above the rim a long harness drapes when it falls)
        else:
            raise UntwineError(f"could not place harness {i} without collisions")
        level = z + 0.02


# ------------------------------------------------------------ a constructed tangle


def _crossings_2d(a: np.ndarray, b: np.ndarray) -> list[tuple[int, int]]:
    """(edge of a, edge of b) of every top-view crossing of polylines ``a`` and ``b``."""
    p, r = a[:-1, None, :2], (a[1:] - a[:-1])[:, None, :2]
    q, s = b[None, :-1, :2], (b[1:] - b[:-1])[None, :, :2]
    den = r[..., 0] * s[..., 1] - r[..., 1] * s[..., 0]
    qp = q - p
    with np.errstate(divide="ignore", invalid="ignore"):
        t = (qp[..., 0] * s[..., 1] - qp[..., 1] * s[..., 0]) / den
        u = (qp[..., 0] * r[..., 1] - qp[..., 1] * r[..., 0]) / den
    hit = (np.abs(den) > 1e-12) & (t >= 0) & (t < 1) & (u >= 0) & (u < 1)
    return [(int(i), int(j)) for i, j in zip(*np.nonzero(hit), strict=True)]


HOOK_BAND = (0.04, 0.08)
"""m along 1's trunk past its junction where it crosses 0's trunk (the hook's crotch)."""


def hook_band(spacing: float) -> tuple[int, int]:
    """The trunk edges past the junction where the hook may cross, for a vertex spacing."""
    lo, hi = HOOK_BAND
    return max(1, round(lo / spacing)), max(1, round(hi / spacing))


def hook_pair(cell: SimCell, lift: float = 0.012, grasp_offset: float = 0.06) -> dict:
    """Harnesses 0 and 1 on the main bin's floor, 1 hooked by its first junction over 0's
    trunk: 1's trunk crosses over 0's trunk, at 30 degrees or more, 4 to 8 cm
    (:data:`HOOK_BAND`) past 1's junction, so that 1's junction with its branch and its
    trunk's start lies on one side of 0's trunk and the rest of 1's trunk on the other
    (two C-shaped harnesses that cross once lie nested; in the bin they cross at a wide
    angle only two or three times, so up to two more crossings are allowed, 1 on top
    there too).
    Lifted by its trunk next to the crossing, 0 carries 1 up by that crotch, as a coat
    hook does: gravity
    presses the junction onto 0's trunk and 1 can only come off by sliding along it.

    Both must be planar (``rise`` 0): the hook is laid flat on the floor.
    The crossings are made by raising 1 ``lift`` m over a few vertices; the pair then
    settles. Returns the crossing (0's trunk edge, 1's trunk edge) and where to grasp 0:
    its trunk vertex about ``grasp_offset`` m from the crossing, on the side farther from
    the walls. Distances, not vertex counts, so the hook is the same at any spacing."""
    m, d, idx = cell.model, cell.data, cell.idx
    assert m is not None and d is not None and idx is not None
    if len(idx.harnesses) < 2 or not idx.harnesses[1].spec.branches:
        raise UntwineError("hook_pair needs two harnesses, the second with a branch")
    if idx.harnesses[0].spec.rise or idx.harnesses[1].spec.rise:
        raise UntwineError("hook_pair lays its hook flat: give it planar harnesses (rise 0)")
    for i in range(cell.n_parts):
        park_far(cell, i)
    a, b = idx.harnesses[0], idx.harnesses[1]
    # the cables' centres: the tallest connector (up to 1.5 cm half-height) clears the floor
    z0 = max(c[2] for h in (idx.harnesses[0], idx.harnesses[1]) for c in h.spec.connectors) + 0.001
    bin_ = cell.cfg.bin("main")
    centre = np.array(bin_.center)
    half = 0.5 * np.array(bin_.inner[:2]) - 0.02  # both 2 cm inside the walls
    jv = b.spec.junctions()[0]
    band = hook_band(b.spec.spacing)
    past = round(0.5 * (band[0] + band[1]))
    g_off = max(1, round(grasp_offset / a.spec.spacing))

    def rest_cables(hi: HarnessIndex) -> list[np.ndarray]:
        cuts = np.cumsum([len(c) for c in hi.cable_bodies])[:-1]
        return np.split(hi.rest_vert - hi.centre, cuts)

    rest_a, rest_b = rest_cables(a), rest_cables(b)
    rigid_a = a.rest_rigid_pos - a.centre
    rigid_b = b.rest_rigid_pos - b.centre

    def posed(
        rest: list[np.ndarray], rigid: np.ndarray, yaw: float, off: np.ndarray
    ) -> tuple[list[np.ndarray], np.ndarray]:
        c, s = math.cos(yaw), math.sin(yaw)
        R = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
        return [p @ R.T + off for p in rest], rigid @ R.T + off

    rng = np.random.default_rng(0)
    best: tuple | None = None
    for _ in range(20000):
        yaw_a, yaw_b = rng.uniform(-math.pi, math.pi, 2)
        off_a = np.append(centre + rng.uniform(-0.05, 0.05, 2), z0)
        ca, ra = posed(rest_a, rigid_a, yaw_a, off_a)
        # 1's trunk, in the middle of the band past its junction, on a trunk vertex of 0
        cb, rb = posed(rest_b, rigid_b, yaw_b, np.zeros(3))
        at = ca[0][rng.integers(4, len(ca[0]) - 4)] + np.append(rng.uniform(-0.01, 0.01, 2), 0)
        off_b = at - cb[0][jv + past]
        cb, rb = [p + off_b for p in cb], rb + off_b
        pts = np.vstack([*ca, ra, *cb, rb])
        if np.any(np.abs(pts[:, :2] - centre) > half):
            continue
        xs = [
            (ka, kb, e)
            for ka, p in enumerate(ca)
            for kb, q in enumerate(cb)
            for e in _crossings_2d(p, q)
        ]
        hook = [x for x in xs if x[:2] == (0, 0) and jv + band[0] <= x[2][1] <= jv + band[1]]
        if len(xs) > 3 or len(hook) != 1:
            continue
        ea, eb = hook[0][2]
        u, v = ca[0][ea + 1, :2] - ca[0][ea, :2], cb[0][eb + 1, :2] - cb[0][eb, :2]
        if abs(float(u @ v)) > math.cos(math.radians(30)) * np.linalg.norm(u) * np.linalg.norm(v):
            continue  # across 0's trunk, not alongside it
        # the grasp: 0's trunk on either side of the crossing, as far from the walls as can be
        for g in (ea - g_off, ea + 1 + g_off):
            if not 2 <= g < len(ca[0]) - 2:
                continue
            room = float(np.min(half + 0.03 - np.abs(ca[0][g, :2] - centre)))
            if best is None or room > best[0]:
                best = (room, yaw_a, off_a, yaw_b, off_b, xs, (ea, eb), g)
        if best is not None and best[0] > 0.12:
            break
    if best is None:
        raise UntwineError("no pose hooks the second harness's junction over the first's trunk")
    _, yaw_a, off_a, yaw_b, off_b, xs, (ea, eb), g = best
    for i, yaw, off in ((0, yaw_a, off_a), (1, yaw_b, off_b)):
        set_part_pose(cell, i, tuple(off), (math.cos(yaw / 2), 0.0, 0.0, math.sin(yaw / 2)))
    # raise 1 over 0 at each crossing
    bump = np.array([0.5, 1.0, 1.0, 0.5]) * lift
    for _, kb, (_, e) in xs:
        first = int(sum(len(c) for c in b.cable_bodies[:kb]))
        n = len(b.cable_bodies[kb])
        for k, dz in zip(range(e - 1, e + 3), bump, strict=True):
            if 0 <= k < n:
                d.qpos[b.vert_qpos[first + k] + 2] += dz
    mujoco.mj_forward(m, d)
    cell.settle(1.0)
    return {"crossing": (ea, eb), "grasp_vertex": g}
