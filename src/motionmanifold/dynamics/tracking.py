"""The tracking recipe: DYN trained so that following the control states pays.

Why a second recipe. The paper's training (eq. 11) feeds as control states X_i^h the window's own
history, which always ends at the current input: the control then repeats what Phi already holds,
nothing rewards reading it, and the trained network ignores it (full and no-attention reach the
same loss to four digits; under default control every character converges to one gait, and target
control barely steers). This recipe changes what DYN is trained to do, not the network:

- **The track rule.** A control window for trial q at latent state x is the n states of q that end
  at q's row r nearest to x (among rows that have a successor), clamped at the trial's start as in
  :func:`.data.history_index`. It is re-aligned at every step (closed loop), in training and in
  synthesis alike, so the window always sits where the character is; the paper's own-history
  control is the special case where the nearest row is the current frame itself. With
  ``TrackingConfig.align = "trail"`` the row is the one whose pair of states (r - lag, r) lies
  nearest the character's states ``trail`` seconds ago and now, the rule synthesis aligns a
  followed trial by (``SpeedConfig.track_align``): where a trial's path passes near another part of
  itself at another gait phase, the nearest row jumps there and back, the state before it tells
  which way the path runs; ``"trail-default"`` aligns only the default-control samples so. (Tried and
  dropped: the n states *after* r, which hold the target itself. DYN then learnt to copy the
  window, and at the end of a trial, where no row has n successors, the character stopped: a held
  07_04 froze, and default control left the manifold, after 8 epochs.)
- **What a step is trained to do.** With control by q, the next state is the successor of that
  nearest row, X_q[r + 1]: the loss (the latent and pose terms of eq. 11,
  plus a term on the step X_{t+1} - X_t against q's step X_q[r + 1] - X_q[r]) pulls the path onto
  q's cycle and moves it at q's pace.
- **Rollouts.** Each sample starts with ``warmup`` teacher-forced steps in trial p with p's own
  history (the paper's loss), then DYN runs on its own predictions for ``horizon`` steps, under
  one of three controls: q = p's track (hold), another trial q's track (a pseudo-transition), or
  the character's own n latest states (default control), whose target is the track of its start
  trial p ("keep walking like this"). Drift off a cycle can only be corrected by reading the
  control, which is what the paper's teacher forcing never asked for.
- **Blends** (``blend_share``, off by default). Speed control feeds a blend of two trials' windows
  (control/speed.py), which the recipe otherwise never shows the network. A blend sample is
  controlled by p's track mixed with the track of a trial next to p in speed, at a random weight,
  in Theta's embedding, and its target is the same mix of the two tracks' successors.
- **Settling.** A pseudo-transition has no ground truth for the transition itself: the position
  terms ramp in linearly over ``settle`` frames after the switch, while the step term holds from
  the first frame (so the character takes q's pace at once and cannot jump onto q's cycle).
"""

from __future__ import annotations

from dataclasses import dataclass
from itertools import pairwise

import numpy as np
import torch

from .config import TrackingConfig
from .data import FrameTables, history_index
from .latent import PoseDecoder
from .network import DYN

# control modes of a rollout sample
HOLD, TRANSITION, DEFAULT, BLEND = 0, 1, 2, 3
# TrackingConfig.align: the modes whose track rows the pair of states aligns (the others: the
# nearest row). "trail-default" pairs the default-control samples only, whose target is the start
# trial's own cycle ("keep walking like this", where the gait's phase is what counts), and leaves
# hold and transition on the nearest row, which trained the faster transitions (README, "The
# aligned pair")
PAIR_MODES: dict[str, tuple[int, ...]] = {
    "nearest": (),
    "trail": (HOLD, TRANSITION, DEFAULT, BLEND),
    "trail-default": (DEFAULT,),
}


@dataclass(frozen=True, eq=False)
class TrackTable:
    """Which rows each trial's track may align to, and every row's n-state window.

    ``allowed`` (K, N) bool: row r may end a control window of trial k (it lies in k, has a
    successor in k and, in training, lies in k's training part); ``history`` (N, n): rows
    r - n + 1 .. r, clamped at the trial's first row; ``trial_of`` (N,) the trial of every row."""

    allowed: torch.Tensor
    history: torch.Tensor
    trial_of: torch.Tensor

    @classmethod
    def build(
        cls, bounds: tuple[int, ...], n: int, device: torch.device, validation_fraction: float = 0.0
    ) -> TrackTable:
        N = bounds[-1]
        allowed = np.zeros((len(bounds) - 1, N), dtype=bool)
        history = np.zeros((N, n), dtype=np.int64)
        trial_of = np.zeros(N, dtype=np.int64)
        for k, (lo, hi) in enumerate(pairwise(bounds)):
            cut = hi - round(validation_fraction * (hi - lo))
            allowed[k, lo : max(cut - 1, lo + 1)] = True
            trial_of[lo:hi] = k
            for r in range(lo, hi):
                history[r] = history_index(lo, r, n)
        return cls(
            torch.as_tensor(allowed, device=device),
            torch.as_tensor(history, device=device),
            torch.as_tensor(trial_of, device=device),
        )

    def align(
        self,
        x: torch.Tensor,
        trials: torch.Tensor,
        X: torch.Tensor,
        past: torch.Tensor | None = None,
        lag: int = 0,
    ) -> torch.Tensor:
        """Row (B,) of each character's track trial ``trials`` (B,) nearest to its state x (B, d);
        for ``trials`` (K, B), K trials each, rows (K, B) (the distances computed once). With
        ``past`` (B, d), the state ``lag`` frames ago, the row r whose pair (X[r - lag], X[r]) is
        nearest to (past, x)."""
        d2 = torch.cdist(x.detach().float(), X.float()).square()
        if past is not None:
            if not 0 <= lag < self.history.shape[1]:
                raise ValueError(f"align: a lag of {lag} frames needs 0..{self.history.shape[1] - 1}")
            before = X[self.history[:, -1 - lag]]
            d2 = d2 + torch.cdist(past.detach().float(), before.float()).square()
        d2 = d2.masked_fill(~self.allowed[trials], float("inf"))
        return d2.argmin(dim=-1)


def pair_lag(trail: float, fps: float, n: int) -> int:
    """The pair alignment's lag in frames (TrackTable.align's ``lag``): ``trail`` seconds at
    ``fps``, at least 1 and at most n - 1 (the control window's reach). Training
    (TrackingConfig.trail) and synthesis (SpeedConfig.trail) both take it from here, so that they
    align alike."""
    return min(max(1, round(trail * fps)), n - 1)


@dataclass(frozen=True, eq=False)
class Samples:
    """A batch of rollout samples: start rows (B,) (the first warm-up input), the trial whose track
    controls each (B,), and the control mode (B,); a blended sample's second trial (B,) and its
    weight (B,) (the track itself and 0 for the others)."""

    start: torch.Tensor
    track: torch.Tensor
    mode: torch.Tensor
    second: torch.Tensor
    weight: torch.Tensor


def draw_samples(
    bounds: tuple[int, ...],
    count: int,
    warmup: int,
    n: int,
    cfg: TrackingConfig,
    generator: torch.Generator,
    validation_fraction: float,
    held_out: bool = False,
) -> Samples:
    """``count`` samples: a start trial p uniformly, a start row in its training part (or, with
    ``held_out``, its held-out last part) leaving room for the warm-up, and a mode. A transition's
    track is another trial, uniformly; hold and default follow p's track; a blend (``blend_share``)
    mixes p's track with a neighbour's in speed."""
    K = len(bounds) - 1
    p = torch.randint(K, (count,), generator=generator)
    lo = torch.as_tensor(bounds[:-1])[p]
    hi = torch.as_tensor(bounds[1:])[p]
    cut = hi - torch.round(validation_fraction * (hi - lo)).long()
    first, last = (cut - 1, hi - warmup - 1) if held_out else (lo + n - 1, cut - warmup - 1)
    last = torch.maximum(last, first + 1)
    u = torch.rand(count, generator=generator)
    start = first + (u * (last - first).double()).long()
    r = torch.rand(count, generator=generator)
    mode = torch.full((count,), HOLD, dtype=torch.long)
    mode[r < cfg.transition_share + cfg.default_share] = DEFAULT
    mode[r < cfg.transition_share] = TRANSITION
    other = (p + 1 + torch.randint(K - 1, (count,), generator=generator)) % K if K > 1 else p
    track = torch.where(mode == TRANSITION, other, p)
    second, weight = track.clone(), torch.zeros(count)
    hold_share = 1.0 - cfg.transition_share - cfg.default_share
    if cfg.blend_share > 0 and K > 1 and hold_share > 0:
        # a share of the hold samples: p's track blended with a neighbour's in speed order (the
        # trials are in speed order), at a weight drawn uniformly
        b = torch.rand(count, generator=generator)
        blend = (mode == HOLD) & (b < cfg.blend_share / hold_share)
        side = torch.randint(2, (count,), generator=generator) * 2 - 1
        near = p + side
        near = torch.where((near < 0) | (near >= K), p - side, near)
        w = torch.rand(count, generator=generator)
        mode = torch.where(blend, torch.full_like(mode, BLEND), mode)
        second = torch.where(blend, near, second)
        weight = torch.where(blend, w, weight)
    return Samples(start, track, mode, second, weight)


def rollout_loss(
    model: DYN,
    decoder: PoseDecoder,
    tables: FrameTables,
    table: TrackTable,
    samples: Samples,
    cfg: TrackingConfig,
    pose_weight: float,
    step_scale: float,
    pose_scale: float,
    lag: int = 0,
    pair_modes: tuple[int, ...] = PAIR_MODES["trail"],
) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
    """(loss, latent term, pose term) of a batch of rollout samples. The latent and step terms are
    in units of the data's median squared latent step ``step_scale``^2, the pose term in units of
    its median squared pose step ``pose_scale``, so that an error of one typical frame-to-frame step
    costs 1 in either space (and ``pose_weight``, eq. 11's lambda, does not depend on the scales).
    ``lag`` > 0: the track rows are aligned by the pair of states (the state now and ``lag``
    frames ago; TrackingConfig.align "trail") for the samples whose mode is in ``pair_modes``
    (PAIR_MODES), the others and every sample with ``lag`` 0 by the state alone."""
    dev = tables.X.device
    X, Y = tables.X, tables.Y
    start, track, mode = samples.start.to(dev), samples.track.to(dev), samples.mode.to(dev)
    blend_idx = torch.nonzero(mode == BLEND).squeeze(1)
    second, weight = samples.second.to(dev)[blend_idx], samples.weight.to(dev, X.dtype)[blend_idx]
    B = start.shape[0]
    s2 = step_scale**2
    # Theta of every training frame once per batch: the track windows index it (Psi runs on the
    # windows of a step only: indexing a precomputed (N, n, H) table costs a zero-filled gradient
    # of that size per step, more than running Psi)
    e_rows = model.theta(tables.X_in, tables.FX_in)
    own = mode == DEFAULT
    own_idx = torch.nonzero(own).squeeze(1)
    hist_e = e_rows[table.history[start]]  # (B, n, E): own history up to the first input
    # the samples aligned by the pair, and the input states of the same frames, what the pair
    # alignment reads its past state from
    paired = torch.isin(mode, torch.as_tensor(pair_modes, dtype=mode.dtype, device=dev))
    pair_idx = torch.nonzero(paired).squeeze(1) if lag > 0 else paired.new_zeros(0, dtype=torch.long)
    all_paired = len(pair_idx) == B
    single_idx = torch.nonzero(~paired).squeeze(1)
    hist_x = tables.X_in[table.history[start]] if len(pair_idx) else None
    x, e_x = tables.X_in[start], e_rows[start]
    y = tables.FX_in[start]
    h: torch.Tensor | None = None
    lat_sum = x.new_zeros(())
    pose_sum = x.new_zeros(())
    step_sum = x.new_zeros(())
    pose_step_sum = x.new_zeros(())
    weight_sum = 0.0
    steps = cfg.warmup + cfg.horizon
    for i in range(steps):
        teacher = i < cfg.warmup
        if teacher:
            rows = start + i
            keys = model.control_keys(hist_e)
            target_x, target_y, prev = X[rows + 1], Y[rows + 1], X[rows]
            w_pos = torch.ones(B, device=dev)
        else:
            past = None if hist_x is None else hist_x[:, -1 - lag]
            if past is None or all_paired:
                rows = table.align(x, track, X, past, lag)
            else:  # some by the pair, the rest by the state alone (each sample aligned once)
                rows = torch.empty_like(track)
                rows[pair_idx] = table.align(x[pair_idx], track[pair_idx], X, past[pair_idx], lag)
                rows[single_idx] = table.align(x[single_idx], track[single_idx], X)
            e_c = e_rows[table.history[rows]]
            if len(own_idx):  # default control: the character's own latest states
                e_c = e_c.index_copy(0, own_idx, hist_e[own_idx])
            target_x, target_y, prev = X[rows + 1], Y[rows + 1], X[rows]
            if len(blend_idx):
                # the blend of the two windows, in Theta's embedding (Psi's input projection is
                # affine in it, so this is speed control's "projections" blend), and of their
                # successors as the target
                past2 = past[blend_idx] if past is not None and BLEND in pair_modes else None
                rows2 = table.align(x[blend_idx], second, X, past2, lag)
                wb = weight[:, None]
                e_c = e_c.index_copy(
                    0, blend_idx, torch.lerp(e_c[blend_idx], e_rows[table.history[rows2]], wb[..., None])
                )
                target_x = target_x.index_copy(
                    0, blend_idx, torch.lerp(target_x[blend_idx], X[rows2 + 1], wb)
                )
                target_y = target_y.index_copy(
                    0, blend_idx, torch.lerp(target_y[blend_idx], Y[rows2 + 1], wb.to(Y.dtype))
                )
                prev = prev.index_copy(0, blend_idx, torch.lerp(prev[blend_idx], X[rows2], wb))
            keys = model.control_keys(e_c)
            ramp = min(1.0, (i - cfg.warmup + 1) / max(cfg.settle, 1))
            moving = (mode == TRANSITION) | (mode == BLEND)  # the position terms ramp in after a switch
            w_pos = torch.where(moving, torch.full((B,), ramp, device=dev), 1.0)
        if h is None:
            h = model.initial_state(keys)
        q, h = model.phi(e_x.unsqueeze(1), h)
        x_next = model.head(q[:, 0], keys, x)
        y_next = decoder.decode_mean(x_next).float()
        lat_sum = lat_sum + (w_pos * ((x_next - target_x) ** 2).sum(-1)).sum() / s2
        pose_sum = pose_sum + (w_pos * ((y_next - target_y) ** 2).sum(-1)).sum()
        step_sum = step_sum + (((x_next - x) - (target_x - prev)) ** 2).sum(-1).sum() / s2
        if cfg.pose_step_weight:
            # the pose change against the track's (Y[r + 1] - Y[r]): limbs move at q's pace
            pose_step = (y_next - y) - (target_y - Y[rows])
            pose_step_sum = pose_step_sum + (pose_step**2).sum(-1).sum()
        weight_sum += B
        if teacher and i + 1 < cfg.warmup:
            # the next input is the real next frame; the history follows the data
            x = tables.X_in[start + i + 1]
            e_x = e_rows[start + i + 1]
            y = tables.FX_in[start + i + 1]
        else:
            x, e_x, y = x_next, model.theta(x_next, y_next), y_next
        hist_e = torch.cat([hist_e[:, 1:], e_x.unsqueeze(1)], dim=1)
        if hist_x is not None:
            hist_x = torch.cat([hist_x[:, 1:], x.detach().unsqueeze(1)], dim=1)
    latent = lat_sum / weight_sum
    pose = pose_sum / weight_sum / pose_scale
    step = step_sum / weight_sum
    pose_step = pose_step_sum / weight_sum / pose_scale
    loss = latent + cfg.step_weight * step + cfg.pose_step_weight * pose_step + pose_weight * pose
    return loss, latent, pose
