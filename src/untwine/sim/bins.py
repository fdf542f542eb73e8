"""Bin geometry in camera frames, and what a policy sees of a simulated bin.

``bin_interior_mask`` finds the pixels over a bin's inner floor. ``observe_bin``
crops a camera frame to the bin, keeping a band of the walls around the floor
so that grasp detection sees them as obstacles (fingers must not land on a
wall), while the grasp region (``Observation.roi``) covers only the bin's inner
floor.

This module needs only a cell's ``cfg`` and ``observe_full``; it does not
import :mod:`untwine.sim.cell` (which imports it).
"""

from __future__ import annotations

from typing import TYPE_CHECKING

import numpy as np

from untwine.cell import Observation
from untwine.errors import UntwineError
from untwine.sim.world import CellConfig
from untwine.vision.depth import DepthFrame

if TYPE_CHECKING:
    from untwine.sim.cell import SimCell

WALL_BAND = 0.015
"""Metres of wall kept around the inner floor in the crop."""
ROI_MARGIN = 0.004
"""Grasp centres stay at least this far inside the walls."""


def bin_interior_mask(
    cfg: CellConfig, frame: DepthFrame, bin: str, margin: float = 0.01
) -> np.ndarray:
    """Pixels of a top-down frame whose floor point lies inside ``bin`` (walls excluded)."""
    b = cfg.bin(bin)
    v, u = np.mgrid[0 : frame.height, 0 : frame.width]
    floor_depth = (
        float(frame.pose[2, 3]) if frame.pose is not None else float(np.nanmax(frame.data))
    )
    p = frame.to_world(u.ravel(), v.ravel(), np.full(u.size, floor_depth))
    inside = (np.abs(p[:, 0] - b.center[0]) <= 0.5 * b.inner[0] - margin) & (
        np.abs(p[:, 1] - b.center[1]) <= 0.5 * b.inner[1] - margin
    )
    return inside.reshape(frame.shape)


def roi_margin(cell: SimCell) -> float:
    """How far grasp centres stay inside the walls: at least ``ROI_MARGIN``, and far enough
    that a finger of the open gripper ends inside the wall band of the crop.

    Beyond the crop (the camera sees about 23 mm past the walls) grasp detection knows
    nothing and takes it for free space; with a 15 mm band and a 4 mm margin the far finger
    of a 45 mm opening reached past it, and FGE ranked the walls themselves as the best
    grasps in a bin holding one part.
    """
    gm = cell.cfg.gripper.model
    return max(ROI_MARGIN, 0.5 * gm.footprint - WALL_BAND + 0.002)


def observe_bin(cell: SimCell, bin: str = "main", with_mask: bool = True) -> Observation:
    """Observation of ``bin``: cropped frame, part-id mask, grasp region, floor depth."""
    full = cell.observe_full(bin, with_mask=with_mask)
    frame = full.frame
    band = bin_interior_mask(cell.cfg, frame, bin, margin=-WALL_BAND)
    rows = np.flatnonzero(band.any(axis=1))
    cols = np.flatnonzero(band.any(axis=0))
    if len(rows) == 0 or len(cols) == 0:
        raise UntwineError(f"the {bin} bin is not in view of its camera")
    x0, y0 = int(cols[0]), int(rows[0])
    w, h = int(cols[-1] - x0 + 1), int(rows[-1] - y0 + 1)
    crop = frame.crop(x0, y0, w, h)
    floor_depth = float(crop.pose[2, 3]) if crop.pose is not None else None
    if floor_depth is not None:
        # the camera sees the inner faces of the walls as ramps; they are solid from the
        # floor to the rim, and that is what grasp planning must avoid
        outside = ~bin_interior_mask(cell.cfg, crop, bin, margin=0.0)
        rim = floor_depth - cell.cfg.bin(bin).inner[2]
        data = crop.data.copy()
        data[outside] = np.minimum(np.nan_to_num(data[outside], nan=rim), rim)
        crop = crop.replace(data=data)
    roi = bin_interior_mask(cell.cfg, crop, bin, margin=roi_margin(cell))
    mask = None if full.mask is None else full.mask[y0 : y0 + h, x0 : x0 + w].copy()
    return Observation(frame=crop, mask=mask, bin=bin, roi=roi, floor_depth=floor_depth)
