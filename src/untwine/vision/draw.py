"""Pictures: height maps, heat maps and grasps drawn as the two finger rectangles."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path

import cv2
import numpy as np
from PIL import Image

from untwine.errors import UntwineError
from untwine.files import atomic_write
from untwine.vision.depth import DepthFrame
from untwine.vision.grasp import Grasp, GripperModel


def height_image(frame: DepthFrame, vmax: float | None = None) -> np.ndarray:
    """(H, W, 3) uint8: heights in grey (brighter = higher, saturating at ``vmax``),
    missing pixels dark red."""
    hm = frame.height_map()
    h = hm.data
    valid = np.isfinite(h)
    top = vmax if vmax else (float(np.nanmax(h)) if valid.any() else 1.0)
    g = np.zeros(h.shape, np.float32)
    g[valid] = 40 + 215 * np.clip(h[valid] / max(top, 1e-9), 0, 1)
    img = np.repeat(g.astype(np.uint8)[..., None], 3, axis=2)
    img[~valid] = (90, 0, 0)
    return img


def heat_image(values: np.ndarray) -> np.ndarray:
    """(H, W, 3) uint8 heat map of values in [0, 1] (blue low, yellow high)."""
    v = np.clip(np.nan_to_num(values, nan=0.0), 0, 1)
    bgr = cv2.applyColorMap((v * 255).astype(np.uint8), cv2.COLORMAP_VIRIDIS)
    return bgr[..., ::-1].copy()


def finger_corners(grasp: Grasp, gripper: GripperModel, pixel_size: float) -> list[np.ndarray]:
    """Pixel corners (4, 2) of the two open fingers of a grasp."""
    c, s = np.cos(grasp.yaw), np.sin(grasp.yaw)
    closing = np.array([c, -s])
    jaw = np.array([s, c])
    centre = np.array([grasp.u, grasp.v])
    half_open = max(grasp.width, 2 * pixel_size) / 2 / pixel_size
    t = gripper.finger_thickness / pixel_size
    w = gripper.finger_width / pixel_size / 2
    rects = []
    for sign in (-1, 1):
        a = centre + sign * closing * half_open
        b = centre + sign * closing * (half_open + t)
        rects.append(np.array([a - jaw * w, b - jaw * w, b + jaw * w, a + jaw * w]))
    return rects


def draw_grasps(
    image: np.ndarray,
    grasps: Sequence[Grasp],
    gripper: GripperModel,
    pixel_size: float,
    zoom: float = 1.0,
) -> np.ndarray:
    """Draw grasps (best in green, others in orange) numbered by rank."""
    out = image.copy()
    for rank in range(len(grasps) - 1, -1, -1):
        g = grasps[rank]
        colour = (40, 220, 40) if rank == 0 else (255, 150, 30)
        for rect in finger_corners(g, gripper, pixel_size):
            pts = np.rint((rect + 0.5) * zoom - 0.5).astype(np.int32)
            cv2.fillPoly(out, [pts], colour)
            cv2.polylines(out, [pts], True, (0, 0, 0), 1, cv2.LINE_AA)
        cu, cv_ = int(round((g.u + 0.5) * zoom)), int(round((g.v + 0.5) * zoom))
        cv2.circle(out, (cu, cv_), max(2, int(2 * zoom)), colour, -1, cv2.LINE_AA)
        for ink, thickness in (((255, 255, 255), 2), ((0, 0, 0), 1)):  # outlined number
            cv2.putText(
                out,
                str(rank + 1),
                (cu + 4, cv_ - 4),
                cv2.FONT_HERSHEY_SIMPLEX,
                0.4 * max(zoom, 1.0),
                ink,
                thickness,
                cv2.LINE_AA,
            )
    return out


def overlay(
    frame: DepthFrame,
    grasps: Sequence[Grasp],
    gripper: GripperModel | None = None,
    side_map: np.ndarray | None = None,
    title: str | None = None,
    roi: np.ndarray | None = None,
) -> np.ndarray:
    """The height map with the grasps drawn; ``side_map`` (values in [0, 1]) beside it.

    Grey levels saturate at the highest point inside ``roi`` (e.g. a bin's
    floor, so that its walls do not wash out the parts)."""
    gripper = gripper or GripperModel()
    hm = frame.height_map()
    assert hm.pixel_size is not None
    zoom = 1.0
    longest = max(hm.width, hm.height)
    if longest < 400:
        zoom = 400 / longest
    vmax = None
    if roi is not None and roi.shape == hm.shape and np.isfinite(hm.data[roi]).any():
        vmax = float(np.nanmax(hm.data[roi])) or None
    img = height_image(hm, vmax)
    if zoom != 1.0:
        size = (int(round(hm.width * zoom)), int(round(hm.height * zoom)))
        img = cv2.resize(img, size, interpolation=cv2.INTER_NEAREST)
    img = draw_grasps(img, grasps, gripper, hm.pixel_size, zoom)
    panels = [img]
    if side_map is not None:
        heat = heat_image(side_map)
        heat = cv2.resize(heat, (img.shape[1], img.shape[0]), interpolation=cv2.INTER_LINEAR)
        heat = draw_grasps(heat, grasps[:1], gripper, hm.pixel_size, zoom)
        panels.append(heat)
    out = np.concatenate(panels, axis=1) if len(panels) > 1 else img
    if title:
        bar = np.full((24, out.shape[1], 3), 255, np.uint8)
        cv2.putText(bar, title, (6, 17), cv2.FONT_HERSHEY_SIMPLEX, 0.5, (0, 0, 0), 1, cv2.LINE_AA)
        out = np.concatenate([bar, out], axis=0)
    return out


def save_png(image: np.ndarray, path: str | Path) -> Path:
    """Write an RGB image, creating the folder; a clear error if that is impossible."""
    path = Path(path)
    try:
        with atomic_write(path) as tmp:  # an existing picture is replaced whole or not at all
            Image.fromarray(image).save(tmp, format="PNG")
    except ValueError as exc:
        raise UntwineError(f"cannot write {path}: {exc}") from None
    return path
