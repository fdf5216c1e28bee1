"""Where the body's joints are, relative to the root and without the heading, for batches of
standardized pose rows in torch: what the controller's pose gate (control/gate.py) measures a
shown frame's move by, for B characters at a step without leaving the device.

The same forward kinematics as :func:`..mocap.kinematics.forward_kinematics` on the rotations
:func:`.pose.pose_rotations` decodes, at heading 0 and the root at the origin; the root's height
and its velocities do not enter (a joint's move relative to the root is what pops show in).

On a CPU the kinematics run as one numba kernel, in torch elsewhere (a GPU), where numba is
missing and for rows that carry a gradient: the same arithmetic, equal to rounding
(tests/features/test_body.py). The joint gate's search for the share of a move (control/gate.py)
has its kernel here too, beside the kinematics it calls: numba's on-disk cache of a kernel is
renewed when its own file changes, not when a kernel it calls from another file does. Why two: torch on a
CPU spends a step of 1,000 characters' kinematics on some 60 operations of (1,000, 3, 3) arrays
(6D -> matrix, then one product per joint down the tree), about 10 ms, where the kernel's
3,400 floating-point operations a character take well under one (benchmarks/bench_gate.py prints
both).
"""

from __future__ import annotations

import math

import numpy as np
import torch
from numpy.typing import NDArray

from ..errors import MotionManifoldError
from ..jit import HAVE_NUMBA, jit
from ..mocap.skeleton import Skeleton
from .pose import JOINTS_START, ROOT_TILT, FeatureLayout, FeatureStats


# error_model "numpy" in the kernels: a zero-length 6D half gives NaN joints, as torch does, not an
# exception; without numba the kinematics run in torch
def sixd_to_matrix(v: torch.Tensor) -> torch.Tensor:
    """(..., 6) -> (..., 3, 3), Gram-Schmidt on the two halves (as mocap.rotations' numpy one)."""
    a, b = v[..., :3], v[..., 3:6]
    x = a / torch.linalg.vector_norm(a, dim=-1, keepdim=True)
    b = b - (x * b).sum(dim=-1, keepdim=True) * x
    y = b / torch.linalg.vector_norm(b, dim=-1, keepdim=True)
    z = torch.linalg.cross(x, y, dim=-1)
    return torch.stack([x, y, z], dim=-1)


@jit(error_model="numpy")
def _unit(v0: float, v1: float, v2: float) -> tuple[float, float, float]:  # pragma: no cover
    n = np.sqrt(v0 * v0 + v1 * v1 + v2 * v2)
    return v0 / n, v1 / n, v2 / n


@jit(error_model="numpy")
def row_positions(  # pragma: no cover - compiled
    row: np.ndarray,
    mean: np.ndarray,
    std: np.ndarray,
    block: np.ndarray,
    parents: np.ndarray,
    offsets: np.ndarray,
    inner: np.ndarray,
    R: np.ndarray,
    out: np.ndarray,
) -> None:
    """``out`` (J, 3) <- the joints of one standardized row ``row`` (>= D,): joint j turns by the
    6D block at column ``block[j]`` of the features (``row * std + mean``; -1: no rotation), as
    :func:`sixd_to_matrix` (x, y, z its columns) and :meth:`BodyKinematics.positions_torch`, in
    the same order of operations. ``inner[j]``: whether joint j has a child (a leaf's rotation
    moves no joint and is not formed); ``R`` (J, 3, 3): scratch for the joints' rotations."""
    L = np.empty((3, 3))
    for j in range(out.shape[0]):
        p = parents[j]
        if j > 0:
            for r in range(3):
                out[j, r] = out[p, r] + (
                    R[p, r, 0] * offsets[j, 0] + R[p, r, 1] * offsets[j, 1] + R[p, r, 2] * offsets[j, 2]
                )
        else:
            out[0, 0], out[0, 1], out[0, 2] = 0.0, 0.0, 0.0
        if not inner[j]:
            continue
        c = block[j]
        if c < 0:  # no rotation of its own: its parent's (the root's: none)
            for r in range(3):
                for k in range(3):
                    if j > 0:
                        R[j, r, k] = R[p, r, k]
                    else:
                        R[0, r, k] = 1.0 if r == k else 0.0
            continue
        a0 = row[c] * std[c] + mean[c]
        a1 = row[c + 1] * std[c + 1] + mean[c + 1]
        a2 = row[c + 2] * std[c + 2] + mean[c + 2]
        b0 = row[c + 3] * std[c + 3] + mean[c + 3]
        b1 = row[c + 4] * std[c + 4] + mean[c + 4]
        b2 = row[c + 5] * std[c + 5] + mean[c + 5]
        x0, x1, x2 = _unit(a0, a1, a2)
        d = x0 * b0 + x1 * b1 + x2 * b2
        y0, y1, y2 = _unit(b0 - d * x0, b1 - d * x1, b2 - d * x2)
        L[0, 0], L[1, 0], L[2, 0] = x0, x1, x2
        L[0, 1], L[1, 1], L[2, 1] = y0, y1, y2
        L[0, 2] = x1 * y2 - x2 * y1
        L[1, 2] = x2 * y0 - x0 * y2
        L[2, 2] = x0 * y1 - x1 * y0
        if j == 0:
            R[0] = L
            continue
        for r in range(3):
            for k in range(3):
                R[j, r, k] = R[p, r, 0] * L[0, k] + R[p, r, 1] * L[1, k] + R[p, r, 2] * L[2, k]


@jit(error_model="numpy")
def _positions_kernel(  # pragma: no cover - compiled
    y: np.ndarray,
    mean: np.ndarray,
    std: np.ndarray,
    block: np.ndarray,
    parents: np.ndarray,
    offsets: np.ndarray,
    inner: np.ndarray,
    out: np.ndarray,
) -> None:
    """``out`` (B, J, 3) <- :func:`row_positions` of each row of ``y`` (B, >= D)."""
    R = np.empty((out.shape[1], 3, 3))
    for b in range(y.shape[0]):
        row_positions(y[b], mean, std, block, parents, offsets, inner, R, out[b])


@jit(error_model="numpy")
def _largest_move(a: np.ndarray, b: np.ndarray) -> float:  # pragma: no cover - compiled
    """The largest of the J distances between the rows of ``a`` and ``b`` (J, 3); NaN where one
    is NaN (as torch's amax)."""
    out = 0.0
    for j in range(a.shape[0]):
        d0, d1, d2 = a[j, 0] - b[j, 0], a[j, 1] - b[j, 1], a[j, 2] - b[j, 2]
        d = math.sqrt(d0 * d0 + d1 * d1 + d2 * d2)
        if math.isnan(d):
            return d
        out = max(out, d)
    return out


@jit(error_model="numpy")
def _bounded_move_kernel(  # pragma: no cover - compiled
    shown: np.ndarray,
    shown_joints: np.ndarray,
    new: np.ndarray,
    free: np.ndarray,
    limit: float,
    steps: int,
    mean: np.ndarray,
    std: np.ndarray,
    block: np.ndarray,
    parents: np.ndarray,
    offsets: np.ndarray,
    inner: np.ndarray,
    joints: np.ndarray,
    cand: np.ndarray,
    held: np.ndarray,
) -> None:
    """BodyKinematics.bounded_move_kernel, one row at a time (the arithmetic of the joint gate's
    torch path, control/gate.py's JointGate.apply_torch): ``joints`` (B, J, 3) <- the joints of
    the rows to show, ``cand`` (B, D) <- the held-back rows (others untouched), ``held`` (B,)."""
    R = np.empty((joints.shape[1], 3, 3))
    at = np.empty((joints.shape[1], 3))
    for b in range(new.shape[0]):
        row_positions(new[b], mean, std, block, parents, offsets, inner, R, joints[b])
        move = _largest_move(joints[b], shown_joints[b])
        held[b] = move > limit
        if not held[b]:
            continue
        share = limit / move
        for k in range(steps):
            for c in range(new.shape[1]):
                cand[b, c] = shown[b, c] + share * (new[b, c] - shown[b, c]) if free[c] else new[b, c]
            row_positions(cand[b], mean, std, block, parents, offsets, inner, R, at)
            if k + 1 < steps:
                got = _largest_move(at, shown_joints[b])
                got = got if not got < 1e-12 else 1e-12  # torch's clamp_min: NaN stays NaN
                share = share * limit / got
                share = share if not share < 0.0 else 0.0  # torch's clamp(0, 1), NaN kept
                share = share if not share > 1.0 else 1.0
        joints[b] = at


def _float64(t: torch.Tensor) -> np.ndarray:
    """A CPU tensor's values as a C-contiguous float64 array (a view where it is one already)."""
    return np.ascontiguousarray(t.detach().to(torch.float64).numpy())


class BodyKinematics:
    """``positions(y)``: standardized pose rows (B, D) -> joint positions (B, J, 3) in metres,
    relative to the root, in the root's heading frame."""

    def __init__(
        self,
        layout: FeatureLayout,
        skeleton: Skeleton,
        stats: FeatureStats,
        device: torch.device | str = "cpu",
    ) -> None:
        self.parents = skeleton.parents
        self.n_joints = skeleton.n_joints
        self._offsets = torch.as_tensor(np.asarray(skeleton.offsets, dtype=np.float64), device=device)
        self._mean = torch.as_tensor(stats.mean, dtype=torch.float64, device=device)
        self._std = torch.as_tensor(stats.std, dtype=torch.float64, device=device)
        self._joints = torch.as_tensor(layout.joint_indices, dtype=torch.long, device=device)
        self._dim = layout.dim
        # the kernel's inputs: each joint's 6D block's first column (-1: no rotation)
        block = np.full(self.n_joints, -1, dtype=np.int64)
        block[0] = ROOT_TILT.start
        block[np.asarray(layout.joint_indices, dtype=np.int64)] = JOINTS_START + 6 * np.arange(
            len(layout.joint_indices)
        )
        inner = np.zeros(self.n_joints, dtype=np.bool_)
        inner[[p for p in self.parents if p >= 0]] = True
        # (mean, std, block, parents, offsets, inner): what row_positions takes besides a row
        self.kernel_args = (
            np.ascontiguousarray(stats.mean[: self._dim], dtype=np.float64),
            np.ascontiguousarray(stats.std[: self._dim], dtype=np.float64),
            block,
            np.asarray(self.parents, dtype=np.int64),
            np.ascontiguousarray(skeleton.offsets, dtype=np.float64),
            inner,
        )

    def positions(self, y: torch.Tensor) -> torch.Tensor:
        """(B, D) standardized pose rows (any float dtype) -> (B, J, 3) float64 metres, on ``y``'s
        device."""
        if y.device.type == "cpu" and HAVE_NUMBA and not y.requires_grad:
            return self.positions_kernel(y)
        return self.positions_torch(y)

    def _kernel_rows(self, y: torch.Tensor, name: str) -> np.ndarray:
        if not HAVE_NUMBA:
            raise MotionManifoldError("the body's kinematics kernel needs numba, which is not installed")
        # the kernel reads columns by index without bounds checks: a narrower row must not reach it
        if y.ndim != 2 or y.shape[1] < self._dim:
            raise MotionManifoldError(
                f"{name}: pose rows of at least {self._dim} columns, got {tuple(y.shape)}"
            )
        return _float64(y)

    def positions_kernel(self, y: torch.Tensor) -> torch.Tensor:
        """:meth:`positions` by the numba kernel (a CPU tensor)."""
        rows = self._kernel_rows(y, "positions")
        out = np.empty((rows.shape[0], self.n_joints, 3))
        _positions_kernel(rows, *self.kernel_args, out)
        return torch.from_numpy(out)

    def bounded_move_kernel(
        self,
        shown: torch.Tensor,
        shown_joints: torch.Tensor,
        new: torch.Tensor,
        free: NDArray[np.bool_],
        limit: float,
        steps: int,
    ) -> tuple[np.ndarray, NDArray[np.bool_], np.ndarray]:
        """For each row of ``new`` (B, D) whose joints move further than ``limit`` (m) from
        ``shown_joints`` (B, J, 3), the share of its way from ``shown`` (B, D) in the columns
        ``free`` (D,) (the others are new's) that brings its largest move to the limit, by
        ``steps`` secant steps from ``limit`` over the whole move (the joint gate,
        control/gate.py, in one numba kernel). -> (those rows (B, D) float64, valid where held),
        held (B,), the joints of the rows to show (B, J, 3))."""
        rows = self._kernel_rows(new, "bounded_move")
        B = rows.shape[0]
        if shown.shape != new.shape or tuple(shown_joints.shape) != (B, self.n_joints, 3):
            raise MotionManifoldError(
                f"bounded_move: shown {tuple(shown.shape)} and its joints {tuple(shown_joints.shape)} "
                f"for new rows {tuple(new.shape)}"
            )
        if free.shape != (rows.shape[1],):
            raise MotionManifoldError(f"bounded_move: {free.shape} free columns for rows of {rows.shape[1]}")
        joints = np.empty((B, self.n_joints, 3))
        cand = np.empty_like(rows)
        held = np.empty(B, dtype=np.bool_)
        _bounded_move_kernel(
            _float64(shown), _float64(shown_joints), rows, np.ascontiguousarray(free, dtype=np.bool_),
            float(limit), int(steps), *self.kernel_args, joints, cand, held,
        )  # fmt: skip
        return cand, held, joints

    def positions_torch(self, y: torch.Tensor) -> torch.Tensor:
        """:meth:`positions` in torch (any device)."""
        dev = y.device
        f = y[:, : self._dim].to(torch.float64) * self._std.to(dev) + self._mean.to(dev)
        B = f.shape[0]
        local = torch.eye(3, dtype=torch.float64, device=dev).expand(B, self.n_joints, 3, 3).clone()
        local[:, 0] = sixd_to_matrix(f[:, ROOT_TILT])
        if len(self._joints):
            local[:, self._joints.to(dev)] = sixd_to_matrix(
                f[:, JOINTS_START : JOINTS_START + 6 * len(self._joints)].reshape(B, len(self._joints), 6)
            )
        offsets = self._offsets.to(dev)
        rot = [local[:, 0]]
        pos = [torch.zeros(B, 3, dtype=torch.float64, device=dev)]
        for j in range(1, self.n_joints):
            p = self.parents[j]
            pos.append(pos[p] + rot[p] @ offsets[j])
            rot.append(rot[p] @ local[:, j])
        return torch.stack(pos, dim=1)
