"""The policy base classes on their own: seeding, misses and their discs, timing, buffer state."""

from __future__ import annotations

import time
from types import SimpleNamespace

import numpy as np

from untwine.cell import AttemptRecord
from untwine.policies.base import MISS_RADIUS, BufferPolicy, Decision, Policy
from untwine.vision.grasp import Grasp, GripperModel


class _Stub(Policy):
    def decide(self, obs, cell=None) -> Decision:  # noqa: ANN001
        self.seen = (obs, cell)
        time.sleep(0.01)
        return Decision(info={"n": 1})


class _Buffer(BufferPolicy):
    def decide(self, obs, cell=None) -> Decision:  # noqa: ANN001
        return Decision()


def _miss(p: Policy, u: float, v: float, bin: str = "main") -> None:
    p.observe_outcome(AttemptRecord("e", 0, "pick", 0, "A", 1.0, 0.0, bin, grasp={"u": u, "v": v}))


def test_defaults_seed_and_reset() -> None:
    p = _Stub()
    assert p.gripper == GripperModel() and isinstance(p.last, Decision) and p.last.action is None
    assert p.next_bin(["buffer", "main"]) == "main"
    narrow = GripperModel(max_opening=0.03)
    assert _Stub(gripper=narrow).gripper is narrow
    assert p.rng.random() == np.random.default_rng(0).random()
    _miss(p, 5, 5)
    p.reset(seed=7)
    assert p.misses == {} and p.rng.random() == np.random.default_rng(7).random()
    ahead = np.random.default_rng(7)
    ahead.random()
    p.reset()  # no seed: the generator goes on where it was
    assert p.rng.random() == ahead.random()


def test_blocked_is_the_union_of_discs_of_miss_radius() -> None:
    p = _Stub()
    hmap = SimpleNamespace(pixel_size=0.001, shape=(60, 80))
    assert p.blocked("main", hmap) is None
    _miss(p, 20, 20)
    _miss(p, 60, 40)
    r = MISS_RADIUS / 0.001  # 10 px
    m = p.blocked("main", hmap)
    assert m is not None and m.shape == (60, 80)
    vv, uu = np.mgrid[0:60, 0:80]
    want = ((uu - 20) ** 2 + (vv - 20) ** 2 <= r * r) | ((uu - 60) ** 2 + (vv - 40) ** 2 <= r * r)
    np.testing.assert_array_equal(m, want)
    assert m[20, 30] and not m[20, 31] and m[27, 27] and not m[27, 28] and m[40, 50]
    assert p.blocked("buffer", hmap) is None
    coarse = SimpleNamespace(pixel_size=0.002, shape=(60, 80))  # 5 px
    assert int(p.blocked("main", coarse)[20].sum()) == 11  # row 20: u 15..25
    unknown = SimpleNamespace(pixel_size=None, shape=(60, 80))  # taken as 1 mm pixels
    np.testing.assert_array_equal(p.blocked("main", unknown), want)


def test_allowed_keeps_grasps_outside_every_disc() -> None:
    p = _Stub()
    hmap = SimpleNamespace(pixel_size=0.001, shape=(100, 100))

    def ok(du: float, dv: float) -> bool:
        return p.allowed("main", Grasp(50 + du, 50 + dv, 0.0, 0.02, 0.003, 1.0), hmap)

    assert ok(0, 0)  # no miss yet
    _miss(p, 50, 50)
    assert not ok(0, 0) and not ok(6, 8) and not ok(-10, 0)  # 10 px: on the circle is out
    assert ok(8, 7) and ok(-8, 7) and ok(0, -11) and ok(10.1, 0)
    assert p.allowed("buffer", Grasp(50, 50, 0.0, 0.02, 0.003, 1.0), hmap)


def test_act_times_the_decision_and_passes_the_cell() -> None:
    p = _Stub()
    cell = object()
    assert p.act("obs", cell) is None  # type: ignore[arg-type]
    assert p.seen == ("obs", cell) and p.last.info == {"n": 1}
    assert 0.01 <= p.last.compute_s < 1.0


def test_buffer_policy_reset_forgets_drops_and_stuck_bins() -> None:
    p = _Buffer(seed=3)
    p.observe_outcome(AttemptRecord("e", 0, "drop", 1, None, 1.0, 0.0, moved=[1]))
    p.observe_outcome(AttemptRecord("e", 1, None, 0, "A", 0.0, 0.0, "buffer"))
    assert p.drops == 1 and p.stuck == {"buffer"}
    p.reset(seed=4)
    assert p.drops == 0 and p.stuck == set() and p.misses == {}
    assert p.rng.random() == np.random.default_rng(4).random()
    p.observe_outcome(AttemptRecord("e", 0, "drop", 1, None, 1.0, 0.0, moved=[1]))
    assert p.drops == 1
