"""User-made parts (JSON skeletons) within the validated limits can be simulated.

The blow-up of a user's part ("physics exploded (velocity 216)") came from thin
straight rods: almost no inertia about their own axis, so contacts spun them up
until the step diverged, and the health check read a harmless roll of a 1 mm rod
(300 rad/s, 0.3 m/s at its surface) as an explosion.
"""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st

from untwine.errors import PhysicsError, UntwineError
from untwine.sim import SimCell
from untwine.sim.parts import (
    MAX_DENSITY,
    MIN_DENSITY,
    MIN_RADIUS,
    PartShape,
    get_shape,
    shape_names,
)
from untwine.sim.world import MIN_INERTIA_RATIO, CellConfig


def _rod(radius: float = 0.0006, length: float = 0.06, density: float = 7850.0) -> PartShape:
    pts = np.array([[0.0, 0.0, 0.0], [length, 0.0, 0.0]])
    return PartShape("rod", pts, radius, density=density, tags=frozenset({"user"}))


def _inertia(cell: SimCell, i: int = 0) -> np.ndarray:
    return cell.model.body_inertia[cell.idx.part_bodies[i]]


def test_a_thin_rod_gets_an_inertia_floor_and_catalog_parts_keep_theirs() -> None:
    cell = SimCell()
    cell.reset_empty([_rod(), *shape_names()])
    inertia = _inertia(cell, 0)
    assert inertia.min() == pytest.approx(MIN_INERTIA_RATIO * inertia.max(), rel=1e-6)
    # the rod's mass and the other axes are what its capsule gives
    m = 7850.0 * math.pi * 0.0006**2 * 0.06
    assert cell.model.body_mass[cell.idx.part_bodies[0]] == pytest.approx(m, rel=1e-6)
    assert inertia.max() == pytest.approx(m * 0.06**2 / 12, rel=0.05)
    plain = SimCell()
    plain.reset_empty(shape_names())
    for i in range(len(shape_names())):
        assert np.allclose(_inertia(cell, i + 1), _inertia(plain, i), rtol=1e-9)


@pytest.mark.parametrize("seed", [0, 1])
def test_a_bin_of_thin_rods_settles(seed: int) -> None:
    # before the inertia floor, 6 bins out of 6 like this one (r 0.6 mm, 6 cm) blew up
    cell = SimCell()
    cell.reset([(_rod(), 12)], seed=seed)
    # a rod this thin is sometimes thrown out of the bin (1 in 48 over 4 seeds)
    assert cell.valid and cell.part_locations().count("main") >= 10


def test_the_spin_check_reads_rim_speed_not_radians() -> None:
    cell = SimCell()
    cell.reset_empty([_rod(radius=0.001), get_shape("u_bolt")])
    cell.set_part_pose(0, (0.0, 0.0, 0.3))
    cell.set_part_pose(1, (0.0, 0.2, 0.3))
    d, dof = cell.data, cell.idx.part_dofs
    d.qvel[dof[0] + 3] = 400.0  # about the rod's own axis: 0.4 m/s at its surface
    cell.step(10)
    assert cell.valid
    d.qvel[dof[1] + 5] = 500.0  # the U-bolt about its normal: 25 m/s at its legs' ends
    with pytest.raises(PhysicsError, match="m/s at its rim"):
        cell.step(10)


@st.composite
def skeletons(draw: st.DrawFn) -> PartShape:
    """Skeletons anywhere in the validated limits: radius, density, point count, segment
    lengths down to 10 um, planar or not, straight or not, open or closed."""
    log = st.floats(0.0, 1.0)
    radius = MIN_RADIUS * (0.01 / MIN_RADIUS) ** draw(log)
    density = MIN_DENSITY * (MAX_DENSITY / MIN_DENSITY) ** draw(log)
    n = draw(st.integers(2, 14))
    steps = [1e-5 * (0.04 / 1e-5) ** draw(log) for _ in range(n - 1)]
    planar, straight = draw(st.booleans()), draw(st.booleans())
    rng = np.random.default_rng(draw(st.integers(0, 2**31)))
    dirs = rng.normal(size=(n - 1, 3))
    if planar:
        dirs[:, 2] = 0.0
    if straight:  # a rod: the shape whose spin about its own axis blew up
        dirs[:] = dirs[0]
    dirs /= np.linalg.norm(dirs, axis=1, keepdims=True) + 1e-12
    pts = np.vstack([np.zeros(3), np.cumsum(dirs * np.array(steps)[:, None], axis=0)])
    closed = n >= 3 and draw(st.booleans())
    try:
        return PartShape("drawn", pts, radius, closed, density, tags=frozenset({"user"}))
    except UntwineError:
        assume(False)
        raise


@settings(max_examples=8, deadline=None, suppress_health_check=[HealthCheck.filter_too_much])
@given(shape=skeletons(), seed=st.integers(0, 1000))
def test_validated_skeletons_drop_and_settle(shape: PartShape, seed: int) -> None:
    for cfg in (CellConfig(), CellConfig().with_settings("cuboid", "thesis")):
        cell = SimCell(cfg)
        cell.reset([(shape, 6)], seed=seed)  # raises PhysicsError if it blows up
        assert cell.valid
        cell.step(250)  # half a second more of the settled pile
