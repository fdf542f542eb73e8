"""Shared test fixtures: paths to the real depth images kept outside the project."""

from __future__ import annotations

import os
from pathlib import Path

import pytest

os.environ.setdefault("MUJOCO_GL", "egl")

# torchvision before any MuJoCo render in this process (see untwine.runs.preload_torch)
from untwine.runs import preload_torch  # noqa: E402

preload_torch()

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
