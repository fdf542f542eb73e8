"""What a policy sees of a simulated bin: the camera frame cropped to the bin.

The crop keeps a band of the walls around the floor so that grasp detection
sees them as obstacles (fingers must not land on a wall), while the grasp
region (``Observation.roi``) covers only the bin's inner floor.
"""

from __future__ import annotations

import numpy as np

from untwine.cell import Observation
from untwine.errors import UntwineError
from untwine.sim.cell import SimCell, bin_interior_mask

WALL_BAND = 0.015
"""Metres of wall kept around the inner floor in the crop."""
ROI_MARGIN = 0.004
"""Grasp centres stay this far inside the walls."""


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
    roi = bin_interior_mask(cell.cfg, crop, bin, margin=ROI_MARGIN)
    mask = None if full.mask is None else full.mask[y0 : y0 + h, x0 : x0 + w].copy()
    return Observation(frame=crop, mask=mask, bin=bin, roi=roi, floor_depth=floor_depth)


def return_parts(cell: SimCell, indices: list[int], settle_time: float = 2.0) -> None:
    """Drop parts back into the main bin from random collision-free poses, then settle.

    The replenish task uses this after every attempt so the bin stays full.
    """
    from untwine.sim.cell import _uniform_quat

    b = cell.cfg.bin("main")
    rng = cell._rng
    for i in indices:
        shape = cell.shapes[i]
        r = shape.bounding_radius
        hx = max(0.5 * b.inner[0] - r - 0.003, 0.0)
        hy = max(0.5 * b.inner[1] - r - 0.003, 0.0)
        z = 0.12
        for attempt in range(200):
            pos = (b.center[0] + rng.uniform(-hx, hx), b.center[1] + rng.uniform(-hy, hy), z)
            cell.set_part_pose(i, pos, _uniform_quat(rng))
            if not cell._part_collides(i):
                break
            if attempt % 20 == 19:
                z += 0.02
    cell.settle(settle_time)
