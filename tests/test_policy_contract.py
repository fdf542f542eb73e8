"""Every registered policy keeps the policy protocol on a real simulated bin.

One parametrised test over the whole registry (as ravens runs every task's
oracle): the policy is built by name, acts on a real observation of a settled
bin, handles an empty bin, and takes the record of what its action did.
"""

from __future__ import annotations

import subprocess
import sys

import numpy as np
import pytest

from untwine.cell import Action, AttemptRecord
from untwine.episode import EpisodeHooks, run_attempts
from untwine.errors import UntwineError
from untwine.policies import Policy, make_policy, policy_doc, policy_names
from untwine.policies.registry import HARNESS_POLICIES, POLICIES, policy_class
from untwine.sim import SimCell


@pytest.fixture(scope="module")
def bin_state() -> tuple[SimCell, np.ndarray]:
    cell = SimCell()
    cell.reset(["u_bolt:5"], seed=11)
    return cell, cell.get_state()


def test_registry_entries_are_policies_named_as_registered() -> None:
    assert policy_names() == sorted(POLICIES)
    for name in policy_names():
        cls = policy_class(name)
        assert issubclass(cls, Policy) and cls.name == name, name
        assert policy_doc(name) and len(policy_doc(name).splitlines()) == 1
    with pytest.raises(UntwineError, match="known policies: .*emap, fge"):
        policy_class("fgee")


def test_the_registry_imports_no_policy_until_asked() -> None:
    code = (
        "import sys, untwine.policies as p; p.policy_names(); "
        "heavy = [m for m in ('torch', 'mujoco', 'untwine.policies.learned', "
        "'untwine.policies.oracle') if m in sys.modules]; print(heavy); assert not heavy"
    )
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True)
    assert r.returncode == 0, r.stdout + r.stderr


@pytest.mark.parametrize("name", [n for n in policy_names() if n not in HARNESS_POLICIES])
def test_policy_keeps_the_protocol(name: str, bin_state: tuple[SimCell, np.ndarray]) -> None:
    cell, state = bin_state
    cell.set_state(state)
    policy = make_policy(name, seed=2)
    policy.reset(2)
    if hasattr(policy, "set_part_weight"):  # a policy that weighs its picks, as bench sets it
        policy.set_part_weight(cell.shapes[0].mass * 9.81)
    locations = cell.part_locations()
    assert policy.next_bin(locations) == "main"  # the buffer bin is empty
    obs = cell.observation("main")
    action = policy.act(obs, cell if policy.needs_state else None)
    assert isinstance(action, Action) and action.bin == "main", name
    assert action.kind in ("pick", "pull", "drop")
    d = policy.last
    assert d.action is action and d.compute_s > 0 and d.height_map is not None
    g = d.grasp
    assert g is not None and obs.roi is not None and obs.roi[int(round(g.v)), int(round(g.u))]
    # a part lies between the open jaws (the mask is the simulator's truth; how near the
    # centre it lies is a matter of grasp quality, not of the protocol)
    assert obs.mask is not None
    vv, uu = np.nonzero(obs.mask >= 0)
    near = np.hypot(uu - g.u, vv - g.v).min() * float(d.height_map.pixel_size)
    assert near < 0.5 * g.width, (name, near)

    # it takes the record of what the action did, and acts again afterwards
    outcome = cell.execute(action)
    rec = AttemptRecord(
        "contract",
        0,
        action.kind,
        len(outcome.transported),
        outcome.failure,
        outcome.duration_s,
        d.compute_s,
        "main",
        grasp=g.to_dict(),
        action=action.to_dict(),
        moved=list(outcome.moved),
    )
    policy.observe_outcome(rec)
    assert policy.follow_up(outcome) is None  # chapter 3's policies: one primitive an attempt
    policy.act(cell.observation(policy.next_bin(cell.part_locations())), cell)

    # an empty bin: nothing to grasp, no action (and no exception)
    empty = cell.observation("goal" if "goal" not in cell.part_locations() else "buffer")
    assert policy.act(empty, cell if policy.needs_state else None) is None, name


@pytest.mark.parametrize("name", ["fge", "oracle_pdp", "pdp"])
def test_policy_runs_in_the_episode_loop(name: str, bin_state: tuple[SimCell, np.ndarray]) -> None:
    cell, state = bin_state
    cell.set_state(state)
    policy = make_policy(name, seed=0)
    records = run_attempts(cell, policy, EpisodeHooks(), "loop", 3, "gripper")
    assert [r.index for r in records] == [0, 1, 2]
    assert all(r.kind in ("pick", "drop", "pull") and r.grasp is not None for r in records)
