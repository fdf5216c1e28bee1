"""Forward kinematics and root-trajectory quantities (pure functions on arrays)."""

from __future__ import annotations

import numpy as np
from numpy.typing import NDArray

from .rotations import wrap_angle, yaw_matrix

Array = NDArray[np.float64]


def forward_kinematics(
    parents: tuple[int, ...], offsets: Array, rotations: Array, root_positions: Array
) -> tuple[Array, Array]:
    """World joint positions (N, J, 3) and world rotations (N, J, 3, 3).

    ``rotations[:, j]`` is joint j's rotation relative to its parent; joint j sits at
    ``p_parent + R_parent @ offsets[j]`` and its world rotation is ``R_parent @ rotations[:, j]``.
    """
    n, n_joints = rotations.shape[:2]
    world_rot = np.empty((n, n_joints, 3, 3))
    world_pos = np.empty((n, n_joints, 3))
    world_rot[:, 0] = rotations[:, 0]
    world_pos[:, 0] = root_positions
    for j in range(1, n_joints):
        p = parents[j]
        world_pos[:, j] = world_pos[:, p] + world_rot[:, p] @ offsets[j]
        world_rot[:, j] = world_rot[:, p] @ rotations[:, j]
    return world_pos, world_rot


def heading_velocities(root_positions: Array, headings: Array, fps: float) -> tuple[Array, Array, Array]:
    """Root velocity in each frame's heading frame and yaw rate, all (N,).

    Frame t's values describe the step from t-1 to t: ``v_t = R_y(theta_t)^T (p_t - p_{t-1}) * fps``
    and ``omega_t = wrap(theta_t - theta_{t-1}) * fps``. Frame 0 copies frame 1 (it has no
    predecessor; integration ignores it). Returns (forward m/s, lateral m/s to the character's left,
    yaw rate rad/s).
    """
    n = len(root_positions)
    if n < 2:
        zero = np.zeros(n)
        return zero, zero.copy(), zero.copy()
    step = np.zeros((n, 3))
    step[1:] = root_positions[1:] - root_positions[:-1]
    step[:, 1] = 0.0
    local = np.einsum("nji,nj->ni", yaw_matrix(headings), step) * fps
    omega = np.zeros(n)
    omega[1:] = wrap_angle(np.diff(headings)) * fps
    local[0], omega[0] = local[1], omega[1]
    return local[:, 2].copy(), local[:, 0].copy(), omega


def integrate_heading_velocities(
    forward: Array,
    lateral: Array,
    yaw_rate: Array,
    fps: float,
    start_xz: tuple[float, float] = (0.0, 0.0),
    start_heading: float = 0.0,
) -> tuple[Array, Array]:
    """Inverse of :func:`heading_velocities`: ground trajectory (N, 2 as x, z) and headings (N,)."""
    n = len(forward)
    headings = start_heading + np.concatenate([[0.0], np.cumsum(yaw_rate[1:] / fps)])
    local = np.stack([lateral, np.zeros(n), forward], axis=-1) / fps
    step = np.einsum("nij,nj->ni", yaw_matrix(headings), local)
    step[0] = 0.0
    xz = np.cumsum(step[:, [0, 2]], axis=0) + np.asarray(start_xz, dtype=np.float64)
    return xz, headings


def windowed_speed(root_positions: Array, fps: float, window: int, centred: bool = True) -> Array:
    """Per frame, the horizontal root speed (m/s) over ``window`` frames: centred on the frame
    (NaN where the window does not fit), or trailing (the first frames use what they have, NaN for
    frame 0)."""
    xz = np.asarray(root_positions, dtype=np.float64)[:, [0, 2]]
    n = len(xz)
    out = np.full(n, np.nan)
    if centred:
        half = window // 2
        if n > 2 * half and half > 0:
            d = np.linalg.norm(xz[2 * half :] - xz[: -2 * half], axis=1)
            out[half : n - half] = d * fps / (2 * half)
        return out
    t = np.arange(1, n)
    lo = np.maximum(0, t - window)
    out[1:] = np.linalg.norm(xz[t] - xz[lo], axis=1) * fps / (t - lo)
    return out
