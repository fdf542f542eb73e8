"""The regrasp primitive (thesis 5.2.1) with the support arm: an isolated harness_120
picked at its end is handed over and taken back nearer its middle."""

from __future__ import annotations

from types import SimpleNamespace

import numpy as np
import pytest

from conftest import across_trunk
from untwine.cell import Action
from untwine.errors import UntwineError
from untwine.sim.cell import SimCell
from untwine.sim.harness import get_harness
from untwine.sim.primitives import grasp, joints, motion
from untwine.sim.primitives.regrasp import Regrasp, grasp_on_cable, regrasp


def _end_grasp(cell: SimCell, vertex: int = 4) -> Action:
    """A jaw grasp across the trunk at ``vertex`` (12 cm from its connector end; at 9 cm
    the jaws closed on the end connector too, with wrist readings above 100 N)."""
    return across_trunk(cell, vertex)


def _run(
    spec: Regrasp, vertex: int = 4, seed: int = 12, shape: str = "harness_120"
) -> tuple[SimCell, dict, dict, np.ndarray]:
    """harness_120 alone in the bin (seed 12: grasped 0.49 m from its trunk's middle, it
    hangs below the jaws), regrasped from a jaw grasp at trunk ``vertex``.

    With T-shaped ends the jaws at vertex 4 held the harness on 16 of seeds 0-33 (on the
    others ``across_trunk``'s grasp closed beside the cable: on seed 2 the trunk's start lay
    up the bin's wall and the jaws jammed against it); the default regrasp took it on 15 of
    those 16 (on seed 17 the support's slide knocked the short end and the harness fell),
    the regrasp before 2026-12-24 (fifteenth session) on 10."""
    cell = SimCell()
    cell.reset(f"{shape}:1", seed=seed)
    res: dict = {}
    seen: list[np.ndarray] = []

    def grab(c: SimCell) -> None:
        seen.append(np.r_[c.data.qpos[c.idx.main_qpos()], c.data.qpos[c.idx.support.qpos]])

    def after(c: SimCell, tr: motion.Trace) -> dict:
        res["before"] = grasp_on_cable(c, 0)
        c.frame_callback, c.frame_every = grab, 5
        out = regrasp(c, tr, spec)
        c.frame_callback = None
        res["after"] = grasp_on_cable(c, 0)
        res["main_end"] = joints.main_joints(c)
        res["support_end"] = c.data.qpos[c.idx.support.qpos].copy()
        return out

    action = _end_grasp(cell, vertex)
    info = grasp.jaw_grasp(cell, action, motion.Trace.start(cell), after_grasp=after)
    return cell, info["regrasp"], res, np.array(seen)


@pytest.mark.slow
def test_regrasp_moves_the_grasp_from_the_end_towards_the_middle() -> None:
    """With the thesis's offsets (0.03, 0.15, 0.08 m) the grasp moves about 0.28 m along the
    trunk, from 0.49 m to 0.20 m from its middle; the wrist reads the harness's weight
    before (3 %) and after (5 %); the spin's torques choose the pose with the cable's weight on
    the support's side (+x); every joint stays in range; the support ends parked and the
    main wrist straight."""
    cell, info, res, seen = _run(Regrasp())
    weight = get_harness("harness_120").mass * 9.81
    assert info["ok"] and info["support_tied"] == [0] and info["pinch_tied"] == [0]
    assert res["before"]["cable"] == 0 and res["before"]["to_middle"] > 0.45
    assert info["support_tries"] == 1 and info["main_tries"] == 1
    assert res["after"]["cable"] == 0
    assert res["after"]["to_middle"] < res["before"]["to_middle"] - 0.2
    assert info["fz"] == pytest.approx(weight, rel=0.03)
    # after the handback 0.7 % heavy on seed 12 (3.4 % light on seed 2 with bullet ends)
    assert info["fz_after"] == pytest.approx(weight, rel=0.05)
    # the torque decision: the smaller world T_y is the pose with the cable towards +x
    assert min(info["torque_y"]) < 0 < max(info["torque_y"])
    assert info["long_dx"] > 0.0
    # joint ranges (the generator checks its targets; the servos stay inside them)
    gr, sup = cell.cfg.gripper, cell.cfg.support
    main = joints.main_limits(cell)
    for j, lim in enumerate((*main, *sup.limits())):
        assert lim.lower - 1e-3 <= seen[:, j].min() and seen[:, j].max() <= lim.upper + 1e-3
    assert seen[:, 4].min() < -1.5  # the main wrist turned sideways (theta_4 = -pi/2)
    # end poses: the support parked, the main wrist straight under its carriage
    assert np.allclose(res["support_end"], [*sup.park, 0.0], atol=1e-9)
    assert np.abs(res["main_end"][3:5]).max() < 0.01
    assert gr.wrist is not None


@pytest.mark.slow
def test_a_longer_slide_takes_the_harness_at_its_middle() -> None:
    """Sliding 0.40 m down the cable before closing, the support hands the harness back
    within 0.1 m (along the cables) of the trunk's middle."""
    _, info, res, _ = _run(Regrasp(slide=0.40))
    assert info["ok"]
    assert res["after"]["to_middle"] < 0.1


@pytest.mark.slow
def test_when_a_gripper_closes_on_nothing_it_opens_and_feels_on() -> None:
    """A first search depth 0.15 m short: the support's jaws (0.15 m out along +x) close on
    nothing, it backs out and sweeps in at the next depth (0) and takes the cable; the main
    arm's (0.15 m short along -x) close on nothing too, it opens and takes the harness at
    the next depth (seed 12; seeds 5 and 7 alike)."""
    _, info, res, _ = _run(Regrasp(search=(0.15, 0.0)))
    assert info["support_tries"] == 2 and info["main_tries"] == 2
    assert info["ok"] and info["main_held"] == [0] and info["support_sides"] == 1
    assert res["after"]["to_middle"] < res["before"]["to_middle"] - 0.2


@pytest.mark.slow
def test_when_the_support_misses_the_main_arm_keeps_the_harness() -> None:
    """Seed 10's torques choose the pose whose +x side holds only the short end (the long
    part leaves the jaws towards -x, ``long_dx``): with one try and one side the support
    closes on nothing (its finger positions tell), gives up, and the main arm still holds
    the harness (failure mode C of the thesis, without a drop)."""
    _, info, res, _ = _run(Regrasp(search=(0.0,), both_sides=False), seed=10)
    weight = get_harness("harness_120").mass * 9.81
    assert info["long_dx"] < 0.0
    assert not info["ok"] and info["support_tries"] == 1 and info["support_held"] == []
    assert info["support_sides"] == 1
    assert info["held_after"] == [0] and info["fz_after"] == pytest.approx(weight, rel=0.03)
    assert res["after"]["s"] == pytest.approx(res["before"]["s"], abs=0.03)


@pytest.mark.slow
def test_when_one_side_holds_nothing_the_support_tries_the_other() -> None:
    """The same grasp with ``both_sides``: after the miss the main wrist turns to the other
    pose, the support finds the cable there at its first try and the grasp moves to 0.21
    m from the trunk's middle (from 0.48; with three tries on the first side instead, the
    support's deepest sweep caught a loop and the grasp moved only to 0.41)."""
    _, info, res, _ = _run(Regrasp(search=(0.0,)), seed=10)
    assert info["ok"] and info["support_sides"] == 2 and info["support_tries"] == 2
    assert res["after"]["to_middle"] < res["before"]["to_middle"] - 0.2


@pytest.mark.slow
def test_a_main_arm_that_misses_three_times_straightens_within_its_range() -> None:
    """Held at trunk vertex 8 on seed 13 the support takes the cable, the main arm closes on
    nothing at all three depths (the last 0.09 m out along +x) and the harness falls: the
    regrasp reports it (not ok, nothing held, no load) and the main arm straightens its
    wrist inside its carriage's range (it asked for x 0.255 m of -0.2..0.2 before)."""
    cell, info, _, _ = _run(Regrasp(), vertex=8, seed=13)
    assert info["support_held"] == [0] and info["main_tries"] == 3 and info["main_held"] == []
    assert not info["ok"] and info["held_after"] == [] and abs(info["fz_after"]) < 0.05
    lim = joints.main_limits(cell)[0]
    assert lim.lower <= joints.main_joints(cell)[0] <= lim.upper


def test_regrasp_needs_its_arms_and_sane_offsets() -> None:
    with pytest.raises(UntwineError, match="2 cm"):
        Regrasp(below_main=0.0)
    with pytest.raises(UntwineError, match="slide"):
        Regrasp(slide=-1.0)
    cell = SimCell()
    cell.reset_empty(["u_bolt:1"])
    with pytest.raises(UntwineError, match="support arm"):
        regrasp(cell, motion.Trace.start(cell))


@pytest.mark.parametrize(
    "name", ["below_main", "slide", "pull", "below_support", "settle", "approach", "reach"]
)
def test_each_regrasp_offset_lies_in_0_to_3(name: str) -> None:
    low = 0.02 if name in ("below_main", "below_support") else 0.0
    assert getattr(Regrasp(**{name: low}), name) == low
    assert getattr(Regrasp(**{name: 3.0}), name) == 3.0
    for bad in (-0.001, 3.001, float("nan"), float("inf")):
        with pytest.raises(
            UntwineError, match=rf"^regrasp {name} must lie in 0..3 \(m or s\), got "
        ):
            Regrasp(**{name: bad})


def test_the_support_s_reach_cage_and_search_are_checked() -> None:
    assert Regrasp(past=-0.045).past == -0.045 and Regrasp(cage=None).cage is None
    for kw, msg in (
        ({"past": -0.05}, r"^regrasp past must lie in -0\.045\.\.0\.5 m, got -0\.05$"),
        ({"past": float("nan")}, r"^regrasp past must lie in"),
        ({"cage": 0.031}, r"^regrasp cage must be None or lie in 0\.\.0\.03 m, got 0\.031$"),
        ({"cage": -0.001}, r"^regrasp cage must be None"),
        ({"search": ()}, r"^regrasp search needs at least one try$"),
    ):
        with pytest.raises(UntwineError, match=msg):
            Regrasp(**kw)


def test_the_grippers_keep_2_cm_between_their_jaws() -> None:
    for kw in ({"below_main": 0.0199}, {"below_support": 0.0199}):
        with pytest.raises(
            UntwineError, match=r"^the two grippers need at least 2 cm between their jaws$"
        ):
            Regrasp(**kw)


@pytest.fixture(scope="module")
def cell() -> SimCell:
    """An empty harness cell with one harness_45 (its arms and the harness at rest): the
    fast tests below set joint values on it and read, they do not simulate."""
    c = SimCell()
    c.reset_empty(["harness_45:1"])
    return c


def test_a_gripper_closed_to_less_than_a_cable_radius_holds_nothing(cell: SimCell) -> None:
    """What a real gripper knows from its finger positions: the gap between the pads is the
    opening less both fingers' travel; under the thinnest cable's radius, nothing is held."""
    from untwine.sim.primitives.regrasp import _closed_on_nothing

    r = get_harness("harness_45").radius
    fq = cell.idx.finger_qpos
    full = cell.cfg.gripper.model.max_opening
    for gap, empty in ((r - 1e-4, True), (r + 1e-4, False), (0.01, False), (0.0, True)):
        cell.data.qpos[fq] = 0.5 * (full - gap)
        assert _closed_on_nothing(cell, fq) is empty


def _tool_at(cell: SimCell, p: np.ndarray) -> None:
    """The main fingertips at ``p`` (the wrist straight: the carriage is the tip)."""
    import mujoco

    cell.data.qpos[cell.idx.main_qpos()] = [p[0], p[1], p[2], 0.0, 0.0, 0.0]
    mujoco.mj_forward(cell.model, cell.data)


def test_where_the_fingertips_hold_a_cable_in_rest_lengths(cell: SimCell) -> None:
    """harness_45 at rest (trunk 0.45 m, 16 vertices 3 cm apart; a 0.12 m branch of 4
    vertices from 0.20 m): the tips at trunk vertex 5 hold the trunk 0.15 m from its start,
    0.075 m from its middle; half way to vertex 6, 0.165 m; 1 cm beside the cable, 1 cm
    away; at the branch's vertex 2, the branch 0.08 m out, 0.025 + 0.08 m from the middle."""
    from untwine.sim.harness_model import vertex_positions

    trunk, branch = vertex_positions(cell.data, cell.idx.harnesses[0])
    _tool_at(cell, trunk[5])
    g = grasp_on_cable(cell, 0)
    assert g["cable"] == 0 and g["distance"] < 1e-9
    assert g["s"] == pytest.approx(0.15, abs=1e-4) and g["to_middle"] == pytest.approx(
        0.075, abs=1e-4
    )
    _tool_at(cell, 0.5 * (trunk[5] + trunk[6]) + [0.0, 0.0, 0.01])
    g = grasp_on_cable(cell, 0)
    assert g["s"] == pytest.approx(0.165, abs=1e-4) and g["distance"] == pytest.approx(
        0.01, abs=1e-6
    )
    _tool_at(cell, branch[2])
    g = grasp_on_cable(cell, 0)
    assert g["cable"] == 1 and g["s"] == pytest.approx(0.08, abs=1e-4)
    assert g["to_middle"] == pytest.approx(0.025 + 0.08, abs=1e-4)


def test_the_long_part_s_side_is_the_first_9_cm_beyond_the_grasp(cell: SimCell) -> None:
    """Held half way between trunk vertices 5 and 6 (0.165 m of 0.45), the longer part runs
    to the trunk's end: its vertices 1.5, 4.5 and 7.5 cm on (6, 7, 8) give the mean x from
    the tips; half way between 11 and 12 (0.345 m), it runs back to the start (11, 10, 9)."""
    from untwine.sim.harness_model import vertex_positions
    from untwine.sim.primitives.regrasp import _long_side

    trunk, _ = vertex_positions(cell.data, cell.idx.harnesses[0])
    for a, near in ((5, [6, 7, 8]), (11, [11, 10, 9])):
        tip = 0.5 * (trunk[a] + trunk[a + 1])
        _tool_at(cell, tip)
        assert _long_side(cell, 0) == pytest.approx(trunk[near, 0].mean() - tip[0], abs=1e-6)
    # on the 0.12 m branch, 0.07 m out: the longer part runs back to the junction, whose
    # vertex (0.07 m away) is within the 9 cm
    _, branch = vertex_positions(cell.data, cell.idx.harnesses[0])
    tip = branch[1] + 0.75 * (branch[2] - branch[1])
    _tool_at(cell, tip)
    assert grasp_on_cable(cell, 0)["cable"] == 1
    assert _long_side(cell, 0) == pytest.approx(branch[[0, 1], 0].mean() - tip[0], abs=1e-6)


def test_the_support_s_free_moves_take_the_time_of_its_slowest_joint(cell: SimCell) -> None:
    """Slides at 0.5 m/s, the yaw at pi rad/s: the longest of the joints' times."""
    from untwine.sim.primitives.regrasp import _free_time

    a = np.array([0.6, 0.0, 0.4, 0.0])
    assert _free_time(cell, a, a + [0.5, 0.0, 0.0, 0.0]) == pytest.approx(1.0)
    assert _free_time(cell, a, a - [0.0, 0.25, 0.0, 0.0]) == pytest.approx(0.5)
    assert _free_time(cell, a, a + [0.0, 0.0, 0.1, np.pi]) == pytest.approx(1.0)
    assert _free_time(cell, a, a + [0.1, 0.2, 0.3, 0.0]) == pytest.approx(0.6)
    assert _free_time(cell, a, a) == 0.0


def _support_cell(cables: dict[int, np.ndarray], yaw: float = 0.0) -> SimpleNamespace:
    """What :func:`tie_support` reads of a cell, without the simulator: a support hand at
    (0.3, 0.1, 0.5) turned ``yaw`` about z, two pinch connects (equalities 2 and 3), and
    one cable per harness with vertices ``P`` given in the hand's frame (bodies from 2 on)."""
    n = 2 + sum(len(P) for P in cables.values())
    hand = np.array([0.3, 0.1, 0.5])
    c, s = np.cos(yaw), np.sin(yaw)
    R = np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])
    xpos = np.zeros((n, 3))
    xmat = np.tile(np.eye(3).ravel(), (n, 1))
    xpos[1], xmat[1] = hand, R.ravel()
    harnesses, b = {}, 2
    for i, P in cables.items():
        ids = np.arange(b, b + len(P))
        xpos[ids] = hand + np.asarray(P) @ R.T
        b += len(P)
        harnesses[i] = SimpleNamespace(cable_bodies=[ids], spec=SimpleNamespace(radius=0.005))
    gripper = SimpleNamespace(finger_length=0.045, model=SimpleNamespace(finger_width=0.01))
    return SimpleNamespace(
        model=SimpleNamespace(eq_obj2id=np.zeros(4, int), eq_data=np.full((4, 11), 7.0)),
        data=SimpleNamespace(xpos=xpos, xmat=xmat, eq_active=np.zeros(4, bool)),
        idx=SimpleNamespace(
            support=SimpleNamespace(hand_body=1, pinches=[2, 3]), harnesses=harnesses
        ),
        cfg=SimpleNamespace(gripper=gripper),
    )


def _hanging(x: float = 0.0, z: float = -0.04) -> np.ndarray:
    """A cable along the pads' width (hand y) at ``x`` across the jaws, ``z`` down the
    fingers (their zone: 2 to 6.5 cm below the hand); its edge 2-3 crosses the jaws' centre
    line 60 % of the way (y from -12 to 8 mm)."""
    y = np.array([-0.05, -0.03, -0.012, 0.008, 0.028])
    return np.stack([np.full(5, x), y, np.full(5, z)], axis=1)


@pytest.mark.parametrize("yaw", [0.0, 0.7])
def test_the_support_ties_the_edge_that_crosses_its_jaws(yaw: float) -> None:
    """The edge nearest the jaws' centre line is edge 2-3 (the one that crosses it), not
    3-4, whose first vertex is nearer (8 mm) than edge 2-3's (12 mm): the edges are sampled
    along their length. Both connects get its two vertices in the hand's frame."""
    from untwine.sim.primitives.regrasp import tie_support

    P = _hanging()
    cell = _support_cell({0: P}, yaw)
    assert tie_support(cell, [0]) == [0]
    assert list(cell.model.eq_obj2id[2:]) == [2 + 2, 2 + 3]
    assert np.allclose(cell.model.eq_data[2, :3], P[2])
    assert np.allclose(cell.model.eq_data[3, :3], P[3])
    assert not cell.model.eq_data[2:, 3:].any() and (cell.model.eq_data[:2] == 7.0).all()
    assert list(cell.data.eq_active) == [False, False, True, True]


def test_the_support_ties_only_the_first_harness_it_holds() -> None:
    """Its two connects hold one edge: with two harnesses between its pads it ties the first
    held (the second's edge would take the same connects)."""
    from untwine.sim.primitives.regrasp import tie_support

    cell = _support_cell({0: _hanging(0.002), 1: _hanging(-0.002)})
    assert tie_support(cell, [1, 0]) == [1]
    assert list(cell.model.eq_obj2id[2:]) == [7 + 2, 7 + 3]  # harness 1's bodies: 7 to 11
    assert tie_support(cell, []) == [] and tie_support(cell, [5]) == []


def test_the_support_ties_nothing_outside_its_pads() -> None:
    """Within half a finger's width and two radii (15 mm) of the centre line, at the
    fingers' height; not 16 mm off, nor above the fingers (1 cm below the hand), nor
    without connects."""
    from untwine.sim.primitives.regrasp import tie_support

    assert tie_support(_support_cell({0: _hanging(0.014)}), [0]) == [0]
    for far in (_hanging(0.016), _hanging(0.0, z=-0.004)):
        cell = _support_cell({0: far})
        assert tie_support(cell, [0]) == [] and not cell.data.eq_active.any()
    cell = _support_cell({0: _hanging()})
    cell.idx.support.pinches = []
    assert tie_support(cell, [0]) == []
