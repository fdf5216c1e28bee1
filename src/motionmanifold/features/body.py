"""Where the body's joints are, relative to the root and without the heading, for batches of
standardized pose rows in torch: what the controller's pose gate (control/gate.py) measures a
shown frame's move by, for B characters at a step without leaving the device.

The same forward kinematics as :func:`..mocap.kinematics.forward_kinematics` on the rotations
:func:`.pose.pose_rotations` decodes, at heading 0 and the root at the origin; the root's height
and its velocities do not enter (a joint's move relative to the root is what pops show in).
"""

from __future__ import annotations

import numpy as np
import torch

from ..mocap.skeleton import Skeleton
from .pose import JOINTS_START, ROOT_TILT, FeatureLayout, FeatureStats


def sixd_to_matrix(v: torch.Tensor) -> torch.Tensor:
    """(..., 6) -> (..., 3, 3), Gram-Schmidt on the two halves (as mocap.rotations' numpy one)."""
    a, b = v[..., :3], v[..., 3:6]
    x = a / torch.linalg.vector_norm(a, dim=-1, keepdim=True)
    b = b - (x * b).sum(dim=-1, keepdim=True) * x
    y = b / torch.linalg.vector_norm(b, dim=-1, keepdim=True)
    z = torch.linalg.cross(x, y, dim=-1)
    return torch.stack([x, y, z], dim=-1)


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

    def positions(self, y: torch.Tensor) -> torch.Tensor:
        dev = y.device
        f = y[:, : self._dim].to(torch.float64) * self._std.to(dev) + self._mean.to(dev)
        B = f.shape[0]
        local = torch.eye(3, dtype=torch.float64, device=dev).expand(B, self.n_joints, 3, 3).clone()
        local[:, 0] = sixd_to_matrix(f[:, ROOT_TILT])
        if len(self._joints):
            local[:, self._joints.to(dev)] = sixd_to_matrix(f[:, JOINTS_START:].reshape(B, -1, 6))
        offsets = self._offsets.to(dev)
        rot = [local[:, 0]]
        pos = [torch.zeros(B, 3, dtype=torch.float64, device=dev)]
        for j in range(1, self.n_joints):
            p = self.parents[j]
            pos.append(pos[p] + rot[p] @ offsets[j])
            rot.append(rot[p] @ local[:, j])
        return torch.stack(pos, dim=1)
