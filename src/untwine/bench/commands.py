"""``untwine bench`` (tasks and speed benchmarks) and ``untwine demo`` (the main job)."""

from __future__ import annotations

import argparse
import statistics
import sys
import time
from pathlib import Path
from typing import Any

from rich.console import Console
from rich.table import Table

from untwine.errors import UntwineError


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "bench",
        help="benchmarks: bin-picking tasks, perception speed",
        description="Run bin-picking tasks with policies on the simulated cell "
        "(untwine bench --task empty --policy fge --policy emap --shapes u_bolt,s_hook), "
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
    p.add_argument("--task", choices=("replenish", "empty"), default=None)
    p.add_argument(
        "--policy", action="append", default=None, help="policy name (repeat for several)"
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
    p.add_argument("--episodes", type=int, default=1, help="bins per policy and shape")
    p.add_argument(
        "--parts", type=int, default=None, help="parts per bin (default: 30 replenish, 20 empty)"
    )
    p.add_argument(
        "--attempts",
        type=int,
        default=None,
        help="attempts per episode (default: 50 replenish, 3 x parts empty)",
    )
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--workers", type=int, default=2)
    p.add_argument("--backend", choices=("local", "ray"), default="local")
    p.add_argument("--ray-address", default=None)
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
        "--images",
        type=Path,
        default=None,
        help="perception: folder of depth images (default ../shared/real-depth)",
    )
    p.add_argument("--pixel-size", type=float, default=0.0005)
    p.add_argument("--height-range", type=float, default=0.13)
    p.add_argument("--repeats", type=int, default=5)
    p.set_defaults(func=run_bench)

    d = sub.add_parser("demo", help="the main job: fge against emap on the empty task")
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
    if args.resume is None and args.task is None:
        raise UntwineError("give --task replenish|empty (or `untwine bench perception`)")
    return run_tasks(args)


def _bench_perception(args: argparse.Namespace) -> int:
    from untwine.bench.perception import bench_perception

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
    Console().print(table)
    return 0


def _bench_decide(args: argparse.Namespace) -> int:
    from untwine.bench.decide import bench_decisions

    policies = args.policy or ["fge", "emap", "picknet", "pd", "pdp"]
    shapes = resolve_shapes(args.shapes or "u_bolt,s_hook,c_ring")
    rows = bench_decisions(
        policies, shapes, args.episodes, args.parts or 20, args.repeats, args.seed
    )
    table = Table(
        title=f"decision time per attempt, one core ({args.parts or 20} parts, "
        f"{args.episodes} bin(s) per shape: {', '.join(shapes)})"
    )
    for col in ("policy", "median (ms)", "slowest (ms)", "decisions"):
        table.add_column(col, justify="right")
    for r in rows:
        table.add_row(r.policy, f"{r.median_ms:.0f}", f"{r.max_ms:.0f}", str(r.n))
    Console().print(table)
    return 0


def resolve_shapes(text: str) -> list[str]:
    from untwine.sim.parts import expand_parts, shape_names

    out: list[str] = []
    for item in (s.strip() for s in text.split(",")):
        if not item:
            continue
        if item in ("seen", "unseen"):
            out.extend(shape_names(item))
            continue
        expand_parts([f"{item}:1"])  # validates names and part files, clear errors
        out.append(item)
    if not out:
        raise UntwineError("--shapes is empty")
    return list(dict.fromkeys(out))


def plan(args: argparse.Namespace) -> Any:
    """The resolved configuration and episode list of a benchmark run."""
    from untwine.bench.runner import BenchRun
    from untwine.bench.tasks import EpisodeSpec, bin_seed, default_counts
    from untwine.policies import make_policy

    policies = args.policy or ["fge", "emap"]
    for name in policies:
        make_policy(name)  # unknown names fail here, listing the known ones
    shapes = resolve_shapes(args.shapes or "u_bolt,s_hook")
    n_parts, attempts = default_counts(args.task)
    n_parts = args.parts if args.parts is not None else n_parts
    if args.task == "empty":
        attempts = 3 * n_parts
    attempts = args.attempts if args.attempts is not None else attempts
    if n_parts < 1 or n_parts > 200:
        raise UntwineError(f"--parts must be in 1..200, got {n_parts}")
    if attempts < 1:
        raise UntwineError(f"--attempts must be at least 1, got {attempts}")
    if args.episodes < 1:
        raise UntwineError(f"--episodes must be at least 1, got {args.episodes}")
    pictures = str(args.report / "pictures") if args.report else None
    specs = [
        EpisodeSpec(
            policy,
            args.task,
            shape,
            ep,
            bin_seed(args.seed, shape, ep),
            n_parts,
            attempts,
            args.lift,
            pictures if ep == 0 else None,
        )
        for policy in policies
        for shape in shapes
        for ep in range(args.episodes)
    ]
    config = {
        "task": args.task,
        "policies": policies,
        "shapes": shapes,
        "lift": args.lift,
        "episodes_per_shape": args.episodes,
        "parts": n_parts,
        "attempts": attempts,
        "seed": args.seed,
        "workers": args.workers,
        "backend": args.backend,
        "report": str(args.report) if args.report else None,
        "episodes": [s.to_dict() for s in specs],
    }
    return BenchRun(config, specs)


def run_tasks(args: argparse.Namespace) -> int:
    from rich.progress import BarColumn, MofNCompleteColumn, Progress, TimeElapsedColumn

    from untwine.bench.report import rich_tables, write_report
    from untwine.bench.runner import execute, load_run
    from untwine.files import write_json_atomic

    if args.workers < 1:
        raise UntwineError(f"--workers must be at least 1, got {args.workers}")
    if args.resume is not None:
        run = load_run(args.resume)
        out = args.json_out or args.resume
    else:
        run = plan(args)
        out = args.json_out
    console = Console(stderr=True)
    todo = run.missing
    t0 = time.perf_counter()
    with Progress(
        "[progress.description]{task.description}",
        BarColumn(),
        MofNCompleteColumn(),
        TimeElapsedColumn(),
        console=console,
        transient=False,
    ) as progress:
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

        try:
            execute(run, args.workers, args.backend, args.ray_address, on_done=done)
        except KeyboardInterrupt:
            progress.stop()
            if out is not None:
                write_json_atomic(out, run.document())
                console.print(
                    f"interrupted: {len(run.episodes)} of {len(run.specs)} episodes "
                    f"kept in {out}; finish with `untwine bench --resume {out}`"
                )
            else:
                console.print("interrupted (no --json given, nothing kept)")
            return 130
    wall = time.perf_counter() - t0
    doc = run.document()
    doc["config"]["wall_s"] = wall
    if out is not None:
        write_json_atomic(out, doc)
    stdout = Console()
    task = run.config["task"]
    for t in rich_tables(doc["results"], task):
        stdout.print(t)
    stdout.print(f"{len(run.specs)} episodes in {wall:.0f} s")
    if out is not None:
        stdout.print(f"every attempt: {out}")
    if run.config.get("report"):
        path = write_report(doc, Path(run.config["report"]))
        stdout.print(f"report: {path}")
    invalid = sum(1 for e in run.episodes.values() if not e["valid"])
    if invalid:
        print(f"warning: {invalid} invalid episodes were not counted", file=sys.stderr)
    return 0


def run_demo(args: argparse.Namespace) -> int:
    """fge against emap on the empty task, two shapes, a short run."""
    ns = argparse.Namespace(
        target="tasks",
        task="empty",
        policy=["fge", "emap"],
        shapes="u_bolt,s_hook",
        lift="gripper",
        episodes=args.episodes,
        parts=args.parts,
        attempts=None,
        seed=0,
        workers=args.workers,
        backend="local",
        ray_address=None,
        json_out=args.out / "bench.json",
        report=args.out / "report",
        resume=None,
    )
    Console().print(
        f"untwine demo: fge vs emap, empty task, {args.parts} parts of u_bolt and "
        f"s_hook, {args.episodes} episode(s) each, physical gripper"
    )
    return run_tasks(ns)
