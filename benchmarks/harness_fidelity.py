"""Fidelity of the simulated wire harnesses (issue 12), measured.

    python benchmarks/harness_fidelity.py isolated [--harnesses harness_74,...] [--seeds 20]
    python benchmarks/harness_fidelity.py piles [--piles 10] [--save-dir DIR]
    python benchmarks/harness_fidelity.py actions --piles-dir DIR [--limit N]
    python benchmarks/harness_fidelity.py speed [--harnesses 15] [--piles 3] [--action a_tfs]

``isolated``: one harness alone in the bin, grasped by FGE on the depth image
(the top grasp) and picked (lift, carry, lower into the goal bin, open). Per
catalog harness: picks that ended in the goal bin out of the seeds, and the
wrist F_z held still at the top of the lift against the harness's weight
(for the lifts that held it: F_z above half the weight). Beside the strict count (a
harness is in a bin when ``HARNESS_IN_BIN`` of its vertices are inside it, up to the rim),
``over the goal``: picks that ended with that share of the vertices above the goal bin's
floor at any height (cables standing in arches above the rim count there, not in "picked").

``piles``: piles of 10-15 ``harness_74`` (the count drawn from the seed),
dropped and tumbled; the pile's top-view crossing figures; then a vertical
lift (``a_dl``: the same pick) at the top FGE grasp: how often another harness
comes along (leaves the bin with the grasped one, or the wrist reads more than
1.5 weights at the top). ``--save-dir`` keeps each pile's state (``.npy``) so
that later actions can start from the same piles.

``actions``: table 4.1 in simulation: each of the seven actions on the same
saved piles (restored before every action), at the pile's top FGE grasp;
success = exactly one harness in the goal bin. Printed beside the thesis's
successes of 80, with the mean modelled time and the Spearman rank
correlation of success with complexity.
"""

from __future__ import annotations

import argparse
import json
import os
import sys
import time
from pathlib import Path

import numpy as np

os.environ.setdefault("MUJOCO_GL", "egl")

G = 9.81


def isolated(names: list[str], seeds: int, refine: bool = True) -> list[dict]:
    from untwine.errors import PhysicsError
    from untwine.policies.registry import make_policy
    from untwine.sim.cell import HARNESS_IN_BIN, SimCell
    from untwine.sim.harness_model import vertex_positions

    cell = SimCell()
    policy = make_policy("fge", refine=refine)
    rows = []
    for name in names:
        ok, over, ratios, walls, cpus, invalid = 0, 0, [], [], [], 0
        failed: list[int] = []
        for seed in range(seeds):
            t0, c0 = time.perf_counter(), time.process_time()
            try:
                cell.reset(f"{name}:1", seed=seed)
                action = policy.act(cell.observation("main"))
                weight = cell.shapes[0].mass * G
                if action is None:
                    failed.append(seed)
                    continue
                out = cell.execute(action)
            except PhysicsError as exc:
                invalid += 1
                print(f"{name} seed {seed}: {exc}", flush=True)
                continue
            ok += out.transported == [0]
            if out.transported != [0]:
                failed.append(seed)
            over += _over_goal(cell, vertex_positions) >= HARNESS_IN_BIN
            fz = float(out.info.get("fz_lifted", float("nan")))
            if fz > 0.5 * weight:
                ratios.append(fz / weight)
            walls.append(time.perf_counter() - t0)
            cpus.append(time.process_time() - c0)
        err = np.abs(np.array(ratios) - 1.0) if ratios else np.array([np.nan])
        rows.append(
            {
                "harness": name,
                "picked": ok,
                "over_goal": over,
                "seeds": seeds,
                "invalid": invalid,
                "lifted": len(ratios),
                "fz_err_median": float(np.median(err)),
                "fz_err_max": float(err.max()),
                "within_3pct": int((err <= 0.03).sum()) if ratios else 0,
                "failed_seeds": failed,
                "wall_s_per_seed": float(np.mean(walls)) if walls else float("nan"),
                "cpu_s_per_seed": float(np.mean(cpus)) if cpus else float("nan"),
            }
        )
        r = rows[-1]
        print(
            f"{name:12s} picked {r['picked']:2d}/{seeds} (over the goal {over:2d})  "
            f"lifted {r['lifted']:2d}  "
            f"F_z/weight-1: median {r['fz_err_median'] * 100:.2f}% max "
            f"{r['fz_err_max'] * 100:.2f}% ({r['within_3pct']} within 3%)  "
            f"{r['cpu_s_per_seed']:.1f} CPU s ({r['wall_s_per_seed']:.1f} s wall) per seed, "
            f"{invalid} physics failures; not picked: seeds {failed or 'none'}",
            flush=True,
        )
    return rows


def _over_goal(cell, vertex_positions) -> float:
    """Share of harness 0's vertices above the goal bin's floor (any height)."""
    g = cell.cfg.bin("goal")
    pts = np.vstack(vertex_positions(cell.data, cell.idx.harnesses[0]))
    half = 0.5 * np.array(g.inner[:2]) + 0.005
    return float(np.mean(np.all(np.abs(pts[:, :2] - np.array(g.center)) <= half, axis=1)))


def piles(
    n: int, save_dir: Path | None, lift: bool = True, first: int = 0, refine: bool = True
) -> list[dict]:
    from untwine.oracle.tangle import pile_summary
    from untwine.policies.registry import make_policy
    from untwine.sim.cell import SimCell

    cell = SimCell()
    policy = make_policy("fge", refine=refine)
    rows = []
    for seed in range(first, first + n):
        count = int(np.random.default_rng(1000 + seed).integers(10, 16))
        t0, c0 = time.perf_counter(), time.process_time()
        cell.reset(f"harness_74:{count}", seed=seed)
        gen_s, gen_cpu = time.perf_counter() - t0, time.process_time() - c0
        if save_dir is not None:
            save_dir.mkdir(parents=True, exist_ok=True)
            np.save(save_dir / f"pile_{seed:03d}_harness_74x{count}.npy", cell.get_state())
        tangle = pile_summary(cell.cable_skeletons())
        in_main = sum(loc == "main" for loc in cell.part_locations())
        if not lift:
            rows.append(
                {
                    "seed": seed,
                    "harnesses": count,
                    "in_main": in_main,
                    "gen_s": gen_s,
                    "gen_cpu_s": gen_cpu,
                    "crossing_pairs": tangle["crossing_pairs"],
                    "interlocked_pairs": tangle["interlocked_pairs"],
                }
            )
            print(
                f"pile {seed:3d}: {count} harnesses ({in_main} in the bin), generated in "
                f"{gen_cpu:.0f} CPU s ({gen_s:.0f} s wall); {tangle['crossing_pairs']} crossing "
                f"pairs, {tangle['interlocked_pairs']} interlocked",
                flush=True,
            )
            continue
        action = policy.act(cell.observation("main"))
        t1, c1 = time.perf_counter(), time.process_time()
        out = cell.execute(action) if action is not None else None
        lift_s, lift_cpu = time.perf_counter() - t1, time.process_time() - c1
        weight = cell.shapes[0].mass * G
        moved = out.moved if out is not None else []
        fz = float(out.info.get("fz_lifted", float("nan"))) if out is not None else float("nan")
        carried = len(moved) > 1 or fz > 1.5 * weight
        row = {
            "seed": seed,
            "harnesses": count,
            "in_main": in_main,
            "gen_s": gen_s,
            "gen_cpu_s": gen_cpu,
            "lift_s": lift_s,
            "lift_cpu_s": lift_cpu,
            "held": bool(out is not None and out.info.get("fz_lifted", 0.0) > 0.5 * weight),
            "moved": moved,
            "transported": out.transported if out is not None else [],
            "fz_weights": fz / weight,
            "another_came_along": carried,
            "crossing_pairs": tangle["crossing_pairs"],
            "interlocked_pairs": tangle["interlocked_pairs"],
        }
        rows.append(row)
        print(
            f"pile {seed:3d}: {count} harnesses ({in_main} in the bin), generated in "
            f"{gen_cpu:.0f} CPU s ({gen_s:.0f} s wall); {tangle['crossing_pairs']} crossing pairs, "
            f"{tangle['interlocked_pairs']} interlocked; a_dl moved {len(moved)}, "
            f"transported {len(row['transported'])}, F_z {row['fz_weights']:.2f} weights "
            f"-> {'another came along' if carried else 'alone'} "
            f"({lift_cpu:.0f} CPU s, {lift_s:.0f} s wall)",
            flush=True,
        )
    if not lift:
        return rows
    k = sum(r["another_came_along"] for r in rows)
    print(
        f"the top grasp held a harness (F_z > half a weight) in {sum(r['held'] for r in rows)}/{n}"
    )
    clean = sum(len(r["transported"]) == 1 and not r["another_came_along"] for r in rows)
    print(
        f"a_dl on {n} piles: another harness came along in {k}/{n}; exactly one harness "
        f"in the goal bin in {clean}/{n} (thesis, real bins: direct lift fails 36-77%)"
    )
    return rows


def speed(harnesses: int, n: int, kind: str, first: int = 0, refine: bool = True) -> list[dict]:
    """CPU and wall time of generating a pile of ``harnesses`` ``harness_74`` and of one
    ``kind`` action at its top FGE grasp, per seed; where the action's time went."""
    import dataclasses

    import mujoco

    from untwine.cell import HARNESS_ACTIONS
    from untwine.errors import PhysicsError
    from untwine.oracle.tangle import pile_summary
    from untwine.policies.registry import make_policy
    from untwine.sim.cell import SimCell

    if kind not in HARNESS_ACTIONS:
        raise SystemExit(f"unknown action {kind!r}; known: {', '.join(HARNESS_ACTIONS)}")
    if harnesses < 1 or n < 1:
        raise SystemExit("--harnesses and --piles must be at least 1")
    cell = SimCell()
    policy = make_policy("fge", refine=refine)
    rows = []
    for seed in range(first, first + n):
        c0, t0 = time.process_time(), time.perf_counter()
        cell.reset(f"harness_74:{harnesses}", seed=seed)
        gen_cpu, gen_s = time.process_time() - c0, time.perf_counter() - t0
        tangle = pile_summary(cell.cable_skeletons())
        grasp = policy.act(cell.observation("main"))
        if grasp is None:
            print(f"seed {seed}: FGE found no grasp", flush=True)
            continue
        m, d = cell.model, cell.data
        assert m is not None and d is not None
        awake: list[int] = []
        cell.frame_every = 1
        cell.frame_callback = lambda c, awake=awake: awake.append(c.data.ntree_awake)
        for timer in d.timer:
            timer.duration, timer.number = 0.0, 0
        load = os.getloadavg()[0]
        c1, t1, sim0 = time.process_time(), time.perf_counter(), d.time
        try:
            out = cell.execute(dataclasses.replace(grasp, kind=kind))
        except PhysicsError as exc:
            print(f"seed {seed}: {exc}", flush=True)
            continue
        finally:
            cell.frame_callback = None
        cpu, wall = time.process_time() - c1, time.perf_counter() - t1
        step_t = d.timer[mujoco.mjtTimer.mjTIMER_STEP].duration
        solver_t = d.timer[mujoco.mjtTimer.mjTIMER_CONSTRAINT].duration
        weight = cell.shapes[0].mass * G
        fz = float(out.info.get("fz_lifted", float("nan")))
        row = {
            "seed": seed,
            "harnesses": harnesses,
            "action": kind,
            "gen_cpu_s": gen_cpu,
            "gen_s": gen_s,
            "crossing_pairs": tangle["crossing_pairs"],
            "interlocked_pairs": tangle["interlocked_pairs"],
            "cpu_s": cpu,
            "wall_s": wall,
            "sim_s": float(d.time - sim0),
            "load_avg": load,
            "awake_frac": float(np.mean(np.array(awake) > 0.1 * m.ntree)) if awake else 0.0,
            "solver_share": solver_t / step_t if step_t > 0 else float("nan"),
            "held": fz > 0.5 * weight,
            "fz_weights": fz / weight,
            "transported": out.transported,
            "moved": out.moved,
        }
        rows.append(row)
        print(
            f"seed {seed}: {harnesses} harnesses generated in {gen_cpu:.0f} CPU s ({gen_s:.0f} s "
            f"wall), {tangle['crossing_pairs']} crossing pairs, {tangle['interlocked_pairs']} "
            f"interlocked; {kind} {cpu:.0f} CPU s ({wall:.0f} s wall, load {load:.1f}) for "
            f"{row['sim_s']:.1f} simulated s, pile awake {100 * row['awake_frac']:.0f} % of the "
            f"steps, solver {100 * row['solver_share']:.0f} % of mj_step; F_z at the top "
            f"{row['fz_weights']:.2f} weights, {len(out.transported)} in the goal bin",
            flush=True,
        )
    if rows:
        cpus = [r["cpu_s"] for r in rows]
        print(
            f"{kind} on {len(rows)} piles of {harnesses}: CPU s median {np.median(cpus):.0f}, "
            f"max {max(cpus):.0f}; generation median "
            f"{np.median([r['gen_cpu_s'] for r in rows]):.0f} CPU s; the grasp held in "
            f"{sum(r['held'] for r in rows)}"
        )
    return rows


def _ranks(x: np.ndarray) -> np.ndarray:
    order = np.argsort(x, kind="stable")
    r = np.empty(len(x))
    r[order] = np.arange(len(x), dtype=float)
    for v in np.unique(x):  # ties share their mean rank
        r[x == v] = r[x == v].mean()
    return r


def spearman(a: np.ndarray, b: np.ndarray) -> float:
    ra, rb = _ranks(np.asarray(a, float)), _ranks(np.asarray(b, float))
    if ra.std() == 0 or rb.std() == 0:
        return float("nan")
    return float(np.corrcoef(ra, rb)[0, 1])


def actions(piles_dir: Path, limit: int | None, refine: bool = True) -> list[dict]:
    import dataclasses

    from untwine.cell import HARNESS_ACTIONS
    from untwine.policies.registry import make_policy
    from untwine.sim.cell import SimCell

    files = sorted(piles_dir.glob("pile_*_harness_74x*.npy"))[:limit]
    if not files:
        raise SystemExit(f"no saved piles in {piles_dir} (run the piles task with --save-dir)")
    cell = SimCell()
    policy = make_policy("fge", refine=refine)
    wins = {k: 0 for k in HARNESS_ACTIONS}
    times: dict[str, list[float]] = {k: [] for k in HARNESS_ACTIONS}
    rows = []
    for f in files:
        count = int(f.stem.rsplit("x", 1)[1])
        cell.reset_empty([f"harness_74:{count}"])
        state = np.load(f)
        cell.set_state(state)
        grasp = policy.act(cell.observation("main"))
        if grasp is None:
            continue
        for kind in HARNESS_ACTIONS:
            cell.set_state(state)
            t0 = time.perf_counter()
            out = cell.execute(dataclasses.replace(grasp, kind=kind))
            in_goal = sum(v == "goal" for v in out.destinations.values())
            ok = in_goal == 1
            wins[kind] += ok
            times[kind].append(out.duration_s)
            rows.append(
                {
                    "pile": f.name,
                    "action": kind,
                    "success": ok,
                    "in_goal": in_goal,
                    "moved": out.moved,
                    "modelled_s": out.duration_s,
                    "wall_s": time.perf_counter() - t0,
                }
            )
            print(
                f"{f.name} {kind:6s} goal {in_goal} moved {len(out.moved)} "
                f"({out.duration_s:.1f} s modelled, {rows[-1]['wall_s']:.0f} s wall)",
                flush=True,
            )
    n = len(files)
    print(f"\n{'action':7s} {'success':>14s} {'(thesis)':>9s} {'modelled s':>11s} (thesis s)")
    for kind, spec in HARNESS_ACTIONS.items():
        t = float(np.mean(times[kind])) if times[kind] else float("nan")
        print(
            f"{kind:7s} {wins[kind]:5d}/{n:<3d} {100 * wins[kind] / n:4.0f}% "
            f"({spec.thesis_success}/80) {t:11.1f} ({spec.thesis_time})"
        )
    rho = spearman(
        np.array([s.complexity for s in HARNESS_ACTIONS.values()]),
        np.array([wins[k] for k in HARNESS_ACTIONS]),
    )
    print(f"Spearman rank correlation of success with complexity: {rho:.2f} (target >= 0.8)")
    return rows


def main(argv: list[str] | None = None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    sub = ap.add_subparsers(dest="what", required=True)
    a = sub.add_parser("isolated")
    a.add_argument("--harnesses", default="harness_74,harness_120,harness_45,harness_115")
    a.add_argument("--seeds", type=int, default=20)
    b = sub.add_parser("piles")
    b.add_argument("--piles", type=int, default=10)
    b.add_argument("--save-dir", type=Path, default=None)
    b.add_argument("--first", type=int, default=0, help="first seed")
    b.add_argument("--no-lift", action="store_true", help="generate and measure piles only")
    c = sub.add_parser("actions")
    c.add_argument("--piles-dir", type=Path, required=True)
    c.add_argument("--limit", type=int, default=None)
    e = sub.add_parser("speed")
    e.add_argument("--harnesses", type=int, default=15)
    e.add_argument("--piles", type=int, default=3)
    e.add_argument("--action", default="a_tfs")
    e.add_argument("--first", type=int, default=0, help="first seed")
    ap.add_argument("--json", type=Path, default=None, help="write the rows here")
    ap.add_argument("--no-refine", action="store_true", help="FGE's grasp as detected")
    args = ap.parse_args(argv)
    if args.what == "isolated":
        rows = isolated([s for s in args.harnesses.split(",") if s], args.seeds, not args.no_refine)
    elif args.what == "piles":
        rows = piles(args.piles, args.save_dir, not args.no_lift, args.first, not args.no_refine)
    elif args.what == "speed":
        rows = speed(args.harnesses, args.piles, args.action, args.first, not args.no_refine)
    else:
        rows = actions(args.piles_dir, args.limit, not args.no_refine)
    if args.json is not None:
        args.json.write_text(json.dumps(rows, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
