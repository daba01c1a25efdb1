"""``safflower train``: train a segmentation network on a generated dataset.

Adam + cross-entropy, augmentation (``--augment``: ``transfer``, the default, changes colour widely and thins,
crops and occludes the clouds so the network leans on shape and place; ``basic`` is the original rotation,
scale, jitter and brightness; see ``perception.augment.AUGMENT_PRESETS``), xyz+rgb or xyz-only input
(``--channels``), N points resampled per cloud every epoch, cosine learning-rate decay, checkpoint selection
on the *validation* mIoU (never test).
The run folder gets ``best.pt`` (best val mIoU), ``last.pt`` (with optimiser state, for ``--resume``),
``metrics.csv`` (one row per epoch), ``curves.png`` (loss and mIoU) and ``run.json`` (settings, wall time,
best epoch, machine).
"""

from __future__ import annotations

import csv
import json
import logging
import math
import os
import platform
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from pathlib import Path

import numpy as np
import torch
import torch.distributed as dist
from torch import nn
from torch.nn.parallel import DistributedDataParallel

from perception.augment import AUGMENT_PRESETS
from perception.data import (
    CHANNELS,
    NORM_SCALE_M,
    SPACING_KEY,
    CloudDataset,
    reference_spacing,
    select_channels,
)
from perception.evaluate import evaluate_model, resolve_device
from perception.labels import CLASS_NAMES, parse_classes
from perception.models import (
    MODEL_NAMES,
    PROFILES,
    build_model,
    count_parameters,
    load_checkpoint_payload,
    model_kwargs,
    save_checkpoint,
)
from perception.segment import resolve_weights
from perception.validate import check_choice, check_number

log = logging.getLogger(__name__)

RUN_FILES = ("best.pt", "last.pt", "metrics.csv", "curves.png", "run.json")
"""Files a training run writes into its folder."""

CSV_FIELDS = (
    "epoch", "lr", "train_loss", "train_accuracy", "val_loss", "val_accuracy", "val_miou",
    "val_miou_per_cloud", "epoch_s", "elapsed_s",
)  # fmt: skip


RESUME_FREE: tuple[str, ...] = ("epochs", "max_minutes", "threads", "device", "resume", "out", "data", "init")
"""`TrainConfig` fields a `--resume` may change (how long and where it runs); every other setting is the
run's own, read from its ``last.pt``, and a different value is refused."""

LR_FLOOR = 0.01
"""The cosine schedule decays the learning rate to this fraction of ``lr``."""


def planned_lr(epoch: int, plan: dict, floor_lr: float) -> float:
    """The learning rate of `epoch` (1-based) under a cosine plan, decaying to `floor_lr`.

    A plan ``{"start_epoch": s, "epochs": E, "lr": a}`` runs a half cosine from `a` (at epoch s + 1) to
    `floor_lr` (after epoch E). A run's first plan is (0, epochs, lr): torch's ``CosineAnnealingLR`` in
    closed form. A ``--resume`` with more (or fewer) ``--epochs`` starts a new plan at the last epoch
    trained, from the rate the old plan gives the next epoch: the rate never goes back up.
    """
    s, e, a = int(plan["start_epoch"]), int(plan["epochs"]), float(plan["lr"])
    t = min(max(epoch - 1 - s, 0), e - s)
    return floor_lr + (a - floor_lr) * (1.0 + math.cos(math.pi * t / (e - s))) / 2.0


@dataclass(frozen=True)
class TrainConfig:
    """Settings of one training run.

    Attributes:
        model: one of ``perception.models.MODEL_NAMES``.
        data: dataset folder with ``train/`` and ``val/``.
        out: run folder (created).
        profile: ``"cpu"`` or ``"paper"`` layer sizes.
        epochs: passes over the training split, >= 1.
        batch_size: clouds per step, >= 2 (BatchNorm needs two clouds; a one-cloud batch is skipped).
        num_points: points sampled per cloud, >= 16.
        lr: Adam learning rate, > 0 (cosine-decayed to 1% over ``epochs``).
        weight_decay: Adam weight decay, >= 0.
        seed: seed of initialisation, sampling and augmentation.
        device: ``"auto"`` (CUDA when present), ``"cpu"`` or ``"cuda"``.
        resume: continue from ``out/last.pt``.
        init: fine-tune: start from these weights (a checkpoint path or a shipped model name, e.g.
            ``"pointsafnet"``; the same model, profile and channels), with a fresh optimiser and schedule.
        max_minutes: stop (after validating) once this wall time is spent; None: no limit.
        sampling: how the N points are drawn: ``"fps"`` (as the env's ``perception.preprocess``) or
            ``"random"`` (as the paper).
        class_weighting: ``"none"`` or ``"inv_sqrt"`` (cross-entropy weights ~ 1/sqrt(class frequency)).
        threads: torch CPU threads (0: leave torch's default).
        augment: training augmentation preset, a key of ``perception.augment.AUGMENT_PRESETS`` (``"transfer"``
            or ``"basic"``).
        channels: network input, ``"xyzrgb"`` (in_channels 6) or ``"xyz"`` (3: colour ignored).
        ablation: extra model options (``dsc_layers``, ``star_layers``, ``caa_layers``, ``literal_blocks``).
        classes: the class map, names of label ids 0..K-1 in the data (default this project's four organs);
            the model gets K outputs and the checkpoint keeps the names. With ``init``, the classifier rows
            of classes the init weights know (by name) are copied, the others start fresh.
    """

    model: str
    data: str
    out: str
    profile: str = "cpu"
    epochs: int = 30
    batch_size: int = 8
    num_points: int = 1024
    lr: float = 1e-3
    weight_decay: float = 1e-4
    seed: int = 0
    device: str = "auto"
    resume: bool = False
    init: str | None = None
    max_minutes: float | None = None
    sampling: str = "fps"
    class_weighting: str = "none"
    threads: int = 0
    augment: str = "transfer"
    channels: str = "xyzrgb"
    ablation: dict = field(default_factory=dict)
    classes: tuple[str, ...] = CLASS_NAMES

    def __post_init__(self) -> None:
        object.__setattr__(self, "classes", parse_classes(self.classes))
        owner = "TrainConfig"
        check_choice(owner, "model", self.model, MODEL_NAMES)
        check_choice(owner, "profile", self.profile, PROFILES)
        check_number(owner, "epochs", self.epochs, 1, 10**6, integer=True)
        check_number(owner, "batch_size", self.batch_size, 2, 4096, integer=True)  # BatchNorm needs 2 clouds
        check_number(owner, "num_points", self.num_points, 16, 10**6, integer=True)
        check_number(owner, "lr", self.lr, 0.0, 10.0, lo_open=True)
        check_number(owner, "weight_decay", self.weight_decay, 0.0, 10.0)
        check_number(owner, "threads", self.threads, 0, 1024, integer=True)
        if self.max_minutes is not None:
            check_number(owner, "max_minutes", self.max_minutes, 0.0, 1e6, lo_open=True)
        check_choice(owner, "sampling", self.sampling, ("fps", "random"))
        check_choice(owner, "class_weighting", self.class_weighting, ("none", "inv_sqrt"))
        check_choice(owner, "augment", self.augment, tuple(AUGMENT_PRESETS))
        check_choice(owner, "channels", self.channels, tuple(CHANNELS))
        model_kwargs(self.model, profile=self.profile, **self.ablation)  # ValueError on bad ablation keys
        if self.init is not None and self.resume:
            raise ValueError("give --init (fine-tune from weights) or --resume (continue a run), not both")


def _class_weights(dataset: CloudDataset, mode: str) -> torch.Tensor | None:
    if mode == "none":
        return None
    counts = dataset.label_counts().astype(np.float64)
    freq = counts / max(counts.sum(), 1)
    w = 1.0 / np.sqrt(np.maximum(freq, 1e-4))
    return torch.tensor(w / w.mean(), dtype=torch.float32)


def _save_curves(rows: list[dict], path: Path) -> None:
    import matplotlib  # heavy: figures only

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt  # heavy: figures only

    ep = [r["epoch"] for r in rows]
    fig, (a, b) = plt.subplots(1, 2, figsize=(9, 3.4))
    a.plot(ep, [r["train_loss"] for r in rows], label="train")
    a.plot(ep, [r["val_loss"] for r in rows], label="val")
    a.set_xlabel("epoch")
    a.set_ylabel("cross-entropy")
    a.legend()
    b.plot(ep, [r["val_miou"] for r in rows], label="val mIoU (split)")
    b.plot(ep, [r["val_miou_per_cloud"] for r in rows], label="val mIoU (per cloud)")
    b.set_xlabel("epoch")
    b.set_ylim(0, 1)
    b.legend()
    fig.tight_layout()
    fig.savefig(path, dpi=100)
    plt.close(fig)


def train(cfg: TrainConfig, progress: Callable[[int, int, dict], None] | None = None) -> dict:
    """Train one model; returns the ``run.json`` summary.

    Args:
        cfg: run settings.
        progress: optional callback ``(epoch, step, {"loss": ...})`` after every optimiser step (the CLI
            draws a progress bar with it).
    """
    t_start = time.perf_counter()
    out = Path(cfg.out)
    out.mkdir(parents=True, exist_ok=True)
    device = resolve_device(cfg.device)
    if cfg.threads:
        torch.set_num_threads(cfg.threads)
    train_set = CloudDataset(
        cfg.data,
        "train",
        cfg.num_points,
        augment=AUGMENT_PRESETS[cfg.augment],
        sampling=cfg.sampling,
        classes=cfg.classes,
    )
    val_set = CloudDataset(cfg.data, "val", cfg.num_points, sampling=cfg.sampling, classes=cfg.classes)
    check_train_size(len(train_set), cfg.data)
    with torch.random.fork_rng(devices=[]):
        torch.manual_seed(cfg.seed)
        channels = CHANNELS[cfg.channels]
        model = build_model(
            cfg.model, num_classes=len(cfg.classes), profile=cfg.profile, in_channels=channels, **cfg.ablation
        ).to(device)
        if cfg.init is not None:
            _load_init(model, cfg, device)
        return _fit(cfg, model, train_set, val_set, device, out, t_start, progress)


def init_path(init: str) -> Path:
    """The checkpoint file of `--init` (a path or a shipped model name)."""

    return resolve_weights(init)


def _load_init(model: nn.Module, cfg: TrainConfig, device: torch.device) -> None:
    """Load the `--init` weights into a freshly built model (ValueError when they are another model's).

    The classifier's rows follow the class names: a class of `cfg.classes` the init weights know takes
    their row (also in another order); a new class keeps its fresh initialisation.
    """
    path = init_path(cfg.init)
    state = load_checkpoint_payload(path, device)
    if state["name"] != cfg.model or state["profile"] != cfg.profile:
        raise ValueError(f"--init: {path} holds a {state['name']} ({state['profile']}), not a {cfg.model}")
    if state["kwargs"].get("in_channels", 6) != CHANNELS[cfg.channels]:
        raise ValueError(f"--init: {path} takes other input channels than --channels {cfg.channels}")
    weights = dict(state["state_dict"])
    known = tuple(state.get("meta", {}).get("classes", CLASS_NAMES))
    if known != cfg.classes:
        own = model.state_dict()
        for key in (k for k in weights if k.startswith("classifier.")):  # every model's output layer
            rows = own[key].clone()
            for j, name in enumerate(cfg.classes):
                if name in known:
                    rows[j] = weights[key][known.index(name)]
            weights[key] = rows
        shared = [c for c in cfg.classes if c in known]
        log.info("--init: classifier rows of %s from %s, fresh for the others", shared, path)
    model.load_state_dict(weights)


def check_train_size(n_train: int, data: str) -> None:
    """Refuse a train split of fewer than 2 clouds (every batch would be skipped: nothing trained)."""
    if 0 < n_train < 2:
        raise ValueError(f"the train split of {data} holds {n_train} cloud; training needs >= 2")


def _world() -> tuple[int, int]:
    """(rank, world size) of this process: (0, 1) unless torch.distributed is initialised (`--ddp`)."""

    if dist.is_available() and dist.is_initialized():
        return dist.get_rank(), dist.get_world_size()
    return 0, 1


def _rank_order(n: int, seed: int, epoch: int, rank: int, world: int) -> np.ndarray:
    """This rank's clouds of an epoch: one permutation shared by the ranks (seeded by (seed, epoch)), dealt
    out round-robin and cut to the same length on every rank (every rank takes the same number of steps)."""
    order = np.random.default_rng([seed, epoch]).permutation(n)
    return order[rank::world][: n // world]


def _any_rank(flag: bool) -> bool:
    """True on every rank when `flag` is true on any (the ranks stop at the same step)."""

    t = _control([1.0 if flag else 0.0])
    dist.all_reduce(t, op=dist.ReduceOp.MAX)
    return bool(t.item() > 0)


def _from_rank0(flag: bool) -> bool:
    """Rank 0's `flag` on every rank (rank 0 decides when the run stops)."""

    t = _control([1.0 if flag else 0.0])
    dist.broadcast(t, src=0)
    return bool(t.item() > 0)


def _fit(cfg, model, train_set, val_set, device, out, t_start, progress) -> dict:
    """The epochs of `train` (from `out/last.pt` with `cfg.resume`); returns the run's summary (run.json)."""
    rank, world = _world()
    if world > 1 and cfg.resume:
        raise ValueError("--resume is not supported with --ddp; resume in one process")
    net = model
    if world > 1:
        net = DistributedDataParallel(model, device_ids=[device.index] if device.type == "cuda" else None)
    opt = torch.optim.Adam(model.parameters(), lr=cfg.lr, weight_decay=cfg.weight_decay)
    plan = {"start_epoch": 0, "epochs": cfg.epochs, "lr": cfg.lr}
    weights = _class_weights(train_set, cfg.class_weighting)
    loss_fn = nn.CrossEntropyLoss(weight=None if weights is None else weights.to(device))
    rng = np.random.default_rng(cfg.seed)
    rows: list[dict] = []
    start_epoch, best_miou, best_epoch, prior_s = 1, -1.0, 0, 0.0
    if cfg.resume:
        plan, rows, start_epoch, best_miou, best_epoch, prior_s = _resume(cfg, model, opt, rng, out, device)
    deadline = None if cfg.max_minutes is None else t_start + 60.0 * cfg.max_minutes - prior_s
    meta_base = {
        "num_points": cfg.num_points,
        SPACING_KEY: reference_spacing(train_set),  # the density the network learns (density matching)
        "sampling": cfg.sampling,
        "norm_scale_m": NORM_SCALE_M,
        "channels": cfg.channels,
        "classes": list(cfg.classes),
        "augment": _augment_settings(cfg),
        "config": _jsonable(cfg),
    }
    stopped_early = False
    for epoch in range(start_epoch, cfg.epochs + 1):
        t_ep = time.perf_counter()
        for group in opt.param_groups:
            group["lr"] = planned_lr(epoch, plan, cfg.lr * LR_FLOOR)
        model.train()
        if world > 1:  # each rank its share of one shared permutation, its own sampling draws
            order = _rank_order(len(train_set), cfg.seed, epoch, rank, world)
            draws = np.random.default_rng([cfg.seed, epoch, rank])
            batches = train_set.batches(cfg.batch_size, draws, order=order)
        else:
            batches = train_set.batches(cfg.batch_size, rng)
        losses, correct, seen, late = _train_epoch(
            net, model, opt, loss_fn, batches, device, epoch, world, deadline, progress
        )
        stopped_early = stopped_early or late
        lr = opt.param_groups[0]["lr"]
        if rank != 0:  # rank 0 validates and writes the run's files; the others wait for its decision
            if _from_rank0(False):
                break
            continue
        best_miou, best_epoch = _record_epoch(
            cfg, model, opt, val_set, device, out, epoch, lr, losses, correct, seen, rows, rng, plan,
            meta_base, best_miou, best_epoch, prior_s, t_start, t_ep,
        )  # fmt: skip
        stop = stopped_early or (deadline is not None and time.perf_counter() > deadline)
        if world > 1:
            _from_rank0(stop)
        if stop:
            stopped_early = True
            break
    wall = prior_s + time.perf_counter() - t_start
    ddp = _ddp_record(model, world)
    if rank != 0:
        return {"rank": rank, **ddp}
    summary = _summary(
        cfg, model, rows, stopped_early, best_epoch, best_miou, wall, train_set, val_set, device, ddp
    )
    (out / "run.json").write_text(json.dumps(summary, indent=2))
    return summary


def _record_epoch(
    cfg, model, opt, val_set, device, out, epoch, lr, losses, correct, seen, rows, rng, plan, meta_base,
    best_miou, best_epoch, prior_s, t_start, t_ep,
) -> tuple[float, int]:  # fmt: skip
    """Rank 0 after an epoch: validate, append its metric row to `rows`, write best.pt (a better val mIoU),
    last.pt (with the training state), metrics.csv and curves.png. Returns (best val mIoU, best epoch)."""
    val, _ = evaluate_model(
        model, val_set, device, seed=cfg.seed, batch_size=cfg.batch_size, class_names=cfg.classes
    )
    elapsed = prior_s + time.perf_counter() - t_start
    row = {
        "epoch": epoch, "lr": lr, "train_loss": float(np.mean(losses)) if losses else float("nan"),
        "train_accuracy": correct / max(seen, 1), "val_loss": val["loss"],
        "val_accuracy": val["accuracy"],
        "val_miou": val["miou"], "val_miou_per_cloud": val["miou_per_cloud"],
        "epoch_s": time.perf_counter() - t_ep, "elapsed_s": elapsed,
    }  # fmt: skip
    rows.append(row)
    log.info("epoch %d: train loss %.4f val mIoU %.4f", epoch, row["train_loss"], row["val_miou"])
    meta = {
        **meta_base,
        "epoch": epoch,
        "val": {k: val[k] for k in ("accuracy", "iou", "miou", "miou_per_cloud")},
    }
    if losses and val["miou"] > best_miou:  # never save an epoch that trained no batch as best
        best_miou, best_epoch = val["miou"], epoch
        save_checkpoint(out / "best.pt", model, meta)
    train_state = {
        "optimizer": opt.state_dict(), "lr_plan": plan, "rng": rng.bit_generator.state,
        "torch_rng": torch.get_rng_state(), "rows": rows, "epoch": epoch, "best_miou": best_miou,
        "best_epoch": best_epoch, "wall_s": elapsed,
    }  # fmt: skip
    save_checkpoint(out / "last.pt", model, meta, train_state=train_state)
    _write_csv(rows, out / "metrics.csv")
    _save_curves(rows, out / "curves.png")
    return best_miou, best_epoch


def _resume(cfg, model, opt, rng, out, device) -> tuple[dict, list[dict], int, float, int, float]:
    """Load `out/last.pt` into `model`, `opt` and `rng` (its settings checked against `cfg`).

    Returns:
        (learning-rate plan, metric rows, first epoch to run, best val mIoU, best epoch, wall seconds so far).
    """
    last = out / "last.pt"
    if not last.is_file():
        raise FileNotFoundError(f"--resume: no {last}; start a run without --resume first")
    state = load_checkpoint_payload(last, device)
    if "train_state" not in state:
        raise ValueError(f"--resume: {last} holds no training state; start a run without --resume")
    if state["name"] != cfg.model or state["profile"] != cfg.profile:
        raise ValueError(
            f"--resume: {last} holds a {state['name']} ({state['profile']}) run, not {cfg.model}"
        )
    if state["kwargs"].get("in_channels", 6) != CHANNELS[cfg.channels]:
        raise ValueError(f"--resume: {last} was trained with other input channels than {cfg.channels}")
    if tuple(state.get("meta", {}).get("classes", CLASS_NAMES)) != cfg.classes:
        raise ValueError(f"--resume: {last} was trained with another class map than --classes")
    _check_resumed_settings(cfg, state.get("meta", {}).get("config") or {}, last)
    model.load_state_dict(state["state_dict"])
    ts = state["train_state"]
    opt.load_state_dict(ts["optimizer"])
    plan = ts.get("lr_plan") or {"start_epoch": 0, "epochs": ts["scheduler"]["T_max"], "lr": cfg.lr}
    if ts["epoch"] >= cfg.epochs:
        raise ValueError(
            f"--resume: {last} has trained {ts['epoch']} epochs already; give --epochs above that"
        )
    if plan["epochs"] != cfg.epochs:  # more (or fewer) epochs: decay on from where the run stands
        floor = cfg.lr * LR_FLOOR
        plan = {"start_epoch": ts["epoch"], "epochs": cfg.epochs,
                "lr": planned_lr(ts["epoch"] + 1, plan, floor)}  # fmt: skip
    rng.bit_generator.state = ts["rng"]
    torch.set_rng_state(ts["torch_rng"])
    return plan, ts["rows"], ts["epoch"] + 1, ts["best_miou"], ts["best_epoch"], ts["wall_s"]


def _train_epoch(net, model, opt, loss_fn, batches, device, epoch, world, deadline, progress):
    """One epoch's optimiser steps over `batches`; stops at the step past `deadline` (wall clock).

    Returns:
        (per-step losses, correctly labelled points, points seen, whether the deadline stopped it).
    """
    losses, correct, seen = [], 0, 0
    for step, (x, y) in enumerate(batches, start=1):
        x, y = select_channels(x, model).to(device), y.to(device)
        if x.shape[0] < 2:  # BatchNorm needs more than one value per channel (same on every rank)
            continue
        logits = net(x)
        loss = loss_fn(logits.reshape(-1, logits.shape[-1]), y.reshape(-1))
        opt.zero_grad(set_to_none=True)
        loss.backward()
        opt.step()
        losses.append(loss.item())
        correct += int((logits.argmax(-1) == y).sum())
        seen += y.numel()
        if progress is not None:
            progress(epoch, step, {"loss": losses[-1]})
        late = deadline is not None and time.perf_counter() > deadline
        if world > 1 and deadline is not None:  # the ranks agree on the step they stop at
            late = _any_rank(late)
        if late:
            return losses, correct, seen, True
    return losses, correct, seen, False


def _summary(
    cfg, model, rows, stopped_early, best_epoch, best_miou, wall, train_set, val_set, device, ddp
) -> dict:
    """The run's summary (run.json); `ddp` the process group's record (`_ddp_record`)."""
    return {
        "model": cfg.model,
        "profile": cfg.profile,
        "params": count_parameters(model),
        "config": _jsonable(cfg),
        "augment_settings": _augment_settings(cfg),
        "epochs_run": rows[-1]["epoch"] if rows else 0,
        "stopped_by_max_minutes": stopped_early,
        "best_epoch": best_epoch,
        "best_val_miou": best_miou,
        "best_val": rows[best_epoch - 1] if best_epoch else None,
        "wall_time_s": wall,
        "n_train": len(train_set),
        "n_val": len(val_set),
        "device": str(device),
        **ddp,
        "machine": {
            "cpu_count": os.cpu_count(),
            "platform": platform.platform(),
            "torch": torch.__version__,
            "torch_threads": torch.get_num_threads(),
        },  # fmt: skip
    }


def _check_resumed_settings(cfg: TrainConfig, recorded: dict, last: Path) -> None:
    """Refuse a `--resume` whose settings differ from the run's own (`recorded`: its last.pt's config),
    except those of ``RESUME_FREE``; one line naming each difference."""
    new = _jsonable(cfg)
    changed = [k for k in new if k not in RESUME_FREE and k in recorded and recorded[k] != new[k]]
    if changed:
        diff = ", ".join(f"{k} {new[k]!r} (the run's {recorded[k]!r})" for k in changed)
        raise ValueError(
            f"--resume continues {last} with its own settings; given otherwise: {diff}; leave them out, or "
            f"start a new run from it with --init {last}"
        )


def _ddp_record(model: nn.Module, world: int) -> dict:
    """With DDP: the world size, the backend and every rank's parameter checksum (DDP keeps them equal)."""
    if world == 1:
        return {}
    mine = _control([float(sum(p.detach().double().abs().sum() for p in model.parameters()))])
    sums = [torch.zeros_like(mine) for _ in range(world)]
    dist.all_gather(sums, mine)
    checks = [float(t.item()) for t in sums]
    return {"ddp": {"world_size": world, "backend": dist.get_backend(), "param_checksums": checks}}


def _control(values: list[float]) -> torch.Tensor:
    """A small float64 tensor for a collective call, on the device the backend needs (CUDA for nccl)."""

    device = torch.device("cuda", torch.cuda.current_device()) if dist.get_backend() == "nccl" else "cpu"
    return torch.tensor(values, dtype=torch.float64, device=device)


def _jsonable(cfg: TrainConfig) -> dict:
    return json.loads(json.dumps(asdict(cfg), default=str))


def _augment_settings(cfg: TrainConfig) -> dict:
    """Every field of the run's augmentation preset (JSON-ready; tuples become lists)."""
    return json.loads(json.dumps(asdict(AUGMENT_PRESETS[cfg.augment])))


def _write_csv(rows: list[dict], path: Path) -> None:
    with open(path, "w", newline="") as f:
        w = csv.DictWriter(f, fieldnames=CSV_FIELDS)
        w.writeheader()
        for r in rows:
            w.writerow({k: (f"{v:.6g}" if isinstance(v, float) else v) for k, v in r.items()})
