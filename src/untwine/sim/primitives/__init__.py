"""Motion primitives of the simulated cell, one module per family.

A primitive is a function ``(cell, action, trace) -> info``: it moves the
simulated gripper (or lifter) of ``cell`` to carry out ``action``, records the
wrist wrench and the modelled time in ``trace`` (:class:`motion.Trace`), and
returns what it wants reported in ``Outcome.info``. ``SimCell.execute``
picks the primitive, creates the trace and assembles the ``Outcome``.

- :mod:`~untwine.sim.primitives.motion`: the shared machinery (waypoint
  segments, hold, gripping, wrench recording, waiting for parts to land).
- :mod:`~untwine.sim.primitives.grasp`: the parallel-jaw pick / drop / pull.
- :mod:`~untwine.sim.primitives.weld`: the weld lift (no gripper).
- :mod:`~untwine.sim.primitives.helix`: the helix and spin of thesis ch. 4 and the
  seven harness actions of table 4.1 (``a_dl`` ... ``a_tfs``), jaw grasps with a
  motion between the grasp and the lift.
"""

from __future__ import annotations

from collections.abc import Callable
from typing import TYPE_CHECKING

from untwine.cell import Action
from untwine.sim.primitives.motion import Trace

if TYPE_CHECKING:
    from untwine.sim.cell import SimCell

Primitive = Callable[["SimCell", Action, Trace], dict]
"""The signature every primitive has."""
