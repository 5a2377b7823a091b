"""A features extractor for stable-baselines3's ``MultiInputPolicy`` on silhouette observations.

SB3's default image network (``NatureCNN``, 8x8 stride-4 then 4x4 stride-2 convolutions) needs images of
at least 36 px a side, so it fails on 40x30 or 20x15 silhouettes. :class:`SilhouetteExtractor` uses
3x3 convolutions with padding (two of stride 2) and an adaptive average pool to a fixed grid, which
works for any image size down to 1 px and gives the same number of features whatever the resolution
(the weights of one size do not carry to another all the same: the pool averages over more pixels).
"""

from __future__ import annotations

import torch
from gymnasium import spaces
from stable_baselines3.common.preprocessing import get_flattened_obs_dim
from stable_baselines3.common.torch_layers import BaseFeaturesExtractor
from torch import nn

from silenv.core.exceptions import OptionError

__all__ = ["SilhouetteExtractor"]


class SilhouetteExtractor(BaseFeaturesExtractor):
    """Every image key through its own small CNN, the other keys flattened, then one layer to ``features_dim``.

    An image key is any 3-D ``Box`` (channels first: ``(n_cameras, H, W)``, as silenv's envs give them);
    SB3 scales uint8 0..255 images to [0, 1] before they arrive here. Every other key (pose,
    budget_left, ...) is flattened and concatenated as it is, so it should already be of order 1 (the
    training wrappers normalise the pose to [-1, 1]).

    :param observation_space: the env's ``Dict`` observation space.
    :param features_dim: the size of the output.
    :param channels: output channels of the three 3x3 convolutions (strides 2, 2, 1).
    :param grid: ``(rows, columns)`` each image's last feature map is pooled to (4:3, as the cameras).
    """

    def __init__(self, observation_space: spaces.Dict, features_dim: int = 256,
                 channels: tuple[int, int, int] = (16, 32, 32), grid: tuple[int, int] = (3, 4)):
        if not isinstance(observation_space, spaces.Dict):
            raise OptionError(f"SilhouetteExtractor reads Dict observations (MultiInputPolicy), got "
                              f"{type(observation_space).__name__}")
        if features_dim < 1 or len(channels) != 3 or min(channels) < 1 or len(grid) != 2 or min(grid) < 1:
            raise OptionError(f"SilhouetteExtractor needs features_dim >= 1, three channel counts >= 1 and a grid of "
                              f"two sizes >= 1; got {features_dim}, {channels}, {grid}")
        super().__init__(observation_space, features_dim)
        images = {k: s for k, s in observation_space.spaces.items() if isinstance(s, spaces.Box) and len(s.shape) == 3}
        self.image_keys = sorted(images)
        self.vector_keys = sorted(k for k in observation_space.spaces if k not in images)
        c1, c2, c3 = channels
        self.cnns = nn.ModuleDict({
            key: nn.Sequential(
                nn.Conv2d(images[key].shape[0], c1, 3, stride=2, padding=1), nn.ReLU(),
                nn.Conv2d(c1, c2, 3, stride=2, padding=1), nn.ReLU(),
                nn.Conv2d(c2, c3, 3, stride=1, padding=1), nn.ReLU(),
                nn.AdaptiveAvgPool2d(grid), nn.Flatten(),
            )
            for key in self.image_keys
        })
        n_in = len(self.image_keys) * c3 * grid[0] * grid[1]
        n_in += sum(get_flattened_obs_dim(observation_space[k]) for k in self.vector_keys)
        self.head = nn.Sequential(nn.Linear(n_in, features_dim), nn.ReLU())

    def forward(self, observations: dict[str, torch.Tensor]) -> torch.Tensor:
        parts = [self.cnns[k](observations[k]) for k in self.image_keys]
        parts += [torch.flatten(observations[k], start_dim=1) for k in self.vector_keys]
        return self.head(torch.cat(parts, dim=1))
