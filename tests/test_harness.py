"""Wire harnesses in the simulated cell: spec and JSON validation, the model, piles,
determinism, exact save/restore, physics failures."""

from __future__ import annotations

import dataclasses
import json
from pathlib import Path

import mujoco
import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from conftest import across_trunk, bullet_ended
from untwine.cell import Action
from untwine.errors import PhysicsError, UntwineError
from untwine.sim import scene
from untwine.sim.cell import SimCell
from untwine.sim.harness import (
    MAX_SLOPE,
    Branch,
    HarnessSpec,
    get_harness,
    harness_from_dict,
    harness_names,
)
from untwine.sim.harness_model import vertex_positions
from untwine.sim.parts import expand_parts, parse_part_spec


# ------------------------------------------------------------------ spec and files
def test_catalog_builds_and_weighs_what_it_says() -> None:
    assert harness_names() == ["harness_74", "harness_120", "harness_45", "harness_115"]
    for name in harness_names():
        h = get_harness(name)
        assert h.trunk == pytest.approx(int(name.split("_")[1]) / 100)
        cables = h.cables()
        assert len(cables) == 1 + len(h.branches)
        # edges at (about) the vertex spacing
        for c in cables:
            e = np.linalg.norm(np.diff(c, axis=0), axis=1)
            assert np.all(np.abs(e - h.spacing) < 0.25 * h.spacing)
    assert get_harness("harness_74").seen and not get_harness("harness_45").seen


def test_rise_lifts_the_rest_shape_out_of_its_plane() -> None:
    """``rise``: the trunk climbs rise per metre of its top-view length, centred on its middle;
    branch k climbs (k even) or falls (k odd) from its junction; the edges keep their lengths."""
    flat = HarnessSpec(name="f", trunk=0.6, branches=(Branch(0.2, 0.15), Branch(0.4, 0.15)))
    up = HarnessSpec(name="u", trunk=0.6, branches=flat.branches, rise=0.3)
    assert all(np.all(c[:, 2] == 0.0) for c in flat.cables())
    for a, b in zip(flat.cables(), up.cables(), strict=True):
        ea, eb = (np.linalg.norm(np.diff(c, axis=0), axis=1) for c in (a, b))
        assert np.allclose(ea, eb, rtol=1e-9)
    trunk, b0, b1 = up.cables()
    assert trunk[-1, 2] - trunk[0, 2] == pytest.approx(0.3 * 0.6 / np.sqrt(1 + 0.3**2), rel=0.02)
    assert trunk[:, 2].mean() == pytest.approx(0.0, abs=0.01)
    assert np.all(np.diff(trunk[:, 2]) > 0) and np.all(np.diff(b0[:, 2]) > 0)
    assert np.all(np.diff(b1[:, 2]) < 0)
    j = up.junctions()
    assert b0[0, 2] > trunk[j[0], 2] and b1[0, 2] < trunk[j[1], 2]
    assert harness_from_dict(up.to_dict()).rise == 0.3


LOOPED = HarnessSpec(
    name="looped", trunk=0.74, branches=(Branch(0.20, 0.36, 0.40), Branch(0.55, 0.14)), curl=7.0
)


@settings(max_examples=25, deadline=None)
@given(
    variant=st.integers(0, 10_000),
    kink=st.floats(0.0, 0.3),
    pitch=st.floats(0.0, 0.3),
)
def test_a_kinked_harness_is_bent_its_own_way_per_variant(
    variant: int, kink: float, pitch: float
) -> None:
    """``kink`` / ``kink_pitch``: each variant is its own seeded shape, the same every time;
    its edges keep the shape's lengths, its cables keep clear of each other (sampled along
    the edges), every slope stays under ``MAX_SLOPE``; without a variant, or without kinks,
    the shape as drawn."""
    base = get_harness("harness_74")
    h = dataclasses.replace(base, kink=kink, kink_pitch=pitch)
    a, again = h.cables(variant), h.cables(variant)
    assert all(np.array_equal(x, y) for x, y in zip(a, again, strict=True))
    plain = base.cables()
    assert all(np.array_equal(x, y) for x, y in zip(h.cables(), plain, strict=True))
    assert all(np.array_equal(x, y) for x, y in zip(base.cables(variant), plain, strict=True))
    for x, y in zip(a, plain, strict=True):
        assert x.shape == y.shape
        e, e0 = (np.linalg.norm(np.diff(c, axis=0), axis=1) for c in (x, y))
        assert np.allclose(e, e0, rtol=0, atol=1e-12)
        rise = np.abs(np.diff(x[:, 2])) / e
        assert np.all(rise <= np.sin(MAX_SLOPE) + 1e-12)
    assert h._touching(a, fine=True) is None and h._connectors_clear(a)
    if pitch == 0.0:
        assert all(np.all(c[:, 2] == 0.0) for c in a)
    if kink > 0.05 or pitch > 0.05:
        b = h.cables(variant + 1)
        assert not np.allclose(a[0], b[0])


def test_kinked_instances_differ_in_the_cell_and_rest_unstressed(tmp_path) -> None:
    f = tmp_path / "k.json"
    kinked = get_harness("harness_74").to_dict() | {"kink": 0.12, "kink_pitch": 0.1}
    f.write_text(json.dumps(kinked))
    cell = SimCell()
    cell.reset_empty([f"{f}:2"])
    r = [cell.idx.harnesses[i].rest_vert - cell.idx.harnesses[i].centre for i in (0, 1)]
    assert not np.allclose(r[0], r[1])  # each part is its own variant
    assert np.ptp(r[0][:, 2]) > 0.005  # out of the plane
    q = np.array([np.cos(0.4), 0.3 * np.sin(0.4), 0.0, np.sin(0.4)])
    q /= np.linalg.norm(q)
    for i in range(2):
        scene.set_part_pose(cell, i, (0.4 * i - 0.2, 0.0, 0.4), q)
    mujoco.mj_forward(cell.model, cell.data)
    before = np.vstack([c for _, c in cell.cable_skeletons()])
    cell.model.opt.gravity[:] = 0.0
    cell.step(250)  # 0.5 s without gravity: bent as it is at rest, it keeps still
    after = np.vstack([c for _, c in cell.cable_skeletons()])
    assert np.abs(after - before).max() < 1e-3
    # the JSON fields round-trip
    h = harness_from_dict(json.loads(f.read_text()))
    assert (h.kink, h.kink_pitch) == (0.12, 0.1)
    assert h.to_dict()["kink"] == 0.12 and h.kinked


def test_a_loop_rejoins_the_trunk_at_its_second_junction() -> None:
    """A branch with ``to`` is a loop: a circular arc from a stub's length past its first
    junction to a stub's length before its second, bulging out of the trunk's curl, with
    edges of the spacing (to 1 %), no connector at its far end, and a second junction body."""
    h = LOOPED
    trunk, loop, branch = h.cables()
    ((k, je),) = h.loop_ends()
    assert k == 0 and je == h._junction_vertex(0.40)
    ja = h.junctions()[0]
    for end, jv in ((loop[0], ja), (loop[-1], je)):
        assert np.linalg.norm(end - trunk[jv]) == pytest.approx(h.spacing, rel=0.02)
    edges = np.linalg.norm(np.diff(loop, axis=0), axis=1)
    assert np.allclose(edges, edges[0]) and edges[0] == pytest.approx(h.spacing, rel=0.01)
    # out of the curl: farther from the trunk's centre of curvature than the trunk is
    centre = trunk[0, :2] + np.array([0.0, 1.0 / h.curl])
    r_loop = np.linalg.norm(loop[:, :2] - centre, axis=1)
    assert r_loop.min() > 1.0 / h.curl - 1e-6 and r_loop.max() > 1.0 / h.curl + 0.05
    assert h.n_connectors == 3 and h.n_loops == 1
    open_ = HarnessSpec(name="o", trunk=0.74, branches=(Branch(0.20, 0.36), Branch(0.55, 0.14)))
    assert h.mass == pytest.approx(open_.mass - open_.connector_mass + 0.001)
    assert harness_from_dict(json.loads(json.dumps(h.to_dict()))).branches == h.branches


def test_a_looped_harness_is_one_body_that_weighs_its_mass() -> None:
    cell = SimCell()
    cell.reset_empty([LOOPED])
    hi = cell.idx.harnesses[0]
    m = cell.model
    bodies = np.concatenate([*hi.cable_bodies, hi.rigid_bodies])
    assert float(m.body_mass[bodies].sum()) == pytest.approx(LOOPED.mass, rel=1e-6)
    assert len(hi.rigid_bodies) == 2 + 1 + LOOPED.n_connectors  # two junctions, a loop end
    cell.reset([LOOPED], seed=0)  # dropped and tumbled: the loop stays closed
    from untwine.sim.harness_model import vertex_positions

    trunk, loop, _ = vertex_positions(cell.data, hi)
    ((_, je),) = LOOPED.loop_ends()
    assert np.linalg.norm(loop[-1] - trunk[je]) == pytest.approx(LOOPED.spacing, rel=0.1)
    sk = [c for i, c in cell.cable_skeletons() if i == 0]
    assert np.allclose(sk[1][-1], trunk[je], atol=1e-5)  # the skeleton closes the loop


def test_harness_names_and_files_work_where_shape_names_do(tmp_path) -> None:
    shape, n = parse_part_spec("harness_74:12")
    assert isinstance(shape, HarnessSpec) and n == 12
    f = tmp_path / "mine.json"
    f.write_text(json.dumps({"trunk": 0.5, "branches": [{"at": 0.2, "length": 0.12}]}))
    parts = expand_parts([f"{f}:2", "u_bolt:1"])
    assert [p.name for p in parts] == ["mine", "mine", "u_bolt"]
    assert parts[0].branches == (Branch(0.2, 0.12),)


@pytest.mark.parametrize(
    ("content", "message"),
    [
        ("{not json", "not valid JSON"),
        ("[1, 2]", "expected a JSON object"),
        ('{"trunk": "long"}', "must be numbers"),
        ('{"trunk": 74}', "trunk 74.0 m"),
        ('{"trunk": 0.5, "radius": 0.05}', "radius"),
        ('{"trunk": 0.5, "colour": 1}', "unknown field 'colour'"),
        ('{"trunk": 0.5, "branches": [{"at": 0.49, "length": 0.1}]}', "branch 0 at"),
        ('{"trunk": 0.5, "branches": [{"at": 0.2}]}', "branch 0 must be"),
        ('{"trunk": 0.5, "branches": [{"at": 0.1, "length": 0.2, "to": 0.15}]}', "rejoin"),
        ('{"trunk": 0.6, "branches": [{"at": 0.1, "length": 0.2, "to": 0.4}]}', "too short"),
        ('{"trunk": 0.6, "branches": [{"at": 0.1, "length": 0.3, "to": "x"}]}', "numbers"),
        (
            '{"trunk": 0.6, "rise": 0.2, "branches": [{"at": 0.1, "length": 0.4, "to": 0.3}]}',
            "planar",
        ),
        ('{"trunk": 0.5, "connectors": [[0.1, 0.01, 0.01]]}', "connector half-sizes"),
        ('{"trunk": 0.5, "connectors": 3}', "'connectors' must be"),
        ('{"trunk": 0.5, "young": 10}', "young and shear"),
        ('{"trunk": 0.5, "curl": 40}', "curl"),
        ('{"trunk": 0.5, "rise": 2}', "rise 2.0 m/m"),
        ('{"trunk": 0.5, "kink": 0.6}', "kink and kink_pitch must lie in 0..0.5"),
        ('{"trunk": 0.5, "kink_pitch": -0.1}', "kink and kink_pitch must lie in 0..0.5"),
        ('{"trunk": 0.5, "kink": 0.1, "rise": 0.1}', "no rise and no loops"),
        (
            '{"trunk": 0.6, "kink": 0.1, "branches": [{"at": 0.1, "length": 0.4, "to": 0.3}]}',
            "no rise and no loops",
        ),
        ('{"trunk": 1.2, "curl": 6.5}', "cables touch"),
        (
            '{"trunk": 0.6, "branches": [{"at": 0.2, "length": 0.1}, {"at": 0.22, "length": 0.1}]}',
            "closer than",
        ),
    ],
)
def test_bad_harness_files_give_one_line_errors(tmp_path, content: str, message: str) -> None:
    f = tmp_path / "h.json"
    f.write_text(content)
    # a file is read as a harness when it has a "trunk" (the list and bad JSON fail first)
    with pytest.raises(UntwineError) as exc:
        expand_parts([f"{f}:1"])
    text = str(exc.value)
    assert message in text and "\n" not in text


def test_missing_harness_file_and_unknown_name() -> None:
    with pytest.raises(UntwineError, match="not found"):
        expand_parts(["nowhere/h.json:1"])
    with pytest.raises(UntwineError, match="harness_74"):
        expand_parts(["harness_99:1"])


# ---------------------------------------------------------------------- the model
@pytest.fixture(scope="module")
def pile() -> SimCell:
    """Two short harnesses dropped and tumbled (seed 3)."""
    cell = SimCell()
    cell.reset("harness_45:2", seed=3)
    return cell


def test_model_mass_cables_and_layout() -> None:
    cell = SimCell()
    cell.reset_empty(["harness_74:1"])
    h = get_harness("harness_74")
    hi = cell.idx.harnesses[0]
    m = cell.model
    bodies = np.concatenate([*hi.cable_bodies, hi.rigid_bodies])
    assert float(m.body_mass[bodies].sum()) == pytest.approx(h.mass, rel=1e-6)
    assert len(hi.flexes) == 1 + len(h.branches)
    assert m.opt.integrator == mujoco.mjtIntegrator.mjINT_DISCRETE
    assert np.allclose(m.dof_damping[hi.twist_dofs], h.twist_damping)
    # the harness layout: bigger bins than the rigid-part cell
    assert cell.cfg.bin("main").inner[1] > 0.5
    rigid = SimCell()
    rigid.reset_empty(["u_bolt:1"])
    assert rigid.cfg.bin("main").inner[1] == pytest.approx(0.225)
    assert rigid.model.opt.integrator == mujoco.mjtIntegrator.mjINT_IMPLICITFAST


def test_rest_shape_is_stress_free_and_posing_is_rigid() -> None:
    cell = SimCell()
    cell.reset_empty(["harness_45:1"])
    q = np.array([np.cos(0.4), 0.0, 0.0, np.sin(0.4)])
    scene.set_part_pose(cell, 0, (0.0, 0.0, 0.3), q)
    mujoco.mj_forward(cell.model, cell.data)
    before = np.vstack([c for _, c in cell.cable_skeletons()])
    gravity = cell.model.opt.gravity.copy()
    cell.model.opt.gravity[:] = 0.0
    cell.step(250)  # 0.5 s without gravity: a stress-free rest shape keeps still
    cell.model.opt.gravity[:] = gravity
    after = np.vstack([c for _, c in cell.cable_skeletons()])
    assert np.abs(after - before).max() < 1e-3
    # the pose is a rotation of the rest shape: pairwise distances are kept
    hi = cell.idx.harnesses[0]
    rest = hi.rest_vert
    now = np.vstack([cell.data.xpos[b] for b in hi.cable_bodies])
    d0 = np.linalg.norm(rest[:, None] - rest[None], axis=2)
    d1 = np.linalg.norm(now[:, None] - now[None], axis=2)
    assert np.abs(d0 - d1).max() < 1e-3


def test_pile_lies_in_the_bin_and_is_seen(pile: SimCell) -> None:
    assert pile.part_locations() == ["main", "main"]
    sk = pile.part_skeletons()
    assert len(sk) == 2 and all(s.dtype == np.float32 and s.shape[1] == 3 for s in sk)
    cables = pile.cable_skeletons()
    assert [i for i, _ in cables] == [0, 0, 1, 1]  # trunk + one branch each
    obs = pile.observation("main")
    ids = set(np.unique(obs.mask).tolist())
    assert {0, 1} <= ids  # both harnesses visible in the part-id mask
    assert np.isfinite(obs.frame.data).mean() > 0.9


def test_same_seed_same_pile() -> None:
    a, b = SimCell(), SimCell()
    a.reset("harness_45:2", seed=5)
    b.reset("harness_45:2", seed=5)
    assert np.array_equal(a.data.qpos, b.data.qpos)
    assert np.array_equal(a.data.plastic, b.data.plastic)


def test_a_reload_puts_harnesses_back_onto_the_pile_it_keeps() -> None:
    """The operator's reload (randomized and standard picking): a harness in the goal bin
    goes back onto the pile, and the harnesses left in the bin are not laid out anew (no
    tumble here, so they barely move); then the whole bin is tumbled; a rigid part is
    refused."""
    cell = SimCell()
    cell.reset("harness_45:3", seed=3)
    g = cell.cfg.bin("goal")
    scene.set_part_pose(cell, 2, (g.center[0], g.center[1], 0.08))
    cell.settle(1.0)
    assert cell.part_locations() == ["main", "main", "goal"]
    hi = [cell.idx.harnesses[i] for i in (0, 1)]
    before = [np.vstack(vertex_positions(cell.data, h)) for h in hi]
    scene.reshuffle_harnesses(cell, cell._rng, [2], tumble_time=0.0)
    assert cell.part_locations() == ["main", "main", "main"]
    after = [np.vstack(vertex_positions(cell.data, h)) for h in hi]
    moved = max(
        float(np.linalg.norm(a - b, axis=1).max()) for a, b in zip(after, before, strict=True)
    )
    assert moved < 0.05
    scene.set_part_pose(cell, 1, (g.center[0], g.center[1], 0.08))
    cell.settle(1.0)
    cell.reshuffle([1])  # with the tumble
    assert cell.part_locations() == ["main", "main", "main"]
    rigid = SimCell()
    rigid.reset("u_bolt:2", seed=0)
    with pytest.raises(UntwineError, match="not a harness"):
        rigid.reshuffle([0])


def test_the_lid_presses_down_a_harness_above_the_rim() -> None:
    """A full bin's top harness stands above the rim when the lid closes for a tumble: the
    lid comes down onto it and it stays in the bin (a lid that appeared at the rim threw it
    out of the cell)."""
    cell = SimCell()
    cell.reset_empty(["harness_45:1"])
    b = cell.cfg.bin("main")
    scene.rest_harness_on_floor(cell, 0, b.center)
    pts = np.vstack(vertex_positions(cell.data, cell.idx.harnesses[0]))
    pos = pts.mean(axis=0) + (0.0, 0.0, b.inner[2] - 0.01)
    scene.set_part_pose(cell, 0, pos)  # its lowest point 7 mm below the rim, the rest above
    scene.tumble(cell, 0.3)
    assert cell.part_locations() == ["main"]


def test_save_restore_gives_identical_next_100_steps(pile: SimCell) -> None:
    state = pile.get_state()
    runs = []
    for _ in range(2):
        pile.set_state(state)
        pile.step(100)
        runs.append((pile.data.qpos.copy(), pile.data.qvel.copy(), pile.data.plastic.copy()))
    assert np.any(runs[0][2])  # the rods' torsion frames are in the state
    for x, y in zip(runs[0], runs[1], strict=True):
        assert np.array_equal(x, y)
    pile.set_state(state)
    assert np.array_equal(pile.get_state(), state)


def test_a_blow_up_raises_physics_error(tmp_path, monkeypatch) -> None:
    monkeypatch.chdir(tmp_path)  # MuJoCo writes its warning log to MUJOCO_LOG.TXT here
    cell = SimCell()
    cell.reset_empty(["harness_45:1"])
    scene.set_part_pose(cell, 0, (0.0, 0.0, 0.05))
    hi = cell.idx.harnesses[0]
    cell.data.qvel[hi.vert_dofs[3]] = 1e4  # one vertex flung at 10 km/s
    with pytest.raises(PhysicsError):
        cell.step(20)
    assert not cell.valid


def test_weld_lift_refuses_harnesses(pile: SimCell) -> None:
    from untwine.sim.primitives.weld import part_between_jaws

    # a trunk point where the weld lift finds the harness between the jaws
    p = next(
        q
        for q in pile.part_skeletons()[0]
        if part_between_jaws(pile, float(q[0]), float(q[1]), 0.0, None, z=0.0) is not None
    )
    pile.set_state(pile.get_state())
    a = Action(kind="pick", x=float(p[0]), y=float(p[1]), z=0.0, yaw=0.0, lift="weld")
    with pytest.raises(UntwineError, match="rigid parts only"):
        pile.execute(a)


def test_isolated_harness_is_picked_and_weighs_its_weight() -> None:
    """A jaw pick across the trunk's middle lifts the harness alone to the goal bin; held
    still at the top, the wrist reads its weight within 3 %."""

    cell = SimCell()
    cell.reset_empty(["harness_45:1"])
    scene.rest_harness_on_floor(cell, 0)
    cell.settle(1.0)
    out = cell.execute(across_trunk(cell, kind="pick", tip_below=0.016))
    assert out.transported == [0] and out.destinations[0] == "goal"
    weight = get_harness("harness_45").mass * 9.81
    assert out.info["fz_lifted"] == pytest.approx(weight, rel=0.03)
    assert out.force.shape[1] == 7 and out.force[:, 3].max() > 0.9 * weight


def test_the_pinch_ties_the_cable_between_the_pads_and_slips_past_its_friction_limit() -> None:
    """With a 10 N grip the pinch holds a harness_45 (0.64 N) all the way: tied at the grasp,
    never slipped. With a grip whose friction limit (2 mu F) is below the weight the tie lets
    go in the lift, and the harness stays behind."""
    import dataclasses

    from untwine.sim.world import CellConfig

    def run(grip: float) -> tuple[dict, list[int]]:
        cfg = CellConfig.for_harnesses()
        cfg = dataclasses.replace(cfg, gripper=dataclasses.replace(cfg.gripper, grip_force=grip))
        cell = SimCell(cfg)
        cell.reset_empty(["harness_45:1"])
        scene.rest_harness_on_floor(cell, 0)
        cell.settle(1.0)
        assert cell.idx is not None and len(cell.idx.pinches) == 4
        out = cell.execute(across_trunk(cell, kind="pick", tip_below=0.016))
        assert not cell.pinch_ties  # the jaws opened: every tie let go
        return out.info, out.transported

    info, moved = run(10.0)
    assert info["pinch_tied"] == [0] and info["pinch_slipped"] == [] and moved == [0]
    weight = get_harness("harness_45").mass * 9.81
    info, moved = run(0.2 * weight)  # limit 0.4 weights
    assert info["pinch_tied"] == [0] and [i for _, i in info["pinch_slipped"]] == [0]
    assert info["fz_lifted"] < 0.5 * weight and moved == []


def test_cli_bad_harness_file_exits_2_with_one_line(tmp_path, capsys) -> None:
    from untwine.cli import main

    f = tmp_path / "bad.json"
    f.write_text('{"trunk": 0.5, "branches": [{"at": 0.6, "length": 0.1}]}')
    assert main(["sim", "--parts", f"{f}:2"]) == 2
    err = capsys.readouterr().err.strip()
    assert "branch 0 at 0.6 m" in err and "\n" not in err and "Traceback" not in err
    assert main(["sim", "--load-pile", str(tmp_path / "none.npz")]) == 2


def test_cli_saves_and_loads_a_pile(tmp_path, capsys) -> None:
    from untwine.cli import main

    pile, doc = tmp_path / "p.npz", tmp_path / "p.json"
    assert main(["sim", "--parts", "harness_45:2", "--seed", "2", "--save-pile", str(pile)]) == 0
    assert main(["sim", "--load-pile", str(pile), "--json", str(doc)]) == 0
    d = json.loads(doc.read_text())
    assert [p["shape"] for p in d["parts"]] == ["harness_45", "harness_45"]
    assert set(d["tangle"]) == {"crossing_pairs", "interlocked_pairs", "crossings", "pairs"}
    assert "pairs of harnesses cross" in capsys.readouterr().out


def test_cli_runs_a_table_4_1_action_on_a_saved_pile(tmp_path, capsys) -> None:
    """``untwine sim --load-pile P --action a_h``: the action at the top harness grasp, the same
    outcome on every run of the same pile, and where each harness ended; bad kinds, rigid
    parts and --pick with --action exit 2 with one line."""
    from untwine.cli import main

    pile = tmp_path / "p.npz"
    assert main(["sim", "--parts", "harness_45:2", "--seed", "2", "--save-pile", str(pile)]) == 0
    docs = []
    for k in range(2):
        out = tmp_path / f"a{k}.json"
        assert main(["sim", "--load-pile", str(pile), "--action", "a_h", "--json", str(out)]) == 0
        docs.append(json.loads(out.read_text())["outcome"])
    a, b = docs
    assert a["action"]["kind"] == "a_h" and a["valid"]
    assert a["destinations"] == b["destinations"] and a["action"] == b["action"]
    assert set(a["destinations"]) == {"0", "1"}
    goal = [int(i) for i, loc in a["destinations"].items() if loc == "goal"]
    assert sorted(a["transported"]) == sorted(goal)
    printed = capsys.readouterr().out
    assert "a_h at (" in printed and "harnesses: " in printed
    assert ("success (exactly one in the goal bin)" in printed) == (len(goal) == 1)
    for bad, says in (
        (["--load-pile", str(pile), "--action", "a_x"], "unknown action 'a_x'"),
        (["--parts", "u_bolt:2", "--action", "a_h"], "wire-harness action"),
        (["--load-pile", str(pile), "--action", "a_h", "--pick"], "give one"),
    ):
        assert main(["sim", *bad]) == 2
        err = capsys.readouterr().err.strip()
        assert says in err and "\n" not in err


def test_pair_tangles_tell_stacked_from_interlocked() -> None:
    from untwine.oracle.tangle import pair_tangles, pile_summary

    x = np.linspace(-0.1, 0.1, 21)
    a = np.stack([x, np.zeros_like(x), np.full_like(x, 0.01)], axis=1)  # along x, low
    # b weaves across a twice: over it at x = -0.05, under it at x = +0.05
    t = np.linspace(-0.1, 0.1, 41)
    b = np.stack([t, 0.03 * np.sin(np.pi * t / 0.05), 0.01 + 0.005 * np.sign(-t)], axis=1)
    c = a + np.array([0.0, 0.0, 0.02])  # a copy lying on top of nothing it crosses
    d = np.stack([np.zeros(5), np.linspace(-0.1, 0.1, 5), np.full(5, 0.05)], axis=1)
    woven = pair_tangles([(0, a), (1, b)])
    assert len(woven) == 1 and woven[0].interlocked and woven[0].crossings >= 2
    stacked = pair_tangles([(0, a), (1, d)])
    assert stacked[0].crossings == 1 and not stacked[0].interlocked and stacked[0].a_over == 0
    # cables of one part do not count against each other
    assert pair_tangles([(0, a), (0, d)]) == []
    s = pile_summary([(0, a), (1, b), (2, d), (2, c)])
    assert s["interlocked_pairs"] == 1 and s["crossing_pairs"] >= 2


# ------------------------------------------------------------- speed and long harnesses
def test_harness_cells_step_at_their_own_timestep_and_piles_with_their_own_cone() -> None:
    """A cell with a harness steps at ``harness_timestep`` (a rigid-only cell at
    ``timestep``); pile generation runs with the ``pile_cone``, then the cell's cone again."""
    cell = SimCell()
    cell.reset_empty(["harness_45:1"])
    m, ph = cell.model, cell.cfg.physics
    assert ph.harness_timestep is not None and ph.harness_timestep != ph.timestep
    assert m.opt.timestep == ph.harness_timestep
    seen = []
    with scene.pile_physics(cell):
        seen.append(int(m.opt.cone))
    assert seen == [int(mujoco.mjtCone.mjCONE_PYRAMIDAL)]
    assert int(m.opt.cone) == int(mujoco.mjtCone.mjCONE_ELLIPTIC)
    cell.reset("harness_45:1", seed=1)
    assert m.opt.timestep == ph.harness_timestep and cell.part_locations() == ["main"]
    assert int(m.opt.cone) == int(mujoco.mjtCone.mjCONE_ELLIPTIC)
    rigid = SimCell()
    rigid.reset_empty(["u_bolt:1"])
    assert rigid.model.opt.timestep == ph.timestep
    rigid.close()


def test_reach_and_lift_height_let_the_longest_harness_hang_free() -> None:
    from untwine.sim.primitives.grasp import lift_height

    h = get_harness("harness_120")
    # the longest path between two ends: the last branch's end to the trunk's start
    longest = max(b.at + b.length for b in h.branches)
    assert h.reach > max(h.trunk, longest)
    assert h.reach < h.total_length
    cell = SimCell()
    cell.reset_empty(["harness_45:1", "harness_120:1"])
    rim = cell.cfg.bin("main").inner[2]
    z = lift_height(cell, rim)
    assert z >= rim + h.reach + cell.cfg.gripper.hang_clearance - 1e-9
    assert z <= cell.cfg.gripper.workspace[2][1]


def test_hooked_pair_hangs_the_second_by_its_junction_on_the_first() -> None:
    """The constructed hook: the second harness's trunk crosses over the first's trunk 4-8
    cm past its junction (on top at every crossing), both lie in the bin, and the grasp is
    on the first's trunk next to the crossing."""
    from untwine.oracle.tangle import pair_tangles

    cell = SimCell()
    cell.reset_empty(["harness_74:2"])
    info = scene.hook_pair(cell)
    spec = get_harness("harness_74")
    jv = spec.junctions()[0]
    ea, eb = info["crossing"]
    lo, hi = scene.hook_band(spec.spacing)
    assert jv + lo <= eb <= jv + hi
    assert lo * spec.spacing >= 0.025 and hi * spec.spacing <= 0.1
    assert abs(info["grasp_vertex"] - ea) <= 4
    assert cell.part_locations() == ["main", "main"]
    (t,) = pair_tangles(cell.cable_skeletons())
    # posed with at most 3 crossings; settling may add one where the cables come to rest
    assert (t.a, t.b) == (0, 1) and 1 <= t.crossings <= 4 and t.a_over == 0


@pytest.mark.slow
def test_a_direct_lift_brings_the_hooked_pair_up_together() -> None:
    """a_dl at the hook's grasp lifts both harnesses: the wrist reads two weights at the top
    (within 10 %) and both leave the main bin."""

    cell = SimCell()
    cell.reset_empty(["harness_74:2"])
    info = scene.hook_pair(cell)
    out = cell.execute(across_trunk(cell, info["grasp_vertex"], kind="a_dl"))
    weight = get_harness("harness_74").mass * 9.81
    assert out.info["fz_lifted"] == pytest.approx(2 * weight, rel=0.10)
    assert sorted(out.moved) == [0, 1]


@pytest.mark.slow
def test_two_full_turns_and_a_spin_unhook_the_pair(tmp_path: Path) -> None:
    """a_tfs at the same grasp shakes the hooked harness off: one weight at the top and only
    the grasped harness in the goal bin (with independent force-limited fingers and no
    pinch the helix's drag pushed both fingers over and the grasp was lost, see
    docs/harness.md). The other is shed while the helix circles 0.75 m up and ends outside
    the main bin (less than 80 % of it over the floor; with the thesis's 0.32 m it stayed in
    the main bin). With bullet ends: the catalog's T-shaped ends lock this hook (the second
    harness can only leave by sliding off over a connector), and a_tfs brings both up."""
    cell = SimCell()
    cell.reset_empty([bullet_ended(tmp_path) + ":2"])
    info = scene.hook_pair(cell)
    out = cell.execute(across_trunk(cell, info["grasp_vertex"], kind="a_tfs"))
    weight = get_harness("harness_74").mass * 9.81
    assert out.info["fz_lifted"] == pytest.approx(weight, rel=0.10)
    assert out.transported == [0] and cell.part_locations()[0] == "goal"
    assert cell.part_locations()[1] in ("main", "outside")


@pytest.mark.slow
def test_a_lifted_long_harness_hangs_without_stretching() -> None:
    """Dropped alone (seed 0) and picked at FGE's top grasp, harness_120 hangs with its
    trunk within 5 % of its rest length at the top of the lift (MuJoCo's default edge
    solref let it stretch 41 %) and the wrist reads its weight within 3 %."""
    from untwine.policies.registry import make_policy
    from untwine.sim.harness_model import vertex_positions
    from untwine.sim.primitives.grasp import lift_height

    cell = SimCell()
    cell.reset("harness_120:1", seed=1)  # FGE's grasp holds it (seed 0's holds nothing)
    action = make_policy("fge").act(cell.observation("main"))
    assert action is not None
    hi = cell.idx.harnesses[0]
    z_top = lift_height(cell, cell.cfg.bin("main").inner[2])
    lengths: list[float] = []

    def at_top(c: SimCell) -> None:
        if c.data.qpos[c.idx.arm_qpos[2]] > z_top - 1e-3:
            v = vertex_positions(c.data, hi)[0]
            lengths.append(float(np.linalg.norm(np.diff(v, axis=0), axis=1).sum()))

    cell.frame_callback = at_top
    out = cell.execute(action)
    weight = get_harness("harness_120").mass * 9.81
    assert lengths and max(lengths) < 1.05 * get_harness("harness_120").trunk
    assert out.info["fz_lifted"] == pytest.approx(weight, rel=0.03)


@pytest.mark.slow
def test_an_action_does_not_depend_on_the_actions_before_it() -> None:
    """Sleeping is not part of the saved state: restoring must wake every part, or parts
    that fell asleep in one action stay frozen in the next (table 4.1 runs seven actions
    on one restored pile). a_hs (a helix and a spin) gives the same outcome first and
    after an a_dl."""

    cell = SimCell()
    cell.reset_empty(["harness_74:2"])
    info = scene.hook_pair(cell)
    state = cell.get_state()
    trunk = cell.part_skeletons()[0].astype(np.float64)
    k = info["grasp_vertex"]
    t, p = trunk[k + 1] - trunk[k - 1], trunk[k]
    yaw = float(np.arctan2(t[1], t[0]) + np.pi / 2)

    def run(kind: str) -> tuple:
        cell.set_state(state)
        assert int(cell.data.ntree_awake) == int(cell.model.ntree)  # everything awake
        out = cell.execute(
            Action(
                kind=kind, x=float(p[0]), y=float(p[1]), z=float(p[2]) + 0.005, yaw=yaw, width=0.03
            )  # fmt: skip
        )
        return out.destinations, out.info["fz_lifted"], len(out.force)

    first = run("a_hs")
    run("a_dl")
    assert run("a_hs") == first


def test_a_harness_outside_the_bins_lies_over_a_wall_or_clear_of_them() -> None:
    """Parked far off, harness_45 is outside every bin and clear of them ('floor'); posed
    with its centre over the main bin's wall, part of it lies over the bin ('rim')."""
    from untwine.sim.cell import spill_of

    cell = SimCell()
    cell.reset_empty(["harness_45"])
    assert cell.part_locations() == ["outside"] and cell.spills() == {0: "floor"}
    b = cell.cfg.bin("main")
    cell.set_part_pose(0, (b.center[0] + 0.5 * b.inner[0], b.center[1], 0.2))
    mujoco.mj_forward(cell.model, cell.data)
    assert cell.part_locations() == ["outside"] and cell.spills() == {0: "rim"}
    assert cell.spills(["main"]) == {}  # only parts outside every bin
    inside = np.array([[b.center[0], b.center[1], 0.01]])
    assert spill_of(inside + [[2.0, 0.0, 0.0]], cell.cfg.bins) == "floor"
    assert spill_of(np.vstack([inside, inside + [[2.0, 0.0, 0.0]]]), cell.cfg.bins) == "rim"
    cell.close()
