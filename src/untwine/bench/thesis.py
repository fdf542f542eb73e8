"""The thesis's own result tables, printed beside ours (percentages and picks per hour).

Table 3.3: simulated replenish task (30 parts, 50 attempts per shape, parts
lifted directly: our ``weld`` lift), success rate. Table 3.4: real-robot
empty task (20 parts), success rate, completion, action efficiency, MPPH.
Table 4.1: the seven post-grasp actions on wire harnesses (real robot), successes of
80 and execution time. Per-shape columns are given where the thesis names the shape (U and S);
averages over its three seen and three unseen shapes otherwise.
"""

from __future__ import annotations

from untwine.cell import HARNESS_ACTIONS

# metric -> policy -> {"u_bolt", "s_hook", "seen", "unseen"}
TABLE_3_3: dict[str, dict[str, dict[str, float]]] = {
    "success_rate": {
        "fge": {"u_bolt": 60.0, "s_hook": 50.0, "seen": 51.3, "unseen": 48.7},
        "emap": {"u_bolt": 58.0, "s_hook": 52.0, "seen": 54.7, "unseen": 40.0},
        "picknet": {"u_bolt": 92.0, "s_hook": 86.0, "seen": 86.7, "unseen": 68.3},
    }
}

TABLE_3_4: dict[str, dict[str, dict[str, float]]] = {
    "success_rate": {
        "fge": {"u_bolt": 67.5, "s_hook": 60.0, "seen": 65.0, "unseen": 59.0},
        "emap": {"u_bolt": 71.4, "s_hook": 61.5, "seen": 70.6, "unseen": 62.0},
        "pd": {"u_bolt": 95.2, "s_hook": 85.3, "seen": 89.2, "unseen": 87.2},
        "pdp": {"u_bolt": 95.1, "s_hook": 85.2, "seen": 90.7, "unseen": 88.7},
    },
    "completion": {
        "fge": {"u_bolt": 54.0, "s_hook": 30.0, "seen": 40.8, "unseen": 44.4},
        "emap": {"u_bolt": 50.0, "s_hook": 45.0, "seen": 47.0, "unseen": 50.0},
        "pd": {"u_bolt": 96.7, "s_hook": 78.3, "seen": 87.8, "unseen": 85.6},
        "pdp": {"u_bolt": 96.7, "s_hook": 78.3, "seen": 89.4, "unseen": 84.4},
    },
    "action_efficiency": {
        "fge": {"u_bolt": 67.5, "s_hook": 60.0, "seen": 65.0, "unseen": 59.0},
        "emap": {"u_bolt": 71.4, "s_hook": 67.5, "seen": 70.6, "unseen": 62.0},
        "pd": {"u_bolt": 73.4, "s_hook": 64.2, "seen": 70.4, "unseen": 65.2},
        "pdp": {"u_bolt": 84.0, "s_hook": 72.2, "seen": 77.3, "unseen": 71.1},
    },
    "mpph": {
        "fge": {"all": 171.0},
        "emap": {"all": 150.0},
        "pd": {"all": 203.0},
        "pdp": {"all": 220.0},
    },
}


TABLE_4_1_PILES = 80
"""Table 4.1: each action tried on the same 80 real bins of 10-15 harnesses."""
TABLE_4_1: dict[str, dict[str, float]] = {
    name: {
        "complexity": a.complexity,
        "successes": a.thesis_success,
        "rate": 100.0 * a.thesis_success / TABLE_4_1_PILES,
        "time_s": a.thesis_time,
    }
    for name, a in HARNESS_ACTIONS.items()
}
"""Action -> complexity, successes of 80, success rate (%), execution time (s), from
``cell.HARNESS_ACTIONS`` (one place for the thesis's figures)."""
DIRECT_LIFT_RANGE = (23.0, 64.0)
"""The thesis's real direct-lift success rates (tables 4.1 and 4.4), per cent."""


def thesis_value(task: str, metric: str, policy: str, column: str) -> float | None:
    """The thesis's figure for a cell of our table, or None where it has none."""
    table = TABLE_3_3 if task == "replenish" else TABLE_3_4
    row = table.get(metric, {}).get(policy, {})
    if metric == "mpph":
        return row.get("all")
    return row.get(column)
