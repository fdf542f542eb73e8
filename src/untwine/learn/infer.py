"""Inference: height map -> PickMap / SepMap, and the best of eight PullMaps.

Everything runs in eval mode without gradients. Inputs are framed like the
training samples (:class:`untwine.learn.samples.Framing`: padded to a square,
resized), and maps come back in the observation's pixel frame.
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import cv2
import numpy as np
import torch

from untwine.learn.checkpoint import load_network
from untwine.learn.nets import normalise_height
from untwine.learn.samples import Framing
from untwine.vision.depth import DepthFrame

N_DIRECTIONS = 8


def _input(height: np.ndarray, size: int) -> torch.Tensor:
    return normalise_height(torch.from_numpy(height.astype(np.float32)))[None, None]


def _unframe(m: np.ndarray, framing: Framing, shape: tuple[int, int]) -> np.ndarray:
    """A map on the sample grid -> the crop's pixel grid."""
    sq = cv2.resize(
        m.astype(np.float32), (framing.side, framing.side), interpolation=cv2.INTER_LINEAR
    )
    h, w = shape
    return sq[framing.pad_y : framing.pad_y + h, framing.pad_x : framing.pad_x + w]


@dataclass
class PickPrediction:
    pick: np.ndarray
    """PickMap on the height map's pixels, in [0, 1]."""
    sep: np.ndarray
    """SepMap on the height map's pixels, in [0, 1]."""
    liftable: float | None
    """Probability that some part in the image is liftable (None: weights without the
    decision head)."""

    def picks(self, threshold: float = 0.5) -> bool:
        """pd's decision: pick (True) or separate. The decision head's probability of a
        liftable part at least ``threshold`` (0.5: the head's balanced decision), or,
        without the head, PickMap's maximum at least SepMap's."""
        if self.liftable is not None:
            return self.liftable >= threshold
        return float(self.pick.max()) >= float(self.sep.max())


class PickNetModel:
    """A loaded PickNet: ``predict(hmap)`` gives its maps on the height map's pixels and
    its pick-or-separate decision."""

    def __init__(self, path: str | Path, device: str = "cpu") -> None:
        self.net, self.meta = load_network(Path(path), device, kind="picknet")
        self.size = int(self.meta["size"])
        self.device = next(self.net.parameters()).device

    @torch.no_grad()
    def predict(self, hmap: DepthFrame) -> PickPrediction:
        framing = Framing.of(hmap.shape, self.size)
        x = _input(framing.heights(hmap.data), self.size).to(self.device)
        out = self.net(x)
        maps = out.maps[0].cpu().numpy()
        liftable = None if out.liftable is None else float(torch.sigmoid(out.liftable[0]))
        return PickPrediction(
            _unframe(maps[0], framing, hmap.shape),
            _unframe(maps[1], framing, hmap.shape),
            liftable,
        )


def rotate_about_centre(angle_rad: float, size: int) -> np.ndarray:
    """2x3 affine of sample pixels rotating by ``angle_rad`` counter-clockwise on screen."""
    return cv2.getRotationMatrix2D(
        ((size - 1) / 2.0, (size - 1) / 2.0), float(np.degrees(angle_rad)), 1.0
    )


@dataclass
class PullChoice:
    u: float
    v: float
    """Pixel in the height map's frame."""
    direction: tuple[float, float]
    """Unit pull direction in pixels (du, dv) of the height map."""
    index: int
    score: float
    maps: np.ndarray
    """(8, S, S) PullMaps on the rotated sample grids (probabilities)."""


class PullNetModel:
    """A loaded PullNet: the best (pixel, direction) over eight rotations of the input."""

    def __init__(self, path: str | Path, device: str = "cpu") -> None:
        self.net, self.meta = load_network(Path(path), device, kind="pullnet")
        self.size = int(self.meta["size"])
        self.device = next(self.net.parameters()).device

    @torch.no_grad()
    def choose(self, hmap: DepthFrame, mask: np.ndarray | None = None) -> PullChoice:
        """Rotate the framed height map by pi*i/4 (i = 0..7), predict "pull right" maps,
        take the best pixel over all eight and map it and its direction back.

        ``mask`` (the height map's shape) restricts the pull point.
        """
        framing = Framing.of(hmap.shape, self.size)
        sample = framing.heights(hmap.data)
        s = self.size
        inputs, affines = [], []
        for i in range(N_DIRECTIONS):
            a = rotate_about_centre(np.pi * i / 4, s)
            affines.append(a)
            inputs.append(
                cv2.warpAffine(sample, a, (s, s), flags=cv2.INTER_LINEAR, borderValue=0.0)
            )
        x = normalise_height(torch.from_numpy(np.stack(inputs)))[:, None].to(self.device)
        maps = torch.sigmoid(self.net(x))[:, 0].cpu().numpy()
        allowed = None
        if mask is not None:
            m = framing.mask(mask.astype(np.uint8))
            allowed = [cv2.warpAffine(m, a, (s, s), flags=cv2.INTER_NEAREST) > 0 for a in affines]
        best = (-1.0, 0, 0, 0)
        for i in range(N_DIRECTIONS):
            mi = maps[i] if allowed is None else np.where(allowed[i], maps[i], -1.0)
            k = int(np.argmax(mi))
            if mi.flat[k] > best[0]:
                best = (float(mi.flat[k]), i, k % s, k // s)
        score, i, ur, vr = best
        inv = cv2.invertAffineTransform(affines[i])
        us, vs = inv @ np.array([ur, vr, 1.0])
        # "right" (+u) in rotated image i is this direction in the unrotated sample
        d = inv[:, :2] @ np.array([1.0, 0.0])
        d = d / np.linalg.norm(d)
        sc = framing.scale
        u = (us + 0.5) / sc - 0.5 - framing.pad_x
        v = (vs + 0.5) / sc - 0.5 - framing.pad_y
        return PullChoice(float(u), float(v), (float(d[0]), float(d[1])), i, score, maps)
