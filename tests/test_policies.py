"""The policy registry and the analytic policies on a synthetic observation."""

from __future__ import annotations

import numpy as np
import pytest

from untwine.cell import Observation
from untwine.errors import UntwineError
from untwine.policies import make_policy, policy_names
from untwine.vision.synthetic import random_scene


def test_registry_lists_known_names_on_error() -> None:
    names = policy_names()
    assert {"fge", "emap", "random"} <= set(names)
    with pytest.raises(UntwineError, match="known policies: .*fge"):
        make_policy("no_such_policy")


@pytest.mark.parametrize("name", ["fge", "emap", "random"])
def test_policies_pick_inside_the_roi(name: str) -> None:
    frame, _ = random_scene(5, n_parts=8, size=(240, 240), pixel_size=0.001)
    roi = np.zeros(frame.shape, bool)
    roi[40:200, 40:200] = True
    policy = make_policy(name, seed=1)
    action = policy.act(Observation(frame=frame, roi=roi))
    assert action is not None and action.kind == "pick"
    g = policy.last.grasp
    assert g is not None and roi[int(round(g.v)), int(round(g.u))]
    assert policy.last.compute_s > 0
    assert policy.last.maps or name == "random"
    # the action's world point is the grasp's
    p = frame.to_world(np.array(g.u), np.array(g.v), np.array(g.height))
    np.testing.assert_allclose([action.x, action.y, action.z], p, atol=1e-6)


def test_random_policy_is_seeded() -> None:
    frame, _ = random_scene(6, n_parts=8, size=(200, 200), pixel_size=0.001)
    obs = Observation(frame=frame)
    a = [make_policy("random", seed=3).act(obs) for _ in range(2)]
    assert a[0] == a[1]


@pytest.mark.parametrize("name", ["fge", "emap", "random"])
def test_a_miss_is_not_tried_again_until_something_moves(name: str) -> None:
    from untwine.cell import AttemptRecord
    from untwine.policies.base import MISS_RADIUS

    frame, _ = random_scene(5, n_parts=8, size=(220, 220), pixel_size=0.001)
    obs = Observation(frame=frame, bin="main")
    policy = make_policy(name, seed=0)
    first = policy.act(obs)
    g = policy.last.grasp
    assert first is not None and g is not None
    miss = AttemptRecord("e", 0, "pick", 0, "A", 1.0, 0.0, "main", grasp=g.to_dict())
    policy.observe_outcome(miss)
    for _ in range(3):
        policy.rng = np.random.default_rng(0)  # random: same draw, the miss must still be avoided
        policy.act(obs)
        again = policy.last.grasp
        if again is None:
            break
        assert np.hypot(again.u - g.u, again.v - g.v) * 0.001 > MISS_RADIUS
    moved = AttemptRecord("e", 1, "pick", 1, None, 1.0, 0.0, "main", grasp=g.to_dict(), moved=[3])
    policy.observe_outcome(moved)
    assert policy.misses == {}
    policy.reset(0)
    policy.act(obs)
    assert policy.last.grasp is not None
