"""The seam (``untwine.cell``): actions and their checks, outcomes, attempt records, the
thesis's failure labels, exactly, without a simulator."""

from __future__ import annotations

import math

import numpy as np
import pytest

from untwine.cell import (
    ACTION_KINDS,
    GOAL_KINDS,
    HARNESS_ACTIONS,
    Action,
    AttemptRecord,
    LoopParams,
    Observation,
    Outcome,
    failure_label,
    lift_check,
    needs_recovery,
    sensor_fz,
)
from untwine.errors import UntwineError
from untwine.vision.depth import DepthFrame
from untwine.vision.grasp import Grasp


def test_the_seven_actions_are_table_4_1() -> None:
    """Helix turns 0, pi, pi, 2pi, 2pi, 4pi, 4pi; a half-turn spin on every second one;
    complexities 0..6; the real robot's times and successes of 80."""
    rows = [(a.theta_h, a.theta_s, a.complexity, a.thesis_time, a.thesis_success)
            for a in HARNESS_ACTIONS.values()]  # fmt: skip
    p = math.pi
    assert list(HARNESS_ACTIONS) == ["a_dl", "a_h", "a_hs", "a_f", "a_fs", "a_tf", "a_tfs"]
    assert rows == [
        (0.0, 0.0, 0, 1.2, 31),
        (p, 0.0, 1, 2.3, 47),
        (p, p / 2, 2, 2.8, 60),
        (2 * p, 0.0, 3, 5.0, 65),
        (2 * p, p / 2, 4, 5.5, 66),
        (4 * p, 0.0, 5, 8.2, 70),
        (4 * p, p / 2, 6, 8.7, 72),
    ]
    assert ("pick", "drop", "pull", *HARNESS_ACTIONS, "loop") == ACTION_KINDS
    assert ("pick", "pull", *HARNESS_ACTIONS, "loop") == GOAL_KINDS


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"kind": "grab"}, r"^unknown action kind 'grab'; known: pick, drop, pull, a_dl, "),
        ({"bin": "floor"}, r"^unknown bin 'floor'; known: main, buffer, goal$"),
        ({"recover_bin": "floor"}, r"^unknown recover_bin 'floor'; known: main, buffer, goal$"),
        ({"lift": "magnet"}, r"^unknown lift mode 'magnet'; known: gripper, weld$"),
        ({"x": math.nan}, r"^action x must be finite, got nan$"),
        ({"y": math.inf}, r"^action y must be finite, got inf$"),
        ({"z": -math.inf}, r"^action z must be finite, got -inf$"),
        ({"yaw": math.nan}, r"^action yaw must be finite"),
        ({"pull_angle": math.inf}, r"^action pull_angle must be finite"),
        ({"pull_distance": math.nan}, r"^action pull_distance must be finite"),
        ({"x": 5.01}, r"^action x = 5.01 m is absurd \(more than 5 m\)$"),
        ({"y": -5.01}, r"^action y = -5.01 m is absurd"),
        ({"z": 6.0}, r"^action z = 6.0 m is absurd"),
        ({"width": -0.001}, r"^action width must be in \[0, 1\] m, got -0.001$"),
        ({"width": 1.001}, r"^action width must be in \[0, 1\] m"),
        ({"pull_distance": -0.01}, r"^pull distance must be in \[0, 1\] m, got -0.01$"),
        ({"pull_distance": 1.01}, r"^pull distance must be in \[0, 1\] m"),
        ({"place_limit": 0.0}, r"^place limit must be in \(0, 1000\) N, got 0.0$"),
        ({"place_limit": 1000.0}, r"^place limit must be in \(0, 1000\) N"),
        ({"loop": LoopParams()}, r"^only a loop action has loop parameters, not 'pick'$"),
        ({"kind": "a_dl", "shake": 2}, r"^only a pick, a drop or a pull shakes .*, not 'a_dl'$"),
        ({"kind": "loop", "shake": 2}, r"^only a pick, a drop or a pull shakes its load"),
        ({"kind": "drop", "shake": -1}, r"^action shake must be 0-20 cycles, got -1$"),
        ({"kind": "drop", "shake": 21}, r"^action shake must be 0-20 cycles, got 21$"),
        ({"kind": "drop", "shake": 1.5}, r"^action shake is a whole number of cycles, got 1.5$"),
        ({"kind": "drop", "shake": True}, r"^action shake is a whole number of cycles"),
    ],
)
def test_an_action_refuses_each_bad_field_with_its_own_message(kwargs: dict, message: str) -> None:
    base = {"kind": "pick", "x": 0.0, "y": 0.0, "z": 0.0}
    with pytest.raises(UntwineError, match=message):
        Action(**{**base, **kwargs})


def test_an_action_takes_every_value_at_its_bounds() -> None:
    """Yaw and pull angle are not bounded (any finite angle), positions up to 5 m,
    openings and pull lengths 0..1 m inclusive, a place limit just inside (0, 1000) N."""
    for kw in (
        {"x": 5.0, "y": -5.0, "z": 5.0},
        {"yaw": 100.0, "pull_angle": -100.0},
        {"width": 0.0, "pull_distance": 0.0},
        {"width": 1.0, "pull_distance": 1.0},
        {"place_limit": 1e-6},
        {"place_limit": 999.9},
        {"bin": "buffer", "lift": "weld"},
        {"bin": "goal"},
    ):
        Action("pick", **{"x": 0.0, "y": 0.0, "z": 0.0, **kw})
    for kind in ACTION_KINDS:
        Action(kind, 0.0, 0.0, 0.0)


def test_a_loop_action_gets_the_thesis_parameters_and_others_have_none() -> None:
    loop = Action("loop", 0.1, 0.2, 0.01)
    assert loop.loop == LoopParams() and loop.loop_params == LoopParams()
    pick = Action("pick", 0.1, 0.2, 0.01)
    assert pick.loop is None and pick.loop_params == LoopParams()
    mine = LoopParams(f_stop=2.5, f_fail=0.8)
    assert Action("loop", 0.0, 0.0, 0.0, loop=mine).loop_params is mine


def test_an_action_goes_through_a_dict_and_back_unchanged() -> None:
    a = Action("pull", 0.1, -0.2, 0.03, yaw=0.5, width=0.02, bin="buffer", pull_angle=1.2,
               pull_distance=0.07, lift="weld", place_limit=2.5)  # fmt: skip
    d = a.to_dict()
    assert d == {
        "kind": "pull", "x": 0.1, "y": -0.2, "z": 0.03, "yaw": 0.5, "width": 0.02,
        "bin": "buffer", "pull_angle": 1.2, "pull_distance": 0.07, "lift": "weld",
        "place_limit": 2.5,
    }  # fmt: skip
    assert Action.from_dict(d) == a
    assert a.position == (0.1, -0.2, 0.03)
    plain = Action("pick", 0.0, 0.0, 0.0)
    assert "place_limit" not in plain.to_dict() and "loop" not in plain.to_dict()
    assert "shake" not in plain.to_dict()
    shaken = Action("pick", 0.0, 0.0, 0.0, shake=16)
    assert Action.from_dict(shaken.to_dict()) == shaken
    drop = Action("drop", 0.0, 0.0, 0.0, shake=4)
    assert drop.to_dict()["shake"] == 4 and Action.from_dict(drop.to_dict()) == drop
    assert Action.from_dict({**drop.to_dict(), "shake": 4.0}) == drop  # JSON may say 4.0
    for bad in (4.5, "4", math.inf):
        with pytest.raises(UntwineError, match="action shake is a whole number"):
            Action.from_dict({**drop.to_dict(), "shake": bad})
    assert "recover_bin" not in plain.to_dict()
    weighed = Action("pick", 0.0, 0.0, 0.0, place_limit=0.5, recover_bin="buffer")
    assert weighed.to_dict()["recover_bin"] == "buffer"
    assert Action.from_dict(weighed.to_dict()) == weighed
    assert plain.to_dict()["width"] is None
    # the defaults of a dict that names only what must be there
    assert Action.from_dict({"kind": "pick", "x": 0, "y": 0, "z": 0}) == plain
    loop = Action("loop", 0.0, 0.0, 0.0, loop=LoopParams(f_stop=2.0))
    assert Action.from_dict(loop.to_dict()) == loop


@pytest.mark.parametrize(
    ("d", "message"),
    [
        ({"kind": "pick", "x": 0, "y": 0}, r"^action is missing the field 'z'$"),
        ({"x": 0, "y": 0, "z": 0}, r"^action is missing the field 'kind'$"),
        ({"kind": "pick", "x": "left", "y": 0, "z": 0}, r"^action has a bad value: could not "),
        ({"kind": "pick", "x": 0, "y": 0, "z": 0, "width": [1]}, r"^action has a bad value: "),
    ],
)
def test_a_bad_action_dict_is_a_one_line_error(d: dict, message: str) -> None:
    with pytest.raises(UntwineError, match=message):
        Action.from_dict(d)


def test_an_action_from_a_grasp_is_its_world_point_with_the_margin() -> None:
    hm = DepthFrame(np.zeros((20, 30), np.float32), pixel_size=0.001)
    g = Grasp(u=10.0, v=5.0, yaw=0.3, width=0.02, height=0.004, score=1.0)
    p = hm.grasp_to_world(10.0, 5.0, 0.004)
    a = Action.from_grasp(g, hm, kind="drop", bin="buffer", margin=0.002, lift="weld")
    assert (a.kind, a.bin, a.lift) == ("drop", "buffer", "weld")
    assert a.position == pytest.approx(tuple(float(c) for c in np.ravel(p)))
    assert a.yaw == pytest.approx(0.3) and a.width == pytest.approx(0.024)
    assert Action.from_grasp(g, hm, width=0.05).width == 0.05
    assert Action.from_grasp(g, hm).kind == "pick"


def test_an_outcome_reports_its_success_rate_and_dict() -> None:
    a = Action("pick", 0.0, 0.0, 0.0)
    force = np.zeros((5, 7), np.float32)
    force[:, 0] = [0.0, 0.01, 0.02, 0.03, 0.04]
    force[:, 3] = [0.0, 0.123456, 0.2, 0.3, 0.4]
    out = Outcome(a, moved=[3], destinations={3: "goal", 4: "main"}, transported=[3],
                  force=force, duration_s=2.5, info={"k": np.float32(1.5)})  # fmt: skip
    assert out.success and out.force_rate_hz == pytest.approx(100.0)
    d = out.to_dict()
    assert d["destinations"] == {"3": "goal", "4": "main"} and d["transported"] == [3]
    assert (d["moved"], d["duration_s"], d["failure"], d["valid"]) == ([3], 2.5, None, True)
    assert d["info"] == {"k": 1.5} and d["action"] == a.to_dict()
    assert d["force"]["columns"] == ["t", "fx", "fy", "fz", "tx", "ty", "tz"]
    assert d["force"]["rate_hz"] == pytest.approx(100.0)
    assert d["force"]["data"][1][3] == 0.12346  # rounded to five decimals
    assert "force" not in out.to_dict(with_force=False)
    assert not Outcome(a, failure="A").success
    assert not Outcome(a, valid=False).success
    assert Outcome(a, force=force[:1]).force_rate_hz == 0.0
    still = force.copy()
    still[:, 0] = 1.0  # every sample at one time: no rate
    assert Outcome(a, force=still).force_rate_hz == 0.0


def test_failure_labels_are_the_thesis_modes() -> None:
    assert [failure_label(n) for n in (0, 1, 2, 5)] == ["A", None, "B", "B"]


def test_an_attempt_record_counts_goals_as_thesis_3_5_1_does() -> None:
    def rec(kind: str | None, n: int = 1, **info: object) -> AttemptRecord:
        return AttemptRecord("e", 0, kind, n, failure_label(n), 1.0, 0.1, info=dict(info))

    assert [rec(k).is_goal for k in ("pick", "pull", "a_dl", "a_tfs", "loop")] == [True] * 5
    assert not rec("drop").is_goal and not rec(None).is_goal
    assert not rec("a_dl", recovered=True).is_goal and not rec("a_dl", recovered=True).success
    assert rec("pick").success and not rec("pick", 0).success and not rec("pick", 2).success
    assert not rec("drop").success


def test_an_attempt_record_goes_through_a_dict_and_back() -> None:
    r = AttemptRecord("ep-1", 4, "pull", 2, "B", 2.0, 0.05, bin="buffer",
                      grasp={"u": 1.0, "v": 2.0}, action={"kind": "pull"}, moved=[2],
                      info={"a": 1}, follow_ups=[{"kind": "pick"}], valid=False)  # fmt: skip
    d = r.to_dict()
    assert list(d) == ["episode", "index", "kind", "bin", "n_transported", "failure",
                       "duration_s", "compute_s", "grasp", "action", "moved", "info",
                       "follow_ups", "valid"]  # fmt: skip
    assert AttemptRecord.from_dict(d) == r
    short = AttemptRecord.from_dict({"episode": "e", "index": "3", "n_transported": "0",
                                     "duration_s": "1", "compute_s": 0})  # fmt: skip
    assert short == AttemptRecord("e", 3, None, 0, None, 1.0, 0.0)
    assert short.valid and short.bin == "main" and short.follow_ups == []


def test_force_recovery_reads_the_last_third_of_the_hold_as_the_sensor_does() -> None:
    t = np.arange(0.0, 3.0, 0.002)
    assert not needs_recovery(t[:0], t[:0], 1.0)  # no readings: nothing to put back
    assert needs_recovery(t, np.full_like(t, 1.2), 1.0)
    assert not needs_recovery(t, np.full_like(t, 1.0), 1.0)  # at the limit: one harness
    # heavy for the first two thirds, light in the last: a snag that let go
    let_go = np.where(t < 2.0, 3.0, 0.5)
    assert not needs_recovery(t, let_go, 1.0)
    # light at first, heavy in the last third: still hooked at the end
    assert needs_recovery(t, np.where(t < 2.0, 0.5, 3.0), 1.0)
    # a short hold: one reading decides
    assert needs_recovery(np.array([0.0]), np.array([2.0]), 1.0)


def test_the_last_third_of_a_short_hold_is_at_least_one_reading() -> None:
    """Readings at the sensor's 20 Hz are filtered by the causal median of 11: raw 0, 0, 2,
    2, 2 read 0, 0, 0, 1, 2 (five readings: the last one decides); six raw 0, 0, 0, 2, 2,
    2 read 0, 0, 0, 0, 0, 1 (the last two decide: their median is 0.5)."""
    t = np.arange(6) * 0.05
    five = np.array([0.0, 0.0, 2.0, 2.0, 2.0])
    assert sensor_fz(t[:5], five)[1].tolist() == [0.0, 0.0, 0.0, 1.0, 2.0]
    assert needs_recovery(t[:5], five, 1.5)
    six = np.array([0.0, 0.0, 0.0, 2.0, 2.0, 2.0])
    assert sensor_fz(t, six)[1].tolist() == [0.0, 0.0, 0.0, 0.0, 0.0, 1.0]
    assert not needs_recovery(t, six, 0.7)


def test_an_empty_trace_reads_nothing_and_times_must_go_forwards() -> None:
    ts, f = sensor_fz(np.zeros(0), np.zeros(0))
    assert ts.shape == (0,) and f.shape == (0,)
    ts, f = sensor_fz([np.nan, 1.0], [0.0, np.nan])  # no finite pair
    assert ts.shape == (0,) and f.shape == (0,)
    with pytest.raises(UntwineError, match=r"^a force trace's times must not go backwards$"):
        sensor_fz([0.0, 0.2, 0.1], [0.0, 0.0, 0.0])


def test_a_lift_read_twice_fits_its_slope() -> None:
    """Two readings 50 ms apart, 0 then 0.25 N raw (filtered 0, 0.125): a slope of 2.5 N/s,
    so the lift is loading something (ok), not flat."""
    assert lift_check(np.array([0.0, 0.05]), np.array([0.0, 0.25]), LoopParams()) == ("ok", None)
    assert lift_check(np.array([0.0]), np.array([0.25]), LoopParams()) == ("regrasp", None)


def test_a_flat_lift_s_load_is_read_at_its_start() -> None:
    """A lift that starts 10 s into the trace, its F_z falling from 0.29 to 0.2 N over 2.5 s
    (a slope of -0.036 N/s, under flat_slope): light at its start and at its end, so the
    gripper holds the end of a long harness (regrasp). Extrapolated back to t = 0 the line
    would read over 1 N."""
    t = np.arange(10.0, 12.5001, 0.01)
    fz = 0.29 - 0.036 * (t - 10.0)
    assert lift_check(t, fz, LoopParams()) == ("regrasp", None)


def test_loop_parameters_go_through_a_dict_and_back() -> None:
    p = LoopParams(f_stop=2.5, f_fail=0.8, swing=(0.5, 0.6, 0.7), omega=1.2, repeats=3,
                   d_f=0.2, d_theta=0.1, swing_limit=(1.0, 1.1, 2.0), flat_slope=0.04,
                   flat_load=0.25)  # fmt: skip
    d = p.to_dict()
    assert d == {
        "f_stop": 2.5, "f_fail": 0.8, "swing": [0.5, 0.6, 0.7], "omega": 1.2, "repeats": 3,
        "d_f": 0.2, "d_theta": 0.1, "swing_limit": [1.0, 1.1, 2.0], "flat_slope": 0.04,
        "flat_load": 0.25,
    }  # fmt: skip
    assert LoopParams.from_dict(d) == p
    assert LoopParams.from_dict({"repeats": "3"}).repeats == 3
    assert LoopParams.from_dict({}) == LoopParams()


def test_an_observation_s_height_map_stands_on_its_known_floor() -> None:
    """A camera frame 0.60-0.61 m deep with the floor known at 0.65 m: heights 4-5 cm (not
    measured from the frame's own farthest depth, which would put them at 0-1 cm)."""
    from untwine.vision.depth import CameraIntrinsics

    k = CameraIntrinsics(fx=500.0, fy=500.0, cx=16.0, cy=12.0, width=32, height=24)
    rng = np.random.default_rng(0)
    frame = DepthFrame(0.6 + 0.01 * rng.random((24, 32)).astype(np.float32), intrinsics=k)
    hm = Observation(frame=frame, floor_depth=0.65).height_map()
    assert float(np.nanmin(hm.data)) > 0.039 and float(np.nanmax(hm.data)) < 0.051
    assert hm.pixel_size == pytest.approx(0.65 / 500.0)
    assert float(np.nanmax(Observation(frame=frame).height_map().data)) < 0.011


def test_a_lift_at_exactly_the_flat_thresholds_is_not_flat() -> None:
    """Strict bounds: one reading (a slope of exactly 0) against a flat slope of 0, and a
    load of exactly the flat load (0.25 N, binary-exact), are not a flat, light lift."""
    from untwine.cell import lift_check

    short = np.arange(0.0, 0.03, 0.002)  # one 20 Hz reading
    assert lift_check(short, np.full_like(short, 0.1), LoopParams(flat_slope=0.0))[0] == "ok"
    assert lift_check(short, np.full_like(short, 0.1), LoopParams())[0] == "regrasp"
    for t in (short, np.arange(0.0, 2.0, 0.002)):
        at = np.full_like(t, 0.25)
        assert lift_check(t, at, LoopParams(flat_load=0.25))[0] == "ok"
        assert lift_check(t, at, LoopParams(flat_load=0.2500001))[0] == "regrasp"


def test_a_lift_s_fitted_load_is_read_at_its_first_reading() -> None:
    """A lift that rises 30 mN/s for 2.4 s, then falls to 0.15 N: its fitted line rises 2 mN/s
    (flat); the flat load is set between the line's value at the first reading and 50 ms
    later: read at the first, the lift is flat and light."""
    from untwine.cell import lift_check, sensor_fz

    t = np.arange(0.0, 3.0, 0.002)
    fz = np.where(t < 2.4, 0.2 + 0.03 * t, 0.15)
    ts, f = sensor_fz(t, fz)
    slope, start = np.polyfit(ts - ts[0], f, 1)
    later = start + slope * (ts[1] - ts[0])
    assert 0 < slope < 0.05 and f[-1] < start < later  # the case as built
    assert lift_check(t, fz, LoopParams(flat_load=0.5 * (start + later)))[0] == "regrasp"
