"""One picking attempt of thesis algorithm 3 in the simulated cell: lift with F_z
monitoring, stop and swing on a snag, regrasp when the lift loads nothing (or after two
failed transports), the two-way spin, transport with monitoring, retry with a larger
swing.

The decisions are not made here: they come from a :class:`~untwine.cell.LoopDecisions`
(the seam's; :class:`~untwine.cell.ThresholdDecisions` applies the thesis's tests with a
``loop`` action's thresholds), read on the wrist's trace alone, as on the robot. This
module only moves the arms between the decisions (:mod:`~untwine.sim.primitives.swing`,
:mod:`~untwine.sim.primitives.regrasp`). One more reading ends an attempt: when the
fingers have shut onto their stops after the lift or a regrasp (``motion.jaws_shut``, a
gripper's finger position), the gripper holds nothing and the result is ``empty``, not a
transport that ``finish``-es because an empty hand reads less than F_fail.

:func:`closed_loop_grasp` runs it as the motion between a jaw grasp's closing and its
carry (``grasp.jaw_grasp(..., after_grasp=...)``): when the loop ends, the gripper is over
the goal bin at the lift height and the pick lowers the load and opens as usual.
:func:`loop_attempt` is the primitive of a ``loop`` action (``SimCell.execute``): the
action's :class:`~untwine.cell.LoopParams` give both the decisions and the swing.
"""

from __future__ import annotations

import math
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from typing import TYPE_CHECKING

import numpy as np

from untwine.cell import (
    FILTER_HISTORY_S,
    Action,
    LoopDecisions,
    LoopParams,
    ThresholdDecisions,
    sensor_fz,
)
from untwine.sim.primitives import grasp
from untwine.sim.primitives.motion import Trace, Waypoint, hold, jaws_shut, run_segment, targets
from untwine.sim.primitives.regrasp import Regrasp, regrasp
from untwine.sim.primitives.swing import SPIN_HAT, Swing, spin_swing, swing

if TYPE_CHECKING:
    from untwine.sim.cell import SimCell


@dataclass(frozen=True)
class LoopMotion:
    """The motions of an attempt: the swing after a stop (its angles grow by ``d_theta``
    up to ``swing_limit`` after each failed transport), the spin before transport, the
    regrasp, and how often each may happen."""

    swing: Swing = field(default_factory=Swing)
    d_theta: float = math.pi / 18
    swing_limit: tuple[float, float, float] = (math.pi / 2, math.pi / 2, math.pi)
    spin: Swing = SPIN_HAT
    regrasp: Regrasp = field(default_factory=Regrasp)
    max_stops: int = 3
    """Stops (each with a swing) in one lift; after the last, the lift goes on to the lift
    height unmonitored, so that the transport starts clear of the bin and its check sees
    what still hangs on."""
    max_transports: int = 3
    check_every: float = 0.05
    """s between two online checks of the trace while moving (the sensor's 20 Hz)."""
    transport_hold: float = 1.0
    """s held over the goal before the check (the reading before release)."""
    swing_hold: float = 1.0
    """s held still after a swing before the lift goes on: the load swinging from it
    would read as a snag at once."""

    @classmethod
    def from_params(cls, p: LoopParams) -> LoopMotion:
        """The motions of a ``loop`` action: its swing, step and limits, the rest default."""
        return cls(
            swing=Swing(theta=p.swing, omega=p.omega, n=p.repeats),
            d_theta=p.d_theta,
            swing_limit=p.swing_limit,
        )


def sensor_window(trace: Trace, n0: int) -> tuple[np.ndarray, float | None]:
    """What a check of the motion that began at trace row ``n0`` reads: the rows from
    ``FILTER_HISTORY_S`` before it (the sensor's median filter streams on through a change
    of motion, so its first readings of a lift are not raw samples) and the motion's start
    time, the ``since`` of the decisions (None: the motion has fewer than two rows yet)."""
    rows = trace.force_array()
    if len(rows) - n0 < 2:
        return rows[n0:], None
    since = float(rows[n0, 0])
    first = int(np.searchsorted(rows[:, 0], since - FILTER_HISTORY_S, side="left"))
    return rows[first:], since


def _checker(
    cell: SimCell,
    trace: Trace,
    test: Callable[[np.ndarray, np.ndarray, float], bool],
    every: float,
) -> Callable[[], bool]:
    """An ``until`` for a segment: ``test(t, fz, since)`` on the trace of the segment
    (:func:`sensor_window`), at most every ``every`` s of simulated time."""
    assert cell.data is not None
    n0 = len(trace.force)
    last = [float(cell.data.time)]

    def until() -> bool:
        now = float(cell.data.time)
        if now - last[0] < every:
            return False
        last[0] = now
        rows, since = sensor_window(trace, n0)
        return since is not None and bool(test(rows[:, 0], rows[:, 3], since))

    return until


def _entry(trace: Trace, step: str, **fields: object) -> dict:
    """One step of the loop log, with ``t``: when it ended, in s since the attempt began (the
    time axis of the attempt's force trace, so a figure can mark it)."""
    t = float(trace.force[-1][0]) if trace.force else 0.0
    return {"step": step, "t": round(t, 3), **fields}


def _recent_fz(trace: Trace, n: int = 12) -> float:
    """Mean F_z of the last ``n`` recorded rows (about 0.1 s), for the log."""
    rows = trace.force_array()[-n:]
    return float(rows[:, 3].mean()) if len(rows) else float("nan")


def closed_loop(cell: SimCell, trace: Trace, decide: LoopDecisions, plan: LoopMotion) -> dict:
    """Algorithm 3 from a closed grasp in the main bin to the goal bin (see the module)."""
    gr = cell.cfg.gripper
    rim = cell.cfg.bin("main").inner[2]
    z_lift = grasp.lift_height(cell, rim)
    log: list[dict] = []
    theta = plan.swing.theta

    # lift with monitoring; stop and swing on a snag, then lift on
    verdict = "ok"
    for k in range(plan.max_stops + 1):
        x, y, z, yaw, close = (float(v) for v in targets(cell))
        n0 = len(trace.force)
        until = (
            _checker(
                cell, trace, lambda t, f, t0: decide.lift(t, f, t0)[0] == "stop", plan.check_every
            )
            if k < plan.max_stops
            else None  # stops used up: on to the top (before 2026-12-24 it carried from here)
        )
        wp = Waypoint(x, y, z_lift, yaw, close, max(abs(z_lift - z) / gr.vspeed, 0.05))
        stopped = run_segment(cell, trace, wp, until=until)
        rows, since = sensor_window(trace, n0)
        verdict = decide.lift(rows[:, 0], rows[:, 3], since)[0] if since is not None else "ok"
        if not stopped:
            break
        log.append(_entry(trace, "stop", z=float(targets(cell)[2]), fz=_recent_fz(trace)))
        info = swing(cell, trace, replace(plan.swing, theta=theta))
        hold(cell, trace, plan.swing_hold)
        log.append(_entry(trace, "swing", **info["swing"], fz=_recent_fz(trace)))
    empty = jaws_shut(cell)  # nothing came up: no regrasp or transport can help
    log.append(_entry(trace, "lifted", verdict="empty" if empty else verdict))
    if empty:
        return _result(log, "empty", None)

    regrasped = False
    n_transport = 0
    final: float | None = None
    result = "retry"
    while n_transport < plan.max_transports:
        if not regrasped and (verdict == "regrasp" or n_transport >= 2):
            info = regrasp(cell, trace, plan.regrasp)["regrasp"]
            log.append(_entry(trace, "regrasp", ok=info["ok"], fz_after=info["fz_after"]))
            regrasped = True
            if jaws_shut(cell):  # the regrasp let the harness go
                return _result(log, "empty", None)
            x, y, z, yaw, close = (float(v) for v in targets(cell))
            if z < z_lift:
                run_segment(cell, trace, Waypoint(x, y, z_lift, yaw, close, (z_lift - z) / 0.5))
        log.append(_entry(trace, "spin", **spin_swing(cell, trace, plan.spin)["spin"]))
        # transport with monitoring, hold over the goal, check
        dest = cell.cfg.bin("goal")
        x, y, z, yaw, close = (float(v) for v in targets(cell))
        n0 = len(trace.force)
        dist = math.hypot(dest.center[0] - x, dest.center[1] - y)
        wp = Waypoint(dest.center[0], dest.center[1], z, yaw, close, grasp.carry_time(cell, dist))
        run_segment(cell, trace, wp)
        t_goal = len(trace.force)
        run_segment(cell, trace, Waypoint(*targets(cell)[:4], close, plan.transport_hold))
        rows, since = sensor_window(trace, n0)
        result, final = decide.transport(rows[:, 0], rows[:, 3], since)
        _, read = sensor_fz(rows[:, 0], rows[:, 3], since=since)
        n_transport += 1
        log.append(
            _entry(
                trace,
                "transport",
                z=z,
                result=result,
                final_fz=final,
                peak_fz=float(read.max()) if read.size else None,
                samples=int(t_goal - n0),
            )
        )
        if result == "finish":
            break
        # retry: back over the main bin, a larger swing, and again
        theta = tuple(  # type: ignore[assignment]
            min(a + plan.d_theta, lim) for a, lim in zip(theta, plan.swing_limit, strict=True)
        )
        b = cell.cfg.bin("main")
        x, y, z, yaw, close = (float(v) for v in targets(cell))
        back = math.hypot(b.center[0] - x, b.center[1] - y)
        wp = Waypoint(b.center[0], b.center[1], z, yaw, close, grasp.carry_time(cell, back))
        run_segment(cell, trace, wp)
        info = swing(cell, trace, replace(plan.swing, theta=theta))
        log.append(_entry(trace, "swing", **info["swing"]))
    return _result(log, result, final)


def _result(log: list[dict], result: str, final: float | None) -> dict:
    """What an attempt reports: ``finish``, ``retry`` (transports used up) or ``empty``
    (the jaws shut on nothing after the lift or a regrasp)."""
    return {
        "closed_loop": {
            "log": log,
            "result": result,
            "final_fz": final,
            "counts": primitive_counts(log),
        }
    }


LOGGED = ("stop", "swing", "regrasp", "spin", "transport")
"""The steps of a loop's log that :func:`primitive_counts` counts."""


def primitive_counts(log: list[dict]) -> dict[str, int]:
    """How many of each primitive an attempt used (one lift, then its log's steps)."""
    counts = {"lift": 1, **{k: 0 for k in LOGGED}}
    for e in log:
        if e["step"] in counts:
            counts[e["step"]] += 1
    return counts


def closed_loop_grasp(
    cell: SimCell, a: Action, trace: Trace, decide: LoopDecisions, plan: LoopMotion | None = None
) -> dict:
    """A jaw grasp at ``a`` whose lift and transport are algorithm 3's (then lowered into
    the goal bin and released as a pick does)."""
    motion = plan or LoopMotion()

    def after_grasp(c: SimCell, tr: Trace) -> dict:
        return closed_loop(c, tr, decide, motion)

    return grasp.jaw_grasp(cell, a, trace, after_grasp=after_grasp)


def loop_attempt(cell: SimCell, a: Action, trace: Trace) -> dict:
    """The primitive of a ``loop`` action: :func:`closed_loop_grasp` deciding with the
    action's thresholds and swinging with its angles."""
    p = a.loop_params
    return closed_loop_grasp(cell, a, trace, ThresholdDecisions(p), LoopMotion.from_params(p))
