"""Training PickNet and PullNet: progress, validation metric, checkpoints, resume.

Checkpoints (:mod:`untwine.learn.checkpoint`): ``OUT/<kind>.safetensors`` is
the epoch with the best validation metric, ``OUT/last.safetensors`` adds the
optimizer state for ``--resume``.
"""

from __future__ import annotations

import math
import time
from dataclasses import asdict, fields
from pathlib import Path
from typing import Any

import torch
import torch.nn.functional as F
from torch.utils.data import DataLoader

from untwine.console import progress_bar
from untwine.errors import UntwineError
from untwine.files import atomic_write, check_folder
from untwine.learn.augment import Augment
from untwine.learn.checkpoint import (
    model_state,
    read_checkpoint,
    restore_optimizer,
    save_checkpoint,
)
from untwine.learn.config import TrainConfig
from untwine.learn.data import SampleSet, limit_episodes, load_arrays, split
from untwine.learn.nets import PickOutput, make_network, pick_device
from untwine.learn.samples import read_manifest, shard_files


def learning_rate(cfg: TrainConfig, step: int, total: int) -> float:
    """The learning rate at optimiser step ``step`` of ``total`` (cosine decay to 5%)."""
    if cfg.schedule == "constant" or total <= 1:
        return cfg.lr
    frac = min(max(step / (total - 1), 0.0), 1.0)
    return cfg.lr * (0.05 + 0.95 * 0.5 * (1.0 + math.cos(math.pi * frac)))


DECISION_L2 = 0.1
"""L2 penalty of the decision head's logistic regression (on standardised features; chosen
on frozen features of the issue-6 weights: 0.749 balanced accuracy on the training scenes,
0.739 on held-out ones, against 0.803 / 0.730 at 0.001)."""


def liftable_target(target: torch.Tensor) -> torch.Tensor:
    """(B,) 1.0 where the sample's PickMap labels a part (some part is liftable)."""
    return (target[:, 0].flatten(1).amax(1) > 0.5).float()


def loss_fn(kind: str, out: Any, target: torch.Tensor, map_loss: str = "mse") -> torch.Tensor:
    """PickNet: ``map_loss`` (MSE, the thesis's, or BCE) of PickMap and SepMap (the decision
    head is fitted afterwards, :func:`fit_decision`). PullNet: BCE of the map's logits."""
    if kind == "picknet":
        if map_loss == "bce":
            return F.binary_cross_entropy(out.maps.clamp(1e-6, 1 - 1e-6), target)
        return F.mse_loss(out.maps, target)
    return F.binary_cross_entropy_with_logits(out, target)


@torch.no_grad()
def task_metric(kind: str, out: Any, target: torch.Tensor) -> torch.Tensor:
    """Per-sample success of the prediction, as a policy would use it.

    PickNet: the best pixel of the map that carries the sample's label (PickMap
    for a clean pick, SepMap for a tangle) falls on the labelled part. PullNet:
    the best pixel lies within 3 sigma-ish (8 % of the image side) of the pull point.
    """
    b = target.shape[0]
    if kind == "picknet":
        which = target.flatten(2).amax(-1).argmax(1)  # labelled channel
        maps = out.maps[torch.arange(b), which].flatten(1)
        labels = target[torch.arange(b), which].flatten(1)
        best = maps.argmax(1)
        return labels[torch.arange(b), best] > 0.5
    side = out.shape[-1]
    pred = out.flatten(1).argmax(1)
    true = target.flatten(1).argmax(1)
    du = (pred % side - true % side).float()
    dv = (pred // side - true // side).float()
    return torch.hypot(du, dv) <= 0.08 * side


def separates(out: Any) -> torch.Tensor:
    """(B,) True where pd separates instead of picking: the decision logit below 0 (a
    liftable part less likely than not), or, for a network without the head, SepMap's
    maximum above PickMap's (issue 6's rule)."""
    if out.liftable is not None:
        return out.liftable < 0
    top = out.maps.flatten(2).amax(-1)
    return top[:, 1] > top[:, 0]


def _counts(liftable: torch.Tensor, sep: torch.Tensor) -> torch.Tensor:
    """(2, 2) counts [label, decision] of separate decisions against liftable labels
    (label 1 and decision 1: separate)."""
    label, decision = (1 - liftable).long().cpu(), sep.long().cpu()
    counts = torch.zeros(2, 2, dtype=torch.long)
    counts.index_put_((label, decision), torch.ones_like(decision), accumulate=True)
    return counts


@torch.no_grad()
def decision_counts(out: Any, target: torch.Tensor) -> torch.Tensor:
    """PickNet's pick-or-separate decision (:func:`separates`) against the scene's label
    (no liftable part: separate): a (2, 2) count matrix [label, decision]."""
    return _counts(liftable_target(target), separates(out))


def balanced_accuracy(counts: torch.Tensor) -> float:
    """Mean over the labels present of the share decided right."""
    rates = [float(counts[i, i]) / float(counts[i].sum()) for i in range(2) if counts[i].sum()]
    return sum(rates) / len(rates) if rates else 0.0


def evaluate(
    model: torch.nn.Module,
    loader: DataLoader,
    kind: str,
    device: torch.device,
    map_loss: str = "mse",
) -> tuple[float, float, float | None]:
    """Validation loss, task metric and (PickNet) the decision's balanced accuracy."""
    model.eval()
    losses, hits, n = 0.0, 0, 0
    counts = torch.zeros(2, 2, dtype=torch.long)
    with torch.no_grad():
        for x, y in loader:
            x, y = x.to(device), y.to(device)
            out = model(x)
            losses += float(loss_fn(kind, out, y, map_loss)) * len(x)
            hits += int(task_metric(kind, out, y).sum())
            if kind == "picknet":
                counts += decision_counts(out, y)
            n += len(x)
    decision = balanced_accuracy(counts) if kind == "picknet" else None
    return losses / max(n, 1), hits / max(n, 1), decision


def train(cfg: TrainConfig, resume: bool = False, show_progress: bool = True) -> dict[str, Any]:
    """Train one network; returns the history and the paths written."""
    cfg.check()
    out = check_folder(cfg.out)
    last_path, best_path = out / "last.safetensors", out / f"{cfg.kind}.safetensors"
    resumed = _resumable(last_path, cfg) if resume else None
    if cfg.threads:
        torch.set_num_threads(cfg.threads)
    device = pick_device(cfg.device)
    torch.manual_seed(cfg.seed)
    arrays = load_arrays(cfg.data, cfg.kind, cfg.labels)
    train_a, val_a = split(arrays, cfg.val_fraction, cfg.seed)
    train_a = limit_episodes(train_a, cfg.limit, cfg.seed)
    if len(train_a) == 0 or len(val_a) == 0:
        raise UntwineError(
            f"{cfg.data}: too few {cfg.kind} samples to train and validate ({len(arrays)})"
        )
    aug = Augment(rotate=cfg.kind == "picknet") if cfg.augment else None
    train_set = SampleSet(train_a, aug, cfg.size, cfg.seed)
    val_set = SampleSet(val_a, None, cfg.size, cfg.seed)
    gen = torch.Generator().manual_seed(cfg.seed)
    train_loader = DataLoader(
        train_set,
        batch_size=cfg.batch,
        shuffle=True,
        generator=gen,
        drop_last=len(train_set) > cfg.batch,
    )
    val_loader = DataLoader(val_set, batch_size=cfg.batch)
    # the maps are trained without the decision head; fit_decision adds it to the best epoch
    model = make_network(cfg.kind, cfg.backbone, cfg.stages, decision_head=False).to(device)
    counts = _label_counts(cfg.kind, train_a, val_a)
    opt = torch.optim.AdamW(model.parameters(), lr=cfg.lr, weight_decay=cfg.weight_decay)
    out.mkdir(parents=True, exist_ok=True)
    history: list[dict[str, float]] = []
    start = 0
    lineage: list[dict[str, Any]] = []
    initial: dict[str, float] | None = None
    if resumed is not None:
        tensors, meta = resumed
        model.load_state_dict(model_state(tensors))
        restore_optimizer(opt, tensors, meta["optimizer"])
        history = meta.get("history", [])
        lineage, initial = meta.get("lineage", []), meta.get("initial")
        start = len(history)
    elif cfg.init is not None:
        lineage = _start_from(model, cfg)
        loss0, metric0, decision0 = evaluate(model, val_loader, cfg.kind, device, cfg.map_loss)
        initial = {"val_loss": loss0, "val_metric": metric0}
        if decision0 is not None:
            initial["val_decision"] = decision0
        if show_progress:
            print(
                f"start ({Path(cfg.init).name}): val loss {loss0:.4f}, val "
                f"{_metric_name(cfg.kind)} {metric0:.3f}"
                + ("" if decision0 is None else f", pick-or-separate {decision0:.3f}")
            )
    collected = _collect_commands(cfg.data)
    best = max((epoch_rank(h) for h in history), default=(-1.0, -float("inf")))
    t_start = time.perf_counter() - sum(h["seconds"] for h in history)
    with progress_bar(remaining=True, disable=not show_progress) as progress:
        for epoch in range(start, cfg.epochs):
            train_set.epoch = epoch
            model.train()
            t0 = time.perf_counter()
            task = progress.add_task(f"epoch {epoch + 1}/{cfg.epochs}", total=len(train_loader))
            total, n = 0.0, 0
            steps = len(train_loader)
            for i, (x, y) in enumerate(train_loader):
                lr = learning_rate(cfg, epoch * steps + i, cfg.epochs * steps)
                for group in opt.param_groups:
                    group["lr"] = lr
                x, y = x.to(device), y.to(device)
                loss = loss_fn(cfg.kind, model(x), y, cfg.map_loss)
                if not torch.isfinite(loss):
                    raise UntwineError(
                        f"the training loss became {float(loss.detach())} in epoch "
                        f"{epoch + 1} (step {i + 1}): lower --lr ({cfg.lr:g}); this epoch's "
                        "weights are not saved"
                    )
                opt.zero_grad(set_to_none=True)
                loss.backward()
                opt.step()
                total += float(loss.detach()) * len(x)
                n += len(x)
                progress.advance(task)
            val_loss, val_metric, decision = evaluate(
                model, val_loader, cfg.kind, device, cfg.map_loss
            )
            row = {
                "epoch": epoch + 1,
                "train_loss": total / max(n, 1),
                "val_loss": val_loss,
                "val_metric": val_metric,
                "seconds": time.perf_counter() - t0,
            }
            if decision is not None:
                row["val_decision"] = decision
            history.append(row)
            progress.console.print(
                f"epoch {epoch + 1}: train loss {row['train_loss']:.4f}, val loss "
                f"{val_loss:.4f}, val {_metric_name(cfg.kind)} {val_metric:.3f}"
                + ("" if decision is None else f", pick-or-separate {decision:.3f}")
                + f" ({row['seconds']:.0f} s)"
            )
            meta = _meta(cfg, history, counts, device, t_start, collected, lineage, initial)
            save_checkpoint(last_path, model, meta, opt)
            if epoch_rank(row) > best:  # the task metric, ties broken by the validation loss
                best = epoch_rank(row)
                save_checkpoint(best_path, model, dict(meta, best_epoch=epoch + 1))
    if cfg.epochs == 0:  # --init only: the weights as they are, and their decision head
        meta = _meta(cfg, history, counts, device, t_start, collected, lineage, initial)
        save_checkpoint(best_path, model, dict(meta, best_epoch=0))
    fitted = None
    if cfg.kind == "picknet":
        fitted = fit_decision(best_path, train_a, val_a, cfg, device)
        if show_progress:
            print(_decision_text(fitted))
    wall = time.perf_counter() - t_start
    card = write_model_card(
        best_path,
        cfg,
        history,
        counts,
        str(device),
        wall,
        lineage=lineage,
        initial=initial,
        decision=fitted,
    )
    return {
        "history": history,
        "best": str(best_path),
        "last": str(last_path),
        "card": str(card),
        "samples": counts,
        "wall_s": wall,
    }


def _meta(
    cfg: TrainConfig,
    history: list[dict[str, float]],
    counts: dict[str, int],
    device: torch.device,
    t_start: float,
    collected: list[str],
    lineage: list[dict[str, Any]],
    initial: dict[str, float] | None,
) -> dict[str, Any]:
    """A checkpoint's metadata (:mod:`untwine.learn.checkpoint`)."""
    return {
        "kind": cfg.kind,
        "backbone": cfg.backbone,
        "stages": cfg.stages,
        "size": cfg.size,
        "config": asdict(cfg),
        "history": history,
        "samples": counts,
        "device": str(device),
        "wall_s": time.perf_counter() - t_start,
        "collected_by": collected,
        "lineage": lineage,
        "initial": initial,
    }


def _features(
    model: torch.nn.Module, arrays: Any, size: int, device: torch.device
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """The decision head's input, whether a part is liftable, and whether the maps' maxima
    pick, for every sample of ``arrays`` (no augmentation)."""
    loader = DataLoader(SampleSet(arrays, None, size), batch_size=32)
    feats, labels, maxima = [], [], []
    model.eval()
    with torch.no_grad():
        for x, y in loader:
            maps, f = model.image_features(x.to(device))
            feats.append(f.cpu())
            labels.append(liftable_target(y))
            maxima.append(~separates(PickOutput(maps, None)).cpu())
    return torch.cat(feats), torch.cat(labels), torch.cat(maxima)


def _balanced(label: torch.Tensor, picks: torch.Tensor) -> float:
    """Balanced accuracy of pick decisions against liftable labels (1.0 = liftable)."""
    return balanced_accuracy(_counts(label, ~picks))


def fit_logistic(z: torch.Tensor, y: torch.Tensor, l2: float) -> tuple[torch.Tensor, torch.Tensor]:
    """A class-balanced logistic regression of the labels ``y`` (1 / 0) on the features
    ``z`` (N, D; standardised by the caller): weights (D,) and bias (1,), float64, fitted
    by L-BFGS on the full batch, the positives weighted by negatives / positives, plus
    ``l2`` times the squared weights beside the mean loss."""
    z, target = z.double(), y.double()
    w = torch.zeros(z.shape[1], dtype=torch.float64, requires_grad=True)
    b = torch.zeros(1, dtype=torch.float64, requires_grad=True)
    pos = float(target.sum())
    weight = torch.tensor((len(target) - pos) / max(pos, 1.0), dtype=torch.float64)
    opt = torch.optim.LBFGS([w, b], max_iter=500, line_search_fn="strong_wolfe")

    def closure() -> torch.Tensor:
        opt.zero_grad()
        loss = F.binary_cross_entropy_with_logits(z @ w + b, target, pos_weight=weight)
        loss = loss + l2 * (w * w).sum()
        loss.backward()
        return loss

    opt.step(closure)
    return w.detach(), b.detach()


def fit_decision(
    path: Path, train_a: Any, val_a: Any, cfg: TrainConfig, device: torch.device
) -> dict[str, Any] | None:
    """Fit the decision head of the PickNet at ``path`` and save it there.

    A class-balanced logistic regression (L2 :data:`DECISION_L2`, L-BFGS, full batch) on
    :meth:`~untwine.learn.nets.PickNet.image_features` of the training scenes, in eval
    mode: fitted on the finished network, the head cannot bend the maps, and it decides
    with the statistics the network will see at inference. Returns the head's and the
    maps' maxima's balanced accuracy on the validation scenes (None, and the checkpoint
    keeps no head, when the training scenes hold only one of the two labels).
    """
    tensors, meta = read_checkpoint(path)
    model = make_network("picknet", cfg.backbone, cfg.stages, decision_head=True).to(device)
    missing, _ = model.load_state_dict(model_state(tensors), strict=False)
    assert all(k.startswith("decide.") for k in missing), missing
    f, y, _ = _features(model, train_a, cfg.size, device)
    pos = float(y.sum())
    if pos == 0 or pos == len(y):
        return None
    mean, scale = f.mean(0), f.std(0).clamp_min(1e-6)
    w, b = fit_logistic((f - mean) / scale, y, DECISION_L2)
    head = model.decide
    assert head is not None
    with torch.no_grad():
        head.mean.copy_(mean)
        head.scale.copy_(scale)
        head.linear.weight.copy_(w.float()[None])
        head.linear.bias.copy_(b.float())
    fv, yv, maxima = _features(model, val_a, cfg.size, device)
    with torch.no_grad():
        picks = head(fv.to(device)).cpu() >= 0
        train_picks = head(f.to(device)).cpu() >= 0
    fitted = {
        "l2": DECISION_L2,
        "train_balanced": _balanced(y, train_picks),
        "val_balanced": _balanced(yv, picks),
        "val_balanced_maxima": _balanced(yv, maxima),
        "train_scenes": len(y),
        "val_scenes": len(yv),
    }
    save_checkpoint(path, model, dict(meta, decision_head=True, decision=fitted))
    return fitted


def _decision_text(fitted: dict[str, Any] | None) -> str:
    if fitted is None:
        return "decision head: not fitted (the training scenes hold one label only)"
    return (
        f"decision head (logistic regression, L2 {fitted['l2']}): pick-or-separate balanced "
        f"accuracy {fitted['val_balanced']:.3f} on the validation scenes (the maps' maxima: "
        f"{fitted['val_balanced_maxima']:.3f}; {fitted['train_balanced']:.3f} on the "
        f"{fitted['train_scenes']} training scenes)"
    )


def _resumable(path: Path, cfg: TrainConfig) -> tuple[dict[str, torch.Tensor], dict[str, Any]]:
    """The checkpoint ``--resume`` continues: it exists and is of the same network."""
    if not path.exists():
        raise UntwineError(f"--resume: no checkpoint {path} to continue (drop --resume to start)")
    tensors, meta = _same_network(path, cfg, "--resume")
    if "optimizer" not in meta:
        raise UntwineError(f"--resume: {path} holds no optimizer state")
    return tensors, meta


def _same_network(
    path: Path, cfg: TrainConfig, option: str
) -> tuple[dict[str, torch.Tensor], dict[str, Any]]:
    """The checkpoint at ``path``, refused (naming ``option``) unless it holds the network
    ``cfg`` trains: the same kind, backbone, stages and input size."""
    tensors, meta = read_checkpoint(path)
    for key in ("kind", "backbone", "stages", "size"):
        if meta.get(key) != getattr(cfg, key):
            raise UntwineError(
                f"{option}: {path} is a {key} {meta.get(key)!r} network, this run asks for "
                f"{getattr(cfg, key)!r}"
            )
    return tensors, meta


def _start_from(model: torch.nn.Module, cfg: TrainConfig) -> list[dict[str, Any]]:
    """Load ``cfg.init``'s weights into ``model``; returns the steps that made them
    (earliest first: each step's collect commands, train command and weights file)."""
    assert cfg.init is not None
    path = Path(cfg.init)
    tensors, meta = _same_network(path, cfg, "--init")
    state = {k: v for k, v in model_state(tensors).items() if not k.startswith("decide.")}
    # the decision head, if the weights have one, is fitted again after training
    missing, unexpected = model.load_state_dict(state, strict=False)
    if unexpected or missing:
        raise UntwineError(
            f"--init: {path} does not fit this network ({(unexpected or missing)[0]})"
        )
    known = {f.name for f in fields(TrainConfig)}
    parent = TrainConfig(**{k: v for k, v in meta.get("config", {}).items() if k in known})
    collected = meta.get("collected_by") or _card_rows(path.with_suffix(".md"), "collected by")
    step = {"weights": path.name, "command": train_command(parent), "collected_by": collected}
    return [*meta.get("lineage", []), step]


def _card_rows(card: Path, key: str) -> list[str]:
    """The values of a model card's ``| key | value |`` rows (weights trained before the
    checkpoint kept its collect commands)."""
    try:
        text = card.read_text()
    except OSError:
        return []
    prefix = f"| {key} | "
    return [ln[len(prefix) : -2] for ln in text.splitlines() if ln.startswith(prefix)]


def train_command(cfg: TrainConfig) -> str:
    """The ``untwine train`` command of ``cfg``, with dataset folders as ``DATA/<name>``."""
    folders = [data_placeholder(d) for d in cfg.data.split(",")]
    data_args = " ".join(f"--data {d}" for d in folders)
    return (
        f"untwine train {cfg.kind} {data_args} --epochs {cfg.epochs} --batch "
        f"{cfg.batch} --lr {cfg.lr} --backbone {cfg.backbone} --stages {cfg.stages} "
        f"--size {cfg.size} --seed {cfg.seed} --schedule {cfg.schedule}"
        + ("" if cfg.augment else " --no-augment")
        + ("" if cfg.limit is None else f" --limit {cfg.limit}")
        + ("" if cfg.kind != "picknet" else f" --labels {cfg.labels}")
        + ("" if cfg.kind != "picknet" or cfg.map_loss == "mse" else f" --map-loss {cfg.map_loss}")
        + ("" if cfg.init is None else f" --init {Path(cfg.init).name}")
    )


def write_model_card(
    weights: Path,
    cfg: TrainConfig,
    history: list[dict[str, float]],
    counts: dict[str, int],
    device: str,
    wall_s: float,
    lineage: list[dict[str, Any]] | None = None,
    initial: dict[str, float] | None = None,
    decision: dict[str, Any] | None = None,
) -> Path:
    """``<kind>.md`` beside the weights: data, settings, hardware, time, metrics, command,
    and (``--init``) the earlier steps that made the weights it started from."""
    import platform

    if history:
        best = max(history, key=epoch_rank)
    else:  # --epochs 0: the --init weights as they are
        assert initial is not None
        best = {"epoch": "0 (the --init weights, not trained further)", **initial}
    threads = _plural(torch.get_num_threads(), "thread")
    shapes = sorted(
        {p.stem.rsplit("-", 1)[0] for d in cfg.data.split(",") for p in shard_files(Path(d))}
    )
    folders = [data_placeholder(d) for d in cfg.data.split(",")]
    cmd = train_command(cfg)
    start = ""
    if initial is not None:
        start = (
            f"| 0 (start) | - | {initial['val_loss']:.4f} | {initial['val_metric']:.3f} |"
            + (f" {_fmt(initial.get('val_decision'))} |" if cfg.kind == "picknet" else "")
            + " - |\n"
        )
    rows = start + "\n".join(
        f"| {h['epoch']} | {h['train_loss']:.4f} | {h['val_loss']:.4f} | "
        f"{h['val_metric']:.3f} |"
        + (f" {_fmt(h.get('val_decision'))} |" if cfg.kind == "picknet" else "")
        + f" {h['seconds']:.0f} |"
        for h in history
    )
    facts = [
        (
            "network",
            f"{cfg.kind}, {cfg.backbone} encoder, {cfg.stages} stages, input "
            f"{cfg.size} px, one height channel (metres / 0.1, clipped)"
            + (
                "; PickMap and SepMap (the epochs' pick-or-separate column compares their "
                "maxima), and a decision head fitted on the best epoch (below)"
                if cfg.kind == "picknet"
                else ""
            ),
        ),
        ("data", f"`{','.join(folders)}`: shapes {', '.join(shapes)}"),
        *([("labels", LABEL_TEXT[cfg.labels])] if cfg.kind == "picknet" else []),
        ("samples", ", ".join(f"{k} {v}" for k, v in counts.items())),
        (
            "training",
            f"{len(history)} epochs, batch {cfg.batch}, AdamW lr {cfg.lr} ({cfg.schedule}), weight "
            f"decay {cfg.weight_decay}, augmentation "
            f"{'table 3.1' if cfg.augment else 'off'}"
            if cfg.epochs
            else "none (`--epochs 0`): the maps are the `--init` weights'",
        ),
        (
            "best epoch",
            f"{best['epoch']}: validation {_metric_name(cfg.kind)} "
            f"{best['val_metric']:.3f}, loss {best['val_loss']:.4f}"
            + (
                ""
                if best.get("val_decision") is None
                else f", pick-or-separate balanced accuracy {best['val_decision']:.3f}"
            ),
        ),
        *([("decision", _decision_text(decision))] if cfg.kind == "picknet" else []),
        ("hardware", f"{device} ({platform.machine()}, {threads})"),
        ("wall time", f"{wall_s / 60:.1f} min"),
    ]
    facts += [("collected by", c) for c in _collect_commands(cfg.data)]
    table = "\n".join(f"| {k} | {v} |" for k, v in facts)
    origin = "Trained from scratch by this project; no pretrained weights were used."
    earlier = ""
    if lineage:
        origin = (
            f"Fine-tuned from `{lineage[-1]['weights']}`, which this project trained from "
            "scratch (the earlier steps are below); no pretrained weights were used."
            if history
            else f"The maps of `{lineage[-1]['weights']}` unchanged (`--epochs 0`), with a "
            "decision head fitted on this data; this project trained them from scratch "
            "(the earlier steps are below); no pretrained weights were used."
        )
        steps = []
        for k, step in enumerate(lineage, 1):
            made = "".join(f"- collected by {c}\n" for c in step["collected_by"])
            steps.append(f"{k}. `{step['weights']}`:\n\n{made}\n```\n{step['command']}\n```\n")
        earlier = (
            "## Earlier steps\n\nEach step's weights are the `--init` of the next one; "
            "the last is this card's start.\n\n" + "\n".join(steps) + "\n"
        )
    text = (
        f"# {cfg.kind} model card\n\n"
        f"Weights: `{weights.name}` (safetensors; network kind, backbone, stages and input "
        f"size in its metadata).\n{origin} DATA stands for the folder the datasets were "
        "collected into.\n\n"
        f"| | |\n|---|---|\n{table}\n\nCommand:\n\n```\n{cmd}\n```\n\n"
        + (
            "| epoch | train loss | val loss | val metric | pick-or-separate | seconds |\n"
            "|---|---|---|---|---|---|\n"
            if cfg.kind == "picknet"
            else "| epoch | train loss | val loss | val metric | seconds |\n|---|---|---|---|---|\n"
        )
        + f"{rows}\n"
        + (f"\n{earlier}" if earlier else "")
    )
    path = weights.with_suffix(".md")
    with atomic_write(path) as tmp:
        tmp.write_text(text)
    return path


def _collect_commands(data: str) -> list[str]:
    """For each dataset folder: the ``untwine collect`` command its manifest records."""
    out = []
    for d in data.split(","):
        try:
            doc = read_manifest(Path(d))
            c = doc["config"]
            cmd = (
                f"`untwine collect --shapes {','.join(c['shapes'])} --parts {c['parts']} "
                f"--episodes {c['episodes_per_shape']} --seed {c['seed']} --size {c['size']} "
                f"--lift {c['lift']} --supervisor {c.get('supervisor_policy', 'oracle')} "
                f"--out {data_placeholder(d)}`"
            )
            counts = doc.get("counts", {})
            out.append(
                cmd + "; samples by outcome: " + ", ".join(f"{k} {v}" for k, v in counts.items())
            )
        except (UntwineError, OSError, KeyError, TypeError):
            out.append(f"`{data_placeholder(d)}`: no readable manifest")
    return out


def data_placeholder(folder: str) -> str:
    """A dataset folder as a card names it: ``DATA/<name>`` (no path of one machine)."""
    return f"DATA/{Path(folder).name}"


LABEL_TEXT = {
    "scene": "scene labels: every liftable part in PickMap, or (all tangled) the least "
    "buried parts in SepMap, from the supervisor's full state",
    "outcome": "outcome labels (thesis): the attempted part in PickMap if it came out alone, "
    "in SepMap otherwise",
}


def _plural(n: int, word: str) -> str:
    return f"{n} {word}" + ("" if n == 1 else "s")


def _fmt(x: float | None) -> str:
    return "" if x is None else f"{x:.3f}"


def epoch_rank(row: dict[str, float]) -> tuple[float, float]:
    """Order of epochs: higher task metric first, then lower validation loss."""
    return (row["val_metric"], -row["val_loss"])


def _metric_name(kind: str) -> str:
    return "argmax-on-target" if kind == "picknet" else "argmax-near-pull-point"


def _label_counts(kind: str, train_a: Any, val_a: Any) -> dict[str, int]:
    if kind == "pullnet":
        return {"train": len(train_a), "val": len(val_a)}
    out = {}
    for name, a in (("train", train_a), ("val", val_a)):
        has = a.labels.reshape(len(a), 2, -1).max(-1) > 0
        out[f"{name}_pick"] = int(has[:, 0].sum())
        out[f"{name}_sep"] = int(has[:, 1].sum())
    return out
