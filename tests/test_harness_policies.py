"""Chapter 4's harness policies: the baselines DL / TFS / RAND and ASPNet with
action-grasp inference, on a synthetic observation (no simulator needed)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest

from untwine.cell import HARNESS_ACTIONS, Observation
from untwine.errors import UntwineError
from untwine.policies import make_policy
from untwine.policies.harness import TYPICAL_OF, candidates
from untwine.policies.registry import needs_torch
from untwine.vision.fge import FGEConfig, graspability, grasps_from_maps
from untwine.vision.grasp import GripperModel
from untwine.vision.refine import RefineConfig, pads_hold, snug, typical_rod_width
from untwine.vision.synthetic import random_scene


def _obs(seed: int = 4) -> Observation:
    frame, _ = random_scene(seed, n_parts=8, size=(240, 240), pixel_size=0.001)
    return Observation(frame=frame)


def test_candidates_are_spaced_ranked_and_refined() -> None:
    obs = _obs()
    hmap, grasps, actions, rank = candidates(obs, 5, GripperModel(), refine=RefineConfig())
    assert 2 <= len(grasps) <= 5 and len(actions) == len(grasps)
    assert rank.shape[:2] != (0, 0)
    for i, a in enumerate(actions):
        assert a.kind == "a_dl"
        for b in actions[:i]:
            assert np.hypot(a.x - b.x, a.y - b.y) >= 0.03 - 1e-9
    # snug grasps first, then those whose pads hold, then the rest; FGE's order in each
    refine = RefineConfig()
    maps, scale, _ = graspability(hmap, GripperModel(), FGEConfig())
    ranked = grasps_from_maps(maps, hmap, scale, GripperModel(), FGEConfig())
    typical = typical_rod_width(ranked[:TYPICAL_OF], hmap, refine)
    tiers = [
        0
        if snug(g, hmap, typical, refine) and pads_hold(g, hmap, None, refine)
        else 1
        if pads_hold(g, hmap, None, refine)
        else 2
        for g in grasps
    ]
    assert tiers == sorted(tiers) and tiers[0] == 0
    for t in set(tiers):
        scores = [g.score for g, k in zip(grasps, tiers, strict=True) if k == t]
        assert scores == sorted(scores, reverse=True)


@pytest.mark.parametrize(("name", "kind"), [("dl", "a_dl"), ("tfs", "a_tfs")])
def test_baselines_use_the_top_grasp_with_their_action(name: str, kind: str) -> None:
    obs = _obs()
    policy = make_policy(name)
    a = policy.act(obs)
    assert a is not None and a.kind == kind
    _, grasps, actions, _ = candidates(obs, 1, policy.gripper, refine=policy.refine)
    assert (a.x, a.y, a.z, a.yaw) == (actions[0].x, actions[0].y, actions[0].z, actions[0].yaw)
    assert not needs_torch(name)


def test_random_action_is_seeded_and_varies() -> None:
    obs = _obs()
    kinds = [make_policy("rand", seed=s).act(obs).kind for s in range(8)]
    assert set(kinds) <= set(HARNESS_ACTIONS) and len(set(kinds)) >= 3
    assert kinds == [make_policy("rand", seed=s).act(obs).kind for s in range(8)]


torch = pytest.importorskip("torch")


def _weights(tmp_path: Path, bias: float) -> Path:
    """An ASPNet checkpoint whose every score is sigmoid(bias + a per-action offset)."""
    from untwine.learn.aspnet import KIND, ASPNet
    from untwine.learn.checkpoint import save_checkpoint

    net = ASPNet(width=4)
    first, last = net.head[0], net.head[-1]
    act_at = first.in_features - net.config["action_units"]  # the action features, last
    with torch.no_grad():
        for layer in (net.action_fc[0], first, last):
            layer.weight.zero_()
            layer.bias.zero_()
        for k in range(7):  # one-hot -> hidden unit k -> the logit, weighted by k
            net.action_fc[0].weight[k, k] = 1.0
            first.weight[k, act_at + k] = 1.0
            last.weight[0, k] = float(k)
        last.bias.fill_(bias)
    path = tmp_path / "aspnet.safetensors"
    save_checkpoint(path, net, {"kind": KIND, "size": 64, "network": net.config})
    return path


def test_aspnet_policy_takes_the_simplest_action_above_threshold(tmp_path: Path) -> None:
    # scores sigmoid(-2.5 + k): below 0.5 for k <= 2, above from a_f (k = 3) on
    policy = make_policy("asp_fm", aspnet=_weights(tmp_path, -2.5), grasps=4)
    a = policy.act(_obs())
    assert a is not None and a.kind == "a_f"
    info = policy.last.info
    assert info["complexity"] == 3 and not info["fallback"]
    assert np.array(info["scores"]).shape == (len(policy.last.candidates), 7)
    # every grasp scores alike here, so the tie goes to the best FGE grasp
    assert policy.last.grasp.score == max(g.score for g in policy.last.candidates)


def test_aspnet_policy_falls_back_to_a_tfs(tmp_path: Path) -> None:
    policy = make_policy("asp_fm", aspnet=_weights(tmp_path, -20.0))
    assert policy.act(_obs()).kind == "a_tfs"
    assert policy.last.info["fallback"]


def test_aspnet_policy_without_weights_says_how_to_train(tmp_path: Path) -> None:
    with pytest.raises(UntwineError, match="untwine train aspnet"):
        make_policy("asp_fm", aspnet=tmp_path / "none.safetensors")
    assert needs_torch("asp_fm")


@pytest.fixture(scope="module")
def harness_cell():  # noqa: ANN201
    from untwine.sim import SimCell

    cell = SimCell()
    cell.reset(["harness_45:2"], seed=5)
    yield cell, cell.get_state()
    cell.close()


@pytest.mark.parametrize("name", ["dl", "asp_fm_r", "lift_g", "ours_g", "circle_a", "ours_a"])
def test_harness_policy_keeps_the_protocol(name: str, harness_cell, tmp_path: Path) -> None:  # noqa: ANN001
    from untwine.policies.registry import HARNESS_POLICIES

    assert name in HARNESS_POLICIES
    cell, state = harness_cell
    cell.set_state(state)
    aspnet = name.startswith("asp") or name.endswith("_a")
    kw = {"aspnet": _weights(tmp_path, 0.0)} if aspnet else {}
    policy = make_policy(name, seed=1, **kw)
    obs = cell.observation("main")
    action = policy.act(obs)
    kinds = ("loop",) if name.startswith("ours") else tuple(HARNESS_ACTIONS)
    assert action is not None and action.kind in kinds and action.bin == "main"
    g = policy.last.grasp
    assert obs.roi is not None and obs.roi[int(round(g.v)), int(round(g.u))]
    vv, uu = np.nonzero(obs.mask >= 0)  # a cable lies between the open jaws
    near = np.hypot(uu - g.u, vv - g.v).min() * float(policy.last.height_map.pixel_size)
    assert near < 0.5 * g.width
    assert policy.act(cell.observation("goal")) is None  # nothing there: no action


# ------------------------------------------------------------------ force recovery
W = HARNESS_74 = 0.111 * 9.81


def _trace(*levels: float, n: int = 60, noise: float = 0.02, seed: int = 0) -> np.ndarray:
    rng = np.random.default_rng(seed)
    parts = [np.full(n // len(levels), lv) for lv in levels]
    return np.concatenate(parts) + rng.normal(0, noise, n // len(levels) * len(levels))


@pytest.mark.parametrize(
    ("fz", "recover"),
    [
        (_trace(W), False),  # one harness
        (_trace(2 * W), True),  # two harnesses hang on
        (_trace(2 * W, W, W), False),  # a snag that lets go during the hold
        (_trace(W, 2 * W, 2 * W), True),  # ... or catches during it (the sensor lags 0.25 s)
        (np.r_[_trace(W), [40.0]], False),  # one spike is not a load
        (np.array([]), False),
        (np.array([np.nan, np.nan]), False),
    ],
)
def test_needs_recovery_on_hand_made_traces(fz: np.ndarray, recover: bool) -> None:
    from untwine.cell import needs_recovery

    t = np.arange(fz.size) * 0.02  # a 1.2 s hold sampled at 50 Hz
    assert needs_recovery(t, fz, 1.5 * W) is recover


def test_place_limit_round_trips_and_is_checked() -> None:
    from untwine.cell import Action

    a = Action(kind="a_tfs", x=0.0, y=0.0, z=0.02, place_limit=1.6)
    assert Action.from_dict(a.to_dict()) == a
    assert "place_limit" not in Action(kind="a_dl", x=0.0, y=0.0, z=0.02).to_dict()
    with pytest.raises(UntwineError, match="place limit"):
        Action(kind="a_dl", x=0.0, y=0.0, z=0.02, place_limit=-1.0)


def test_recovery_policy_asks_for_the_force_check(tmp_path: Path) -> None:
    fm = make_policy("asp_fm", aspnet=_weights(tmp_path, 0.0)).act(_obs())
    fm_r = make_policy("asp_fm_r", aspnet=_weights(tmp_path, 0.0)).act(_obs())
    assert fm.place_limit is None
    assert fm_r.place_limit == pytest.approx(1.5 * HARNESS_74)
    assert (fm_r.x, fm_r.y, fm_r.kind) == (fm.x, fm.y, fm.kind)
    with pytest.raises(UntwineError, match="untwine train aspnet"):
        make_policy("asp_im", aspnet=tmp_path / "aspnet_initial.safetensors")


def test_the_cell_puts_a_load_over_the_limit_back(harness_cell) -> None:  # noqa: ANN001
    """The recovery decision is the wrist's: a limit below one harness's weight sends
    whatever was lifted back into the main bin; a limit far above it lets it go on."""
    import dataclasses

    cell, state = harness_cell
    cell.set_state(state)
    a = make_policy("dl").act(cell.observation("main"))
    back = cell.execute(dataclasses.replace(a, place_limit=0.05))
    assert back.info["recovered"] and back.info["fz_lifted"] > 0.05
    assert "goal" not in back.destinations.values() and not back.transported
    cell.set_state(state)
    on = cell.execute(dataclasses.replace(a, place_limit=100.0))
    assert on.info["recovered"] is False and on.transported


def test_aspnet_policy_settings_are_checked_and_its_defaults_kept(tmp_path: Path) -> None:
    w = _weights(tmp_path, 0.0)
    p = make_policy("asp_fm", aspnet=w)
    assert p.n_grasps == 10 and p.p_thld == 0.5 and p.config == FGEConfig()
    assert p.act(_obs()).place_limit is None
    assert make_policy("asp_fm", aspnet=w, grasps=1).n_grasps == 1
    with pytest.raises(
        UntwineError, match=r"^the ASPNet policy needs at least 1 grasp candidate, not 0$"
    ):
        make_policy("asp_fm", aspnet=w, grasps=0)
    with pytest.raises(UntwineError, match=r"^a part weight is a positive number of newtons"):
        make_policy("asp_fm_r", aspnet=w, part_weight=0.0)
    with pytest.raises(UntwineError, match=r"^recover_weights must be above 1 part, got 1.0$"):
        make_policy("asp_fm_r", aspnet=w, recover_weights=1.0)
    r = make_policy("asp_fm_r", aspnet=w, part_weight=1.0, recover_weights=1.5)
    assert r.place_limit == pytest.approx(1.5)
    r.set_part_weight(2.0)  # what a benchmark does with the harness's specified mass
    assert r.act(_obs()).place_limit == pytest.approx(3.0)
    # each ASPNet policy's own default weights file
    with pytest.raises(UntwineError, match=r"aspnet_initial\.safetensors: train them"):
        make_policy("asp_im")


def test_aspnet_policy_decides_on_its_own_candidates_and_keeps_its_maps(tmp_path: Path) -> None:
    """The candidates come from the policy's gripper, FGE settings and refinement: a 25 mm
    jaw opens no wider; the decision keeps the grasp region and the graspability map."""
    w = _weights(tmp_path, 0.0)
    roi = np.ones((240, 240), bool)
    roi[:, :60] = False
    obs = Observation(frame=_obs().frame, roi=roi)
    narrow = make_policy("asp_fm", aspnet=w, gripper=GripperModel(max_opening=0.025))
    narrow.act(obs)
    d = narrow.last
    assert d.roi is roi and set(d.maps) == {"graspability"} and d.candidates
    assert all(g.width <= 0.025 + 1e-9 for g in d.candidates)
    assert all(roi[int(round(g.v)), int(round(g.u))] for g in d.candidates)
    raw = make_policy("asp_fm", aspnet=w, refine=False)
    raw.act(obs)
    fine = make_policy("asp_fm", aspnet=w)
    fine.act(obs)
    assert [g.to_dict() for g in raw.last.candidates] != [g.to_dict() for g in fine.last.candidates]
    few = make_policy("asp_fm", aspnet=w, config=FGEConfig(top_k=2))
    few.act(obs)
    assert len(few.last.candidates) <= 2


def test_aspnet_policy_records_its_choice_and_honours_its_threshold(tmp_path: Path) -> None:
    """Scores sigmoid(-2.5 + k) for the k-th action: at the default threshold 0.5 the first
    above is a_f (k = 3, 0.6225); at 0.7 it is the k = 4 action (0.8176). The decision
    records the action, its score and every score to four decimals."""
    from untwine.learn.asp import ACTIONS

    w = _weights(tmp_path, -2.5)
    policy = make_policy("asp_fm", aspnet=w, grasps=3)
    policy.act(_obs())
    info = policy.last.info
    assert info["action"] == "a_f" == policy.last.action.kind
    assert info["score"] == pytest.approx(1 / (1 + np.exp(-0.5)), abs=1e-6)
    assert info["scores"][0][3] == pytest.approx(0.6225, abs=1e-6)  # rounded to 4 decimals
    high = make_policy("asp_fm", aspnet=w, grasps=3, p_thld=0.7)
    assert high.act(_obs()).kind == ACTIONS[4] and high.last.info["action"] == ACTIONS[4]


def test_aspnet_policy_takes_candidates_with_its_own_gripper(
    tmp_path: Path, monkeypatch: pytest.MonkeyPatch
) -> None:
    from untwine.policies import harness

    seen = []
    real = harness.candidates

    def spy(obs, n, gripper, config=None, refine=None):  # noqa: ANN001, ANN202
        seen.append((n, gripper, config, refine))
        return real(obs, n, gripper, config, refine)

    monkeypatch.setattr(harness, "candidates", spy)
    p = make_policy("asp_fm", aspnet=_weights(tmp_path, 0.0), grasps=3,
                    gripper=GripperModel(max_opening=0.03), config=FGEConfig(top_k=5))  # fmt: skip
    p.act(_obs())
    assert seen == [(3, p.gripper, p.config, p.refine)]
    assert seen[0][1].max_opening == 0.03


def test_the_initial_model_s_missing_weights_say_to_train_aspnet(tmp_path: Path) -> None:
    with pytest.raises(
        UntwineError,
        match=r"^no trained aspnet weights at .*none\.safetensors: train them with "
        r"`untwine train aspnet --data DIR` or pass aspnet=PATH$",
    ):
        make_policy("asp_im", aspnet=tmp_path / "none.safetensors")
