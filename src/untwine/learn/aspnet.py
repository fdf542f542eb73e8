"""ASPNet (thesis 4.3.2): p = f(o, g, a), the success of action ``a`` after grasping at ``g``.

The thesis encodes a 224 x 224 triplicated depth image with an ImageNet
ResNet-50, the grasp pixel (u, v) with a fully connected layer of 256 units and
the action's one-hot with a small fully connected layer, concatenates the three
and predicts the success through a hidden layer of 256. No pretrained weights
exist here and the machine is a 2-core CPU, so the image encoder is a small
residual network trained from scratch (the thesis author's public code used a
CIFAR-style ResNet of 16/32/64 channels too): a stride-2 stem and three stages
of two residual blocks (``width``, 2 ``width``, 4 ``width`` channels, strides
1, 2, 2), about 0.2 M weights at ``width`` 16, a few ms per 128 px image.

One addition to the thesis (``local``, on by default): besides the globally
pooled image features, the head gets the deepest features sampled at the grasp
pixel. A globally pooled embedding does not know what lies under the grasp,
and the network would have to learn to relate (u, v) to the image through the
fully connected layers alone; sampling the feature map there gives it the
neighbourhood of the grasp directly. ``local=False`` is the thesis's network.

The input is one channel, the height above the bin floor normalised as PickNet's
(:func:`untwine.learn.nets.normalise_height`), framed by
:class:`untwine.learn.samples.Framing`; (u, v) is the grasp's position in the
framed image as a fraction of its side (:func:`untwine.learn.asp_data.frame_uv`).
"""

from __future__ import annotations

from pathlib import Path
from typing import Any

import numpy as np
import torch
import torch.nn.functional as F
from torch import nn

from untwine.errors import UntwineError
from untwine.learn.asp import ACTIONS
from untwine.learn.checkpoint import model_state, read_checkpoint
from untwine.learn.nets import normalise_height, pick_device

KIND = "aspnet"


class _Block(nn.Module):
    """A basic residual block (two 3x3 convolutions), with a 1x1 projection when the
    shape changes."""

    def __init__(self, cin: int, cout: int, stride: int) -> None:
        super().__init__()
        self.body = nn.Sequential(
            nn.Conv2d(cin, cout, 3, stride, 1, bias=False),
            nn.BatchNorm2d(cout),
            nn.ReLU(inplace=True),
            nn.Conv2d(cout, cout, 3, 1, 1, bias=False),
            nn.BatchNorm2d(cout),
        )
        self.skip: nn.Module = nn.Identity()
        if stride != 1 or cin != cout:
            self.skip = nn.Sequential(
                nn.Conv2d(cin, cout, 1, stride, bias=False), nn.BatchNorm2d(cout)
            )

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        return F.relu(self.body(x) + self.skip(x))


class ASPNet(nn.Module):
    """(heights (B, 1, S, S), uv (B, 2) in [0, 1], action index (B,)) -> success logits (B,)."""

    def __init__(
        self,
        width: int = 16,
        grasp_units: int = 256,
        action_units: int = 16,
        hidden: int = 256,
        local: bool = True,
    ) -> None:
        super().__init__()
        if width < 4 or grasp_units < 1 or action_units < 1 or hidden < 1:
            raise UntwineError("ASPNet sizes must be positive (width at least 4)")
        self.config = {
            "width": width,
            "grasp_units": grasp_units,
            "action_units": action_units,
            "hidden": hidden,
            "local": local,
        }
        w = width
        self.stem = nn.Sequential(
            nn.Conv2d(1, w, 3, 2, 1, bias=False), nn.BatchNorm2d(w), nn.ReLU(inplace=True)
        )
        self.stages = nn.Sequential(
            _Block(w, w, 1),
            _Block(w, w, 1),
            _Block(w, 2 * w, 2),
            _Block(2 * w, 2 * w, 1),
            _Block(2 * w, 4 * w, 2),
            _Block(4 * w, 4 * w, 1),
        )
        self.local = local
        feat = 4 * w * (2 if local else 1)
        self.grasp_fc = nn.Sequential(nn.Linear(2, grasp_units), nn.ReLU(inplace=True))
        self.action_fc = nn.Sequential(nn.Linear(len(ACTIONS), action_units), nn.ReLU(inplace=True))
        self.head = nn.Sequential(
            nn.Linear(feat + grasp_units + action_units, hidden),
            nn.ReLU(inplace=True),
            nn.Linear(hidden, 1),
        )

    def encode(self, x: torch.Tensor) -> torch.Tensor:
        """Heights (B, 1, S, S) -> the deepest feature map (B, C, S/8, S/8)."""
        return self.stages(self.stem(x))

    def score(self, fmap: torch.Tensor, uv: torch.Tensor, action: torch.Tensor) -> torch.Tensor:
        """Logits for one (grasp, action) per row; ``fmap`` has one row per row of ``uv``."""
        parts = [fmap.mean(dim=(2, 3))]
        if self.local:
            # grid_sample's frame: -1 and 1 are the outer edges of the image
            grid = (uv * 2.0 - 1.0).view(-1, 1, 1, 2)
            parts.append(F.grid_sample(fmap, grid, align_corners=False).flatten(1))
        onehot = F.one_hot(action.long(), len(ACTIONS)).to(fmap.dtype)
        parts += [self.grasp_fc(uv), self.action_fc(onehot)]
        return self.head(torch.cat(parts, dim=1)).squeeze(1)

    def forward(self, x: torch.Tensor, uv: torch.Tensor, action: torch.Tensor) -> torch.Tensor:
        return self.score(self.encode(x), uv, action)

    @torch.no_grad()
    def pairs(self, x: torch.Tensor, uv: torch.Tensor) -> torch.Tensor:
        """Success probabilities of every (grasp, action) pair of one image: x (1, 1, S, S),
        uv (G, 2) -> (G, 7). The image is encoded once."""
        fmap = self.encode(x)
        g = len(uv)
        a = torch.arange(len(ACTIONS), device=x.device).repeat(g)
        uv_all = uv.repeat_interleave(len(ACTIONS), dim=0)
        f_all = fmap.expand(g * len(ACTIONS), -1, -1, -1)
        return torch.sigmoid(self.score(f_all, uv_all, a)).view(g, len(ACTIONS))


def as_input(images: np.ndarray) -> torch.Tensor:
    """Framed heights (B, S, S) in metres -> the network input (B, 1, S, S)."""
    return normalise_height(torch.from_numpy(np.ascontiguousarray(images, np.float32)))[:, None]


def load_aspnet(path: Path, device: str = "cpu") -> tuple[ASPNet, dict[str, Any]]:
    """ASPNet in eval mode from a checkpoint, and the checkpoint's metadata."""
    tensors, meta = read_checkpoint(path)
    if meta["kind"] != KIND:
        raise UntwineError(f"{path}: holds {meta['kind']} weights, not {KIND} weights")
    try:
        net = ASPNet(**meta["network"])
        net.load_state_dict(model_state(tensors))
    except (KeyError, TypeError, ValueError, RuntimeError) as exc:
        first = str(exc).splitlines()[0] if str(exc) else type(exc).__name__
        raise UntwineError(f"{path}: weights do not fit ASPNet ({first})") from None
    net.to(pick_device(device)).eval()
    return net, meta
