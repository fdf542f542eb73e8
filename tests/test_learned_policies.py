"""The pick / drop / pull logic of picknet, pd and pdp, with stand-in networks."""

from __future__ import annotations

import numpy as np
import pytest

from untwine.cell import AttemptRecord, Observation
from untwine.errors import UntwineError
from untwine.learn.infer import PullChoice
from untwine.policies import make_policy
from untwine.policies.base import Policy
from untwine.policies.learned import PDPolicy, PDPPolicy, PickNetPolicy
from untwine.vision.fge import FGEConfig
from untwine.vision.synthetic import random_scene


class _Maps:
    """A stand-in PickNet returning fixed maximum levels for PickMap and SepMap."""

    def __init__(self, pick: float, sep: float) -> None:
        self.pick, self.sep = pick, sep

    def maps(self, hmap):
        h = np.nan_to_num(hmap.data) > 0.003
        return self.pick * h.astype(np.float32), self.sep * h.astype(np.float32)


class _Pull:
    def choose(self, hmap, mask=None):
        v, u = np.argwhere(np.nan_to_num(hmap.data) > 0.003)[0]
        return PullChoice(float(u), float(v), (1.0, 0.0), 0, 0.9, np.zeros((8, 4, 4)))


def _make(cls, pick: float, sep: float):
    """A learned policy whose networks are stand-ins (no weights needed)."""
    p = cls.__new__(cls)
    Policy.__init__(p)
    p.config, p.picknet, p.pullnet, p.drops = FGEConfig(), _Maps(pick, sep), _Pull(), 0
    p.stuck = set()
    return p


@pytest.fixture(scope="module")
def obs() -> Observation:
    frame, _ = random_scene(3, n_parts=6, size=(200, 200), pixel_size=0.001)
    return Observation(frame=frame, bin="main")


def test_picknet_always_picks(obs: Observation) -> None:
    a = _make(PickNetPolicy, 0.2, 0.9).act(obs)
    assert a is not None and a.kind == "pick"


def test_pd_drops_when_sepmap_wins_then_picks_after_three_drops(obs: Observation) -> None:
    p = _make(PDPolicy, 0.2, 0.9)
    for _ in range(3):
        a = p.act(obs)
        assert a is not None and a.kind == "drop"
        p.observe_outcome(AttemptRecord("e", 0, "drop", 2, None, 1.0, 0.0))
    a = p.act(obs)
    assert a is not None and a.kind == "pick"


def test_pd_picks_when_pickmap_wins(obs: Observation) -> None:
    a = _make(PDPolicy, 0.9, 0.2).act(obs)
    assert a is not None and a.kind == "pick"


def test_pdp_pulls_in_the_buffer_and_drops_in_the_main_bin(obs: Observation) -> None:
    p = _make(PDPPolicy, 0.2, 0.9)
    a = p.act(obs)
    assert a is not None and a.kind == "drop"
    buffer = Observation(frame=obs.frame, bin="buffer")
    a = p.act(buffer)
    assert a is not None and a.kind == "pull" and a.bin == "buffer"
    # the pull points along +u of the image, which is world +x for this height map
    assert abs(np.cos(a.pull_angle) - 1.0) < 1e-6


def test_buffer_first() -> None:
    p = _make(PDPolicy, 0.2, 0.9)
    assert p.next_bin(["main", "buffer", "goal"]) == "buffer"
    assert p.next_bin(["main", "goal"]) == "main"


def test_missing_weights_is_a_clear_error(tmp_path) -> None:
    with pytest.raises(UntwineError, match="untwine train picknet"):
        make_policy("picknet", picknet=tmp_path / "none.safetensors")


def test_learned_policies_avoid_their_misses(obs: Observation) -> None:
    from untwine.policies.base import MISS_RADIUS

    p = _make(PickNetPolicy, 0.9, 0.1)
    p.act(obs)
    g = p.last.grasp
    assert g is not None
    p.observe_outcome(AttemptRecord("e", 0, "pick", 0, "A", 1.0, 0.0, "main", grasp=g.to_dict()))
    p.act(obs)
    again = p.last.grasp
    assert again is not None
    assert np.hypot(again.u - g.u, again.v - g.v) * obs.frame.pixel_size > MISS_RADIUS
    # a miss in the buffer bin does not block the main bin
    p.misses = {"buffer": [(g.u, g.v)]}
    p.act(obs)
    assert p.last.grasp is not None and (p.last.grasp.u, p.last.grasp.v) == (g.u, g.v)


def test_a_buffer_without_a_grasp_sends_the_policy_back_to_the_main_bin() -> None:
    p = _make(PDPolicy, 0.9, 0.1)
    both = ["main", "buffer", "goal"]
    assert p.next_bin(both) == "buffer"
    p.observe_outcome(AttemptRecord("e", 0, None, 0, "A", 0.0, 0.0, "buffer"))
    assert p.next_bin(both) == "main"
    assert p.next_bin(["buffer", "goal"]) == "buffer"  # nowhere else to go
    p.observe_outcome(AttemptRecord("e", 1, "pick", 1, None, 1.0, 0.0, "main", moved=[2]))
    assert p.next_bin(both) == "buffer"


@pytest.mark.parametrize("goal", ["pick", "pull"])
def test_a_pick_or_pull_starts_the_drop_count_again(obs: Observation, goal: str) -> None:
    """Two drops, then a goal attempt: the next three decisions are drops again."""
    p = _make(PDPolicy, 0.2, 0.9)
    for _ in range(2):
        assert p.act(obs).kind == "drop"  # type: ignore[union-attr]
        p.observe_outcome(AttemptRecord("e", 0, "drop", 2, None, 1.0, 0.0, moved=[1, 2]))
    p.observe_outcome(AttemptRecord("e", 2, goal, 1, None, 1.0, 0.0, moved=[1]))
    kinds = []
    for _ in range(4):
        kinds.append(p.act(obs).kind)  # type: ignore[union-attr]
        p.observe_outcome(AttemptRecord("e", 0, kinds[-1], 2, None, 1.0, 0.0, moved=[1, 2]))
    assert kinds == ["drop", "drop", "drop", "pick"]


def test_pdp_drops_in_the_buffer_when_fge_finds_no_grasp_at_the_pull_point(
    obs: Observation,
) -> None:
    p = _make(PDPPolicy, 0.2, 0.9)
    floor = np.argwhere(np.nan_to_num(obs.frame.data) == 0)[0]  # a bare floor pixel
    p.pullnet = _PullAt(float(floor[1]), float(floor[0]), (1.0, 0.0))
    a = p.act(Observation(frame=obs.frame, bin="buffer"))
    assert a is not None and a.kind == "drop" and a.bin == "buffer"
    assert "pull" in p.last.maps  # PullNet was asked, and its point had no grasp


class _PullAt:
    """A stand-in PullNet: a fixed point and pixel direction."""

    def __init__(self, u: float, v: float, direction: tuple[float, float]) -> None:
        self.u, self.v, self.direction = u, v, direction

    def choose(self, hmap, mask=None):
        return PullChoice(self.u, self.v, self.direction, 0, 0.9, np.zeros((8, 4, 4)))


@pytest.mark.parametrize(
    ("direction", "angle"),
    [
        ((1.0, 0.0), 0.0),
        ((0.0, 1.0), -np.pi / 2),
        ((-1.0, 1.0), -3 * np.pi / 4),
        ((0.0, -1.0), np.pi / 2),
    ],
)
def test_pdp_pull_angle_follows_the_pixel_direction(
    obs: Observation, direction: tuple[float, float], angle: float
) -> None:
    """Height-map pixels: +u is world +x, +v is world -y (rows run down the image)."""
    p = _make(PDPPolicy, 0.2, 0.9)
    v, u = np.argwhere(np.nan_to_num(obs.frame.data) > 0.003)[0]
    p.pullnet = _PullAt(float(u), float(v), direction)
    a = p.act(Observation(frame=obs.frame, bin="buffer"))
    assert a is not None and a.kind == "pull"
    assert np.cos(a.pull_angle - angle) == pytest.approx(1.0, abs=1e-9)
