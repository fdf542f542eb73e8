"""The sample format, defined once: what a dataset shard holds, how images are framed.

A dataset is a folder of compressed npz *shards* (one per collected episode)
with a ``manifest.json``; :mod:`untwine.collect` writes it, ``untwine data
check`` verifies it and :mod:`untwine.learn.data` trains from it, all three
from the tables below. Every shard holds the arrays of :data:`PICK_FIELDS`
(PickNet samples) and :data:`PULL_FIELDS` (PullNet samples), one entry per
sample along the first axis, and a JSON ``meta`` string.

Images are framed by :class:`Framing`: the bin crop a policy saw, padded to a
square and resized to ``size x size``; inference frames its inputs the same way.

Imports numpy and OpenCV only (no torch), so that checking a dataset is cheap.
"""

from __future__ import annotations

import json
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import cv2
import numpy as np

from untwine.errors import UntwineError

MANIFEST = "manifest.json"
FORMAT = "untwine-dataset"
VERSION = 1
S = "s"
"""Stands for the sample side (pixels) in a field's shape."""


@dataclass(frozen=True)
class Field:
    """One array of a shard: key, dtype, shape of one sample, allowed values."""

    key: str
    dtype: type
    shape: tuple[int | str, ...]
    doc: str
    required: bool = True
    """Shards collected before the field existed lack it (only ``pick_scene``)."""
    range: tuple[float, float] | None = None
    """Allowed closed interval of the values (finite) where they are bounded."""
    integral: bool = False
    """Only the two ends of ``range`` are allowed (0/1 masks)."""

    def sample_shape(self, size: int) -> tuple[int, ...]:
        return tuple(size if d == S else int(d) for d in self.shape)


PICK_FIELDS: tuple[Field, ...] = (
    Field(
        "pick_depth",
        np.float32,
        (S, S),
        "height map, metres above the floor (missing 0)",
        range=(0.0, 1.0),
    ),
    Field(
        "pick_maps",
        np.uint8,
        (2, S, S),
        "outcome labels: PickMap, SepMap of the target",
        range=(0, 1),
        integral=True,
    ),
    Field(
        "pick_scene",
        np.uint8,
        (2, S, S),
        "scene labels: PickMap, SepMap of every part",
        required=False,
        range=(0, 1),
        integral=True,
    ),
    Field("pick_pixel_size", np.float32, (), "metres per sample pixel"),
    Field("pick_attempt", np.int32, (), "attempt index in the episode"),
    Field("pick_part", np.int32, (), "the labelled part"),
    Field("pick_label", np.uint8, (), "0 pick (one part out), 1 separate (several)"),
    Field("pick_n_out", np.int32, (), "parts that left the bin"),
)
PULL_FIELDS: tuple[Field, ...] = (
    Field(
        "pull_depth",
        np.float32,
        (S, S),
        "height map rotated so that the pull points +u",
        range=(0.0, 1.0),
    ),
    Field(
        "pull_map", np.float16, (S, S), "PullMap: a Gaussian at the pull point", range=(0.0, 1.0)
    ),
    Field("pull_point", np.float32, (2,), "pull point (u, v) on the rotated map"),
    Field("pull_angle", np.float32, (), "pull direction in the world, radians from +x"),
    Field("pull_image_angle", np.float32, (), "pull direction in the unrotated image"),
    Field("pull_pixel_size", np.float32, (), "metres per sample pixel"),
    Field("pull_attempt", np.int32, (), "attempt index in the episode"),
    Field("pull_part", np.int32, (), "the pulled part"),
)
FIELDS: dict[str, Field] = {f.key: f for f in (*PICK_FIELDS, *PULL_FIELDS)}
SCENE_KEY = "pick_scene"
PICK_LABELS = ("pick", "sep")
"""``pick_label`` values: 0 a clean pick, 1 a tangle to separate."""
LABELS = ("pick", "sep", "pull")
"""What a dataset counts: PickMap samples, SepMap samples, PullNet samples."""


def empty_rows() -> dict[str, list]:
    """Per-field lists to append samples to (the writer's buffer)."""
    return {key: [] for key in FIELDS}


def stack_rows(rows: Mapping[str, list], size: int) -> dict[str, np.ndarray]:
    """The shard arrays of appended samples, with the format's dtypes and shapes."""
    return {
        f.key: np.array(rows[f.key], f.dtype).reshape(-1, *f.sample_shape(size))
        for f in FIELDS.values()
    }


def check_arrays(name: str, arrays: Mapping[str, np.ndarray], size: int | None = None) -> int:
    """Raise a one-line :class:`UntwineError` where ``arrays`` break the format; returns
    the sample side. ``size``: the side the dataset was collected at, when known."""
    missing = [f.key for f in FIELDS.values() if f.required and f.key not in arrays]
    if missing:
        raise UntwineError(f"{name}: unreadable (missing arrays {sorted(missing)})")
    if size is None:
        n_pick = len(arrays["pick_depth"])
        size = int((arrays["pick_depth"] if n_pick else arrays["pull_depth"]).shape[-1])
    for fields in (PICK_FIELDS, PULL_FIELDS):
        n = len(arrays[fields[0].key])
        for f in fields:
            if f.key not in arrays:
                continue
            a = arrays[f.key]
            if a.dtype != f.dtype:
                raise UntwineError(f"{name}: {f.key} is {a.dtype}, expected {np.dtype(f.dtype)}")
            want = (n, *f.sample_shape(size))
            if a.shape != want:
                raise UntwineError(f"{name}: {f.key} has shape {a.shape}, expected {want}")
            if f.range is not None and a.size:
                v = a.astype(np.float32) if a.dtype == np.float16 else a
                lo, hi = f.range
                if not np.all(np.isfinite(v)) or v.min() < lo or v.max() > hi:
                    what = "0/1" if f.integral else f"in [{lo:g}, {hi:g}]"
                    raise UntwineError(f"{name}: {f.key} must be {what}")
    return size


def shard_files(folder: Path) -> list[Path]:
    """Complete shards of a dataset (hidden temporary files are never listed)."""
    return sorted(p for p in Path(folder).glob("*.npz") if not p.name.startswith("."))


class ManifestUnreadable(UntwineError):
    """The folder's manifest is missing or damaged (its shards may still be good)."""


def read_manifest(folder: Path) -> dict[str, Any]:
    """The manifest of the dataset folder ``folder``; a clear error when it is not one."""
    folder = Path(folder)
    if folder.exists() and not folder.is_dir():
        raise UntwineError(f"{folder}: is a file, not a dataset folder")
    try:
        doc = json.loads((folder / MANIFEST).read_text())
    except FileNotFoundError:
        raise ManifestUnreadable(f"{folder}: no {MANIFEST} (not a dataset folder)") from None
    except (json.JSONDecodeError, UnicodeDecodeError, RecursionError) as exc:
        raise ManifestUnreadable(f"{folder / MANIFEST}: damaged ({exc})") from None
    except OSError as exc:
        raise UntwineError(f"{folder / MANIFEST}: cannot read ({exc.strerror or exc})") from None
    if not isinstance(doc, dict) or doc.get("format") != FORMAT:
        raise UntwineError(f"{folder / MANIFEST}: not an untwine dataset manifest")
    return doc


@dataclass(frozen=True)
class Framing:
    """How a crop of ``(h, w)`` pixels becomes a ``size``-square sample: pad, then scale."""

    pad_x: int
    pad_y: int
    side: int
    size: int

    @classmethod
    def of(cls, shape: tuple[int, int], size: int) -> Framing:
        h, w = shape
        side = max(h, w)
        return cls((side - w) // 2, (side - h) // 2, side, size)

    @property
    def scale(self) -> float:
        return self.size / self.side

    def point(self, u: float, v: float) -> tuple[float, float]:
        """A crop pixel centre in sample pixels."""
        s = self.scale
        return ((u + self.pad_x + 0.5) * s - 0.5, (v + self.pad_y + 0.5) * s - 0.5)

    def _pad(self, a: np.ndarray, value: float) -> np.ndarray:
        h, w = a.shape
        out = np.full((self.side, self.side), value, dtype=a.dtype)
        out[self.pad_y : self.pad_y + h, self.pad_x : self.pad_x + w] = a
        return out

    def heights(self, data: np.ndarray) -> np.ndarray:
        sq = self._pad(np.nan_to_num(data.astype(np.float32), nan=0.0), 0.0)
        interp = cv2.INTER_AREA if self.size < self.side else cv2.INTER_LINEAR
        return cv2.resize(sq, (self.size, self.size), interpolation=interp).astype(np.float32)

    def mask(self, m: np.ndarray) -> np.ndarray:
        sq = self._pad(m.astype(np.uint8), 0)
        return cv2.resize(sq, (self.size, self.size), interpolation=cv2.INTER_NEAREST)
