"""SB3 features extractor for SafflowerPick's `obs_mode="pointcloud"` observation.

The point-cloud observation is either a `spaces.Dict` holding one or more point keys (2-D `Box` of shape
`(N, C)`, C >= 3: world-frame xyz in metres, then optional channels such as rgb in 0..1) and vector keys (1-D
`Box`, e.g. the state vector), or a bare `(N, C)` `Box`. `PointCloudExtractor` encodes every point key with a
small PointNet (shared per-point MLP, then a symmetric max + mean pool, so the feature does not depend on the
order of the points) and concatenates the pooled features with the flattened vector keys, followed by one
linear layer to `features_dim`.

Usage::

    model = PPO("MultiInputPolicy", env, policy_kwargs={"features_extractor_class": PointCloudExtractor,
                                                       "features_extractor_kwargs": {"features_dim": 128}})
"""

from __future__ import annotations

import math
from collections.abc import Sequence

import gymnasium as gym
import torch
from gymnasium import spaces
from stable_baselines3.common.torch_layers import BaseFeaturesExtractor
from torch import nn

__all__ = ["PointCloudExtractor", "PointNetEncoder", "split_point_keys"]


def split_point_keys(observation_space: gym.Space) -> tuple[list[str], list[str]]:
    """Point keys (2-D Box `(N, C)`, C >= 3) and vector keys (1-D Box) of a Dict observation space.

    A bare Box of shape `(N, C)` is returned as one point key named `""`.

    Raises:
        ValueError: for spaces that are neither a Dict of 1-D / 2-D Boxes nor a 2-D Box, or lack point keys.
    """
    if isinstance(observation_space, spaces.Box):
        if len(observation_space.shape) != 2 or observation_space.shape[1] < 3:
            raise ValueError(
                "PointCloudExtractor needs a (N, C>=3) Box or a Dict with one; "
                f"got shape {observation_space.shape}"
            )
        return [""], []
    if not isinstance(observation_space, spaces.Dict):
        raise ValueError(
            f"PointCloudExtractor supports Box or Dict spaces, got {type(observation_space).__name__}"
        )
    point_keys: list[str] = []
    vector_keys: list[str] = []
    for key, sub in observation_space.spaces.items():
        if not isinstance(sub, spaces.Box):
            raise ValueError(
                f"observation key {key!r}: only Box sub-spaces are supported, got {type(sub).__name__}"
            )
        if len(sub.shape) == 2 and sub.shape[1] >= 3:
            point_keys.append(key)
        elif len(sub.shape) <= 1:
            vector_keys.append(key)
        else:
            raise ValueError(
                f"observation key {key!r}: shape {sub.shape} is neither a vector (D,) nor a cloud (N, C>=3)"
            )
    if not point_keys:
        raise ValueError(
            "PointCloudExtractor found no point-cloud key (a (N, C>=3) Box) in the observation space; "
            "use obs_mode='pointcloud' or SB3's default extractors"
        )
    return point_keys, vector_keys


class PointNetEncoder(nn.Module):
    """Shared per-point MLP followed by max and mean pooling (a PointNet without the T-nets).

    Args:
        in_channels: channels per point C (xyz first).
        hidden: widths of the per-point layers.
        center: subtract each cloud's xyz centroid before the MLP and append the centroid to the pooled
            feature (keeps absolute position while making the local shape translation-invariant).
    """

    def __init__(self, in_channels: int, hidden: Sequence[int] = (64, 128), center: bool = True):
        super().__init__()
        if in_channels < 3:
            raise ValueError(f"in_channels must be >= 3 (xyz first), got {in_channels}")
        if not hidden or any(int(h) <= 0 for h in hidden):
            raise ValueError(f"hidden must be a non-empty sequence of positive widths, got {tuple(hidden)}")
        layers: list[nn.Module] = []
        width = in_channels
        for h in hidden:
            layers += [nn.Conv1d(width, int(h), kernel_size=1), nn.ReLU()]
            width = int(h)
        self.mlp = nn.Sequential(*layers)
        self.center = center
        self.out_dim = 2 * width + (3 if center else 0)

    def forward(self, points: torch.Tensor) -> torch.Tensor:
        """Encode clouds.

        Args:
            points: `(B, N, C)` float, xyz in metres first.

        Returns:
            `(B, out_dim)` pooled features.
        """
        if points.ndim != 3:
            raise ValueError(f"points must be (B, N, C), got shape {tuple(points.shape)}")
        x = points
        extra: list[torch.Tensor] = []
        if self.center:
            centroid = x[..., :3].mean(dim=1)  # (B, 3)
            x = torch.cat([x[..., :3] - centroid[:, None, :], x[..., 3:]], dim=-1)
            extra.append(centroid)
        feats = self.mlp(x.transpose(1, 2))  # (B, W, N)
        return torch.cat([feats.amax(dim=2), feats.mean(dim=2), *extra], dim=1)


class PointCloudExtractor(BaseFeaturesExtractor):
    """PointNet features extractor for point-cloud (and mixed Dict) observations.

    Args:
        observation_space: a Dict with `(N, C)` point keys and `(D,)` vector keys, or a bare `(N, C)` Box.
        features_dim: output width.
        hidden: widths of the shared per-point MLP.
        center: see `PointNetEncoder`.
    """

    def __init__(
        self,
        observation_space: gym.Space,
        features_dim: int = 128,
        hidden: Sequence[int] = (64, 128),
        center: bool = True,
    ):
        if int(features_dim) <= 0:
            raise ValueError(f"features_dim must be > 0, got {features_dim}")
        point_keys, vector_keys = split_point_keys(observation_space)
        super().__init__(observation_space, int(features_dim))
        self.point_keys = point_keys
        self.vector_keys = vector_keys

        def sub(key: str) -> spaces.Box:
            return observation_space if key == "" else observation_space.spaces[key]  # type: ignore[return-value]

        self.encoders = nn.ModuleDict(
            {self._module_key(k): PointNetEncoder(sub(k).shape[1], hidden, center) for k in point_keys}
        )
        vec_dim = sum(max(1, math.prod(sub(k).shape)) for k in vector_keys)
        cloud_dim = sum(enc.out_dim for enc in self.encoders.values())
        self.head = nn.Sequential(nn.Linear(cloud_dim + vec_dim, int(features_dim)), nn.ReLU())

    @staticmethod
    def _module_key(key: str) -> str:
        return "cloud" if key == "" else f"k_{key}"

    def forward(self, observations: torch.Tensor | dict[str, torch.Tensor]) -> torch.Tensor:
        """`(B, features_dim)` features of a batch of observations (as SB3 preprocesses them)."""
        parts: list[torch.Tensor] = []
        for key in self.point_keys:
            pts = observations if key == "" else observations[key]  # type: ignore[index]
            parts.append(self.encoders[self._module_key(key)](pts.float()))
        for key in self.vector_keys:
            parts.append(observations[key].float().flatten(start_dim=1))  # type: ignore[index]
        return self.head(torch.cat(parts, dim=1))
