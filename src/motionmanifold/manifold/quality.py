"""How good a manifold is: reconstruction error in joint positions, and latent structure."""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from ..features.frames import PoseFrames
from ..mocap.motion import Motion
from ..mocap.rotations import yaw_matrix

Array = NDArray[np.float64]


def local_joint_positions(motion: Motion) -> Array:
    """Joint positions (N, J, 3) relative to the root's ground point, in the heading frame: the
    pose itself, free of where the character is and which way it faces."""
    p = motion.joint_positions()
    ground = motion.root_positions * np.array([1.0, 0.0, 1.0])
    rel = p - ground[:, None, :]
    return np.asarray(np.einsum("nji,nkj->nki", yaw_matrix(motion.headings()), rel), dtype=np.float64)


def reconstruction_error_cm(frames: PoseFrames, Y_hat: Array) -> tuple[float, dict[str, float]]:
    """Mean per-joint position error (cm) between each trial's poses and their reconstruction
    ``Y_hat`` (standardized rows, same order as ``frames.Y``); overall and per trial."""
    per_trial: dict[str, float] = {}
    total, count = 0.0, 0
    for k, name in enumerate(frames.names):
        lo, hi = frames.bounds[k], frames.bounds[k + 1]
        ref = local_joint_positions(frames.decode(frames.Y[lo:hi], frames.starts[k]))
        rec = local_joint_positions(frames.decode(Y_hat[lo:hi], frames.starts[k]))
        err = np.linalg.norm(ref - rec, axis=-1)
        per_trial[name] = float(err.mean() * 100)
        total += float(err.sum() * 100)
        count += err.size
    return total / count, per_trial


def speed_groups(speeds: tuple[float, ...] | list[float], n_groups: int = 3) -> NDArray[np.int64]:
    """Trial index -> group (0 slow .. n-1 fast), cutting the speed-ordered trials into equal runs."""
    order = np.argsort(speeds, kind="stable")
    groups = np.empty(len(speeds), dtype=np.int64)
    for g, chunk in enumerate(np.array_split(order, n_groups)):
        groups[chunk] = g
    return groups


def knn_accuracy(
    X_train: Array, y_train: NDArray[np.int64], X_test: Array, y_test: NDArray[np.int64], k: int = 5
) -> float:
    """Share of test points whose k nearest training points vote for their label."""
    d = ((X_test[:, None, :] - X_train[None, :, :]) ** 2).sum(-1)
    nn = np.argsort(d, axis=1)[:, :k]
    votes = y_train[nn]
    pred = np.array([np.bincount(v, minlength=int(y_train.max()) + 1).argmax() for v in votes])
    return float((pred == y_test).mean())


def loop_closure(X: Array, bounds: tuple[int, ...], fps: float, period_s: list[float]) -> list[float]:
    """Per trial: distance between the latent state and the state one stride period later, relative
    to the trial's latent extent. Small values mean the path comes back on itself (walking loops)."""
    out = []
    for k in range(len(bounds) - 1):
        seg = X[bounds[k] : bounds[k + 1]]
        lag = max(1, round(period_s[k] * fps))
        if lag >= len(seg):
            out.append(float("nan"))
            continue
        extent = float(np.linalg.norm(seg.max(axis=0) - seg.min(axis=0)))
        out.append(float(np.linalg.norm(seg[lag:] - seg[:-lag], axis=1).mean() / extent))
    return out


def lengthscale_spread(lengthscales: Array, X: Array) -> Array:
    """Per latent dimension, the kernel's lengthscale over the latents' spread (standard deviation)
    along it: how far, in the paths' own scale, the GP's correlation reaches (see
    settings.COLLAPSE_RATIO)."""
    spread = np.asarray(X, dtype=np.float64).std(axis=0)
    ratio: Array = np.asarray(lengthscales, dtype=np.float64) / np.maximum(spread, 1e-300)
    return ratio


def collapsed_dims(lengthscales: Array, X: Array, ratio: float) -> list[int]:
    """The latent dimensions whose lengthscale is below ``ratio`` of the latents' spread."""
    return [int(k) for k in np.flatnonzero(lengthscale_spread(lengthscales, X) < ratio)]
