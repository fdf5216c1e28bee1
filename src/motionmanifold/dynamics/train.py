"""Training DYN with loss eq. 11, with an atomic checkpoint every epoch and exact resumption.

    L = sum_i ||X_{i+1} - DYN(X_i, X_i^h)||^2 + lambda ||Y_{i+1} - F(DYN(X_i, X_i^h))||^2

averaged over the windows of a batch and the steps of a window. Each epoch reseeds torch from
(seed, epoch), so shuffling and dropout of epoch e do not depend on what ran before: a run
resumed from the checkpoint of epoch e-1 ends with the same weights as one never interrupted.
"""

from __future__ import annotations

import time
from collections.abc import Callable
from dataclasses import asdict, dataclass
from itertools import pairwise
from pathlib import Path

import numpy as np
import torch

from ..errors import MotionManifoldError
from ..fileio import atomic_path
from .config import NetworkConfig, TrainConfig
from .data import FrameTables, Windows, make_windows
from .latent import LatentSpace, PoseDecoder, decoder_in
from .network import DYN
from .tracking import PAIR_MODES, TrackTable, draw_samples, pair_lag, rollout_loss

CHECKPOINT = "checkpoint.pt"
MODEL = "model.pt"


@dataclass(frozen=True)
class EpochLog:
    epoch: int
    train_loss: float
    train_latent: float
    train_pose: float
    val_loss: float
    val_latent: float
    val_pose: float
    lr: float
    seconds: float
    # the tracking recipe: its rollout loss on samples that start in the held-out part of each trial
    val_rollout: float = float("nan")


def window_loss(
    model: DYN,
    decoder: PoseDecoder,
    tables: FrameTables,
    inputs: torch.Tensor,
    controls: torch.Tensor,
    pose_weight: float,
    rollout: int = 0,
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """(loss, latent term, pose term) of a batch of windows (B, T) / (B, T, n). DYN reads the
    tables' inputs (X_in, F(X_in)); the targets are the clean X and Y."""
    targets = inputs + 1
    # each frame once: the n-state histories of a window's steps overlap n-fold, and a step's
    # history ends with its own input (see data.history_index)
    frames, where = torch.unique(controls, return_inverse=True)
    x, fx = tables.X_in[frames], tables.FX_in[frames]
    if rollout == 0:
        e_c = model.theta(x, fx)[where]
        pred = model.forward_embedded(x[where[:, :, -1]], e_c[:, :, -1], e_c)
    else:
        pred = _rollout(model, decoder, x, fx, where, rollout)
    pose = decoder.decode_mean(pred).float()
    latent_term = ((pred - tables.X[targets]) ** 2).sum(-1).mean()
    pose_term = ((pose - tables.Y[targets]) ** 2).sum(-1).mean()
    return latent_term + pose_weight * pose_term, latent_term, pose_term


def _rollout(
    model: DYN, decoder: PoseDecoder, X: torch.Tensor, FX: torch.Tensor, controls: torch.Tensor, k: int
) -> torch.Tensor:
    """Teacher forcing for the first T - k steps, then the model's own predictions as inputs and
    in the control history, as in synthesis under default control. ``controls`` (B, T, n) index
    the rows of X and FX; a step's input is the last state of its history."""
    T = controls.shape[1]
    cx, cy = X[controls[:, 0]], FX[controls[:, 0]]
    x, y = cx[:, -1], cy[:, -1]
    h: torch.Tensor | None = None
    preds = []
    for i in range(T):
        x_next, h = model.step(x, y, cx, cy, h)
        preds.append(x_next)
        if i + 1 == T:
            break
        if i + 1 < T - k:
            x, y = X[controls[:, i + 1, -1]], FX[controls[:, i + 1, -1]]
        else:
            x, y = x_next, decoder.decode_mean(x_next).float()
        cx = torch.cat([cx[:, 1:], x.unsqueeze(1)], dim=1)
        cy = torch.cat([cy[:, 1:], y.unsqueeze(1)], dim=1)
    return torch.stack(preds, dim=1)


def median_step(latent: LatentSpace) -> float:
    """The median length of a frame-to-frame latent step within the trials."""
    steps = [
        np.linalg.norm(np.diff(latent.X[lo:hi], axis=0), axis=1) for lo, hi in pairwise(latent.frames.bounds)
    ]
    return float(np.median(np.concatenate(steps)))


def median_pose_step(latent: LatentSpace) -> float:
    """The median squared frame-to-frame change of the standardized pose Y within the trials."""
    Y = latent.frames.Y
    steps = [np.sum(np.diff(Y[lo:hi], axis=0) ** 2, axis=1) for lo, hi in pairwise(latent.frames.bounds)]
    return float(np.median(np.concatenate(steps)))


def evaluate(
    model: DYN, decoder: PoseDecoder, tables: FrameTables, windows: Windows, cfg: TrainConfig
) -> tuple[float, float, float]:
    if len(windows) == 0:
        return float("nan"), float("nan"), float("nan")
    model.eval()
    dev = tables.X.device
    sums = torch.zeros(3, dtype=torch.float64)
    with torch.no_grad():
        for k in range(0, len(windows), 256):
            inp = windows.inputs[k : k + 256].to(dev)
            ctl = windows.controls[k : k + 256].to(dev)
            terms = window_loss(model, decoder, tables, inp, ctl, cfg.pose_weight)
            sums += torch.tensor([float(t) for t in terms], dtype=torch.float64) * len(inp)
    mean = sums / len(windows)
    return float(mean[0]), float(mean[1]), float(mean[2])


@dataclass
class TrainState:
    model: DYN
    optimizer: torch.optim.Adam
    scheduler: torch.optim.lr_scheduler.ExponentialLR
    log: list[EpochLog]


def _new_state(latent: LatentSpace, net: NetworkConfig, cfg: TrainConfig, device: torch.device) -> TrainState:
    torch.manual_seed(cfg.seed)
    model = DYN(latent.dim, latent.pose_dim, net).to(device)
    opt = torch.optim.Adam(model.parameters(), lr=cfg.lr)
    return TrainState(model, opt, torch.optim.lr_scheduler.ExponentialLR(opt, gamma=cfg.lr_decay), [])


def _save(
    path: Path, state: TrainState, net: NetworkConfig, cfg: TrainConfig, latent: LatentSpace, done: bool
) -> None:
    payload = {
        "format": "motionmanifold.dynamics/1",
        "done": done,
        "epoch": len(state.log),
        "model": state.model.state_dict(),
        "optimizer": state.optimizer.state_dict(),
        "scheduler": state.scheduler.state_dict(),
        "log": [asdict(e) for e in state.log],
        "network": asdict(net),
        "train": cfg.as_dict(),
        "latent_kind": latent.kind,
        "latent_hash": latent.fingerprint(),
        "latent_dim": latent.dim,
        "pose_dim": latent.pose_dim,
    }
    with atomic_path(path) as tmp:
        torch.save(payload, tmp)


def load_checkpoint(path: Path) -> dict[str, object]:
    try:
        payload = torch.load(path, map_location="cpu", weights_only=True)
    except Exception as e:  # torch raises many types for a damaged file
        raise MotionManifoldError(f"{path}: unreadable checkpoint ({type(e).__name__}: {e})") from None
    if not isinstance(payload, dict) or payload.get("format") != "motionmanifold.dynamics/1":
        raise MotionManifoldError(f"{path}: not a motionmanifold dynamics checkpoint of this version")
    return payload


def train(
    latent: LatentSpace,
    net: NetworkConfig,
    cfg: TrainConfig,
    out: Path,
    resume: bool = False,
    progress: Callable[[EpochLog], None] | None = None,
    batch_progress: Callable[[int, int, float], None] | None = None,
) -> tuple[DYN, list[EpochLog]]:
    """Train into folder ``out`` (checkpoint every epoch, ``model.pt`` at the end)."""
    device = torch.device(cfg.device)
    out.mkdir(parents=True, exist_ok=True)
    tables = FrameTables.build(latent, device)
    train_w, val_w = make_windows(latent.frames.bounds, cfg.window, net.n_control, cfg.validation_fraction)
    state = _new_state(latent, net, cfg, device)
    if resume and (out / CHECKPOINT).exists():
        ck = load_checkpoint(out / CHECKPOINT)
        if ck["network"] != asdict(net):
            raise MotionManifoldError(
                f"{out}: the checkpoint was made with other network options; use --force"
            )
        saved = dict(ck["train"])  # type: ignore[call-overload]
        mine = cfg.as_dict()
        saved.pop("epochs"), mine.pop("epochs")
        saved.pop("device"), mine.pop("device")
        if saved != mine:
            raise MotionManifoldError(
                f"{out}: the checkpoint was made with other training options; use --force"
            )
        state.model.load_state_dict(ck["model"])  # type: ignore[arg-type]
        state.optimizer.load_state_dict(ck["optimizer"])  # type: ignore[arg-type]
        state.scheduler.load_state_dict(ck["scheduler"])  # type: ignore[arg-type]
        state.log = [EpochLog(**e) for e in ck["log"]]  # type: ignore[attr-defined]
    decoder = decoder_in(latent.decoder, cfg.decoder_precision)
    noise = cfg.input_noise * median_step(latent)
    epoch_fn = _paper_epoch if cfg.recipe == "paper" else _tracking_epoch(latent, net, cfg, device)
    for epoch in range(len(state.log) + 1, cfg.epochs + 1):
        t0 = time.perf_counter()
        torch.manual_seed(cfg.seed * 100_003 + epoch)  # shuffling and dropout of this epoch only
        state.model.train()
        tr, val_rollout = epoch_fn(state, decoder, tables, noise, train_w, cfg, epoch, batch_progress)
        lr = state.optimizer.param_groups[0]["lr"]
        state.scheduler.step()
        va = evaluate(state.model, decoder, tables, val_w, cfg)
        entry = EpochLog(
            epoch, float(tr[0]), float(tr[1]), float(tr[2]), *va, lr, time.perf_counter() - t0, val_rollout
        )
        state.log.append(entry)
        _save(out / CHECKPOINT, state, net, cfg, latent, done=False)
        if progress is not None:
            progress(entry)
    _save(out / MODEL, state, net, cfg, latent, done=True)
    return state.model, state.log


BatchProgress = Callable[[int, int, float], None] | None
EpochFn = Callable[
    [TrainState, PoseDecoder, FrameTables, float, Windows, TrainConfig, int, BatchProgress],
    tuple[torch.Tensor, float],
]


def _paper_epoch(
    state: TrainState,
    decoder: PoseDecoder,
    tables: FrameTables,
    noise: float,
    train_w: Windows,
    cfg: TrainConfig,
    epoch: int,
    batch_progress: BatchProgress,
) -> tuple[torch.Tensor, float]:
    """One epoch of eq. 11 over shuffled teacher-forced windows: mean (loss, latent, pose)."""
    device = tables.X.device
    perm = torch.randperm(len(train_w))
    inputs = tables.perturbed(noise, decoder) if noise > 0 else tables
    sums = torch.zeros(3, dtype=torch.float64)
    n_batches = (len(perm) + cfg.batch_size - 1) // cfg.batch_size
    for b in range(n_batches):
        idx = perm[b * cfg.batch_size : (b + 1) * cfg.batch_size]
        inp, ctl = train_w.inputs[idx].to(device), train_w.controls[idx].to(device)
        terms = window_loss(state.model, decoder, inputs, inp, ctl, cfg.pose_weight, cfg.rollout)
        _optimize(state, terms[0], epoch, None)
        sums += torch.tensor([float(t.detach()) for t in terms], dtype=torch.float64) * len(idx)
        if batch_progress is not None:
            batch_progress(b + 1, n_batches, float(terms[0].detach()))
    return sums / len(perm), float("nan")


def _optimize(state: TrainState, loss: torch.Tensor, epoch: int, clip: float | None) -> None:
    if not torch.isfinite(loss):
        raise MotionManifoldError(f"training diverged at epoch {epoch} (loss {float(loss)}); lower --lr")
    state.optimizer.zero_grad(set_to_none=True)
    loss.backward()  # type: ignore[no-untyped-call]
    if clip is not None:
        torch.nn.utils.clip_grad_norm_(state.model.parameters(), clip)
    state.optimizer.step()


def _tracking_epoch(
    latent: LatentSpace, net: NetworkConfig, cfg: TrainConfig, device: torch.device
) -> EpochFn:
    """The tracking recipe's epoch (dynamics/tracking.py): ``samples_per_epoch`` rollout samples
    drawn afresh each epoch from (seed, epoch), and a fixed set of held-out samples for validation."""
    tc = cfg.tracking
    bounds = latent.frames.bounds
    table = TrackTable.build(bounds, net.n_control, device, cfg.validation_fraction)
    scale = median_step(latent)
    pose_scale = median_pose_step(latent)
    # TrackingConfig.align "trail": the pair alignment's lag in frames (0: the nearest row alone)
    # and the modes of the samples it aligns (tracking.PAIR_MODES)
    lag = pair_lag(tc.trail, latent.frames.fps, net.n_control) if tc.align != "nearest" else 0
    align = (lag, PAIR_MODES[tc.align])
    gen = torch.Generator().manual_seed(cfg.seed)
    val = draw_samples(bounds, 256, tc.warmup, net.n_control, tc, gen, cfg.validation_fraction, held_out=True)

    def epoch_fn(
        state: TrainState,
        decoder: PoseDecoder,
        tables: FrameTables,
        noise: float,
        train_w: Windows,
        cfg: TrainConfig,
        epoch: int,
        batch_progress: BatchProgress,
    ) -> tuple[torch.Tensor, float]:
        g = torch.Generator().manual_seed(cfg.seed * 100_003 + epoch)
        inputs = tables.perturbed(noise, decoder) if noise > 0 else tables
        sums = torch.zeros(3, dtype=torch.float64)
        n_batches = (tc.samples_per_epoch + cfg.batch_size - 1) // cfg.batch_size
        for b in range(n_batches):
            size = min(cfg.batch_size, tc.samples_per_epoch - b * cfg.batch_size)
            samples = draw_samples(bounds, size, tc.warmup, net.n_control, tc, g, cfg.validation_fraction)
            terms = rollout_loss(
                state.model, decoder, inputs, table, samples, tc, cfg.pose_weight, scale, pose_scale, *align
            )
            _optimize(state, terms[0], epoch, tc.grad_clip)
            sums += torch.tensor([float(t.detach()) for t in terms], dtype=torch.float64) * size
            if batch_progress is not None:
                batch_progress(b + 1, n_batches, float(terms[0].detach()))
        state.model.eval()
        with torch.no_grad():
            v = rollout_loss(
                state.model, decoder, tables, table, val, tc, cfg.pose_weight, scale, pose_scale, *align
            )
        return sums / tc.samples_per_epoch, float(v[0])

    return epoch_fn
