"""The paper's two experiments (Section 3), measured with MMD against the 12 real trials.

Stabilization (Sec. 3.1, Fig. 4): for each trial, ``phases`` random initial phases; synthesize
``frames`` frames under default control; cut each synthesis into consecutive windows of ``window``
frames; label each window with the trial of lowest MMD^2; R[i, j] is the share of windows of the
syntheses started from trial i that got label j (trials in speed order). The real trials' own
windows, labelled the same way, are the reference (the best a synthesis can do).

Transition (Sec. 3.2, Fig. 6): ``samples`` syntheses from a random trial p at a random phase, K
frames under target control by p, then C frames by q != p, then default control; every frame is
labelled by the lowest MMD^2 over the sliding window of ``label_window`` frames that ends at it.
Samples whose label at the switch is not p failed to keep p and are dropped (and counted).
r_p(t), r_q(t), r_o(t) are the shares of kept samples labelled p, q or another trial at frame t.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from itertools import pairwise

import numpy as np
import torch
from numpy.typing import NDArray

from ..control.context import SynthesisContext
from ..control.schedule import ControlSegment, Start
from ..control.speed import SpeedConfig
from ..control.synthesis import SynthesisConfig, synthesize
from ..errors import MotionManifoldError
from .mmd import label_windows, median_bandwidth, sliding_windows

Array = NDArray[np.float64]


@dataclass(frozen=True)
class StabilizationConfig:
    phases: int = 3
    frames: int = 1000
    window: int = 40
    seed: int = 0
    reset_every: int = SynthesisConfig.reset_every
    # how the characters are governed; beyond the paper, under the tracking recipe, its own_warp
    # keeps the start trial's speed by the time warp
    speed: SpeedConfig = field(default_factory=SpeedConfig)
    confine: float | None = SynthesisConfig.confine  # beyond the paper (control/confidence.py)
    pose_gate: float | None = SynthesisConfig.pose_gate  # beyond the paper (control/gate.py)
    joint_gate: float | None = SynthesisConfig.joint_gate  # the same


@dataclass(frozen=True)
class TransitionConfig:
    samples: int = 400
    before: int = 100  # K
    control: int = 20  # C
    after: int = 180  # frames of default control after the target control
    label_window: int = 10
    seed: int = 0
    reset_every: int = SynthesisConfig.reset_every
    track_gain: float = SynthesisConfig.track_gain
    confine: float | None = SynthesisConfig.confine  # beyond the paper (control/confidence.py)
    pose_gate: float | None = SynthesisConfig.pose_gate  # beyond the paper (control/gate.py)
    joint_gate: float | None = SynthesisConfig.joint_gate  # the same
    # beyond the paper, under the tracking recipe: the followed trial's speed kept by the time warp
    # (track_warp), and the target's after it, under default control (own_warp)
    speed: SpeedConfig = field(default_factory=SpeedConfig)

    @property
    def frames(self) -> int:
        return 1 + self.before + self.control + self.after


@dataclass(frozen=True, eq=False)
class Stabilization:
    ratios: Array  # (K, K), rows sum to 1
    reference: Array  # (K, K) the real trials' own windows
    names: tuple[str, ...]
    latents: Array  # (S, T, d) the syntheses
    poses: Array  # (S, T, D)
    initial: NDArray[np.int64]  # (S,) initial trial of each synthesis

    @staticmethod
    def diagonal_mass(r: Array) -> float:
        return float(np.mean(np.diag(r)))

    @staticmethod
    def near_diagonal_mass(r: Array, width: int = 1) -> float:
        k = r.shape[0]
        near = np.abs(np.arange(k)[:, None] - np.arange(k)[None, :]) <= width
        return float(np.mean((r * near).sum(axis=1)))


@dataclass(frozen=True, eq=False)
class Transition:
    r_p: Array  # (T,)
    r_q: Array
    r_o: Array
    switch: int  # first frame under q
    kept: int
    dropped: int
    pairs: NDArray[np.int64]  # (kept, 2) p, q
    latents: Array  # (kept, T, d)
    poses: Array

    def frames_to_half(self) -> float:
        """Frames from the switch until r_q first reaches 0.5 (NaN if it never does)."""
        hit = np.flatnonzero(self.r_q[self.switch :] >= 0.5)
        return float(hit[0]) if hit.size else float("nan")

    def final_r_q(self) -> float:
        return float(self.r_q[-1])

    def area_r_q(self) -> float:
        """Mean of r_q from the switch on (the area under the curve per frame, in [0, 1])."""
        return float(np.mean(self.r_q[self.switch :]))


class TrialLabeller:
    """Labels windows of standardized pose frames with the real trial of lowest MMD^2 (Gaussian
    kernel, median-heuristic bandwidth over the training frames)."""

    def __init__(self, Y: Array, bounds: tuple[int, ...], device: torch.device | str = "cpu") -> None:
        self.device = torch.device(device)
        self.trials = [
            torch.as_tensor(Y[lo:hi], dtype=torch.float64, device=self.device) for lo, hi in pairwise(bounds)
        ]
        self.sigma = median_bandwidth(torch.as_tensor(Y, dtype=torch.float64, device=self.device))

    def label(self, windows: Array | torch.Tensor) -> NDArray[np.int64]:
        w = torch.as_tensor(windows, dtype=torch.float64, device=self.device)
        if w.shape[0] == 0:
            return np.zeros(0, dtype=np.int64)
        return np.asarray(label_windows(w, self.trials, self.sigma).cpu().numpy(), dtype=np.int64)


def _ratio_matrix(initial: NDArray[np.int64], labels: NDArray[np.int64], k: int) -> Array:
    counts = np.zeros((k, k))
    np.add.at(counts, (initial, labels), 1.0)
    return np.asarray(counts / np.maximum(counts.sum(axis=1, keepdims=True), 1.0), dtype=np.float64)


def real_reference(labeller: TrialLabeller, Y: Array, bounds: tuple[int, ...], window: int) -> Array:
    """The ratio matrix of the real trials' own consecutive windows (in-sample: an upper bound)."""
    init, labs = [], []
    for k, (lo, hi) in enumerate(pairwise(bounds)):
        n = (hi - lo) // window
        if n == 0:
            continue
        w = Y[lo : lo + n * window].reshape(n, window, -1)
        init += [k] * n
        labs.append(labeller.label(w))
    return _ratio_matrix(np.array(init, dtype=np.int64), np.concatenate(labs), len(bounds) - 1)


def stabilization(
    ctx: SynthesisContext,
    labeller: TrialLabeller,
    cfg: StabilizationConfig = StabilizationConfig(),
) -> Stabilization:
    f = ctx.latent.frames
    if cfg.frames < cfg.window:
        raise MotionManifoldError(
            f"stabilization needs at least one window: {cfg.frames} < {cfg.window} frames"
        )
    rng = np.random.default_rng(cfg.seed)
    starts = [
        Start(trial=name, phase=float(rng.uniform(0, 1))) for name in f.names for _ in range(cfg.phases)
    ]
    initial = np.repeat(np.arange(len(f.names)), cfg.phases)
    s = synthesize(
        ctx,
        starts,
        [[] for _ in starts],
        SynthesisConfig(
            frames=cfg.frames,
            reset_every=cfg.reset_every,
            speed=cfg.speed,
            confine=cfg.confine,
            pose_gate=cfg.pose_gate,
            joint_gate=cfg.joint_gate,
        ),
    )
    n = cfg.frames // cfg.window
    windows = s.poses[:, : n * cfg.window].reshape(len(starts) * n, cfg.window, -1)
    labels = labeller.label(windows)
    ratios = _ratio_matrix(np.repeat(initial, n), labels, len(f.names))
    reference = real_reference(labeller, f.Y, f.bounds, cfg.window)
    return Stabilization(ratios, reference, f.names, s.latents, s.poses, initial)


def transition(
    ctx: SynthesisContext,
    labeller: TrialLabeller,
    cfg: TransitionConfig = TransitionConfig(),
) -> Transition:
    f = ctx.latent.frames
    k = len(f.names)
    if k < 2:
        raise MotionManifoldError("the transition experiment needs at least two trials")
    rng = np.random.default_rng(cfg.seed)
    p = rng.integers(0, k, cfg.samples)
    q = (p + rng.integers(1, k, cfg.samples)) % k  # uniform over q != p
    starts = [Start(trial=f.names[a], phase=float(rng.uniform(0, 1))) for a in p]
    switch = 1 + cfg.before
    plans = [
        [
            ControlSegment(1, cfg.before, trial=f.names[a]),
            ControlSegment(switch, cfg.control, trial=f.names[b]),
        ]
        for a, b in zip(p, q, strict=True)
    ]
    synthesis = SynthesisConfig(
        frames=cfg.frames,
        reset_every=cfg.reset_every,
        track_gain=cfg.track_gain,
        speed=cfg.speed,
        confine=cfg.confine,
        pose_gate=cfg.pose_gate,
        joint_gate=cfg.joint_gate,
    )
    s = synthesize(ctx, starts, plans, synthesis)
    L = cfg.label_window
    T = cfg.frames
    labels = np.full((cfg.samples, T), -1, dtype=np.int64)
    # several samples per MMD call: each call scores the trials against themselves once
    chunk = 16
    for i in range(0, cfg.samples, chunk):
        part = torch.as_tensor(s.poses[i : i + chunk])
        w = torch.cat([sliding_windows(p, L) for p in part])  # window j covers frames j .. j+L-1
        labels[i : i + chunk, L - 1 :] = labeller.label(w).reshape(len(part), T - L + 1)
    keep = labels[:, switch - 1] == p  # the label of the last frame before the switch
    lab, pk, qk = labels[keep], p[keep], q[keep]
    valid = lab >= 0
    denom = np.maximum(valid.sum(axis=0), 1)
    r_p = ((lab == pk[:, None]) & valid).sum(axis=0) / denom
    r_q = ((lab == qk[:, None]) & valid).sum(axis=0) / denom
    r_o = (valid.sum(axis=0) - (lab == pk[:, None]).sum(axis=0) - (lab == qk[:, None]).sum(axis=0)) / denom
    if not keep.any():
        r_p = r_q = r_o = np.full(T, np.nan)
    return Transition(
        np.asarray(r_p, dtype=np.float64),
        np.asarray(r_q, dtype=np.float64),
        np.asarray(r_o, dtype=np.float64),
        switch,
        int(keep.sum()),
        int((~keep).sum()),
        np.stack([pk, qk], axis=1),
        s.latents[keep],
        s.poses[keep],
    )
