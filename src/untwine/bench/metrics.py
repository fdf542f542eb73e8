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
complexity of the harness actions executed; ``dragged_out`` = parts that ended
outside every bin.

An attempt on which the policy found nothing to do executed no action, so it
counts in none of these (thesis 3.5.1 counts executed picks, drops and pulls):
not as a goal attempt, not in the total of action efficiency or the drop and
pull rates, not as failure A. It shows as ``actions["none"]`` and its compute
time counts in MPPH; a policy that gives up on a bin loses completion, the
metric that measures emptying it.

Attempts during which the physics failed (``valid=False``) are left out of
every figure and counted in ``invalid_attempts``. A rate whose denominator is
zero (no goal attempts, no attempts, no parts, no time) is ``None`` (null in
JSON), never 0.0: nothing was measured, which is not the same as failing.
"""

from __future__ import annotations

from collections.abc import Iterable
from dataclasses import dataclass
from typing import Any

from untwine.cell import HARNESS_ACTIONS, AttemptRecord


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
    mean_complexity: float | None = None
    """Average table 4.1 complexity of the harness actions executed (None: none)."""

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
        mean_complexity=_ratio(sum(complexities), len(complexities)),
    )
