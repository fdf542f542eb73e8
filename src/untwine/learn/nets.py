"""PickNet and PullNet (thesis 3.3): ResNet encoders, full-resolution affordance maps.

* :class:`PickNet`: ResNet encoder with U-Net skip connections to two maps,
  PickMap (an isolated part can be picked here) and SepMap (a tangled part is
  here: separate it), trained with MSE on sigmoid outputs; and (new networks)
  one image-level logit, "some part here is liftable", the pick-or-separate
  decision pd takes, trained with BCE against the scene's label.
* :class:`PullNet`: ResNet encoder and bilinear upsampling to one PullMap
  (grasping here and pulling to the right of the image frees one part).
  Trained with BCE on logits; the eight pull directions come from rotating
  the input by pi*i/4 (:func:`untwine.learn.infer.pull_maps`).

The input is one channel: the height map above the bin floor divided by
:data:`HEIGHT_SCALE` and clipped to [0, 1], resized to the network's input
size. No pretrained weights exist here, so the encoders start from scratch and
their first convolution takes one channel instead of a triplicated depth.

``stages`` sets how many of the ResNet's four stages the encoder uses. The
default, 3 (features down to stride 16), suits 128-256 px inputs trained from
scratch on a CPU: the fourth stage holds three quarters of a ResNet18's
weights and at 128 px sees a 4x4 grid, larger than a whole part.
"""

from __future__ import annotations

from typing import NamedTuple

import torch
import torch.nn.functional as F
from torch import nn
from torchvision.models import resnet18, resnet34, resnet50

from untwine.errors import UntwineError

HEIGHT_SCALE = 0.1
"""Metres of height mapped to 1.0 at the network input (taller is clipped)."""

HEAD_BIAS = {"picknet": -3.0, "pullnet": -5.0}
"""Initial logit of the output heads: near the share of labelled pixels (sigmoid(-3) = 0.05),
so training starts from "nothing here" instead of 0.5 everywhere, which an MSE on sigmoid
outputs takes several epochs to unlearn."""

BACKBONES = {"resnet18": resnet18, "resnet34": resnet34, "resnet50": resnet50}


def _encoder(name: str) -> tuple[nn.Module, list[int]]:
    try:
        build = BACKBONES[name]
    except KeyError:
        raise UntwineError(f"unknown backbone {name!r}; known: {', '.join(BACKBONES)}") from None
    net = build(weights=None)
    net.conv1 = nn.Conv2d(1, 64, kernel_size=7, stride=2, padding=3, bias=False)
    expansion = 4 if name == "resnet50" else 1
    channels = [64, 64 * expansion, 128 * expansion, 256 * expansion, 512 * expansion]
    return net, channels


class _Features(nn.Module):
    """The ResNet trunk, returning the features at strides 2, 4, 8, ... (one per stage)."""

    def __init__(self, backbone: str, stages: int = 4) -> None:
        super().__init__()
        if stages not in (3, 4):
            raise UntwineError(f"a ResNet has 3 or 4 stages to use, not {stages}")
        net, channels = _encoder(backbone)
        self.channels = channels[: stages + 1]
        self.stem = nn.Sequential(net.conv1, net.bn1, net.relu)
        self.pool = net.maxpool
        self.layers = nn.ModuleList([net.layer1, net.layer2, net.layer3, net.layer4][:stages])

    def forward(self, x: torch.Tensor) -> list[torch.Tensor]:
        feats = [self.stem(x)]
        y = self.pool(feats[0])
        for layer in self.layers:
            y = layer(y)
            feats.append(y)
        return feats


def _block(cin: int, cout: int) -> nn.Sequential:
    return nn.Sequential(
        nn.Conv2d(cin, cout, 3, padding=1, bias=False),
        nn.BatchNorm2d(cout),
        nn.ReLU(inplace=True),
        nn.Conv2d(cout, cout, 3, padding=1, bias=False),
        nn.BatchNorm2d(cout),
        nn.ReLU(inplace=True),
    )


def _up(y: torch.Tensor, like: torch.Tensor) -> torch.Tensor:
    return F.interpolate(y, size=like.shape[-2:], mode="bilinear", align_corners=False)


class PickOutput(NamedTuple):
    maps: torch.Tensor
    """PickMap and SepMap (B, 2, H, W) in [0, 1]."""
    liftable: torch.Tensor | None
    """(B,) logit that some part in the image is liftable (None: a network without the
    decision head, whose decision compares the maps' maxima)."""


TOP_PIXELS = (1, 10, 100)
"""The decision head sees the mean of each map's top 1, 10 and 100 pixels."""

MATERIAL = 0.05
"""Network input (0.1 m per unit) above which a pixel counts as material: 5 mm."""


def map_statistics(maps: torch.Tensor) -> torch.Tensor:
    """(B, C, H, W) maps -> (B, C * len(TOP_PIXELS)): each map's mean over its highest
    pixels (the first is its maximum)."""
    flat = maps.flatten(2)
    top = flat.topk(min(max(TOP_PIXELS), flat.shape[-1]), dim=-1).values
    return torch.cat([top[..., :k].mean(-1) for k in TOP_PIXELS], dim=1)


class DecisionHead(nn.Module):
    """A logistic regression on standardised image features: ``w . (f - mean) / scale + b``.

    It is not trained with the maps: :func:`untwine.learn.train.fit_decision` fits it, on
    the finished network's features over the training scenes, and fills ``mean`` and
    ``scale``.
    """

    def __init__(self, features: int) -> None:
        super().__init__()
        self.register_buffer("mean", torch.zeros(features))
        self.register_buffer("scale", torch.ones(features))
        self.linear = nn.Linear(features, 1)

    def forward(self, f: torch.Tensor) -> torch.Tensor:
        return self.linear((f - self.mean) / self.scale)[:, 0]


class PickNet(nn.Module):
    """Height map (B, 1, H, W) -> :class:`PickOutput`: PickMap and SepMap, and the
    pick-or-separate logit.

    The U-Net decoder climbs from the deepest stage back to stride 2 through a
    skip connection at every stride; the last factor of 2 is bilinear (a
    full-resolution convolution would triple the cost on a CPU for no gain at
    these scales). The decision head (:class:`DecisionHead`) reads
    :meth:`image_features`: the deepest features (mean and max over the image), the
    decoder's last features (max over the image), :func:`map_statistics` of the two
    maps (their maxima, which issue 6's rule compared, and the means of their top
    pixels) and the share of the image that is material.
    """

    def __init__(
        self,
        backbone: str = "resnet18",
        stages: int = 3,
        width: int = 16,
        decision_head: bool = True,
    ) -> None:
        super().__init__()
        self.encoder = _Features(backbone, stages)
        c = self.encoder.channels
        widths = [width * 2**k for k in range(len(c) - 1)]  # stride 2, 4, 8, ...
        blocks = []
        deep = c[-1]
        for level in range(len(c) - 2, -1, -1):
            blocks.append(_block(deep + c[level], widths[level]))
            deep = widths[level]
        self.decoder = nn.ModuleList(blocks)
        self.head = nn.Conv2d(width, 2, 1)
        nn.init.constant_(self.head.bias, HEAD_BIAS["picknet"])
        self.features = 2 * c[-1] + width + 2 * len(TOP_PIXELS) + 1
        self.decide = DecisionHead(self.features) if decision_head else None

    def _decode(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """The maps (B, 2, H, W), the deepest features and the decoder's last features."""
        f = self.encoder(x)
        y = f[-1]
        for block, skip in zip(self.decoder, reversed(f[:-1]), strict=True):
            y = block(torch.cat([_up(y, skip), skip], dim=1))
        return torch.sigmoid(_up(self.head(y), x)), f[-1], y

    @staticmethod
    def _pool(
        x: torch.Tensor, maps: torch.Tensor, deep: torch.Tensor, y: torch.Tensor
    ) -> torch.Tensor:
        deep = deep.flatten(2)
        material = (x > MATERIAL).flatten(1).float().mean(1, keepdim=True)
        pooled = [deep.mean(-1), deep.amax(-1), y.flatten(2).amax(-1), map_statistics(maps)]
        return torch.cat([*pooled, material], dim=1)

    def image_features(self, x: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """The maps (B, 2, H, W) and the decision head's input (B, ``features``)."""
        maps, deep, y = self._decode(x)
        return maps, self._pool(x, maps, deep, y)

    def forward(self, x: torch.Tensor) -> PickOutput:
        maps, deep, y = self._decode(x)
        if self.decide is None:  # training the maps: no pooling, no top-k
            return PickOutput(maps, None)
        return PickOutput(maps, self.decide(self._pool(x, maps, deep, y)))


class PullNet(nn.Module):
    """Height map (B, 1, H, W) -> PullMap logits (B, 1, H, W) for pulling to the right.

    The two deepest stages are merged, reduced, upsampled bilinearly to stride 4,
    refined with the stride-4 features and upsampled bilinearly to full size.
    """

    def __init__(self, backbone: str = "resnet18", stages: int = 3, width: int = 64) -> None:
        super().__init__()
        self.encoder = _Features(backbone, stages)
        c = self.encoder.channels
        self.reduce = nn.Sequential(
            nn.Conv2d(c[-1] + c[-2], width, 1), nn.BatchNorm2d(width), nn.ReLU(inplace=True)
        )
        self.refine = _block(width + c[1], width)
        self.head = nn.Conv2d(width, 1, 1)
        nn.init.constant_(self.head.bias, HEAD_BIAS["pullnet"])

    def forward(self, x: torch.Tensor) -> torch.Tensor:
        f = self.encoder(x)
        y = self.reduce(torch.cat([_up(f[-1], f[-2]), f[-2]], dim=1))
        y = self.refine(torch.cat([_up(y, f[1]), f[1]], dim=1))
        return _up(self.head(y), x)


NETWORKS = {"picknet": PickNet, "pullnet": PullNet}


def make_network(
    kind: str, backbone: str = "resnet18", stages: int = 3, decision_head: bool = True
) -> nn.Module:
    """A fresh network; ``decision_head`` (PickNet): with the pick-or-separate logit
    (False: the weights of issue 6, trained before it existed)."""
    if kind == "picknet":
        return PickNet(backbone, stages, decision_head=decision_head)
    try:
        cls = NETWORKS[kind]
    except KeyError:
        raise UntwineError(f"unknown network {kind!r}; known: {', '.join(NETWORKS)}") from None
    return cls(backbone, stages)


def normalise_height(height: torch.Tensor) -> torch.Tensor:
    """Metres above the floor -> network input in [0, 1] (NaN counts as floor)."""
    return torch.nan_to_num(height, nan=0.0).clamp(0.0, HEIGHT_SCALE) / HEIGHT_SCALE


def pick_device(name: str) -> torch.device:
    if name == "auto":
        return torch.device("cuda" if torch.cuda.is_available() else "cpu")
    if name.startswith("cuda") and not torch.cuda.is_available():
        raise UntwineError("--device cuda asked for, but no CUDA device is available")
    try:
        return torch.device(name)
    except RuntimeError:
        raise UntwineError(f"unknown device {name!r}: use auto, cpu or cuda") from None
