"""How bouncy a contact is: the restitution a dropped part shows, per contact solref.

MuJoCo has no coefficient of restitution; a contact is a damped spring whose
``solref`` (time constant, damping ratio) sets how much of the impact speed
comes back. ``untwine.sim.bounce.drop_restitution`` drops one part, lying
flat, onto the main bin's floor from ``--height`` and measures the speed just
after the first impact over the speed just before it. With the part's and the bin's
solref equal, the contact gets exactly that solref (MuJoCo mixes the two
geoms' values); so the sweep gives restitution as a function of the damping
ratio, from which ``world.THESIS_DAMPRATIO`` is read. ``--check`` measures
the cell's own settings instead (default and thesis physics, both collision
models).

Run: MUJOCO_GL=egl python benchmarks/bounce.py [--shape u_bolt] [--height 0.10]
     [--timeconst 0.005 0.01 0.02 0.03] [--dampratio 0.1 0.2 ...] [--check]
"""

from __future__ import annotations

import argparse
import dataclasses
import os

os.environ.setdefault("MUJOCO_GL", "egl")

from untwine.sim.bounce import drop_restitution  # noqa: E402
from untwine.sim.world import CellConfig, PhysicsSpec  # noqa: E402


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--shape", default="u_bolt")
    ap.add_argument("--height", type=float, default=0.10)
    ap.add_argument("--timeconst", type=float, nargs="*", default=[0.005, 0.01, 0.02, 0.03])
    ap.add_argument(
        "--dampratio", type=float, nargs="*", default=[0.1, 0.2, 0.3, 0.4, 0.5, 0.6, 0.8, 1.0]
    )
    ap.add_argument("--collision", nargs="*", default=["capsule", "cuboid"])
    ap.add_argument("--check", action="store_true", help="the cell's presets instead")
    args = ap.parse_args()
    if args.check:
        for collision in args.collision:
            for physics in ("default", "thesis"):
                cfg = CellConfig().with_settings(collision, physics)
                e = drop_restitution(cfg, args.shape, args.height)
                print(f"{collision:8s} {physics:8s} part on bin floor: restitution {e:.3f}")
        return
    print("restitution of a flat drop, part and bin with the same contact solref")
    print("collision timeconst " + " ".join(f"z={z:<5g}" for z in args.dampratio))
    for collision in args.collision:
        for tc in args.timeconst:
            row = []
            for z in args.dampratio:
                ph = PhysicsSpec(part_density=1000.0, solref=(tc, z), bin_solref=(tc, z))
                cfg = dataclasses.replace(CellConfig(), physics=ph, collision=collision)
                row.append(drop_restitution(cfg, args.shape, args.height))
            print(f"{collision:9s} {tc:<9g} " + " ".join(f"{e:7.3f}" for e in row))


if __name__ == "__main__":
    main()
