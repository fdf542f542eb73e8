"""How tangled the replenish task's bins are in each cell setting.

Drops the bins of ``untwine bench --task replenish`` (30 parts of each seen shape,
the benchmark's bin seeds) with the default and the thesis's settings, and counts,
in the top view, the pairs of parts that cross and the pairs that are interlocked
(each passes over the other somewhere: ``untwine.oracle.tangle``).

Run: MUJOCO_GL=egl python benchmarks/pile_tangles.py [--bins 2] [--parts 30] [--seed 0]
"""

from __future__ import annotations

import argparse
import os
import time

os.environ.setdefault("MUJOCO_GL", "egl")

from untwine.episode import CellSettings, bin_seed, open_cell  # noqa: E402
from untwine.oracle.tangle import pile_summary  # noqa: E402
from untwine.sim.parts import shape_names  # noqa: E402


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--bins", type=int, default=2, help="bins per shape")
    ap.add_argument("--parts", type=int, default=30)
    ap.add_argument("--seed", type=int, default=0, help="the benchmark's --seed")
    args = ap.parse_args()
    t0 = time.process_time()
    for setting in (CellSettings(), CellSettings("cuboid", "thesis")):
        crossing = interlocked = bins = 0
        for shape in shape_names("seen"):
            row = []
            for ep in range(args.bins):
                cell = open_cell(
                    [f"{shape}:{args.parts}"], bin_seed(args.seed, shape, ep), settings=setting
                )
                s = pile_summary(cell.cable_skeletons())
                cell.close()
                row.append(f"{s['crossing_pairs']}/{s['interlocked_pairs']}")
                crossing += s["crossing_pairs"]
                interlocked += s["interlocked_pairs"]
                bins += 1
            print(f"{setting.collision:8s} {setting.physics:8s} {shape:12s} " + "  ".join(row))
        print(
            f"{setting.collision:8s} {setting.physics:8s} mean per bin: {crossing / bins:.1f} "
            f"crossing pairs, {interlocked / bins:.1f} interlocked pairs"
        )
    print(f"{time.process_time() - t0:.0f} s CPU")


if __name__ == "__main__":
    main()
