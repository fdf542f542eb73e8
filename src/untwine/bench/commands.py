"""``untwine bench`` (tasks and speed benchmarks) and ``untwine demo`` (the main job)."""

from __future__ import annotations

import argparse
import dataclasses
import functools
import statistics
import sys
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from rich.console import Console
from rich.table import Table

from untwine.console import table_console
from untwine.episode import CellSettings, add_cell_arguments
from untwine.errors import UntwineError
from untwine.files import check_destination, check_folder
from untwine.runs import RunOptions, add_run_arguments

BENCH_TASKS = ("replenish", "empty", "actions", "consecutive", "randomized", "emptying", "standard")
"""What ``--task`` takes (``actions`` is table 4.1's own bench, the others episode tasks)."""


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "bench",
        help="benchmarks: bin-picking tasks, perception speed",
        description="Run bin-picking tasks with policies on the simulated cell "
        "(untwine bench --task empty --policy fge --policy emap --shapes u_bolt,s_hook), "
        "table 4.1's seven harness actions on saved piles "
        "(untwine bench --task actions --shapes harness_74 --piles 80 --out DIR), "
        "or time perception (untwine bench perception).",
    )
    p.add_argument(
        "target",
        nargs="?",
        choices=("tasks", "perception", "decide"),
        default="tasks",
        help="tasks (default), perception speed on real depth images, or decide: "
        "decision time per attempt of each policy (perception + networks)",
    )
    p.add_argument(
        "--task",
        default=None,
        metavar="|".join(BENCH_TASKS),
        help="replenish / empty: tables 3.3 / 3.4; actions: table 4.1; consecutive / "
        "randomized: table 4.4 (harnesses); emptying / standard: tables 5.1 and 5.3 "
        "(harnesses, the closed loop of ch. 5)",
    )
    p.add_argument(
        "--policy",
        action="append",
        default=None,
        help="policy name (repeat for several, or separate them with commas)",
    )
    p.add_argument(
        "--shapes",
        default=None,
        help="comma-separated catalog names or part JSON files; 'seen' or 'unseen' "
        "for the catalog's groups",
    )
    p.add_argument(
        "--lift",
        choices=("weld", "gripper"),
        default="gripper",
        help="weld: the part under the grasp point is lifted directly (thesis's "
        "simulated experiment); gripper: the physical grasp",
    )
    add_cell_arguments(p)
    p.add_argument("--episodes", type=int, default=1, help="bins per policy and shape")
    p.add_argument(
        "--parts",
        "--objects",
        dest="parts",
        type=int,
        default=None,
        help="parts (objects) per bin (default: 30 replenish, 20 empty, 40 emptying / standard)",
    )
    p.add_argument(
        "--attempts",
        type=int,
        default=None,
        help="attempts per episode (default: 50 replenish, 3 x parts empty)",
    )
    add_run_arguments(p)
    p.add_argument("--json", dest="json_out", type=Path, default=None, metavar="OUT.json")
    p.add_argument("--report", type=Path, default=None, metavar="DIR")
    p.add_argument(
        "--resume",
        type=Path,
        default=None,
        metavar="OUT.json",
        help="finish an interrupted run from its JSON log",
    )
    p.add_argument(
        "--force",
        action="store_true",
        help="replace an existing --json file that is not a log of this run",
    )
    p.add_argument(
        "--images",
        type=Path,
        default=None,
        help="perception: folder of depth images (default ../shared/real-depth)",
    )
    a = p.add_argument_group("--task actions (table 4.1)")
    a.add_argument("--piles", type=int, default=None, help="piles per shape (default 80)")
    a.add_argument("--out", type=Path, default=None, metavar="DIR", help="piles, logs and report")
    a.add_argument(
        "--actions",
        default=None,
        help="comma-separated actions of table 4.1 (default all seven, a_dl ... a_tfs)",
    )
    a.add_argument(
        "--harnesses",
        default=None,
        metavar="N|MIN-MAX",
        help="harnesses per pile, drawn from the seed (default 10-15)",
    )
    a.add_argument(
        "--frames",
        type=int,
        default=1,
        help="piles (the first of each shape) pictured in every action (default 1)",
    )
    p.add_argument("--pixel-size", type=float, default=0.0005)
    p.add_argument("--height-range", type=float, default=0.13)
    p.add_argument("--repeats", type=int, default=5)
    p.set_defaults(func=run_bench)

    d = sub.add_parser(
        "demo",
        help="the main job: fge against pdp (pick, drop, pull) and pdp_r (pdp weighing each "
        "pick) on the empty task",
    )
    d.add_argument("--out", type=Path, default=Path("out/demo"))
    d.add_argument("--episodes", type=int, default=2)
    d.add_argument("--parts", type=int, default=20)
    d.add_argument("--workers", type=int, default=2)
    d.set_defaults(func=run_demo)


def run_bench(args: argparse.Namespace) -> int:
    if args.target == "perception":
        return _bench_perception(args)
    if args.target == "decide":
        return _bench_decide(args)
    if args.task is not None and args.task not in BENCH_TASKS:
        raise UntwineError(f"unknown --task {args.task!r}; known tasks: {', '.join(BENCH_TASKS)}")
    if args.task == "actions":
        return _bench_actions(args)
    for name in ("piles", "out", "actions", "harnesses"):
        if getattr(args, name) is not None:
            raise UntwineError(f"--{name} is for --task actions")
    if args.resume is None and args.task is None:
        raise UntwineError(f"give --task {'|'.join(BENCH_TASKS)} (or `untwine bench perception`)")
    options = RunOptions.from_args(args)
    if args.resume is not None:
        from untwine.bench.runner import load_run

        run = load_run(args.resume)
        out = args.json_out or args.resume
    else:
        run = plan(BenchConfig.from_args(args), options)
        out = args.json_out
    check_outputs(run, out, args.force)
    if args.force and out is not None:  # a replaced log: its episodes start afresh
        from untwine.bench.checkpoint import checkpoint_folder, clear_checkpoints

        clear_checkpoints(checkpoint_folder(out))
    return run_tasks(run, options, out)


def _bench_actions(args: argparse.Namespace) -> int:
    """``--task actions``: table 4.1 on saved harness piles (:mod:`untwine.bench.actions`)."""
    from untwine.bench.actions import ActionsConfig, parse_actions, parse_harnesses, run_actions

    if args.out is None:
        raise UntwineError("--task actions needs --out DIR (its piles, logs and report)")
    for flag, given in (
        ("--json", args.json_out),
        ("--report", args.report),
        ("--resume", args.resume),
        ("--parts", args.parts),
        ("--attempts", args.attempts),
    ):
        if given is not None:
            raise UntwineError(
                f"{flag} is not used by --task actions: everything goes to --out DIR, and "
                "running the same command again resumes it"
            )
    if args.lift != "gripper":
        raise UntwineError("--task actions grasps with the gripper (no --lift weld)")
    policies = args.policy or [ActionsConfig.policy]
    if len(policies) != 1:
        raise UntwineError("--task actions takes one --policy (the grasp of every action)")
    options = RunOptions.from_args(args)
    cfg = ActionsConfig(
        out=args.out,
        shapes=args.shapes or "harness_74",
        piles=80 if args.piles is None else args.piles,
        seed=args.seed,
        actions=parse_actions(args.actions),
        policy=policies[0],
        harnesses=parse_harnesses(args.harnesses),
        frames=args.frames,
    )
    return run_actions(cfg, options)


def check_outputs(run: Any, out: Path | None, force: bool = False) -> None:
    """The log and the report folder of ``run`` can be written: checked before any work."""
    if out is not None:
        check_log_destination(out, run, force)
    if run.config.get("report"):
        report = Path(run.config["report"])
        check_folder(report)
        check_folder(report / "pictures")


def check_log_destination(out: Path, run: Any, force: bool = False) -> None:
    """The log ``out`` may be written: nothing there, a log of this same run, or ``force``."""
    from untwine.bench.runner import load_run

    check_destination(out)
    if force or not Path(out).exists():
        return
    try:
        same = load_run(Path(out)).config.get("episodes") == run.config.get("episodes")
    except UntwineError:
        same = False
    if not same:
        raise UntwineError(
            f"{out} exists and is not a log of this run: choose another --json, "
            "or add --force to replace it"
        )


def _check_counts(args: argparse.Namespace, parts: int | None = None) -> None:
    """``--repeats``, ``--episodes``, ``--seed`` (and ``--parts``) of the speed benchmarks."""
    if args.repeats < 1:
        raise UntwineError(f"--repeats must be at least 1, got {args.repeats}")
    if args.episodes < 1:
        raise UntwineError(f"--episodes must be at least 1, got {args.episodes}")
    if args.seed < 0:
        raise UntwineError(f"--seed must be a non-negative integer, got {args.seed}")
    if parts is not None and not 1 <= parts <= 200:
        raise UntwineError(f"--parts must be in 1..200, got {parts}")


def _bench_perception(args: argparse.Namespace) -> int:
    from untwine.bench.perception import bench_perception

    _check_counts(args)
    rows = bench_perception(args.images, args.pixel_size, args.height_range, args.repeats)
    table = Table(title="perception, one core (median ms per image)")
    for col in ("image", "size", "FGE (ms)", "emap (ms)", "grasps"):
        table.add_column(col, justify="right")
    for r in rows:
        table.add_row(
            r.image, f"{r.width}x{r.height}", f"{r.fge_ms:.1f}", f"{r.emap_ms:.1f}", str(r.n_grasps)
        )
    if rows:
        table.add_row(
            "median",
            "",
            f"{statistics.median(r.fge_ms for r in rows):.1f}",
            f"{statistics.median(r.emap_ms for r in rows):.1f}",
            "",
        )
    table_console().print(table)
    return 0


def _bench_decide(args: argparse.Namespace) -> int:
    from untwine.bench.decide import bench_decisions

    policies = args.policy or ["fge", "emap", "picknet", "pd", "pdp"]
    from untwine.sim.parts import resolve_shapes

    parts = 20 if args.parts is None else args.parts
    _check_counts(args, parts)
    shapes = resolve_shapes(args.shapes or "u_bolt,s_hook,c_ring")
    rows = bench_decisions(policies, shapes, args.episodes, parts, args.repeats, args.seed)
    table = Table(
        title=f"decision time per attempt, one core ({parts} parts, "
        f"{args.episodes} bin(s) per shape: {', '.join(shapes)})"
    )
    for col in ("policy", "median (ms)", "slowest (ms)", "decisions"):
        table.add_column(col, justify="right")
    for r in rows:
        table.add_row(r.policy, f"{r.median_ms:.0f}", f"{r.max_ms:.0f}", str(r.n))
    table_console().print(table)
    return 0


@dataclass(frozen=True)
class BenchConfig:
    """What a benchmark run computes: task, policies, shapes, bins and their size."""

    task: str
    policies: tuple[str, ...] = ("fge", "emap")
    shapes: str = "u_bolt,s_hook"
    """Comma-separated catalog names or part files, or ``seen`` / ``unseen``."""
    lift: str = "gripper"
    episodes: int = 1
    parts: int | None = None
    """Parts per bin (default: the task's, 30 replenish, 20 empty)."""
    attempts: int | None = None
    """Attempts per episode (default: 50 replenish, 3 x parts empty)."""
    report: Path | None = None
    settings: CellSettings = CellSettings()
    """The cell's collision model and physics."""

    @classmethod
    def from_args(cls, args: argparse.Namespace) -> BenchConfig:
        return cls(
            settings=CellSettings.from_args(args),
            task=args.task,
            policies=split_policies(args.policy) or ("fge", "emap"),
            shapes=args.shapes or "u_bolt,s_hook",
            lift=args.lift,
            episodes=args.episodes,
            parts=args.parts,
            attempts=args.attempts,
            report=args.report,
        )


def split_policies(given: list[str] | None) -> tuple[str, ...]:
    """``--policy`` values, each possibly a comma-separated list (``lift_g,ours_g``)."""
    names = [n.strip() for g in given or [] for n in g.split(",")]
    if any(not n for n in names):
        raise UntwineError(f"--policy has an empty name in {','.join(given or [])!r}")
    return tuple(dict.fromkeys(names))


def plan(cfg: BenchConfig, options: RunOptions) -> Any:
    """The resolved configuration and episode list of a benchmark run."""
    from untwine.bench.runner import BenchRun
    from untwine.bench.tasks import EpisodeSpec, bin_seed, default_counts
    from untwine.policies import make_policy
    from untwine.sim.parts import resolve_shapes

    policies = list(cfg.policies)
    for name in policies:
        make_policy(name)  # unknown names and missing weights fail here, before any worker
    shapes = resolve_shapes(cfg.shapes)
    _check_shapes(cfg.task, shapes, policies)
    n_parts, attempts = default_counts(cfg.task)
    n_parts = cfg.parts if cfg.parts is not None else n_parts
    if cfg.task in ("empty", "consecutive", "emptying"):
        attempts = 3 * n_parts
    attempts = cfg.attempts if cfg.attempts is not None else attempts
    if n_parts < 1 or n_parts > 200:
        raise UntwineError(f"--parts (--objects) must be in 1..200, got {n_parts}")
    if attempts < 1:
        raise UntwineError(f"--attempts must be at least 1, got {attempts}")
    if cfg.episodes < 1:
        raise UntwineError(f"--episodes must be at least 1, got {cfg.episodes}")
    pictures = str(cfg.report / "pictures") if cfg.report else None
    specs = [
        EpisodeSpec(
            policy,
            cfg.task,
            shape,
            ep,
            bin_seed(options.seed, shape, ep),
            n_parts,
            attempts,
            cfg.lift,
            pictures if ep == 0 else None,
            cfg.settings.collision,
            cfg.settings.physics,
        )
        for policy in policies
        for shape in shapes
        for ep in range(cfg.episodes)
    ]
    config = {
        "task": cfg.task,
        "policies": policies,
        "shapes": shapes,
        "lift": cfg.lift,
        "collision": cfg.settings.collision,
        "physics": cfg.settings.physics,
        "episodes_per_shape": cfg.episodes,
        "parts": n_parts,
        "attempts": attempts,
        "seed": options.seed,
        "workers": options.workers,
        "backend": options.backend,
        "report": str(cfg.report) if cfg.report else None,
        "episodes": [s.to_dict() for s in specs],
    }
    return BenchRun(config, specs)


def _check_shapes(task: str, shapes: list[str], policies: list[str]) -> None:
    """Harness tasks take harnesses, harness policies act on harnesses (one line each)."""
    from untwine.bench.tasks import HARNESS_TASKS
    from untwine.policies.registry import HARNESS_POLICIES
    from untwine.sim.harness import HarnessSpec
    from untwine.sim.parts import expand_parts

    harness = {s: isinstance(expand_parts([f"{s}:1"])[0], HarnessSpec) for s in shapes}
    if task in HARNESS_TASKS:
        rigid = [s for s, h in harness.items() if not h]
        if rigid:
            raise UntwineError(
                f"--task {task} works on wire harnesses; {rigid[0]!r} is a rigid part "
                "(try --shapes harness_74)"
            )
    for p in policies:
        if p in HARNESS_POLICIES and not all(harness.values()):
            raise UntwineError(f"policy {p} acts on wire harnesses; --shapes has rigid parts")


def run_tasks(run: Any, options: RunOptions, out: Path | None) -> int:
    """Run a benchmark's missing episodes, writing the log ``out`` after each one; with a
    log, each episode of a harness task (``HARNESS_TASKS``: an episode is tens of minutes
    to hours) also checkpoints itself after every attempt (``OUT.episodes/``,
    :mod:`untwine.bench.checkpoint`) and an interrupted one resumes from there. The rigid
    parts' episodes take minutes and run again whole, so that a resumed run gives the
    uninterrupted one's results exactly (a restored pile is all awake and goes on a little
    differently)."""
    from untwine.bench.checkpoint import checkpoint_folder, remove_checkpoint
    from untwine.bench.tasks import HARNESS_TASKS, run_episode
    from untwine.console import progress_bar
    from untwine.files import write_json_atomic
    from untwine.policies.registry import needs_torch
    from untwine.runs import execute

    console = Console(stderr=True)
    todo = run.missing
    if not todo:  # a complete log: show it, never rewrite its figures
        return _show(run.document(), run, out)
    options = dataclasses.replace(options, torch=any(needs_torch(s.policy) for s in todo))
    t0 = time.perf_counter()
    checkpoints = (
        checkpoint_folder(out) if out is not None and run.config["task"] in HARNESS_TASKS else None
    )
    fn = run_episode
    if checkpoints is not None:
        fn = functools.partial(run_episode, checkpoints=str(checkpoints))
    with progress_bar(console=console, disable=not options.progress) as progress:
        bar = progress.add_task(
            "episodes", total=len(run.specs), completed=len(run.specs) - len(todo)
        )

        def done(result: dict) -> None:
            progress.advance(bar)
            if result.get("error"):
                first = result["error"].splitlines()[0]
                progress.console.print(f"[yellow]episode {result['key']} invalid: {first}")
            if out is not None:
                write_json_atomic(out, run.document())
            if checkpoints is not None:
                remove_checkpoint(checkpoints, result["key"])

        try:
            execute(run, fn, options, on_done=done)
        except KeyboardInterrupt:
            progress.stop()
            if out is not None:
                run.config["wall_s"] = float(run.config.get("wall_s") or 0.0)
                run.config["wall_s"] += time.perf_counter() - t0
                write_json_atomic(out, run.document())
                flight = (
                    ""
                    if checkpoints is None
                    else " (the episodes in flight go on from their last attempt)"
                )
                console.print(
                    f"interrupted: {len(run.episodes)} of {len(run.specs)} episodes "
                    f"kept in {out}; finish with `untwine bench --resume {out}`{flight}"
                )
            else:
                console.print("interrupted (no --json given, nothing kept)")
            return 130
    # a resumed run adds this run's time to the earlier runs' (kept in the log)
    run.config["wall_s"] = float(run.config.get("wall_s") or 0.0) + time.perf_counter() - t0
    doc = run.document()
    if out is not None:
        write_json_atomic(out, doc)
    return _show(doc, run, out)


def _show(doc: dict[str, Any], run: Any, out: Path | None) -> int:
    """Print the tables of a finished run, write its report; warnings on stderr."""
    from untwine.bench.report import LOOP_TASKS, rich_tables, tuning_plot, write_report

    stdout = table_console()
    for t in rich_tables(doc["results"], run.config["task"]):
        stdout.print(t)
    stdout.print(f"{len(run.specs)} episodes in {float(run.config.get('wall_s') or 0):.0f} s")
    if out is not None:
        stdout.print(f"every attempt: {out}")
    if run.config.get("report"):
        path = write_report(doc, Path(run.config["report"]))
        stdout.print(f"report: {path}")
    if out is not None and run.config["task"] in LOOP_TASKS:  # fig. 5.5 beside the log
        plot = tuning_plot(doc["attempts"], Path(out).with_name(f"{Path(out).stem}-tuning.png"))
        if plot is not None:
            stdout.print(f"online tuning (fig. 5.5): {plot}")
    invalid = sum(1 for e in run.episodes.values() if not e["valid"])
    if invalid:
        print(f"warning: {invalid} invalid episodes were not counted", file=sys.stderr)
    pictures = sum(1 for e in run.episodes.values() if e.get("picture_error"))
    if pictures:
        print(f"warning: pictures of {pictures} episode(s) could not be written", file=sys.stderr)
    return 0


def run_demo(args: argparse.Namespace) -> int:
    """The thesis's headline comparison, short: fge against pdp emptying bins of two shapes,
    and pdp_r, pdp weighing each pick on the wrist (docs/weighing.md)."""
    cfg = BenchConfig(
        task="empty",
        policies=("fge", "pdp", "pdp_r"),
        shapes="u_bolt,coil",
        episodes=args.episodes,
        parts=args.parts,
        report=args.out / "report",
    )
    options = RunOptions(workers=args.workers)
    Console().print(
        f"untwine demo: fge vs pdp vs pdp_r, empty task, {args.parts} parts of u_bolt and "
        f"coil, {args.episodes} episode(s) each, physical gripper"
    )
    run = plan(cfg, options)
    check_outputs(run, args.out / "bench.json")
    return run_tasks(run, options, args.out / "bench.json")
