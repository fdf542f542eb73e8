"""Physical fidelity of the simulated cell, per shape.

* isolated picks: one part of each catalog shape, grasped across its rod
  (skeleton oracle grasp) and carried to the goal bin, N seeded trials;
* carry-along: in a settled bin of 20 parts, lift the part under the top FGE
  grasp (gripper, and weld as in the thesis's simulated experiment) and count
  how often others come along.

Run: MUJOCO_GL=egl python benchmarks/sim_fidelity.py [--trials 20] [--lifts 10]
"""

from __future__ import annotations

import argparse
import contextlib
import dataclasses
import os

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
    args = ap.parse_args()
    shapes = args.shapes or shape_names()
    cell = SimCell()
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


if __name__ == "__main__":
    main()
