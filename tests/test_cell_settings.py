"""The cell's named settings: cuboid parts (thesis 3.4.3) and table 3.2's physics."""

from __future__ import annotations

import dataclasses
import math

import mujoco
import numpy as np
import pytest

from untwine.episode import COLLISIONS, PHYSICS, CellSettings, open_cell
from untwine.errors import UntwineError
from untwine.policies.oracle import part_skeleton_grasp
from untwine.sim import CellConfig, SimCell
from untwine.sim.bounce import drop_restitution
from untwine.sim.part_geoms import COLLISIONS as SIM_COLLISIONS
from untwine.sim.part_geoms import part_volume, segment_boxes
from untwine.sim.parts import PartShape, get_shape
from untwine.sim.world import PHYSICS_PRESETS

CUBOID = CellConfig().with_settings("cuboid")
THESIS = CellConfig().with_settings("cuboid", "thesis")


def _part_geoms(cell: SimCell, i: int = 0) -> list[int]:
    assert cell.model is not None and cell.idx is not None
    body = cell.idx.part_bodies[i]
    return [g for g in range(cell.model.ngeom) if cell.model.geom_bodyid[g] == body]


def test_names_agree_between_the_loop_and_the_simulator() -> None:
    assert COLLISIONS == SIM_COLLISIONS
    assert PHYSICS == PHYSICS_PRESETS


def test_bad_setting_names_give_one_line() -> None:
    with pytest.raises(UntwineError, match="known: capsule, cuboid"):
        CellSettings(collision="box")
    with pytest.raises(UntwineError, match="known: default, thesis"):
        CellSettings(physics="physx")
    with pytest.raises(UntwineError, match="known: capsule, cuboid"):
        CellConfig().with_settings(collision="sphere")


def test_cuboid_setting_builds_boxes_of_the_rod_diameter() -> None:
    cell = SimCell(CUBOID)
    cell.reset_empty(["u_bolt"])
    shape = cell.shapes[0]
    assert isinstance(shape, PartShape)
    geoms = _part_geoms(cell)
    assert len(geoms) == len(shape.segments)
    m = cell.model
    assert all(m.geom_type[g] == mujoco.mjtGeom.mjGEOM_BOX for g in geoms)
    # square cross-section of the rod's diameter
    assert np.allclose(m.geom_size[geoms, :2], shape.radius, rtol=1e-6)
    # every box lies along its segment: its centre on the segment's line
    for box, (a, b) in zip(segment_boxes(shape), shape.segments, strict=True):
        axis = box.rotation[:, 2]
        assert np.allclose(axis, (b - a) / np.linalg.norm(b - a), atol=1e-5)
        off = box.center - a
        assert np.linalg.norm(off - (off @ axis) * axis) < 1e-6


def test_a_straight_rod_has_the_right_mass_in_both_models() -> None:
    rod = PartShape("rod", np.array([[0.0, 0.0, 0.0], [0.06, 0.0, 0.0]]), 0.003)
    for collision, area in (("capsule", math.pi * 0.003**2), ("cuboid", 0.006**2)):
        cfg = CellConfig().with_settings(collision, "thesis")
        cell = SimCell(cfg)
        cell.reset_empty([rod])
        mass = float(cell.model.body_mass[cell.idx.part_bodies[0]])
        assert mass == pytest.approx(1000.0 * area * 0.06, rel=1e-6)  # 1 g/cm^3
        # the cuboid reaches as far as the capsule's caps
        box = segment_boxes(rod)[0] if collision == "cuboid" else None
        if box is not None:
            assert box.half[2] == pytest.approx(0.03 + 0.003)


def test_thesis_physics_density_and_bin() -> None:
    cell = SimCell(THESIS)
    cell.reset_empty(["s_hook", "u_bolt"])
    m = cell.model
    for i, shape in enumerate(cell.shapes):
        assert isinstance(shape, PartShape)
        mass = float(m.body_mass[cell.idx.part_bodies[i]])
        assert mass == pytest.approx(1000.0 * part_volume(shape, "cuboid"), rel=1e-6)
        assert mass < 0.2 * shape.density * part_volume(shape, "cuboid")  # not steel
    # table 3.2: a 22.5 cm cube of a bin
    assert THESIS.bin("main").inner == (0.225, 0.225, 0.225)
    walls = [int(mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, f"bin_main_{k}")) for k in (1, 2)]
    inner_x = [abs(m.geom_pos[g][0]) - m.geom_size[g][0] for g in walls]
    assert np.allclose(inner_x, 0.1125, atol=1e-9)
    floor = int(mujoco.mj_name2id(m, mujoco.mjtObj.mjOBJ_GEOM, "bin_main_0"))
    assert m.geom_pos[floor][2] + m.geom_size[floor][2] == pytest.approx(0.0)
    assert float(m.geom_pos[walls[0]][2] + m.geom_size[walls[0]][2]) == pytest.approx(0.225)


def test_thesis_physics_bounces_like_its_restitution() -> None:
    """Part on bin floor: PhysX averages restitutions (0.40 part, 0.05 bin) to 0.225;
    the default contacts are nearly dead (their damping ratio is 1)."""
    bouncy = drop_restitution(THESIS)
    dead = drop_restitution(CUBOID)
    assert 0.18 <= bouncy <= 0.27
    assert dead < 0.13


def test_cuboid_part_drops_settles_and_is_lifted_by_weld_and_gripper() -> None:
    cell = SimCell(THESIS)
    cell.reset(["u_bolt:1"], seed=3)
    assert cell.part_locations() == ["main"]
    lift = part_skeleton_grasp(cell, 0)
    out = cell.execute(dataclasses.replace(lift, lift="weld"))
    assert out.valid and out.transported == [0]
    cell.reset(["u_bolt:1"], seed=3)
    out = cell.execute(part_skeleton_grasp(cell, 0))
    assert out.valid and out.transported == [0]


def test_open_cell_takes_the_settings_and_records_them() -> None:
    cell = open_cell(["c_ring:2"], 1, settings=CellSettings("cuboid", "thesis"))
    assert cell.cfg.settings == {"collision": "cuboid", "physics": "thesis"}
    assert cell.model.geom_type[_part_geoms(cell)[0]] == mujoco.mjtGeom.mjGEOM_BOX
    plain = open_cell(["c_ring:2"], 1)
    assert plain.cfg.settings == {"collision": "capsule", "physics": "default"}


def test_harnesses_refuse_the_rigid_settings() -> None:
    with pytest.raises(UntwineError, match="rigid parts"):
        SimCell(THESIS).reset_empty([get_shape("harness_45")])
