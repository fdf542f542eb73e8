"""``untwine collect`` (Algorithm 1 data collection) and ``untwine data check|show``."""

from __future__ import annotations

import argparse
import time
from pathlib import Path
from typing import Any

from rich.console import Console
from rich.table import Table

from untwine.console import table_console
from untwine.episode import CellSettings, add_cell_arguments
from untwine.errors import UntwineError
from untwine.runs import RunOptions, add_run_arguments


def register(sub: argparse._SubParsersAction) -> None:
    c = sub.add_parser(
        "collect",
        help="collect PickNet/PullNet data with the full-state supervisor (Algorithm 1), "
        "or ASPNet's harness trials (--task harness)",
        description="Drop parts, let the algorithmic supervisor pick and pull, and label "
        "every attempt that takes parts out (thesis 3.4). One shard per episode; "
        "interrupt at any time and finish with --resume. --task harness: for each saved "
        "harness pile, try every action of table 4.1 from several FGE grasps on the "
        "restored pile (ASPNet's data, thesis 4.3); the same command again finishes it.",
    )
    c.add_argument(
        "--task",
        choices=("parts", "harness"),
        default="parts",
        help="parts: PickNet/PullNet samples (default); harness: ASPNet trials",
    )
    c.add_argument(
        "--shapes",
        default=None,
        help="comma-separated shapes or part files, or 'seen' (the training shapes, default; "
        "--task harness: harness_74)",
    )
    c.add_argument("--parts", type=int, default=None, help="parts per drop (default 10)")
    c.add_argument("--episodes", type=int, default=None, help="drops per shape (default 1)")
    c.add_argument("--out", type=Path, required=True, metavar="DIR")
    add_run_arguments(c)
    c.add_argument("--resume", action="store_true", help="finish the dataset in --out")
    c.add_argument("--size", type=int, default=None, help="sample side in pixels (default 256)")
    c.add_argument("--lift", choices=("gripper", "weld"), default=None)
    c.add_argument(
        "--max-attempts",
        type=int,
        default=None,
        help="attempts per drop at most (default 3 x parts)",
    )
    c.add_argument(
        "--supervisor",
        choices=("oracle", "oracle_pull"),
        default=None,
        help="oracle: the thesis's rules; oracle_pull: pull whenever every part is "
        "tangled (many more PullNet samples)",
    )
    add_cell_arguments(c)
    h = c.add_argument_group("--task harness (ASPNet's trials)")
    h.add_argument("--piles", type=int, default=None, help="piles per shape (default 10)")
    h.add_argument(
        "--harnesses", default=None, help="harnesses per pile: N or MIN-MAX (default 10-15)"
    )
    h.add_argument("--grasps", type=int, default=None, help="FGE grasps per pile (default 3)")
    h.add_argument(
        "--spacing", type=float, default=None, help="metres between grasps (default 0.03)"
    )
    h.add_argument(
        "--protocol",
        choices=("all", "one"),
        default=None,
        help="all: every action from every grasp (default); one: the top grasp and one "
        "action drawn per pile, as the thesis collected",
    )
    h.add_argument("--actions", default=None, help="comma-separated actions (default all)")
    h.add_argument(
        "--reuse",
        type=Path,
        default=None,
        metavar="BENCH",
        help="the --out folder of an `untwine bench --task actions` run with the same --seed "
        "and --harnesses: its piles are copied and its attempts at the top grasp are this "
        "collection's trials of grasp 0, every action it ran (only read)",
    )
    c.set_defaults(func=run_collect)

    d = sub.add_parser("data", help="verify or draw a collected dataset")
    dsub = d.add_subparsers(dest="data_command", metavar="ACTION", required=True)
    ck = dsub.add_parser("check", help="verify every shard and the manifest, report counts")
    ck.add_argument("dir", type=Path)
    ck.set_defaults(func=run_check)
    sh = dsub.add_parser("show", help="draw one sample with its labels")
    sh.add_argument("dir", type=Path)
    sh.add_argument("--index", type=int, default=0)
    sh.add_argument(
        "--kind",
        choices=("any", "pick", "pull"),
        default="any",
        help="count only samples of this kind",
    )
    sh.add_argument("--out", type=Path, default=None, metavar="PNG")
    sh.set_defaults(func=run_show)


PARTS_ONLY = ("parts", "episodes", "size", "lift", "max_attempts", "supervisor")
HARNESS_ONLY = ("piles", "harnesses", "grasps", "spacing", "protocol", "actions", "reuse")


def run_collect_harness(args: argparse.Namespace) -> int:
    from untwine.collect.harness import HarnessCollectConfig, run_harness_collection
    from untwine.trials import parse_actions, parse_harnesses

    if args.resume:
        raise UntwineError(
            "--task harness resumes by itself: run the same command again (no --resume)"
        )
    if args.collision != "capsule" or args.physics != "default":
        raise UntwineError("--collision and --physics are for rigid parts (not --task harness)")
    base = HarnessCollectConfig(out=args.out)
    cfg = HarnessCollectConfig(
        out=args.out,
        shapes=args.shapes or base.shapes,
        piles=args.piles if args.piles is not None else base.piles,
        seed=args.seed,
        harnesses=parse_harnesses(args.harnesses),
        grasps=args.grasps if args.grasps is not None else base.grasps,
        spacing=args.spacing if args.spacing is not None else base.spacing,
        protocol=args.protocol or base.protocol,
        actions=parse_actions(args.actions),
        reuse=args.reuse,
    )
    return run_harness_collection(cfg, RunOptions.from_args(args))


def _progress_run(col: Any, options: RunOptions) -> int:
    from untwine.collect.episode import collect_episode
    from untwine.console import progress_bar
    from untwine.runs import execute

    console = Console(stderr=True)
    todo = col.missing
    with progress_bar(
        "{task.fields[samples]} samples", console=console, disable=not options.progress
    ) as progress:
        bar = progress.add_task(
            "episodes",
            total=len(col.specs),
            completed=len(col.specs) - len(todo),
            samples=col.totals()["samples"],
        )

        def done(result: dict) -> None:
            col.accept(result)  # no shard (it could not be written): not finished
            col.write_manifest()
            progress.update(bar, advance=1, samples=col.totals()["samples"])
            if result.get("error"):
                first = result["error"].splitlines()[0]
                progress.console.print(f"[yellow]episode {result['key']} ended early: {first}")

        try:
            execute(col, collect_episode, options, on_done=done)
        except KeyboardInterrupt:
            progress.stop()
            col.write_manifest()
            console.print(
                f"interrupted: {len(col.episodes)} of {len(col.specs)} episodes kept in "
                f"{col.out}; finish with `untwine collect --out {col.out} --resume`"
            )
            return 130
    return 0


def run_collect(args: argparse.Namespace) -> int:
    from untwine.collect.dataset import open_collection, plan_collection, remove_temporaries
    from untwine.files import check_folder
    from untwine.learn.samples import MANIFEST, shard_files
    from untwine.sim.parts import resolve_shapes

    task_only = PARTS_ONLY if args.task == "harness" else HARNESS_ONLY
    wrong = [k for k in task_only if getattr(args, k) is not None]
    if wrong:
        raise UntwineError(f"--{wrong[0].replace('_', '-')} does not apply to --task {args.task}")
    if args.task == "harness":
        return run_collect_harness(args)
    args.shapes = args.shapes or "seen"
    args.parts = 10 if args.parts is None else args.parts
    args.episodes = 1 if args.episodes is None else args.episodes
    args.size = 256 if args.size is None else args.size
    args.lift = args.lift or "gripper"
    args.supervisor = args.supervisor or "oracle"
    options = RunOptions.from_args(args)
    out: Path = args.out
    check_folder(out)

    def new_plan() -> Any:
        if args.seed < 0:
            raise UntwineError(f"--seed must be a non-negative integer, got {args.seed}")
        return plan_collection(
            out,
            resolve_shapes(args.shapes),
            args.parts,
            args.episodes,
            args.seed,
            args.size,
            args.lift,
            args.max_attempts,
            supervisor=args.supervisor,
            settings=CellSettings.from_args(args),
        )

    if args.resume:
        if not out.is_dir():
            raise UntwineError(f"{out}: no such dataset folder to resume")
        col, notes = open_collection(out, replan=new_plan)
        err = Console(stderr=True)
        for note in notes:
            err.print(f"note: {note}")
        removed = remove_temporaries(out)
        if removed:
            err.print(f"removed {removed} temporary file(s) of interrupted writes")
    else:
        if (out / MANIFEST).exists():
            raise UntwineError(f"{out} already holds a dataset: add --resume or choose a new --out")
        if shard_files(out):
            raise UntwineError(
                f"{out} holds shards but no {MANIFEST}: --resume with the first run's "
                "settings rebuilds it, or choose a new --out"
            )
        col = new_plan()
        out.mkdir(parents=True, exist_ok=True)
    col.config["workers"] = options.workers
    col.config["backend"] = options.backend
    col.write_manifest()
    t0 = time.perf_counter()
    rc = _progress_run(col, options)
    if rc:
        return rc
    wall = time.perf_counter() - t0
    _print_counts(col.totals()["per_shape"], f"collected in {out}")
    worker_s = sum(float(e.get("wall_s") or 0.0) for e in col.episodes.values())
    n = col.totals()["samples"]
    if worker_s > 0:
        Console().print(
            f"{n} samples, {len(col.episodes)} episodes; this run {wall:.0f} s wall; "
            f"{3600 * n / worker_s:.0f} samples per core-hour (episode time)"
        )
    return 0


def _print_counts(per_shape: dict[str, dict[str, int]], title: str) -> None:
    table = Table(title=title)
    for col in ("shape", "PickMap", "SepMap", "PullNet", "samples"):
        table.add_column(col, justify="right")
    tot = {"pick": 0, "sep": 0, "pull": 0}
    for shape, c in per_shape.items():
        table.add_row(shape, str(c["pick"]), str(c["sep"]), str(c["pull"]), str(sum(c.values())))
        for k in tot:
            tot[k] += c[k]
    table.add_row(
        "all", str(tot["pick"]), str(tot["sep"]), str(tot["pull"]), str(sum(tot.values()))
    )
    table_console().print(table)


def run_check(args: argparse.Namespace) -> int:
    from untwine.collect.dataset import check_dataset

    rep = check_dataset(args.dir)
    _print_counts(rep.per_shape, f"{args.dir}: {rep.shards} of {rep.planned} episodes")
    console = Console()
    for n in rep.notes:
        console.print(f"note: {n}")
    for p in rep.problems:
        console.print(f"[red]problem: {p}")
    if rep.ok:
        console.print("ok: every shard and the manifest agree")
        return 0
    return 1


def run_show(args: argparse.Namespace) -> int:
    from untwine.collect.dataset import draw_sample, load_sample, sample_index
    from untwine.files import check_destination

    if not args.dir.is_dir():
        raise UntwineError(f"{args.dir}: no such dataset folder")
    out = args.out or (args.dir / f"sample-{args.index}.png")
    if out.is_dir():
        out = out / f"sample-{args.index}.png"
    check_destination(out)
    items = sample_index(args.dir)
    if args.kind != "any":
        items = [it for it in items if it[1] == args.kind]
    if not items:
        raise UntwineError(
            f"{args.dir}: no samples{'' if args.kind == 'any' else ' of ' + args.kind}"
        )
    if not 0 <= args.index < len(items):
        raise UntwineError(f"--index must be in 0..{len(items) - 1}, got {args.index}")
    path, kind, i = items[args.index]
    sample = load_sample(path, kind, i)
    draw_sample(sample, out)
    Console().print(
        f"{sample['label']} sample from {path.name} (attempt {sample['attempt']}): {out}"
    )
    return 0
