"""The policy base classes on their own: seeding, misses and their discs, timing, buffer state."""

from __future__ import annotations

import math
import time
from types import SimpleNamespace

import numpy as np
import pytest

from conftest import ridge_and_rod
from untwine.cell import Action, AttemptRecord, Observation
from untwine.errors import UntwineError
from untwine.policies.base import MISS_RADIUS, BufferPolicy, Decision, ForceRecovery, Policy
from untwine.vision.grasp import Grasp, GripperModel
from untwine.vision.refine import RefineConfig


class _Stub(Policy):
    def decide(self, obs, cell=None) -> Decision:  # noqa: ANN001
        self.seen = (obs, cell)
        time.sleep(0.01)
        return Decision(info={"n": 1})


class _Buffer(BufferPolicy):
    def decide(self, obs, cell=None) -> Decision:  # noqa: ANN001
        return Decision()


def _miss(p: Policy, u: float, v: float, bin: str = "main") -> None:
    p.observe_outcome(AttemptRecord("e", 0, "pick", 0, "A", 1.0, 0.0, bin, grasp={"u": u, "v": v}))


def test_defaults_seed_and_reset() -> None:
    p = _Stub()
    assert p.gripper == GripperModel() and isinstance(p.last, Decision) and p.last.action is None
    assert p.next_bin(["buffer", "main"]) == "main"
    narrow = GripperModel(max_opening=0.03)
    assert _Stub(gripper=narrow).gripper is narrow
    assert p.rng.random() == np.random.default_rng(0).random()
    _miss(p, 5, 5)
    p.reset(seed=7)
    assert p.misses == {} and p.rng.random() == np.random.default_rng(7).random()
    ahead = np.random.default_rng(7)
    ahead.random()
    p.reset()  # no seed: the generator goes on where it was
    assert p.rng.random() == ahead.random()


def test_blocked_is_the_union_of_discs_of_miss_radius() -> None:
    p = _Stub()
    hmap = SimpleNamespace(pixel_size=0.001, shape=(60, 80))
    assert p.blocked("main", hmap) is None
    _miss(p, 20, 20)
    _miss(p, 60, 40)
    r = MISS_RADIUS / 0.001  # 10 px
    m = p.blocked("main", hmap)
    assert m is not None and m.shape == (60, 80)
    vv, uu = np.mgrid[0:60, 0:80]
    want = ((uu - 20) ** 2 + (vv - 20) ** 2 <= r * r) | ((uu - 60) ** 2 + (vv - 40) ** 2 <= r * r)
    np.testing.assert_array_equal(m, want)
    assert m[20, 30] and not m[20, 31] and m[27, 27] and not m[27, 28] and m[40, 50]
    assert p.blocked("buffer", hmap) is None
    coarse = SimpleNamespace(pixel_size=0.002, shape=(60, 80))  # 5 px
    assert int(p.blocked("main", coarse)[20].sum()) == 11  # row 20: u 15..25
    unknown = SimpleNamespace(pixel_size=None, shape=(60, 80))  # taken as 1 mm pixels
    np.testing.assert_array_equal(p.blocked("main", unknown), want)


def test_allowed_keeps_grasps_outside_every_disc() -> None:
    p = _Stub()
    hmap = SimpleNamespace(pixel_size=0.001, shape=(100, 100))

    def ok(du: float, dv: float) -> bool:
        return p.allowed("main", Grasp(50 + du, 50 + dv, 0.0, 0.02, 0.003, 1.0), hmap)

    assert ok(0, 0)  # no miss yet
    _miss(p, 50, 50)
    assert not ok(0, 0) and not ok(6, 8) and not ok(-10, 0)  # 10 px: on the circle is out
    assert ok(8, 7) and ok(-8, 7) and ok(0, -11) and ok(10.1, 0)
    assert p.allowed("buffer", Grasp(50, 50, 0.0, 0.02, 0.003, 1.0), hmap)


def test_act_times_the_decision_and_passes_the_cell() -> None:
    p = _Stub()
    cell = object()
    assert p.act("obs", cell) is None  # type: ignore[arg-type]
    assert p.seen == ("obs", cell) and p.last.info == {"n": 1}
    assert 0.01 <= p.last.compute_s < 1.0


def test_buffer_policy_reset_forgets_drops_and_stuck_bins() -> None:
    p = _Buffer(seed=3)
    p.observe_outcome(AttemptRecord("e", 0, "drop", 1, None, 1.0, 0.0, moved=[1]))
    p.observe_outcome(AttemptRecord("e", 1, None, 0, "A", 0.0, 0.0, "buffer"))
    assert p.drops == 1 and p.stuck == {"buffer"}
    p.reset(seed=4)
    assert p.drops == 0 and p.stuck == set() and p.misses == {}
    assert p.rng.random() == np.random.default_rng(4).random()
    p.observe_outcome(AttemptRecord("e", 0, "drop", 1, None, 1.0, 0.0, moved=[1]))
    assert p.drops == 1


# The grasp refinement every policy's act() applies (Policy._refine), on the ridge and rod
# of conftest.ridge_and_rod().


RIDGE = Grasp(u=60.0, v=40.0, yaw=math.pi / 2, width=0.03, height=0.006, score=0.9)
"""Across the ridge's 35-degree faces: no pads pinch there (the default 55 degrees)."""
ROD_A = Grasp(u=121.0, v=170.0, yaw=math.pi / 2, width=0.02, height=0.001, score=0.8)
"""On the rod, closing along it and 1.25 px off its centre line: refined across it."""
ROD_B = Grasp(u=121.0, v=200.0, yaw=math.pi / 2, width=0.02, height=0.001, score=0.7)
BESIDE = Grasp(u=106.0, v=140.0, yaw=math.pi / 2, width=0.02, height=0.001, score=0.95)
"""Beside the rod's end, closing along it: a 10 mm finger's pad reaches the rod's side and
pinches, a 4 mm finger's meets nothing."""


class _Fixed(Policy):
    """Decides a preset grasp (and ranking) of the given kind on the observed frame."""

    def __init__(self, grasp: Grasp | None, ranked: list[Grasp], kind: str = "pick", **kw) -> None:
        super().__init__(**kw)
        self.grasp, self.ranked, self.kind = grasp, ranked, kind
        self.no_map = False

    def decide(self, obs, cell=None) -> Decision:  # noqa: ANN001
        hm = obs.height_map()
        g = self.grasp
        a = None if g is None else Action.from_grasp(g, hm, kind=self.kind, bin=obs.bin)
        return Decision(
            action=a, grasp=g, candidates=list(self.ranked), height_map=None if self.no_map else hm
        )


def _act(p: Policy, bin: str = "main") -> Decision:
    p.act(Observation(frame=ridge_and_rod(), bin=bin))
    return p.last


@pytest.mark.parametrize("kind", ["pick", "drop", "pull"])
def test_a_jaw_grasp_is_turned_across_the_rod_and_the_action_follows(kind: str) -> None:
    p = _Fixed(ROD_A, [ROD_A, ROD_B], kind)
    d = _act(p)
    r = d.grasp
    assert r is not ROD_A and r.u == pytest.approx(119.75) and r.v == 170.0
    assert r.yaw == 0.0 and r.width == pytest.approx(0.01325) and r.height == pytest.approx(0.001)
    x, y, z = (float(c) for c in np.ravel(d.height_map.grasp_to_world(r.u, r.v, r.height)))
    assert (d.action.kind, d.action.x, d.action.y, d.action.z) == (kind, x, y, z)
    assert (d.action.yaw, d.action.width) == (r.yaw, r.width)
    assert d.info["detected_grasp"] == ROD_A.to_dict() and "passed_over" not in d.info
    assert d.candidates[0] is r and d.candidates[1] is ROD_B
    raw = _act(_Fixed(ROD_A, [ROD_A, ROD_B], kind, refine=False))
    assert raw.grasp is ROD_A and raw.info == {} and raw.candidates == [ROD_A, ROD_B]
    assert raw.action == Action.from_grasp(ROD_A, raw.height_map, kind=kind)


@pytest.mark.parametrize("kind", ["a_dl", "loop"])
def test_harness_and_loop_grasps_are_not_refined_here(kind: str) -> None:
    d = _act(_Fixed(ROD_A, [ROD_A], kind))
    assert d.grasp is ROD_A and d.info == {} and d.action.yaw == pytest.approx(math.pi / 2)


def test_a_decision_without_action_grasp_or_map_is_left_as_it_is() -> None:
    assert _act(_Fixed(None, [ROD_A])).action is None
    no_grasp = _Fixed(ROD_A, [ROD_A])
    no_grasp.decide = lambda obs, cell=None: Decision(  # type: ignore[method-assign]
        action=Action("pick", 0.0, 0.0, 0.0), grasp=None, height_map=obs.height_map()
    )
    assert _act(no_grasp).action == Action("pick", 0.0, 0.0, 0.0)
    no_action = _Fixed(ROD_A, [ROD_A])
    no_action.decide = lambda obs, cell=None: Decision(  # type: ignore[method-assign]
        action=None, grasp=ROD_A, height_map=obs.height_map()
    )
    d = _act(no_action)
    assert d.action is None and d.grasp is ROD_A
    blind = _Fixed(ROD_A, [ROD_A])
    blind.no_map = True
    d = _act(blind)
    assert d.grasp is ROD_A and d.action.yaw == pytest.approx(math.pi / 2)


def test_a_refined_grasp_inside_a_miss_is_not_taken() -> None:
    """A miss at the refined grasp's pixel in the observed bin: the detected grasp stays;
    the same miss in another bin does not count."""
    p = _Fixed(ROD_A, [ROD_A])
    _miss(p, 119.75, 170.0, bin="buffer")
    assert _act(p, bin="buffer").grasp is ROD_A
    assert _act(p, bin="main").grasp is not ROD_A


def test_a_pick_whose_pads_cannot_pinch_takes_the_next_candidate_that_can() -> None:
    d = _act(_Fixed(RIDGE, [RIDGE, ROD_A, ROD_B]))
    assert d.info["passed_over"] == 1 and d.grasp.v == 170.0 and d.grasp.yaw == 0.0
    assert d.candidates[1] is d.grasp and d.info["detected_grasp"] == ROD_A.to_dict()
    assert d.action.y == pytest.approx(
        float(np.ravel(d.height_map.grasp_to_world(119.75, 170.0, 0.001))[1])
    )
    # a candidate in a miss's disc is passed over too
    p = _Fixed(RIDGE, [RIDGE, ROD_A, ROD_B])
    _miss(p, 119.75, 170.0)
    d = _act(p)
    assert d.info["passed_over"] == 2 and d.grasp.v == 200.0
    # none holds: the decided grasp stays
    d = _act(_Fixed(RIDGE, [RIDGE, RIDGE]))
    assert d.grasp is RIDGE and "passed_over" not in d.info


def test_only_a_pick_from_the_top_of_its_own_ranking_passes_over() -> None:
    for kind in ("drop", "pull"):  # a drop or pull keeps its grasp, pinch or not
        d = _act(_Fixed(RIDGE, [RIDGE, ROD_A], kind))
        assert d.grasp is RIDGE and "passed_over" not in d.info
    # the decided grasp is not the ranking's first (a policy's own choice): kept
    d = _act(_Fixed(RIDGE, [ROD_B, RIDGE, ROD_A]))
    assert d.grasp is RIDGE and "passed_over" not in d.info
    d = _act(_Fixed(RIDGE, []))
    assert d.grasp is RIDGE
    # a pick that holds is never swapped for a later one that holds too
    d = _act(_Fixed(ROD_A, [ROD_A, ROD_B]))
    assert "passed_over" not in d.info and d.grasp.v == 170.0


def test_the_policy_s_own_gripper_and_settings_decide_the_refinement() -> None:
    # a 12 mm jaw cannot take a 5 mm rod with 4 mm margins: the grasp stays as detected
    narrow = _Fixed(ROD_A, [ROD_A], gripper=GripperModel(max_opening=0.012))
    assert _act(narrow).grasp is ROD_A
    wide = _act(_Fixed(ROD_A, [ROD_A], refine=RefineConfig(width_margin=0.006)))
    assert wide.grasp.width == pytest.approx(0.01725)
    # faces of 30 degrees pinch under a 30-degree setting: the ridge is taken
    lax = _act(_Fixed(RIDGE, [RIDGE, ROD_A], refine=RefineConfig(min_face_slope_deg=30.0)))
    assert lax.grasp is RIDGE and "passed_over" not in lax.info
    # beside the rod: the 4 mm fingers of the policy's gripper meet nothing there
    d = _act(_Fixed(BESIDE, [BESIDE, ROD_A], gripper=GripperModel(finger_width=0.004)))
    assert d.info["passed_over"] == 1 and d.grasp.v == 170.0
    d = _act(_Fixed(BESIDE, [BESIDE, ROD_A]))
    assert d.grasp is BESIDE and "passed_over" not in d.info


def test_a_candidate_whose_refinement_falls_into_a_miss_is_taken_as_detected() -> None:
    """A miss 19.5 px from ROD_A's refined centre, 20.75 px from ROD_A itself (the disc is
    20 px): the refined grasp is not taken, ROD_A as detected is (and the action goes
    there)."""
    p = _Fixed(RIDGE, [RIDGE, ROD_A, ROD_B])
    _miss(p, 119.75 - 19.5, 170.0)
    d = _act(p)
    assert d.info["passed_over"] == 1 and d.grasp is ROD_A
    x, y, z = (float(c) for c in np.ravel(d.height_map.grasp_to_world(121.0, 170.0, 0.001)))
    assert (d.action.x, d.action.y, d.action.z) == (x, y, z)
    assert d.action.yaw == ROD_A.yaw and "detected_grasp" not in d.info


def test_the_candidates_are_judged_with_the_policy_s_gripper_and_settings() -> None:
    """4 mm fingers and 30-degree faces: BESIDE (first) cannot pinch, the ridge (second)
    can under 30 degrees; with 10 mm fingers BESIDE could, under 55 degrees the ridge
    could not."""
    p = _Fixed(
        BESIDE,
        [BESIDE, RIDGE, ROD_A],
        gripper=GripperModel(finger_width=0.004),
        refine=RefineConfig(min_face_slope_deg=30.0),
    )
    d = _act(p)
    assert d.info["passed_over"] == 1 and d.grasp is RIDGE
    q = _Fixed(RIDGE, [RIDGE, BESIDE, ROD_A], gripper=GripperModel(finger_width=0.004))
    d = _act(q)
    assert d.info["passed_over"] == 2 and d.grasp.v == 170.0


class _Weighing(ForceRecovery, _Fixed):
    name = "weighing"


class _WeighingBuffer(ForceRecovery, _Fixed):
    name = "weighing_buffer"
    uses_buffer = True


@pytest.mark.parametrize("kind", ["pick", "pull", "a_dl"])
def test_force_recovery_weighs_every_goal_action_against_one_part(kind: str) -> None:
    d = _act(_Weighing(grasp=ROD_A, ranked=[ROD_A], kind=kind, part_weight=0.4))
    assert d.action.kind == kind and d.action.place_limit == pytest.approx(1.5 * 0.4)
    assert d.action.recover_bin is None  # back into the bin it came from
    buffered = _act(
        _WeighingBuffer(
            grasp=ROD_A, ranked=[ROD_A], kind=kind, part_weight=0.4, recover_weights=1.2
        )
    )
    assert buffered.action.place_limit == pytest.approx(0.48)
    assert buffered.action.recover_bin == "buffer"  # a buffer policy drops the tangle instead
    # the action the loop records is the weighed one
    assert Action.from_dict(buffered.action.to_dict()) == buffered.action


@pytest.mark.parametrize("kind", ["drop", "loop"])
def test_force_recovery_leaves_drops_and_the_closed_loop_alone(kind: str) -> None:
    d = _act(_Weighing(grasp=ROD_A, ranked=[ROD_A], kind=kind, part_weight=0.4))
    assert d.action.kind == kind and d.action.place_limit is None


def test_force_recovery_needs_the_weight_of_one_part() -> None:
    p = _Weighing(grasp=ROD_A, ranked=[ROD_A])
    with pytest.raises(UntwineError, match=r"^weighing weighs every pick and needs the weight"):
        _act(p)
    p.set_part_weight(0.25)  # as a benchmark does from the part's data sheet
    assert _act(p).action.place_limit == pytest.approx(0.375)
    for bad in (0.0, -1.0, math.nan, math.inf):
        with pytest.raises(UntwineError, match=r"^a part weight is a positive number"):
            p.set_part_weight(bad)
    with pytest.raises(UntwineError, match=r"^recover_weights must be above 1 part, got 1.0$"):
        _Weighing(grasp=ROD_A, ranked=[ROD_A], recover_weights=1.0)
    assert _act(_Fixed(ROD_A, [ROD_A])).action.place_limit is None  # no mixin, no weighing


def test_a_load_put_back_into_its_bin_disturbed_the_pile() -> None:
    """A recovered load back in the bin it came from moved no part out, but the pile is not
    what it was: the grasp is no miss and the attempt not idle."""
    rec = AttemptRecord("e", 0, "pick", 0, None, 1.0, 0.0, "main", grasp={"u": 5, "v": 5},
                        info={"recovered": True})  # fmt: skip
    assert rec.disturbed and not rec.moved and not rec.is_goal
    p = _Stub()
    _miss(p, 9, 9)
    p.observe_outcome(rec)
    assert p.misses == {}
    assert not AttemptRecord("e", 0, "pick", 0, "A", 1.0, 0.0).disturbed
    assert AttemptRecord("e", 0, "pick", 1, None, 1.0, 0.0, moved=[3]).disturbed


def test_a_drop_of_the_buffer_bin_into_itself_disturbed_the_pile() -> None:
    """The buffer bin's drop lifts its load and lets it fall back into the same bin: no part
    left the bin, but the pile changed: its grasp is no miss and the attempt not idle (it
    was both until 2026-12-25, and five of them in a row ended an emptying episode)."""
    rec = AttemptRecord("e", 0, "drop", 0, None, 1.0, 0.0, "buffer", grasp={"u": 5, "v": 5},
                        info={"lifted": True})  # fmt: skip
    assert rec.disturbed and not rec.moved
    p = _Stub()
    _miss(p, 9, 9)
    p.observe_outcome(rec)
    assert p.misses == {}
    empty = AttemptRecord("e", 0, "drop", 0, None, 1.0, 0.0, "buffer", grasp={"u": 5, "v": 5})
    assert not empty.disturbed  # the jaws closed on nothing: a miss
    p.observe_outcome(empty)
    assert p.misses == {"buffer": [(5.0, 5.0)]}
