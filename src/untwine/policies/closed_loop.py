"""Chapter 5's closed loop without the robot: reading the wrist, algorithm 3's decisions and
algorithm 4's online tuning (thesis 5.2.2-5.2.3).

Everything here is decided from the force/torque trace a sensor gives (time and
F_z, the upward load on the wrist in newtons), never from the simulator's state,
so the same code runs on a real cell:

* :func:`untwine.cell.sensor_fz` (the seam's, shared with force recovery): a trace as
  the thesis's sensor read it, sampled at 20 Hz and median-filtered over the last 11
  samples (online: each reading sees only the past);
* :func:`lift_check`: during a lift, ``stop`` when F_z exceeds F_stop (a snag:
  stop and swing), ``regrasp`` when F_z stays flat (the gripper holds the end of
  a harness too long to load it: regrasp at its middle), else ``ok``;
* :func:`transport_check`: ``finish`` when F_z stayed under F_stop during the
  transport and the load before release is under F_fail (one harness), else
  ``retry``;
* :class:`LoopParams` and :func:`tune` (algorithm 4): F_fail from the list of final
  forces of clean attempts (the flattest part of their sorted values: where the
  single-harness readings cluster), F_stop lowered by dF when a lift passed but the
  transport stopped, the swing angles raised by d_theta after a failed transport,
  within the joint limits.

The thesis prints algorithm 3's comparisons reversed (``F < F_stop`` then stop);
its text says a stop happens when F_z *exceeds* F_stop, and that is what is coded.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field

import numpy as np

from untwine.cell import sensor_fz
from untwine.errors import UntwineError


@dataclass(frozen=True)
class LoopParams:
    """Algorithm 3's thresholds and swing, with algorithm 4's steps (thesis 5.3.1)."""

    f_stop: float = 3.0
    """N: a lift or transport reading above this is a snag (stop and swing)."""
    f_fail: float = 1.0
    """N: the load before release must be below this (about one harness's weight)."""
    swing: tuple[float, float, float] = (math.pi / 4, math.pi / 3, math.pi / 3)
    """Swing angles (theta_3, theta_4, theta_5) of the main arm's last three joints, rad."""
    omega: float = math.pi / 2
    """rad/s, the permitted joint speed of a swing."""
    repeats: int = 2
    d_f: float = 0.1
    d_theta: float = math.pi / 18
    swing_limit: tuple[float, float, float] = (math.pi / 2, math.pi / 2, math.pi)
    """The largest swing angles the joints allow."""
    flat_slope: float = 0.05
    """N/s: a lift whose filtered F_z rises slower than this loads nothing (regrasp)."""
    flat_load: float = 0.3
    """N: ... and stays below this (the author's code: intercept < 0.3)."""

    def __post_init__(self) -> None:
        if len(self.swing) != 3 or len(self.swing_limit) != 3:
            raise UntwineError("a swing has three joint angles (theta_3, theta_4, theta_5)")
        if not (0 < self.f_fail < self.f_stop):
            raise UntwineError(f"need 0 < F_fail < F_stop, got {self.f_fail}, {self.f_stop}")
        if self.omega <= 0 or self.repeats < 1 or self.d_f <= 0 or self.d_theta <= 0:
            raise UntwineError("swing speed, repeats and tuning steps must be positive")
        if any(not 0 <= a <= lim for a, lim in zip(self.swing, self.swing_limit, strict=True)):
            raise UntwineError(f"swing angles {self.swing} outside the joint limits")


def lift_check(t: np.ndarray, fz: np.ndarray, params: LoopParams) -> tuple[str, float | None]:
    """Algorithm 3, lines 4-8, on a lift's trace: (``stop`` | ``regrasp`` | ``ok``, the time of
    the stop or None). ``stop``: a reading exceeded F_stop (the lift stops there);
    ``regrasp``: the filtered F_z stayed flat and light (dF_z/dt -> 0: the end of a long
    harness is held and the rest lies in the bin)."""
    ts, f = sensor_fz(t, fz)
    if f.size == 0:
        return "regrasp", None
    over = np.nonzero(f > params.f_stop)[0]
    if over.size:
        return "stop", float(ts[over[0]])
    if f.size >= 2:
        slope, intercept = np.polyfit(ts - ts[0], f, 1)
    else:
        slope, intercept = 0.0, float(f[0])
    if abs(slope) < params.flat_slope and max(intercept, float(f[-1])) < params.flat_load:
        return "regrasp", None
    return "ok", None


def transport_check(t: np.ndarray, fz: np.ndarray, params: LoopParams) -> tuple[str, float | None]:
    """Algorithm 3, line 12, on a transport's trace (its last readings are the load just
    before release): (``finish`` | ``retry``, the final filtered F_z)."""
    _, f = sensor_fz(t, fz)
    if f.size == 0:
        return "retry", None
    final = float(f[-1])
    if np.all(f <= params.f_stop) and final < params.f_fail:
        return "finish", final
    return "retry", final


@dataclass
class Tuning:
    """Algorithm 4's memory over a run: the final forces of clean attempts and the history
    of the thresholds (fig. 5.5)."""

    params: LoopParams = field(default_factory=LoopParams)
    finals: list[float] = field(default_factory=list)
    history: list[tuple[float, float]] = field(default_factory=list)
    """(F_stop, F_fail) after each update."""


def f_fail_from(finals: list[float], min_margin: float = 0.05) -> float | None:
    """Algorithm 4, line 3: F_fail where the gradient of the sorted final forces is smallest
    (the single-harness readings cluster there), above that cluster by its spread (three
    median absolute deviations, at least ``min_margin`` of its value). None below 3 values."""
    x = np.sort(np.asarray([f for f in finals if math.isfinite(f)], dtype=np.float64))
    if x.size < 3:
        return None
    grad = np.gradient(x)
    k = max(1, x.size // 5)  # smooth over a fifth of the values
    smooth = np.convolve(grad, np.ones(k) / k, mode="same")
    i = int(np.argmin(smooth))
    centre = float(x[i])
    near = x[np.abs(x - centre) <= max(0.2 * abs(centre), 1e-6)]
    mad = float(np.median(np.abs(near - np.median(near))))
    return centre + max(3.0 * mad, min_margin * abs(centre))


def tune(
    tuning: Tuning,
    stopped_lift: bool,
    stopped_transport: bool,
    final_fz: float | None,
    transport_failed: bool,
) -> LoopParams:
    """Algorithm 4 after one lift-and-transport of an attempt; returns the new parameters
    (also kept in ``tuning``)."""
    p = tuning.params
    if not stopped_lift and not stopped_transport and final_fz is not None:
        tuning.finals.append(float(final_fz))
        new = f_fail_from(tuning.finals)
        if new is not None and new < p.f_stop - p.d_f:
            p = dataclasses.replace(p, f_fail=new)
    if not stopped_lift and stopped_transport and p.f_stop - p.d_f > p.f_fail:
        p = dataclasses.replace(p, f_stop=p.f_stop - p.d_f)
    if transport_failed:
        swing = tuple(
            min(a + p.d_theta, lim) for a, lim in zip(p.swing, p.swing_limit, strict=True)
        )
        p = dataclasses.replace(p, swing=swing)  # type: ignore[arg-type]
    tuning.params = p
    tuning.history.append((p.f_stop, p.f_fail))
    return p
