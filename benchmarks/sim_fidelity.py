"""Physical fidelity of the simulated cell, per shape.

* isolated picks: one part of each catalog shape, grasped across its rod
  (skeleton oracle grasp) and carried to the goal bin, N seeded trials;
* isolated perception picks (``--perception``): one part of each catalog shape,
  grasped where a policy's perception puts the grasp (``fge`` by default, with
  the grasp refinement of ``untwine.vision.refine``; ``--no-refine``: the
  detected grasp as it is), N seeded trials; failures by kind (no grasp, jaws
  closed on nothing, dropped after the pinch, physics);
* carry-along: in a settled bin of 20 parts, lift the part under the top FGE
  grasp (gripper, and weld as in the thesis's simulated experiment) and count
  how often others come along.

Run: MUJOCO_GL=egl python benchmarks/sim_fidelity.py [--trials 20] [--lifts 10]
     MUJOCO_GL=egl python benchmarks/sim_fidelity.py --perception-only --trials 50 [--no-refine]
"""

from __future__ import annotations

import argparse
import contextlib
import dataclasses
import os
import time

os.environ.setdefault("MUJOCO_GL", "egl")

from untwine.errors import PhysicsError  # noqa: E402
from untwine.policies import make_policy  # noqa: E402
from untwine.policies.oracle import part_skeleton_grasp  # noqa: E402
from untwine.sim import SimCell  # noqa: E402
from untwine.sim.parts import shape_names  # noqa: E402


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--trials", type=int, default=20)
    ap.add_argument("--lifts", type=int, default=10)
    ap.add_argument("--shapes", nargs="*", default=None)
    ap.add_argument("--perception-only", action="store_true", help="only the perception picks")
    ap.add_argument("--policy", default="fge", help="policy whose grasp the perception picks use")
    ap.add_argument("--no-refine", action="store_true", help="perception picks without refinement")
    ap.add_argument("--seed0", type=int, default=0, help="first seed of the trials")
    args = ap.parse_args()
    shapes = args.shapes or shape_names()
    cell = SimCell()
    if args.perception_only:
        perception_picks(cell, shapes, args.policy, not args.no_refine, args.trials, args.seed0)
        return
    fge = make_policy("fge")
    print("isolated pick (oracle grasp across the rod), successes / trials:")
    for name in shapes:
        ok = 0
        for seed in range(args.trials):
            cell.reset([f"{name}:1"], seed=seed)
            with contextlib.suppress(PhysicsError):  # an invalid episode counts as a failure
                ok += cell.execute(part_skeleton_grasp(cell, 0)).transported == [0]
        print(f"  {name:12s} {ok}/{args.trials}")
    print("carry-along in a settled bin of 20 (lifts that carried others / lifts with a part):")
    for name in shapes:
        row = []
        for lift in ("weld", "gripper"):
            carried = lifted = invalid = 0
            for seed in range(args.lifts):
                cell.reset([f"{name}:20"], seed=100 + seed)
                action = fge.act(cell.observation("main", with_mask=False))
                if action is None:
                    continue
                action = dataclasses.replace(action, lift=lift)
                try:
                    out = cell.execute(action)
                except PhysicsError:
                    invalid += 1
                    continue
                n = len(out.moved)
                lifted += n >= 1
                carried += n >= 2
            extra = f", {invalid} invalid" if invalid else ""
            row.append(f"{lift} {carried}/{lifted}{extra}")
        print(f"  {name:12s} " + "   ".join(row))


def perception_picks(
    cell: SimCell, shapes: list[str], policy: str, refine: bool, trials: int, seed0: int
) -> None:
    """One isolated part per trial, picked with ``policy``'s grasp; a table of outcomes."""
    pol = make_policy(policy, refine=refine)
    what = "refined" if refine else "as detected"
    print(f"isolated pick ({policy} grasp, {what}), seeds {seed0}..{seed0 + trials - 1}:")
    print(f"  {'shape':12s} picked   no grasp  nothing pinched  dropped  invalid  cpu s")
    total = 0
    for name in shapes:
        t0 = time.process_time()
        counts = dict.fromkeys(("ok", "none", "empty", "dropped", "invalid"), 0)
        failed: list[int] = []
        for seed in range(seed0, seed0 + trials):
            cell.reset([f"{name}:1"], seed=seed)
            pol.reset(seed)
            action = pol.act(cell.observation("main"), cell if pol.needs_state else None)
            if action is None:
                counts["none"] += 1
                failed.append(seed)
                continue
            try:
                out = cell.execute(action)
            except PhysicsError:
                counts["invalid"] += 1
                failed.append(seed)
                continue
            if out.transported == [0]:
                counts["ok"] += 1
                continue
            failed.append(seed)
            counts["dropped" if out.info.get("pinched") else "empty"] += 1
        total += counts["ok"]
        print(
            f"  {name:12s} {counts['ok']:3d}/{trials:<3d}  {counts['none']:8d}  "
            f"{counts['empty']:15d}  {counts['dropped']:7d}  {counts['invalid']:7d}  "
            f"{time.process_time() - t0:5.1f}   failed seeds: {failed}",
            flush=True,
        )
    n = trials * len(shapes)
    print(f"  all          {total}/{n} ({100.0 * total / n:.1f} %)")


if __name__ == "__main__":
    main()
