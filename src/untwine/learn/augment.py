"""Table 3.1's augmentations with ``torchvision.transforms.v2``.

Geometric transforms (scale 0.9-1.1, shear +-10 degrees, rotation +-180
degrees, elastic) move the image and its label maps together, because both
go through one v2 call as an ``Image`` and a ``Mask``; photometric ones
(additive Gaussian noise, gamma contrast) touch the image only. PullNet gets
no rotation: its pull direction is encoded by the image's orientation.
"""

from __future__ import annotations

from dataclasses import dataclass

import torch
from torchvision import tv_tensors
from torchvision.transforms import v2


@dataclass(frozen=True)
class AugmentConfig:
    noise_std: float = 0.01
    """Additive Gaussian noise on the [0, 1] input (thesis: 0.01 * 255 on 8-bit)."""
    gamma: tuple[float, float] = (0.5, 2.0)
    scale: tuple[float, float] = (0.9, 1.1)
    shear: float = 10.0
    rotate: float = 180.0
    elastic_alpha: float = 1.0
    elastic_sigma: float = 1.0


class Augment:
    """Callable (image (1, H, W) in [0, 1], labels (C, H, W)) -> augmented pair."""

    def __init__(self, config: AugmentConfig | None = None, rotate: bool = True) -> None:
        c = config or AugmentConfig()
        self.config = c
        self.geometric = v2.Compose(
            [
                v2.RandomAffine(
                    degrees=c.rotate if rotate else 0.0, scale=c.scale, shear=(-c.shear, c.shear)
                ),
                v2.ElasticTransform(alpha=c.elastic_alpha, sigma=c.elastic_sigma),
            ]
        )

    def __call__(
        self, image: torch.Tensor, labels: torch.Tensor, generator: torch.Generator | None = None
    ) -> tuple[torch.Tensor, torch.Tensor]:
        img, lab = self.geometric(tv_tensors.Image(image), tv_tensors.Mask(labels))
        img = img.as_subclass(torch.Tensor)
        lab = lab.as_subclass(torch.Tensor)
        c = self.config
        lo, hi = torch.log(torch.tensor(c.gamma[0])), torch.log(torch.tensor(c.gamma[1]))
        gamma = torch.exp(lo + (hi - lo) * torch.rand((), generator=generator))
        img = img.clamp(0.0, 1.0) ** gamma
        img = img + c.noise_std * torch.randn(img.shape, generator=generator)
        return img.clamp(0.0, 1.0), lab
