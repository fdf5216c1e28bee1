"""Heading-invariant pose features Y, their standardization, and the way back to a ``Motion``.

Layout of one frame (``FeatureLayout.columns()`` names every column):

====================  =====  =========================================================
column(s)             width  meaning
====================  =====  =========================================================
``root_height``       1      root height above y = 0 (m)
``root_vel_forward``  1      root velocity along the heading, step t-1 -> t (m/s)
``root_vel_lateral``  1      root velocity to the character's left, same step (m/s)
``root_yaw_rate``     1      heading change t-1 -> t (rad/s)
``root.r6d[0..5]``    6      root rotation with the heading removed, 6D (Zhou et al.)
``<joint>.r6d[0..5]`` 6 each local rotation of every joint that has a dof, 6D, in skeleton order
====================  =====  =========================================================

The heading theta_t is the yaw of the root's rest-forward axis. The 6D rotation representation has
no wrap-around jumps. Velocities describe how frame t was reached, so frame 0 copies frame 1;
decoding integrates them from a given start (``RootStart``) and is the exact inverse of encoding.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from ..errors import SkeletonMismatchError
from ..jit import HAVE_NUMBA, jit
from ..mocap.kinematics import heading_velocities, integrate_heading_velocities
from ..mocap.motion import Motion
from ..mocap.rotations import matrix_to_6d, sixd_to_matrix, yaw_matrix
from ..mocap.skeleton import Skeleton

Array = NDArray[np.float64]

ROOT_COLUMNS = ("root_height", "root_vel_forward", "root_vel_lateral", "root_yaw_rate")
HEIGHT, FORWARD, LATERAL, YAW_RATE = range(4)
ROOT_TILT = slice(4, 10)
JOINTS_START = 10
STD_FLOOR = 1e-6
# Floor on a group's weight: a joint with a dof and no child (possible in BVH input) has lever arm
# 0, and dividing its scale by 0 gave inf, then NaN poses on the way back. At the floor its
# rotation counts 1% of the largest lever arm's: hardly at all, but it stays invertible.
WEIGHT_FLOOR = 1e-2


@dataclass(frozen=True)
class FeatureLayout:
    """Which joints' rotations the features hold (all that rotate, except the root)."""

    joint_names: tuple[str, ...]
    joint_indices: tuple[int, ...]

    @classmethod
    def for_skeleton(cls, skeleton: Skeleton) -> FeatureLayout:
        idx = tuple(j for j in skeleton.rotating_joints if j != 0)
        return cls(tuple(skeleton.names[j] for j in idx), idx)

    @property
    def dim(self) -> int:
        return JOINTS_START + 6 * len(self.joint_indices)

    def joint_columns(self, name: str) -> slice:
        k = self.joint_names.index(name)
        return slice(JOINTS_START + 6 * k, JOINTS_START + 6 * (k + 1))

    def groups(self) -> list[slice]:
        """Column groups that share one scale: each root scalar alone, each 6D rotation block."""
        singles = [slice(i, i + 1) for i in range(len(ROOT_COLUMNS))]
        blocks = [ROOT_TILT] + [self.joint_columns(n) for n in self.joint_names]
        return singles + blocks

    def group_weights(self, skeleton: Skeleton) -> list[float]:
        """Relative weight of each group of :meth:`groups`: 1 for the root's scalars and its tilt,
        and for a joint its lever arm over the largest one, so that distances in Y approximate how
        far the body moves (a finger's rotation noise does not count as much as the hip's swing)."""
        lever = skeleton.lever_arms()
        top = float(lever.max()) or 1.0
        return [1.0] * (len(ROOT_COLUMNS) + 1) + [float(lever[j]) / top for j in self.joint_indices]

    def columns(self) -> list[str]:
        cols = list(ROOT_COLUMNS) + [f"root.r6d{i}" for i in range(6)]
        cols += [f"{n}.r6d{i}" for n in self.joint_names for i in range(6)]
        return cols


@dataclass(frozen=True)
class RootStart:
    """Where decoding places the first frame: ground position (x, z) and heading (rad)."""

    x: float = 0.0
    z: float = 0.0
    heading: float = 0.0


def encode(motion: Motion, layout: FeatureLayout | None = None) -> tuple[Array, RootStart]:
    """Features (N, D) of a motion, and the start that :func:`decode` needs to restore it exactly."""
    layout = FeatureLayout.for_skeleton(motion.skeleton) if layout is None else layout
    if max(layout.joint_indices, default=0) >= motion.skeleton.n_joints:
        raise SkeletonMismatchError(f"feature layout does not fit the skeleton of {motion.name!r}")
    n = motion.n_frames
    theta = motion.headings()
    fwd, lat, omega = heading_velocities(motion.root_positions, theta, motion.fps)
    out = np.empty((n, layout.dim))
    out[:, HEIGHT] = motion.root_positions[:, 1]
    out[:, FORWARD], out[:, LATERAL], out[:, YAW_RATE] = fwd, lat, omega
    tilt = np.swapaxes(yaw_matrix(theta), -1, -2) @ motion.rotations[:, 0]
    out[:, ROOT_TILT] = matrix_to_6d(tilt)
    joints = motion.rotations[:, list(layout.joint_indices)]
    out[:, JOINTS_START:] = matrix_to_6d(joints).reshape(n, -1)
    p0 = motion.root_positions[0]
    return out, RootStart(float(p0[0]), float(p0[2]), float(theta[0]) if n else 0.0)


def decode(
    features: Array,
    layout: FeatureLayout,
    skeleton: Skeleton,
    fps: float,
    start: RootStart = RootStart(),
    name: str = "",
) -> Motion:
    """Features (N, D) -> Motion: integrates the root velocities into a world trajectory; joints not
    in the layout keep the identity rotation (they have no dof)."""
    f = np.asarray(features, dtype=np.float64)
    if f.ndim != 2 or f.shape[1] != layout.dim:
        raise SkeletonMismatchError(f"features have shape {f.shape}, the layout needs (N, {layout.dim})")
    if not np.all(np.isfinite(f)):
        raise SkeletonMismatchError("features hold NaN or infinite values")
    xz, theta = integrate_heading_velocities(
        f[:, FORWARD], f[:, LATERAL], f[:, YAW_RATE], fps, (start.x, start.z), start.heading
    )
    rotations = pose_rotations(f, layout, skeleton, theta)
    root = np.stack([xz[:, 0], f[:, HEIGHT], xz[:, 1]], axis=1)
    return Motion(skeleton=skeleton, rotations=rotations, root_positions=root, fps=fps, name=name)


def pose_rotations(features: Array, layout: FeatureLayout, skeleton: Skeleton, headings: Array) -> Array:
    """Local joint rotations (N, J, 3, 3) of feature rows (N, D) at the given headings (N,)."""
    f = np.asarray(features, dtype=np.float64)
    n = f.shape[0]
    rotations = np.broadcast_to(np.eye(3), (n, skeleton.n_joints, 3, 3)).copy()
    rotations[:, 0] = yaw_matrix(headings) @ sixd_to_matrix(f[:, ROOT_TILT])
    rotations[:, list(layout.joint_indices)] = sixd_to_matrix(f[:, JOINTS_START:].reshape(n, -1, 6))
    return rotations


def advance_root(xz: Array, heading: Array, features: Array, fps: float) -> tuple[Array, Array]:
    """One frame of :func:`decode`'s root integration for B characters at once: ground positions
    (B, 2 as x, z) and headings (B,) of the previous frame, this frame's feature rows (B, D) ->
    this frame's positions and headings (the same sums as decoding the whole sequence). A numba
    kernel where there is numba (about 3 us for one character, against 18 us for the NumPy path's
    twenty small array operations; the public API's frame goes through :func:`world_root`)."""
    f = np.asarray(features, dtype=np.float64)
    # checked here, as the kernel reads without bounds checks
    if f.ndim != 2 or f.shape[1] <= YAW_RATE or np.shape(xz) != (len(f), 2) or np.shape(heading) != (len(f),):
        raise ValueError(
            f"advance_root: positions {np.shape(xz)}, headings {np.shape(heading)} and features "
            f"{f.shape} do not fit (B, 2), (B,) and (B, >= 4)"
        )
    if HAVE_NUMBA:
        xz0 = np.ascontiguousarray(xz, dtype=np.float64)
        out, theta = np.empty_like(xz0), np.empty(len(xz0))
        _advance_root_kernel(xz0, np.ascontiguousarray(heading, dtype=np.float64), f, float(fps), out, theta)
        return out, theta
    return advance_root_numpy(xz, heading, f, fps)


def advance_root_numpy(xz: Array, heading: Array, features: Array, fps: float) -> tuple[Array, Array]:
    """:func:`advance_root` in NumPy (where numba is missing)."""
    f = np.asarray(features, dtype=np.float64)
    theta = heading + f[:, YAW_RATE] / fps
    lateral, forward = f[:, LATERAL] / fps, f[:, FORWARD] / fps
    # yaw_matrix(theta) @ (lateral, 0, forward), written out: this runs once per frame
    c, s = np.cos(theta), np.sin(theta)
    out = np.empty_like(xz)
    out[:, 0] = xz[:, 0] + (c * lateral + s * forward)
    out[:, 1] = xz[:, 1] + (c * forward - s * lateral)
    return out, theta


@jit
def _root_step(
    x: float, z: float, heading: float, lateral: float, forward: float, yaw_rate: float, fps: float
) -> tuple[float, float, float]:  # pragma: no cover - compiled
    """One character's root moved on by one frame (m/s and rad/s in): advance_root's sums, the
    one place both kernels take them from -> (x, z, heading)."""
    t = heading + yaw_rate / fps
    lateral, forward = lateral / fps, forward / fps
    c, s = math.cos(t), math.sin(t)
    return x + (c * lateral + s * forward), z + (c * forward - s * lateral), t


@jit
def _advance_root_kernel(
    xz: Array, heading: Array, f: Array, fps: float, out: Array, theta: Array
) -> None:  # pragma: no cover - compiled
    for b in range(xz.shape[0]):
        out[b, 0], out[b, 1], theta[b] = _root_step(
            xz[b, 0], xz[b, 1], heading[b], f[b, LATERAL], f[b, FORWARD], f[b, YAW_RATE], fps
        )


def world_root(
    xz: Array,
    heading: Array,
    pose: NDArray[np.floating],
    stats: FeatureStats,
    fps: float,
    advance: bool = True,
) -> Array:
    """One frame of B characters' world root from their *standardized* feature rows ``pose``
    (B, >= 4; float32 or float64, as the controller hands them out): the rows' root columns
    unstandardized by ``stats``, then, if ``advance``, the positions ``xz`` (B, 2 as x, z) and
    headings ``heading`` (B,) moved on by one frame **in place** (:func:`advance_root`'s sums), ->
    the root (B, 3: x, height, z; m). The public API runs this every frame: one kernel call where
    there is numba, against a dozen small array operations (each about a microsecond) otherwise."""
    if (
        pose.ndim != 2
        or pose.shape[1] <= YAW_RATE
        or xz.shape != (len(pose), 2)
        or heading.shape != (len(pose),)
        or xz.dtype != np.float64
        or heading.dtype != np.float64
        or len(stats.mean) <= YAW_RATE
    ):
        raise ValueError(
            f"world_root: positions {xz.shape} {xz.dtype}, headings {heading.shape} {heading.dtype} and "
            f"features {pose.shape} do not fit float64 (B, 2), (B,) and (B, >= 4)"
        )
    root = np.empty((len(pose), 3))
    if HAVE_NUMBA:
        _world_root_kernel(xz, heading, pose, stats.std, stats.mean, float(fps), advance, root)
        return root
    scalars = np.asarray(pose[:, : YAW_RATE + 1], dtype=np.float64) * stats.std[: YAW_RATE + 1]
    scalars += stats.mean[: YAW_RATE + 1]
    if advance:
        xz[:], heading[:] = advance_root_numpy(xz, heading, scalars, fps)
    root[:, 0], root[:, 1], root[:, 2] = xz[:, 0], scalars[:, HEIGHT], xz[:, 1]
    return root


@jit
def _world_root_kernel(
    xz: Array, heading: Array, pose: Array, std: Array, mean: Array, fps: float, advance: bool, root: Array
) -> None:  # pragma: no cover - compiled
    for b in range(xz.shape[0]):
        # as NumPy promotes: the row's value to float64, times the scale, plus the mean
        height = np.float64(pose[b, HEIGHT]) * std[HEIGHT] + mean[HEIGHT]
        if advance:
            forward = np.float64(pose[b, FORWARD]) * std[FORWARD] + mean[FORWARD]
            lateral = np.float64(pose[b, LATERAL]) * std[LATERAL] + mean[LATERAL]
            yaw_rate = np.float64(pose[b, YAW_RATE]) * std[YAW_RATE] + mean[YAW_RATE]
            xz[b, 0], xz[b, 1], heading[b] = _root_step(
                xz[b, 0], xz[b, 1], heading[b], lateral, forward, yaw_rate, fps
            )
        root[b, 0], root[b, 1], root[b, 2] = xz[b, 0], height, xz[b, 1]


@dataclass(frozen=True, eq=False)
class FeatureStats:
    """Per-channel mean and scale. The scale is shared within each group of
    :meth:`FeatureLayout.groups`: a 6D block keeps its geometry, and a near-constant component
    (the cosine of a small rotation) is not blown up to unit variance. Each group is scaled to mean
    variance ``weight^2`` (see :meth:`FeatureLayout.group_weights`, floored at ``WEIGHT_FLOOR``); a
    constant group gets scale 1 and so maps to 0."""

    mean: Array
    std: Array

    @classmethod
    def fit(
        cls, features: Array, groups: list[slice] | None = None, weights: list[float] | None = None
    ) -> FeatureStats:
        f = np.asarray(features, dtype=np.float64)
        var = f.var(axis=0)
        std = np.sqrt(var)
        groups = groups or []
        weights = weights or [1.0] * len(groups)
        for g, w in zip(groups, weights, strict=True):
            std[g] = np.sqrt(var[g].mean())
            if std[g][0] >= STD_FLOOR:
                std[g] /= max(w, WEIGHT_FLOOR)
        return cls(f.mean(axis=0), np.where(std < STD_FLOOR, 1.0, std))

    def standardize(self, features: Array) -> Array:
        return np.asarray((features - self.mean) / self.std, dtype=np.float64)

    def unstandardize(self, y: Array) -> Array:
        return np.asarray(y * self.std + self.mean, dtype=np.float64)
