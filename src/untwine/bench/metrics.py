"""Bin-picking metrics exactly as the thesis defines them (3.5.1, 4.4.2).

* goal attempts: picks and pulls, the actions that carry parts to the goal
  bin (drops into the buffer bin are not goal attempts);
* success: a goal attempt that transports exactly one part to the goal bin;
* success rate = successes / goal attempts;
* completion = successes / parts in the main bin at the start;
* action efficiency = successes / all attempts (picks + drops + pulls);
* MPPH (mean picks per hour) = successes per hour of modelled motion time
  plus measured compute time;
* failure modes: A = a goal attempt that transported nothing, B = one that
  transported several parts.

Harnesses (4.4.2, 4.4.4): the seven actions of table 4.1 are goal attempts;
one whose load force recovery put back into the parts bin is not a *place
attempt* and not a goal attempt (``recovered`` counts them); success rate =
single-harness placements / place attempts; ``grasp_successes`` = attempts that
lifted something (placed or put back); ``mean_complexity`` = the average table 4.1
complexity of the harness actions executed; ``dragged_out`` = parts an attempt took
out of their bin that ended outside every bin; ``successes_alone`` = successes that
dragged none out.

An attempt on which the policy found nothing to do executed no action, so it
counts in none of these (thesis 3.5.1 counts executed picks, drops and pulls):
not as a goal attempt, not in the total of action efficiency or the drop and
pull rates, not as failure A. It shows as ``actions["none"]`` and its compute
time counts in MPPH; a policy that gives up on a bin loses completion, the
metric that measures emptying it.

Chapter 5 (tables 5.1 and 5.3), from the loop log a closed-loop attempt's record carries:
``primitives`` counts the attempts that used each primitive (``lift``: a lift with no
disentangling motion, a direct lift or a loop that neither swung nor regrasped; ``circle``:
a helix action of table 4.1; ``swing`` / ``regrasp``: a loop that swung / regrasped at least
once; an attempt may count in both), ``loop_steps`` the primitives executed in all, and
``loop_failures`` the goal attempts that failed by table 5.3's modes: nothing transported
after a grasp that neither swung nor regrasped (``grasp``), after a swing (``swing``), after
a regrasp (``regrasp``); several transported (``recovery``: the force monitoring let them
through).

Attempts during which the physics failed (``valid=False``) are left out of
every figure and counted in ``invalid_attempts``. A rate whose denominator is
zero (no goal attempts, no attempts, no parts, no time) is ``None`` (null in
JSON), never 0.0: nothing was measured, which is not the same as failing.
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass, field
from typing import Any

from untwine.cell import HARNESS_ACTIONS, LOOP_KIND, AttemptRecord


@dataclass
class Metrics:
    attempts: int
    """Every attempt of the log, with those on which the policy found no action."""
    goal_attempts: int
    successes: int
    parts_at_start: int
    success_rate: float | None
    completion: float | None
    action_efficiency: float | None
    mpph: float | None
    failures: dict[str, int]
    actions: dict[str, int]
    drop_rate: float | None
    pull_rate: float | None
    successful_pull_rate: float | None
    motion_s: float
    compute_s: float
    invalid_attempts: int = 0
    recovered: int = 0
    grasp_successes: int = 0
    dragged_out: int = 0
    successes_alone: int = 0
    """Successes that dragged no other part out of every bin (a harness thrown onto the
    floor beside a single placement is a success by the thesis's count, not by a user's)."""
    mean_complexity: float | None = None
    """Average table 4.1 complexity of the harness actions executed (None: none)."""
    primitives: dict[str, int] = field(default_factory=dict)
    """Table 5.1: attempts that used each primitive (lift, circle, swing, regrasp)."""
    loop_steps: dict[str, int] = field(default_factory=dict)
    """Primitives the closed-loop attempts executed in all (stops, swings, regrasps, ...)."""
    loop_failures: dict[str, int] = field(default_factory=dict)
    """Table 5.3: failed goal attempts by mode (grasp, swing, regrasp, recovery)."""

    def to_dict(self) -> dict[str, Any]:
        return dict(self.__dict__)


def _ratio(a: float, b: float) -> float | None:
    return float(a) / float(b) if b > 0 else None


def compute_metrics(attempts: Iterable[AttemptRecord], parts_at_start: int) -> Metrics:
    """Metrics of a set of attempts; ``parts_at_start`` summed over their episodes.

    Invalid attempts are counted and left out; a rate with nothing to divide by is None.
    """
    everything = list(attempts)
    records = [r for r in everything if r.valid]
    goal = [r for r in records if r.is_goal]
    successes = sum(1 for r in records if r.success)
    failures = {"A": 0, "B": 0}
    for r in goal:
        if r.n_transported == 0:
            failures["A"] += 1
        elif r.n_transported > 1:
            failures["B"] += 1
    actions = {"pick": 0, "drop": 0, "pull": 0, "none": 0}
    for r in records:
        actions[r.kind or "none"] = actions.get(r.kind or "none", 0) + 1
    pulls_ok = sum(1 for r in records if r.kind == "pull" and r.n_transported == 1)
    motion = sum(r.duration_s for r in records)
    compute = sum(r.compute_s for r in records)
    hours = (motion + compute) / 3600.0
    n = len(records) - actions["none"]  # executed actions: picks, drops and pulls
    recovered = sum(1 for r in records if r.info.get("recovered"))
    kinds = [r.kind for r in records if r.kind in HARNESS_ACTIONS]
    complexities = [HARNESS_ACTIONS[k].complexity for k in kinds]
    return Metrics(
        attempts=len(records),
        goal_attempts=len(goal),
        successes=successes,
        parts_at_start=parts_at_start,
        success_rate=_ratio(successes, len(goal)),
        completion=None if parts_at_start <= 0 else min(successes / parts_at_start, 1.0),
        action_efficiency=_ratio(successes, n),
        mpph=_ratio(successes, hours),
        failures=failures,
        actions=actions,
        drop_rate=_ratio(actions["drop"], n),
        pull_rate=_ratio(actions["pull"], n),
        successful_pull_rate=_ratio(pulls_ok, n),
        motion_s=motion,
        compute_s=compute,
        invalid_attempts=len(everything) - len(records),
        recovered=recovered,
        grasp_successes=recovered + sum(1 for r in goal if r.n_transported > 0),
        dragged_out=sum(int(r.info.get("outside", 0)) for r in records),
        successes_alone=sum(1 for r in records if r.success and not r.info.get("outside")),
        mean_complexity=_ratio(sum(complexities), len(complexities)),
        primitives=primitive_attempts(records),
        loop_steps=loop_steps(records),
        loop_failures=loop_failures(goal),
    )


def _loop_counts(r: AttemptRecord) -> dict[str, int]:
    return dict((r.info.get("closed_loop") or {}).get("counts") or {})


def primitive_attempts(records: Iterable[AttemptRecord]) -> dict[str, int]:
    """Table 5.1's attempts per primitive (see the module)."""
    out = {"lift": 0, "circle": 0, "swing": 0, "regrasp": 0}
    for r in records:
        if r.kind in HARNESS_ACTIONS:
            out["lift" if HARNESS_ACTIONS[r.kind].theta_h == 0 else "circle"] += 1
        elif r.kind == LOOP_KIND:
            c = _loop_counts(r)
            out["swing"] += c.get("swing", 0) > 0
            out["regrasp"] += c.get("regrasp", 0) > 0
            out["lift"] += c.get("swing", 0) == 0 and c.get("regrasp", 0) == 0
    return out


def loop_steps(records: Iterable[AttemptRecord]) -> dict[str, int]:
    """Every primitive the closed-loop attempts executed, summed."""
    out: dict[str, int] = {}
    for r in records:
        for k, n in _loop_counts(r).items():
            out[k] = out.get(k, 0) + int(n)
    return out


def loop_failures(goal: Iterable[AttemptRecord]) -> dict[str, int]:
    """Table 5.3's failure modes of goal attempts (see the module)."""
    out = {"grasp": 0, "swing": 0, "regrasp": 0, "recovery": 0}
    for r in goal:
        if r.n_transported > 1:
            out["recovery"] += 1
        elif r.n_transported == 0:
            c = _loop_counts(r)
            mode = "regrasp" if c.get("regrasp") else "swing" if c.get("swing") else "grasp"
            out[mode] += 1
    return out
