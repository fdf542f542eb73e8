"""Seeded search for user-made (JSON skeleton) parts that blow the physics up.

Draws random skeletons within the limits ``PartShape`` validates (radius,
extent, density, point count, segment length), keeps those that validate,
and for each one drops a bin of them, settles it, and runs a few replenish
steps: an FGE grasp lifted by weld (as ``untwine bench --task replenish
--lift weld``), then the parts that left the main bin dropped back in. Every
``PhysicsError`` is printed with the stage it happened in and the part's
figures (smallest segment, mass, smallest principal inertia), and the parts
that failed are written as JSON files for ``untwine bench --shapes``.

Run: MUJOCO_GL=egl python benchmarks/custom_part_blowups.py [--parts 40] [--bin 12]
     [--lifts 4] [--seed 0] [--out DIR] [--collision capsule|cuboid]
     [--physics default|thesis] [--family random|thin_rod|thick_arc|tiny]
"""

from __future__ import annotations

import argparse
import dataclasses
import json
import math
import os
import time
from pathlib import Path

os.environ.setdefault("MUJOCO_GL", "egl")

import numpy as np  # noqa: E402

from untwine.errors import PhysicsError, UntwineError  # noqa: E402
from untwine.policies import make_policy  # noqa: E402
from untwine.sim import SimCell  # noqa: E402
from untwine.sim.parts import (  # noqa: E402
    MAX_DENSITY,
    MAX_RADIUS,
    MIN_DENSITY,
    MIN_RADIUS,
    PartShape,
)
from untwine.sim.world import CellConfig  # noqa: E402


def _log_uniform(rng: np.random.Generator, lo: float, hi: float) -> float:
    return float(math.exp(rng.uniform(math.log(lo), math.log(hi))))


FAMILIES = ("random", "thin_rod", "thick_arc", "tiny")


def random_part(rng: np.random.Generator, k: int, family: str = "random") -> PartShape | None:
    """A random skeleton part within the validated limits, or None if it fails validation.

    ``family``: ``random`` (walks, arcs and fine walks of any radius and density), or one
    suspect drawn on purpose: ``thin_rod`` (straight, radius under 1 mm), ``thick_arc``
    (radius 5-10 mm on 2-3 mm segments: many overlapping capsules), ``tiny`` (1-2 cm
    across, light)."""
    radius = _log_uniform(rng, MIN_RADIUS, min(MAX_RADIUS, 0.01))
    density = _log_uniform(rng, MIN_DENSITY, MAX_DENSITY)
    n = int(rng.integers(2, 40))
    if family == "thin_rod":
        radius = rng.uniform(MIN_RADIUS, 0.001)
        length = rng.uniform(0.03, 0.15)
        pts = np.array([[0.0, 0.0, 0.0], [length, 0.0, 0.0]])
        return _make(k, pts, radius, False, density)
    if family == "thick_arc":
        radius = rng.uniform(0.005, 0.01)
        r = rng.uniform(0.02, 0.04)
        span = rng.uniform(0.8, 1.6) * math.pi
        n = max(3, int(span * r / rng.uniform(0.002, 0.003)))
        a = np.linspace(0, span, n)
        pts = np.stack([r * np.cos(a), r * np.sin(a), np.zeros(n)], axis=1)
        return _make(k, pts, radius, False, density)
    if family == "tiny":
        radius = rng.uniform(MIN_RADIUS, 0.002)
        density = _log_uniform(rng, MIN_DENSITY, 2000.0)
        r = rng.uniform(0.004, 0.008)
        a = np.linspace(0, rng.uniform(1.0, 1.8) * math.pi, 12)
        pts = np.stack([r * np.cos(a), r * np.sin(a), np.zeros(12)], axis=1)
        return _make(k, pts, radius, False, density)
    kind = rng.choice(["walk", "arc", "fine"])
    if kind == "arc":
        r = rng.uniform(0.005, 0.08)
        a = np.linspace(0, rng.uniform(0.5, 1.9) * math.pi, n)
        pts = np.stack([r * np.cos(a), r * np.sin(a), np.zeros(n)], axis=1)
    else:
        # "fine": many very short segments (down to 10 um), "walk": centimetre steps
        lo, hi = (1e-5, 2e-3) if kind == "fine" else (0.002, 0.04)
        steps = np.array([_log_uniform(rng, lo, hi) for _ in range(n - 1)])
        dirs = rng.normal(size=(n - 1, 3))
        if rng.random() < 0.5:
            dirs[:, 2] = 0.0  # planar
        dirs /= np.linalg.norm(dirs, axis=1, keepdims=True) + 1e-12
        pts = np.vstack([np.zeros(3), np.cumsum(dirs * steps[:, None], axis=0)])
    closed = bool(rng.random() < 0.2 and len(pts) >= 3)
    return _make(k, pts, radius, closed, density)


def _make(k: int, pts: np.ndarray, radius: float, closed: bool, density: float) -> PartShape | None:
    try:
        return PartShape(f"rand{k}", pts, radius, closed, density, tags=frozenset({"user"}))
    except UntwineError:
        return None


class WatchedCell(SimCell):
    """A cell that remembers the fastest part motion it has seen (linear, angular and the
    surface speed of the angular one), checked where the health check looks."""

    peak: dict[str, float]

    def _check_health(self, bad_before: int) -> None:
        d, idx = self.data, self.idx
        assert d is not None and idx is not None
        for i, dof in enumerate(idx.part_dofs):
            v = float(np.abs(d.qvel[dof : dof + 3]).max())
            w = float(np.abs(d.qvel[dof + 3 : dof + 6]).max())
            p = self.peak
            p["v"] = max(p.get("v", 0.0), v)
            p["w"] = max(p.get("w", 0.0), w)
            p["w_surface"] = max(p.get("w_surface", 0.0), w * self.shapes[i].bounding_radius)
        super()._check_health(bad_before)


def figures(shape: PartShape, cell: SimCell) -> dict:
    seg = shape.segments
    lengths = np.linalg.norm(seg[:, 1] - seg[:, 0], axis=1)
    assert cell.model is not None and cell.idx is not None
    b = cell.idx.part_bodies[0]
    return {
        "radius_mm": round(1e3 * shape.radius, 3),
        "density": round(shape.density, 1),
        "segments": len(seg),
        "min_seg_mm": round(1e3 * float(lengths.min()), 4),
        "extent_cm": round(100 * shape.extent, 2),
        "mass_g": round(1e3 * float(cell.model.body_mass[b]), 5),
        "min_inertia": float(cell.model.body_inertia[b].min()),
    }


def fastest_dof(cell: SimCell) -> str:
    """Which velocity was the largest when the physics failed: linear or angular, and the
    surface speed that angular velocity gives the part (times its bounding radius)."""
    assert cell.data is not None and cell.idx is not None
    qvel = np.abs(cell.data.qvel)
    k = int(np.argmax(qvel))
    for i, dof in enumerate(cell.idx.part_dofs):
        if dof <= k < dof + 6:
            if k - dof < 3:
                return f"part {i} linear {qvel[k]:.3g} m/s"
            r = cell.shapes[i].bounding_radius
            return f"part {i} angular {qvel[k]:.3g} rad/s, surface {qvel[k] * r:.3g} m/s"
    return f"dof {k} (not a part) {qvel[k]:.3g}"


def main() -> None:
    ap = argparse.ArgumentParser()
    ap.add_argument("--parts", type=int, default=40, help="random parts to try")
    ap.add_argument("--bin", type=int, default=12, help="parts per bin")
    ap.add_argument("--lifts", type=int, default=4, help="weld-lift replenish steps per bin")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--out", type=Path, default=None, help="folder for the failing parts' JSON")
    ap.add_argument("--collision", default="capsule")
    ap.add_argument("--physics", default="default")
    ap.add_argument("--family", choices=FAMILIES, default="random")
    args = ap.parse_args()
    rng = np.random.default_rng(args.seed)
    cfg = CellConfig().with_settings(args.collision, args.physics)
    cell = WatchedCell(cfg)
    fge = make_policy("fge")
    tried = failed = 0
    t0, c0 = time.perf_counter(), time.process_time()
    k = 0
    while tried < args.parts:
        k += 1
        shape = random_part(rng, k, args.family)
        if shape is None:
            continue
        tried += 1
        seed = int(rng.integers(1 << 30))
        stage = "drop/settle"
        info: dict = {}
        cell.peak = {}
        try:
            cell.reset([(shape, args.bin)], seed=seed)
            info = figures(shape, cell)
            for _ in range(args.lifts):
                stage = "weld lift"
                action = fge.act(cell.observation("main", with_mask=False))
                if action is None:
                    break
                cell.execute(dataclasses.replace(action, lift="weld"))
                stage = "replenish"
                away = [i for i, w in enumerate(cell.part_locations()) if w != "main"]
                if away:
                    cell.return_parts(away)
            status = "ok"
        except PhysicsError as exc:
            failed += 1
            status = f"FAIL in {stage}: {exc} ({fastest_dof(cell)})"
            if args.out is not None:
                args.out.mkdir(parents=True, exist_ok=True)
                (args.out / f"{shape.name}.json").write_text(json.dumps(shape.to_dict()))
        except UntwineError as exc:
            status = f"skipped: {exc}"
        if not info and cell.model is not None and cell.shapes and cell.shapes[0] is shape:
            info = figures(shape, cell)
        peak = {k: round(v, 2) for k, v in cell.peak.items()}
        print(f"{shape.name} seed {seed}: {status} {json.dumps(info)} peak {peak}", flush=True)
    print(
        f"{failed} of {tried} parts blew up; {time.perf_counter() - t0:.0f} s wall, "
        f"{time.process_time() - c0:.0f} s CPU"
    )


if __name__ == "__main__":
    main()
