"""The simulated bin-picking cell (MuJoCo): parts, bins, depth camera, gripper, primitives.

``SimCell`` implements :class:`untwine.cell.Cell`; the part catalog is in
:mod:`untwine.sim.parts`, the typed cell description and model assembly in
:mod:`untwine.sim.world`.
"""

from untwine.sim.cell import SimCell
from untwine.sim.parts import PartShape, get_shape, shape_names
from untwine.sim.world import CellConfig

__all__ = ["CellConfig", "PartShape", "SimCell", "get_shape", "shape_names"]
