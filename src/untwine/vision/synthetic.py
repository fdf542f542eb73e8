"""Synthetic height maps of tube-like parts, for tests and the demo without a simulator.

Parts are polylines with a tube radius, rendered into an orthographic height
map with their true round cross-section. They are dropped one after another:
each comes to rest on whatever lies under it (its lowest point on the highest
surface below its footprint), so later parts cross over earlier ones the way
a poured pile does. No physics: for physically settled bins use
``untwine.sim``.
"""

from __future__ import annotations

import numpy as np

from untwine.vision.depth import DepthFrame


def _u_shape(size: float) -> np.ndarray:
    t = np.linspace(np.pi, 2 * np.pi, 12)
    r = size * 0.3
    arc = np.stack([r * np.cos(t), r * np.sin(t)], 1)
    leg = size * 0.6
    left = np.array([[-r, leg], [-r, 0.0]])
    right = np.array([[r, 0.0], [r, leg]])
    return np.vstack([left, arc[1:-1], right])


def _s_shape(size: float) -> np.ndarray:
    r = size * 0.25
    t1 = np.linspace(0, 1.5 * np.pi, 14)
    t2 = np.linspace(0.5 * np.pi, -np.pi, 14)
    top = np.stack([r * np.cos(t1), r + r * np.sin(t1)], 1)
    bottom = np.stack([r * np.cos(t2), -r + r * np.sin(t2)], 1)
    return np.vstack([top, bottom[1:]])


def _ring(size: float) -> np.ndarray:
    t = np.linspace(0.3, 2 * np.pi - 0.3, 20)
    r = size * 0.4
    return np.stack([r * np.cos(t), r * np.sin(t)], 1)


SHAPES = {"u": _u_shape, "s": _s_shape, "c": _ring}


def render_tubes(
    polylines: list[np.ndarray],
    radius: float,
    pixel_size: float,
    size: tuple[int, int],
    base: list[float] | None = None,
) -> tuple[np.ndarray, np.ndarray]:
    """Render 2-D polylines (metres, x right, y up from the image centre) as tubes.

    Returns (height map, part-id mask with -1 for floor). ``base`` gives each
    tube's bottom height; by default each rests on what is already there.
    """
    h, w = size
    height = np.zeros((h, w), np.float32)
    ids = np.full((h, w), -1, np.int32)
    us, vs = np.meshgrid(np.arange(w), np.arange(h))
    x = (us - (w - 1) / 2) * pixel_size
    y = ((h - 1) / 2 - vs) * pixel_size
    for k, line in enumerate(polylines):
        d = np.full((h, w), np.inf)
        for p, q in zip(line[:-1], line[1:], strict=True):
            pq = q - p
            t = np.clip(((x - p[0]) * pq[0] + (y - p[1]) * pq[1]) / max(pq @ pq, 1e-12), 0, 1)
            d = np.minimum(d, np.hypot(x - p[0] - t * pq[0], y - p[1] - t * pq[1]))
        inside = d < radius
        if not inside.any():
            continue
        z0 = base[k] if base is not None else float(height[inside].max()) * 0.85
        top = z0 + radius + np.sqrt(np.maximum(radius**2 - d**2, 0.0))
        up = inside & (top > height)
        height[up] = top[up]
        ids[up] = k
    return height, ids


def random_scene(
    seed: int,
    n_parts: int = 12,
    shapes: str = "usc",
    size: tuple[int, int] = (400, 400),
    pixel_size: float = 0.0005,
    part_size: float = 0.06,
    radius: float = 0.003,
) -> tuple[DepthFrame, np.ndarray]:
    """A seeded pile of U, S and C shaped tubes: (height map frame, part-id mask)."""
    rng = np.random.default_rng(seed)
    h, w = size
    half = np.array([w, h]) * pixel_size / 2 - part_size * 0.5
    lines = []
    for _ in range(n_parts):
        shape = SHAPES[shapes[int(rng.integers(len(shapes)))]](part_size)
        a = rng.uniform(0, 2 * np.pi)
        rot = np.array([[np.cos(a), -np.sin(a)], [np.sin(a), np.cos(a)]])
        centre = rng.uniform(-half, half)
        lines.append(shape @ rot.T + centre)
    height, ids = render_tubes(lines, radius, pixel_size, size)
    return DepthFrame(height, pixel_size=pixel_size), ids
