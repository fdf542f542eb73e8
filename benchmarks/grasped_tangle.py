"""Does the full state tell which action will free the grasped harness?

For each pile of a finished table 4.1 run (``untwine bench --task actions ... --out
BENCH``) whose direct lift closed the jaws on one harness, loads the saved pile and
counts, in the top view (``untwine.oracle.tangle``), how the grasped harness crosses the
others: partners it crosses, partners it is interlocked with (each passes over the other
somewhere), its crossings, and the crossings where it lies under the other. Prints the
mean of each figure over the piles where ``a_dl`` and ``a_tfs`` succeeded and failed,
and how well a threshold on one figure predicts the direct lift's outcome. What the
simulator's ground truth cannot separate, a network on the depth image will not either:
it bounds what ASPNet can learn from the same piles.

Run: MUJOCO_GL=egl python benchmarks/grasped_tangle.py BENCH
"""

from __future__ import annotations

import argparse
import os
import sys
from pathlib import Path

import numpy as np

os.environ.setdefault("MUJOCO_GL", "egl")

from untwine.oracle.tangle import pair_tangles  # noqa: E402
from untwine.sim import SimCell  # noqa: E402
from untwine.sim.piles import read_pile  # noqa: E402
from untwine.trials import read_log  # noqa: E402

FIGURES = ("partners crossed", "partners interlocked", "crossings", "crossings under")


def grasped_figures(pile_file: Path, harness: int) -> list[int]:
    """The four :data:`FIGURES` of ``harness`` in the saved pile."""
    pile = read_pile(pile_file)
    cell = SimCell()
    try:
        cell.reset_empty(pile.parts)
        pile.check_model(cell.model)
        cell.set_state(pile.state)
        pairs = [p for p in pair_tangles(cell.cable_skeletons()) if harness in (p.a, p.b)]
    finally:
        cell.close()
    under = sum(p.crossings - p.a_over if p.a == harness else p.a_over for p in pairs)
    return [
        len(pairs),
        sum(p.interlocked for p in pairs),
        sum(p.crossings for p in pairs),
        under,
    ]


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("bench", type=Path, help="a table 4.1 run's --out folder")
    args = ap.parse_args()
    logs = sorted((args.bench / "piles").glob("*.jsonl"))
    if not logs:
        print(f"error: no pile logs in {args.bench}/piles", file=sys.stderr)
        return 2
    rows = []
    for log in logs:
        recs = read_log(log) or []
        out = {r["action"]: r for r in recs[1:] if r.get("valid")}
        if "a_dl" not in out or "a_tfs" not in out or len(out["a_dl"].get("jaws") or []) != 1:
            continue
        figures = grasped_figures(log.with_suffix(".npz"), out["a_dl"]["jaws"][0])
        rows.append([out["a_dl"]["success"], out["a_tfs"]["success"], *figures])
    a = np.array(rows, dtype=np.float64)
    print(f"{len(a)} of {len(logs)} piles whose direct lift held one harness in the jaws")
    for j, name in enumerate(FIGURES, start=2):
        for k, act in ((0, "a_dl"), (1, "a_tfs")):
            won, lost = a[a[:, k] == 1, j], a[a[:, k] == 0, j]
            print(
                f"{name:22s} {act:5s} success {won.mean():6.2f} (n={len(won)}), "
                f"failure {lost.mean():6.2f} (n={len(lost)})"
            )
    base = max(a[:, 0].mean(), 1 - a[:, 0].mean())
    print(f"a_dl: always guessing its commoner outcome is right on {base:.3f}")
    for j, name in enumerate(FIGURES, start=2):  # the best threshold, in sample
        right, t, side = max(
            (float(((a[:, j] <= t) == (a[:, 0] == want)).mean()), float(t), side)
            for t in np.unique(a[:, j])
            for want, side in ((1, "<="), (0, ">"))
        )
        print(f"a_dl succeeds iff {name} {side} {t:g}: right on {right:.3f} (in sample)")
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
