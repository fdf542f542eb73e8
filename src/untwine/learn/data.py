"""Training data from ``untwine collect`` datasets, held in memory as compact arrays.

PickNet samples: height map (S, S) metres and two uint8 maps (PickMap,
SepMap): the supervisor's dense scene labels (``labels="scene"``, every
liftable part in PickMap, or the least buried tangled parts in SepMap) or the
thesis's outcome labels of the one attempt (``labels="outcome"``).
PullNet samples: height map rotated so the pull points right and a Gaussian
PullMap. The split into training and validation is by shard
(episode), so no bin appears on both sides.
"""

from __future__ import annotations

import zipfile
import zlib
from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch
from torch.utils.data import Dataset

from untwine.errors import UntwineError
from untwine.learn.augment import Augment
from untwine.learn.nets import HEIGHT_SCALE
from untwine.learn.samples import SCENE_KEY, shard_files


@dataclass
class Arrays:
    """Samples of one kind: ``images`` (N, S, S) float16 metres, ``labels`` (N, C, S, S)."""

    images: np.ndarray
    labels: np.ndarray
    shard: np.ndarray
    """Index of the shard each sample came from."""
    names: list[str]

    def __len__(self) -> int:
        return len(self.images)

    def take(self, idx: np.ndarray) -> Arrays:
        return Arrays(self.images[idx], self.labels[idx], self.shard[idx], self.names)


LABELS = ("scene", "outcome")


def load_arrays(
    folders: str | Path | list[Path],
    kind: str,
    labels: str = "scene",
) -> Arrays:
    """All samples of ``kind`` ("picknet" or "pullnet") in one or several dataset folders
    (a list, or one string with folders separated by commas).

    PickNet ``labels``: ``scene`` (dense supervisor maps; samples whose maps are
    empty are left out) or ``outcome`` (the attempt's outcome).
    """
    if labels not in LABELS:
        raise UntwineError(f"unknown labels {labels!r}; known: {', '.join(LABELS)}")

    if isinstance(folders, str):
        folders = [Path(f) for f in folders.split(",") if f]
    elif isinstance(folders, Path):
        folders = [folders]
    files: list[Path] = []
    for folder in folders:
        if not folder.is_dir():
            raise UntwineError(
                f"{folder}: no such dataset folder (make one with `untwine collect`)"
            )
        found = shard_files(folder)
        if not found:
            raise UntwineError(f"{folder}: no shards in it (make one with `untwine collect`)")
        files.extend(found)
    folder = ", ".join(str(f) for f in folders)
    pick_key = SCENE_KEY if labels == "scene" else "pick_maps"  # see learn.samples.PICK_FIELDS
    prefix, label_key = ("pick", pick_key) if kind == "picknet" else ("pull", "pull_map")
    if kind not in ("picknet", "pullnet"):
        raise UntwineError(f"unknown network {kind!r}; known: picknet, pullnet")
    images, labels, shard = [], [], []
    for i, path in enumerate(files):
        try:
            with np.load(path, allow_pickle=False) as z:
                depth = z[f"{prefix}_depth"]
                lab = z[label_key]
        except KeyError:
            if label_key != SCENE_KEY:
                raise UntwineError(f"{path}: unreadable shard; run `untwine data check`") from None
            raise UntwineError(
                f"{path}: collected before scene labels existed; train on it with "
                "--labels outcome, or collect again"
            ) from None
        except (OSError, ValueError, EOFError, zipfile.BadZipFile, zlib.error) as exc:
            raise UntwineError(
                f"{path}: unreadable shard ({exc}); `untwine data check {path.parent}` lists "
                "the damaged ones"
            ) from None
        if kind == "picknet" and len(depth):
            keep = lab.reshape(len(lab), -1).any(axis=1)
            depth, lab = depth[keep], lab[keep]
        if len(depth) == 0:
            continue
        if lab.ndim == 3:
            lab = lab[:, None]
        images.append(depth.astype(np.float16))
        labels.append(lab.astype(np.float16 if kind == "pullnet" else np.uint8))
        shard.append(np.full(len(depth), i, np.int32))
    if not images:
        raise UntwineError(f"{folder}: no {kind} samples in its shards")
    arrays = Arrays(
        np.concatenate(images),
        np.concatenate(labels),
        np.concatenate(shard),
        [p.name for p in files],
    )
    return arrays


def split(arrays: Arrays, val_fraction: float, seed: int) -> tuple[Arrays, Arrays]:
    """Training and validation samples, split by shard."""
    shards = np.unique(arrays.shard)
    rng = np.random.default_rng(seed)
    rng.shuffle(shards)
    n_val = max(1, int(round(len(shards) * val_fraction))) if len(shards) > 1 else 0
    val = np.isin(arrays.shard, shards[:n_val])
    if n_val == 0:  # one shard only: split its samples
        val = np.zeros(len(arrays), bool)
        val[: max(1, int(len(arrays) * val_fraction))] = True
    return arrays.take(np.flatnonzero(~val)), arrays.take(np.flatnonzero(val))


def limit_episodes(arrays: Arrays, limit: int | None, seed: int) -> Arrays:
    """At most ``limit`` samples, as whole episodes in a seeded random order (every shape
    stays represented; for data-size studies against one fixed validation set)."""
    if limit is None or limit >= len(arrays):
        return arrays
    if limit < 1:
        raise UntwineError(f"--limit must be at least 1, got {limit}")
    shards = np.unique(arrays.shard)
    np.random.default_rng(seed + 1).shuffle(shards)
    keep: list[int] = []
    for s in shards:
        keep.extend(np.flatnonzero(arrays.shard == s).tolist())
        if len(keep) >= limit:
            break
    return arrays.take(np.array(sorted(keep[:limit])))


class SampleSet(Dataset):
    """Torch view: (input (1, S, S) in [0, 1], labels (C, S, S) float32)."""

    def __init__(
        self, arrays: Arrays, augment: Augment | None = None, size: int | None = None, seed: int = 0
    ) -> None:
        self.arrays = arrays
        self.augment = augment
        self.size = size
        self.seed = seed
        self.epoch = 0

    def __len__(self) -> int:
        return len(self.arrays)

    def __getitem__(self, i: int) -> tuple[torch.Tensor, torch.Tensor]:
        img = torch.from_numpy(self.arrays.images[i].astype(np.float32))[None]
        img = img.clamp(0.0, HEIGHT_SCALE) / HEIGHT_SCALE
        lab = torch.from_numpy(self.arrays.labels[i].astype(np.float32))
        if self.size is not None and self.size != img.shape[-1]:
            img = torch.nn.functional.interpolate(
                img[None], size=(self.size, self.size), mode="area"
            )[0]
            lab = torch.nn.functional.interpolate(
                lab[None], size=(self.size, self.size), mode="nearest"
            )[0]
        if self.augment is not None:
            g = torch.Generator().manual_seed(self.seed * 1_000_003 + self.epoch * 7919 + i)
            torch.manual_seed(int(torch.randint(0, 2**31 - 1, (), generator=g)))
            img, lab = self.augment(img, lab, generator=g)
        return img, lab
