"""The one episode loop on a scripted cell: hooks, idling, sequences of primitives, weld.

The cell here is a few lines of Python that keeps the :class:`~untwine.cell.Cell`
protocol (no simulator), so each rule of the loop is checked on its own.
"""

from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from untwine.cell import Action, AttemptRecord, Observation, Outcome, failure_label
from untwine.episode import (
    MAX_IDLE,
    MAX_STEPS,
    EmptyBin,
    EpisodeHooks,
    Step,
    bin_seed,
    open_cell,
    run_attempts,
)
from untwine.errors import PhysicsError
from untwine.policies.base import Decision, Policy
from untwine.vision.depth import DepthFrame
from untwine.vision.grasp import Grasp


class ScriptedCell:
    """Parts in named places; ``script`` says which parts each executed action takes out."""

    def __init__(self, n: int, script: list[list[int]], valid: bool = True) -> None:
        self.where = ["main"] * n
        self.script = list(script)
        self.executed: list[Action] = []
        self.valid = valid

    def part_locations(self) -> list[str]:
        return list(self.where)

    def observation(self, bin: str = "main") -> Observation:
        frame = DepthFrame(np.full((8, 8), 0.5, np.float32), pixel_size=0.001)
        return Observation(frame=frame, bin=bin)

    def execute(self, action: Action) -> Outcome:
        self.executed.append(action)
        out = self.script.pop(0) if self.script else []
        for i in out:
            self.where[i] = "goal"
        return Outcome(
            action,
            moved=out,
            transported=out,
            duration_s=1.0,
            failure=failure_label(len(out)),
            valid=self.valid,
        )


class Scripted(Policy):
    """Picks at pixel (index, index); ``follow`` follow-up lifts per attempt; None when
    ``give_up`` says so."""

    name = "scripted"

    def __init__(self, follow: int = 0, give_up: bool = False, **kw: object) -> None:
        super().__init__(**kw)
        self.follow, self.give_up = follow, give_up
        self.calls = 0
        self.records: list[AttemptRecord] = []
        self.left = 0

    def decide(self, obs: Observation, cell: object = None) -> Decision:
        self.calls += 1
        self.left = self.follow
        if self.give_up:
            return Decision()
        g = Grasp(float(self.calls), float(self.calls), 0.0, 0.02, 0.01, 1.0)
        return Decision(action=Action("pick", 0.0, 0.0, 0.01), grasp=g)

    def follow_up(self, outcome: Outcome) -> Action | None:
        if self.left <= 0:
            return None
        self.left -= 1
        return Action("pick", 0.0, 0.0, 0.02 + 0.01 * self.left)

    def observe_outcome(self, record: AttemptRecord) -> None:
        super().observe_outcome(record)
        self.records.append(record)


def test_empty_bin_ends_when_empty_and_the_policy_sees_every_record() -> None:
    cell = ScriptedCell(3, [[0], [], [1, 2]])
    policy = Scripted()
    recs = run_attempts(cell, policy, EmptyBin(), "e", 10)
    assert [r.moved for r in recs] == [[0], [], [1, 2]]
    assert [r.failure for r in recs] == [None, "A", "B"]
    assert policy.records == recs
    assert recs[1].grasp == {**recs[1].grasp, "u": 2.0, "v": 2.0}


def test_empty_bin_ends_after_max_idle_attempts_that_move_nothing() -> None:
    cell = ScriptedCell(2, [[0]] + [[]] * 20)
    recs = run_attempts(cell, Scripted(), EmptyBin(), "e", 50)
    assert len(recs) == 1 + MAX_IDLE


def test_no_action_is_an_attempt_or_ends_the_episode() -> None:
    recs = run_attempts(ScriptedCell(2, []), Scripted(give_up=True), EpisodeHooks(), "e", 4)
    assert [(r.kind, r.failure, r.n_transported) for r in recs] == [(None, None, 0)] * 4

    class StopHooks(EpisodeHooks):
        stop_on_no_action = True

    recs = run_attempts(ScriptedCell(2, []), Scripted(give_up=True), StopHooks(), "e", 4)
    assert len(recs) == 1


def test_an_attempt_is_a_sequence_of_primitives_until_the_policy_stops() -> None:
    cell = ScriptedCell(3, [[], [], [2]])
    recs = run_attempts(cell, Scripted(follow=2), EpisodeHooks(), "e", 1)
    assert len(cell.executed) == 3
    (rec,) = recs
    assert rec.moved == [2] and rec.n_transported == 1 and rec.failure is None
    assert rec.duration_s == 3.0 and len(rec.follow_ups) == 2
    assert rec.follow_ups[0]["z"] == pytest.approx(0.03)
    assert AttemptRecord.from_dict(rec.to_dict()) == rec


def test_follow_ups_end_at_max_steps() -> None:
    cell = ScriptedCell(1, [])
    run_attempts(cell, Scripted(follow=10 * MAX_STEPS), EpisodeHooks(), "e", 1)
    assert len(cell.executed) == MAX_STEPS


def test_weld_lift_turns_picks_into_welds() -> None:
    cell = ScriptedCell(1, [[0]])
    (rec,) = run_attempts(cell, Scripted(), EpisodeHooks(), "e", 1, lift="weld")
    assert cell.executed[0].lift == "weld" and rec.action["lift"] == "weld"


def test_invalid_physics_raises() -> None:
    with pytest.raises(PhysicsError):
        run_attempts(ScriptedCell(1, [[0]], valid=False), Scripted(), EpisodeHooks(), "e", 1)


def test_hooks_see_each_step_in_order() -> None:
    seen: list[Step] = []

    class Watch(EpisodeHooks):
        def after_attempt(self, cell: object, step: Step) -> None:
            seen.append(step)

    run_attempts(ScriptedCell(2, [[0], [1]]), Scripted(), Watch(), "e", 2)
    assert [s.record.index for s in seen] == [0, 1]
    assert all(s.decision.grasp is not None and s.outcomes for s in seen)


def test_bin_seed_depends_on_shape_and_episode_not_on_anything_else() -> None:
    assert bin_seed(0, "u_bolt", 1) == bin_seed(0, "u_bolt", 1)
    assert len({bin_seed(0, "u_bolt", 1), bin_seed(0, "u_bolt", 2), bin_seed(1, "u_bolt", 1)}) == 3
    assert 0 <= bin_seed(10**6, "s_hook", 99) < 2**31


def test_an_episode_can_start_from_a_saved_state() -> None:
    from untwine.policies import make_policy

    first = open_cell(["u_bolt:4"], seed=5)
    state = first.get_state()
    first.close()
    runs = []
    for _ in range(2):
        cell = open_cell(["u_bolt:4"], seed=999, state=state)  # the state wins over the seed
        recs = run_attempts(cell, make_policy("fge"), EpisodeHooks(), "s", 2)
        runs.append([dataclasses.replace(r, compute_s=0.0) for r in recs])
        cell.close()
    assert runs[0] == runs[1] and runs[0][0].kind == "pick"


class FlakyCell(ScriptedCell):
    """Blows up on the attempts listed in ``bad``; saves and restores its part places."""

    def __init__(self, n: int, script: list[list[int]], bad: set[int]) -> None:
        super().__init__(n, script)
        self.bad = bad
        self.restored = 0

    def get_state(self) -> list[str]:
        return list(self.where)

    def set_state(self, state: list[str]) -> None:
        self.where = list(state)
        self.restored += 1

    def execute(self, action: Action) -> Outcome:
        if len(self.executed) in self.bad:
            self.executed.append(action)
            self.where = ["outside"] * len(self.where)  # the blow-up scatters everything
            raise PhysicsError("physics exploded")
        return super().execute(action)


def test_a_physics_failure_costs_only_the_attempt_in_flight() -> None:
    cell = FlakyCell(3, [[0], [1], [2]], bad={1})
    policy = Scripted()
    recs = run_attempts(cell, policy, EmptyBin(), "e", 10)
    assert cell.restored == 1
    assert [r.valid for r in recs] == [True, False, True, True]
    assert recs[1].moved == [] and "exploded" in recs[1].info["error"]
    assert [r.moved for r in recs if r.valid] == [[0], [1], [2]]
    assert policy.records[1] is recs[1]  # the policy saw it as an attempt that moved nothing
    assert cell.part_locations() == ["goal"] * 3


def test_a_cell_that_cannot_restore_raises() -> None:
    class NoState(ScriptedCell):
        def execute(self, action: Action) -> Outcome:
            raise PhysicsError("boom")

    with pytest.raises(PhysicsError):
        run_attempts(NoState(1, []), Scripted(), EpisodeHooks(), "e", 1)


def test_a_simulated_blow_up_restores_the_bin_and_the_episode_goes_on(
    tmp_path, monkeypatch
) -> None:
    monkeypatch.chdir(tmp_path)  # MuJoCo writes its warning log to MUJOCO_LOG.TXT here
    from untwine.policies import make_policy
    from untwine.sim import SimCell

    class Kick(SimCell):
        """The first action starts with a part flung at 1e6 m/s: the physics must fail."""

        kicked = False

        def execute(self, action: Action) -> Outcome:
            if not self.kicked:
                self.kicked = True
                self.data.qvel[self.idx.part_dofs[0]] = 1e6
            return super().execute(action)

    cell = Kick()
    cell.reset(["u_bolt:3"], seed=4)
    before = cell.part_positions().copy()

    class Watch(EpisodeHooks):
        def after_attempt(self, cell: SimCell, step: Step) -> None:
            if not step.record.valid:  # back where it was before the attempt
                np.testing.assert_allclose(cell.part_positions(), before, atol=1e-9)

    recs = run_attempts(cell, make_policy("fge"), Watch(), "kick", 2)
    assert [r.valid for r in recs] == [False, True]
    assert "physics" in recs[0].info["error"] and cell.valid
    assert recs[1].grasp != recs[0].grasp  # the failed grasp counts as a miss
    assert recs[1].moved, "the second attempt works on the restored bin"
    cell.close()


def test_a_part_dragged_out_counts_once_in_the_attempt_that_dragged_it() -> None:
    """Attempt 0 takes part 0 to the goal and drags part 1 onto the floor; attempt 1 takes
    part 2: only attempt 0 counts a part outside (part 1 still lies there after attempt 1)."""

    class Dragging(ScriptedCell):
        def execute(self, action: Action) -> Outcome:
            self.executed.append(action)
            if len(self.executed) == 1:
                self.where[0], self.where[1] = "goal", "outside"
                moved, transported = [0, 1], [0]
            else:
                self.where[2] = "goal"
                moved, transported = [2], [2]
            return Outcome(
                action,
                moved=moved,
                destinations=dict(enumerate(self.where)),
                transported=transported,
                duration_s=1.0,
                failure=failure_label(len(transported)),
            )

    recs = run_attempts(Dragging(3, []), Scripted(), EpisodeHooks(), "e", 2)
    assert recs[0].info["outside"] == 1
    assert "outside" not in recs[1].info


class _Why(Scripted):
    """Scripted, with a decision info of every kind a policy may put there."""

    def decide(self, obs: Observation, cell: object = None) -> Decision:
        d = super().decide(obs, cell)
        d.info = {
            "liftable": 0.7,
            "rule": "a",
            "n": np.int64(3),
            "score": np.float32(0.5),
            "drop": True,
            "none": None,
            "nan": float("nan"),
            "plan": object(),
            "map": np.zeros(3),
        }
        return d


def test_every_record_keeps_the_scalars_of_its_decision() -> None:
    recs = run_attempts(ScriptedCell(1, [[0]]), _Why(), EmptyBin(), "e", 3)
    why = recs[0].info["decision"]
    assert why == {"liftable": 0.7, "rule": "a", "n": 3, "score": 0.5, "drop": True, "none": None}
    assert type(why["n"]) is int and type(why["score"]) is float  # JSON as they are
    plain = run_attempts(ScriptedCell(1, [[0]]), Scripted(), EmptyBin(), "e", 3)
    assert "decision" not in plain[0].info  # nothing to say: nothing added
