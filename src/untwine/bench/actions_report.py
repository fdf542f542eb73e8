"""The report of ``untwine bench --task actions``: table 4.1 beside the thesis's, a plot of
success against action complexity, picture strips of each action, as Markdown and JSON.

Counting: an *attempt* is one action on one pile at the pile's grasp. Success is
exactly one harness in the goal bin; *alone* is a success that left no other harness
outside the bins (dragged out on the way, or over a wall), with its own rate and
Spearman. An attempt during which the physics failed is *invalid*: counted apart, in
neither the successes nor the attempts (the pile's other actions still count). A pile
on which the policy found no grasp has no attempts; a pile that could not be generated
or restored is an invalid pile. Rates are successes / valid attempts, ``None`` (shown
``-``) with no valid attempt. The Spearman rank correlation of success rate with complexity
is over the actions that have a rate; it is undefined (``nan``, null in JSON)
with fewer than two of them or when either column is constant.
"""

from __future__ import annotations

import math
import statistics
from pathlib import Path
from typing import Any

import numpy as np
from rich.table import Table

from untwine.bench.thesis import DIRECT_LIFT_RANGE, TABLE_4_1, TABLE_4_1_PILES
from untwine.cell import HARNESS_ACTIONS
from untwine.errors import UntwineError
from untwine.files import atomic_write, check_folder, save_figure, write_json_atomic

COLUMNS = (
    "action",
    "complexity",
    "successes",
    "rate % (thesis)",
    "alone %",
    "modelled s (thesis)",
    "goal 0 / 1 / >1",
    "outside",
    "lifted alone",
    "2+ in jaws",
    "invalid",
    "wall s",
    "CPU s",
    "peak F_z N",
)


def ranks(x: np.ndarray) -> np.ndarray:
    """Ranks 0..n-1 of ``x``, ties sharing their mean rank."""
    x = np.asarray(x, dtype=float)
    order = np.argsort(x, kind="stable")
    r = np.empty(len(x))
    r[order] = np.arange(len(x), dtype=float)
    for v in np.unique(x):
        r[x == v] = r[x == v].mean()
    return r


def spearman(a: Any, b: Any) -> float:
    """Spearman's rank correlation of ``a`` and ``b``; nan when undefined (fewer than two
    values, or a constant column)."""
    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    if len(a) != len(b):
        raise ValueError("spearman: the columns differ in length")
    if len(a) < 2:
        return float("nan")
    ra, rb = ranks(a), ranks(b)
    if ra.std() == 0 or rb.std() == 0:
        return float("nan")
    return float(np.corrcoef(ra, rb)[0, 1])


def _mean(xs: list[float]) -> float | None:
    xs = [float(x) for x in xs if x is not None]
    return statistics.fmean(xs) if xs else None


LIFTED_ALONE = 0.25
"""An attempt lifted one harness alone when the wrist read its weight within this share
at the top of the lift (``fz_lifted``): the separation the action achieved, measured by
the F/T sensor, whether or not the harness then landed inside the goal bin."""


def harness_weight(piles: list[dict[str, Any]]) -> float | None:
    """N: the weight of the piles' harness (None for no piles or an unknown shape)."""
    from untwine.sim.harness import HarnessSpec
    from untwine.sim.parts import expand_parts

    if not piles:
        return None
    try:
        spec = expand_parts([f"{piles[0]['pile']['shape']}:1"])[0]
    except (UntwineError, KeyError):
        return None
    return float(spec.mass) * 9.81 if isinstance(spec, HarnessSpec) else None


def pile_patterns(piles: list[dict[str, Any]], actions: list[str]) -> dict[str, Any]:
    """Pile by pile, over the piles with a valid attempt of every one of ``actions``: how
    many had the same outcome under all of them (``all_succeed`` / ``all_fail``), how many
    changed once from failure to success as complexity rises (``monotone``: what an
    action ranking assumes), and how many followed no order (``no_order``: a success,
    then a failure at a more complex action). ``any_success`` is the best one could do by
    choosing the action per pile at this grasp (an oracle that knows the outcomes), and
    ``simplest_complexity`` the mean complexity of the simplest successful action on the
    piles where one succeeded (what a perfect ASPNet would pick at this grasp)."""
    order = sorted(actions, key=lambda k: HARNESS_ACTIONS[k].complexity)
    counts = {"all_succeed": 0, "all_fail": 0, "monotone": 0, "no_order": 0}
    simplest: list[float] = []
    for p in piles if len(actions) > 1 else ():
        out = {a["action"]: bool(a["success"]) for a in p["attempts"] if a["valid"]}
        if any(k not in out for k in order):
            continue
        seq = [out[k] for k in order]
        if all(seq):
            counts["all_succeed"] += 1
        elif not any(seq):
            counts["all_fail"] += 1
        elif seq == sorted(seq):
            counts["monotone"] += 1
        else:
            counts["no_order"] += 1
        if any(seq):
            simplest.append(float(HARNESS_ACTIONS[order[seq.index(True)]].complexity))
    n = sum(counts.values())
    return {
        "piles": n,
        **counts,
        "any_success": len(simplest),
        "any_success_rate": 100.0 * len(simplest) / n if n else None,
        "simplest_complexity": _mean(simplest),
    }


def table_4_1(
    piles: list[dict[str, Any]], actions: list[str], weight: float | None = None
) -> dict[str, Any]:
    """The report's figures from the finished piles (:func:`untwine.bench.actions.summary`);
    ``weight`` (N, one harness; default: from the piles' shape) for ``lifted_alone``."""
    weight = weight if weight is not None else harness_weight(piles)
    rows = []
    for kind in actions:
        tried = [a for p in piles for a in p["attempts"] if a["action"] == kind]
        valid = [a for a in tried if a["valid"]]
        wins = sum(1 for a in valid if a["success"])
        alone = sum(1 for a in valid if a["success"] and not a["outside"])
        goal = [len(a["goal"]) for a in valid]
        thesis = TABLE_4_1[kind]
        rows.append(
            {
                "action": kind,
                "complexity": HARNESS_ACTIONS[kind].complexity,
                "successes": wins,
                "attempts": len(valid),
                "invalid": len(tried) - len(valid),
                "rate": 100.0 * wins / len(valid) if valid else None,
                "alone": alone,
                "alone_rate": 100.0 * alone / len(valid) if valid else None,
                "goal_0": sum(1 for g in goal if g == 0),
                "goal_1": sum(1 for g in goal if g == 1),
                "goal_many": sum(1 for g in goal if g > 1),
                "outside": sum(1 for a in valid if a["outside"]),
                # harnesses left outside, on the floor or over a wall (runs before 2026-12-24
                # did not record where: None)
                **{
                    f"outside_{on}": None
                    if any("spilled" not in a for a in valid) or not valid
                    else sum(len(a["spilled"][on]) for a in valid)
                    for on in ("floor", "rim")
                },
                "lifted_alone": None
                if weight is None
                else sum(
                    1
                    for a in valid
                    if a.get("fz_lifted") is not None
                    and abs(a["fz_lifted"] - weight) <= LIFTED_ALONE * weight
                ),
                "jaws_many": None
                if not any("jaws" in a for a in valid)
                else sum(1 for a in valid if len(a.get("jaws", ())) > 1),
                "modelled_s": _mean([a["modelled_s"] for a in valid]),
                "wall_s": _mean([a["wall_s"] for a in tried]),
                "cpu_s": _mean([a["cpu_s"] for a in tried]),
                "peak_fz": _mean([a.get("peak_fz") for a in valid]),
                "thesis_successes": int(thesis["successes"]),
                "thesis_piles": TABLE_4_1_PILES,
                "thesis_rate": thesis["rate"],
                "thesis_time_s": thesis["time_s"],
            }
        )
    rated = [r for r in rows if r["rate"] is not None]
    rho = spearman([r["complexity"] for r in rated], [r["rate"] for r in rated])
    rho_alone = spearman([r["complexity"] for r in rated], [r["alone_rate"] for r in rated])
    heads = [p["pile"] for p in piles]
    no_grasp = sum(1 for h in heads if not h.get("error") and h.get("grasp") is None)
    gen = [h["generate_wall_s"] for h in heads if h.get("generate_wall_s") is not None]
    gen_cpu = [h["generate_cpu_s"] for h in heads if h.get("generate_cpu_s") is not None]
    return {
        "rows": rows,
        "spearman": None if math.isnan(rho) else rho,
        "spearman_alone": None if math.isnan(rho_alone) else rho_alone,
        "patterns": pile_patterns(piles, actions),
        "piles": len(piles),
        "invalid_piles": sum(1 for h in heads if h.get("error")),
        "piles_without_grasp": no_grasp,
        "harnesses_mean": _mean([h.get("harnesses") for h in heads]),
        "crossing_pairs_mean": _mean([h.get("crossing_pairs") for h in heads]),
        "interlocked_pairs_mean": _mean([h.get("interlocked_pairs") for h in heads]),
        "generate_wall_s": _mean(gen),
        "generate_cpu_s": _mean(gen_cpu),
        "pile_wall_s": _mean(
            [
                (h.get("generate_wall_s") or 0.0) + sum(a["wall_s"] for a in p["attempts"])
                for h, p in zip(heads, piles, strict=True)
            ]
        ),
        "pile_cpu_s": _mean(
            [
                (h.get("generate_cpu_s") or 0.0) + sum(a["cpu_s"] for a in p["attempts"])
                for h, p in zip(heads, piles, strict=True)
            ]
        ),
        "errors": [
            f"{h['shape']} pile {h['index']}: {h['error'].splitlines()[0]}"
            for h in heads
            if h.get("error")
        ],
    }


def _thesis_rho() -> float:
    rows = list(TABLE_4_1.values())
    return spearman([r["complexity"] for r in rows], [r["rate"] for r in rows])


def _f(x: float | None, digits: int = 1) -> str:
    return "-" if x is None else f"{x:.{digits}f}"


def cells(r: dict[str, Any]) -> list[str]:
    """One row of the table as text (the thesis's figures in parentheses)."""
    return [
        r["action"],
        str(r["complexity"]),
        f"{r['successes']}/{r['attempts']} ({r['thesis_successes']}/{r['thesis_piles']})",
        f"{_f(r['rate'])} ({r['thesis_rate']:.1f})",
        _f(r["alone_rate"]),
        f"{_f(r['modelled_s'])} ({r['thesis_time_s']:g})",
        f"{r['goal_0']} / {r['goal_1']} / {r['goal_many']}",
        str(r["outside"])
        if r.get("outside_floor") is None
        else f"{r['outside']} ({r['outside_floor']} floor, {r['outside_rim']} rim)",
        "-" if r.get("lifted_alone") is None else str(r["lifted_alone"]),
        "-" if r.get("jaws_many") is None else str(r["jaws_many"]),
        str(r["invalid"]),
        _f(r["wall_s"], 0),
        _f(r["cpu_s"], 0),
        _f(r["peak_fz"], 2),
    ]


def spearman_text(rho: float | None) -> str:
    return (
        "nan (undefined: fewer than two rates, or a constant column)"
        if rho is None
        else (f"{rho:.2f}")
    )


COMPACT = ("action", "complexity", "successes", "rate % (thesis)", "alone %", "CPU s")
"""The columns printed on a terminal too narrow for all of them (under ``WIDE``
characters); the report has them all."""

WIDE = 180
"""Characters the whole table needs."""


def rich_table(figures: dict[str, Any], shape: str = "", width: int = WIDE) -> Table:
    """The table for a console ``width`` characters wide: every column from ``WIDE`` up,
    the ``COMPACT`` ones below it (14 columns wrapped into 80 characters cut every
    number)."""
    full = width >= WIDE
    columns = COLUMNS if full else COMPACT
    keep = [COLUMNS.index(c) for c in columns]
    t = Table(title=f"Table 4.1 in simulation {shape} - ours (thesis, real robot)")
    for c in columns:  # the action's name is never cut, however narrow the terminal
        t.add_column(
            c, justify="right", no_wrap=c == "action", min_width=5 if c == "action" else None
        )
    for r in figures["rows"]:
        row = cells(r)
        t.add_row(*(row[i] for i in keep))
    t.caption = (
        f"{figures['piles']} piles; Spearman(success, complexity) = "
        f"{spearman_text(figures['spearman'])}" + ("" if full else "; every column in the report")
    )
    return t


def markdown(figures: dict[str, Any]) -> str:
    lines = ["| " + " | ".join(COLUMNS) + " |", "|---" * len(COLUMNS) + "|"]
    lines += ["| " + " | ".join(cells(r)) + " |" for r in figures["rows"]]
    return "\n".join(lines) + "\n"


def plot(by_shape: dict[str, dict[str, Any]], path: Path) -> Path:
    """Success rate against complexity: each shape's (and its 'alone' rate, dotted), and
    the thesis's."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(6, 4))
    thesis = list(TABLE_4_1.items())
    ax.plot(
        [t["complexity"] for _, t in thesis],
        [t["rate"] for _, t in thesis],
        "--o",
        color="grey",
        label=f"thesis (real robot, {TABLE_4_1_PILES} bins)",
    )
    for shape, figures in by_shape.items():
        ours = [r for r in figures["rows"] if r["rate"] is not None]
        n = max((r["attempts"] for r in ours), default=0)
        (line,) = ax.plot(
            [r["complexity"] for r in ours],
            [r["rate"] for r in ours],
            "-o",
            label=f"simulation, {Path(shape).stem} ({n} piles)",
        )
        ax.plot(  # a row with a rate has an 'alone' rate (the same valid attempts)
            [r["complexity"] for r in ours],
            [r["alone_rate"] for r in ours],
            ":s",
            color=line.get_color(),
            label=f"simulation, {Path(shape).stem}: alone",
        )
    ax.set_xticks([t["complexity"] for _, t in thesis], [k for k, _ in thesis])
    ax.set_xlabel("action (complexity 0..6)")
    ax.set_ylabel("success rate (%)")
    ax.set_ylim(0, 100)
    ax.grid(alpha=0.3)
    ax.legend(loc="lower right")
    fig.tight_layout()
    return save_figure(fig, path, dpi=110)


def _patterns_text(pat: dict[str, Any] | None) -> list[str]:
    if not pat or not pat["piles"]:
        return []
    return [
        f"- pile by pile ({pat['piles']} piles with every action): the same outcome under "
        f"all on {pat['all_succeed'] + pat['all_fail']} ({pat['all_succeed']} successes, "
        f"{pat['all_fail']} failures), failure then success as complexity rises on "
        f"{pat['monotone']}, no order of complexity on {pat['no_order']}; some action "
        f"succeeded on {pat['any_success']} ({_f(pat['any_success_rate'])} %: the best a "
        "choice of action can do at this grasp), the simplest successful one at complexity "
        f"{_f(pat['simplest_complexity'], 2)} on average"
    ]


def _section(shape: str, figures: dict[str, Any]) -> list[str]:
    parts = [
        f"## {shape}\n",
        markdown(figures),
        f"- piles: {figures['piles']} ({figures['invalid_piles']} invalid, "
        f"{figures['piles_without_grasp']} without a grasp); harnesses per pile "
        f"{_f(figures['harnesses_mean'])} on average, crossing pairs "
        f"{_f(figures['crossing_pairs_mean'])}, interlocked pairs "
        f"{_f(figures['interlocked_pairs_mean'])}",
        f"- Spearman rank correlation of success with complexity: "
        f"{spearman_text(figures['spearman'])} (thesis: {_thesis_rho():.2f}); of 'alone' "
        f"with complexity: {spearman_text(figures['spearman_alone'])}",
        *_patterns_text(figures.get("patterns")),
        f"- time per pile: {_f(figures['pile_wall_s'], 0)} s wall, "
        f"{_f(figures['pile_cpu_s'], 0)} s CPU, of which generating it "
        f"{_f(figures['generate_wall_s'], 0)} s wall, {_f(figures['generate_cpu_s'], 0)} s CPU\n",
    ]
    if figures["errors"]:
        parts.append("Invalid piles:\n")
        parts += [f"- {e}" for e in figures["errors"]]
        parts.append("")
    return parts


def write_report(by_shape: dict[str, dict[str, Any]], config: dict[str, Any], folder: Path) -> Path:
    """``folder/README.md``, ``table_4_1.json`` and ``success_vs_complexity.png``: one table
    per harness shape (``by_shape``: :func:`table_4_1` of its piles)."""
    check_folder(folder)
    folder.mkdir(parents=True, exist_ok=True)
    write_json_atomic(folder / "table_4_1.json", {"shapes": by_shape, "config": config})
    chart = plot(by_shape, folder / "success_vs_complexity.png")
    lo, hi = DIRECT_LIFT_RANGE
    parts = [
        "# untwine benchmark: table 4.1 (post-grasp actions on wire harnesses)\n",
        f"Each action at the top `{config['policy']}` grasp of the same saved piles of "
        f"{config['harnesses'][0]}-{config['harnesses'][1]} harnesses "
        "(restored before every action). Success: exactly one harness in the goal bin. "
        "Figures in parentheses are the thesis's (table 4.1, a real robot, 80 bins; its "
        "times are the real robot's, ours are the simulated cell's modelled times, which "
        f"include its slower lift to 0.8 m). The thesis's direct lift succeeded {lo:.0f}-"
        f"{hi:.0f} % in its real bins (tables 4.1 and 4.4). Goal 0 / 1 / >1: attempts that "
        "put no, one, several harnesses in the goal bin; alone: successes that left no other "
        "harness outside the bins either (only the one in the goal bin left the main bin: "
        "the strict reading of the thesis's 'picks a single wire harness'), % of the "
        "attempts; outside: attempts that left a harness "
        "outside both bins (dragged out, or draped over a wall), and how many harnesses lay "
        "on the floor or over a wall; lifted alone: attempts whose "
        f"wrist read one harness's weight (within {100 * LIFTED_ALONE:.0f} %) at the top of "
        "the lift, i.e. the action separated one harness, wherever it then landed; 2+ in jaws: "
        "attempts whose closed jaws held two or more harnesses between the pads' faces "
        "(a double grasp no post-grasp motion can undo; '-' for logs from before it was "
        "recorded); invalid: attempts lost to a physics failure (not counted; the pile's "
        "other actions went on). Wall and CPU s: per attempt, simulation and pictures.\n",
    ]
    for shape, figures in by_shape.items():
        parts += _section(shape, figures)
    parts.append(f"![success against complexity]({chart.name})\n")
    strips = sorted((folder / "frames").glob("*.png")) if (folder / "frames").is_dir() else []
    if strips:
        parts.append("## Frames of each action (side view, one pile)\n")
        order = {k: i for i, k in enumerate(HARNESS_ACTIONS)}

        def place(p: Path) -> tuple[str, int]:
            pile, _, kind = p.stem.rpartition("-")
            return pile, order.get(kind, len(order))

        strips.sort(key=place)
        parts += [f"![{p.stem}](frames/{p.name})\n" for p in strips]
    parts.append("## Configuration\n")
    parts.append("```\n" + "\n".join(f"{k}: {v}" for k, v in config.items()) + "\n```\n")
    with atomic_write(folder / "README.md") as tmp:
        tmp.write_text("\n".join(parts))
    return folder / "README.md"
