"""The ``Motion``: a skeleton animated by local joint rotations and a root trajectory."""

from __future__ import annotations

from dataclasses import dataclass, replace

import numpy as np
from numpy.typing import NDArray

from ..errors import SkeletonMismatchError
from .kinematics import forward_kinematics, heading_velocities
from .rotations import heading_angle, matrix_to_quaternion, quaternion_to_matrix, slerp
from .skeleton import Skeleton

Array = NDArray[np.float64]


@dataclass(frozen=True, eq=False)
class Motion:
    """``rotations`` (N, J, 3, 3): each joint's rotation relative to its parent (the root's is
    relative to the world); ``root_positions`` (N, 3): world root position in metres, y up."""

    skeleton: Skeleton
    rotations: Array
    root_positions: Array
    fps: float
    name: str = ""

    def __post_init__(self) -> None:
        rot = np.asarray(self.rotations, dtype=np.float64)
        pos = np.asarray(self.root_positions, dtype=np.float64)
        j = self.skeleton.n_joints
        if rot.ndim != 4 or rot.shape[1:] != (j, 3, 3):
            raise SkeletonMismatchError(
                f"motion {self.name!r}: rotations have shape {rot.shape}, expected (N, {j}, 3, 3)"
            )
        if pos.shape != (rot.shape[0], 3):
            raise SkeletonMismatchError(
                f"motion {self.name!r}: root positions have shape {pos.shape}, expected ({rot.shape[0]}, 3)"
            )
        if not (np.all(np.isfinite(rot)) and np.all(np.isfinite(pos))):
            raise SkeletonMismatchError(f"motion {self.name!r} holds NaN or infinite values")
        if not (np.isfinite(self.fps) and self.fps > 0):
            raise SkeletonMismatchError(f"motion {self.name!r}: frame rate {self.fps} is not positive")
        object.__setattr__(self, "rotations", rot)
        object.__setattr__(self, "root_positions", pos)

    @property
    def n_frames(self) -> int:
        return int(self.rotations.shape[0])

    @property
    def duration(self) -> float:
        """Seconds covered, counting each frame as one sample period (N / fps)."""
        return self.n_frames / self.fps

    def joint_positions(self) -> Array:
        """World joint positions (N, J, 3) in metres."""
        pos, _ = forward_kinematics(
            self.skeleton.parents, self.skeleton.offsets, self.rotations, self.root_positions
        )
        return pos

    def headings(self) -> Array:
        """Heading yaw per frame (N,): the root's rest-forward axis projected on the ground."""
        return heading_angle(self.rotations[:, 0], np.asarray(self.skeleton.forward))

    def mean_forward_speed(self) -> float:
        """Mean root speed along the character's heading (m/s), frame 1 onwards."""
        if self.n_frames < 2:
            return 0.0
        fwd, _, _ = heading_velocities(self.root_positions, self.headings(), self.fps)
        return float(np.mean(fwd[1:]))

    def slice(self, start: int, stop: int) -> Motion:
        return replace(
            self, rotations=self.rotations[start:stop], root_positions=self.root_positions[start:stop]
        )

    def resample(self, fps: float) -> Motion:
        """Resample to ``fps`` over the same time span: frames at ``k / fps`` for every k with
        ``k / fps <= (N - 1) / fps_old``. Rotations are slerped and positions interpolated
        linearly, so an integer ratio (120 -> 60 Hz) keeps every other frame exactly."""
        if not (np.isfinite(fps) and fps > 0):
            raise SkeletonMismatchError(f"target frame rate {fps} is not positive")
        if fps == self.fps or self.n_frames < 2:
            return replace(self, fps=float(fps))
        last = (self.n_frames - 1) / self.fps
        # small tolerance so that 119 / 120 s is not lost to rounding
        n_new = int(np.floor(last * fps + 1e-9)) + 1
        src = np.arange(n_new) * (self.fps / fps)
        i0 = np.minimum(np.floor(src + 1e-9).astype(int), self.n_frames - 1)
        i1 = np.minimum(i0 + 1, self.n_frames - 1)
        t = np.clip(src - i0, 0.0, 1.0)
        t[np.abs(t) < 1e-9] = 0.0
        pos = (1 - t)[:, None] * self.root_positions[i0] + t[:, None] * self.root_positions[i1]
        q = matrix_to_quaternion(self.rotations)
        rot = quaternion_to_matrix(slerp(q[i0], q[i1], np.broadcast_to(t[:, None], (n_new, q.shape[1]))))
        exact = t == 0.0
        rot[exact] = self.rotations[i0[exact]]
        return replace(self, rotations=rot, root_positions=pos, fps=float(fps))
