"""Scene generation: random collision-free poses for the parts of a ``SimCell``.

``drop_parts`` fills the main bin for a reset (lowest free layer first),
``return_parts`` drops chosen parts back into it from above the pile. Both
draw from the cell's seeded generator, so a seed fixes the scene.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from typing import TYPE_CHECKING

import mujoco
import numpy as np

from untwine.errors import UntwineError

if TYPE_CHECKING:
    from untwine.sim.cell import SimCell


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
    """Pose part ``i`` at ``pos`` with orientation ``quat`` (normalised), at rest."""
    assert cell.data is not None and cell.idx is not None
    a = cell.idx.part_qpos[i]
    cell.data.qpos[a : a + 3] = pos
    q = np.asarray(quat, dtype=np.float64)
    cell.data.qpos[a + 3 : a + 7] = q / np.linalg.norm(q)
    b = cell.idx.part_dofs[i]
    cell.data.qvel[b : b + 6] = 0.0


def park_far(cell: SimCell, i: int) -> None:
    """Put part ``i`` far outside the cell, out of the way of the others."""
    set_part_pose(cell, i, (5.0 + 0.3 * i, 5.0, 1.0))


def part_collides(cell: SimCell, i: int) -> bool:
    """Whether part ``i`` touches (or is within 1 mm of) anything in its current pose."""
    m, d, idx = cell.model, cell.data, cell.idx
    assert m is not None and d is not None and idx is not None
    mujoco.mj_kinematics(m, d)
    mujoco.mj_collision(m, d)
    if d.ncon == 0:
        return False
    g1 = d.contact.geom1[: d.ncon]
    g2 = d.contact.geom2[: d.ncon]
    dist = d.contact.dist[: d.ncon]
    mine = (idx.geom_part[g1] == i) | (idx.geom_part[g2] == i)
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
    """Random collision-free poses above the main bin, lowest free layer first."""
    for i in range(cell.n_parts):  # park everything far away first
        park_far(cell, i)
    level = 0.0
    for i in range(cell.n_parts):
        z = place_part(cell, rng, i, level)
        level = max(level, z - 0.03)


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
