"""Segmentation networks: PointNet, PointNet++ (SSG), PointNet++-MSG and PointSafNet.

``build_model(name, num_classes=4, in_channels=6, profile="cpu", **ablation)`` builds one;
``save_checkpoint`` / ``load_checkpoint`` store and rebuild it (name, profile and every constructor argument
travel in the checkpoint). All models map normalised points ``(B, N, in_channels)`` (see
``perception.data.normalize_points``) to logits ``(B, N, num_classes)`` on the input's device.

Profiles: ``"paper"`` uses the reference layer sizes (yanx27 PointNet++ part segmentation); ``"cpu"`` uses
fewer centroids and neighbours and narrower MLPs so that a model trains in minutes on a 2-core CPU. Radii are
in normalised units (1 unit = ``perception.data.NORM_SCALE_M`` metres).
"""

from __future__ import annotations

import copy
from pathlib import Path
from typing import Any

import torch
from torch import nn

from perception.models.pointnet import PointNetSeg
from perception.models.pointnet2 import PointNet2Seg, SASpec

MODEL_NAMES: tuple[str, ...] = ("pointnet", "pointnet2", "pointnet2_msg", "pointsafnet")
PROFILES: tuple[str, ...] = ("cpu", "paper")
CHECKPOINT_FORMAT = "safflower-seg-v1"
ABLATION_KEYS: tuple[str, ...] = (
    "dsc_layers",
    "star_layers",
    "caa_layers",
    "literal_blocks",
    "star_expansion",
)
TRAIN_HINT = "produce it with: safflower train --model {model} --data DIR --out RUN (weights: RUN/best.pt)"


def _sa(npoint, radii, nsamples, mlps) -> dict:
    return {"npoint": npoint, "radii": radii, "nsamples": nsamples, "mlps": mlps}


# name -> profile -> constructor keyword arguments (plain lists/dicts so that they pickle into checkpoints).
_ARCH: dict[str, dict[str, dict[str, Any]]] = {
    "pointnet": {
        "paper": {"local_mlp": [64, 64], "global_mlp": [64, 128, 1024], "seg_mlp": [512, 256, 128]},
        "cpu": {"local_mlp": [32, 64], "global_mlp": [128, 256], "seg_mlp": [128, 64]},
    },
    "pointnet2": {
        "paper": {
            "sa": [
                _sa(512, [0.2], [32], [[64, 64, 128]]),
                _sa(128, [0.4], [64], [[128, 128, 256]]),
                _sa(None, [], [], [[256, 512, 1024]]),
            ],
            "fp": [[256, 256], [256, 128], [128, 128]],
            "head_width": 128,
        },
        "cpu": {
            "sa": [
                _sa(256, [0.1], [16], [[32, 32, 64]]),
                _sa(64, [0.25], [16], [[64, 64, 128]]),
                _sa(None, [], [], [[128, 256]]),
            ],
            "fp": [[128], [128], [64, 64]],
            "head_width": 64,
        },
    },
}
_ARCH["pointnet2_msg"] = {
    "paper": {
        "sa": [
            _sa(512, [0.1, 0.2, 0.4], [32, 64, 128], [[32, 32, 64], [64, 64, 128], [64, 96, 128]]),
            _sa(128, [0.4, 0.8], [64, 128], [[128, 128, 256], [128, 196, 256]]),
            _sa(None, [], [], [[256, 512, 1024]]),
        ],
        "fp": [[256, 256], [256, 128], [128, 128]],
        "head_width": 128,
    },
    "cpu": {
        "sa": [
            _sa(256, [0.05, 0.1, 0.2], [8, 16, 16], [[16, 16, 32], [32, 32, 64], [32, 32, 64]]),
            _sa(64, [0.2, 0.4], [16, 16], [[64, 64, 128], [64, 64, 128]]),
            _sa(None, [], [], [[128, 256]]),
        ],
        "fp": [[128], [128], [64, 64]],
        "head_width": 64,
    },
}
_ARCH["pointsafnet"] = copy.deepcopy(_ARCH["pointnet2_msg"])
_DEFAULT_ABLATION: dict[str, dict[str, Any]] = {
    "pointnet2": {"dsc_layers": [], "star_layers": [], "caa_layers": []},
    "pointnet2_msg": {"dsc_layers": [], "star_layers": [], "caa_layers": []},
    "pointsafnet": {"dsc_layers": [3], "star_layers": [2], "caa_layers": [3]},
}


def model_kwargs(
    name: str, num_classes: int = 4, in_channels: int = 6, profile: str = "cpu", **ablation
) -> dict:
    """The full constructor arguments of a named model (what a checkpoint stores), validated."""
    if name not in MODEL_NAMES:
        raise ValueError(f"unknown model {name!r}; choose one of {', '.join(MODEL_NAMES)}")
    if profile not in PROFILES:
        raise ValueError(f"unknown profile {profile!r}; choose one of {', '.join(PROFILES)}")
    unknown = set(ablation) - set(ABLATION_KEYS)
    if unknown:
        raise ValueError(f"unknown model options {sorted(unknown)}; valid: {', '.join(ABLATION_KEYS)}")
    if name == "pointnet" and ablation:
        raise ValueError(f"pointnet takes no ablation options, got {sorted(ablation)}")
    kwargs = copy.deepcopy(_ARCH[name][profile])
    if name != "pointnet":
        kwargs.update(copy.deepcopy(_DEFAULT_ABLATION[name]))
        for key, value in ablation.items():
            kwargs[key] = list(value) if key.endswith("_layers") else value
    kwargs.update(num_classes=int(num_classes), in_channels=int(in_channels))
    return kwargs


def build_model(
    name: str, num_classes: int = 4, in_channels: int = 6, profile: str = "cpu", **ablation
) -> nn.Module:
    """Build a segmentation network.

    Args:
        name: one of ``MODEL_NAMES``.
        num_classes: output classes (4: filament, fruit_ball, leaf, stem).
        in_channels: input channels per point (6: xyz + rgb).
        profile: ``"cpu"`` (light, trains on a laptop CPU) or ``"paper"`` (reference sizes).
        **ablation: PointNet++ family only: ``dsc_layers``, ``star_layers``, ``caa_layers`` (SA layer numbers,
            1-based), ``literal_blocks`` (bool), ``star_expansion`` (int).

    Returns:
        The model; ``model.build_info`` holds ``{"name", "profile", "kwargs"}`` for checkpoints.
    """
    kwargs = model_kwargs(name, num_classes, in_channels, profile, **ablation)
    model = PointNetSeg(**kwargs) if name == "pointnet" else PointNet2Seg(**kwargs)
    model.build_info = {"name": name, "profile": profile, "kwargs": kwargs}
    return model


def count_parameters(model: nn.Module) -> int:
    """Number of trainable parameters."""
    return sum(p.numel() for p in model.parameters() if p.requires_grad)


def save_checkpoint(
    path: str | Path, model: nn.Module, meta: dict | None = None, train_state: dict | None = None
) -> None:
    """Write ``{format, name, profile, kwargs, state_dict, meta[, train_state]}`` to ``path`` (atomically).

    ``train_state`` (optimiser, scheduler, rng states) is only read by ``safflower train --resume``.
    """
    info = getattr(model, "build_info", None)
    if info is None:
        raise ValueError("model was not made by build_model(); cannot record how to rebuild it")
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    state = {k: v.detach().cpu() for k, v in model.state_dict().items()}
    payload = {"format": CHECKPOINT_FORMAT, **info, "state_dict": state, "meta": dict(meta or {})}
    if train_state is not None:
        payload["train_state"] = train_state
    tmp = path.with_suffix(path.suffix + ".tmp")
    torch.save(payload, tmp)
    tmp.replace(path)


def load_checkpoint_payload(path: str | Path, map_location: str | torch.device = "cpu") -> dict:
    """The dict of a checkpoint file written by :func:`save_checkpoint` (tensors and plain data only).

    Raises:
        FileNotFoundError: no file at ``path`` (the message says how to train one).
        ValueError: a corrupt file, or not a SafflowerPick segmentation checkpoint (one line).
    """
    path = Path(path)
    if not path.is_file():
        raise FileNotFoundError(f"no weights file at {path}; " + TRAIN_HINT.format(model="pointsafnet"))
    try:
        payload = torch.load(path, map_location=map_location, weights_only=True)  # tensors + plain data
    except Exception as exc:  # corrupt / not a torch file; torch's own text suggests weights_only=False
        raise ValueError(
            f"{path} is not a readable checkpoint (corrupt, truncated or not a torch file: "
            f"{type(exc).__name__}); " + TRAIN_HINT.format(model="pointsafnet")
        ) from None
    keys = ("name", "profile", "kwargs", "state_dict")
    if (
        not isinstance(payload, dict)
        or payload.get("format") != CHECKPOINT_FORMAT
        or not all(k in payload for k in keys)
    ):
        raise ValueError(
            f"{path} is not a SafflowerPick segmentation checkpoint ({CHECKPOINT_FORMAT}); "
            + TRAIN_HINT.format(model="pointsafnet")
        )
    return payload


def load_checkpoint(path: str | Path, map_location: str | torch.device = "cpu") -> tuple[nn.Module, dict]:
    """Rebuild a model from a checkpoint written by :func:`save_checkpoint`.

    Returns:
        ``(model in eval mode, meta)``; ``meta`` also has ``name``, ``profile``, ``kwargs``, ``params``.

    Raises:
        FileNotFoundError: no file at ``path`` (the message says how to train one).
        ValueError: the file is not a SafflowerPick checkpoint or its weights do not fit the model.
    """
    payload = load_checkpoint_payload(path, map_location)
    name, profile, kwargs = payload["name"], payload["profile"], payload["kwargs"]
    mismatch = f"weights in {path} do not match a {name} ({profile}) model"
    try:
        model = PointNetSeg(**kwargs) if name == "pointnet" else PointNet2Seg(**kwargs)
    except (TypeError, ValueError) as exc:  # a checkpoint of another model or version
        raise ValueError(f"{mismatch}: {exc}; retrain: " + TRAIN_HINT.format(model=name)) from None
    model.build_info = {"name": name, "profile": profile, "kwargs": kwargs}
    missing, unexpected = _key_mismatch(model, payload["state_dict"])
    if missing or unexpected:
        raise ValueError(
            f"{mismatch}: missing {missing[:5]}, unexpected {unexpected[:5]}; retrain: "
            + TRAIN_HINT.format(model=name)
        )
    try:
        model.load_state_dict(payload["state_dict"])
    except RuntimeError as exc:  # shape mismatch; torch's message spans several lines
        why = " ".join(str(exc).split())[:300]
        raise ValueError(f"{mismatch}: {why}; retrain: " + TRAIN_HINT.format(model=name)) from None
    model.to(map_location).eval()
    meta = dict(payload.get("meta", {}))
    meta.update(name=name, profile=profile, kwargs=kwargs, params=count_parameters(model))
    return model, meta


def _key_mismatch(model: nn.Module, state: dict) -> tuple[list[str], list[str]]:
    own = set(model.state_dict())
    return sorted(own - set(state)), sorted(set(state) - own)


__all__ = [
    "MODEL_NAMES",
    "PROFILES",
    "PointNet2Seg",
    "PointNetSeg",
    "SASpec",
    "build_model",
    "count_parameters",
    "load_checkpoint",
    "load_checkpoint_payload",
    "model_kwargs",
    "save_checkpoint",
]
