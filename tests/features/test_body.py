"""features/body.py: the joints of standardized pose rows relative to the root, in torch."""

from __future__ import annotations

import numpy as np
import torch

from motionmanifold.features.body import BodyKinematics, sixd_to_matrix
from motionmanifold.features.frames import PoseFrames
from motionmanifold.features.pose import HEIGHT, YAW_RATE, pose_rotations
from motionmanifold.mocap.dataset import MocapDataset
from motionmanifold.mocap.kinematics import forward_kinematics
from motionmanifold.mocap.rotations import sixd_to_matrix as sixd_numpy


def test_the_joints_are_the_decoded_motions_relative_to_its_root_at_heading_zero(
    dataset60: MocapDataset,
) -> None:
    """The positions are those of the numpy decode (pose_rotations at heading 0, then forward
    kinematics with the root at the origin), for real rows and for noisy ones (a network's);
    the root's height, velocities and yaw rate do not move them."""
    frames = PoseFrames.from_dataset(dataset60)
    rng = np.random.default_rng(0)
    rows = frames.Y[rng.choice(len(frames.Y), 40, replace=False)]
    rows = np.concatenate([rows, rows[:10] + rng.normal(scale=0.5, size=rows[:10].shape)])
    body = BodyKinematics(frames.layout, frames.skeleton, frames.stats)
    got = body.positions(torch.as_tensor(rows)).numpy()
    raw = frames.stats.unstandardize(rows)
    rot = pose_rotations(raw, frames.layout, frames.skeleton, np.zeros(len(rows)))
    want, _ = forward_kinematics(
        frames.skeleton.parents, frames.skeleton.offsets, rot, np.zeros((len(rows), 3))
    )
    np.testing.assert_allclose(got, want, atol=1e-10)
    moved = rows.copy()
    moved[:, [HEIGHT, YAW_RATE]] += 3.0
    np.testing.assert_allclose(body.positions(torch.as_tensor(moved)).numpy(), got, atol=1e-12)
    assert body.positions(torch.as_tensor(rows, dtype=torch.float32)).dtype == torch.float64


def test_sixd_to_matrix_is_the_numpy_ones() -> None:
    v = np.random.default_rng(1).normal(size=(20, 6))
    np.testing.assert_allclose(sixd_to_matrix(torch.as_tensor(v)).numpy(), sixd_numpy(v), atol=1e-14)
