"""How well the wrist weighs a rigid pick: one part against several, with sensor noise.

    python benchmarks/weighing.py [--shapes seen] [--parts 20] [--attempts 30] [--seed 0]
                                  [--sigmas 0,0.02,0.05,0.1,0.2] [--repeats 20] [--plot PNG]

For each shape, one bin of ``--parts`` is emptied by ``fge_r`` with a recovery limit it
never reaches (50 part weights), so every load goes to the goal bin and is counted there,
while the hold at the top of each lift is recorded as force recovery reads it (the trace
handed to :func:`untwine.cell.needs_recovery`). Printed: the loads in part weights by how
many parts reached the goal bin, then force recovery's decision at 1.5 part weights on
the same traces with Gaussian noise of ``sigma`` N added to every wrist reading
(``--repeats`` draws each): the share of one-part loads it would put back, and of
several-part loads it would let through. The simulated sensor itself has no noise.
``--plot PNG`` draws every hold as the sensor reads it (:func:`untwine.cell.sensor_fz`), in
part weights, beside the limit.
"""

from __future__ import annotations

import argparse
import os
import sys
import time

import numpy as np

os.environ.setdefault("MUJOCO_GL", "egl")


def _holds(shape: str, parts: int, attempts: int, seed: int) -> tuple[float, list[tuple]]:
    """(one part's weight N, [(parts in the goal bin, t, F_z) per weighed lift])."""
    import untwine.sim.primitives.grasp as grasp
    from untwine.bench.tasks import part_weight
    from untwine.episode import EmptyBin, open_cell, run_attempts
    from untwine.policies.analytic import FGERecoveryPolicy

    seen: list[tuple[np.ndarray, np.ndarray]] = []
    real = grasp.needs_recovery

    def spy(t: np.ndarray, fz: np.ndarray, limit: float) -> bool:
        seen.append((np.array(t), np.array(fz)))
        return real(t, fz, limit)

    holds: list[tuple] = []

    class Hooks(EmptyBin):
        def after_attempt(self, cell, step) -> None:  # noqa: ANN001
            if seen and step.outcomes:
                holds.append((len(step.outcomes[-1].transported), *seen[-1]))
            seen.clear()

    grasp.needs_recovery = spy  # type: ignore[assignment]
    try:
        cell = open_cell([f"{shape}:{parts}"], seed)
        w = part_weight(cell)
        policy = FGERecoveryPolicy(part_weight=w, recover_weights=50.0, seed=seed)
        policy.reset(seed)
        run_attempts(cell, policy, Hooks(), f"weighing|{shape}", attempts)
    finally:
        grasp.needs_recovery = real  # type: ignore[assignment]
    return w, holds


def main(argv: list[str] | None = None) -> int:
    from untwine.cell import needs_recovery
    from untwine.policies.base import RECOVER_WEIGHTS
    from untwine.sim.parts import resolve_shapes

    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--shapes", default="seen")
    ap.add_argument("--parts", type=int, default=20)
    ap.add_argument("--attempts", type=int, default=30)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--sigmas", default="0,0.02,0.05,0.1,0.2")
    ap.add_argument("--repeats", type=int, default=20)
    ap.add_argument("--plot", default=None, metavar="PNG")
    args = ap.parse_args(argv)
    try:
        shapes = resolve_shapes(args.shapes)
        sigmas = [float(s) for s in args.sigmas.split(",")]
    except Exception as exc:  # noqa: BLE001
        print(f"weighing: {exc}", file=sys.stderr)
        return 2
    loads: list[tuple[float, int, np.ndarray, np.ndarray]] = []
    t0 = time.perf_counter()
    for shape in shapes:
        w, holds = _holds(shape, args.parts, args.attempts, args.seed)
        loads += [(w, n, t, fz) for n, t, fz in holds]
        print(f"{shape}: {len(holds)} weighed lifts, one part {w:.3f} N", flush=True)
    print(f"{len(loads)} lifts in {time.perf_counter() - t0:.0f} s\n")
    print("| parts in the goal bin | lifts | load / one part's weight (min - max) |")
    print("| --- | --- | --- |")
    for n in sorted({x[1] for x in loads}):
        r = [float(np.median(fz[len(fz) // 2 :])) / w for w, k, _, fz in loads if k == n]
        print(f"| {n} | {len(r)} | {min(r):.3f} - {max(r):.3f} |")
    rng = np.random.default_rng(args.seed)
    one = [x for x in loads if x[1] == 1]
    several = [x for x in loads if x[1] >= 2]
    print(f"\n| sensor noise (N) | one part put back (of {len(one)}) | several let through "
          f"(of {len(several)}) |")  # fmt: skip
    print("| --- | --- | --- |")

    def wrong(group: list, put_back: bool, sigma: float) -> int:
        """The group's decisions, under noise ``sigma``, that differ from ``put_back``."""
        n = 0
        for w, _, t, fz in group:
            noisy = fz + rng.normal(0, sigma, fz.shape)
            n += needs_recovery(t, noisy, RECOVER_WEIGHTS * w) != put_back
        return n

    for sigma in sigmas:
        fp = fn = 0
        for _ in range(args.repeats):
            fp += wrong(one, False, sigma)
            fn += wrong(several, True, sigma)
        n1, n2 = max(1, len(one) * args.repeats), max(1, len(several) * args.repeats)
        print(f"| {sigma:.2f} | {100 * fp / n1:.2f} % | {100 * fn / n2:.2f} % |")
    if args.plot:
        _plot(loads, args.plot)
        print(f"\nholds drawn: {args.plot}")
    return 0


def _plot(loads: list[tuple[float, int, np.ndarray, np.ndarray]], path: str) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from untwine.cell import sensor_fz
    from untwine.policies.base import RECOVER_WEIGHTS

    fig, ax = plt.subplots(figsize=(6.4, 3.6), dpi=110)
    colours = {1: "tab:green", 2: "tab:orange"}
    labelled: set[int] = set()
    for w, n, t, fz in loads:
        tt, f = sensor_fz(t, fz)
        k = min(n, 3)
        label = None if k in labelled else {0: "none", 1: "one part", 2: "two"}.get(k, "three +")
        labelled.add(k)
        ax.plot(tt - tt[0], f / w, color=colours.get(k, "tab:red"), lw=0.8, alpha=0.6, label=label)
    ax.axhline(RECOVER_WEIGHTS, color="k", ls="--", lw=1, label="limit (1.5 parts)")
    ax.set_xlabel("time in the hold (s)")
    ax.set_ylabel("wrist F_z / one part's weight")
    ax.set_title("The hold at the top of each lift, by the parts that reached the goal bin")
    ax.title.set_fontsize(9)
    ax.legend(fontsize=8, loc="upper right")
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)


if __name__ == "__main__":
    raise SystemExit(main())
