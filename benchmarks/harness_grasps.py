"""What harness grasps hold: each candidate closed on a saved pile in the simulator, no lift.

    python benchmarks/harness_grasps.py DIR [--first 0] [--count 20] [--candidates 8]
        [--ranking harness|fge] [--depth M] [--json OUT]

``DIR`` is the ``--out`` folder of ``untwine bench --task actions`` (its ``piles/*.npz``).
For each pile the ranking orders the grasps on the restored pile's depth image:

* ``harness``: :func:`untwine.policies.harness.candidates` (snug grasps first, then those
  whose pads hold, then the rest; what the harness policies and table 4.1's bench use);
* ``fge``: FGE's own order, each grasp refined (the ``fge`` policy's grasp, before the
  pads' fallback).

For each of the first ``--candidates`` grasps the pile is restored again, the jaws come
down at the grasp (fingertips the cell's ``extra_depth`` below it, or ``--depth``),
close, and the pads' pinch ties what they hold, as the first 0.1 s of every action does.
The report counts grasps that held no harness, one, or more, for the top grasp and for all
of them (about 5 CPU s per grasp). A grasp that holds one harness can still lose it or
drag others later; this measures the grasp alone.
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import os
import sys
from collections import Counter
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")


def close_at(cell, a) -> list[int]:  # noqa: ANN001
    """Descend at action ``a``, close the jaws and tie what they pinch, as the first 0.1 s of
    ``grasp.jaw_grasp`` does; the harnesses tied."""
    from untwine.sim.primitives.grasp import descend
    from untwine.sim.primitives.motion import (
        Trace,
        Waypoint,
        engage_pinch,
        gripping,
        hold,
        pinched_parts,
        run_segment,
    )

    trace = Trace.start(cell)
    x, y, z, yaw, _, squeeze = descend(cell, a, trace)
    with gripping(cell):
        run_segment(cell, trace, Waypoint(x, y, z, yaw, squeeze, cell.cfg.gripper.close_time))
        hold(cell, trace, 0.08)
        return engage_pinch(cell, pinched_parts(cell))


def ranked(obs, k: int, how: str) -> list:  # noqa: ANN001
    """The first ``k`` grasps (as ``Action``s) of the ranking ``how`` on ``obs``."""
    from untwine.cell import Action
    from untwine.policies.harness import candidates
    from untwine.vision.fge import FGEConfig, graspability, grasps_from_maps
    from untwine.vision.grasp import GripperModel
    from untwine.vision.refine import RefineConfig, refine_grasp

    gm, refine = GripperModel(), RefineConfig()
    if how == "harness":
        return candidates(obs, k, gm, refine=refine)[2]
    hmap = obs.height_map()
    maps, scale, _ = graspability(hmap, gm, FGEConfig(), obs.roi)
    out = []
    for g in grasps_from_maps(maps, hmap, scale, gm, FGEConfig())[:k]:
        out.append(Action.from_grasp(refine_grasp(g, hmap, gm, refine), hmap, kind="a_dl"))
    return out


def main(argv: list[str] | None = None) -> int:
    from untwine.errors import UntwineError

    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("dir", type=Path)
    p.add_argument("--first", type=int, default=0)
    p.add_argument("--count", type=int, default=20)
    p.add_argument("--candidates", type=int, default=1)
    p.add_argument("--ranking", choices=("harness", "fge"), default="harness")
    p.add_argument("--depth", type=float, default=None, help="fingertips this far below (m)")
    p.add_argument("--json", type=Path, default=None)
    args = p.parse_args(argv)
    try:
        return _run(args)
    except UntwineError as exc:
        print(f"harness_grasps: {exc}", file=sys.stderr)
        return 2


def _run(args: argparse.Namespace) -> int:
    from untwine.errors import UntwineError
    from untwine.sim import SimCell
    from untwine.sim.piles import read_pile

    files = sorted((args.dir / "piles").glob("*.npz"))[args.first : args.first + args.count]
    if not files:
        raise UntwineError(f"no piles in {args.dir / 'piles'} (an untwine bench --out folder)")
    rows = []
    for f in files:
        pile = read_pile(f)
        cell = SimCell()
        try:
            cell.reset_empty(pile.parts)
            if args.depth is not None:
                gr = dataclasses.replace(cell.cfg.gripper, extra_depth=args.depth)
                cell.cfg = dataclasses.replace(cell.cfg, gripper=gr)
            cell.set_state(pile.state)
            actions = ranked(cell.observation("main"), args.candidates, args.ranking)
            for rank, a in enumerate(actions):
                cell.set_state(pile.state)
                tied = close_at(cell, a)
                rows.append({"pile": f.stem, "rank": rank, "held": tied, "width": a.width})
                print(f"{f.stem} grasp {rank + 1}: holds {tied or 'nothing'}", flush=True)
        finally:
            cell.close()
    top = Counter(min(len(r["held"]), 2) for r in rows if r["rank"] == 0)
    every = Counter(min(len(r["held"]), 2) for r in rows)
    for name, c in (("top grasp", top), ("every grasp", every)):
        n = sum(c.values())
        print(f"{name}: {n} closes, held nothing {c[0]}, one harness {c[1]}, two or more {c[2]}")
    if args.json is not None:
        given = {k: str(v) if isinstance(v, Path) else v for k, v in vars(args).items()}
        args.json.write_text(json.dumps({"args": given, "rows": rows}))
    return 0


if __name__ == "__main__":
    sys.exit(main())
