"""The regrasp primitive (thesis 5.2.1) with the support arm: an isolated harness_120
picked at its end is handed over and taken back nearer its middle."""

from __future__ import annotations

import numpy as np
import pytest

from conftest import across_trunk
from untwine.cell import Action
from untwine.errors import UntwineError
from untwine.sim.cell import SimCell
from untwine.sim.harness import get_harness
from untwine.sim.primitives import grasp, joints, motion
from untwine.sim.primitives.regrasp import Regrasp, grasp_on_cable, regrasp


def _end_grasp(cell: SimCell, vertex: int = 4) -> Action:
    """A jaw grasp across the trunk at ``vertex`` (12 cm from its connector end; at 9 cm
    the jaws closed on the end connector too, with wrist readings above 100 N)."""
    return across_trunk(cell, vertex)


def _run(spec: Regrasp, vertex: int = 4, seed: int = 2) -> tuple[SimCell, dict, dict, np.ndarray]:
    """harness_120 alone in the bin (seed 2: grasped 0.48 m from its trunk's middle, it
    hangs below the jaws), regrasped from a jaw grasp at trunk ``vertex``."""
    cell = SimCell()
    cell.reset("harness_120:1", seed=seed)
    res: dict = {}
    seen: list[np.ndarray] = []

    def grab(c: SimCell) -> None:
        seen.append(np.r_[c.data.qpos[c.idx.main_qpos()], c.data.qpos[c.idx.support.qpos]])

    def after(c: SimCell, tr: motion.Trace) -> dict:
        res["before"] = grasp_on_cable(c, 0)
        c.frame_callback, c.frame_every = grab, 5
        out = regrasp(c, tr, spec)
        c.frame_callback = None
        res["after"] = grasp_on_cable(c, 0)
        res["main_end"] = joints.main_joints(c)
        res["support_end"] = c.data.qpos[c.idx.support.qpos].copy()
        return out

    action = _end_grasp(cell, vertex)
    info = grasp.jaw_grasp(cell, action, motion.Trace.start(cell), after_grasp=after)
    return cell, info["regrasp"], res, np.array(seen)


@pytest.mark.slow
def test_regrasp_moves_the_grasp_from_the_end_towards_the_middle() -> None:
    """With the thesis's offsets (0.03, 0.15, 0.08 m) the grasp moves about 0.26 m along the
    trunk, from 0.48 m to 0.22 m from its middle; the wrist reads the harness's weight
    before (3 %) and after (5 %); the spin's torques choose the pose with the cable's weight on
    the support's side (+x); every joint stays in range; the support ends parked and the
    main wrist straight."""
    cell, info, res, seen = _run(Regrasp())
    weight = get_harness("harness_120").mass * 9.81
    assert info["ok"] and info["support_tied"] == [0] and info["pinch_tied"] == [0]
    assert res["before"]["cable"] == 0 and res["before"]["to_middle"] > 0.45
    assert info["support_tries"] == 1 and info["main_tries"] == 1
    assert res["after"]["cable"] == 0
    assert res["after"]["to_middle"] < res["before"]["to_middle"] - 0.2
    assert info["fz"] == pytest.approx(weight, rel=0.03)
    # after the handback 3.4 % light on seed 2 (held nearer its middle it still swings)
    assert info["fz_after"] == pytest.approx(weight, rel=0.05)
    # the torque decision: the smaller world T_y is the pose with the cable towards +x
    assert min(info["torque_y"]) < 0 < max(info["torque_y"])
    assert info["long_dx"] > 0.0
    # joint ranges (the generator checks its targets; the servos stay inside them)
    gr, sup = cell.cfg.gripper, cell.cfg.support
    main = joints.main_limits(cell)
    for j, lim in enumerate((*main, *sup.limits())):
        assert lim.lower - 1e-3 <= seen[:, j].min() and seen[:, j].max() <= lim.upper + 1e-3
    assert seen[:, 4].min() < -1.5  # the main wrist turned sideways (theta_4 = -pi/2)
    # end poses: the support parked, the main wrist straight under its carriage
    assert np.allclose(res["support_end"], [*sup.park, 0.0], atol=1e-9)
    assert np.abs(res["main_end"][3:5]).max() < 0.01
    assert gr.wrist is not None


@pytest.mark.slow
def test_a_longer_slide_takes_the_harness_at_its_middle() -> None:
    """Sliding 0.40 m down the cable before closing, the support hands the harness back
    within 0.1 m (along the cables) of the trunk's middle."""
    _, info, res, _ = _run(Regrasp(slide=0.40))
    assert info["ok"]
    assert res["after"]["to_middle"] < 0.1


@pytest.mark.slow
def test_when_the_support_misses_the_main_arm_keeps_the_harness() -> None:
    """Held 12 cm from its end as it lies in seed 3's bin, harness_120 does not hang below
    the jaws where the support reaches (sliding 0.40 m down, it finds nothing; until the
    rods' frames were kept in posing, 2026-12-15, seed 0 at 15 cm showed the same): the
    support closes on nothing three times (its finger positions tell), gives up, and the
    main arm still holds the harness (failure mode C of the thesis, without a drop)."""
    _, info, res, _ = _run(Regrasp(slide=0.40), vertex=4, seed=3)
    weight = get_harness("harness_120").mass * 9.81
    assert not info["ok"] and info["support_tries"] == 3 and info["support_held"] == []
    assert info["held_after"] == [0] and info["fz_after"] == pytest.approx(weight, rel=0.03)
    assert res["after"]["s"] == pytest.approx(res["before"]["s"], abs=0.03)


def test_regrasp_needs_its_arms_and_sane_offsets() -> None:
    with pytest.raises(UntwineError, match="2 cm"):
        Regrasp(below_main=0.0)
    with pytest.raises(UntwineError, match="slide"):
        Regrasp(slide=-1.0)
    cell = SimCell()
    cell.reset_empty(["u_bolt:1"])
    with pytest.raises(UntwineError, match="support arm"):
        regrasp(cell, motion.Trace.start(cell))
