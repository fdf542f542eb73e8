"""``untwine train picknet|pullnet --data DIR ...``."""

from __future__ import annotations

import argparse
from pathlib import Path

from rich.console import Console

from untwine.errors import UntwineError


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "train",
        help="train PickNet or PullNet on a collected dataset",
        description="Train PickNet or PullNet on data from `untwine collect`. "
        "Uses CUDA when present, the CPU otherwise.",
    )
    p.add_argument("kind", choices=("picknet", "pullnet"))
    p.add_argument(
        "--data", action="append", required=True, help="dataset folder (repeat to train on several)"
    )
    p.add_argument("--epochs", type=int, default=10)
    p.add_argument("--batch", type=int, default=8)
    p.add_argument("--lr", type=float, default=1e-3)
    p.add_argument(
        "--schedule",
        choices=("cosine", "constant"),
        default="cosine",
        help="learning rate: cosine decay from --lr to 5%% of it over --epochs (default), "
        "or constant",
    )
    p.add_argument("--backbone", choices=("resnet18", "resnet34", "resnet50"), default="resnet18")
    p.add_argument(
        "--stages",
        type=int,
        choices=(3, 4),
        default=3,
        help="ResNet stages the encoder uses (4 = the whole backbone)",
    )
    p.add_argument("--size", type=int, default=128, help="input size in pixels (multiple of 32)")
    p.add_argument("--device", default="auto", help="auto, cpu or cuda")
    p.add_argument("--out", type=Path, default=None, help="default: runs/<kind>")
    p.add_argument(
        "--limit",
        type=int,
        default=None,
        help="train on at most this many samples (whole episodes; the validation set "
        "stays the same: data-size studies)",
    )
    p.add_argument("--seed", type=int, default=0)
    p.add_argument(
        "--labels",
        choices=("scene", "outcome"),
        default="scene",
        help="PickNet: dense supervisor maps of every part (default) or the thesis's "
        "outcome of the one attempt",
    )
    p.add_argument("--no-augment", action="store_true")
    p.add_argument("--resume", action="store_true", help="continue from OUT/last.safetensors")
    p.set_defaults(func=run_train)


def run_train(args: argparse.Namespace) -> int:
    from untwine.files import check_folder
    from untwine.learn.config import TrainConfig

    cfg = TrainConfig(
        kind=args.kind,
        data=",".join(args.data),
        out=str(args.out or Path("runs") / args.kind),
        epochs=args.epochs,
        batch=args.batch,
        lr=args.lr,
        schedule=args.schedule,
        backbone=args.backbone,
        stages=args.stages,
        size=args.size,
        device=args.device,
        seed=args.seed,
        augment=not args.no_augment,
        limit=args.limit,
        labels=args.labels,
    )
    cfg.check()  # before torch loads (seconds): bad settings fail at once
    check_folder(cfg.out)
    if args.resume and not (Path(cfg.out) / "last.safetensors").exists():
        raise UntwineError(
            f"--resume: no checkpoint {Path(cfg.out) / 'last.safetensors'} to continue "
            "(drop --resume to start)"
        )
    for folder in args.data:
        if not Path(folder).is_dir():
            raise UntwineError(
                f"{folder}: no such dataset folder (make one with `untwine collect`)"
            )
    from untwine.learn.train import epoch_rank, train

    result = train(cfg, resume=args.resume)
    console = Console()
    h = result["history"]
    if h:
        best = max(h, key=epoch_rank)
        console.print(
            f"best epoch {best['epoch']}: val metric {best['val_metric']:.3f}, "
            f"val loss {best['val_loss']:.4f}"
        )
    console.print(f"samples: {result['samples']}; {result['wall_s']:.0f} s")
    console.print(f"weights: {result['best']} (resume from {result['last']})")
    return 0
