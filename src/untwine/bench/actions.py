"""``untwine bench --task actions``: thesis table 4.1 (the seven post-grasp actions) in simulation.

For each pile index of each harness shape:

1. the pile is generated once (``cell.reset``: dropped and tumbled, seeded by
   the run's seed, the shape and the index; the harness count drawn from the
   same seed, 10-15 by default as in the thesis) and its simulator state saved
   as ``OUT/piles/NAME.npz`` (the format of ``untwine sim --save-pile``, so
   ``untwine sim --load-pile`` opens it). A rerun loads the saved pile instead
   of generating it again: every action of every run starts from the same pile;
2. the pile is restored and the policy (``dl``: the top harness grasp on the depth
   image, :func:`untwine.policies.harness.candidates`; ``fge`` until the fourteenth
   session) chooses one grasp;
3. each action (``a_dl`` ... ``a_tfs``) runs at that grasp on the restored pile;
   success is exactly one harness in the goal bin.

One pile (all its actions) is one unit of work of :func:`untwine.runs.execute`,
so workers parallelise piles. Each pile's results go to ``OUT/piles/NAME.jsonl``
(one JSON line per record: the pile's header, then one line per action as it
finishes), rewritten whole through :func:`untwine.files.atomic_write` after
every action: a kill loses at most the action in flight and never leaves a
half-written line. A pile is finished when its log holds every planned action
(or says why none could run); a rerun runs only what is missing, so adding
``--actions`` or ``--piles`` later reuses the finished work.
"""

from __future__ import annotations

import dataclasses
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from untwine.cell import HARNESS_ACTIONS, Action
from untwine.errors import UntwineError
from untwine.files import check_folder, read_json_file, write_json_atomic
from untwine.trials import (
    ACTIONS_LOG_FORMAT,
    DEFAULT_HARNESSES,
    PileRun,
    PileSpec,
    attempt,
    open_pile,
    parse_actions,
    parse_harnesses,
    pile_count,
    read_log,
    write_log,
)

TASK = "actions"
"""The ``--task`` name, also written in the run's ``config.json``."""
PILE_KEYS = ("seed", "harnesses", "policy")
"""The configuration that decides what a pile and its grasp are: a rerun into the same
folder must keep it (more piles, shapes or actions are fine)."""


@dataclass(frozen=True)
class ActionsConfig:
    """What an actions run computes (``untwine bench --task actions``)."""

    out: Path
    shapes: str = "harness_74"
    piles: int = 80
    seed: int = 0
    actions: tuple[str, ...] = tuple(HARNESS_ACTIONS)
    policy: str = "dl"
    harnesses: tuple[int, int] = DEFAULT_HARNESSES
    frames: int = 1
    """Piles (the first ones of each shape) that get a picture strip of every action."""


# ------------------------------------------------------------------ the plan
def plan_actions(cfg: ActionsConfig, workers: int = 1, backend: str = "local") -> PileRun:
    """Check everything, then the piles of the run; finished piles are read from ``cfg.out``.

    Fails with one line (before any work) on a rigid shape, an unknown policy or action,
    bad counts, or an ``out`` folder that holds a run with another seed, pile size or policy.
    """
    from untwine.episode import bin_seed
    from untwine.policies import make_policy
    from untwine.sim.harness import HarnessSpec
    from untwine.sim.parts import expand_parts, resolve_shapes

    if not 1 <= cfg.piles <= 10_000:
        raise UntwineError(f"--piles must be in 1..10000, got {cfg.piles}")
    if cfg.seed < 0:
        raise UntwineError(f"--seed must be a non-negative integer, got {cfg.seed}")
    if cfg.frames < 0:
        raise UntwineError(f"--frames must be 0 or more, got {cfg.frames}")
    actions = parse_actions(",".join(cfg.actions))
    lo, hi = parse_harnesses(f"{cfg.harnesses[0]}-{cfg.harnesses[1]}")
    shapes = resolve_shapes(cfg.shapes)
    for s in shapes:
        if not isinstance(expand_parts([f"{s}:1"])[0], HarnessSpec):
            raise UntwineError(
                f"--task actions works on wire harnesses; {s!r} is a rigid part "
                "(try --shapes harness_74)"
            )
    make_policy(cfg.policy)  # unknown names and missing weights fail here
    out = Path(cfg.out)
    check_folder(out)
    check_folder(out / "piles")
    check_folder(out / "report")
    config = {
        "task": TASK,
        "format": ACTIONS_LOG_FORMAT,
        "out": str(out),
        "shapes": shapes,
        "piles": cfg.piles,
        "seed": cfg.seed,
        "harnesses": [lo, hi],
        "actions": list(actions),
        "policy": cfg.policy,
        "frames": cfg.frames,
        "workers": workers,
        "backend": backend,
    }
    saved = out / "config.json"
    if saved.exists():
        old = read_json_file(saved, "run configuration")
        if not isinstance(old, dict) or old.get("format") != ACTIONS_LOG_FORMAT:
            raise UntwineError(f"{out}: config.json is not an actions run's; choose another --out")
        for k in PILE_KEYS:
            if old.get(k) != config[k]:
                raise UntwineError(
                    f"{out} holds an actions run with {k} {old.get(k)!r}, not {config[k]!r}: "
                    "choose another --out (or give the same options to finish that run)"
                )
    specs = []
    for shape in shapes:
        for i in range(cfg.piles):
            seed = bin_seed(cfg.seed, shape, i)
            specs.append(
                PileSpec(
                    shape=shape,
                    index=i,
                    seed=seed,
                    count=pile_count(seed, (lo, hi)),
                    actions=actions,
                    policy=cfg.policy,
                    folder=str(out.absolute() / "piles"),  # workers may run elsewhere (Ray)
                    frames=str(out.absolute() / "report" / "frames") if i < cfg.frames else None,
                )
            )
    run = PileRun(config, specs)
    for s in specs:
        log = read_log(s.log_path)
        if log is not None and finished(log, s):
            run.episodes[s.key] = summary(s, log)
    return run


# ------------------------------------------------------------------ pile logs
def _attempts(log: list[dict[str, Any]]) -> dict[str, dict[str, Any]]:
    return {r["action"]: r for r in log if r["type"] == "attempt"}


def finished(log: list[dict[str, Any]], spec: PileSpec) -> bool:
    """Every planned action is in the log, or the header says none can run."""
    head = log[0]
    if head.get("error") or head.get("grasp") is None:
        return bool(head.get("final"))
    return set(spec.actions) <= set(_attempts(log))


def summary(spec: PileSpec, log: list[dict[str, Any]]) -> dict[str, Any]:
    """A finished pile as the run keeps it: its header and its planned attempts."""
    head = log[0]
    got = _attempts(log)
    return {
        "key": spec.key,
        "pile": {k: v for k, v in head.items() if k != "type"},
        "attempts": [got[a] for a in spec.actions if a in got],
    }


def grasp_action(cell: Any, state: np.ndarray, spec: PileSpec) -> Action | None:
    """The policy's action on the restored pile (always restored first, so a generated
    pile and a loaded one give the same grasp)."""
    from untwine.policies import make_policy

    cell.set_state(state)
    policy = make_policy(spec.policy, seed=spec.seed)
    policy.reset(spec.seed)
    return policy.act(cell.observation("main"), cell if policy.needs_state else None)


# ------------------------------------------------------------------ the work
def run_pile(spec: PileSpec) -> dict[str, Any]:
    """Work one pile in this process (every planned action missing from its log)."""
    from untwine.episode import Ending, contained
    from untwine.runs import preload_torch

    preload_torch()
    t0, c0 = time.perf_counter(), time.process_time()
    log = read_log(spec.log_path)
    ending = Ending()
    cell = None
    head: dict[str, Any] = {
        "type": "pile",
        "shape": spec.shape,
        "index": spec.index,
        "seed": spec.seed,
        "harnesses": spec.count,
        "policy": spec.policy,
        "error": None,
    }
    records: list[dict[str, Any]] = [head]
    with contained(ending):
        try:
            cell, state, facts = open_pile(spec)
            head.update(facts)
            head.update(_tangle(cell))
            t1 = time.perf_counter()
            action = grasp_action(cell, state, spec)
            head["decide_s"] = time.perf_counter() - t1
            head["grasp"] = None if action is None else action.to_dict()
            if log is not None and log[0].get("grasp") == head["grasp"]:
                records += [r for r in log[1:] if r["action"] in spec.actions]
                for k in ("generate_wall_s", "generate_cpu_s"):  # the first run's figures
                    if k in log[0]:
                        head[k] = log[0][k]
            if action is None:
                head["final"] = True
            write_log(spec.log_path, records)
            done = set(_attempts(records))
            for kind in spec.actions:
                if kind in done:
                    continue
                records.append(attempt(cell, state, action, kind, spec))
                write_log(spec.log_path, records)
        finally:
            if cell is not None:
                cell.close()
    if not ending.valid:
        head["error"], head["final"] = ending.error, True
        write_log(spec.log_path, records)
    result = summary(spec, records)
    result["wall_s"] = time.perf_counter() - t0
    result["cpu_s"] = time.process_time() - c0
    return result


def _tangle(cell: Any) -> dict[str, Any]:
    from untwine.oracle.tangle import pile_summary

    t = pile_summary(cell.cable_skeletons())
    locations = cell.part_locations()
    return {
        "crossing_pairs": int(t["crossing_pairs"]),
        "interlocked_pairs": int(t["interlocked_pairs"]),
        "in_main": sum(loc == "main" for loc in locations),
    }


def save_config(run: PileRun) -> None:
    write_json_atomic(run.out / "config.json", run.config)


# ------------------------------------------------------------------ the command
def run_actions(cfg: ActionsConfig, options: Any) -> int:
    """Plan, run the missing piles (printing each as it finishes), write the report."""
    from rich.console import Console

    from untwine.bench.actions_report import rich_table, table_4_1, write_report
    from untwine.console import progress_bar, table_console
    from untwine.policies.registry import needs_torch
    from untwine.runs import execute

    run = plan_actions(cfg, options.workers, options.backend)
    save_config(run)
    options = dataclasses.replace(options, torch=needs_torch(cfg.policy))
    console = Console(stderr=True)
    todo = run.missing
    n = len(run.specs)
    if todo:
        console.print(
            f"actions: {len(todo)} of {n} piles to work ({n - len(todo)} finished in "
            f"{run.out}), actions {', '.join(run.config['actions'])}"
        )
    t0 = time.perf_counter()
    with progress_bar(console=console, disable=not options.progress) as progress:
        bar = progress.add_task("piles", total=n, completed=n - len(todo))

        def done(result: dict[str, Any]) -> None:
            progress.advance(bar)
            progress.console.print(pile_line(result))

        try:
            execute(run, run_pile, options, on_done=done)
        except KeyboardInterrupt:
            progress.stop()
            console.print(
                f"interrupted: {len(run.episodes)} of {n} piles finished, kept in "
                f"{run.out}/piles; run the same command again to finish"
            )
            return 130
    if todo:
        console.print(f"{len(todo)} piles in {time.perf_counter() - t0:.0f} s wall")
    by_shape = {
        shape: table_4_1(
            [run.episodes[s.key] for s in run.specs if s.shape == shape], run.config["actions"]
        )
        for shape in run.config["shapes"]
    }
    stdout = table_console()
    for shape, figures in by_shape.items():
        stdout.print(rich_table(figures, shape, stdout.width))
    path = write_report(by_shape, run.config, run.out / "report")
    stdout.print(f"report: {path}")
    invalid = sum(f["invalid_piles"] for f in by_shape.values())
    if invalid:
        console.print(f"warning: {invalid} piles were invalid (see the report)")
    return 0


def pile_line(result: dict[str, Any]) -> str:
    """One line of progress: the pile and what each action did."""
    head = result["pile"]
    name = f"{Path(head['shape']).stem} pile {head['index']} ({head['harnesses']} harnesses)"
    if head.get("error"):
        return f"[yellow]{name} invalid: {head['error'].splitlines()[0]}"
    if head.get("grasp") is None:
        return f"[yellow]{name}: the policy found no grasp"
    marks = []
    for a in result["attempts"]:
        if not a["valid"]:
            marks.append(f"{a['action']} invalid")
        else:
            marks.append(f"{a['action']} {len(a['goal'])}{'*' if a['success'] else ''}")
    wall = result.get("wall_s")
    tail = f" ({wall:.0f} s wall, {result.get('cpu_s', 0.0):.0f} s CPU)" if wall else ""
    return f"{name}: in the goal bin " + ", ".join(marks) + tail
