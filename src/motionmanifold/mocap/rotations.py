"""Rotation math on numpy arrays (pure functions, float64, any leading batch shape).

Conventions: rotation matrices act on column vectors; the world is right-handed with y up.
"""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray
from scipy.spatial.transform import Rotation

Array = NDArray[np.float64]

_AXES = {"X": 0, "Y": 1, "Z": 2}


def axis_rotation(axis: str, angle: Array) -> Array:
    """Elementary rotation about ``X``, ``Y`` or ``Z`` by ``angle`` (radians), shape (..., 3, 3)."""
    a = np.asarray(angle, dtype=np.float64)
    c, s = np.cos(a), np.sin(a)
    out = np.zeros((*a.shape, 3, 3))
    i = _AXES[axis.upper()]
    j, k = (i + 1) % 3, (i + 2) % 3
    out[..., i, i] = 1.0
    out[..., j, j] = c
    out[..., k, k] = c
    out[..., j, k] = -s
    out[..., k, j] = s
    return out


def euler_to_matrix(angles: Array, order: str) -> Array:
    """Rotation from Euler angles (radians) applied in ``order`` about the fixed (parent) axes.

    ``angles[..., i]`` rotates about ``order[i]``, first one first: for ``order="XYZ"`` the result is
    ``Rz @ Ry @ Rx``. This is the Acclaim ASF/AMC convention; the BVH convention (intrinsic, in
    channel order) is the same matrix with the order and the angles reversed.
    """
    a = np.asarray(angles, dtype=np.float64)
    if a.shape[-1] != len(order):
        raise ValueError(f"{a.shape[-1]} angles for rotation order {order!r}")
    out = np.broadcast_to(np.eye(3), (*a.shape[:-1], 3, 3)).copy()
    for i, axis in enumerate(order):
        out = axis_rotation(axis, a[..., i]) @ out
    return out


def matrix_to_bvh_euler(matrix: Array, order: str = "ZYX") -> Array:
    """Intrinsic Euler angles (radians) in BVH channel ``order``, continuous along axis 0 (time).

    Every rotation has two Tait-Bryan solutions, (a, b, c) and (a + pi, pi - b, c + pi); per frame
    we keep the one nearer the previous frame and then unwrap, so channel curves have neither
    2*pi jumps nor branch flips where the middle angle passes +-90 degrees.
    """
    m = np.asarray(matrix, dtype=np.float64)
    flat = m.reshape(-1, 3, 3)
    angles = Rotation.from_matrix(flat).as_euler(order.upper()).reshape(*m.shape[:-2], 3)
    if angles.ndim < 2:
        return np.asarray(angles, dtype=np.float64)
    alt = np.stack([angles[..., 0] + np.pi, np.pi - angles[..., 1], angles[..., 2] + np.pi], axis=-1)
    out = angles.copy()
    for t in range(1, len(out)):
        d_same = np.abs(wrap_angle(angles[t] - out[t - 1])).sum(axis=-1)
        d_alt = np.abs(wrap_angle(alt[t] - out[t - 1])).sum(axis=-1)
        out[t] = np.where((d_alt < d_same)[..., None], alt[t], angles[t])
        out[t] = out[t - 1] + wrap_angle(out[t] - out[t - 1])
    return np.asarray(out, dtype=np.float64)


def bvh_euler_to_matrix(angles: Array, order: str) -> Array:
    """Inverse of :func:`matrix_to_bvh_euler`: intrinsic angles in channel ``order`` -> matrices."""
    return euler_to_matrix(np.asarray(angles)[..., ::-1], order[::-1])


def matrix_to_6d(matrix: Array) -> Array:
    """Continuous 6D representation (Zhou et al. 2019): the first two columns, shape (..., 6).

    Unlike Euler angles or the exponential map it has no wrap-around discontinuity.
    """
    m = np.asarray(matrix)
    return np.concatenate([m[..., :, 0], m[..., :, 1]], axis=-1)


def sixd_to_matrix(sixd: Array) -> Array:
    """Inverse of :func:`matrix_to_6d` by Gram-Schmidt; any 6-vector with independent halves maps to
    a valid rotation, so decoded network outputs are always proper rotations."""
    v = np.asarray(sixd, dtype=np.float64)
    a, b = v[..., :3], v[..., 3:6]
    x = a / np.linalg.norm(a, axis=-1, keepdims=True)
    b = b - np.sum(x * b, axis=-1, keepdims=True) * x
    y = b / np.linalg.norm(b, axis=-1, keepdims=True)
    z = np.cross(x, y)
    return np.stack([x, y, z], axis=-1)


def yaw_matrix(theta: Array) -> Array:
    """Rotation about the vertical (y) axis; ``yaw_matrix(t) @ [0, 0, 1] = [sin t, 0, cos t]``."""
    return axis_rotation("Y", theta)


def heading_angle(matrix: Array, forward: Array) -> Array:
    """Yaw of the direction ``matrix @ forward`` projected on the ground plane (radians)."""
    f = np.asarray(matrix) @ np.asarray(forward, dtype=np.float64)
    return np.asarray(np.arctan2(f[..., 0], f[..., 2]), dtype=np.float64)


def wrap_angle(a: Array) -> Array:
    """Map angles to [-pi, pi)."""
    return np.asarray((np.asarray(a) + np.pi) % (2 * np.pi) - np.pi, dtype=np.float64)


def matrix_to_quaternion(matrix: Array) -> Array:
    """Unit quaternions (x, y, z, w), shape (..., 4)."""
    m = np.asarray(matrix, dtype=np.float64)
    q = Rotation.from_matrix(m.reshape(-1, 3, 3)).as_quat()
    return np.asarray(q.reshape(*m.shape[:-2], 4), dtype=np.float64)


def quaternion_to_matrix(quat: Array) -> Array:
    q = np.asarray(quat, dtype=np.float64)
    m = Rotation.from_quat(q.reshape(-1, 4)).as_matrix()
    return np.asarray(m.reshape(*q.shape[:-1], 3, 3), dtype=np.float64)


def slerp(q0: Array, q1: Array, t: Array) -> Array:
    """Spherical linear interpolation between unit quaternions, elementwise over the batch;
    ``t`` broadcasts against the batch shape. Takes the short way round."""
    q0 = np.asarray(q0, dtype=np.float64)
    q1 = np.asarray(q1, dtype=np.float64)
    t = np.asarray(t, dtype=np.float64)[..., None]
    dot = np.sum(q0 * q1, axis=-1, keepdims=True)
    q1 = np.where(dot < 0, -q1, q1)
    dot = np.abs(dot)
    theta = np.arccos(np.clip(dot, -1.0, 1.0))
    sin = np.sin(theta)
    near = sin < 1e-8
    safe = np.where(near, 1.0, sin)
    w0 = np.where(near, 1.0 - t, np.sin((1.0 - t) * theta) / safe)
    w1 = np.where(near, t, np.sin(t * theta) / safe)
    out = w0 * q0 + w1 * q1
    return np.asarray(out / np.linalg.norm(out, axis=-1, keepdims=True), dtype=np.float64)
