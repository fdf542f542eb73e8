"""Shared test fixtures: paths to the real depth images kept outside the project."""

from __future__ import annotations

import math
import os
from pathlib import Path
from typing import Any

import numpy as np
import pytest

os.environ.setdefault("MUJOCO_GL", "egl")

# torchvision before any MuJoCo render in this process (see untwine.runs.preload_torch)
from untwine.runs import preload_torch  # noqa: E402

preload_torch()


def across_trunk(
    cell: Any, k: int | None = None, kind: str = "a_dl", tip_below: float = 0.011
) -> Any:
    """A jaw grasp across harness 0's trunk at vertex ``k`` (its middle when None): the jaws
    close across the cable, 3 cm open, the fingertips ``tip_below`` m under the vertex
    (the cell's ``extra_depth`` counted: the scenes were made with the tips there)."""
    from untwine.cell import Action

    trunk = cell.part_skeletons()[0].astype(np.float64)
    k = len(trunk) // 2 if k is None else k
    t, p = trunk[k + 1] - trunk[k - 1], trunk[k]
    yaw = float(np.arctan2(t[1], t[0]) + np.pi / 2)
    z = float(p[2]) - tip_below + cell.cfg.gripper.extra_depth
    return Action(kind=kind, x=float(p[0]), y=float(p[1]), z=z, yaw=yaw, width=0.03)


def ridge_and_rod() -> Any:
    """A height map (``DepthFrame``) of 240 x 240 px at 0.5 mm: a 35-degree ridge along u
    (a box on its edge, 12 mm high) in the upper left and a lone 5 mm rod along v in the
    lower middle (u = 119.5)."""
    from untwine.vision.depth import DepthFrame
    from untwine.vision.synthetic import render_tubes

    ps, size = 0.0005, (240, 240)
    v = np.arange(size[0], dtype=np.float64)[:, None]
    u = np.arange(size[1])[None, :]
    ridge = np.clip(0.012 - np.abs(v - 40.0) * ps * math.tan(math.radians(35.0)), 0.0, None)
    ridge = ridge * ((u > 20) & (u < 100))
    rod, _ = render_tubes([np.array([[0.0, -0.01], [0.0, -0.055]])], 0.0025, ps, size, base=[0.0])
    return DepthFrame(np.maximum(ridge, rod).astype(np.float32), pixel_size=ps)


REAL_DEPTH = Path(__file__).resolve().parents[1].parent / "shared" / "real-depth"
REAL_PIXEL_SIZE = 0.0005  # metres per pixel, from the images' README
REAL_HEIGHT_RANGE = 0.13  # metres for grey levels 0..255


def real_images() -> list[Path]:
    if not REAL_DEPTH.is_dir():
        return []
    return sorted(p for p in REAL_DEPTH.glob("*.png") if "full-frame" not in p.name)


@pytest.fixture
def real_depth_dir() -> Path:
    if not REAL_DEPTH.is_dir():
        pytest.skip("../shared/real-depth is not present")
    return REAL_DEPTH


def bar_dataset(
    folder: Path, n: int = 12, size: int = 64, seed: int = 0, stem: str = "fake"
) -> None:
    """Three shards in the collector's format, ``n`` samples each: a bar per height map,
    the bar in PickMap or SepMap (alternating), scene labels the same."""
    import numpy as np

    from untwine.collect.episode import write_shard

    rng = np.random.default_rng(seed)
    for shard in range(3):
        depth = np.zeros((n, size, size), np.float32)
        maps = np.zeros((n, 2, size, size), np.uint8)
        for i in range(n):
            u, v = rng.integers(8, size - 24, 2)
            depth[i, v : v + 5, u : u + 16] = 0.006
            maps[i, i % 2, v : v + 5, u : u + 16] = 1
        write_shard(
            folder / f"{stem}-{shard}.npz",
            {"pick_depth": depth, "pick_maps": maps, "pick_scene": maps},
            {"episode": shard},
        )


def bullet_ended(folder: Path, name: str = "harness_74") -> str:
    """A JSON copy of catalog harness ``name`` with every connector laid in line with its
    cable (the same box turned: longest side along the cable, shortest up), the catalog's
    connectors until the fourteenth session: a "bullet" end slides through a hook that a
    T-shaped end (the catalog's now) locks. Returns the file's path, usable as a shape."""
    import dataclasses
    import json

    from untwine.sim.harness import get_harness

    spec = get_harness(name)
    turned = tuple(tuple(sorted(c, reverse=True)) for c in spec.connectors)
    bullets = dataclasses.replace(spec, name=f"{name}_bullets", connectors=turned)
    path = folder / f"{name}_bullets.json"
    path.write_text(json.dumps(bullets.to_dict()))
    return str(path)
