"""The pick / drop / pull logic of picknet, pd and pdp, with stand-in networks."""

from __future__ import annotations

import numpy as np
import pytest

from untwine.cell import AttemptRecord, Observation
from untwine.errors import UntwineError
from untwine.learn.infer import PickPrediction, PullChoice
from untwine.policies import make_policy
from untwine.policies.base import Policy
from untwine.policies.learned import PDPolicy, PDPPolicy, PickNetPolicy
from untwine.vision.depth import DepthFrame
from untwine.vision.fge import FGEConfig
from untwine.vision.synthetic import random_scene


class _Maps:
    """A stand-in PickNet returning fixed maximum levels for PickMap and SepMap, and
    (``liftable``) a decision head's probability."""

    def __init__(self, pick: float, sep: float, liftable: float | None = None) -> None:
        self.pick, self.sep, self.liftable = pick, sep, liftable

    def predict(self, hmap):
        h = (np.nan_to_num(hmap.data) > 0.003).astype(np.float32)
        return PickPrediction(self.pick * h, self.sep * h, self.liftable)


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


@pytest.mark.parametrize(("liftable", "kind"), [(0.8, "pick"), (0.7, "pick"), (0.3, "drop")])
def test_a_decision_head_decides_whatever_the_maxima_say(
    obs: Observation, liftable: float, kind: str
) -> None:
    p = _make(PDPolicy, 0.2, 0.9)  # the maxima alone would drop
    p.picknet = _Maps(0.2, 0.9, liftable)
    a = p.act(obs)
    assert a is not None and a.kind == kind and p.last.info["liftable"] == liftable
    p.picknet = _Maps(0.9, 0.2, liftable)  # ... and would pick
    a = p.act(obs)
    assert a is not None and a.kind == kind


@pytest.mark.parametrize("cls", [PDPolicy, PDPPolicy])
@pytest.mark.parametrize(
    ("liftable", "main", "buffer"),
    [(0.75, "pick", "pick"), (0.6, "drop", "pick"), (0.5, "drop", "pick")],
)
def test_the_main_bin_asks_the_head_for_more_than_the_buffer_bin(
    obs: Observation, cls: type, liftable: float, main: str, buffer: str
) -> None:
    assert cls.main_pick_threshold == 0.7 and cls.buffer_pick_threshold == 0.5
    p = _make(cls, 0.9, 0.2)  # the maps alone would pick
    p.picknet = _Maps(0.9, 0.2, liftable)
    a = p.act(obs)
    assert a is not None and a.kind == main and a.bin == "main"
    a = p.act(Observation(frame=obs.frame, bin="buffer"))
    assert a is not None and a.kind == buffer and a.bin == "buffer"


@pytest.mark.parametrize("bad", [-0.1, 1.5, float("nan")])
def test_a_pick_threshold_outside_0_1_is_refused(bad: float) -> None:
    with pytest.raises(UntwineError, match="main_pick_threshold is a probability"):
        make_policy("pd", main_pick_threshold=bad)
    with pytest.raises(UntwineError, match="buffer_pick_threshold is a probability"):
        make_policy("pdp", buffer_pick_threshold=bad)


def test_the_pick_thresholds_are_settings_of_the_policy() -> None:
    p = make_policy("pdp", main_pick_threshold=0.6, buffer_pick_threshold=0.4)
    assert (p.main_pick_threshold, p.buffer_pick_threshold) == (0.6, 0.4)
    assert make_policy("pd").main_pick_threshold == 0.7
    assert make_policy("pdp", pull_min_liftable=0.25).pull_min_liftable == 0.25
    assert make_policy("pdp_r").pull_min_liftable == 0.35
    with pytest.raises(UntwineError, match="pull_min_liftable is a probability"):
        make_policy("pdp", pull_min_liftable=1.2)


@pytest.mark.parametrize("cls", [PDPolicy, PDPPolicy])
def test_pd_and_pdp_drops_and_the_pick_after_three_drops_shake_their_load(
    obs: Observation, cls: type
) -> None:
    assert (cls.drop_shake, cls.doubt_shake) == (4, 16)
    p = _make(cls, 0.2, 0.9)
    a = p.act(obs)
    assert a is not None and a.kind == "drop" and a.shake == 4 and p.last.action == a
    p.drop_shake = 0
    a = p.act(obs)
    assert a is not None and a.kind == "drop" and a.shake == 0
    for _ in range(3):
        p.observe_outcome(AttemptRecord("e", 0, "drop", 2, None, 1.0, 0.0))
    a = p.act(obs)  # the pick after three drops in a row shakes longer
    assert a is not None and a.kind == "pick" and a.shake == 16 and p.last.action == a
    p.doubt_shake = 0
    a = p.act(obs)
    assert a is not None and a.kind == "pick" and a.shake == 0
    p.doubt_shake = 16
    p.observe_outcome(AttemptRecord("e", 0, "pick", 1, None, 1.0, 0.0))
    p.picknet = _Maps(0.9, 0.2)
    a = p.act(obs)  # a pick the maps chose, with no drops before it, does not shake
    assert a is not None and a.kind == "pick" and a.shake == 0


@pytest.mark.parametrize("setting", ["drop_shake", "doubt_shake"])
def test_the_shakes_are_settings_and_bad_ones_are_refused(setting: str) -> None:
    assert getattr(make_policy("pd", **{setting: 0}), setting) == 0
    assert getattr(make_policy("pdp_r", **{setting: 6}), setting) == 6
    assert getattr(make_policy("oracle_pdp", **{setting: 2}), setting) == 2
    for bad, message in ((-1, "0-20 cycles"), (21, "0-20 cycles"), (2.5, "whole number")):
        with pytest.raises(UntwineError, match=f"{setting} .*{message}"):
            make_policy("pdp", **{setting: bad})


def test_weights_without_a_head_decide_by_the_maxima_in_both_bins(obs: Observation) -> None:
    for pick, sep, kind in ((0.6, 0.5, "pick"), (0.5, 0.6, "drop")):
        p = _make(PDPolicy, pick, sep)
        for b in ("main", "buffer"):
            a = p.act(Observation(frame=obs.frame, bin=b))
            assert a is not None and a.kind == kind


@pytest.mark.parametrize(
    ("liftable", "kind"),
    [(None, "pull"), (0.45, "pull"), (0.35, "pull"), (0.3, "drop"), (0.1, "drop")],
)
def test_pdp_pulls_only_where_the_head_sees_a_part_a_pull_could_free(
    obs: Observation, liftable: float | None, kind: str
) -> None:
    assert PDPPolicy.pull_min_liftable == 0.35
    p = _make(PDPPolicy, 0.2, 0.9)
    p.picknet = _Maps(0.2, 0.9, liftable)  # all below 0.5: separate
    buffer = Observation(frame=obs.frame, bin="buffer")
    a = p.act(buffer)
    assert a is not None and a.kind == kind and a.bin == "buffer"
    assert ("pull" in p.last.maps) == (kind == "pull")  # PullNet asked only when worth it
    assert a.shake == (16 if kind == "pull" else 4)  # a pull shakes what it drags out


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


# Exact cases for the survivors of policies/learned.py's mutation run (issue 18): two bars
# A (left) and B (right), stand-in maps that tell them apart, the pull's region and spot.

PS = 0.001


def _two_bars() -> DepthFrame:
    d = np.zeros((160, 200), np.float32)
    d[60:100, 40:46] = 0.005  # A: 6 mm wide, 5 mm high, along v
    d[60:100, 150:156] = 0.005  # B
    return DepthFrame(d, pixel_size=PS)


def _on(g, cols: tuple[int, int]) -> bool:  # noqa: ANN001
    return g is not None and cols[0] - 1 <= g.u <= cols[1] + 1


A, B = (40, 46), (150, 156)


class _Split:
    """A stand-in PickNet: PickMap ``pick`` on bar A, SepMap ``sep`` on bar B."""

    def __init__(self, pick: float, sep: float) -> None:
        self.pick, self.sep = pick, sep

    def predict(self, hmap):  # noqa: ANN001
        p = np.zeros(hmap.shape, np.float32)
        s = np.zeros(hmap.shape, np.float32)
        p[60:100, 40:46] = self.pick
        s[60:100, 150:156] = self.sep
        return PickPrediction(p, s, None)


def _split(cls, pick: float, sep: float):  # noqa: ANN001
    p = _make(cls, pick, sep)
    p.picknet = _Split(pick, sep)
    return p


def test_pd_picks_on_a_tie_and_on_sepmap_when_pickmap_is_empty() -> None:
    obs = Observation(frame=_two_bars())
    p = _split(PDPolicy, 0.5, 0.5)
    assert p.act(obs).kind == "pick" and _on(p.last.grasp, A)  # type: ignore[union-attr]
    p = _split(PDPolicy, 0.5, 0.9)
    p.drops = 3  # three drops: a pick, where PickMap points
    assert p.act(obs).kind == "pick" and _on(p.last.grasp, A)  # type: ignore[union-attr]
    p = _split(PDPolicy, 0.0, 0.9)
    p.drops = 3  # PickMap empty: the pick goes where SepMap points
    assert p.act(obs).kind == "pick" and _on(p.last.grasp, B)  # type: ignore[union-attr]


def test_the_maps_are_cut_to_the_grasp_region_and_kept_in_the_decision() -> None:
    roi = np.zeros((160, 200), bool)
    roi[:, 100:] = True  # B only
    obs = Observation(frame=_two_bars(), roi=roi)
    p = _split(PDPolicy, 0.9, 0.4)
    p.act(obs)
    d = p.last
    assert set(d.maps) == {"pick", "sep"} and float(d.maps["pick"].max()) == 0.0
    assert d.info["pick_max"] == 0.0 and d.info["sep_max"] == pytest.approx(0.4)
    assert d.roi is roi and d.height_map is not None and d.height_map.shape == (160, 200)
    assert d.action.kind == "drop" and _on(d.grasp, B)  # type: ignore[union-attr]
    whole = _split(PDPolicy, 0.9, 0.4)
    whole.act(Observation(frame=_two_bars()))
    assert whole.last.info["pick_max"] == pytest.approx(0.9) and _on(whole.last.grasp, A)


def test_the_affordance_s_peak_is_weighted_by_graspability_and_avoids_blocked_pixels() -> None:
    from untwine.policies.learned import grasp_on_affordance
    from untwine.vision.grasp import GripperModel

    hm = _two_bars()
    cfg, gm = FGEConfig(), GripperModel()
    aff = np.zeros(hm.shape, np.float32)
    aff[60:100, 40:46], aff[60:100, 150:156] = 1.0, 0.5
    g, maps = grasp_on_affordance(hm, aff, None, gm, cfg)
    assert _on(g, A) and maps.score.shape == (160, 200)
    blocked = np.zeros(hm.shape, bool)
    blocked[:, :100] = True
    assert _on(grasp_on_affordance(hm, aff, None, gm, cfg, blocked)[0], B)
    nan = aff.copy()
    nan[60:100, 40:46] = np.nan  # unknown affordance counts as none
    assert _on(grasp_on_affordance(hm, nan, None, gm, cfg)[0], B)
    roi = ~blocked
    assert _on(grasp_on_affordance(hm, aff, roi, gm, cfg)[0], B)
    assert grasp_on_affordance(hm, np.zeros(hm.shape, np.float32), None, gm, cfg)[0] is None
    # the policy's gripper decides the opening: a 20 mm jaw, not the default 45 mm
    narrow = GripperModel(max_opening=0.02)
    g = grasp_on_affordance(hm, aff, None, narrow, cfg)[0]
    assert g is not None and g.width <= 0.02
    # equal affordance: the pixel FGE grades higher wins (B made harder: a neighbour)
    hm2 = DepthFrame(hm.data.copy(), pixel_size=PS)
    hm2.data[60:100, 162:168] = 0.012
    even = np.zeros(hm.shape, np.float32)
    even[60:100, 40:46] = even[60:100, 150:156] = 1.0
    g, maps = grasp_on_affordance(hm2, even, None, gm, cfg)
    assert _on(g, A)


def test_the_pull_asks_pullnet_where_no_miss_is_and_marks_its_point() -> None:
    from untwine.vision.depth import DepthFrame as DF

    class _Ask(_PullAt):
        def choose(self, hmap, mask=None):  # noqa: ANN001
            self.mask = mask
            return super().choose(hmap, mask)

    for ps, r in ((0.001, 4), (0.0005, 8), (0.004, 2)):
        frame = DF(_two_bars().data, pixel_size=ps)
        p = _split(PDPPolicy, 0.2, 0.9)
        p.pullnet = _Ask(43.0, 80.0, (1.0, 0.0))
        d = p.pull_decision(Observation(frame=frame, bin="buffer"))
        assert d.action is not None and d.action.kind == "pull" and d.grasp is not None
        spot = d.maps["pull"]
        assert spot.dtype == np.float32 and float(spot.max()) == 1.0 and spot[80, 43] == 1.0
        assert spot[80, 43 + r] == 1.0 and spot[80, 43 + r + 1] == 0.0, (ps, r)
        assert p.pullnet.mask is None  # no miss, no region: PullNet looks everywhere
    roi = np.ones((160, 200), bool)
    roi[:, :10] = False
    p = _split(PDPPolicy, 0.2, 0.9)
    p.pullnet = _Ask(43.0, 80.0, (1.0, 0.0))
    p.act(Observation(frame=_two_bars(), bin="buffer", roi=roi))
    assert p.pullnet.mask is roi
    p.misses = {"buffer": [(43.0, 80.0)]}
    p.act(Observation(frame=_two_bars(), bin="buffer", roi=roi))
    m = p.pullnet.mask
    assert not m[80, 43] and not m[0, 0] and m[0, 100]  # the miss's disc and the roi cut
    p.act(Observation(frame=_two_bars(), bin="buffer"))
    assert not p.pullnet.mask[80, 43] and p.pullnet.mask[0, 0]
    # a miss in the other bin does not narrow the buffer's pull
    p.misses = {"main": [(43.0, 80.0)]}
    p.act(Observation(frame=_two_bars(), bin="buffer"))
    assert p.pullnet.mask is None


def test_pdp_loads_the_shipped_pullnet_and_names_a_missing_one(tmp_path) -> None:  # noqa: ANN001
    from untwine.learn.infer import PullNetModel
    from untwine.policies.learned import WEIGHTS, _weights

    p = make_policy("pdp")
    assert isinstance(p.pullnet, PullNetModel) and p.config == FGEConfig()
    with pytest.raises(
        UntwineError,
        match=r"^no trained pullnet weights at .*none.safetensors: train them with "
        r"`untwine train pullnet --data DIR` or pass pullnet=PATH$",
    ):
        make_policy("pdp", pullnet=tmp_path / "none.safetensors")
    assert _weights(None, "picknet") == WEIGHTS / "picknet.safetensors"
    with pytest.raises(UntwineError, match=r"aspnet_initial\.safetensors"):
        _weights(None, "aspnet", "aspnet_initial")
    mine = tmp_path / "mine.safetensors"
    mine.write_bytes(b"")
    assert _weights(mine, "picknet") == mine


def test_a_learned_policy_runs_torch_on_one_thread() -> None:
    import torch

    torch.set_num_threads(2)
    make_policy("picknet")
    assert torch.get_num_threads() == 1


# Exact cases for the survivors not pinned after the 2026-12-23 recheck: what the policies
# hand FGE, the region's cut of PickMap, the resampling of a fine affordance, the pull's
# record.


def test_the_affordance_hands_fge_the_gripper_settings_and_region_it_is_given(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    from untwine.policies import learned
    from untwine.vision.grasp import GripperModel

    seen: dict = {}
    real_g, real_m = learned.graspability, learned.grasps_from_maps

    def graspability(hmap, gripper, config, roi):  # noqa: ANN001, ANN202
        seen["graspability"] = (hmap, gripper, config, roi)
        return real_g(hmap, gripper, config, roi)

    def grasps_from_maps(maps, hmap, scale, gripper, config, score):  # noqa: ANN001, ANN202
        seen["grasps"] = (gripper, config)
        return real_m(maps, hmap, scale, gripper, config, score=score)

    monkeypatch.setattr(learned, "graspability", graspability)
    monkeypatch.setattr(learned, "grasps_from_maps", grasps_from_maps)
    hm, gm = _two_bars(), GripperModel(max_opening=0.03)
    cfg = FGEConfig(top_k=7, min_score=0.2, min_contact=0.002)
    roi = np.ones(hm.shape, bool)
    aff = np.zeros(hm.shape, np.float32)
    aff[60:100, 40:46] = 1.0
    g, _ = learned.grasp_on_affordance(hm, aff, roi, gm, cfg)
    assert _on(g, A)
    h, grip, conf, r = seen["graspability"]
    assert h is hm and grip is gm and conf is cfg and r is roi
    grip, conf = seen["grasps"]
    assert grip is gm and conf == FGEConfig(top_k=1, min_score=0.0, min_contact=0.002)


def test_a_one_pixel_affordance_on_a_fine_map_survives_the_resampling() -> None:
    """At 0.4 mm pixels FGE works on 1 mm ones: the affordance is averaged over each work
    pixel's footprint (a lone pixel of 1.0 keeps 0.16 there and beats 0.05 over all of B);
    sampled, it would fall between the samples and B would win."""
    from untwine.policies.learned import grasp_on_affordance
    from untwine.vision.grasp import GripperModel

    d = np.zeros((400, 500), np.float32)
    d[150:250, 100:115] = 0.005  # A: 6 mm wide
    d[150:250, 375:390] = 0.005  # B
    hm = DepthFrame(d, pixel_size=0.0004)
    aff = np.zeros(d.shape, np.float32)
    aff[200, 107] = 1.0
    aff[150:250, 375:390] = 0.05
    g, maps = grasp_on_affordance(hm, aff, None, GripperModel(), FGEConfig())
    assert maps.score.shape == (160, 200)
    assert g is not None and 99 <= g.u <= 116  # on A, in input pixels


class _Spy:
    """Records the arguments of each ``grasp_on_affordance`` call and passes them on."""

    def __init__(self, real) -> None:  # noqa: ANN001
        self.real, self.calls = real, []

    def __call__(self, hmap, affordance, roi, gripper, config, blocked=None):  # noqa: ANN001, ANN204
        self.calls.append((roi, gripper, config, blocked))
        return self.real(hmap, affordance, roi, gripper, config, blocked)


def test_pd_and_pdp_hand_fge_their_gripper_settings_region_and_misses(
    monkeypatch: pytest.MonkeyPatch,
) -> None:
    from untwine.policies import learned
    from untwine.vision.grasp import GripperModel

    spy = _Spy(learned.grasp_on_affordance)
    monkeypatch.setattr(learned, "grasp_on_affordance", spy)
    roi = np.ones((160, 200), bool)
    roi[:, :10] = False
    for cls, bin in ((PDPolicy, "main"), (PDPPolicy, "buffer")):
        p = _split(cls, 0.9, 0.4)  # pd picks on A
        if cls is PDPPolicy:  # pdp pulls in the buffer
            p.picknet, p.pullnet = _Split(0.2, 0.9), _PullAt(43.0, 80.0, (1.0, 0.0))
        p.gripper, p.config = GripperModel(max_opening=0.03), FGEConfig(min_contact=0.002)
        p.misses = {bin: [(150.0, 10.0)]}
        obs = Observation(frame=_two_bars(), bin=bin, roi=roi)
        spy.calls.clear()
        p.act(obs)
        assert p.last.action is not None and p.last.action.kind == (
            "pick" if cls is PDPolicy else "pull"
        )
        r, grip, conf, blocked = spy.calls[0]
        assert r is roi and grip is p.gripper and conf is p.config
        assert blocked is not None and np.array_equal(blocked, p.blocked(bin, obs.height_map()))


def test_pd_s_pickmap_is_cut_to_the_region_that_holds_its_peak() -> None:
    roi = np.zeros((160, 200), bool)
    roi[:, :100] = True  # A only
    p = _split(PDPolicy, 0.9, 0.4)
    p.act(Observation(frame=_two_bars(), roi=roi))
    d = p.last
    assert d.info["pick_max"] == pytest.approx(0.9) and d.info["sep_max"] == 0.0
    assert d.action is not None and d.action.kind == "pick" and _on(d.grasp, A)


def test_the_pull_records_pullnet_s_choice() -> None:
    class _Chosen(_PullAt):
        def choose(self, hmap, mask=None):  # noqa: ANN001
            return PullChoice(self.u, self.v, self.direction, 5, 0.375, np.zeros((8, 4, 4)))

    p = _split(PDPPolicy, 0.2, 0.9)
    p.pullnet = _Chosen(43.0, 80.0, (1.0, 0.0))
    d = p.pull_decision(Observation(frame=_two_bars(), bin="buffer"))
    assert d.info["pull_index"] == 5 and d.info["pull_score"] == 0.375
