"""Perception benchmark: median milliseconds per image for FGE and the entanglement map.

Timings run on one core (OpenCV limited to one thread), after one warm-up
call per image, on the real height maps of ``../shared/real-depth`` by default.
"""

from __future__ import annotations

import statistics
import time
from collections.abc import Callable
from dataclasses import dataclass
from pathlib import Path

import cv2

from untwine.errors import UntwineError
from untwine.vision.depth import DepthFrame
from untwine.vision.emap import entanglement_map
from untwine.vision.fge import detect_grasps
from untwine.vision.io import load_depth

DEFAULT_IMAGES = Path(__file__).resolve().parents[3].parent / "shared" / "real-depth"


@dataclass
class PerceptionTiming:
    image: str
    width: int
    height: int
    fge_ms: float
    emap_ms: float
    n_grasps: int


def timings_ms(fn: Callable[[], object], repeats: int) -> list[float]:
    """Milliseconds of each of ``repeats`` calls of ``fn``, after one warm-up call."""
    fn()
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        fn()
        times.append((time.perf_counter() - t0) * 1e3)
    return times


def _median_ms(fn: Callable[[], object], repeats: int) -> float:
    return statistics.median(timings_ms(fn, repeats))


def bench_perception(
    images: Path | None = None,
    pixel_size: float = 0.0005,
    height_range: float = 0.13,
    repeats: int = 5,
    max_side: int = 1000,
) -> list[PerceptionTiming]:
    """Time FGE and the entanglement map on every PNG in ``images``.

    Images larger than ``max_side`` (full sensor frames) are skipped: the
    targets are stated for crops of about 550x580 px.
    """
    folder = images or DEFAULT_IMAGES
    if not folder.is_dir():
        raise UntwineError(f"{folder}: no such folder of depth images (pass --images DIR)")
    paths = sorted(folder.glob("*.png")) + sorted(folder.glob("*.npz"))
    if not paths:
        raise UntwineError(f"{folder}: no .png or .npz depth images in it")
    previous = cv2.getNumThreads()
    cv2.setNumThreads(1)
    rows = []
    try:
        for path in paths:
            frame: DepthFrame = load_depth(path, pixel_size=pixel_size, height_range=height_range)
            if max(frame.shape) > max_side:
                continue
            grasps = detect_grasps(frame)
            fge_ms = _median_ms(lambda f=frame: detect_grasps(f), repeats)
            emap_ms = _median_ms(lambda f=frame: entanglement_map(f), repeats)
            rows.append(
                PerceptionTiming(path.name, frame.width, frame.height, fge_ms, emap_ms, len(grasps))
            )
    finally:
        cv2.setNumThreads(previous)
    return rows
