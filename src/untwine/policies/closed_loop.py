"""Chapter 5's closed loop without the robot: reading the wrist, algorithm 3's decisions and
algorithm 4's online tuning (thesis 5.2.2-5.2.3).

Everything here is decided from the force/torque trace a sensor gives (time and
F_z, the upward load on the wrist in newtons), never from the simulator's state,
so the same code runs on a real cell. Algorithm 3's parameters and tests live in the seam
(:mod:`untwine.cell`: a ``loop`` action carries its :class:`LoopParams` to the cell, which
runs the loop deciding with them) and are re-exported here; algorithm 4 and the policies
that carry its tuning across an episode (``ours_g``) are this module's own:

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
from typing import Any

import numpy as np

from untwine.cell import (
    LOOP_KIND,
    Action,
    AttemptRecord,
    LoopParams,
    Observation,
    lift_check,
    sensor_fz,
    transport_check,
)
from untwine.errors import UntwineError
from untwine.policies.base import Decision, check_part_weight
from untwine.policies.harness import DLPolicy

__all__ = [
    "LoopParams",
    "Tuning",
    "f_fail_from",
    "lift_check",
    "sensor_fz",
    "transport_check",
    "tune",
]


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
    held = final_fz is not None and math.isfinite(final_fz) and final_fz > p.flat_load
    if not stopped_lift and not stopped_transport and held:
        # an empty gripper (a missed grasp reads ~0 N: below the flat lift's load) says
        # nothing of one harness's weight and stays out of the list
        tuning.finals.append(float(final_fz))  # type: ignore[arg-type]
        new = f_fail_from(tuning.finals)
        if new is not None and p.flat_load < new < p.f_stop - p.d_f:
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


def attempt_flags(log: list[dict], params: LoopParams) -> tuple[bool, bool, float | None, bool]:
    """(stopped_lift, stopped_transport, final F_z, transport_failed) of one closed-loop
    attempt from its log (``Outcome.info["closed_loop"]["log"]``, readings of the wrist
    only): what :func:`tune` takes. A transport stopped when its filtered F_z went over the
    attempt's F_stop; the final force is the last transport's reading before release."""
    transports = [e for e in log if e.get("step") == "transport"]
    stopped_lift = any(e.get("step") == "stop" for e in log)
    stopped_transport = any(
        e.get("peak_fz") is not None and float(e["peak_fz"]) > params.f_stop for e in transports
    )
    final = transports[-1].get("final_fz") if transports else None
    failed = any(e.get("result") != "finish" for e in transports)
    return stopped_lift, stopped_transport, None if final is None else float(final), failed


STOP_WEIGHTS = 1.5
"""F_stop in harness weights in simulation (the thesis's 3 N are for its lighter harness)."""
FAIL_WEIGHTS = 1.3
"""F_fail in harness weights in simulation: between one harness (1.0) and two (2.0)."""


class LoopTuning:
    """A mixin (before a grasping policy among the bases): what a closed-loop policy adds.
    Its next grasp becomes a ``loop`` action carrying the current thresholds and swing (the
    cell runs algorithm 3 with them), and after every attempt algorithm 4 tunes them from
    the attempt's log (:func:`tune`), across the attempts of an episode; :meth:`reset`
    starts again from the initial values.

    ``harness_weight`` (N; None: the thesis's 3 N and 1 N as they are) scales the initial
    F_stop and F_fail to ``stop_weights`` and ``fail_weights`` of it; a benchmark sets it from
    the part's specified mass with :meth:`set_part_weight`, as an operator would set it."""

    def __init__(
        self,
        harness_weight: float | None = None,
        stop_weights: float = STOP_WEIGHTS,
        fail_weights: float = FAIL_WEIGHTS,
        tune_online: bool = True,
        **kwargs: Any,
    ) -> None:
        super().__init__(**kwargs)  # the grasping policy's own settings
        if not 0 < fail_weights < stop_weights:
            raise UntwineError(
                f"need 0 < fail_weights < stop_weights, got {fail_weights}, {stop_weights}"
            )
        self.stop_weights, self.fail_weights = float(stop_weights), float(fail_weights)
        self.tune_online = tune_online
        self.initial = LoopParams()
        self.tuning = Tuning(self.initial)
        if harness_weight is not None:
            self.set_part_weight(harness_weight)

    def set_part_weight(self, weight: float) -> None:
        """Initial thresholds for parts weighing ``weight`` N; the tuning starts over."""
        weight = check_part_weight(weight)
        self.initial = dataclasses.replace(
            LoopParams(), f_stop=self.stop_weights * weight, f_fail=self.fail_weights * weight
        )
        self.tuning = Tuning(self.initial)

    def restart_tuning(self) -> None:
        self.tuning = Tuning(self.initial)

    def loop_action(self, action: Action) -> Action:
        """``action``'s grasp as a closed-loop attempt with the current parameters."""
        return dataclasses.replace(action, kind=LOOP_KIND, loop=self.tuning.params)

    def tune_from(self, record: AttemptRecord) -> None:
        """Algorithm 4 after an attempt, on the loop log its record carries."""
        loop = record.info.get("closed_loop")
        if not self.tune_online or not record.valid or not loop:
            return
        used = (record.action or {}).get("loop")
        params = LoopParams.from_dict(used) if used else self.tuning.params
        tune(self.tuning, *attempt_flags(loop.get("log", []), params))

    def reset(self, seed: int | None = None) -> None:
        super().reset(seed)  # type: ignore[misc]
        self.restart_tuning()

    def decide(self, obs: Observation, cell: Any = None) -> Decision:
        d: Decision = super().decide(obs, cell)  # type: ignore[misc]
        if d.action is not None:
            d.action = self.loop_action(d.action)
            d.info["loop"] = self.tuning.params.to_dict()
        return d

    def observe_outcome(self, record: AttemptRecord) -> None:
        super().observe_outcome(record)  # type: ignore[misc]
        self.tune_from(record)


class OursGPolicy(LoopTuning, DLPolicy):
    """Ours-G (thesis 5.3.1): the top FGE grasp as a closed-loop attempt (algorithm 3 in
    the cell), thresholds and swing tuned online across the episode (algorithm 4)."""

    name = "ours_g"
