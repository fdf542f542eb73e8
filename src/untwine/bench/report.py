"""Tables in the thesis's layout (rows policies, columns shapes, seen / unseen
averages) with the thesis's figures beside ours, as a terminal table, Markdown
and a bar chart."""

from __future__ import annotations

from pathlib import Path
from typing import Any

from rich.table import Table

from untwine.bench.thesis import (
    LOOP_FAILURES,
    LOOP_PRIMITIVES,
    TABLE_4_4,
    TABLE_5_1,
    TABLE_5_3,
    table_5_1,
    thesis_value,
)
from untwine.files import atomic_write, check_folder, save_figure

METRICS = {
    "replenish": ["success_rate"],
    "empty": ["success_rate", "completion", "action_efficiency", "mpph"],
    "consecutive": ["success_rate", "mpph", "mean_complexity", "action_efficiency"],
    "randomized": ["success_rate", "mpph", "mean_complexity"],
    "emptying": ["success_rate"],
    "standard": ["success_rate"],
}
LOOP_TASKS = tuple(TABLE_5_1)
"""The closed loop's tasks: tables 5.1 and 5.3 instead of the metric grids."""
UNSCALED = ("mpph", "mean_complexity")
"""Metrics printed as they are (the others are rates, printed in per cent)."""
FAILURE_COLUMNS = (
    "policy",
    "shape",
    "attempts",
    "A",
    "B",
    "picks",
    "drops",
    "pulls",
    "invalid",
    "recovered",
    "outside",
    "decision (ms)",
)
"""Columns of the failure-mode table; ``invalid``: attempts lost to a physics failure."""
TABLE_4_4_TASKS = tuple(TABLE_4_4)
"""Chapter 4's tasks: their count table is table 4.4's detailed version, not the rigid one."""
HARNESS_COUNT_COLUMNS = (
    "policy",
    "harness",
    "successes",
    "grasp successes",
    "place attempts",
    "total attempts",
    "alone",
    "A",
    "B",
    "recovered",
    "dragged out",
    "invalid",
    "decision (ms)",
)
"""The detailed table 4.4 (thesis 4.4.4): single-harness placements, attempts that lifted
something, attempts that placed (total less those force recovery put back), all attempts;
then ours: successes that dragged no other harness out of the bins (``alone``), failures
A (nothing placed) and B (several), loads put back (``recovered``), harnesses that ended
outside every bin, attempts lost to a physics failure, the median decision time."""
TITLES = {
    "success_rate": "Success rate (%)",
    "completion": "Completion (%)",
    "action_efficiency": "Action efficiency (%)",
    "mpph": "Mean picks per hour",
    "drop_rate": "Dropping rate (%)",
    "pull_rate": "Pulling rate (%)",
    "mean_complexity": "Average action complexity",
}


def _shape_group(shape: str) -> str:
    from untwine.errors import UntwineError
    from untwine.sim.parts import get_shape

    try:
        tags = get_shape(shape).tags
    except UntwineError:  # user part files count as unseen
        return "unseen"
    return "unseen" if "unseen" in tags else "seen"


def column_labels(rows: list[dict[str, Any]]) -> dict[str, str]:
    """Shape (catalog name or part file) -> what the tables call it: a part file by its
    ``name`` field; two files of the same name keep their paths apart."""
    names = {r["shape"]: str(r.get("name") or r["shape"]) for r in rows}
    taken: dict[str, int] = {}
    for n in names.values():
        taken[n] = taken.get(n, 0) + 1
    return {s: n if taken[n] == 1 else f"{n} ({s})" for s, n in names.items()}


def _label(labels: dict[str, str], column: str) -> str:
    return labels.get(column, column)


def grid(rows: list[dict[str, Any]], task: str, metric: str) -> tuple[list[str], list[str], dict]:
    """(policies, columns, {(policy, column): (ours, thesis)}) for one metric."""
    rows = [r for r in rows if r["task"] == task]
    policies = list(dict.fromkeys(r["policy"] for r in rows))
    shapes = list(dict.fromkeys(r["shape"] for r in rows))
    groups = {s: _shape_group(s) for s in shapes}
    ordered = [s for s in shapes if groups[s] == "seen"] + [
        s for s in shapes if groups[s] == "unseen"
    ]
    columns = list(ordered)
    for g in ("seen", "unseen"):
        if any(groups[s] == g for s in shapes):
            columns.append(f"{g} avg")
    scale = 1.0 if metric in UNSCALED else 100.0
    cells: dict[tuple[str, str], tuple[float | None, float | None]] = {}
    for p in policies:
        for s in ordered:
            r = next((x for x in rows if x["policy"] == p and x["shape"] == s), None)
            value = None if r is None or r["episodes"] == 0 else r.get(metric)
            ours = None if value is None else value * scale
            parts = None if r is None else r.get("parts")
            cells[(p, s)] = (ours, thesis_value(task, metric, p, Path(s).stem, parts))
        for g in ("seen", "unseen"):
            vals = [cells[(p, s)][0] for s in ordered if groups[s] == g]
            vals = [v for v in vals if v is not None]
            if any(groups[s] == g for s in shapes):
                avg = sum(vals) / len(vals) if vals else None
                cells[(p, f"{g} avg")] = (avg, thesis_value(task, metric, p, g))
    return policies, columns, cells


def _fmt(ours: float | None, thesis: float | None, metric: str) -> str:
    digits = {"mpph": 0, "mean_complexity": 2}.get(metric, 1)
    a = "-" if ours is None else f"{ours:.{digits}f}"
    return a if thesis is None else f"{a} ({thesis:.{digits}f})"


def _paren(ours: str, thesis: str | None) -> str:
    return ours if thesis is None else f"{ours} ({thesis})"


def _count(v: float | None) -> str:
    return "-" if v is None else f"{int(v)}"


LOOP_COLUMNS = (
    "policy",
    "harness",
    "objects",
    "success %",
    "successes",
    "alone",
    "dragged out",
    *LOOP_PRIMITIVES,
)
"""Table 5.1's columns, and two the thesis has not: ``alone``, the successes that dragged
no other harness out of every bin, and ``dragged out``, the harnesses that ended outside
the bins (a long harness whipped clear of the bin can throw its neighbours onto the
floor and still count as a success)."""
FAILURE_MODE_COLUMNS = ("policy", "harness", "attempts", *LOOP_FAILURES)


def table_5_1_rows(rows: list[dict[str, Any]], task: str) -> list[list[str]]:
    """Table 5.1's rows (``LOOP_COLUMNS``): ours, the thesis's in parentheses."""
    labels = column_labels(rows)
    out = []
    for r in rows:
        if r["task"] != task:
            continue
        t = table_5_1(task, Path(r["shape"]).stem, r["policy"])
        n, d = int(r["successes"]), int(r["goal_attempts"])
        rate = f"{100.0 * n / d:.1f}" if d else "-"
        prim = r.get("primitives") or {}
        out.append(
            [
                r["policy"],
                _label(labels, r["shape"]),
                _paren(str(r.get("parts", "-")), None if t is None else _count(t["objects"])),
                _paren(rate, None if t is None else f"{t['success_rate']:.1f}"),
                _paren(f"{n}/{d}", None if t is None else f"{t['successes']}/{t['attempts']}"),
                f"{int(r.get('successes_alone', 0))}/{d}",
                str(int(r.get("dragged_out", 0))),
                *(
                    _paren(str(prim.get(k, 0)), None if t is None else _count(t[k]))
                    for k in LOOP_PRIMITIVES
                ),
            ]
        )
    return out


def table_5_3_rows(rows: list[dict[str, Any]], task: str) -> list[list[str]]:
    """Table 5.3's rows (``FAILURE_MODE_COLUMNS``): failed goal attempts by mode over the
    goal attempts; the thesis's (Ours-G and Ours-A together) beside the closed-loop ones."""
    labels = column_labels(rows)
    out = []
    for r in rows:
        if r["task"] != task:
            continue
        modes = r.get("loop_failures") or {}
        n = int(r["goal_attempts"])
        t = TABLE_5_3.get(Path(r["shape"]).stem) if r["policy"] in ("ours_g", "ours_a") else None
        out.append(
            [
                r["policy"],
                _label(labels, r["shape"]),
                str(n),
                *(
                    _paren(f"{modes.get(k, 0)}/{n}", None if t is None else f"{t[k][0]}/{t[k][1]}")
                    for k in LOOP_FAILURES
                ),
            ]
        )
    return out


def _loop_tables(rows: list[dict[str, Any]], task: str) -> list[Table]:
    t1 = Table(title=f"{task}: table 5.1, success rate and attempts per primitive - ours (thesis)")
    for c in LOOP_COLUMNS:
        t1.add_column(c, justify="right")
    for row in table_5_1_rows(rows, task):
        t1.add_row(*row)
    t3 = Table(title=f"{task}: table 5.3, failure modes - ours (thesis, Ours-G/Ours-A)")
    for c in FAILURE_MODE_COLUMNS:
        t3.add_column(c, justify="right")
    for row in table_5_3_rows(rows, task):
        t3.add_row(*row)
    return [t1, t3]


def _loop_markdown(rows: list[dict[str, Any]], task: str) -> str:
    lines = [f"### {task}: table 5.1, success rate and attempts per primitive - ours (thesis)\n"]
    lines.append("| " + " | ".join(LOOP_COLUMNS) + " |")
    lines.append("|---" * len(LOOP_COLUMNS) + "|")
    lines.extend("| " + " | ".join(r) + " |" for r in table_5_1_rows(rows, task))
    lines.append(f"\n### {task}: table 5.3, failure modes - ours (thesis, Ours-G/Ours-A)\n")
    lines.append("| " + " | ".join(FAILURE_MODE_COLUMNS) + " |")
    lines.append("|---" * len(FAILURE_MODE_COLUMNS) + "|")
    lines.extend("| " + " | ".join(r) + " |" for r in table_5_3_rows(rows, task))
    return "\n".join(lines) + "\n"


def tuning_plot(attempts: list[dict[str, Any]], path: Path) -> Path | None:
    """Fig. 5.5: F_stop and F_fail of every closed-loop attempt over a run (as its action
    carried them to the cell), one line per policy, harness and episode; None when no
    attempt was a closed-loop one."""
    series: dict[tuple[str, str, str], list[tuple[int, float, float]]] = {}
    for a in attempts:
        loop = (a.get("action") or {}).get("loop")
        if loop:
            key = (str(a.get("policy", "")), str(a.get("shape", "")), str(a["episode"]))
            series.setdefault(key, []).append((int(a["index"]), loop["f_stop"], loop["f_fail"]))
    if not series:
        return None
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(7, 4))
    for i, ((policy, shape, _), pts) in enumerate(sorted(series.items())):
        pts.sort()
        x = [p[0] + 1 for p in pts]
        color = f"C{i % 10}"
        label = f"{policy}, {Path(shape).stem}"
        ax.plot(x, [p[1] for p in pts], "-o", color=color, ms=3, label=f"F_stop ({label})")
        ax.plot(x, [p[2] for p in pts], "--s", color=color, ms=3, label=f"F_fail ({label})")
    ax.set_xlabel("attempt")
    ax.set_ylabel("threshold (N)")
    ax.set_title("online tuning of the force thresholds (fig. 5.5)")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7)
    fig.tight_layout()
    return save_figure(fig, path, dpi=110)


TRACE_KINDS = ("clean", "snag", "regrasp")
"""Figs. 5.6-5.7's three force traces: a pick that neither stopped nor regrasped and put
one harness in the goal bin, a lift stopped by F_stop (no regrasp), a regrasp."""

_MARKS = {"stop": "v", "swing": "s", "regrasp": "D", "spin": "^", "transport": "o"}


def trace_kind(record: dict[str, Any]) -> str | None:
    """Which of ``TRACE_KINDS`` a closed-loop attempt's record shows (None: none of them)."""
    loop = (record.get("info") or {}).get("closed_loop")
    if not loop:
        return None
    steps = [e.get("step") for e in loop.get("log") or []]
    if "regrasp" in steps:
        return "regrasp"
    if "stop" in steps:
        return "snag"
    if record.get("n_transported") == 1 and loop.get("result") == "finish":
        return "clean"
    return None


def force_trace_plot(
    force: Any, record: dict[str, Any], weight: float | None, title: str, path: Path
) -> Path:
    """Figs. 5.6-5.7: the wrist F_z of one closed-loop attempt as recorded and as the
    sensor reads it (20 Hz, median of 11: ``cell.sensor_fz``, over the whole attempt; the
    loop's own checks filter each lift and transport from its start, so near a stop the
    two readings can differ by a tick), F_stop and F_fail of its action, and the loop's
    steps where they ended (a stop at the reading the loop logged); ``weight`` (N): one
    part's, drawn as multiples on the right axis."""
    import matplotlib
    import numpy as np

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from untwine.cell import sensor_fz

    f = np.asarray(force, dtype=np.float64).reshape(-1, 7)
    ticks, read = sensor_fz(f[:, 0], f[:, 3])
    params = (record.get("action") or {}).get("loop") or {}
    log = ((record.get("info") or {}).get("closed_loop") or {}).get("log") or []
    fig, ax = plt.subplots(figsize=(10, 3.8))
    ax.plot(f[:, 0], f[:, 3], color="0.75", lw=0.6, label="F_z, every step")
    ax.plot(ticks, read, color="C0", lw=1.4, label="F_z as the sensor reads it")
    for name, style in (("f_stop", "--"), ("f_fail", ":")):
        if name in params:
            ax.axhline(params[name], color="C3", ls=style, lw=1.0, label=name.replace("_", " "))
    shown: set[str] = set()
    for e in log:
        step, t = e.get("step"), e.get("t")
        if step in _MARKS and t is not None:
            # a stop at the reading that made it (its swing ends 0.1 s before the next stop)
            y = e.get("fz") if step == "stop" and e.get("fz") is not None else None
            if y is None:
                y = float(np.interp(t, ticks, read)) if ticks.size else 0.0
            label = None if step in shown else step
            shown.add(str(step))
            ax.plot([t], [y], _MARKS[step], color="C1", ms=6, label=label)
    if read.size:  # the sensor's range: single-step spikes of the raw trace run off it
        top = max(float(read.max()), float(params.get("f_stop", 0.0)))
        low = min(float(read.min()), 0.0)
        pad = 0.15 * (top - low) + 0.1
        ax.set_ylim(low - pad, top + pad)
    ax.set_xlabel("time since the attempt began (s)")
    ax.set_ylabel("wrist F_z (N)")
    if weight:
        right = ax.secondary_yaxis("right", functions=(lambda v: v / weight, lambda v: v * weight))
        right.set_ylabel("harness weights")
    ax.set_title(title, fontsize=9)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7, loc="upper left", bbox_to_anchor=(1.11, 1.0))  # off the trace
    fig.tight_layout()
    return save_figure(fig, path, dpi=110)


def count_rows(rows: list[dict[str, Any]], task: str) -> list[list[str]]:
    """The count table's rows: ``HARNESS_COUNT_COLUMNS`` for chapter 4's tasks,
    ``FAILURE_COLUMNS`` for the rigid ones."""
    labels = column_labels(rows)
    out = []
    for r in rows:
        if r["task"] != task:
            continue
        a, b = str(r["failures"]["A"]), str(r["failures"]["B"])
        recovered, outside = str(r.get("recovered", 0)), str(r.get("dragged_out", 0))
        invalid = str(r.get("invalid_attempts", 0))
        decision = f"{r.get('decision_ms_median', 0):.0f}"
        head = [r["policy"], _label(labels, r["shape"])]
        if task in TABLE_4_4_TASKS:
            counts = [r["successes"], r.get("grasp_successes", 0), r["goal_attempts"]]
            counts += [r["attempts"], r.get("successes_alone", 0)]
            out.append(
                head + [str(c) for c in counts] + [a, b, recovered, outside, invalid, decision]
            )
        else:
            acts = [str(r["actions"][k]) for k in ("pick", "drop", "pull")]
            out.append(
                head + [str(r["attempts"]), a, b, *acts, invalid, recovered, outside, decision]
            )
    return out


def _count_columns(task: str) -> tuple[str, ...]:
    return HARNESS_COUNT_COLUMNS if task in TABLE_4_4_TASKS else FAILURE_COLUMNS


def _count_title(task: str) -> str:
    if task in TABLE_4_4_TASKS:
        return f"{task}: table 4.4 in detail (counts)"
    return f"{task}: failure modes and actions (counts)"


def rich_tables(rows: list[dict[str, Any]], task: str) -> list[Table]:
    if task in LOOP_TASKS:
        return _loop_tables(rows, task)
    out = []
    labels = column_labels(rows)
    for metric in METRICS[task]:
        policies, columns, cells = grid(rows, task, metric)
        t = Table(title=f"{task}: {TITLES[metric]} - ours (thesis)")
        t.add_column("policy")
        for c in columns:
            t.add_column(_label(labels, c), justify="right")
        for p in policies:
            t.add_row(p, *(_fmt(*cells.get((p, c), (None, None)), metric) for c in columns))
        out.append(t)
    failures = Table(title=_count_title(task))
    for c in _count_columns(task):
        failures.add_column(c, justify="right")
    for row in count_rows(rows, task):
        failures.add_row(*row)
    out.append(failures)
    return out


def markdown(rows: list[dict[str, Any]], task: str) -> str:
    if task in LOOP_TASKS:
        return _loop_markdown(rows, task)
    lines = []
    labels = column_labels(rows)
    for metric in METRICS[task]:
        policies, columns, cells = grid(rows, task, metric)
        lines.append(f"### {task}: {TITLES[metric]} - ours (thesis)\n")
        lines.append("| policy | " + " | ".join(_label(labels, c) for c in columns) + " |")
        lines.append("|---" * (len(columns) + 1) + "|")
        for p in policies:
            vals = [_fmt(*cells.get((p, c), (None, None)), metric) for c in columns]
            lines.append(f"| {p} | " + " | ".join(vals) + " |")
        lines.append("")
    cols = _count_columns(task)
    lines.append(f"### {_count_title(task).removesuffix(' (counts)')}\n")
    lines.append("| " + " | ".join(cols) + " |")
    lines.append("|---" * len(cols) + "|")
    lines.extend("| " + " | ".join(r) + " |" for r in count_rows(rows, task))
    return "\n".join(lines) + "\n"


def bar_chart(rows: list[dict[str, Any]], task: str, path: Path) -> Path:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    metrics = [m for m in METRICS[task] if m not in UNSCALED]  # the rates, 0-100 %
    labels = column_labels(rows)
    fig, axes = plt.subplots(1, len(metrics), figsize=(5 * len(metrics), 4), squeeze=False)
    for ax, metric in zip(axes[0], metrics, strict=True):
        policies, columns, cells = grid(rows, task, metric)
        x = np.arange(len(columns))
        width = 0.8 / max(len(policies), 1)
        for i, p in enumerate(policies):
            vals = [cells.get((p, c), (None, None))[0] or 0.0 for c in columns]
            ax.bar(x + i * width - 0.4 + width / 2, vals, width, label=p)
        ax.set_xticks(x, [_label(labels, c) for c in columns], rotation=30, ha="right")
        ax.set_ylim(0, 100)
        ax.set_title(TITLES[metric])
        ax.grid(axis="y", alpha=0.3)
    axes[0][0].legend()
    fig.tight_layout()
    return save_figure(fig, path, dpi=110)


def write_report(doc: dict[str, Any], folder: Path) -> Path:
    """A folder with the tables as Markdown, a bar chart per task and the pictures."""
    check_folder(folder)
    folder.mkdir(parents=True, exist_ok=True)
    rows = doc["results"]
    tasks = list(dict.fromkeys(r["task"] for r in rows))
    cfg = doc["config"]
    parts = [
        "# untwine benchmark\n",
        f"Cell: {cfg.get('collision', 'capsule')} parts, {cfg.get('physics', 'default')} "
        "physics.\n",
        "Figures in parentheses are the thesis's own (table 3.3 for replenish, "
        "table 3.4 for empty, table 4.4 for consecutive and randomized, by the bin's "
        "harness count; table 5.1 and 5.3 for emptying and standard; 3.4, 4.4, 5.1 and 5.3 "
        "are real-robot results).\n",
        "Metrics as thesis 3.5.1 defines them: goal attempts are picks and pulls, action "
        "efficiency divides by all executed picks, drops and pulls; an attempt on which the "
        "policy found no action counts in neither (only completion and MPPH see it).\n",
    ]
    for task in tasks:
        parts.append(markdown(rows, task))
        chart = bar_chart(rows, task, folder / f"{task}.png")
        parts.append(f"![{task}]({chart.name})\n")
        if task in LOOP_TASKS:
            plot = tuning_plot(doc.get("attempts", []), folder / f"{task}-tuning.png")
            if plot is not None:
                parts.append(f"![online tuning, fig. 5.5]({plot.name})\n")
    pics = sorted((folder / "pictures").glob("*.png")) if (folder / "pictures").is_dir() else []
    if pics:
        parts.append("## Sample attempts\n")
        parts.extend(f"![{p.stem}](pictures/{p.name})\n" for p in pics)
    parts.append("## Configuration\n")
    cfg = {k: v for k, v in doc["config"].items() if k != "episodes"}
    parts.append("```\n" + "\n".join(f"{k}: {v}" for k, v in cfg.items()) + "\n```\n")
    with atomic_write(folder / "README.md") as tmp:
        tmp.write_text("\n".join(parts))
    return folder / "README.md"
