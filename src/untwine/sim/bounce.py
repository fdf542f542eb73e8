"""How bouncy the cell's contacts are: the restitution a dropped part shows.

MuJoCo has no coefficient of restitution: a contact is a damped spring whose
``solref`` (time constant, damping ratio) sets how much of the impact speed
comes back. :func:`drop_restitution` measures it the way a restitution
coefficient is defined: one part, lying flat, dropped onto the main bin's
floor; the vertical speed just after the first impact over the speed just
before it. ``benchmarks/bounce.py`` sweeps the damping ratio with it, which
is how ``world.THESIS_DAMPRATIO`` was chosen.
"""

from __future__ import annotations

import math

from untwine.sim.cell import SimCell
from untwine.sim.parts import PartShape
from untwine.sim.world import CellConfig


def drop_restitution(
    cfg: CellConfig, shape: str | PartShape = "u_bolt", height: float = 0.10
) -> float:
    """Rebound speed over impact speed of ``shape`` dropped flat from ``height`` m (lowest
    point above the floor) onto the main bin's floor of a cell built with ``cfg``."""
    cell = SimCell(cfg)
    try:
        cell.reset_empty([shape])
        m, d, idx = cell.model, cell.data, cell.idx
        assert m is not None and d is not None and idx is not None
        part = cell.shapes[0]
        assert isinstance(part, PartShape)
        lowest = float(part.skeleton[:, 2].min()) - part.radius
        cell.set_part_pose(0, (0.0, 0.0, height - lowest), (1, 0, 0, 0))
        dof = idx.part_dofs[0] + 2  # the part's vertical velocity
        v_in, v_out, hit = 0.0, 0.0, False
        for _ in range(int(round((math.sqrt(2 * height / 9.81) + 0.5) / m.opt.timestep))):
            cell.step(1)
            vz = float(d.qvel[dof])
            if not hit:
                v_in = min(v_in, vz)
                hit = d.ncon > 0
            else:
                v_out = max(v_out, vz)
                if d.ncon == 0 or (v_out > 0 and vz < v_out - 0.02):
                    break  # in the air again, or falling back: the first rebound is over
        return v_out / -v_in if v_in < 0 else float("nan")
    finally:
        cell.close()
