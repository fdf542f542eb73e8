"""The supervisor on hand-made configurations with known answers (thesis 3.4.1, figs. 3.4, 3.5)."""

from __future__ import annotations

import json
import math

import numpy as np
import pytest

from untwine.errors import UntwineError
from untwine.oracle.crossings import (
    annotate,
    find_crossings,
    find_crossings_reference,
    view_directions,
)
from untwine.oracle.supervisor import SupervisorConfig, plan_pull, recog_tangle


def ring(centre, normal_axis: str, r: float = 0.03, n: int = 24) -> np.ndarray:
    """A closed circle of radius r; its plane is normal to world x, y or z."""
    a = np.linspace(0, 2 * math.pi, n, endpoint=False)
    c, s = r * np.cos(a), r * np.sin(a)
    z = np.zeros(n)
    pts = {"z": (c, s, z), "y": (c, z, s), "x": (z, c, s)}[normal_axis]
    return np.stack(pts, axis=1) + np.asarray(centre, float)


def rod(p, q, n: int = 6) -> np.ndarray:
    return np.linspace(np.asarray(p, float), np.asarray(q, float), n)


def test_interlocked_rings_each_have_both_signs() -> None:
    # chain links: a flat ring and a ring standing through it, tilted so the top view sees both
    a = ring((0, 0, 0.01), "z")
    b = ring((0.03, 0, 0.01), "y")
    tilt = np.radians(30)
    rot = np.array(
        [[1, 0, 0], [0, math.cos(tilt), -math.sin(tilt)], [0, math.sin(tilt), math.cos(tilt)]]
    )
    b = (b - (0.03, 0, 0.01)) @ rot.T + (0.03, 0, 0.01)
    ann = annotate([a, b], [True, True])
    assert ann.plus[0] >= 1 and ann.minus[0] >= 1
    assert ann.plus[1] >= 1 and ann.minus[1] >= 1
    assert sorted(ann.signs(0)) == sorted(-x for x in ann.signs(1))
    # linked rings: no translation frees either, so pull planning finds nothing and the
    # supervisor falls back to lifting the least-buried one (rule d)
    assert plan_pull([a, b], [True, True], [0, 1]) is None
    plan = recog_tangle([a, b], [True, True])
    assert plan.kind == "pick" and plan.rule == "d"


def test_part_lying_across_another_top_is_liftable() -> None:
    bottom = rod((-0.05, 0, 0.003), (0.05, 0, 0.003))
    top = rod((0, -0.05, 0.009), (0, 0.05, 0.009))
    ann = annotate([bottom, top])
    assert ann.signs(0) == [-1] and ann.signs(1) == [1]
    assert ann.untangled(1) and not ann.untangled(0)
    plan = recog_tangle([bottom, top])
    assert plan.kind == "pick" and plan.rule == "b" and plan.part == 1


def test_separated_parts_have_no_crossings() -> None:
    sk = [ring((x, 0, 0.003), "z", r=0.02) for x in (-0.06, 0.0, 0.06)]
    ann = annotate(sk, [True] * 3)
    assert not ann.crossings
    plan = recog_tangle(sk, [True] * 3)
    assert plan.kind == "pick" and plan.rule == "a" and set(plan.candidates) == {0, 1, 2}


def test_rule_d_lifts_the_least_buried_of_four_tangled() -> None:
    # three rods woven in a cycle (0 over 1, 1 over 2, 2 over 0) and a fourth over 1, under 2
    def lay(p, q, z):
        r = rod((*p, 0.0), (*q, 0.0))
        r[:, 2] = [z(x, y) for x, y in r[:, :2]]
        return r

    r0 = lay((-0.05, -0.02), (0.05, -0.02), lambda x, y: 0.006 - 0.1 * x)
    r1 = lay((-0.04, -0.05), (0.02, 0.05), lambda x, y: 0.006 + 0.05 * y)
    r2 = lay((0.04, -0.05), (-0.02, 0.05), lambda x, y: 0.005 - 0.05 * y)
    r3 = lay((-0.05, 0.035), (0.05, 0.035), lambda x, y: 0.005 + 0.4 * x)
    sk = [r0, r1, r2, r3]
    ann = annotate(sk)
    assert [ann.minus[p] for p in range(4)] == [1, 2, 1, 1]
    assert [ann.plus[p] for p in range(4)] == [1, 1, 2, 1]
    plan = recog_tangle(sk)
    assert plan.kind == "pick" and plan.rule == "d"
    assert plan.part == 2  # fewest -1, then the most +1


def hook_over_hook() -> tuple[list[np.ndarray], list[bool]]:
    """Hook A hangs over rod B: A's shank lies on B, its curl comes up from under B.

    B runs along y at x = 0. A's shank lies along x on top of B; beyond x > 0 it
    bends down and curls back under B, its tip just past it (x < 0). Top-down, A
    is above B at the shank crossing and below it at the curl. Moving A up and
    along +x slides the curl tip out from under B; moving it along -x does not.
    """
    b = rod((0.0, -0.06, 0.008), (0.0, 0.06, 0.008), n=9)
    a = np.array(
        [
            [-0.06, 0.0, 0.012],
            [-0.02, 0.0, 0.012],
            [0.02, 0.0, 0.012],
            [0.03, 0.0, 0.008],  # down past the rod
            [0.02, 0.012, 0.0015],
            [-0.002, 0.012, 0.0015],  # under B, a short curl tip
        ]
    )
    return [a, b], [False, False]


def test_hook_over_hook_pull_planning_finds_a_freeing_direction() -> None:
    sk, closed = hook_over_hook()
    vert = annotate(sk, closed)
    assert vert.plus[0] == 1 and vert.minus[0] == 1  # A: over at the shank, under at the curl
    plan = recog_tangle(sk, closed)
    assert plan.kind == "pull" and plan.rule == "c"
    dirs = view_directions()
    # only some directions free the hooked part: check the planner's claim independently
    free_a = [k for k, d in enumerate(dirs) if annotate(sk, closed, d).minus[0] == 0]
    assert 0 < len(free_a) < len(dirs)
    assert plan.feasible[0] == free_a
    i = plan.candidates.index(0) if 0 in plan.candidates else 0
    d = np.array(plan.directions[i])
    part = plan.candidates[i]
    assert annotate(sk, closed, d).minus[part] == 0
    # the horizontal pull follows the view direction's horizontal component
    assert plan.pull_angles[i] == pytest.approx(math.atan2(d[1], d[0]))
    if part == 0:
        assert d[0] > 0  # A slides out along +x, its curl leaving the rod it hangs under


def test_no_pull_below_two_parts_means_rule_d() -> None:
    sk, closed = hook_over_hook()
    plan = recog_tangle(sk, closed, config=SupervisorConfig(pull_below=0))
    assert plan.kind == "pick" and plan.rule == "d"


def test_view_directions_cover_the_cap() -> None:
    d = view_directions(48, math.pi / 4)
    assert d.shape == (48, 3)
    np.testing.assert_allclose(np.linalg.norm(d, axis=1), 1.0, atol=1e-12)
    elev = np.arcsin(d[:, 2])
    assert elev.min() >= math.pi / 4 - 1e-9 and elev.max() <= math.pi / 2
    az = np.arctan2(d[:, 1], d[:, 0])
    assert np.ptp(az) > 5.0  # all round the vertical
    np.testing.assert_array_equal(d, view_directions(48, math.pi / 4))  # fixed set


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_fast_crossings_match_the_reference(seed: int) -> None:
    rng = np.random.default_rng(seed)
    sk = [
        np.cumsum(rng.normal(0, 0.01, (12, 3)), axis=0) + rng.uniform(-0.03, 0.03, 3)
        for _ in range(5)
    ]
    closed = [bool(i % 2) for i in range(5)]
    for direction in [(0, 0, 1), *view_directions(4)]:
        for include_self in (False, True):
            fast = find_crossings(sk, closed, direction, include_self=include_self)
            ref = find_crossings_reference(sk, closed, direction, include_self=include_self)
            key = [(c.a, c.b, c.seg_a, c.seg_b) for c in fast]
            assert key == [(c.a, c.b, c.seg_a, c.seg_b) for c in ref]
            for f, r in zip(fast, ref, strict=True):
                np.testing.assert_allclose(f.point, r.point, atol=1e-9)
                assert f.height_a == pytest.approx(r.height_a, abs=1e-9)
                assert f.height_b == pytest.approx(r.height_b, abs=1e-9)


def test_self_crossings_are_ignored_by_default() -> None:
    coil = np.stack(
        [
            0.02 * np.cos(np.linspace(0, 4 * np.pi, 40)),
            np.linspace(0, 0.03, 40),
            0.02 * np.sin(np.linspace(0, 4 * np.pi, 40)) + 0.02,
        ],
        axis=1,
    )  # a coil lying on its side: an oblique view crosses itself
    d = (0.0, 0.6, 0.8)
    assert annotate([coil], direction=d).crossings == ()
    assert annotate([coil], direction=d, include_self=True).minus[0] > 0
    assert recog_tangle([coil]).rule == "a"


def test_active_parts_only_and_bad_input() -> None:
    bottom = rod((-0.05, 0, 0.003), (0.05, 0, 0.003))
    top = rod((0, -0.05, 0.009), (0, 0.05, 0.009))
    plan = recog_tangle([bottom, top], active=[0])  # the top part already left the bin
    assert plan.rule == "a" and plan.candidates == [0]
    assert recog_tangle([bottom], active=[]).kind == "none"
    with pytest.raises(UntwineError, match="view direction"):
        annotate([bottom], direction=(0, 0, 0))
    with pytest.raises(UntwineError, match="skeleton"):
        annotate([np.zeros((1, 3))])
    with pytest.raises(UntwineError, match="out of range"):
        annotate([bottom], parts=[3])


def test_oracle_pdp_drops_where_rule_d_would_lift_and_picks_after_three_drops(
    monkeypatch,
) -> None:
    from types import SimpleNamespace

    from untwine.cell import Action
    from untwine.policies.base import Decision
    from untwine.policies.oracle import OraclePDPPolicy, OraclePolicy

    rule = {"now": "d"}

    def fake_decide(self, obs, cell=None):  # the supervisor's plan, without a cell
        return Decision(action=Action("pick", 0.0, 0.0, 0.01), info={"rule": rule["now"]})

    monkeypatch.setattr(OraclePolicy, "decide", fake_decide)
    p = OraclePDPPolicy()
    kinds = []
    for _ in range(4):
        a = p.act(SimpleNamespace(bin="main"))
        kinds.append(a.kind)
        p.observe_outcome(
            SimpleNamespace(kind=a.kind, bin="main", moved=[3], disturbed=True, grasp=None)
        )
    assert kinds == ["drop", "drop", "drop", "pick"]  # MAX_DROPS in a row end in a pick
    rule["now"] = "a"
    assert p.act(SimpleNamespace(bin="main")).kind == "pick"  # a liftable part: picked
    assert p.next_bin(["buffer", "main"]) == "buffer"
    p.observe_outcome(
        SimpleNamespace(kind=None, bin="buffer", moved=[], disturbed=False, grasp=None)
    )
    assert p.next_bin(["buffer", "main"]) == "main"  # nothing to grasp in the buffer bin


def test_rule_c_pulls_below_pull_below_parts_only() -> None:
    """Three tangled parts (hook A over rod B and over rod C): at the default
    ``pull_below=3`` that is not fewer than three, so rule (d) lifts; pulls are
    planned for two tangled parts, or for three once ``pull_below`` is 4."""
    (a, b), _ = hook_over_hook()
    c = rod((-0.04, -0.05, 0.004), (-0.04, 0.05, 0.004))
    sk, closed = [a, b, c], [False] * 3
    vert = annotate(sk, closed)
    assert all(vert.minus[p] >= 1 for p in range(3))  # every part has something on it
    assert recog_tangle(sk, closed).rule == "d"
    assert recog_tangle(sk, closed, config=SupervisorConfig(pull_below=4)).rule == "c"
    assert recog_tangle(sk, closed, active=[0, 1]).rule == "c"
    two = SupervisorConfig(pull_below=2)
    assert recog_tangle(sk, closed, active=[0, 1], config=two).rule == "d"


def test_the_pull_takes_the_middle_of_the_free_cone() -> None:
    """The planned direction has the most feasible directions within ``robust_radius``
    (counted here from the feasible set, independently of the planner)."""
    sk, closed = hook_over_hook()
    plan = plan_pull(sk, closed, [0, 1])
    assert plan is not None and plan.candidates == [0]
    dirs = view_directions()
    free = dirs[plan.feasible[0]]
    radius = SupervisorConfig().robust_radius

    def support(d) -> int:
        return sum(math.acos(min(1.0, float(np.dot(d, e)))) <= radius + 1e-9 for e in free)

    counts = [support(d) for d in free]
    chosen = np.array(plan.directions[0])
    assert support(chosen) == max(counts) > min(counts)
    best = [d for d, n in zip(free, counts, strict=True) if n == max(counts)]
    assert min(float(d[2]) for d in best) == pytest.approx(chosen[2])  # ties: lowest elevation
    assert plan.pull_angles[0] == pytest.approx(math.atan2(chosen[1], chosen[0]))
    # and it is one of the feasible directions
    assert any(np.allclose(d, chosen) for d in free)
    # no neighbourhood (every direction supports only itself): all tie, the lowest wins
    flat = plan_pull(sk, closed, [0, 1], config=SupervisorConfig(robust_radius=0.0))
    assert flat is not None
    assert flat.directions[0][2] == pytest.approx(float(free[:, 2].min()))


def test_rule_b_lifts_the_part_on_the_most_others_first() -> None:
    """Free parts first (rule a), then the parts lying on others, most crossed first."""
    below_a = rod((-0.06, 0.02, 0.003), (0.06, 0.02, 0.003))
    below_b = rod((-0.06, -0.02, 0.003), (0.06, -0.02, 0.003))
    on_one = rod((0.03, 0.0, 0.009), (0.03, 0.05, 0.009))  # crosses below_a only
    on_two = rod((-0.03, -0.05, 0.009), (-0.03, 0.05, 0.009))  # crosses both
    free = rod((0.1, 0.1, 0.003), (0.14, 0.1, 0.003))
    sk = [below_a, on_one, below_b, on_two, free]
    vert = annotate(sk)
    assert [vert.plus[p] for p in range(5)] == [0, 1, 0, 2, 0]
    plan = recog_tangle(sk)
    assert plan.rule == "a" and plan.candidates == [4, 3, 1]
    plan = recog_tangle(sk, active=[0, 1, 2, 3])
    assert plan.rule == "b" and plan.candidates == [3, 1]


def test_pull_order_active_parts_and_view_settings() -> None:
    """Two hook-over-rod pairs: the freer hook is pulled first; parts that left the bin do
    not block a pull; the view directions follow ``n_directions`` and ``min_elevation``."""
    (a, b), closed = hook_over_hook()
    turn = np.diag([-1.0, -1.0, 1.0])  # the same pair turned half round, 0.2 m away
    sk = [a @ turn.T + (0, 0.2, 0), b @ turn.T + (0, 0.2, 0), a, b]
    plan = plan_pull(sk, [False] * 4, [0, 1, 2, 3])
    assert plan is not None
    n_free = {p: len(plan.feasible[p]) for p in (0, 2)}
    assert n_free[2] > n_free[0] > 0 and plan.candidates == [2, 0]
    lid = rod((-0.04, -0.05, 0.02), (-0.04, 0.05, 0.02))  # lies across the hook's shank
    alone = plan_pull([a, b], closed, [0, 1])
    covered = plan_pull([a, b, lid], [False] * 3, [0, 1, 2])
    assert alone is not None and covered is not None and covered.feasible[0] == []
    gone = plan_pull([a, b, lid], [False] * 3, [0, 1])  # the lid already left the bin
    assert gone is not None and gone.feasible == alone.feasible
    cfg = SupervisorConfig(n_directions=12, min_elevation=1.0)
    few = plan_pull([a, b], closed, [0, 1], config=cfg)
    dirs = view_directions(12, 1.0)
    expected = [k for k, d in enumerate(dirs) if annotate([a, b], closed, d).minus[0] == 0]
    assert few is not None and few.feasible[0] == expected and 0 < len(expected) < 12
    assert few.directions[0][2] >= math.sin(1.0) - 1e-9
    assert recog_tangle([a, b], closed, config=cfg).feasible == few.feasible  # rule c
    # a part that left the bin does not count against a hook in the pull order either
    order = plan_pull([*sk, lid], [False] * 5, [0, 1, 2, 3])  # the lid was over hook 2
    assert order is not None and order.candidates == [2, 0]
    # a part crossing itself is not freed by any translation when self crossings count
    twist = np.array(
        [[-0.03, -0.03, 0.003], [0.03, 0.03, 0.003], [0.03, -0.03, 0.008], [-0.03, 0.03, 0.008]]
    )
    assert plan_pull([twist], None, [0]) is not None
    assert plan_pull([twist], None, [0], config=SupervisorConfig(include_self=True)) is None


def test_plans_carry_the_vertical_annotation_and_serialise() -> None:
    sk, closed = hook_over_hook()
    for plan, active in (
        (recog_tangle(sk, closed), [0, 1]),  # c
        (recog_tangle(sk, closed, config=SupervisorConfig(pull_below=0)), [0, 1]),  # d
        (recog_tangle(sk, closed, active=[1]), [1]),  # a
    ):
        assert plan.vertical is not None
        assert plan.vertical.to_dict() == annotate(sk, closed, parts=active).to_dict()
    pull = recog_tangle(sk, closed)
    d = json.loads(json.dumps(pull.to_dict()))
    assert d["kind"] == "pull" and d["rule"] == "c" and d["candidates"] == pull.candidates
    assert d["directions"] == [list(x) for x in pull.directions]
    assert d["pull_angles"] == pull.pull_angles
    assert d["feasible"] == {str(k): v for k, v in pull.feasible.items()}
    assert d["vertical"] == pull.vertical.to_dict()
    none = recog_tangle(sk, closed, active=[])
    assert none.part is None and none.candidates == [] and none.to_dict()["vertical"] is None


def test_closed_loops_and_self_crossings_reach_the_vertical_annotation() -> None:
    """A rod crosses a ring only on its closing segment (last point back to the first):
    the ring is under the rod when it is closed, free when it is an open arc."""
    loop = ring((0, 0, 0.003), "z")  # 24 points; the closing segment spans -15..0 degrees
    over = rod((0.02, -0.004, 0.010), (0.05, -0.004, 0.010))
    assert recog_tangle([loop, over], [True, False]).candidates == [1]  # rule b: the rod
    assert recog_tangle([loop, over], [False, False]).rule == "a"
    # a part whose low first leg passes under its high last leg (top view: an X)
    twist = np.array(
        [[-0.03, -0.03, 0.003], [0.03, 0.03, 0.003], [0.03, -0.03, 0.008], [-0.03, 0.03, 0.008]]
    )
    assert recog_tangle([twist]).rule == "a"
    assert recog_tangle([twist], config=SupervisorConfig(include_self=True)).rule != "a"


def test_plan_pull_annotates_the_vertical_view_with_its_settings() -> None:
    """Called without a vertical annotation, plan_pull makes one that honours the
    closed loops and ``include_self`` (it ranks the candidates by it)."""
    loop = ring((0, 0, 0.003), "z")
    over = rod((0.02, -0.004, 0.010), (0.05, -0.004, 0.010))
    plan = plan_pull([loop, over], [True, False], [0, 1])
    assert plan is not None and plan.vertical is not None and plan.vertical.minus[0] == 1
    assert plan.vertical.to_dict() == annotate([loop, over], [True, False]).to_dict()
    twist = np.array(
        [[-0.03, -0.03, 0.003], [0.03, 0.03, 0.003], [0.03, -0.03, 0.008], [-0.03, 0.03, 0.008]]
    )
    far = rod((0.1, 0.1, 0.004), (0.15, 0.1, 0.004))
    cfg = SupervisorConfig(include_self=True)
    plan = plan_pull([twist, far], None, [0, 1], config=cfg)
    assert plan is not None and plan.candidates == [1] and plan.vertical is not None
    assert plan.vertical.minus[0] == 1
    assert plan.vertical.to_dict() == annotate([twist, far], include_self=True).to_dict()


def test_supervisor_config_bounds() -> None:
    for ok in (
        dict(n_directions=1),
        dict(min_elevation=0.0),
        dict(min_elevation=1.5),
        dict(pull_distance=0.0),
        dict(pull_distance=1.0),
        dict(pull_below=0),
    ):
        SupervisorConfig(**ok)  # type: ignore[arg-type]
    for bad, message in (
        (dict(n_directions=0), "n_directions must be at least 1, got 0"),
        (dict(min_elevation=-0.1), "min_elevation must be in"),
        (dict(min_elevation=math.pi / 2), "min_elevation must be in"),
        (dict(pull_distance=-0.01), "pull_distance must be in"),
        (dict(pull_distance=1.5), r"pull_distance must be in \[0, 1\] m, got 1.5"),
        (dict(pull_below=-1), "pull_below must be >= 0, got -1"),
    ):
        with pytest.raises(UntwineError, match=message):
            SupervisorConfig(**bad)  # type: ignore[arg-type]
