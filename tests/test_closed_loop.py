"""Chapter 5's closed-loop decisions on hand-made wrist traces: the sensor's reading,
algorithm 3's stop / regrasp / finish, algorithm 4's tuning."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from untwine.cell import sensor_fz
from untwine.errors import UntwineError
from untwine.policies.closed_loop import (
    LoopParams,
    Tuning,
    f_fail_from,
    lift_check,
    transport_check,
    tune,
)

W = 0.111 * 9.81  # one harness_74
P = LoopParams(f_stop=3.0, f_fail=1.3)


def _trace(f, duration: float = 2.0, hz: float = 500.0, noise: float = 0.02, seed: int = 0):
    t = np.arange(0.0, duration, 1.0 / hz)
    return t, f(t) + np.random.default_rng(seed).normal(0, noise, t.size)


def test_the_sensor_reads_20_hz_and_filters_spikes_causally() -> None:
    t = np.arange(0.0, 2.0, 0.002)
    fz = np.where(t >= 1.0, 2.0, 1.0)
    fz[100] = 50.0  # a one-sample spike at 0.2 s
    ts, f = sensor_fz(t, fz)
    assert ts.size == 40 and np.allclose(np.diff(ts), 0.05)
    assert f.max() <= 2.0  # the spike is gone
    before = f[ts < 1.0]
    assert np.all(before == 1.0)  # nothing of the step leaks backwards
    assert f[-1] == 2.0 and f[ts >= 1.0][0] == 1.0  # the median lags behind the step


def test_sensor_errors() -> None:
    with pytest.raises(UntwineError, match="one time per reading"):
        sensor_fz(np.zeros(3), np.zeros(2))
    with pytest.raises(UntwineError, match="backwards"):
        sensor_fz(np.array([0.0, 1.0, 0.5]), np.zeros(3))
    assert sensor_fz(np.array([np.nan]), np.array([1.0]))[1].size == 0


def test_lift_of_one_harness_goes_on() -> None:
    t, fz = _trace(lambda t: W * np.clip(t / 1.5, 0, 1))  # the harness comes up off the pile
    assert lift_check(t, fz, P) == ("ok", None)


def test_lift_with_a_snag_stops_when_it_crosses_f_stop() -> None:
    t, fz = _trace(lambda t: np.where(t < 1.2, W * t / 1.5, W + 6.0 * (t - 1.2)))
    verdict, when = lift_check(t, fz, P)
    crossing = 1.2 + (3.0 - W) / 6.0  # where the raw load crosses F_stop
    # the median over 11 readings at 20 Hz answers about a quarter of a second late
    assert verdict == "stop" and crossing < when <= crossing + 0.3


def test_a_lift_starting_with_a_jerk_reads_through_the_filters_history() -> None:
    """A lift that restarts after a swing: one harness hung still (the hold's readings) and
    the restart's jerk reads 2.2 N for 0.15 s. Read from the lift's start with the hold as
    the filter's history (``since``), the jerk is three of eleven readings and the lift
    goes on; read from a fresh window it is the first reading and stops the lift at once
    (what stopped ours_g's restarted lifts at 1.6-2.3 weights, 0.06-0.11 s after each
    swing). A load that stays over F_stop still stops, later by the filter's lag."""
    p = LoopParams(f_stop=1.5 * W, f_fail=1.3 * W)
    t = np.arange(0.0, 2.0, 0.002)
    jerk = np.where(t < 1.0, W, np.where(t < 1.15, 2.2, W))
    assert lift_check(t, jerk, p, since=1.0) == ("ok", None)
    verdict, when = lift_check(t[t >= 1.0], jerk[t >= 1.0], p)
    assert verdict == "stop" and when == pytest.approx(1.0)
    snag = np.where(t < 1.0, W, 2.2)
    verdict, when = lift_check(t, snag, p, since=1.0)
    assert verdict == "stop" and 1.2 < when <= 1.3  # six of eleven readings over F_stop
    ts, f = sensor_fz(t, jerk, since=1.0)
    assert ts[0] >= 1.0 and ts.size == 20 and f.max() == pytest.approx(W)


def test_a_transport_after_a_jerky_spin_finishes_on_one_harness() -> None:
    """The same history for a transport: a spin's last jerk at the start of the carry is
    filtered with the readings before it, and one harness finishes."""
    p = LoopParams(f_stop=1.5 * W, f_fail=1.3 * W)
    t = np.arange(0.0, 3.0, 0.002)
    fz = np.where((t >= 1.0) & (t < 1.15), 2.5, W)
    assert transport_check(t, fz, p, since=1.0)[0] == "finish"
    assert transport_check(t[t >= 1.0], fz[t >= 1.0], p)[0] == "retry"


def test_lift_holding_the_end_of_a_long_harness_asks_for_a_regrasp() -> None:
    t, fz = _trace(lambda t: 0.05 + 0.0 * t)  # nothing loads the gripper
    assert lift_check(t, fz, P) == ("regrasp", None)
    assert lift_check(np.zeros(0), np.zeros(0), P) == ("regrasp", None)


@pytest.mark.parametrize(
    ("f", "verdict"),
    [
        (lambda t: W + 0 * t, "finish"),  # one harness all the way
        (lambda t: 2 * W + 0 * t, "retry"),  # two came along
        (lambda t: W + 3.0 * np.exp(-(((t - 1.0) / 0.5) ** 2)), "retry"),  # snag mid-way
        (lambda t: W + 3.0 * np.exp(-(((t - 1.0) / 0.1) ** 2)), "finish"),  # a knock
        (lambda t: np.where(t < 1.5, 2 * W, W), "finish"),  # the second one fell off
    ],
)
def test_transport_check(f, verdict: str) -> None:  # noqa: ANN001
    t, fz = _trace(f)
    got, final = transport_check(t, fz, P)
    assert got == verdict and final is not None


def test_f_fail_settles_between_one_and_two_harnesses() -> None:
    rng = np.random.default_rng(1)
    finals = list(W + rng.normal(0, 0.02, 20)) + [2 * W, 2.1 * W, 1.9 * W]
    f = f_fail_from(finals)
    assert W < f < 1.5 * W
    assert f_fail_from(finals[:2]) is None


@settings(max_examples=40, deadline=None)
@given(st.floats(0.3, 3.0), st.integers(5, 30), st.integers(0, 1000))
def test_f_fail_is_above_the_single_cluster_for_any_weight(w: float, n: int, seed: int) -> None:
    rng = np.random.default_rng(seed)
    finals = list(w + rng.normal(0, 0.01 * w, n))
    f = f_fail_from(finals)
    assert f > max(finals) - 0.02 * w and f < 1.5 * w


def test_tune_follows_algorithm_4() -> None:
    tuning = Tuning(LoopParams())
    # a lift passed, the transport stopped: F_stop comes down by dF
    p = tune(tuning, stopped_lift=False, stopped_transport=True, final_fz=None,
             transport_failed=False)  # fmt: skip
    assert p.f_stop == pytest.approx(2.9) and p.swing == LoopParams().swing
    # a failed transport: the swing grows by d_theta, within the joint limits
    p = tune(tuning, False, False, None, transport_failed=True)
    assert p.swing[0] == pytest.approx(math.pi / 4 + math.pi / 18)
    for _ in range(20):
        p = tune(tuning, False, False, None, transport_failed=True)
    assert p.swing == pytest.approx(LoopParams().swing_limit)
    # clean attempts teach F_fail the weight of one harness
    for f in W + np.random.default_rng(2).normal(0, 0.01, 6):
        p = tune(tuning, False, False, float(f), False)
    assert W < p.f_fail < 1.2 * W
    assert len(tuning.history) == 28 and tuning.history[-1] == (p.f_stop, p.f_fail)


def test_f_stop_never_falls_to_f_fail() -> None:
    tuning = Tuning(LoopParams(f_stop=1.15, f_fail=1.0))
    for _ in range(5):
        p = tune(tuning, False, True, None, False)
    assert p.f_stop > p.f_fail


def test_params_are_checked() -> None:
    with pytest.raises(UntwineError, match="F_fail < F_stop"):
        LoopParams(f_stop=1.0, f_fail=2.0)
    with pytest.raises(UntwineError, match="joint limits"):
        LoopParams(swing=(3.0, 0.0, 0.0))


# ------------------------------------------------------------------ exact behaviour
def test_sensor_samples_and_holds_on_the_trace_clock() -> None:
    t = np.array([5.0, 5.02, 5.02, 5.06, 5.1])  # starts late, a repeated time is fine
    fz = np.array([1.0, 2.0, 3.0, 4.0, 5.0])
    ts, f = sensor_fz(t, fz, rate_hz=20.0, width=1)
    assert ts.tolist() == pytest.approx([5.0, 5.05, 5.1])  # both ends included
    assert f.tolist() == [1.0, 3.0, 5.0]  # the latest sample at or before each tick


def test_sensor_median_window_is_exactly_width() -> None:
    t = np.arange(6) / 20.0
    fz = np.array([0.0, 9.0, 9.0, 0.0, 0.0, 0.0])
    _, f = sensor_fz(t, fz, width=3)
    assert f.tolist() == [0.0, 4.5, 9.0, 9.0, 0.0, 0.0]


@pytest.mark.parametrize(("rate", "width"), [(0.0, 11), (-1.0, 11), (20.0, 0)])
def test_sensor_settings_are_checked(rate: float, width: int) -> None:
    with pytest.raises(UntwineError, match="^the sensor rate and the filter width must be "):
        sensor_fz(np.zeros(2), np.zeros(2), rate_hz=rate, width=width)
    assert sensor_fz(np.array([0.0, 0.5]), np.ones(2), rate_hz=0.5, width=1)[1].size == 1


@pytest.mark.parametrize(
    "kw",
    [
        {"f_fail": 0.0},
        {"f_fail": 3.0},
        {"omega": 0.0},
        {"repeats": 0},
        {"d_f": 0.0},
        {"d_theta": 0.0},
        {"swing": (0.1, 0.2)},
        {"swing_limit": (1.0, 1.0)},
        {"swing": (-0.1, 0.0, 0.0)},
    ],
)
def test_each_bad_setting_is_refused(kw: dict) -> None:
    with pytest.raises(UntwineError):
        LoopParams(**kw)
    with pytest.raises(UntwineError, match=r"^a swing has three joint angles \(theta_3"):
        LoopParams(swing=(0.1,))


def test_settings_at_their_bounds_are_fine() -> None:
    p = LoopParams(omega=0.5, repeats=1, d_f=0.01, d_theta=0.01, swing=(0.0, 0.0, 0.0))
    assert p.repeats == 1
    LoopParams(swing=LoopParams().swing_limit)
    with pytest.raises(UntwineError, match="^swing speed, repeats and tuning steps must be"):
        LoopParams(omega=0.0)


def test_lift_check_edges() -> None:
    flat = np.full(200, P.f_stop)
    t = np.arange(200) / 100.0
    assert lift_check(t, flat, P)[0] == "ok"  # at F_stop is not above it
    assert lift_check(np.array([0.0]), np.array([0.1]), P) == ("regrasp", None)
    assert lift_check(np.array([0.0]), np.array([1.0]), P) == ("ok", None)
    assert lift_check(t, np.full(200, 1.0), P) == ("ok", None)  # flat but loaded: one harness
    assert lift_check(t, 0.25 * t / 2.0, P) == ("ok", None)  # light but rising
    late = t + 10.0  # the lift starts at t = 10 s: the fit is from its start
    assert lift_check(late, np.full(200, 0.29), P) == ("regrasp", None)
    assert lift_check(late, np.full(200, 0.31), P) == ("ok", None)


def test_transport_check_edges() -> None:
    t = np.arange(100) / 20.0
    at_stop = np.where(t < 2.0, P.f_stop, W)  # touches F_stop, never above it
    assert transport_check(t, at_stop, P)[0] == "finish"
    assert transport_check(t, np.full(100, P.f_fail), P)[0] == "retry"  # F_fail is not below
    assert transport_check(np.zeros(0), np.zeros(0), P) == ("retry", None)
    assert transport_check(np.array([0.0]), np.array([W]), P) == ("finish", pytest.approx(W))
    # the last filtered reading decides: two harnesses until the second last, one at the end
    fz = np.r_[np.full(94, 2 * W), np.full(6, W)]
    got, final = transport_check(t, fz, P)
    assert (got, final) == ("finish", pytest.approx(W))


def test_f_fail_by_hand() -> None:
    # sorted [0.9, 1.0, 1.1]: flattest at 0.9; within 0.18 of it 0.9 and 1.0 (median 0.95,
    # deviations 0.05): 0.9 + 3 x 0.05
    assert f_fail_from([1.1, 0.9, 1.0]) == pytest.approx(1.05)
    # a tight cluster and two heavier loads: 1.0 + 5 % (no spread)
    assert f_fail_from([1.0] * 5 + [2.0, 2.0]) == pytest.approx(1.05)
    assert f_fail_from([1.0, float("nan"), 1.0]) is None
    # the flattest run need not come first: sorted [0.5, 1 x 5, 1.6] is flattest at 1.0
    assert f_fail_from([1.6, 1.0, 0.5, 1.0, 1.0, 1.0, 1.0]) == pytest.approx(1.05)


def test_tune_edges() -> None:
    # F_stop - dF equal to F_fail: it stays (F_stop must stay above F_fail)
    tuning = Tuning(LoopParams(f_stop=1.5, f_fail=1.25, d_f=0.25))
    assert tune(tuning, False, True, None, False).f_stop == 1.5
    # an F_fail estimate (1.05 N) not below F_stop - dF (1.05 N) is not taken
    tuning = Tuning(LoopParams(f_stop=1.2, f_fail=0.5, d_f=0.15))
    for _ in range(3):
        p = tune(tuning, False, False, 1.0, False)
    assert p.f_fail == 0.5


def test_an_empty_gripper_teaches_f_fail_nothing() -> None:
    """A missed grasp 'finishes' with ~0 N before release: that final is no harness's weight
    (below the flat lift's load) and never pulls F_fail down to zero (a benchmark episode
    once tuned F_fail to -4e-16 N this way and stopped)."""
    tuning = Tuning(LoopParams(f_stop=1.6, f_fail=1.4))
    for f in (1.08, 1.09, 0.0, -4e-16, 0.0, 0.0, 1.085):
        p = tune(tuning, False, False, f, False)
    assert tuning.finals == [1.08, 1.09, 1.085]
    assert 1.09 < p.f_fail < 1.4


def test_a_final_force_of_exactly_the_flat_load_is_an_empty_gripper() -> None:
    """F_z before release exactly at ``flat_load`` (0.3 N) is no load: it is not recorded."""
    tuning = Tuning(LoopParams())
    for _ in range(4):
        tune(tuning, False, False, 0.3, False)
    assert tuning.finals == []
    tune(tuning, False, False, 0.30001, False)
    assert tuning.finals == [0.30001]


def test_an_f_fail_estimate_of_exactly_the_flat_load_is_not_taken() -> None:
    """F_fail must come out above ``flat_load``: with ``flat_load`` set to exactly the
    estimate of the finals 0.25, 0.25, 0.27 it stays at 1 N; just below, it is taken."""
    est = f_fail_from([0.25, 0.25, 0.27])
    assert est is not None and 0.25 < est < 0.27
    for flat, want in ((est, 1.0), (est - 0.001, est)):
        tuning = Tuning(LoopParams(flat_load=flat))
        tuning.finals = [0.25, 0.25]
        assert tune(tuning, False, False, 0.27, False).f_fail == pytest.approx(want)
