"""Force recovery for rigid parts in a benchmark episode: the part's weight comes from its
data sheet, every goal action is weighed on the wrist, and put-backs are no place attempts."""

from __future__ import annotations

import pytest

from untwine.bench.tasks import EpisodeSpec, G, run_episode
from untwine.sim.parts import get_shape


# bins where the policy lifts a tangle within 8 attempts (since its main bin picks from the
# head's 0.7, pdp_r lifts none in seed 7's bin)
@pytest.mark.parametrize(("policy", "seed"), [("fge_r", 7), ("pdp_r", 2)])
def test_a_weighing_policy_weighs_every_goal_action_against_one_part(
    policy: str, seed: int
) -> None:
    spec = EpisodeSpec(policy, "empty", "c_ring", 0, seed, 8, 8)
    result = run_episode(spec)
    assert result["valid"], result.get("error")
    limit = 1.5 * get_shape("c_ring").mass * G
    goal = [a for a in result["attempts"] if a["kind"] in ("pick", "pull")]
    assert goal, "the episode picked nothing"
    for a in goal:
        assert a["action"]["place_limit"] == pytest.approx(limit)
        assert a["action"].get("recover_bin") == ("buffer" if policy == "pdp_r" else None)
        assert isinstance(a["info"]["recovered"], bool)
        if a["info"]["recovered"]:  # a put-back carried nothing to the goal bin
            assert a["n_transported"] == 0
            # pdp_r drops the tangle into the buffer bin; fge_r puts it back where it was
            assert bool(a["moved"]) == (policy == "pdp_r")
    assert any(a["info"]["recovered"] for a in goal)
    for a in result["attempts"]:
        if a["kind"] == "drop":
            assert "place_limit" not in a["action"]
