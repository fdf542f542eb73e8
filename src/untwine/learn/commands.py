"""``untwine train picknet|pullnet --data DIR ...``."""

from __future__ import annotations

import argparse
from pathlib import Path

from rich.console import Console

from untwine.errors import UntwineError


def register(sub: argparse._SubParsersAction) -> None:
    p = sub.add_parser(
        "train",
        help="train PickNet, PullNet or ASPNet on a collected dataset",
        description="Train PickNet or PullNet on data from `untwine collect`, or ASPNet on "
        "harness trials from `untwine collect --task harness`. "
        "Uses CUDA when present, the CPU otherwise.",
    )
    p.add_argument("kind", choices=("picknet", "pullnet", "aspnet"))
    p.add_argument(
        "--data", action="append", required=True, help="dataset folder (repeat to train on several)"
    )
    p.add_argument(
        "--epochs",
        type=int,
        default=None,
        help="default 10 (aspnet: 20); picknet with --init: 0 fits the decision head of "
        "those weights and keeps their maps",
    )
    p.add_argument("--batch", type=int, default=None, help="default 8 (aspnet: 32)")
    p.add_argument("--lr", type=float, default=1e-3)
    p.add_argument(
        "--schedule",
        choices=("cosine", "constant"),
        default="cosine",
        help="learning rate: cosine decay from --lr to 5%% of it over --epochs (default), "
        "or constant",
    )
    p.add_argument("--backbone", choices=("resnet18", "resnet34", "resnet50"), default=None)
    p.add_argument(
        "--stages",
        type=int,
        choices=(3, 4),
        default=None,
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
        default=None,
        help="PickNet: dense supervisor maps of every part (default) or the thesis's "
        "outcome of the one attempt",
    )
    p.add_argument(
        "--map-loss",
        choices=("mse", "bce"),
        default=None,
        help="PickNet: the maps' loss, mse (thesis, default) or bce",
    )
    p.add_argument("--no-augment", action="store_true")
    p.add_argument(
        "--init",
        type=Path,
        default=None,
        metavar="WEIGHTS",
        help="start from these weights of the same network (kind, backbone, stages, size; "
        "e.g. the shipped ones) instead of from scratch: more data without the old data",
    )
    p.add_argument("--resume", action="store_true", help="continue from OUT/last.safetensors")
    a = p.add_argument_group("aspnet (thesis 4.3)")
    a.add_argument(
        "--mode",
        choices=("full", "active"),
        default=None,
        help="full: every labelled trial (default); active: algorithm 2",
    )
    a.add_argument("--width", type=int, default=None, help="encoder width (default 16)")
    a.add_argument(
        "--no-local",
        action="store_true",
        help="the thesis's head: pooled image features only, no features at the grasp",
    )
    a.add_argument("--ratio", type=float, default=None, help="transfer ratio r (default 0.4)")
    a.add_argument("--p-thld", type=float, default=None, help="success threshold (default 0.5)")
    a.add_argument(
        "--fine-tune-epochs", type=int, default=None, help="epochs per round (default 5)"
    )
    a.add_argument(
        "--init-per-action",
        type=int,
        default=None,
        help="initial training trials per action (default 20)",
    )
    a.add_argument("--max-rounds", type=int, default=None, help="default 10")
    a.add_argument(
        "--patience",
        type=int,
        default=None,
        help="rounds without a lower validation loss before stopping (default 1)",
    )
    a.add_argument("--val-fraction", type=float, default=None, help="held-out scenes (default 0.2)")
    a.add_argument(
        "--success",
        choices=("placed", "alone"),
        default=None,
        help="what a label calls a success: placed, one harness in the goal bin (default); "
        "alone, that and no other harness dragged out of the bins",
    )
    p.set_defaults(func=run_train)


MAP_ONLY = ("backbone", "stages", "labels", "limit", "init", "map_loss")
ASP_ONLY = (
    "mode",
    "width",
    "ratio",
    "p_thld",
    "fine_tune_epochs",
    "init_per_action",
    "max_rounds",
    "patience",
    "val_fraction",
    "success",
)


def _check_options(args: argparse.Namespace) -> None:
    """One line for an option that does not apply to the network being trained."""
    asp = args.kind == "aspnet"
    wrong = [k for k in (MAP_ONLY if asp else ASP_ONLY) if getattr(args, k) is not None]
    if not asp and args.no_local:
        wrong.append("no_local")
    if wrong:
        opt = "--" + wrong[0].replace("_", "-")
        raise UntwineError(f"{opt} does not apply to {args.kind}")


def _check_inputs(out: str, data: list[str], resume: bool, collect: str) -> None:
    """One line, before torch loads, for an output folder that cannot be, a ``--resume``
    with nothing to continue, or a dataset folder that does not exist (``collect``: the
    command that makes one)."""
    from untwine.files import check_folder

    check_folder(out)
    if resume and not (Path(out) / "last.safetensors").exists():
        raise UntwineError(
            f"--resume: no checkpoint {Path(out) / 'last.safetensors'} to continue "
            "(drop --resume to start)"
        )
    for folder in data:
        if not Path(folder).is_dir():
            raise UntwineError(f"{folder}: no such dataset folder (make one with `{collect}`)")


def run_train_aspnet(args: argparse.Namespace) -> int:
    from untwine.learn.asp_train import AspConfig

    base = AspConfig()
    cfg = AspConfig(
        data=",".join(args.data),
        out=str(args.out or Path("runs") / "aspnet"),
        mode=args.mode or base.mode,
        epochs=args.epochs if args.epochs is not None else base.epochs,
        fine_tune_epochs=args.fine_tune_epochs or base.fine_tune_epochs,
        batch=args.batch if args.batch is not None else base.batch,
        lr=args.lr,
        size=args.size,
        width=args.width if args.width is not None else base.width,
        local=not args.no_local,
        device=args.device,
        val_fraction=args.val_fraction if args.val_fraction is not None else base.val_fraction,
        seed=args.seed,
        augment=not args.no_augment,
        ratio=args.ratio if args.ratio is not None else base.ratio,
        p_thld=args.p_thld if args.p_thld is not None else base.p_thld,
        init_per_action=args.init_per_action or base.init_per_action,
        max_rounds=args.max_rounds if args.max_rounds is not None else base.max_rounds,
        patience=args.patience or base.patience,
        success=args.success or base.success,
    )
    cfg.check()
    _check_inputs(cfg.out, args.data, args.resume, "untwine collect --task harness")
    from untwine.learn.asp_train import train_aspnet

    result = train_aspnet(cfg, resume=args.resume)
    console = Console()
    h = result["history"]
    if h:
        best = min(h, key=lambda r: r["val_loss"])
        pol = best["policy"]
        console.print(
            f"best epoch {best['epoch']}: val loss {best['val_loss']:.4f}, accuracy "
            f"{best['val_accuracy']:.3f}; held-out scenes: aspnet "
            f"{_pct(pol['aspnet_success'])}, dl {_pct(pol['dl_success'])}, "
            f"tfs {_pct(pol['tfs_success'])}"
        )
    console.print(f"trials: {result['samples']}; {result['wall_s']:.0f} s")
    console.print(_weights_line(result))
    return 0


def _weights_line(result: dict) -> str:
    """Where a training run put its weights, and (when it wrote one) what resumes it."""
    resume = f" (resume from {result['last']})" if Path(result["last"]).exists() else ""
    return f"weights: {result['best']}{resume}"


def _pct(x: float | None) -> str:
    return "-" if x is None else f"{100 * x:.1f}%"


def run_train(args: argparse.Namespace) -> int:
    from untwine.learn.config import TrainConfig

    _check_options(args)
    if args.kind == "aspnet":
        return run_train_aspnet(args)
    base = TrainConfig()
    cfg = TrainConfig(
        kind=args.kind,
        data=",".join(args.data),
        out=str(args.out or Path("runs") / args.kind),
        epochs=args.epochs if args.epochs is not None else base.epochs,
        batch=args.batch if args.batch is not None else base.batch,
        lr=args.lr,
        schedule=args.schedule,
        backbone=args.backbone or base.backbone,
        stages=args.stages or base.stages,
        size=args.size,
        device=args.device,
        seed=args.seed,
        augment=not args.no_augment,
        limit=args.limit,
        labels=args.labels or base.labels,
        map_loss=args.map_loss or base.map_loss,
        init=None if args.init is None else str(args.init),
    )
    cfg.check()  # before torch loads (seconds): bad settings fail at once
    _check_inputs(cfg.out, args.data, args.resume, "untwine collect")
    if args.init is not None and not args.init.is_file():
        raise UntwineError(f"--init: {args.init}: no such weights file")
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
    console.print(_weights_line(result))
    return 0
