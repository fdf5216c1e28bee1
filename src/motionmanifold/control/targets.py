"""Control by states the model never saw: a motion file as a control target.

The paper says control states "could be arbitrary target states". A target file (``.amc`` with
its ``.asf`` beside it, or ``.bvh``) on the manifold's skeleton is resampled to the manifold's
frame rate, encoded with the manifold's own feature layout and standardization, and projected into
the manifold (Y* -> X*, :mod:`manifold.projection`). Its latent path then serves as a control
track exactly as a training trial's does (with its own gait phases, for the paper recipe's rule).
"""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
import torch
from numpy.typing import NDArray

from ..errors import MotionManifoldError
from ..features.contacts import _runs, foot_contacts
from ..features.frames import PoseFrames
from ..features.pose import encode
from ..manifold.projection import project
from ..mocap.convert import read_motion
from .phase import stride_phase

Array = NDArray[np.float64]


@dataclass(frozen=True, eq=False)
class FileTarget:
    """A motion file's projected latent path (M, d), its gait phase per frame (or None when it has
    fewer than two right-foot touch-downs), its mean stride period (frames) and forward speed."""

    name: str
    latents: Array
    phase: Array | None
    period: float
    speed: float
    warning: str | None  # set when the target lies outside what the manifold was fitted on


def load_file_target(
    path: Path, frames: PoseFrames, decoder: object, X: Array, n: int, name: str | None = None
) -> FileTarget:
    """Read, check and project a target file. Refuses a file on another skeleton, or one shorter
    than a control window plus a step; warns (in ``warning``) when its speed lies outside the
    training trials' range by more than 10%."""
    label = name or str(path)
    if not path.is_file():
        raise MotionManifoldError(f"--control target {label}: no such file")
    motion = read_motion(path)
    if not motion.skeleton.same_topology(frames.skeleton):
        raise MotionManifoldError(
            f"--control target {label}: its skeleton is not the manifold's ({frames.skeleton.n_joints} "
            f"joints in the training data, {motion.skeleton.n_joints} here, or other names or parents)"
        )
    motion = motion.resample(frames.fps)
    if motion.n_frames < n + 2:
        raise MotionManifoldError(
            f"--control target {label}: {motion.n_frames} frames at {frames.fps:g} Hz; a control track "
            f"needs at least {n + 2}"
        )
    raw, _ = encode(motion, frames.layout)
    Y = frames.stats.standardize(raw)
    x, _ = project(
        decoder,  # type: ignore[arg-type]
        torch.as_tensor(Y),
        torch.as_tensor(X),
        torch.as_tensor(frames.Y),
        objective="reconstruction",  # stay on the manifold (see manifold/projection.py)
    )
    latents = x.cpu().numpy().astype(np.float64)
    if not np.all(np.isfinite(latents)):
        raise MotionManifoldError(f"--control target {label}: its projection into the manifold is not finite")
    speed = motion.mean_forward_speed()
    lo, hi = min(frames.speeds), max(frames.speeds)
    warning = None
    if not (0.9 * lo <= speed <= 1.1 * hi):
        warning = (
            f"--control target {label}: walks at {speed:.2f} m/s, outside the training trials' "
            f"{lo:.2f}-{hi:.2f} m/s; the synthesis can only follow it as far as the manifold reaches"
        )
    flags = foot_contacts(motion.joint_positions(), motion.skeleton, motion.fps).contacts.get("right")
    runs = _runs(flags) if flags is not None else []
    touchdowns = np.array([s for s, _ in runs if s > 0], dtype=np.int64)
    if len(touchdowns) >= 2:
        phase: Array | None = stride_phase(touchdowns, motion.n_frames)
        period = float(np.mean(np.diff(touchdowns)))
    else:
        phase, period = None, float("nan")
    return FileTarget(label, latents, phase, period, speed, warning)
