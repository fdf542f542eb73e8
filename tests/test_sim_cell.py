"""SimCell physics: determinism, camera geometry, outcome counting, fidelity, blow-up detection."""

from __future__ import annotations

import dataclasses
import math

import cv2
import mujoco
import numpy as np
import pytest

from untwine.cell import Action, Cell
from untwine.errors import PhysicsError, UntwineError
from untwine.policies.oracle import part_skeleton_grasp as skeleton_grasp
from untwine.sim import SimCell
from untwine.sim.cell import HEALTH_EVERY
from untwine.sim.parts import shape_names
from untwine.sim.primitives import motion

G = 9.81


@pytest.fixture(scope="module")
def cell() -> SimCell:
    return SimCell()


def _quat_z(a: float) -> list[float]:
    return [math.cos(a / 2), 0.0, 0.0, math.sin(a / 2)]


def test_protocol(cell: SimCell) -> None:
    assert isinstance(cell, Cell)
    with pytest.raises(UntwineError):
        SimCell().observe()


def test_same_seed_same_bin(cell: SimCell) -> None:
    cell.reset(["u_bolt:4", "s_hook:2"], seed=7)
    a = cell.part_positions().copy()
    cell.reset(["u_bolt:4", "s_hook:2"], seed=7)
    b = cell.part_positions().copy()
    cell.reset(["u_bolt:4", "s_hook:2"], seed=8)
    c = cell.part_positions().copy()
    assert np.allclose(a, b, atol=1e-6)
    assert not np.allclose(a, c, atol=1e-3)
    assert all(loc == "main" for loc in cell.part_locations())
    sk = cell.part_skeletons()
    assert len(sk) == 6 and sk[0].shape[1] == 3 and float(sk[0][:, 2].min()) > -0.001


def test_saved_state_replays_exactly(cell: SimCell) -> None:
    """A restored state has one future, whatever ran before the restore. (Sleeping is not
    in the state: a restore wakes every part, so the live run that saved it, with parts
    asleep, may differ from the replays; the replays never differ from each other.)"""
    cell.reset(["u_bolt:4"], seed=3)
    state = cell.get_state()
    cell.set_state(state)
    cell.step(100)
    qpos = cell.data.qpos.copy()
    cell.step(300)  # something else happens: parts move, settle, fall asleep
    cell.valid = False
    cell.set_state(state)
    assert cell.valid and int(cell.data.ntree_awake) == int(cell.model.ntree)
    cell.step(100)
    assert np.array_equal(cell.data.qpos, qpos)
    with pytest.raises(UntwineError, match="does not fit"):
        cell.set_state(state[:-1])
    with pytest.raises(UntwineError, match="empty"):
        SimCell().set_state(state)


def test_observation_is_cropped_to_the_bin(cell: SimCell) -> None:
    cell.reset(["u_bolt:2"], seed=0)
    obs = cell.observation("main")
    full = cell.observe_full("main")
    assert obs.bin == "main" and obs.roi is not None and obs.mask is not None
    assert obs.roi.shape == obs.frame.shape == obs.mask.shape
    assert obs.frame.width < full.frame.width and obs.floor_depth is not None


def test_depth_frame_geometry_maps_back_to_the_part(cell: SimCell) -> None:
    cell.reset_empty(["c_ring"])
    r = cell.shapes[0].radius
    cell.set_part_pose(0, (0.03, -0.04, r), _quat_z(0.3))
    mujoco.mj_forward(cell.model, cell.data)
    obs = cell.observe_full("main")
    frame, mask = obs.frame, obs.mask
    assert frame.shape == (512, 512) and frame.data.dtype == np.float32
    assert frame.intrinsics is not None and frame.pose is not None
    assert mask is not None and set(np.unique(mask)) == {-1, 0}
    hmap = frame.height_map(floor_depth=float(frame.pose[2, 3]))
    sk = cell.part_skeletons()[0].astype(np.float64)
    dense = np.vstack([np.linspace(a, b, 20) for a, b in zip(sk[:-1], sk[1:], strict=True)])
    vs, us = np.nonzero(mask == 0)
    top = np.argsort(hmap.data[vs, us])[-50:]  # pixels on the ridge of the rod
    for k in top[::5]:
        u, v = int(us[k]), int(vs[k])
        p = hmap.grasp_to_world(u, v, float(hmap.data[v, u]))
        d = np.linalg.norm(dense - p, axis=1).min()
        assert d == pytest.approx(r, abs=0.0012)  # on the tube's surface (1 px ~ 0.5 mm)
        assert p[2] == pytest.approx(2 * r, abs=0.0008)
    # image orientation: u grows with world x, v against world y
    c = np.array([us.mean(), vs.mean()])
    w = hmap.grasp_to_world(c[0], c[1], 0.0)
    centre = sk.mean(axis=0)
    assert abs(w[0] - centre[0]) < 0.006 and abs(w[1] - centre[1]) < 0.006


def test_noise_model_drops_edges(cell: SimCell) -> None:
    from untwine.sim.camera import add_structured_light_noise

    cell.reset(["u_bolt:3"], seed=1)
    clean = cell.observe().data
    spec = cell.cfg.camera
    noisy = add_structured_light_noise(clean, spec, np.random.default_rng(0))
    lost = np.isnan(noisy) & np.isfinite(clean)
    # edges by hand: a 4-neighbour differs by more than edge_jump; flat: none within 2 px
    c = np.where(np.isfinite(clean), clean, np.nanmax(clean))
    jump = np.zeros(c.shape, bool)
    dx, dy = (
        np.abs(np.diff(c, axis=1)) > spec.edge_jump,
        np.abs(np.diff(c, axis=0)) > spec.edge_jump,
    )
    jump[:, 1:] |= dx
    jump[:, :-1] |= dx
    jump[1:, :] |= dy
    jump[:-1, :] |= dy
    near = cv2.dilate(jump.astype(np.uint8), np.ones((5, 5), np.uint8)) > 0
    finite = np.isfinite(clean)
    edge, flat = jump & finite, ~near & finite
    assert edge.sum() > 1000 and flat.sum() > 100_000
    p_edge = spec.edge_dropout + (1 - spec.edge_dropout) * spec.random_dropout
    assert abs(lost[edge].mean() - p_edge) < 0.03, lost[edge].mean()
    assert abs(lost[flat].mean() - spec.random_dropout) < 0.0005, lost[flat].mean()
    diff = (noisy - clean)[np.isfinite(noisy) & finite]
    assert abs(float(np.std(diff)) - spec.noise_sigma) < 0.03 * spec.noise_sigma
    assert abs(float(np.mean(diff))) < 0.05 * spec.noise_sigma
    double = dataclasses.replace(spec, noise_sigma=2 * spec.noise_sigma)
    diff2 = add_structured_light_noise(clean, double, np.random.default_rng(0)) - clean
    assert float(np.nanstd(diff2)) == pytest.approx(2 * float(np.std(diff)), rel=0.03)


def _spread(cell: SimCell, shapes: list[str]) -> None:
    cell.reset_empty(shapes)
    for i, s in enumerate(cell.shapes):
        cell.set_part_pose(i, (-0.06 + 0.06 * (i % 3), -0.06 + 0.09 * (i // 3), s.radius + 0.001))
    cell.settle(1.0)


def test_weld_pick_counts_one_and_empty_pick_is_A(cell: SimCell) -> None:
    _spread(cell, ["u_bolt", "u_bolt", "u_bolt"])
    sk = cell.part_skeletons()[1]
    out = cell.execute(Action("pick", float(sk[3, 0]), float(sk[3, 1]), 0.003, lift="weld"))
    assert out.transported == [1] and out.moved == [1] and out.failure is None
    assert out.destinations[1] == "goal" and out.destinations[0] == "main"
    assert out.duration_s > 1.0 and out.force_rate_hz >= 100
    miss = cell.execute(Action("pick", 0.1, 0.1, 0.003, lift="weld"))
    assert miss.transported == [] and miss.failure == "A"


def test_weld_lift_finds_the_part_beside_the_grasp_centre(cell: SimCell) -> None:
    _spread(cell, ["u_bolt", "u_bolt", "u_bolt"])
    a = skeleton_grasp(cell, 2)
    off = cell.shapes[2].radius + 0.003  # the centre lies just beside the rod, on the floor
    x, y = a.x + off * math.cos(a.yaw), a.y + off * math.sin(a.yaw)
    assert cell.part_under(x, y) is None
    hit = cell.part_between_jaws(x, y, a.yaw, width=2 * off + 0.004)
    assert hit is not None and hit[0] == 2
    assert cell.part_between_jaws(x, y, a.yaw, width=0.002) is None  # too narrow to reach it
    out = cell.execute(Action("pick", x, y, 0.003, yaw=a.yaw, width=2 * off + 0.004, lift="weld"))
    assert out.transported == [2]


def test_return_parts_refills_the_main_bin(cell: SimCell) -> None:
    cell.reset(["u_bolt:4"], seed=3)
    cell.set_part_pose(1, (0.0, -0.27, 0.02))  # in the goal bin
    cell.set_part_pose(3, (0.0, 0.27, 0.02))  # in the buffer bin
    mujoco.mj_forward(cell.model, cell.data)
    assert cell.part_locations().count("main") == 2
    cell.return_parts([1, 3], settle_time=1.5)
    assert cell.part_locations() == ["main"] * 4
    with pytest.raises(UntwineError):
        cell.return_parts([7])


def test_part_alone_comes_up_alone_with_the_gripper(cell: SimCell) -> None:
    _spread(cell, ["u_bolt", "s_hook", "c_ring"])
    out = cell.execute(skeleton_grasp(cell, 1))
    assert out.transported == [1] and out.failure is None
    assert out.force.shape[1] == 7 and out.force_rate_hz >= 100
    assert np.all(np.isfinite(out.force))


def test_a_weighed_pick_of_two_parts_goes_where_recovery_says(cell: SimCell) -> None:
    """Force recovery on rigid parts: the pick holds still at the top of its lift (the cell
    has no lift_hold of its own), weighs the load on the wrist, and a load above the limit
    goes to ``recover_bin`` instead of the goal bin; one below it goes on."""
    _spread(cell, ["u_bolt", "s_hook", "c_ring"])
    state = cell.get_state()
    a = skeleton_grasp(cell, 1)
    w = cell.shapes[1].mass * G
    light = cell.execute(dataclasses.replace(a, place_limit=0.5 * w, recover_bin="buffer"))
    assert light.info["recovered"] and light.info["fz_lifted"] == pytest.approx(w, rel=0.05)
    assert light.destinations[1] == "buffer" and not light.transported
    cell.set_state(state)
    back = cell.execute(dataclasses.replace(a, place_limit=0.5 * w))
    assert back.info["recovered"] and back.destinations.get(1, "main") == "main"
    cell.set_state(state)
    on = cell.execute(dataclasses.replace(a, place_limit=1.5 * w, recover_bin="buffer"))
    assert on.info["recovered"] is False and on.transported == [1]
    plain = cell.execute(skeleton_grasp(cell, 0))  # no limit: no hold, no weighing
    assert "recovered" not in plain.info and "fz_lifted" not in plain.info


def _hold_in_air(cell: SimCell, part: int, z: float) -> None:
    """Put the closed gripper around ``part`` (already posed) and squeeze (call it, and step,
    inside ``cell.gripping()``: friction alone holds the part unless hold_assist is on)."""
    a = skeleton_grasp(cell, part)
    gm = cell.cfg.gripper.model
    close = 0.5 * gm.max_opening - cell.shapes[part].radius + 0.0003
    motion.set_arm(cell, (a.x, a.y, a.z, math.atan2(math.sin(a.yaw), math.cos(a.yaw))), close)
    squeeze = 0.5 * gm.max_opening + 0.02
    for k in range(2):
        cell.data.ctrl[cell.idx.finger_act[k]] = squeeze
    cell.step(50)
    if cell.cfg.gripper.hold_assist:
        motion.engage_hold(cell, part)


def test_wrist_force_equals_hanging_weight(cell: SimCell) -> None:
    cell.reset_empty(["square_ring"])
    r = cell.shapes[0].radius
    cell.set_part_pose(0, (0.0, 0.0, 0.15), _quat_z(0.2))
    mujoco.mj_forward(cell.model, cell.data)  # the grasp is planned on the posed part
    with cell.gripping():
        _hold_in_air(cell, 0, 0.15)
        cell.step(600)
    mass = float(cell.model.body_subtreemass[cell.idx.part_bodies[0]])
    assert mass == pytest.approx(cell.shapes[0].mass, rel=1e-3)
    fz = float(cell.wrench()[2])
    assert fz == pytest.approx(mass * G, rel=0.02)
    raw = float(cell.data.sensordata[cell.idx.force_adr + 2])
    assert raw == pytest.approx((mass + cell.idx.hand_mass) * G, rel=0.02)
    assert r > 0


def test_interlocked_rings_come_up_together(cell: SimCell) -> None:
    cell.reset_empty(["c_ring", "c_ring"])
    R = 0.028
    z = 0.12
    # ring 0 flat with its gap at -x; ring 1 upright in the x-z plane through ring 0's hole
    cell.set_part_pose(0, (0.0, 0.0, z), _quat_z(math.pi))
    s = math.sqrt(0.5)
    cell.set_part_pose(1, (R, 0.0, z), [s, s, 0.0, 0.0])
    mujoco.mj_forward(cell.model, cell.data)
    with cell.gripping():
        _hold_in_air(cell, 0, z)
        cell.step(750)
    m0 = float(cell.model.body_subtreemass[cell.idx.part_bodies[0]])
    m1 = float(cell.model.body_subtreemass[cell.idx.part_bodies[1]])
    z1 = float(cell.part_positions()[1][2])
    assert z1 > 0.05  # ring 1 hangs from ring 0, off the floor
    assert float(cell.wrench()[2]) == pytest.approx((m0 + m1) * G, rel=0.05)
    # and a pick of ring 0 from there carries both to the goal bin
    target = motion.targets(cell)
    wp = motion.Waypoint(target[0], target[1], 0.3, target[3], target[4], 0.6)
    with cell.gripping():
        motion.run_segment(cell, motion.Trace.start(cell), wp)
    pos = cell.part_positions()
    assert pos[0][2] > 0.2 and pos[1][2] > 0.15


def test_drop_and_pull_run(cell: SimCell) -> None:
    _spread(cell, ["u_bolt", "s_hook"])
    a = skeleton_grasp(cell, 0, kind="drop")
    out = cell.execute(a)
    assert out.transported == [0] and out.destinations[0] == "buffer"
    assert out.info["lifted"]
    # the buffer bin's drop into itself: nothing leaves the bin, but the load was lifted
    again = cell.execute(dataclasses.replace(skeleton_grasp(cell, 0, kind="drop"), bin="buffer"))
    assert again.moved == [] and again.destinations[0] == "buffer" and again.info["lifted"]
    bx, by = cell.cfg.bin("buffer").center
    air = cell.execute(dataclasses.replace(again.action, x=bx - 0.08, y=by - 0.08))
    assert air.moved == [] and not air.info["lifted"]  # the jaws closed on nothing
    p = skeleton_grasp(cell, 1)
    pull = Action(
        "pull", p.x, p.y, p.z, yaw=p.yaw, width=p.width, pull_angle=0.0, pull_distance=0.5
    )
    out = cell.execute(pull)
    assert out.info["pull_distance"] < 0.5  # stopped before the wall
    assert out.duration_s > 2.0 and out.valid


@pytest.mark.parametrize(("kind", "dest"), [("drop", "buffer"), ("pick", "goal")])
def test_a_pick_or_a_drop_shakes_its_load_side_to_side_at_the_top_of_the_lift(
    cell: SimCell, monkeypatch: pytest.MonkeyPatch, kind: str, dest: str
) -> None:
    from untwine.sim.primitives import grasp

    _spread(cell, ["u_bolt", "s_hook"])
    state = cell.get_state()
    a = skeleton_grasp(cell, 0, kind=kind)
    plain = cell.execute(a)
    cell.set_state(state)
    xs: list[float] = []
    segment = grasp.run_segment

    def spy(c, trace, wp, *args, **kwargs):  # noqa: ANN001, ANN002, ANN003, ANN202
        xs.append(wp.x)
        return segment(c, trace, wp, *args, **kwargs)

    monkeypatch.setattr(grasp, "run_segment", spy)
    shaken = cell.execute(dataclasses.replace(a, shake=2))
    assert shaken.transported == [0] and shaken.destinations[0] == dest and shaken.valid
    assert plain.info["lifted"] and shaken.info["lifted"]
    sides = [x - a.x for x in xs if abs(abs(x - a.x) - grasp.SHAKE_AMPLITUDE) < 1e-9]
    assert np.sign(sides).tolist() == [1, -1, 1, -1]  # two cycles, 3 cm either side
    # the four sweeps and the return are modelled time
    assert shaken.duration_s - plain.duration_s == pytest.approx(
        4 * grasp.SHAKE_HALF_PERIOD + 0.1, abs=0.05
    )


def test_physics_blowup_is_caught(cell: SimCell) -> None:
    cell.reset_empty(["u_bolt"])
    cell.set_part_pose(0, (0.0, 0.0, 0.05))
    cell.data.qvel[cell.idx.part_dofs[0]] = 1e6
    with pytest.raises(PhysicsError):
        cell.step(5)
    assert not cell.valid
    with pytest.raises(PhysicsError):
        cell.execute(Action("pick", 0, 0, 0.003))


def test_one_step_calls_are_checked_every_few_steps(cell: SimCell) -> None:
    # motions step one at a time; the speed check runs every HEALTH_EVERY steps across
    # calls, and check_health() runs it on the steps not yet checked
    cell.reset_empty(["u_bolt"])
    cell.set_part_pose(0, (0.0, 0.0, 0.3))
    lin = cell.idx.part_dofs[0]
    cell.data.qvel[lin] = 50.0  # 50 m/s: too fast for a part, not a numerical failure
    cell.step(1)
    assert cell.valid  # not checked yet
    with pytest.raises(PhysicsError, match="a part moves at"):
        cell.check_health()
    assert not cell.valid

    cell.reset_empty(["u_bolt"])
    cell.set_part_pose(0, (0.0, 0.0, 0.3))
    cell.data.qvel[lin] = 50.0
    with pytest.raises(PhysicsError, match="a part moves at"):
        for _ in range(HEALTH_EVERY):
            cell.step(1)
    assert not cell.valid


@pytest.mark.parametrize("name", shape_names())
def test_isolated_part_of_each_catalog_shape_is_lifted(cell: SimCell, name: str) -> None:
    # small version of benchmarks/sim_fidelity.py (20 seeded trials per shape there);
    # friction alone holds the part (no hold assist), seed 4 lies against a wall
    assert not cell.cfg.gripper.hold_assist
    ok = 0
    for seed in (0, 1, 4):
        cell.reset([f"{name}:1"], seed=seed)
        ok += cell.execute(skeleton_grasp(cell, 0)).transported == [0]
    assert ok == 3


@pytest.mark.parametrize("shape", ["s_hook", "zigzag"])
def test_a_part_dropped_into_the_buffer_lands_on_its_floor(shape: str) -> None:
    """Released above the rim, a rod hits the floor at ~2.4 m/s; it must not sink through."""
    cell = SimCell()
    try:
        cell.reset([f"{shape}:1"], seed=0)
        outcome = cell.execute(skeleton_grasp(cell, 0, kind="drop"))
        assert outcome.moved == [0] and cell.part_locations() == ["buffer"]
        lowest = float(cell.part_skeletons()[0][:, 2].min())
        assert 0.0 < lowest < 0.01  # the skeleton lies one rod radius above the floor
    finally:
        cell.close()


def test_the_next_image_sees_a_dropped_pile_at_rest(cell: SimCell) -> None:
    """A drop of a tangle into the buffer bin returns once every part lies still (below the
    cell's settle speed), so the grasp planned on the next image finds the parts there:
    simulated on, they move less than a millimetre."""
    cell.reset(["c_ring:8"], seed=3)
    out = cell.execute(skeleton_grasp(cell, 0, kind="drop"))
    assert out.moved, "the drop took nothing"
    lin = cell.idx.part_linear_dofs()
    assert float(np.abs(cell.data.qvel[lin]).max()) < cell.cfg.settle_speed
    before = np.array(cell.part_positions())
    cell.step(500)  # one more second
    moved = np.linalg.norm(np.array(cell.part_positions()) - before, axis=1)
    assert float(moved.max()) < 0.001


def test_coupled_fingers_move_as_one() -> None:
    """GripperSpec.coupled: one drive, finger b follows finger a (a joint equality)."""
    import dataclasses

    from untwine.sim.world import CellConfig

    base = CellConfig()
    cfg = dataclasses.replace(base, gripper=dataclasses.replace(base.gripper, coupled=True))
    cell = SimCell(cfg)
    cell.reset_empty(["u_bolt"])
    m, d, idx = cell.model, cell.data, cell.idx
    a, b = idx.finger_act
    assert m.actuator_forcerange[a][1] == pytest.approx(2 * cfg.gripper.grip_force)
    assert m.actuator_forcerange[b][1] < 1e-6  # finger b has no drive of its own
    d.ctrl[a] = d.ctrl[b] = 0.02
    cell.step(300)
    qa, qb = d.qpos[idx.finger_qpos[0]], d.qpos[idx.finger_qpos[1]]
    assert qa > 0.005 and qb == pytest.approx(qa, abs=2e-4)
    cell.close()
