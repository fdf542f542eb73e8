"""The closed loop through the seam (issue 14): a ``loop`` action carries algorithm 3's
parameters to the cell, and ``ours_g`` tunes them across an episode's attempts
(algorithm 4) from the loop logs of hand-made outcomes."""

from __future__ import annotations

import dataclasses
import math
from typing import Any

import numpy as np
import pytest

from untwine.cell import (
    ACTION_KINDS,
    GOAL_KINDS,
    LOOP_KIND,
    Action,
    AttemptRecord,
    LoopDecisions,
    LoopParams,
    ThresholdDecisions,
)
from untwine.errors import UntwineError
from untwine.policies import make_policy
from untwine.policies.base import Decision, Policy
from untwine.policies.closed_loop import (
    FAIL_WEIGHTS,
    STOP_WEIGHTS,
    LoopTuning,
    OursGPolicy,
    attempt_flags,
    f_fail_from,
)

W = 1.087  # N, harness_74's weight


def test_a_loop_action_carries_its_parameters_through_json() -> None:
    p = LoopParams(f_stop=1.6, f_fail=1.4, swing=(0.9, 1.1, 1.2))
    a = Action(kind="loop", x=0.1, y=-0.05, z=0.02, yaw=0.3, width=0.03, loop=p)
    assert LOOP_KIND in ACTION_KINDS and LOOP_KIND in GOAL_KINDS
    d = a.to_dict()
    assert d["kind"] == "loop" and d["loop"]["f_stop"] == 1.6
    b = Action.from_dict(d)
    assert b == a and b.loop == p
    assert Action(kind="loop", x=0, y=0, z=0).loop == LoopParams()  # the thesis's values
    assert "loop" not in Action(kind="a_dl", x=0, y=0, z=0).to_dict()
    with pytest.raises(UntwineError, match="only a loop action"):
        Action(kind="a_dl", x=0, y=0, z=0, loop=p)
    with pytest.raises(UntwineError, match="loop parameters have a bad value"):
        Action.from_dict({**d, "loop": {"f_stop": "x"}})
    with pytest.raises(UntwineError, match="F_fail < F_stop"):
        Action.from_dict({**d, "loop": {"f_stop": 1.0, "f_fail": 2.0}})


def test_the_seam_decides_with_the_actions_thresholds() -> None:
    """ThresholdDecisions is a LoopDecisions: a cell (simulated or real) runs algorithm 3
    with the thresholds the action carries, on its own wrist trace."""
    p = LoopParams(f_stop=1.5 * W, f_fail=1.3 * W)
    decide: LoopDecisions = ThresholdDecisions(p)
    t = np.arange(0.0, 3.0, 0.002)
    one = np.full_like(t, W)
    snag = np.where(t > 1.0, 2.2 * W, W)
    assert decide.lift(t, one)[0] == "ok"
    verdict, when = decide.lift(t, snag)
    assert verdict == "stop" and 1.0 < when < 1.5
    assert decide.lift(t, np.zeros_like(t))[0] == "regrasp"
    result, final = decide.transport(t, one)
    assert result == "finish" and final == pytest.approx(W)
    assert decide.transport(t, 2 * one)[0] == "retry"


def _record(i: int, log: list[dict], loop: LoopParams, transported: int = 1) -> AttemptRecord:
    a = Action(kind="loop", x=0, y=0, z=0, loop=loop)
    return AttemptRecord(
        "ep",
        i,
        "loop",
        transported,
        None,
        10.0,
        0.1,
        action=a.to_dict(),
        moved=[i] if transported else [],
        info={"closed_loop": {"log": log, "result": log[-1]["result"]}},
    )


def _transport(final: float, peak: float, result: str = "finish") -> dict:
    return {"step": "transport", "result": result, "final_fz": final, "peak_fz": peak}


CLEAN = [{"step": "lifted", "verdict": "ok"}, {"step": "spin"}]
SNAG = [{"step": "stop", "fz": 2.4 * W}, {"step": "swing"}, *CLEAN]


def test_attempt_flags_read_the_log() -> None:
    p = LoopParams(f_stop=1.5 * W, f_fail=1.3 * W)
    assert attempt_flags([*CLEAN, _transport(W, 1.1 * W)], p) == (False, False, W, False)
    flags = attempt_flags([*SNAG, _transport(2 * W, 2 * W, "retry"), _transport(W, W)], p)
    assert flags == (True, True, W, True)
    assert attempt_flags(CLEAN, p) == (False, False, None, False)


def test_ours_g_tunes_across_the_attempts_of_an_episode() -> None:
    """Thresholds start at 1.5 / 1.3 harness weights; clean single-harness finals pull F_fail
    towards one weight; a transport that went over F_stop after a clean lift lowers F_stop
    by dF; a failed transport widens the swing; every attempt's action carries the current
    values, and reset() starts the next episode from the initial ones."""
    policy = make_policy("ours_g", seed=0)
    assert isinstance(policy, OursGPolicy)
    assert policy.tuning.params == LoopParams()  # no weight given: the thesis's 3 N / 1 N
    policy.set_part_weight(W)
    p0 = policy.tuning.params
    assert p0.f_stop == pytest.approx(STOP_WEIGHTS * W)
    assert p0.f_fail == pytest.approx(FAIL_WEIGHTS * W)
    rng = np.random.default_rng(1)
    for i in range(6):
        final = float(W * (1 + 0.01 * rng.standard_normal()))
        policy.observe_outcome(_record(i, [*CLEAN, _transport(final, 1.2 * W)], p0))
    p1 = policy.tuning.params
    assert W < p1.f_fail < p0.f_fail and p1.f_stop == p0.f_stop
    assert len(policy.tuning.history) == 6
    # a clean lift, a transport over F_stop that failed, then a finish
    log = [*CLEAN, _transport(2.1 * W, 2.1 * W, "retry"), _transport(W, 1.2 * W)]
    policy.observe_outcome(_record(6, log, p1))
    p2 = policy.tuning.params
    assert p2.f_stop == pytest.approx(p1.f_stop - p1.d_f)
    assert p2.swing == pytest.approx(tuple(a + math.pi / 18 for a in p1.swing))
    # the next decision carries the tuned parameters (the cell reads them from the action)
    assert policy.loop_action(Action(kind="a_dl", x=0, y=0, z=0)).loop == p2
    # an invalid attempt or one without a loop log changes nothing
    bad = _record(7, log, p2)
    bad.valid = False
    policy.observe_outcome(bad)
    policy.observe_outcome(AttemptRecord("ep", 8, "a_dl", 1, None, 1.0, 0.1))
    assert policy.tuning.params == p2 and len(policy.tuning.history) == 7
    policy.reset(0)
    assert policy.tuning.params == p0 and policy.tuning.history == []


def test_loop_policy_thresholds_are_checked() -> None:
    with pytest.raises(UntwineError, match="fail_weights < stop_weights"):
        make_policy("ours_g", stop_weights=1.2, fail_weights=1.3)
    with pytest.raises(UntwineError, match="part weight"):
        make_policy("ours_g").set_part_weight(0.0)  # type: ignore[attr-defined]


@pytest.mark.parametrize("name", ["circle_a", "ours_a"])
def test_aspnet_loop_policies_name_the_missing_weights(name: str, tmp_path) -> None:  # noqa: ANN001
    with pytest.raises(UntwineError, match=r"no trained aspnet weights at .*\.safetensors"):
        make_policy(name, aspnet=tmp_path / "none.safetensors")


# Exact cases for the survivors of the 2026-12-23 mutation run (`LoopTuning`, algorithm 4's
# F_fail estimate and the transport's stop flag), on a stand-in grasping policy so that
# what the mixin adds is seen apart from FGE.


class _Grasping(Policy):
    """Decides one fixed grasp (none on an observation of ``None``) and records the cell
    and the seeds it is given."""

    name = "stand_in"

    def __init__(self, **kwargs: Any) -> None:
        super().__init__(**kwargs)
        self.cells: list[Any] = []
        self.seeds: list[int | None] = []

    def decide(self, obs: Any, cell: Any = None) -> Decision:
        self.cells.append(cell)
        if obs is None:
            return Decision(info={"why": "nothing"})
        return Decision(action=Action(kind="a_dl", x=0.1, y=-0.02, z=0.03, yaw=0.4))

    def reset(self, seed: int | None = None) -> None:
        super().reset(seed)
        self.seeds.append(seed)


class _Loop(LoopTuning, _Grasping):
    pass


def test_loop_tuning_turns_the_grasp_into_a_loop_action_and_records_its_parameters() -> None:
    policy = _Loop(harness_weight=W)
    cell = object()
    d = policy.decide("an observation", cell)
    assert policy.cells == [cell]  # the grasping policy sees the cell it was given
    assert d.action is not None and d.action.kind == LOOP_KIND
    assert (d.action.x, d.action.y, d.action.z, d.action.yaw) == (0.1, -0.02, 0.03, 0.4)
    assert d.action.loop == policy.tuning.params
    assert d.info["loop"] == policy.tuning.params.to_dict()
    none = policy.decide(None)
    assert none.action is None and none.info == {"why": "nothing"}
    policy.reset(7)
    assert policy.seeds == [7]  # the grasping policy's own reset gets the seed


def test_loop_tuning_checks_its_weights_at_their_bounds() -> None:
    p = _Loop(harness_weight=W, stop_weights=1.5, fail_weights=0.5)  # F_fail under one weight
    assert p.initial.f_stop == pytest.approx(1.5 * W) and p.initial.f_fail == pytest.approx(0.5 * W)
    assert p.tuning.params == p.initial  # the weight given at construction sets the start
    for stop, fail in ((1.5, 0.0), (1.3, 1.3), (1.2, 1.3), (1.5, -0.1)):
        with pytest.raises(UntwineError, match="need 0 < fail_weights < stop_weights"):
            _Loop(stop_weights=stop, fail_weights=fail)
    light = _Loop()
    light.set_part_weight(0.4)  # a light part: under one newton
    assert light.initial.f_stop == pytest.approx(STOP_WEIGHTS * 0.4)
    for bad in (0.0, -1.0, math.inf, math.nan):
        with pytest.raises(UntwineError, match="a part weight is a positive number of newtons"):
            light.set_part_weight(bad)


def test_loop_tuning_tunes_with_the_parameters_the_attempt_ran_with() -> None:
    """The action's own loop parameters decide whether its transport stopped, not the
    tuning's current ones (an attempt decided before an update ran with the older)."""
    policy = _Loop(harness_weight=W)
    now = policy.tuning.params
    ran = dataclasses.replace(now, f_stop=1.4 * W)  # lower than the tuning's 1.5 W
    log = [*CLEAN, _transport(W, 1.45 * W)]  # over the attempt's F_stop, under the tuning's
    policy.observe_outcome(_record(0, log, ran))
    assert policy.tuning.params.f_stop == pytest.approx(now.f_stop - now.d_f)
    # without loop parameters in the record the tuning's own are read: not over 1.5 W
    fresh = _Loop(harness_weight=W)
    for action in (None, Action(kind="a_dl", x=0, y=0, z=0).to_dict()):
        rec = _record(1, log, ran)
        rec.action = action
        fresh.observe_outcome(rec)
    assert fresh.tuning.params.f_stop == pytest.approx(now.f_stop)
    assert len(fresh.tuning.history) == 2
    # a loop result without a log: an attempt with no readings, tuned on nothing
    bare = _Loop(harness_weight=W)
    rec = _record(2, log, now)
    rec.info = {"closed_loop": {"result": "finish"}}
    bare.observe_outcome(rec)
    assert bare.tuning.params == now and bare.tuning.history == [(now.f_stop, now.f_fail)]


def test_a_transport_at_exactly_f_stop_did_not_stop() -> None:
    p = LoopParams(f_stop=1.5, f_fail=1.25)
    assert attempt_flags([*CLEAN, _transport(1.0, 1.5)], p)[1] is False
    assert attempt_flags([*CLEAN, _transport(1.0, math.nextafter(1.5, 2.0))], p)[1] is True


def test_f_fail_smooths_the_gradient_over_a_fifth_of_the_values() -> None:
    """Worked by hand. Five values: k = 1, no smoothing; the gradient (1, 0.55, 1, 0.975,
    0.05) is least at the last value, 3.05; its cluster within 20 % is (3, 3.05), MAD 0.025,
    so F_fail = 3.05 + max(3 x 0.025, 5 % of 3.05) = 3.2025 (smoothing over two would put
    the centre at 0)."""
    assert f_fail_from([0.0, 1.0, 1.1, 3.0, 3.05]) == pytest.approx(3.2025)
    # Ten values: k = 2. The gradient is 0 at the middle of three 2.0s but 1 either side;
    # a run of 0.25 steps from 4.0 has a two-value mean of 0.25 (least, first at 4.5). Its
    # cluster within 0.9: 4.0-5.25, median 4.625, MAD 0.375: F_fail = 4.5 + 1.125 (without
    # the smoothing 2.0 + 5 % of it).
    x = [0.0, 2.0, 2.0, 2.0, 4.0, 4.25, 4.5, 4.75, 5.0, 5.25]
    assert f_fail_from(x) == pytest.approx(5.625)


def test_f_fail_s_cluster_reaches_exactly_twenty_percent() -> None:
    """Gradient (1, 0.5, 0.25, 2, 3.5): centre 5.0; 4.0 lies exactly 20 % (1.0) below it and
    is in its cluster (4, 5, 5, 5.5): median 5, MAD 0.25, F_fail = 5 + 0.75."""
    assert f_fail_from([4.0, 5.0, 5.0, 5.5, 9.0]) == pytest.approx(5.75)
