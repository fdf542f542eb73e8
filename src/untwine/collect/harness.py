"""``untwine collect --task harness``: ASPNet's trials, several actions from the same pile.

The thesis collected ASPNet's 710 samples on a real robot, one action per scene.
A simulator can restore a pile and try again, so for each saved pile this
collector takes the ``grasps`` best FGE candidates (as every harness policy
chooses them: :func:`untwine.policies.harness.candidates`, refined, at least
``spacing`` apart) and runs each action of table 4.1 from each
grasp on the restored pile (``protocol`` "all"). ``protocol`` "one" keeps the
thesis's protocol: the top grasp and one action drawn per scene, so that
algorithm 2 can be run as published.

Piles come from :mod:`untwine.trials` (generated once, saved as
``OUT/piles/NAME.npz`` in ``untwine sim --save-pile``'s format, every trial run
in a fresh cell restored from the file) and each trial is that bench's
:func:`untwine.trials.attempt` (success: exactly one harness in the goal
bin; where every harness went, modelled time, peak wrist force). A pile's
trials are logged to ``OUT/piles/NAME.jsonl`` as they finish (rewritten whole
and atomically: a kill loses at most the trial in flight); when every planned
trial is in, the pile's shard ``OUT/NAME.npz`` is written (format:
:mod:`untwine.learn.asp_data`). Running the same command again skips finished
shards and finishes cut-short piles.

``reuse`` names a table 4.1 run's folder (``untwine bench --task actions --out
BENCH``, its ``dl`` policy: the top candidate, with the same seed and harness
counts) as a cache: its saved piles are copied instead of generated, and its
attempts at the pile's grasp become this collection's trials of grasp 0 when
that grasp is the same (they are what this collector would compute: the same
restored pile, grasp and action), all of them with protocol "all" even where
``actions`` names fewer (so ``--actions a_dl,a_tfs --reuse BENCH`` gives every
action at the top grasp and two at the others). Its folder is only read.
"""

from __future__ import annotations

import dataclasses
import shutil
import time
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from untwine.errors import UntwineError
from untwine.files import atomic_write, check_folder, read_json_file, write_json_atomic
from untwine.trials import ACTIONS_LOG_FORMAT, PileRun, read_log

FORMAT = "untwine-harness-collection-1"
PLAN_KEYS = ("seed", "harnesses", "grasps", "spacing", "protocol")
"""What decides the trials of a pile: a rerun into the same folder must keep them."""


@dataclass(frozen=True)
class HarnessCollectConfig:
    out: Path
    shapes: str = "harness_74"
    piles: int = 10
    seed: int = 0
    harnesses: tuple[int, int] = (10, 15)
    grasps: int = 3
    """FGE candidates tried per pile (protocol "all")."""
    spacing: float = 0.03
    """Metres between the centres of a pile's grasps (distinct grasps, not one twice)."""
    protocol: str = "all"
    actions: tuple[str, ...] = ()
    """Actions tried (default: all seven)."""
    reuse: Path | None = None
    """A table 4.1 run's folder whose piles and top-grasp attempts are reused (or None)."""


@dataclass(frozen=True)
class TrialSpec:
    """One unit of work: one pile and its trials."""

    pile: Any
    """The :class:`untwine.trials.PileSpec` (its folder: ``OUT/piles``)."""
    out: str
    grasps: int
    spacing: float
    protocol: str
    reuse: str | None = None
    """The reused table 4.1 run's ``piles`` folder (or None)."""

    @property
    def key(self) -> str:
        return self.pile.key

    @property
    def shard_path(self) -> Path:
        return Path(self.out) / f"{self.pile.name}.npz"


def plan_harness_collection(cfg: HarnessCollectConfig) -> PileRun:
    """Check everything (one line per problem, before any work), then the piles."""
    from untwine.episode import bin_seed
    from untwine.learn.asp_data import PROTOCOLS
    from untwine.sim.harness import HarnessSpec
    from untwine.sim.parts import expand_parts, resolve_shapes
    from untwine.trials import PileSpec, parse_actions, parse_harnesses, pile_count

    if not 1 <= cfg.piles <= 100_000:
        raise UntwineError(f"--piles must be in 1..100000, got {cfg.piles}")
    if cfg.seed < 0:
        raise UntwineError(f"--seed must be a non-negative integer, got {cfg.seed}")
    if not 1 <= cfg.grasps <= 20:
        raise UntwineError(f"--grasps must be in 1..20, got {cfg.grasps}")
    if not 0.0 <= cfg.spacing <= 0.3:
        raise UntwineError(f"--spacing must be in 0..0.3 m, got {cfg.spacing}")
    if cfg.protocol not in PROTOCOLS:
        raise UntwineError(f"--protocol must be one of {', '.join(PROTOCOLS)}")
    actions = parse_actions(",".join(cfg.actions) if cfg.actions else None)
    lo, hi = parse_harnesses(f"{cfg.harnesses[0]}-{cfg.harnesses[1]}")
    shapes = resolve_shapes(cfg.shapes)
    for s in shapes:
        if not isinstance(expand_parts([f"{s}:1"])[0], HarnessSpec):
            raise UntwineError(
                f"--task harness collects wire harnesses; {s!r} is a rigid part "
                "(try --shapes harness_74)"
            )
    out = Path(cfg.out)
    check_folder(out)
    check_folder(out / "piles")
    config = {
        "format": FORMAT,
        "out": str(out),
        "shapes": shapes,
        "piles": cfg.piles,
        "seed": cfg.seed,
        "harnesses": [lo, hi],
        "grasps": cfg.grasps if cfg.protocol == "all" else 1,
        "spacing": cfg.spacing,
        "protocol": cfg.protocol,
        "actions": list(actions),
    }
    saved = out / "collection.json"
    if saved.exists():
        old = read_json_file(saved, "collection configuration")
        if not isinstance(old, dict) or old.get("format") != FORMAT:
            raise UntwineError(f"{out}: collection.json is not a harness collection's")
        for k in PLAN_KEYS:
            if old.get(k) != config[k]:
                raise UntwineError(
                    f"{out} holds a harness collection with {k} {old.get(k)!r}, not "
                    f"{config[k]!r}: choose another --out (or give the same options)"
                )
    reuse = _check_reuse(Path(cfg.reuse), config) if cfg.reuse is not None else None
    specs = []
    for shape in shapes:
        for i in range(cfg.piles):
            seed = bin_seed(cfg.seed, shape, i)
            pile = PileSpec(
                shape=shape,
                index=i,
                seed=seed,
                count=pile_count(seed, (lo, hi)),
                actions=actions,
                policy="fge",
                folder=str(out.absolute() / "piles"),
            )
            specs.append(
                TrialSpec(
                    pile,
                    str(out.absolute()),
                    config["grasps"],
                    cfg.spacing,
                    cfg.protocol,
                    reuse,
                )
            )
    col = PileRun(config, specs)
    for s in specs:
        if s.shard_path.exists():
            col.episodes[s.key] = {"key": s.key, "done": True}
    return col


def _check_reuse(folder: Path, config: dict[str, Any]) -> str:
    """The ``piles`` folder of the table 4.1 run in ``folder``, checked against this plan
    (one line for a folder that is no such run, or one with other piles or another grasp)."""
    saved = folder / "config.json"
    if not saved.is_file():
        raise UntwineError(
            f"--reuse {folder}: no config.json; give the --out folder of an "
            "`untwine bench --task actions` run"
        )
    bench = read_json_file(saved, "actions run configuration")
    if not isinstance(bench, dict) or bench.get("format") != ACTIONS_LOG_FORMAT:
        raise UntwineError(f"--reuse {folder}: config.json is not a table 4.1 run's")
    if bench.get("policy") != "dl":
        raise UntwineError(
            f"--reuse {folder}: its grasp is policy {bench.get('policy')!r}'s; only a run "
            "with the dl policy (the top candidate) is this collector's grasp 0"
        )
    for k in ("seed", "harnesses"):
        if bench.get(k) != config[k]:
            raise UntwineError(
                f"--reuse {folder}: that run has {k} {bench.get(k)!r}, this collection "
                f"{config[k]!r}: its piles are other piles"
            )
    return str(folder.absolute() / "piles")


def _copy_pile(src: Path, dst: Path) -> None:
    """The reused run's pile file, copied whole (a kill leaves no half file)."""
    try:
        with atomic_write(dst) as tmp:
            shutil.copyfile(src, tmp)
    except OSError as exc:
        raise UntwineError(f"cannot copy the pile {src} to {dst}: {exc}") from None


def reused_trials(folder: str, name: str, grasp: dict[str, Any]) -> list[dict[str, Any]]:
    """The valid attempts of the reused run's log of pile ``name``, as trials of grasp 0,
    when that run's grasp is ``grasp`` (else none: another grasp's outcomes are not ours)."""
    src = Path(folder) / f"{name}.jsonl"
    log = read_log(src)
    if log is None or log[0].get("grasp") != grasp:
        return []
    return [
        {**r, "grasp": 0, "reused": str(src)}
        for r in log[1:]
        if r["type"] == "attempt" and r.get("valid")
    ]


def planned_trials(spec: TrialSpec, n_grasps: int) -> list[tuple[int, str]]:
    """The (grasp, action) pairs of a pile: all of them, or (protocol "one") the top grasp
    with one action drawn from the pile's seed."""
    actions = list(spec.pile.actions)
    if spec.protocol == "one":
        if n_grasps == 0:
            return []
        k = int(np.random.default_rng([spec.pile.seed, 17]).integers(len(actions)))
        return [(0, actions[k])]
    return [(g, a) for g in range(n_grasps) for a in actions]


def collect_pile(spec: TrialSpec) -> dict[str, Any]:
    """Work one pile in this process: its missing trials, then its shard."""
    from untwine.episode import Ending, contained
    from untwine.learn.asp import ACTIONS
    from untwine.learn.asp_data import UNTRIED, write_shard
    from untwine.policies.harness import candidates
    from untwine.runs import preload_torch
    from untwine.trials import attempt, open_pile, write_log
    from untwine.vision.fge import FGEConfig
    from untwine.vision.grasp import GripperModel
    from untwine.vision.refine import RefineConfig

    preload_torch()
    t0, c0 = time.perf_counter(), time.process_time()
    pile = spec.pile
    ending = Ending()
    cell = None
    result: dict[str, Any] = {"key": spec.key, "done": False, "trials": 0, "successes": 0}
    with contained(ending):
        try:
            if spec.reuse is not None and not pile.pile_path.exists():
                src = Path(spec.reuse) / pile.pile_path.name
                if src.is_file():
                    _copy_pile(src, pile.pile_path)
            cell, state, facts = open_pile(pile)
            cell.set_state(state)
            hmap, grasps, actions, _ = candidates(
                cell.observation("main"),
                spec.grasps,
                GripperModel(),
                FGEConfig(),
                RefineConfig(),
                spec.spacing,
            )
            head = {
                "type": "pile",
                "shape": pile.shape,
                "index": pile.index,
                "seed": pile.seed,
                "harnesses": pile.count,
                "protocol": spec.protocol,
                "grasps": [a.to_dict() for a in actions],
                **facts,
            }
            log = read_log(pile.log_path)
            records: list[dict[str, Any]] = [head]
            if log is not None and log[0].get("grasps") == head["grasps"]:
                records += [r for r in log[1:] if r["type"] == "attempt"]
                for k in ("generate_wall_s", "generate_cpu_s", "generated"):
                    if k in log[0]:
                        head[k] = log[0][k]
            done = {(r["grasp"], r["action"]) for r in records[1:]}
            planned = planned_trials(spec, len(actions))
            if spec.reuse is not None and actions:
                new = [
                    r
                    for r in reused_trials(spec.reuse, pile.name, head["grasps"][0])
                    # protocol "all" keeps every reused action (tried already, free);
                    # "one" only the drawn one, as the thesis's protocol has it
                    if (spec.protocol == "all" or (0, r["action"]) in planned)
                    and (0, r["action"]) not in done
                ]
                records += new
                done |= {(0, r["action"]) for r in new}
                result["reused"] = len(new)
            write_log(pile.log_path, records)
            for g, kind in planned:
                if (g, kind) in done:
                    continue
                rec = attempt(cell, state, actions[g], kind, pile)
                rec["grasp"] = g
                records.append(rec)
                write_log(pile.log_path, records)
            outcome = np.full((len(actions), len(ACTIONS)), UNTRIED, np.int8)
            for r in records[1:]:
                if r.get("valid") and "success" in r:
                    outcome[r["grasp"], ACTIONS.index(r["action"])] = int(bool(r["success"]))
            poses = np.array([[a.x, a.y, a.z, a.yaw] for a in actions], np.float32).reshape(-1, 4)
            write_shard(
                spec.shard_path,
                hmap.data,
                float(hmap.pixel_size),
                np.array([[g.u, g.v] for g in grasps], np.float32).reshape(-1, 2),
                poses,
                np.array([g.score for g in grasps], np.float32),
                outcome,
                {
                    "name": pile.name,
                    "protocol": spec.protocol,
                    "shape": pile.shape,
                    "index": pile.index,
                    "seed": pile.seed,
                    "harnesses": pile.count,
                    "pile_file": pile.pile_path.name,
                    "trials": records[1:],
                    "facts": {k: v for k, v in head.items() if k not in ("type", "grasps")},
                },
            )
            result.update(
                done=True,
                trials=int((outcome >= 0).sum()),
                successes=int((outcome == 1).sum()),
                invalid=sum(not r.get("valid", False) for r in records[1:]),
            )
        finally:
            if cell is not None:
                cell.close()
    if not ending.valid:
        result["error"] = ending.error
    result["wall_s"] = time.perf_counter() - t0
    result["cpu_s"] = time.process_time() - c0
    return result


def run_harness_collection(cfg: HarnessCollectConfig, options: Any) -> int:
    """Plan, work the missing piles with progress, print the totals."""
    from rich.console import Console

    from untwine.console import progress_bar
    from untwine.runs import execute

    col = plan_harness_collection(cfg)
    write_json_atomic(col.out / "collection.json", col.config)
    options = dataclasses.replace(options, torch=False)
    console = Console(stderr=True)
    todo = col.missing
    n = len(col.specs)
    t0 = time.perf_counter()
    totals = {"trials": 0, "successes": 0, "reused": 0, "cpu_s": 0.0}
    with progress_bar(
        "{task.fields[trials]} trials", console=console, disable=not options.progress
    ) as progress:
        bar = progress.add_task("piles", total=n, completed=n - len(todo), trials=0)

        def done(result: dict[str, Any]) -> None:
            for k in totals:
                totals[k] += result.get(k, 0)
            progress.update(bar, advance=1, trials=totals["trials"])
            if result.get("error"):
                first = str(result["error"]).splitlines()[0]
                progress.console.print(f"[yellow]pile {result['key']} ended early: {first}")

        try:
            execute(col, collect_pile, options, on_done=done)
        except KeyboardInterrupt:
            progress.stop()
            console.print(
                f"interrupted: finished piles are kept in {col.out}; run the same command "
                "again to finish"
            )
            return 130
    wall = time.perf_counter() - t0
    shards = sum(s.shard_path.exists() for s in col.specs)
    run = totals["trials"] - totals["reused"]  # the reused ones cost this run nothing
    per_hour = 3600 * run / totals["cpu_s"] if totals["cpu_s"] else 0.0
    Console().print(
        f"{shards} of {n} piles collected in {col.out}; this run: {totals['trials']} trials "
        f"({totals['successes']} successes"
        + (f", {totals['reused']} reused from {cfg.reuse}" if cfg.reuse else "")
        + f"), {wall:.0f} s wall"
        + (f", {per_hour:.0f} trials per core-hour (CPU time)" if run > 0 else "")
    )
    return 0 if shards == n else 1
