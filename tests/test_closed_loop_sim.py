"""One attempt of algorithm 3 in the simulated cell (``sim.primitives.closed_loop``) driven
by the decisions of ``policies.closed_loop``."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from conftest import across_trunk, bullet_ended
from untwine.cell import Action
from untwine.policies.closed_loop import LoopParams, lift_check, transport_check
from untwine.sim import scene
from untwine.sim.cell import SimCell
from untwine.sim.harness import get_harness
from untwine.sim.primitives import motion
from untwine.sim.primitives.closed_loop import closed_loop_grasp


class Decisions:
    """Algorithm 3's tests of ``policies.closed_loop`` with fixed parameters (``regrasp``:
    a lift that did not stop always asks for a regrasp)."""

    def __init__(self, params: LoopParams, regrasp: bool = False) -> None:
        self.params, self.regrasp = params, regrasp

    def lift(
        self, t: np.ndarray, fz: np.ndarray, since: float | None = None
    ) -> tuple[str, float | None]:
        verdict = lift_check(t, fz, self.params, since)
        return ("regrasp", None) if self.regrasp and verdict[0] != "stop" else verdict

    def transport(
        self, t: np.ndarray, fz: np.ndarray, since: float | None = None
    ) -> tuple[str, float | None]:
        return transport_check(t, fz, self.params, since)


@pytest.mark.slow
def test_the_loop_stops_swings_and_transports_one_of_a_hooked_pair(tmp_path: Path) -> None:
    """The hooked pair, thresholds at 1.5 and 1.3 harness weights (F_stop, F_fail; the
    thesis's 3 N and 1 N are for its lighter harness): the lift stops on the second
    harness and swings; the transport ends with one harness's weight (finish), the first
    harness in the goal bin and the second not. Grasped 4 cm from the crossing: a hook
    that holds while hanging still (tests/test_swing.py); at the default 6 cm it slid off
    by itself on an AMD EPYC machine, so the pass said nothing about the swing. With bullet
    ends: the catalog's T-shaped ends lock this hook and no swing sheds it."""
    cell = SimCell()
    cell.reset_empty([bullet_ended(tmp_path) + ":2"])
    info = scene.hook_pair(cell, grasp_offset=0.04)
    w = get_harness("harness_74").mass * 9.81
    decide = Decisions(LoopParams(f_stop=1.5 * w, f_fail=1.3 * w))
    trace = motion.Trace.start(cell)
    out = closed_loop_grasp(cell, across_trunk(cell, info["grasp_vertex"]), trace, decide)
    loop = out["closed_loop"]
    steps = [e["step"] for e in loop["log"]]
    assert steps[:2] == ["stop", "swing"] and loop["log"][0]["fz"] > 1.5 * w
    assert "spin" in steps and steps[-1] == "transport"
    assert loop["result"] == "finish" and loop["final_fz"] == pytest.approx(w, rel=0.1)
    locations = cell.part_locations()
    assert locations[0] == "goal" and locations[1] != "goal"


@pytest.mark.slow
def test_a_flat_lift_regrasps_before_the_transport() -> None:
    """harness_120 picked 12 cm from its end with a lift that asks for a regrasp: the loop
    regrasps (the main arm holds it after), spins and transports it to the goal bin (seed
    12, as in tests/test_regrasp.py: with T-shaped ends, seed 0's lift at 15 cm asked for
    no regrasp)."""
    cell = SimCell()
    cell.reset("harness_120:1", seed=12)
    w = get_harness("harness_120").mass * 9.81
    decide = Decisions(LoopParams(f_stop=1.5 * w, f_fail=1.3 * w), regrasp=True)
    out = closed_loop_grasp(cell, across_trunk(cell, 4), motion.Trace.start(cell), decide)
    loop = out["closed_loop"]
    steps = [e["step"] for e in loop["log"]]
    assert steps == ["lifted", "regrasp", "spin", "transport"]
    assert loop["log"][1]["ok"] and loop["result"] == "finish"
    assert cell.part_locations() == ["goal"]


def test_a_loop_action_runs_algorithm_3_in_the_cell() -> None:
    """Through the seam: ``execute`` of a ``loop`` action runs the loop with the thresholds
    the action carries (decisions on the wrist trace) and reports its log and its counts
    of primitives; one harness in the bin is lifted without a stop and transported."""
    cell = SimCell()
    cell.reset("harness_74:1", seed=0)
    w = get_harness("harness_74").mass * 9.81
    a = across_trunk(cell, 6)
    loop = LoopParams(f_stop=1.5 * w, f_fail=1.3 * w)
    out = cell.execute(Action(kind="loop", x=a.x, y=a.y, z=a.z, yaw=a.yaw, width=0.03, loop=loop))
    info = out.info["closed_loop"]
    assert info["result"] == "finish" and info["final_fz"] == pytest.approx(w, rel=0.05)
    assert info["counts"] == {
        "lift": 1,
        "stop": 0,
        "swing": 0,
        "regrasp": 0,
        "spin": 1,
        "transport": 1,
    }
    assert [e["step"] for e in info["log"]] == ["lifted", "spin", "transport"]
    assert out.transported == [0] and out.success and out.action.loop == loop
    # each step says when it ended on the attempt's force trace (figs. 5.6-5.7 mark them)
    times = [e["t"] for e in info["log"]]
    assert 0.0 < times[0] < times[1] < times[2] <= float(out.force[-1, 0]) + 1e-6


def test_a_grasp_that_holds_nothing_ends_the_loop_empty() -> None:
    """Jaws closed on the bare floor: the fingers shut onto their stops, the loop reports
    ``empty`` after the lift (an empty hand reads less than F_fail, and would otherwise
    "finish" its transport) and transports nothing."""
    cell = SimCell()
    cell.reset("harness_45:1", seed=0)
    pts = cell.part_skeletons()[0][:, :2]
    b = cell.cfg.bin("main")
    corners = [
        (b.center[0] + sx * (0.5 * b.inner[0] - 0.05), b.center[1] + sy * (0.5 * b.inner[1] - 0.05))
        for sx in (-1, 1)
        for sy in (-1, 1)
    ]
    x, y = max(corners, key=lambda c: float(np.min(np.linalg.norm(pts - c, axis=1))))
    assert float(np.min(np.linalg.norm(pts - (x, y), axis=1))) > 0.06
    w = get_harness("harness_45").mass * 9.81
    loop = LoopParams(f_stop=1.5 * w, f_fail=1.3 * w)
    out = cell.execute(Action(kind="loop", x=x, y=y, z=0.01, yaw=0.0, width=0.03, loop=loop))
    info = out.info["closed_loop"]
    assert info["result"] == "empty" and info["counts"]["transport"] == 0
    assert [e["step"] for e in info["log"]] == ["lifted"] and not out.transported


def test_when_the_stops_are_used_up_the_lift_goes_on_to_the_top() -> None:
    """A lift whose every check says stop stops and swings ``max_stops`` times, then
    lifts on unmonitored: the transport starts at the lift height, clear of the bin (it
    once carried from where the last stop left the gripper, 16 cm above the floor,
    dragging the pile over the wall)."""
    from untwine.sim.primitives import grasp
    from untwine.sim.primitives.closed_loop import LoopMotion

    cell = SimCell()
    cell.reset("harness_45:1", seed=0)
    w = get_harness("harness_45").mass * 9.81

    class StopAlways(Decisions):
        def lift(
            self, t: np.ndarray, fz: np.ndarray, since: float | None = None
        ) -> tuple[str, float | None]:
            return ("stop", None)

    decide = StopAlways(LoopParams(f_stop=1.5 * w, f_fail=1.3 * w))
    out = closed_loop_grasp(
        cell, across_trunk(cell, 4), motion.Trace.start(cell), decide, LoopMotion(max_stops=1)
    )
    log = out["closed_loop"]["log"]
    assert [e["step"] for e in log][:3] == ["stop", "swing", "lifted"]
    top = grasp.lift_height(cell, cell.cfg.bin("main").inner[2])
    transports = [e for e in log if e["step"] == "transport"]
    assert transports and transports[0]["z"] == pytest.approx(top, abs=0.01)
    assert log[0]["z"] < top - 0.2  # the stop came low in the lift
    assert out["closed_loop"]["result"] == "finish" and cell.part_locations() == ["goal"]


def test_a_motions_check_reads_the_filters_history_before_it() -> None:
    """``sensor_window``: the rows from ``FILTER_HISTORY_S`` before the motion's first row,
    and that row's time as the decisions' ``since``; nothing to decide on before the motion
    has two rows."""
    from untwine.cell import FILTER_HISTORY_S
    from untwine.sim.primitives.closed_loop import sensor_window

    trace = motion.Trace(t_start=0.0)
    for k in range(1000):  # 2 s at 2 ms
        trace.force.append(np.array([0.002 * k, 0, 0, 1.0, 0, 0, 0], np.float32))
    rows, since = sensor_window(trace, 1000)
    assert since is None and len(rows) == 0
    rows, since = sensor_window(trace, 999)
    assert since is None
    rows, since = sensor_window(trace, 500)
    assert since == pytest.approx(1.0)
    assert rows[0, 0] == pytest.approx(1.0 - FILTER_HISTORY_S, abs=0.003)
    assert rows[0, 0] >= 1.0 - FILTER_HISTORY_S - 1e-6 and rows[-1, 0] == pytest.approx(1.998)
    rows, since = sensor_window(trace, 100)  # less history than the filter holds: all of it
    assert since == pytest.approx(0.2) and rows[0, 0] == 0.0
