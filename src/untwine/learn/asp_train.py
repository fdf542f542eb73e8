"""Training ASPNet: on every label directly, or by the thesis's active learning (algorithm 2).

``untwine train aspnet --data DIR [--mode full|active]``. The data are split by
scene (a scene's image is never in both sets). Each epoch reports the training
loss and, on the held-out scenes, the loss, the accuracy at ``p_thld``, the
balanced accuracy and what action-grasp inference would have chosen there:
every held-out scene's grasps are scored, one (grasp, action) is chosen, and
its recorded outcome counts (a scene whose chosen pair was not tried is left
out of that rate). Beside it the baselines of table 4.4 on the same scenes, from
the recorded outcomes: DL (the top FGE grasp with ``a_dl``) and TFS (with
``a_tfs``).

Checkpoints (:mod:`untwine.learn.checkpoint`): ``OUT/aspnet.safetensors`` is the
model with the lowest validation loss, ``OUT/last.safetensors`` adds the
optimizer state and, for active learning, the training set and the rounds done,
so ``--resume`` continues where a run stopped and repeats an uninterrupted run
(every epoch's shuffling and every round's draw are seeded by the run's seed).
Active learning also keeps its initial model, ``OUT/aspnet_initial.safetensors``.
"""

from __future__ import annotations

import math
import time
from dataclasses import asdict, dataclass
from pathlib import Path
from typing import Any

import numpy as np
import torch
import torch.nn.functional as F

from untwine.console import progress_bar
from untwine.errors import UntwineError
from untwine.files import atomic_write, check_folder, read_json_file
from untwine.learn.asp import (
    ACTIONS,
    Round,
    action_grasp_inference,
    active_learning,
    initial_selection,
    logical_ratios,
    predicted_action,
)
from untwine.learn.asp_data import SUCCESS, AspData, load_dataset, split_scenes
from untwine.learn.aspnet import KIND, ASPNet, as_input
from untwine.learn.checkpoint import (
    model_state,
    read_checkpoint,
    restore_optimizer,
    save_checkpoint,
)
from untwine.learn.nets import pick_device
from untwine.learn.train import data_placeholder

MODES = ("full", "active")
INITIAL = "aspnet_initial.safetensors"
"""Active learning's initial model (round 0), beside the final one (the ``asp_im`` policy)."""


@dataclass
class AspConfig:
    data: str = "data"
    """Dataset folders, comma-separated."""
    out: str = "runs/aspnet"
    mode: str = "full"
    """``full``: train on every labelled trial; ``active``: algorithm 2."""
    epochs: int = 20
    """Epochs of the first training (all of it in ``full`` mode)."""
    fine_tune_epochs: int = 5
    """Epochs of each fine-tuning round of active learning."""
    batch: int = 32
    lr: float = 1e-3
    weight_decay: float = 1e-4
    size: int = 128
    width: int = 16
    local: bool = True
    device: str = "auto"
    val_fraction: float = 0.2
    seed: int = 0
    success: str = "placed"
    """What a label calls a success (``asp_data.SUCCESS``): ``placed``, one harness in the
    goal bin; ``alone``, that and none dragged out of the bins."""
    augment: bool = True
    """Rotate image and grasp by 180 degrees about the bin centre at random (the bin, the
    helix's ellipse and the spin are symmetric under it)."""
    ratio: float = 0.4
    """Active learning's transfer ratio r (thesis 4.4.1: 0.4)."""
    p_thld: float = 0.5
    init_per_action: int = 20
    max_rounds: int = 10
    patience: int = 1
    threads: int | None = None

    def check(self) -> None:
        if self.mode not in MODES:
            raise UntwineError(f"unknown --mode {self.mode!r}; known: {', '.join(MODES)}")
        if self.epochs < 1 or self.batch < 1 or self.fine_tune_epochs < 1:
            raise UntwineError("--epochs, --fine-tune-epochs and --batch must be at least 1")
        if self.size < 32 or self.size % 8:
            raise UntwineError(f"--size must be a multiple of 8, at least 32; got {self.size}")
        if not (math.isfinite(self.lr) and 0 < self.lr <= 1):
            raise UntwineError(f"--lr must be a learning rate in (0, 1], got {self.lr}")
        if not 0.0 < self.ratio <= 1.0:
            raise UntwineError(f"--ratio must be in (0, 1], got {self.ratio}")
        if not 0.0 < self.p_thld < 1.0:
            raise UntwineError(f"--p-thld must be in (0, 1), got {self.p_thld}")
        if self.seed < 0:
            raise UntwineError(f"--seed must be a non-negative integer, got {self.seed}")
        if self.init_per_action < 1 or self.max_rounds < 0 or self.patience < 1:
            raise UntwineError("--init-per-action, --patience >= 1 and --max-rounds >= 0")
        if self.width < 4:
            raise UntwineError(f"--width must be at least 4, got {self.width}")
        if self.success not in SUCCESS:
            raise UntwineError(
                f"--success must be one of {', '.join(SUCCESS)}, got {self.success!r}"
            )


class Trainer:
    """ASPNet, its optimiser and a dataset in tensors; every step seeded."""

    def __init__(self, cfg: AspConfig, data: AspData, device: torch.device) -> None:
        self.cfg, self.data, self.device = cfg, data, device
        self.images = as_input(data.images).to(device)
        self.uv = torch.from_numpy(data.uv).to(device)
        self.action = torch.tensor([ACTIONS.index(s.action) for s in data.samples], device=device)
        self.label = torch.tensor([float(s.success) for s in data.samples], device=device)
        self.scene = torch.tensor([s.scene for s in data.samples], device=device)
        torch.manual_seed(cfg.seed)
        self.model = ASPNet(width=cfg.width, local=cfg.local).to(device)
        self.opt = torch.optim.AdamW(
            self.model.parameters(), lr=cfg.lr, weight_decay=cfg.weight_decay
        )

    def _batch(self, ids: torch.Tensor, gen: torch.Generator | None) -> tuple[torch.Tensor, ...]:
        x = self.images[self.scene[ids]]
        uv = self.uv[ids]
        if gen is not None:
            flip = torch.rand(len(ids), generator=gen) < 0.5
            flip = flip.to(self.device)
            x = torch.where(flip[:, None, None, None], x.flip(-1, -2), x)
            uv = torch.where(flip[:, None], 1.0 - uv, uv)
        return x, uv, self.action[ids], self.label[ids]

    def epoch(self, train: list[int], tag: int, progress: Any = None, name: str = "") -> float:
        """One pass over ``train`` (shuffled and augmented with the generator of ``tag``)."""
        self.model.train()
        gen = torch.Generator().manual_seed(self.cfg.seed * 100_003 + tag)
        order = torch.tensor(train)[torch.randperm(len(train), generator=gen)]
        task = None
        n_batches = max(1, math.ceil(len(order) / self.cfg.batch))
        if progress is not None:
            task = progress.add_task(name, total=n_batches)
        total, n = 0.0, 0
        for k in range(n_batches):
            ids = order[k * self.cfg.batch : (k + 1) * self.cfg.batch].to(self.device)
            if len(ids) == 0:
                continue
            x, uv, a, y = self._batch(ids, gen if self.cfg.augment else None)
            loss = F.binary_cross_entropy_with_logits(self.model(x, uv, a), y)
            if not torch.isfinite(loss):
                raise UntwineError(
                    f"the training loss became {float(loss.detach())}: lower --lr "
                    f"({self.cfg.lr:g}); these weights are not saved"
                )
            self.opt.zero_grad(set_to_none=True)
            loss.backward()
            self.opt.step()
            total += float(loss.detach()) * len(ids)
            n += len(ids)
            if task is not None:
                progress.advance(task)
        return total / max(n, 1)

    @torch.no_grad()
    def probabilities(self, ids: list[int]) -> np.ndarray:
        self.model.eval()
        out = []
        for k in range(0, len(ids), 256):
            t = torch.tensor(ids[k : k + 256], device=self.device)
            x, uv, a, _ = self._batch(t, None)
            out.append(torch.sigmoid(self.model(x, uv, a)).cpu().numpy())
        return np.concatenate(out) if out else np.zeros(0, np.float32)

    @torch.no_grad()
    def pair_scores(self, scene: int) -> np.ndarray:
        """(G, 7) success probabilities of every grasp of one scene with every action."""
        self.model.eval()
        uv = torch.from_numpy(self.data.grasps[scene]).to(self.device)
        if len(uv) == 0:
            return np.zeros((0, len(ACTIONS)), np.float32)
        return self.model.pairs(self.images[scene : scene + 1], uv).cpu().numpy()

    def predicted_actions(self, ids: list[int]) -> list[str]:
        """The action inferred for each sample's grasp alone (active learning's a_p)."""
        cache: dict[int, np.ndarray] = {}
        out = []
        for i in ids:
            s = self.data.samples[i]
            if s.scene not in cache:
                cache[s.scene] = self.pair_scores(s.scene)
            out.append(predicted_action(cache[s.scene][s.grasp], self.cfg.p_thld))
        return out

    def evaluate(self, val: list[int], val_scenes: list[int]) -> dict[str, Any]:
        """Loss, accuracy, balanced accuracy, logical ratios, mean score per action, and the
        decisions on the held-out scenes."""
        p = self.probabilities(val)
        y = np.array([self.data.samples[i].success for i in val], bool)
        eps = 1e-7
        q = np.clip(p, eps, 1 - eps)
        loss = float(-np.mean(y * np.log(q) + (~y) * np.log(1 - q))) if len(y) else math.nan
        pred = p >= self.cfg.p_thld
        rates = [float(np.mean(pred[y == c] == c)) for c in (True, False) if np.any(y == c)]
        s_ratio, f_ratio = logical_ratios(
            [self.data.samples[i] for i in val], self.predicted_actions(val)
        )
        acts = np.array([ACTIONS.index(self.data.samples[i].action) for i in val], int)
        mean_score = {
            a: (float(p[acts == k].mean()) if np.any(acts == k) else None)
            for k, a in enumerate(ACTIONS)
        }
        return {
            "val_loss": loss,
            "val_accuracy": float(np.mean(pred == y)) if len(y) else math.nan,
            "val_balanced": float(np.mean(rates)) if rates else math.nan,
            "success_logical": s_ratio,
            "failure_logical": f_ratio,
            "mean_score": mean_score,
            "policy": self.decisions(val_scenes),
        }

    def decisions(self, scenes: list[int]) -> dict[str, Any]:
        """Action-grasp inference on each scene against the baselines, by recorded outcome."""
        rows: dict[str, list[int]] = {"aspnet": [], "dl": [], "tfs": []}
        complexity: list[int] = []
        fallback = 0
        for s in scenes:
            fge, outc = self.data.fge[s], self.data.outcome[s]
            if len(fge) == 0:
                continue
            c = action_grasp_inference(self.pair_scores(s), fge, self.cfg.p_thld)
            fallback += c.fallback
            o = int(outc[c.grasp, ACTIONS.index(c.action)])
            if o >= 0:
                rows["aspnet"].append(o)
                complexity.append(c.complexity)
            top = int(np.argmax(fge))
            for name, act in (("dl", "a_dl"), ("tfs", "a_tfs")):
                o = int(outc[top, ACTIONS.index(act)])
                if o >= 0:
                    rows[name].append(o)
        out: dict[str, Any] = {
            f"{k}_success": (float(np.mean(v)) if v else None) for k, v in rows.items()
        }
        out.update(
            scenes=len(scenes),
            aspnet_known=len(rows["aspnet"]),
            aspnet_complexity=float(np.mean(complexity)) if complexity else None,
            fallbacks=fallback,
        )
        return out


def _meta(cfg: AspConfig, trainer: Trainer, extra: dict[str, Any]) -> dict[str, Any]:
    return {
        "kind": KIND,
        "size": cfg.size,
        "network": trainer.model.config,
        "config": asdict(cfg),
        "scenes": trainer.data.scene_names,
        "device": str(trainer.device),
        **extra,
    }


def _resumable(path: Path, cfg: AspConfig) -> tuple[dict[str, torch.Tensor], dict[str, Any]]:
    if not path.exists():
        raise UntwineError(f"--resume: no checkpoint {path} to continue (drop --resume to start)")
    tensors, meta = read_checkpoint(path)
    if meta.get("kind") != KIND or "optimizer" not in meta:
        raise UntwineError(f"--resume: {path} is not a resumable ASPNet checkpoint")
    old = meta.get("config", {})
    for key in ("mode", "size", "width", "local", "seed", "data", "val_fraction", "success"):
        if old.get(key) != getattr(cfg, key):
            raise UntwineError(
                f"--resume: {path} was trained with {key} {old.get(key)!r}, this run asks for "
                f"{getattr(cfg, key)!r}"
            )
    return tensors, meta


def train_aspnet(cfg: AspConfig, resume: bool = False, show_progress: bool = True) -> dict:
    """Train ASPNet as ``cfg.mode`` says; the history, the paths written and the figures."""
    cfg.check()
    out = check_folder(cfg.out)
    last_path, best_path = out / "last.safetensors", out / f"{KIND}.safetensors"
    resumed = _resumable(last_path, cfg) if resume else None
    if cfg.threads:
        torch.set_num_threads(cfg.threads)
    device = pick_device(cfg.device)
    data = load_dataset([Path(d) for d in cfg.data.split(",")], cfg.size, cfg.success)
    train_scenes, val_scenes = split_scenes(len(data.images), cfg.val_fraction, cfg.seed)
    in_train = set(train_scenes)
    train_ids = [i for i, s in enumerate(data.samples) if s.scene in in_train]
    val_ids = [i for i, s in enumerate(data.samples) if s.scene not in in_train]
    if not train_ids or not val_ids:
        raise UntwineError(
            f"{cfg.data}: too few trials to train and validate ({len(data.samples)})"
        )
    trainer = Trainer(cfg, data, device)
    out.mkdir(parents=True, exist_ok=True)
    history: list[dict[str, Any]] = []
    state: dict[str, Any] = {}
    if resumed is not None:
        tensors, meta = resumed
        trainer.model.load_state_dict(model_state(tensors))
        restore_optimizer(trainer.opt, tensors, meta["optimizer"])
        history = meta.get("history", [])
        state = meta.get("active", {})
    t_start = time.perf_counter() - sum(h.get("seconds", 0.0) for h in history)
    best = min((h["val_loss"] for h in history if "val_loss" in h), default=math.inf)
    counts = {
        "scenes_train": len(train_scenes),
        "scenes_val": len(val_scenes),
        "trials_train": len(train_ids),
        "trials_val": len(val_ids),
        "successes": int(sum(s.success for s in data.samples)),
    }

    def save(extra: dict[str, Any]) -> None:
        nonlocal best
        meta = _meta(cfg, trainer, {"history": history, "samples": counts, **extra})
        meta["wall_s"] = time.perf_counter() - t_start
        save_checkpoint(last_path, trainer.model, meta, trainer.opt)
        if history and history[-1]["val_loss"] < best:
            best = history[-1]["val_loss"]
            save_checkpoint(best_path, trainer.model, dict(meta, best=len(history)))

    with progress_bar(remaining=True, disable=not show_progress) as progress:

        def run_epochs(ids: list[int], epochs: int, round_: int | None) -> dict[str, Any]:
            row: dict[str, Any] = {}
            for e in range(epochs):
                t0 = time.perf_counter()
                tag = len(history) if round_ is None else round_ * 1000 + e
                name = (
                    f"epoch {len(history) + 1}/{cfg.epochs}"
                    if round_ is None
                    else f"round {round_} epoch {e + 1}/{epochs}"
                )
                train_loss = trainer.epoch(ids, tag, progress, name)
                row = {"epoch": len(history) + 1, "round": round_, "train_loss": train_loss}
                row.update(trainer.evaluate(val_ids, val_scenes))
                row["train_trials"] = len(ids)
                row["seconds"] = time.perf_counter() - t0
                history.append(row)
                progress.console.print(_epoch_line(row))
                if round_ is None:
                    save({})
            return row

        if cfg.mode == "full":
            run_epochs(train_ids, cfg.epochs - len(history), None)
            rounds: list[Round] = []
        else:
            samples = [data.samples[i] for i in train_ids]
            rng = np.random.default_rng([cfg.seed, 1])
            truth = data.truth()
            done = [Round(**r) for r in state.get("rounds", [])]
            initial = (
                state["train"]
                if done
                else initial_selection(samples, cfg.init_per_action, rng, truth)
            )
            if not initial:
                raise UntwineError("no trials to start active learning with")

            def fit(local: list[int], r: int) -> dict[str, Any]:
                ids = [train_ids[i] for i in local]
                return run_epochs(ids, cfg.epochs if r == 0 else cfg.fine_tune_epochs, r)

            def predict(local: list[int]) -> list[str]:
                return trainer.predicted_actions([train_ids[i] for i in local])

            finished: list[Round] = list(done)

            def on_round(rnd: Round, local: list[int]) -> None:
                finished.append(rnd)
                rows = [asdict(x) for x in finished]
                save({"active": {"rounds": rows, "train": [int(i) for i in local]}})
                if rnd.round == 0:  # Ours-IM: the model before any fine-tuning
                    save_checkpoint(
                        out / INITIAL, trainer.model, _meta(cfg, trainer, {"history": history})
                    )

            rounds = active_learning(
                samples,
                initial,
                fit,
                predict,
                cfg.ratio,
                cfg.seed,
                max_rounds=cfg.max_rounds,
                patience=cfg.patience,
                done=done,
                on_round=on_round,
            )
    wall = time.perf_counter() - t_start
    card = write_card(best_path, cfg, history, counts, rounds, str(device), wall)
    return {
        "history": history,
        "rounds": [asdict(r) for r in rounds],
        "best": str(best_path),
        "last": str(last_path),
        "card": str(card),
        "samples": counts,
        "wall_s": wall,
    }


def _epoch_line(row: dict[str, Any]) -> str:
    pol = row["policy"]
    head = f"round {row['round']} " if row.get("round") is not None else ""
    return (
        f"{head}epoch {row['epoch']}: train loss {row['train_loss']:.4f}, val loss "
        f"{row['val_loss']:.4f}, accuracy {row['val_accuracy']:.3f}, balanced "
        f"{row['val_balanced']:.3f}; held-out scenes: aspnet {_pct(pol['aspnet_success'])} "
        f"(complexity {_num(pol['aspnet_complexity'])}), dl {_pct(pol['dl_success'])}, "
        f"tfs {_pct(pol['tfs_success'])} ({row['seconds']:.0f} s)"
    )


def _pct(x: float | None) -> str:
    return "-" if x is None else f"{100 * x:.1f}%"


def _num(x: float | None) -> str:
    return "-" if x is None else f"{x:.2f}"


def harness_collect_commands(data: str) -> list[str]:
    """For each trials folder: the ``untwine collect --task harness`` command its
    ``collection.json`` records (a ``--reuse`` run's trials are what this command computes,
    so the command omits it), with the folder as ``DATA/<name>``."""
    out = []
    for d in data.split(","):
        name = data_placeholder(d)
        try:
            c = read_json_file(Path(d) / "collection.json", "harness collection configuration")
            lo, hi = c["harnesses"]
            out.append(
                f"`untwine collect --task harness --shapes {','.join(c['shapes'])} "
                f"--piles {c['piles']} --seed {c['seed']} --harnesses {lo}-{hi} "
                f"--grasps {c['grasps']} --spacing {c['spacing']} --protocol {c['protocol']} "
                f"--actions {','.join(c['actions'])} --out {name}`"
            )
        except (UntwineError, OSError, KeyError, TypeError, ValueError):
            out.append(f"`{name}`: no readable collection.json")
    return out


def write_card(
    weights: Path,
    cfg: AspConfig,
    history: list[dict[str, Any]],
    counts: dict[str, int],
    rounds: list[Round],
    device: str,
    wall_s: float,
) -> Path:
    """``aspnet.md`` beside the weights: data, settings, figures, the command."""
    import platform

    best = min(history, key=lambda h: h["val_loss"]) if history else None
    folders = [data_placeholder(d) for d in cfg.data.split(",")]
    cmd = (
        f"untwine train aspnet {' '.join(f'--data {d}' for d in folders)} --mode {cfg.mode} "
        f"--epochs {cfg.epochs} --batch {cfg.batch} --lr {cfg.lr} --size {cfg.size} "
        f"--width {cfg.width} --seed {cfg.seed} --success {cfg.success}"
        + ("" if cfg.local else " --no-local")
        + ("" if cfg.augment else " --no-augment")
        + (
            f" --ratio {cfg.ratio} --fine-tune-epochs {cfg.fine_tune_epochs} "
            f"--init-per-action {cfg.init_per_action}"
            if cfg.mode == "active"
            else ""
        )
    )
    lines = [
        "# aspnet model card",
        "",
        f"Weights: `{weights.name}` (safetensors; network settings in its metadata). Trained "
        "from scratch by this project; DATA stands for the folder the trials were collected "
        "into.",
        "",
        "| | |",
        "|---|---|",
        f"| network | ASPNet, residual encoder width {cfg.width}, input {cfg.size} px, "
        f"{'global + grasp-local features' if cfg.local else 'global features (thesis)'} |",
        f"| data | {', '.join(folders)}: "
        + ", ".join(f"{k} {v}" for k, v in counts.items())
        + " |",
        f"| training | {cfg.mode}, {len(history)} epochs, batch {cfg.batch}, AdamW lr {cfg.lr} |",
        f"| labels | success = {SUCCESS[cfg.success]} |",
        f"| hardware | {device} ({platform.machine()}, {torch.get_num_threads()} threads) |",
        f"| wall time | {wall_s / 60:.1f} min |",
    ]
    if best is not None:
        pol = best["policy"]
        lines.append(
            f"| best epoch | {best['epoch']}: val loss {best['val_loss']:.4f}, accuracy "
            f"{best['val_accuracy']:.3f}, balanced {best['val_balanced']:.3f}; held-out "
            f"scenes: aspnet {_pct(pol['aspnet_success'])}, dl {_pct(pol['dl_success'])}, "
            f"tfs {_pct(pol['tfs_success'])} |"
        )
    lines += [f"| collected by | {c} |" for c in harness_collect_commands(cfg.data)]
    lines += ["", "Command:", "", "```", cmd, "```", ""]
    if rounds:
        lines += [
            "Active learning (table 4.2):",
            "",
            "| round | training | pool | moved | success-logical | failure-logical |",
            "|---|---|---|---|---|---|",
        ]
        for r in rounds:
            lines.append(
                f"| {r.round} | {r.train} | {r.pool} | {r.moved} | "
                f"{_pct(r.val.get('success_logical'))} | {_pct(r.val.get('failure_logical'))} |"
            )
        lines.append("")
    if best is not None:
        lines += [
            "Mean predicted success per action on the held-out trials (table 4.3):",
            "",
            "| " + " | ".join(ACTIONS) + " |",
            "|" + "---|" * len(ACTIONS),
            "| " + " | ".join(_num(best["mean_score"][a]) for a in ACTIONS) + " |",
            "",
        ]
    path = weights.with_suffix(".md")
    with atomic_write(path) as tmp:
        tmp.write_text("\n".join(lines))
    return path
