"""A speed limit on the shown pose, beyond the paper.

DYN's latent path can cross between two gaits' regions of the manifold faster than any real frame
moves (subject 16's walk -> jog: about 0.45 latent units a frame), and the GP mean decodes that
transit as a body that swings through in a frame or two: a joint 0.40 m from one frame to the next
relative to the root, where the real trials' largest is 0.12 m. The gate bounds how far each part
of the body may move between two shown frames by how far the training data ever moves it: for each
column group of the pose features (each joint's 6D rotation, the root's tilt, its height), the
``quantile`` of that group's frame-to-frame change over every pair of consecutive frames in the
trials, times ``factor``. A shown group that would move further moves that far along the way to the
new pose, and catches up at that rate once the new pose moves slower. The root's motion (its
velocities and yaw rate) is not gated, so every control decision is the same with the gate and
without. Limits come from the standardized features, where a 6D block's change is its rotation's
change in one scale, so the bound is in the data's own units: nothing to tune per skeleton.

Why a quantile, not the largest: the largest change of some groups is a capture glitch (subject
16's root tilt: 11.5 standardized units in one frame against 3.6 at the 99.9th percentile), which
would leave those groups ungated.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from itertools import pairwise

import numpy as np
import torch
from numpy.typing import NDArray

from ..errors import MotionManifoldError
from ..features.body import BodyKinematics
from ..jit import HAVE_NUMBA

Array = NDArray[np.float64]

# the share of the training frames' changes a group's limit lies above (times the factor)
GATE_QUANTILE = 0.999
# the factor where none is asked for: on under the tracking recipe, off under the paper's, whose
# Algorithm 1 stays as published (as confidence.TRACKING_CONFINE)
TRACKING_GATE = 1.0
# a limit at or below this (standardized units) is of a group that never moved in the data (a
# joint the capture held still: its changes are rounding): left free, not frozen
STILL = 1e-9


# the joint gate's factor where none is asked for (JointGate): on under the tracking recipe, off
# under the paper's
TRACKING_JOINT_GATE = 1.0


def _recipe_factor(factor: float | None, recipe: str, tracking: float) -> float:
    """``factor`` as given, or for None the recipe's default (``tracking``; off under the paper's)."""
    if factor is not None:
        return factor
    return tracking if recipe == "tracking" else 0.0


def gate_for(gate: float | None, recipe: str) -> float:
    """The pose gate's factor a synthesis runs under: ``gate``, or for None the recipe's default."""
    return _recipe_factor(gate, recipe, TRACKING_GATE)


def joint_gate_for(gate: float | None, recipe: str) -> float:
    """The joint gate's factor: ``gate`` as given, or for None the recipe's default."""
    return _recipe_factor(gate, recipe, TRACKING_JOINT_GATE)


def _trial_steps(values: Array, bounds: Sequence[int], quantile: float, gate: str) -> Array:
    """The change of ``values`` (N, ...) between consecutive rows of each trial (rows
    ``bounds[k]`` to ``bounds[k + 1]``; a trial's last row is not followed by the next trial's
    first), all trials' together, after checking the ``quantile`` the limits are taken at."""
    if not 0.0 < quantile <= 1.0:
        raise MotionManifoldError(f"gate quantile must be in (0, 1], got {quantile}")
    steps = [np.diff(values[a:b], axis=0) for a, b in pairwise(bounds) if b - a > 1]
    if not steps:
        raise MotionManifoldError(f"the {gate} gate needs a trial of at least two frames")
    return np.concatenate(steps)


def group_rate_limits(
    Y: Array, bounds: Sequence[int], groups: Sequence[slice], quantile: float = GATE_QUANTILE
) -> Array:
    """(G,) each group's ``quantile`` of its frame-to-frame change (the Euclidean norm of the
    group's columns' change), over consecutive frames within each trial (rows ``bounds[k]`` to
    ``bounds[k + 1]`` of ``Y`` (N, D)); a trial's last frame is not followed by the next trial's
    first. 0 for a group that never changes."""
    dY = _trial_steps(Y, bounds, quantile, "pose")
    return np.asarray([np.quantile(np.linalg.norm(dY[:, g], axis=1), quantile) for g in groups])


class PoseGate:
    """The gate of B characters' shown poses: ``apply(shown, new)`` -> the poses to show, each of
    ``groups`` (column slices of the pose features) moved at most its limit (``limits`` (G,), in
    the features' units) from where it was shown."""

    def __init__(self, groups: Sequence[slice], limits: Array, device: torch.device | str = "cpu") -> None:
        if len(groups) != len(limits):
            raise MotionManifoldError(f"{len(groups)} gate groups but {len(limits)} limits")
        if not np.all(np.asarray(limits) >= 0):
            raise MotionManifoldError("gate limits must be >= 0")
        # a (D, G) one-hot of each gated column's group (a row of zeros for a column outside every
        # group): a group's squared change and a column's scale are then one small product each,
        # over whole rows (no scatter, gather or column index per step)
        width = max((g.stop for g in groups), default=0)
        member = np.zeros((width, len(groups)))
        for k, g in enumerate(groups):
            member[g, k] = 1.0
        if (member.sum(axis=1) > 1).any():
            raise MotionManifoldError("gate groups overlap")
        self._member = torch.as_tensor(member, device=device)
        self._limits = torch.as_tensor(np.asarray(limits, dtype=np.float64), device=device)
        self._bounded = self._limits > STILL

    def apply(self, shown: torch.Tensor, new: torch.Tensor) -> tuple[torch.Tensor, torch.Tensor]:
        """``shown`` (B, D): the poses last shown; ``new`` (B, D): this step's. -> (the poses to
        show (B, D), which characters were held back (B,) bool). Columns outside the groups are
        ``new``'s. A group whose limit is :data:`STILL` or less never changed in the data; it is
        left free (held at a limit of 0, it would never follow the new pose)."""
        dev, D = new.device, self._member.shape[0]
        member, limits, bounded = self._member.to(dev), self._limits.to(dev), self._bounded.to(dev)
        old = shown[:, :D].to(torch.float64)
        step = new[:, :D].to(torch.float64) - old  # (B, D)
        norm = ((step * step) @ member).sqrt()  # (B, G)
        over = (norm > limits) & bounded
        held = over.any(dim=1)
        if not bool(held.any()):
            return new, held
        # each column's share of its step: 1 outside the groups and in a group within its limit
        shrink = torch.where(over, limits / norm.clamp_min(1e-300), 1.0) - 1.0
        scale = 1.0 + shrink @ member.T  # (B, D)
        # a column not held back is new's to the last bit (old + step is not)
        moved = torch.where(scale < 1.0, (old + step * scale).to(new.dtype), new[:, :D])
        out = new.clone()
        out[:, :D] = moved
        return out, held


# the forward kinematics a held-back body takes to find how far it moves towards its new pose:
# the first share is the limit over the whole move, each next one rescales the last by the limit
# over the move it gave (the move is nearly linear in the share: the second lands within a
# fraction of a percent of the limit); one per step is the price of the gate for every character
JOINT_STEPS = 2


def joint_move_limit(
    body: BodyKinematics, Y: Array, bounds: Sequence[int], quantile: float = GATE_QUANTILE
) -> float:
    """The ``quantile`` of the training frames' largest joint move relative to the root (m, the
    root's heading removed), over consecutive frames within each trial."""
    steps = _trial_steps(body.positions(torch.as_tensor(Y)).numpy(), bounds, quantile, "joint")
    return float(np.quantile(np.linalg.norm(steps, axis=-1).max(axis=1), quantile))


class JointGate:
    """A bound on the shown body's largest joint move in one frame (``limit``, metres, relative to
    the root without its heading): ``apply(shown, shown_joints, new)`` moves a body that would
    move further only that share of the way (the columns ``gated`` (D,) bool; the others are
    new's) that brings its largest move to the limit."""

    def __init__(self, body: BodyKinematics, limit: float, gated: NDArray[np.bool_]) -> None:
        if not (math.isfinite(limit) and limit > 0):
            raise MotionManifoldError(f"the joint gate's limit must be > 0 m, got {limit}")
        self.body = body
        self.limit = float(limit)
        self._gated = torch.as_tensor(np.asarray(gated, dtype=bool))
        self._gated_np = np.asarray(gated, dtype=np.bool_)

    def apply(
        self, shown: torch.Tensor, shown_joints: torch.Tensor, new: torch.Tensor
    ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """-> (the poses to show (B, D), which were held back (B,) bool, their joints (B, J, 3)
        float64). On a CPU one numba kernel (:meth:`apply_kernel`); on another device, without
        numba or for poses that carry a gradient, torch (:meth:`apply_torch`): the same
        arithmetic, equal to rounding (tests/control/test_gate.py)."""
        if new.device.type == "cpu" and HAVE_NUMBA and not new.requires_grad:
            return self.apply_kernel(shown, shown_joints, new)
        return self.apply_torch(shown, shown_joints, new)

    def apply_kernel(
        self, shown: torch.Tensor, shown_joints: torch.Tensor, new: torch.Tensor
    ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """:meth:`apply` by the kinematics' numba kernel (CPU tensors,
        :meth:`BodyKinematics.bounded_move_kernel`)."""
        if not HAVE_NUMBA:
            raise MotionManifoldError("the joint gate's kernel needs numba, which is not installed")
        cand, held, joints = self.body.bounded_move_kernel(
            shown, shown_joints, new, self._gated_np, self.limit, JOINT_STEPS
        )
        held_t = torch.from_numpy(held)
        if not held.any():
            return new, held_t, torch.from_numpy(joints)
        out = new.clone()
        out[held_t] = torch.from_numpy(cand[held]).to(new.dtype)
        return out, held_t, torch.from_numpy(joints)

    def apply_torch(
        self, shown: torch.Tensor, shown_joints: torch.Tensor, new: torch.Tensor
    ) -> tuple[torch.Tensor, torch.Tensor, torch.Tensor]:
        """:meth:`apply` in torch (any device)."""
        joints = self.body.positions_torch(new)
        move = torch.linalg.vector_norm(joints - shown_joints, dim=-1).amax(dim=1)
        held = move > self.limit
        if not bool(held.any()):
            return new, held, joints
        rows = torch.nonzero(held).flatten()
        gated = self._gated.to(new.device)
        base = shown[rows].to(torch.float64)
        step = torch.where(gated, new[rows].to(torch.float64) - base, 0.0)
        rest = torch.where(gated, 0.0, new[rows].to(torch.float64))
        share = self.limit / move[rows]
        for k in range(JOINT_STEPS):
            cand = torch.where(gated, base + share[:, None] * step, rest)
            at = self.body.positions_torch(cand)
            if k + 1 < JOINT_STEPS:
                got = torch.linalg.vector_norm(at - shown_joints[rows], dim=-1).amax(dim=1)
                share = (share * self.limit / got.clamp_min(1e-12)).clamp(0.0, 1.0)
        out, out_joints = new.clone(), joints.clone()
        out[rows] = cand.to(new.dtype)
        out_joints[rows] = at  # of the float64 pose: a float32 one's are within 1e-6 m of them
        return out, held, out_joints
