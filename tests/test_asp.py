"""Action success prediction: action-grasp inference, algorithm 2, the trial format, ASPNet."""

from __future__ import annotations

import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from untwine.errors import UntwineError
from untwine.learn.asp import (
    ACTIONS,
    COMPLEXITY,
    AspSample,
    action_grasp_inference,
    active_learning,
    initial_selection,
    logical,
    logical_ratios,
    optimal_action,
    predicted_action,
)
from untwine.learn.asp_data import (
    UNTRIED,
    frame_uv,
    load_dataset,
    read_shard,
    split_scenes,
    write_shard,
)
from untwine.learn.samples import Framing


# ------------------------------------------------------------------ action-grasp inference
def test_all_below_threshold_takes_top_fge_grasp_with_a_tfs():
    p = np.full((3, 7), 0.2)
    p[1, 0] = 0.49
    c = action_grasp_inference(p, np.array([0.1, 0.3, 0.9]))
    assert (c.grasp, c.action, c.fallback) == (2, "a_tfs", True)
    assert c.complexity == 6


def test_lowest_complexity_above_threshold_wins_over_higher_scores():
    p = np.full((2, 7), 0.1)
    p[0, 6] = 0.99  # a_tfs, very sure
    p[1, 2] = 0.55  # a_hs, just above
    c = action_grasp_inference(p, np.array([0.9, 0.1]))
    assert (c.grasp, c.action, c.fallback) == (1, "a_hs", False)
    assert c.score == pytest.approx(0.55)


def test_ties_in_complexity_go_to_the_higher_fge_score():
    p = np.full((3, 7), 0.1)
    p[0, 3] = 0.9
    p[2, 3] = 0.6
    c = action_grasp_inference(p, np.array([0.2, 0.5, 0.7]))
    assert (c.grasp, c.action) == (2, "a_f")


def test_threshold_is_inclusive_and_settable():
    p = np.full((1, 7), 0.1)
    p[0, 1] = 0.5
    assert action_grasp_inference(p, np.zeros(1)).action == "a_h"
    assert action_grasp_inference(p, np.zeros(1), p_thld=0.6).fallback


def test_inference_rejects_bad_shapes_with_one_line():
    with pytest.raises(UntwineError, match=r"\(grasps, 7\)"):
        action_grasp_inference(np.zeros((2, 6)), np.zeros(2))
    with pytest.raises(UntwineError, match="2 grasps but 3"):
        action_grasp_inference(np.zeros((2, 7)), np.zeros(3))
    with pytest.raises(UntwineError, match="at least one grasp"):
        action_grasp_inference(np.zeros((0, 7)), np.zeros(0))
    with pytest.raises(UntwineError, match="finite"):
        action_grasp_inference(np.full((1, 7), np.nan), np.zeros(1))


@settings(max_examples=60, deadline=None)
@given(
    st.integers(1, 5).flatmap(
        lambda g: st.tuples(
            st.lists(st.floats(0, 1), min_size=7 * g, max_size=7 * g),
            st.lists(st.floats(0, 1), min_size=g, max_size=g),
        )
    )
)
def test_inference_matches_its_definition(pf):
    flat, fge_l = pf
    p = np.array(flat).reshape(-1, 7)
    fge = np.array(fge_l)
    c = action_grasp_inference(p, fge)
    if (p < 0.5).all():
        assert c.fallback and c.action == "a_tfs" and fge[c.grasp] == fge.max()
        return
    assert p[c.grasp, ACTIONS.index(c.action)] >= 0.5
    lowest = min(COMPLEXITY[a] for g in range(len(p)) for a in range(7) if p[g, a] >= 0.5)
    assert c.complexity == lowest
    rivals = [g for g in range(len(p)) if p[g, COMPLEXITY.tolist().index(lowest)] >= 0.5]
    assert fge[c.grasp] == max(fge[g] for g in rivals)


def test_predicted_action_for_one_grasp():
    row = np.array([0.1, 0.2, 0.7, 0.9, 0.1, 0.1, 0.1])
    assert predicted_action(row) == "a_hs"
    assert predicted_action(np.zeros(7)) == "a_tfs"


# ------------------------------------------------------------------ logical samples
@pytest.mark.parametrize(
    ("action", "success", "predicted", "kind"),
    [
        ("a_f", True, "a_h", "success"),  # redundant success: a simpler action would do
        ("a_f", True, "a_f", "success"),  # equal complexity counts (<=)
        ("a_f", True, "a_tf", None),
        ("a_h", False, "a_f", "failure"),  # failed and the model asks for more
        ("a_h", False, "a_h", None),  # equal complexity is not failure-logical (>)
        ("a_h", False, "a_dl", None),
    ],
)
def test_logical(action, success, predicted, kind):
    assert logical(action, success, predicted) == kind


def test_logical_ratios_count_per_label():
    s = [AspSample(0, 0, "a_f", True), AspSample(0, 0, "a_h", False), AspSample(0, 1, "a_h", True)]
    assert logical_ratios(s, ["a_h", "a_f", "a_tf"]) == (0.5, 1.0)
    assert logical_ratios([], []) == (None, None)


def test_optimal_action_is_the_simplest_success():
    assert optimal_action({"a_dl": False, "a_f": True, "a_h": True}) == "a_h"
    assert optimal_action({"a_dl": False}) is None


# ------------------------------------------------------------------ algorithm 2
def _pool(n_scenes: int = 10) -> tuple[list[AspSample], dict]:
    """Every grasp needs complexity >= its scene's level (scene % 7)."""
    samples, truth = [], {}
    for sc in range(n_scenes):
        level = sc % 7
        truth[(sc, 0)] = {a: COMPLEXITY[k] >= level for k, a in enumerate(ACTIONS)}
        for k, a in enumerate(ACTIONS):
            samples.append(AspSample(sc, 0, a, bool(COMPLEXITY[k] >= level)))
    return samples, truth


def test_initial_selection_is_balanced_and_optimal():
    samples, truth = _pool(21)
    chosen = initial_selection(samples, 2, np.random.default_rng(0), truth)
    per = {a: [samples[i] for i in chosen if samples[i].action == a] for a in ACTIONS}
    assert all(len(v) <= 2 for v in per.values())
    assert sum(len(v) for v in per.values()) >= 10
    for i in chosen:
        s = samples[i]
        best = optimal_action(truth[(s.scene, s.grasp)])
        if s.success:
            assert s.action == best
        else:
            assert COMPLEXITY[ACTIONS.index(s.action)] < COMPLEXITY[ACTIONS.index(best)]


def test_initial_selection_needs_a_positive_size():
    with pytest.raises(UntwineError, match="at least 1"):
        initial_selection(_pool()[0], 0, np.random.default_rng(0))


class _Oracle:
    """A model that predicts each scene's level exactly once it has seen a trial of it."""

    def __init__(self, samples):
        self.samples, self.known, self.fits = samples, set(), []

    def fit(self, train, r):
        self.fits.append((r, len(train)))
        self.known = {self.samples[i].scene for i in train}
        return {"val_loss": 1.0 / (1 + len(train))}

    def predict(self, ids):
        out = []
        for i in ids:
            sc = self.samples[i].scene
            out.append(ACTIONS[sc % 7] if sc in self.known else "a_dl")
        return out


def test_active_learning_moves_only_logical_samples_at_the_ratio():
    samples, _ = _pool(14)
    model = _Oracle(samples)
    rounds = active_learning(samples, [0, 1], model.fit, model.predict, 0.4, seed=3)
    assert rounds[0].train == 2 and rounds[0].moved == 0
    pool = len(samples) - 2
    for r in rounds[1:]:
        assert r.moved <= math.ceil(0.4 * pool)
        assert r.moved == r.moved_success + r.moved_failure
        assert r.train == rounds[r.round - 1].train + r.moved
        pool -= r.moved
        assert r.pool == pool
    assert [f[0] for f in model.fits] == [r.round for r in rounds]


def test_active_learning_stops_when_nothing_is_logical():
    samples = [AspSample(0, 0, "a_tfs", False), AspSample(1, 0, "a_tfs", False)]
    fits = []
    rounds = active_learning(
        samples,
        [0],
        lambda t, r: fits.append(r) or {"val_loss": 1.0},
        lambda ids: ["a_tfs"] * len(ids),
        0.5,
        seed=0,
    )
    assert len(rounds) == 1 and fits == [0]


def test_active_learning_early_stops_on_validation_loss():
    samples, _ = _pool(14)
    losses = iter([1.0, 0.5, 0.6, 0.4])
    rounds = active_learning(
        samples,
        [0],
        lambda t, r: {"val_loss": next(losses)},
        lambda ids: ["a_dl"] * len(ids),
        0.1,
        seed=0,
        patience=1,
    )
    assert [r.round for r in rounds] == [0, 1, 2]


def test_active_learning_resumed_repeats_the_uninterrupted_run():
    samples, _ = _pool(14)
    a = _Oracle(samples)
    full = active_learning(samples, [0, 3], a.fit, a.predict, 0.3, seed=5, max_rounds=4)
    assert len(full) >= 3
    saved = []
    b = _Oracle(samples)
    active_learning(
        samples,
        [0, 3],
        b.fit,
        b.predict,
        0.3,
        seed=5,
        max_rounds=2,
        on_round=lambda r, t: saved.append((r, t)),
    )
    c = _Oracle(samples)
    c.known = {samples[i].scene for i in saved[-1][1]}
    rest = active_learning(
        samples,
        saved[-1][1],
        c.fit,
        c.predict,
        0.3,
        seed=5,
        max_rounds=4,
        done=[r for r, _ in saved],
    )
    assert [(r.round, r.train, r.moved) for r in rest] == [
        (r.round, r.train, r.moved) for r in full
    ]


def test_active_learning_rejects_bad_settings():
    samples, _ = _pool(2)
    with pytest.raises(UntwineError, match="transfer ratio"):
        active_learning(samples, [0], lambda t, r: {}, lambda i: [], 0.0, seed=0)
    with pytest.raises(UntwineError, match="initial training set"):
        active_learning(samples, [], lambda t, r: {}, lambda i: [], 0.5, seed=0)


# ------------------------------------------------------------------ the trial format
def _shard(tmp_path, name="s-000", grasps=None, outcome=None, **meta):
    h = np.zeros((40, 60), np.float32)
    h[10:20, 10:30] = 0.02
    g = np.array([[15.0, 12.0], [40.0, 30.0]] if grasps is None else grasps, np.float32)
    o = np.array(
        [[0, 0, 1, 1, 1, 1, 1], [0, -1, -1, -1, -1, -1, 1]] if outcome is None else outcome,
        np.int8,
    )
    path = tmp_path / f"{name}.npz"
    write_shard(
        path,
        h,
        0.002,
        g,
        np.zeros((len(g), 4)),
        np.linspace(1, 0.5, len(g)),
        o,
        {"name": name, "protocol": "all", **meta},
    )
    return path


def test_shard_round_trip(tmp_path):
    path = _shard(tmp_path, harnesses=12)
    arrays, meta = read_shard(path)
    assert meta["harnesses"] == 12 and meta["protocol"] == "all"
    assert arrays["outcome"].dtype == np.int8 and arrays["outcome"][1, 1] == UNTRIED
    assert arrays["height"].shape == (40, 60)


@pytest.mark.parametrize(
    ("kwargs", "message"),
    [
        ({"grasps": [[70.0, 5.0]], "outcome": [[0] * 7]}, "outside the height map"),
        ({"outcome": [[2] * 7, [0] * 7]}, "-1, 0 or 1"),
        ({"protocol": "some"}, "protocol"),
    ],
)
def test_bad_shards_fail_with_one_line(tmp_path, kwargs, message):
    with pytest.raises(UntwineError, match=message):
        _shard(tmp_path, **kwargs)
    assert not list(tmp_path.glob("*.npz"))  # nothing half-written


def test_unreadable_shard(tmp_path):
    (tmp_path / "x.npz").write_bytes(b"not a zip")
    with pytest.raises(UntwineError, match="not a readable shard"):
        read_shard(tmp_path / "x.npz")


def test_frame_uv_uses_pixel_edges():
    f = Framing.of((40, 60), 30)  # padded to 60 x 60, halved
    uv = frame_uv(f, np.array([[0.0, 0.0], [59.0, 39.0]]))
    # pixel (0, 0) of the crop: sample pixel centre (-0.25, 4.75) at half scale
    assert uv[0] == pytest.approx([(0.5 * 0.5 - 0.5 + 0.5) / 30, ((10 + 0.5) * 0.5) / 30])
    assert uv[1, 0] == pytest.approx(59.5 / 60)


def test_load_dataset_keeps_tried_pairs_only(tmp_path):
    _shard(tmp_path, "a-000")
    _shard(tmp_path, "a-001")
    data = load_dataset(tmp_path, 32)
    assert data.images.shape == (2, 32, 32)
    assert len(data.samples) == 2 * (7 + 2)
    assert data.uv.shape == (18, 2) and np.all((data.uv > 0) & (data.uv < 1))
    truth = data.truth()
    assert truth[(0, 1)] == {"a_dl": False, "a_tfs": True}


def test_load_dataset_errors(tmp_path):
    with pytest.raises(UntwineError, match="no harness-trial shards"):
        load_dataset(tmp_path, 32)
    with pytest.raises(UntwineError, match="no such dataset folder"):
        load_dataset(tmp_path / "missing", 32)


def test_split_scenes_is_disjoint_and_seeded():
    tr, va = split_scenes(10, 0.2, 0)
    assert len(va) == 2 and set(tr) | set(va) == set(range(10)) and not set(tr) & set(va)
    assert split_scenes(10, 0.2, 0) == (tr, va)
    with pytest.raises(UntwineError, match="at least 2 scenes"):
        split_scenes(1, 0.2, 0)


# ------------------------------------------------------------------ exact behaviour (mutants)
def test_predicted_action_honours_the_threshold_and_any_row_type() -> None:
    row = [0, 0, 0, 1, 1, 1, 1]  # ints, a list
    assert predicted_action(row) == "a_f"
    assert predicted_action(np.array([0.1, 0.4, 0.45, 0.6, 0.7, 0.8, 0.9]), p_thld=0.4) == "a_h"


def test_initial_selection_rules_by_hand() -> None:
    truth = {(0, 0): {"a_dl": False, "a_h": False, "a_hs": True, "a_f": True}}
    samples = [
        AspSample(0, 0, "a_dl", False),  # simpler than the optimum, failed: in
        AspSample(0, 0, "a_h", False),  # in
        AspSample(0, 0, "a_hs", True),  # the optimum itself: in
        AspSample(0, 0, "a_f", True),  # redundant success: out
        AspSample(0, 0, "a_hs", False),  # a failure at the optimum's complexity: out
        AspSample(1, 0, "a_tfs", False),  # nothing succeeded there: any failure is in
    ]
    truth[(1, 0)] = {"a_tfs": False}
    chosen = initial_selection(samples, 1, np.random.default_rng(0), truth)
    assert chosen == [0, 1, 2, 5]
    # without the full labels: balanced by action only, one each
    assert len(initial_selection(samples, 1, np.random.default_rng(0))) == 5


def test_initial_selection_splits_successes_and_failures() -> None:
    samples = [AspSample(k, 0, "a_f", k % 2 == 0) for k in range(10)]
    chosen = initial_selection(samples, 4, np.random.default_rng(1))
    assert len(chosen) == 4 and sum(samples[i].success for i in chosen) == 2
    few = [AspSample(0, 0, "a_f", True)] + [AspSample(k, 0, "a_f", False) for k in range(1, 9)]
    got = initial_selection(few, 4, np.random.default_rng(1))
    assert len(got) == 4 and sum(few[i].success for i in got) == 1  # the rest from failures


def _one_per_round(samples):
    """A stand-in whose prediction makes exactly the given samples logical."""
    return lambda ids: [ACTIONS[0] if samples[i].success else ACTIONS[-1] for i in ids]


def test_active_learning_defaults_and_bounds() -> None:
    samples = [AspSample(k, 0, "a_f", True) for k in range(40)]  # all success-logical
    fits = []
    rounds = active_learning(
        samples,
        [0],
        lambda t, r: fits.append(len(t)) or {"val_loss": 1.0 / (1 + r)},
        _one_per_round(samples),
        0.01,  # one a round: ceil(0.01 * pool)
        seed=0,
    )
    assert len(rounds) == 11 and fits == list(range(1, 12))  # max_rounds = 10 by default
    assert [r.moved for r in rounds] == [0] + [1] * 10
    assert rounds[0].pool == 39 and rounds[0].moved_success == rounds[0].moved_failure == 0
    only = active_learning(samples, [0], lambda t, r: {}, _one_per_round(samples), 1.0, 0,
                           max_rounds=0)  # fmt: skip
    assert len(only) == 1  # no val_loss is fine (infinite)
    everything = active_learning(samples, [0], lambda t, r: {}, _one_per_round(samples), 1.0, 0)
    assert [r.moved for r in everything] == [0, 39]  # ratio 1: the whole pool at once


@pytest.mark.parametrize(
    ("kw", "message"),
    [
        ({"ratio": 1.5}, "^the transfer ratio must be in"),
        ({"max_rounds": -1}, "^max_rounds must be >= 0 and patience >= 1$"),
        ({"patience": 0}, "^max_rounds must be >= 0 and patience >= 1$"),
        ({"initial": [3]}, "^an initial training index is not a sample$"),
        ({"initial": []}, "^active learning needs an initial training set$"),
    ],
)
def test_active_learning_errors(kw: dict, message: str) -> None:
    samples = [AspSample(k, 0, "a_f", True) for k in range(3)]
    args = {"initial": [0], "ratio": 0.5, **kw}
    with pytest.raises(UntwineError, match=message):
        active_learning(samples, args.pop("initial"), lambda t, r: {}, lambda i: [],
                        args.pop("ratio"), seed=0, **args)  # fmt: skip


def test_active_learning_patience_counts_rounds_without_a_better_loss() -> None:
    samples = [AspSample(k, 0, "a_f", True) for k in range(40)]
    losses = [1.0, 0.5, 0.6, 0.7, 0.4, 0.3, 0.35, 0.36, 0.37]

    def run(patience: int) -> list[int]:
        it = iter(losses)
        rounds = active_learning(samples, [0], lambda t, r: {"val_loss": next(it)},
                                 _one_per_round(samples), 0.01, 0, patience=patience)  # fmt: skip
        return [r.round for r in rounds]

    assert run(1) == [0, 1, 2]
    assert run(2) == [0, 1, 2, 3]
    assert run(3) == [0, 1, 2, 3, 4, 5, 6, 7, 8]


def test_active_learning_resumed_after_patience_ran_out_does_nothing() -> None:
    from untwine.learn.asp import Round

    samples = [AspSample(k, 0, "a_f", True) for k in range(10)]
    done = [Round(0, 1, 9, 0, 0, 0, {"val_loss": 0.5}), Round(1, 2, 8, 1, 1, 0, {"val_loss": 0.9})]
    calls = []
    out = active_learning(samples, [0, 1], lambda t, r: calls.append(r) or {}, lambda i: [],
                          0.5, 0, done=done)  # fmt: skip
    assert out == done and calls == []

    # one round done and no worse loss yet: it goes on from round 2
    def fit(t: list[int], r: int) -> dict:
        calls.append(r)
        return {"val_loss": 0.1}

    more = active_learning(samples, [0, 1], fit, _one_per_round(samples), 0.5, 0, max_rounds=2,
                           done=done[:1])  # fmt: skip
    assert [r.round for r in more] == [0, 1, 2] and calls == [1, 2]


def test_active_learning_hands_the_training_set_to_on_round() -> None:
    samples = [AspSample(k, 0, "a_f", True) for k in range(6)]
    seen = []
    active_learning(samples, [2], lambda t, r: {}, _one_per_round(samples), 0.5, 0,
                    max_rounds=1, on_round=lambda rnd, t: seen.append((rnd.round, t)))  # fmt: skip
    assert seen[0] == (0, [2]) and seen[1][0] == 1 and len(seen[1][1]) == 1 + 3


def test_active_learning_order_depends_on_the_seed() -> None:
    samples = [AspSample(k, 0, "a_f", True) for k in range(30)]

    def moved(seed: int) -> list[int]:
        got = []
        active_learning(samples, [0], lambda t, r: got.append(sorted(t)) or {},
                        _one_per_round(samples), 0.1, seed, max_rounds=1)  # fmt: skip
        return got[-1]

    assert moved(1) == moved(1) and moved(1) != moved(2)


def test_logical_ratios_by_hand() -> None:
    s = [
        AspSample(0, 0, "a_f", True),  # predicted a_h: success-logical
        AspSample(0, 0, "a_f", True),  # predicted a_tfs: not
        AspSample(0, 0, "a_h", False),  # predicted a_f: failure-logical
        AspSample(0, 0, "a_h", False),  # predicted a_dl: not
        AspSample(0, 0, "a_h", False),  # predicted a_tf: failure-logical
    ]
    assert logical_ratios(s, ["a_h", "a_tfs", "a_f", "a_dl", "a_tf"]) == (0.5, 2 / 3)
    with pytest.raises(ValueError):
        logical_ratios(s, ["a_h"])  # one prediction per sample


def test_inference_ties_by_fge_then_score_and_the_fallback_reports_its_score() -> None:
    p = np.full((2, 7), 0.1)
    p[0, 2], p[1, 2] = 0.6, 0.9  # same complexity, same FGE score: the surer pair
    c = action_grasp_inference(p, np.array([0.5, 0.5]))
    assert (c.grasp, c.action, c.score) == (1, "a_hs", pytest.approx(0.9))
    low = np.full((2, 7), 0.2)
    low[1, 6] = 0.4
    c = action_grasp_inference(low, np.array([0.1, 0.9]))
    assert c.fallback and c.grasp == 1 and c.score == pytest.approx(0.4)
    with pytest.raises(UntwineError, match=r"^unknown action 'a_x'; known: a_dl, a_h, "):
        from untwine.learn.asp import action_index

        action_index("a_x")


def test_logical_ratios_count_hits_not_misses() -> None:
    s = [AspSample(0, 0, "a_f", True)] * 3
    assert logical_ratios(s, ["a_h", "a_dl", "a_tfs"])[0] == pytest.approx(2 / 3)


def test_action_grasp_inference_s_errors_are_exact() -> None:
    with pytest.raises(
        UntwineError, match=r"^action-grasp inference needs at least one grasp candidate$"
    ):
        action_grasp_inference(np.zeros((0, 7)), np.zeros(0))
    for p, f in ((np.full((1, 7), np.nan), np.ones(1)), (np.zeros((1, 7)), np.array([np.inf]))):
        with pytest.raises(UntwineError, match=r"^action scores and FGE scores must be finite$"):
            action_grasp_inference(p, f)


def test_initial_selection_takes_the_pool_s_remainder_when_successes_are_short() -> None:
    """One success and three failures for four places: the success, two failures, and the
    third failure from the remainder (every sample taken)."""
    samples = [AspSample(0, 0, "a_f", True)] + [AspSample(k, 0, "a_f", False) for k in (1, 2, 3)]
    assert initial_selection(samples, 4, np.random.default_rng(0)) == [0, 1, 2, 3]


def test_initial_selection_reads_a_grasp_missing_from_the_truth_as_nothing_succeeded() -> None:
    truth = {(0, 0): {"a_dl": True}}
    samples = [
        AspSample(0, 0, "a_dl", True),  # the optimum: in
        AspSample(3, 1, "a_h", False),  # no labels for (3, 1): a failure is in
        AspSample(3, 1, "a_f", True),  # a success is not the optimum (there is none): out
    ]
    assert initial_selection(samples, 1, np.random.default_rng(0), truth) == [0, 1]


def test_active_learning_a_loss_equal_to_the_best_is_no_improvement() -> None:
    samples, _ = _pool(14)
    rounds = active_learning(
        samples,
        [0],
        lambda t, r: {"val_loss": 1.0},
        lambda ids: ["a_dl"] * len(ids),
        0.1,
        seed=0,
        patience=1,
    )
    assert [r.round for r in rounds] == [0, 1]


def _trial(grasp, action, success, outside=(), moved=(), valid=True):
    return {"grasp": grasp, "action": action, "success": success, "valid": valid,
            "outside": list(outside), "moved": list(moved)}  # fmt: skip


def test_alone_labels_a_success_that_dragged_a_harness_out_a_failure(tmp_path):
    """``--success alone``: a success whose trial moved another harness out of the bins is a
    failure; a harness outside that the trial did not move (spilled when the pile was made)
    changes nothing; failures and untried pairs stay as they are; ``placed`` is the shard."""
    trials = [
        _trial(0, "a_hs", True, outside=[3], moved=[1, 3]),  # dragged harness 3 out
        _trial(0, "a_f", True, outside=[5], moved=[1]),  # 5 lay outside before
        _trial(0, "a_dl", False, outside=[2], moved=[1, 2]),
        _trial(1, "a_tfs", True, outside=[], moved=[4]),
    ]
    _shard(tmp_path, "a-000", trials=trials)
    placed = load_dataset(tmp_path, 32).truth()
    alone = load_dataset(tmp_path, 32, success="alone").truth()
    assert placed[(0, 0)]["a_hs"] and not alone[(0, 0)]["a_hs"]
    assert alone[(0, 0)]["a_f"] and not alone[(0, 0)]["a_dl"]
    assert alone[(0, 1)] == placed[(0, 1)] == {"a_dl": False, "a_tfs": True}
    others = [a for a in placed[(0, 0)] if a != "a_hs"]  # no record or no harness dragged
    assert [alone[(0, 0)][a] for a in others] == [placed[(0, 0)][a] for a in others]
    data = load_dataset(tmp_path, 32, success="alone")
    assert (
        sum(s.success for s in data.samples)
        == sum(placed_s.success for placed_s in load_dataset(tmp_path, 32).samples) - 1
    )


@pytest.mark.parametrize(
    ("meta", "message"),
    [
        ({}, "no trial records"),
        (
            {"trials": [{"grasp": 0, "action": "a_h", "success": True, "valid": True}]},
            "does not say where the harnesses went",
        ),  # fmt: skip
        ({"trials": [_trial(0, "a_x", True)]}, "no known action"),
        ({"trials": [_trial(7, "a_h", True)]}, "grasp 7 is not in the shard"),
    ],
)
def test_alone_labels_need_the_trial_records(tmp_path, meta, message):
    _shard(tmp_path, "a-000", **meta)
    load_dataset(tmp_path, 32)  # the shard's own labels need none
    with pytest.raises(UntwineError, match=message):
        load_dataset(tmp_path, 32, success="alone")
    with pytest.raises(UntwineError, match="unknown success label"):
        load_dataset(tmp_path, 32, success="maybe")
