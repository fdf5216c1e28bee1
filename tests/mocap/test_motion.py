from __future__ import annotations

import dataclasses

import numpy as np
import pytest

from motionmanifold.errors import SkeletonMismatchError
from motionmanifold.mocap.dataset import MocapDataset
from motionmanifold.mocap.motion import Motion
from motionmanifold.mocap.rotations import yaw_matrix
from motionmanifold.mocap.skeleton import Skeleton


def chain() -> Skeleton:
    return Skeleton(
        names=("root", "a", "b"),
        parents=(-1, 0, 1),
        offsets=np.array([[0, 0, 0], [0, 1.0, 0], [0, 0, 1.0]]),
        end_sites={2: np.array([0, 0, 0.5])},
    )


def spin(n: int, fps: float) -> Motion:
    t = np.arange(n) / fps
    rot = np.broadcast_to(np.eye(3), (n, 3, 3, 3)).copy()
    rot[:, 1] = yaw_matrix(t)  # 1 rad/s about y
    pos = np.stack([t, np.ones(n), np.zeros(n)], axis=1)  # 1 m/s along x
    return Motion(chain(), rot, pos, fps, "spin")


def test_fk_of_a_chain() -> None:
    m = spin(3, 1.0)
    p = m.joint_positions()
    np.testing.assert_allclose(p[:, 1], m.root_positions + np.array([0, 1, 0]))
    # b hangs 1 m from a along a's rotated z axis
    for k, angle in enumerate([0.0, 1.0, 2.0]):
        np.testing.assert_allclose(p[k, 2] - p[k, 1], [np.sin(angle), 0, np.cos(angle)], atol=1e-12)


def test_resample_integer_ratio_keeps_every_other_frame() -> None:
    m = spin(11, 120.0)
    r = m.resample(60.0)
    assert r.n_frames == 6 and r.fps == 60.0
    np.testing.assert_array_equal(r.rotations, m.rotations[::2])
    np.testing.assert_array_equal(r.root_positions, m.root_positions[::2])


def test_resample_interpolates_between_frames() -> None:
    m = spin(121, 120.0)  # 1 s
    r = m.resample(50.0)
    assert r.n_frames == 51
    # rotation and position are linear in time, so interpolation must be exact
    t = np.arange(51) / 50.0
    np.testing.assert_allclose(r.rotations[:, 1], yaw_matrix(t), atol=1e-9)
    np.testing.assert_allclose(r.root_positions[:, 0], t, atol=1e-12)


def test_resample_real_trials_to_60hz(dataset: MocapDataset) -> None:
    for m in dataset:
        r = m.resample(60.0)
        assert r.n_frames == (m.n_frames + 1) // 2
        np.testing.assert_array_equal(r.joint_positions(), m.joint_positions()[::2])


def test_motion_rejects_bad_arrays() -> None:
    m = spin(4, 30.0)
    bad = m.rotations.copy()
    bad[2, 1, 0, 0] = np.nan
    with pytest.raises(SkeletonMismatchError, match="NaN"):
        dataclasses.replace(m, rotations=bad)
    with pytest.raises(SkeletonMismatchError, match="shape"):
        dataclasses.replace(m, root_positions=m.root_positions[:3])
    with pytest.raises(SkeletonMismatchError, match="frame rate"):
        dataclasses.replace(m, fps=0.0)


def test_skeleton_validation() -> None:
    with pytest.raises(SkeletonMismatchError, match="parents first"):
        Skeleton(names=("a", "b"), parents=(-1, 2), offsets=np.zeros((2, 3)))
    with pytest.raises(SkeletonMismatchError, match="unique"):
        Skeleton(names=("a", "a"), parents=(-1, 0), offsets=np.zeros((2, 3)))
    with pytest.raises(SkeletonMismatchError, match="no joint"):
        chain().index("z")


def test_forward_speed() -> None:
    m = spin(50, 50.0)
    # the root rotation is the identity (heading 0, facing +z) while it moves along +x: speed is lateral
    assert abs(m.mean_forward_speed()) < 1e-12


def test_lever_arms() -> None:
    sk = chain()
    # a moves b (1 m away) and b's end site (1.5 m along z from a); b moves only its end site
    np.testing.assert_allclose(sk.lever_arms(), [np.hypot(1.0, 1.5), 1.5, 0.5])
    np.testing.assert_allclose(sk.rest_positions()[2], [0, 1, 1])
