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


TABLE_4_4: dict[str, dict[str, dict[str, tuple[float, float, float | None]]]] = {
    "consecutive": {
        "5": {
            "dl": (64.0, 128.0, None),
            "rand": (88.0, 115.0, 2.3),
            "tfs": (96.0, 133.0, None),
            "asp_im": (84.0, 131.0, 0.8),
            "asp_fm": (88.0, 156.0, 0.8),
            "asp_fm_r": (89.8, 154.0, 0.8),
        },
        "10": {
            "dl": (60.0, 92.0, None),
            "rand": (92.0, 117.0, 2.5),
            "tfs": (92.0, 127.0, None),
            "asp_im": (76.0, 117.0, 2.3),
            "asp_fm": (88.0, 140.0, 2.8),
            "asp_fm_r": (89.8, 142.0, 2.8),
        },
        "15": {
            "dl": (56.0, 108.0, None),
            "rand": (76.0, 66.0, 2.8),
            "tfs": (90.0, 124.0, None),
            "asp_im": (74.0, 111.0, 2.9),
            "asp_fm": (86.0, 143.0, 2.3),
            "asp_fm_r": (84.4, 123.0, 2.9),
        },
    },
    "randomized": {
        "18-20": {
            "dl": (46.6, 93.0, None),
            "asp_fm": (86.7, 113.0, 2.9),
            "asp_fm_r": (92.6, 108.0, 2.6),
        },
        "20-22": {
            "dl": (40.0, 80.0, None),
            "asp_fm": (80.0, 112.0, 3.3),
            "asp_fm_r": (91.7, 103.0, 4.5),
        },
        "22-25": {
            "dl": (23.3, 47.0, None),
            "asp_fm": (73.3, 103.0, 4.3),
            "asp_fm_r": (76.9, 107.0, 4.6),
        },
    },
}
"""Table 4.4 (real robot, 74 cm harness): task -> harnesses in the bin -> policy ->
(success rate %, picks per hour, average action complexity; None where the policy has
one action). Our policy names: Ours-IM ``asp_im``, Ours-FM ``asp_fm``, Ours-FM-R
``asp_fm_r``, RAND ``rand``."""
TABLE_4_4_METRICS = ("success_rate", "mpph", "mean_complexity")


def table_4_4_column(task: str, parts: int) -> str | None:
    """The column of table 4.4 a bin of ``parts`` harnesses compares with (randomized: the
    first range that holds it)."""
    for col in TABLE_4_4.get(task, {}):
        lo, _, hi = col.partition("-")
        if int(lo) <= parts <= int(hi or lo):
            return col
    return None


def thesis_value(
    task: str, metric: str, policy: str, column: str, parts: int | None = None
) -> float | None:
    """The thesis's figure for a cell of our table, or None where it has none (table 4.4:
    by the bin's harness count ``parts``)."""
    if task in TABLE_5_1:
        row = table_5_1(task, column, policy)
        return None if row is None or metric != "success_rate" else row["success_rate"]
    if task in TABLE_4_4:
        col = None if parts is None else table_4_4_column(task, parts)
        row = TABLE_4_4[task].get(col or "", {}).get(policy)
        if row is None or metric not in TABLE_4_4_METRICS:
            return None
        return row[TABLE_4_4_METRICS.index(metric)]
    table = TABLE_3_3 if task == "replenish" else TABLE_3_4
    row = table.get(metric, {}).get(policy, {})
    if metric == "mpph":
        return row.get("all")
    return row.get(column)


LOOP_PRIMITIVES = ("lift", "circle", "swing", "regrasp")
"""Table 5.1's columns of attempts per primitive."""
TABLE_5_1: dict[str, dict[str, dict[str, dict[str, float | None]]]] = {
    "emptying": {
        "harness_74": {
            "lift_g": dict(objects=15, successes=15, attempts=28, lift=15),
            "circle_a": dict(objects=15, successes=15, attempts=18, lift=1, circle=14),
            "ours_g": dict(objects=40, successes=36, attempts=38, lift=10, swing=29, regrasp=7),
            "ours_a": dict(objects=40, successes=38, attempts=39, lift=17, swing=22, regrasp=5),
        },
        "harness_120": {
            "circle_a": dict(objects=8, successes=0, attempts=20),
            "ours_a": dict(objects=8, successes=16, attempts=20, swing=5, regrasp=12),
        },
    },
    "standard": {
        "harness_74": {
            "lift_g": dict(objects=25, successes=7, attempts=30, lift=7),
            "circle_a": dict(objects=25, successes=22, attempts=30, circle=22),
            "ours_g": dict(objects=40, successes=25, attempts=30, lift=2, swing=28, regrasp=5),
            "ours_a": dict(objects=40, successes=26, attempts=30, lift=5, swing=19, regrasp=9),
        },
        "harness_120": {
            "circle_a": dict(objects=8, successes=0, attempts=20),
            "ours_a": dict(objects=8, successes=13, attempts=20, swing=9, regrasp=10),
        },
    },
}
"""Table 5.1 (real robot, NEXTAGE): task -> harness -> policy -> objects in the bin,
successes, attempts and the attempts with each primitive (absent: "-" in the thesis).
Our names: Lift-G ``lift_g``, Circle-A ``circle_a``, Ours-G ``ours_g``, Ours-A ``ours_a``;
the thesis's 74 cm and 120 cm harnesses are ``harness_74`` and ``harness_120``."""

LOOP_FAILURES = ("grasp", "swing", "regrasp", "recovery")
"""Table 5.3's failure modes: (A) nothing transported after a grasp failure, (B) after a
swing failure, (C) after a regrasp failure, (D) several transported (the force monitoring
missed the entanglement)."""
TABLE_5_3: dict[str, dict[str, tuple[int, int]]] = {
    "harness_74": {"grasp": (2, 127), "swing": (1, 127), "regrasp": (4, 127), "recovery": (5, 127)},
    "harness_120": {"grasp": (1, 40), "swing": (2, 40), "regrasp": (4, 40), "recovery": (4, 40)},
}
"""Table 5.3 (Ours-G and Ours-A together): harness -> mode -> (count, attempts). The
thesis's table has two unlabelled columns, 127 and 40 attempts; we read them as the 74 cm
and 120 cm harnesses (40 = Ours-A's 20 + 20 attempts on the 120 cm one in table 5.1, and its
text: "for long objects, ... regrasping failure and recovery failure is significantly
higher")."""


def table_5_1(task: str, shape: str, policy: str) -> dict[str, float | None] | None:
    """Table 5.1's row of ``policy`` on ``shape`` in ``task`` (None where it has none), with
    its success rate in per cent."""
    row = TABLE_5_1.get(task, {}).get(shape, {}).get(policy)
    if row is None:
        return None
    out: dict[str, float | None] = {k: row.get(k) for k in ("objects", *LOOP_PRIMITIVES)}
    out["success_rate"] = 100.0 * float(row["successes"] or 0) / float(row["attempts"] or 1)
    out["successes"], out["attempts"] = row["successes"], row["attempts"]
    return out
