"""The training configuration (no torch here: checking it costs nothing)."""

from __future__ import annotations

import math
from dataclasses import dataclass

from untwine.errors import UntwineError


@dataclass
class TrainConfig:
    kind: str = "picknet"
    data: str = "data"
    out: str = "runs/picknet"
    epochs: int = 10
    batch: int = 8
    lr: float = 1e-3
    weight_decay: float = 1e-4
    backbone: str = "resnet18"
    stages: int = 3
    size: int = 128
    device: str = "auto"
    val_fraction: float = 0.15
    seed: int = 0
    augment: bool = True
    limit: int | None = None
    """Train on at most this many samples, whole episodes, validating on the same samples as
    without a limit (for data-size studies)."""
    labels: str = "scene"
    """PickNet labels: ``scene`` (dense supervisor maps) or ``outcome`` (thesis)."""
    map_loss: str = "mse"
    """PickNet: the loss of PickMap and SepMap, ``mse`` (thesis 3.3) or ``bce``."""
    threads: int | None = None
    init: str | None = None
    """Weights to start from (a checkpoint of the same kind, backbone, stages and size)
    instead of a fresh network: fine-tuning the shipped weights on new data."""
    schedule: str = "cosine"
    """Learning rate over the run: ``cosine`` (from ``lr`` down to 5% of it at the last step
    of ``epochs``) or ``constant``."""

    def check(self) -> None:
        """One clear line for a setting that cannot train (cheap: no torch, no files)."""
        if self.kind not in ("picknet", "pullnet"):
            raise UntwineError(f"unknown network {self.kind!r}; known: picknet, pullnet")
        if self.batch < 1:
            raise UntwineError("--batch must be at least 1")
        if self.epochs < 0 or (self.epochs == 0 and (self.init is None or self.kind != "picknet")):
            raise UntwineError(
                "--epochs must be at least 1 (0 only for picknet with --init: fit the "
                "decision head of those weights and change nothing else)"
            )
        if self.size < 32 or self.size % 32:
            raise UntwineError(f"--size must be a multiple of 32, at least 32; got {self.size}")
        if self.map_loss not in MAP_LOSSES:
            raise UntwineError(
                f"unknown --map-loss {self.map_loss!r}; known: {', '.join(MAP_LOSSES)}"
            )
        if self.schedule not in SCHEDULES:
            raise UntwineError(
                f"unknown --schedule {self.schedule!r}; known: {', '.join(SCHEDULES)}"
            )
        if not (math.isfinite(self.lr) and 0 < self.lr <= 1):
            raise UntwineError(f"--lr must be a learning rate in (0, 1], got {self.lr}")
        if self.seed < 0:
            raise UntwineError(f"--seed must be a non-negative integer, got {self.seed}")
        if self.limit is not None and self.limit < 1:
            raise UntwineError(f"--limit must be at least 1, got {self.limit}")


SCHEDULES = ("cosine", "constant")
MAP_LOSSES = ("mse", "bce")
