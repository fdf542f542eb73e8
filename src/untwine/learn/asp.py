"""Action success prediction without torch: action-grasp inference and active learning.

Thesis 4.3. ASPNet (:mod:`untwine.learn.aspnet`) scores every (grasp, action)
pair; this module decides with those scores and runs the thesis's active
learning (algorithm 2) around any model, so that the rules are tested without
a network.

* :func:`action_grasp_inference` (4.3.3): if every score is below ``p_thld``,
  the grasp with the best FGE score and ``a_tfs``; otherwise the pair of lowest
  action complexity among the scores at or above ``p_thld``, ties by the FGE
  score (then the higher score, then the lower grasp index, so that the choice
  is total).
* :func:`logical`: a sample ``(o, g, a, S)`` is *success-logical* when S = 1 and
  A(a_p) <= A(a), *failure-logical* when S = 0 and A(a_p) > A(a), with a_p the
  action inferred for its grasp alone.
* :func:`active_learning`: algorithm 2 over sample indices, with the model's
  training and scoring passed in.

Complexities are the integers of table 4.1 (``HarnessAction.complexity``):
comparisons are between integers, never between float scores.
"""

from __future__ import annotations

import math
from collections.abc import Callable, Sequence
from dataclasses import dataclass, field
from typing import Any

import numpy as np

from untwine.cell import HARNESS_ACTIONS
from untwine.errors import UntwineError

ACTIONS: tuple[str, ...] = tuple(HARNESS_ACTIONS)
"""The seven actions in table 4.1's order; an action's index is its one-hot position."""
COMPLEXITY: np.ndarray = np.array([HARNESS_ACTIONS[a].complexity for a in ACTIONS], np.int64)
"""Integer action complexity by action index (0 for a_dl ... 6 for a_tfs)."""
FALLBACK = "a_tfs"
"""The action when no pair reaches the threshold (the most complex one)."""
P_THLD = 0.5
"""Thesis 4.4.1: decision threshold on the predicted success."""


def action_index(name: str) -> int:
    try:
        return ACTIONS.index(name)
    except ValueError:
        raise UntwineError(f"unknown action {name!r}; known: {', '.join(ACTIONS)}") from None


@dataclass(frozen=True)
class AspChoice:
    """What action-grasp inference chose."""

    grasp: int
    """Index into the grasp candidates."""
    action: str
    score: float
    """The predicted success of the chosen pair."""
    fallback: bool
    """True when every pair was below the threshold (top-FGE grasp with ``a_tfs``)."""

    @property
    def complexity(self) -> int:
        return int(HARNESS_ACTIONS[self.action].complexity)


def _check_scores(p: np.ndarray, fge: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
    p = np.asarray(p, dtype=np.float64)
    fge = np.asarray(fge, dtype=np.float64)
    if p.ndim != 2 or p.shape[1] != len(ACTIONS):
        raise UntwineError(
            f"action scores must be (grasps, {len(ACTIONS)}), got shape {tuple(p.shape)}"
        )
    if len(p) == 0:
        raise UntwineError("action-grasp inference needs at least one grasp candidate")
    if fge.shape != (len(p),):
        raise UntwineError(f"{len(p)} grasps but {fge.size} FGE scores")
    if not (np.all(np.isfinite(p)) and np.all(np.isfinite(fge))):
        raise UntwineError("action scores and FGE scores must be finite")
    return p, fge


def action_grasp_inference(p: np.ndarray, fge: np.ndarray, p_thld: float = P_THLD) -> AspChoice:
    """The (grasp, action) to execute from the scores ``p`` (grasps x 7, table 4.1's
    action order) and the grasps' FGE scores (thesis eq. 4.4)."""
    p, fge = _check_scores(p, fge)
    ok = p >= p_thld
    if not ok.any():
        g = int(np.argmax(fge))
        a = action_index(FALLBACK)
        return AspChoice(g, FALLBACK, float(p[g, a]), True)
    comp = np.where(ok, COMPLEXITY[None, :], np.iinfo(np.int64).max)
    lowest = comp.min()
    gs, as_ = np.nonzero(comp == lowest)
    # ties: the highest FGE score, then the highest predicted success, then the first grasp
    order = np.lexsort((gs, -p[gs, as_], -fge[gs]))
    g, a = int(gs[order[0]]), int(as_[order[0]])
    return AspChoice(g, ACTIONS[a], float(p[g, a]), False)


def predicted_action(p_row: np.ndarray, p_thld: float = P_THLD) -> str:
    """Action-grasp inference for one grasp: its simplest action at or above the threshold,
    ``a_tfs`` when none is."""
    row = np.asarray(p_row, dtype=np.float64).reshape(1, -1)
    return action_grasp_inference(row, np.zeros(1), p_thld).action


def logical(action: str, success: bool, predicted: str) -> str | None:
    """``"success"`` or ``"failure"`` when the sample is logical for the prediction, else
    None (thesis 4.3.2, algorithm 2 lines 9-12)."""
    a = HARNESS_ACTIONS[action].complexity
    ap = HARNESS_ACTIONS[predicted].complexity
    if success and ap <= a:
        return "success"
    if not success and ap > a:
        return "failure"
    return None


@dataclass
class AspSample:
    """One labelled action trial, as active learning sees it."""

    scene: int
    """Which scene (pile) the sample comes from: samples of one scene share an image."""
    grasp: int
    action: str
    success: bool


def optimal_action(labels: dict[str, bool]) -> str | None:
    """The lowest-complexity action that succeeded (None when none did): what the thesis's
    manual selection approximates."""
    good = [a for a in ACTIONS if labels.get(a)]
    return min(good, key=lambda a: HARNESS_ACTIONS[a].complexity) if good else None


def initial_selection(
    samples: Sequence[AspSample],
    per_action: int,
    rng: np.random.Generator,
    truth: dict[tuple[int, int], dict[str, bool]] | None = None,
) -> list[int]:
    """Algorithm 2 line 1: the initial training set, about ``per_action`` samples of each
    action, labelled with (approximately) optimal actions.

    ``truth`` (every action's outcome per (scene, grasp), when the data hold them): a
    success counts as optimal when its action is the grasp's optimal one, a failure when
    its action is simpler than the optimal one (or nothing succeeded there). Without
    ``truth`` the selection is balanced by action only.
    """
    if per_action < 1:
        raise UntwineError(f"the initial set needs at least 1 sample per action, not {per_action}")
    by_action: dict[str, list[int]] = {a: [] for a in ACTIONS}
    for i, s in enumerate(samples):
        if truth is not None:
            best = optimal_action(truth.get((s.scene, s.grasp), {}))
            if s.success:
                if s.action != best:
                    continue
            elif best is not None and (
                HARNESS_ACTIONS[s.action].complexity >= HARNESS_ACTIONS[best].complexity
            ):
                continue
        by_action[s.action].append(i)
    chosen: list[int] = []
    for a in ACTIONS:
        idx = by_action[a]
        # half successes and half failures where both exist, so that no action is all one label
        succ = [i for i in idx if samples[i].success]
        fail = [i for i in idx if not samples[i].success]
        rng.shuffle(succ)
        rng.shuffle(fail)
        half = per_action // 2
        take = succ[:half] + fail[: per_action - half]
        rest = succ[half:] + fail[per_action - half :]
        rng.shuffle(rest)
        take += rest[: per_action - len(take)]
        chosen += take
    return sorted(chosen)


@dataclass
class Round:
    """One iteration of algorithm 2, for table 4.2."""

    round: int
    train: int
    pool: int
    moved: int
    moved_success: int
    moved_failure: int
    val: dict[str, Any] = field(default_factory=dict)


def active_learning(
    samples: Sequence[AspSample],
    initial: Sequence[int],
    fit: Callable[[list[int], int], dict[str, Any]],
    predict: Callable[[list[int]], list[str]],
    ratio: float,
    seed: int,
    max_rounds: int = 10,
    patience: int = 1,
    done: Sequence[Round] = (),
    on_round: Callable[[Round, list[int]], None] | None = None,
) -> list[Round]:
    """Algorithm 2 on sample indices.

    ``fit(train_indices, round)`` trains (round 0) or fine-tunes the model on those samples
    and returns validation figures with a ``val_loss`` (lower is better); ``predict(indices)``
    gives the action inferred for each sample's grasp. Each round moves up to
    ``ceil(ratio * pool)`` logical samples, drawn in a random order (seeded by ``seed`` and
    the round), from the pool to the training data, then fine-tunes. It stops when the pool
    is empty, when a pass over the whole pool finds no logical sample (algorithm 2 would
    draw forever), after ``max_rounds`` fine-tunings, or when the validation loss has not
    improved for ``patience`` rounds ("early stops before overfitting").

    ``done``: rounds a previous run finished (resuming: ``initial`` is then the training set
    after the last of them and the model is already fitted on it); ``on_round(round,
    train_indices)`` is called after each round, e.g. to save a checkpoint.
    """
    if not 0.0 < ratio <= 1.0:
        raise UntwineError(f"the transfer ratio must be in (0, 1], got {ratio}")
    if max_rounds < 0 or patience < 1:
        raise UntwineError("max_rounds must be >= 0 and patience >= 1")
    train = sorted({int(i) for i in initial})
    if not train:
        raise UntwineError("active learning needs an initial training set")
    if any(not 0 <= i < len(samples) for i in train):
        raise UntwineError("an initial training index is not a sample")
    taken = set(train)
    pool = [i for i in range(len(samples)) if i not in taken]
    rounds = list(done)
    if not rounds:
        rounds.append(Round(0, len(train), len(pool), 0, 0, 0, fit(list(train), 0)))
        if on_round is not None:
            on_round(rounds[-1], list(train))
    losses = [float(r.val.get("val_loss", math.inf)) for r in rounds]
    best = min(losses)
    stale = len(losses) - 1 - losses.index(best)
    if stale >= patience and len(rounds) > 1:
        return rounds
    for r in range(rounds[-1].round + 1, max_rounds + 1):
        if not pool:
            break
        want = math.ceil(ratio * len(pool))
        order = list(np.random.default_rng([seed, r]).permutation(len(pool)))
        predicted = predict([pool[k] for k in order])
        moved: list[int] = []
        n_s = n_f = 0
        for k, a_p in zip(order, predicted, strict=True):
            if len(moved) >= want:
                break
            s = samples[pool[k]]
            kind = logical(s.action, s.success, a_p)
            if kind is None:
                continue
            moved.append(pool[k])
            n_s += kind == "success"
            n_f += kind == "failure"
        if not moved:
            break
        gone = set(moved)
        pool = [i for i in pool if i not in gone]
        train = sorted(train + moved)
        val = fit(list(train), r)
        rounds.append(Round(r, len(train), len(pool), len(moved), n_s, n_f, val))
        if on_round is not None:
            on_round(rounds[-1], list(train))
        loss = float(val.get("val_loss", math.inf))
        if loss < best:
            best, stale = loss, 0
        else:
            stale += 1
            if stale >= patience:
                break
    return rounds


def logical_ratios(
    samples: Sequence[AspSample], predicted: Sequence[str]
) -> tuple[float | None, float | None]:
    """Table 4.2 rows 3-4: the share of successes that are success-logical and of failures
    that are failure-logical under the predictions (None where there are none)."""
    s_hit = s_n = f_hit = f_n = 0
    for s, a_p in zip(samples, predicted, strict=True):
        kind = logical(s.action, s.success, a_p)
        if s.success:
            s_n += 1
            s_hit += kind == "success"
        else:
            f_n += 1
            f_hit += kind == "failure"
    return (s_hit / s_n if s_n else None, f_hit / f_n if f_n else None)
