"""The simulated bin-picking cell (MuJoCo): parts, bins, depth camera, gripper, primitives.

``SimCell`` implements :class:`untwine.cell.Cell`; the part catalog is in
:mod:`untwine.sim.parts`, the typed cell description and model assembly in
:mod:`untwine.sim.world`.

Headless by default: MuJoCo renders through EGL unless ``MUJOCO_GL`` says
otherwise (set before MuJoCo is first imported).
"""

import os

os.environ.setdefault("MUJOCO_GL", "egl")

from untwine.sim.cell import SimCell  # noqa: E402
from untwine.sim.parts import PartShape, get_shape, shape_names  # noqa: E402
from untwine.sim.world import CellConfig  # noqa: E402

__all__ = ["CellConfig", "PartShape", "SimCell", "get_shape", "shape_names"]
