"""features/body.py: the joints of standardized pose rows relative to the root, in torch."""

from __future__ import annotations

import numpy as np
import pytest
import torch

from motionmanifold.errors import MotionManifoldError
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


def test_the_kernel_is_the_torch_kinematics_and_serves_a_cpu(
    dataset60: MocapDataset, monkeypatch: pytest.MonkeyPatch
) -> None:
    """On a CPU ``positions`` runs the numba kernel: the torch loop's joints to rounding, for
    real, noisy, float32, strided and NaN rows and an empty batch; rows that carry a gradient, or
    a machine without numba, run torch; a row narrower than the features is refused."""
    import motionmanifold.features.body as body_module

    frames = PoseFrames.from_dataset(dataset60)
    rng = np.random.default_rng(2)
    rows = frames.Y[rng.choice(len(frames.Y), 64, replace=False)]
    rows = np.concatenate([rows, rows + rng.normal(scale=2.0, size=rows.shape)])
    rows[-1, 12] = np.nan  # a network's NaN: NaN joints from there down, as in torch
    body = BodyKinematics(frames.layout, frames.skeleton, frames.stats)
    wide = torch.as_tensor(np.concatenate([rows, rows], axis=1))
    for y in (
        torch.as_tensor(rows),
        torch.as_tensor(rows, dtype=torch.float32),
        torch.as_tensor(rows, dtype=torch.bfloat16),
        wide[:, : rows.shape[1]],  # not contiguous
        torch.zeros(0, rows.shape[1]),
    ):
        got, want = body.positions_kernel(y), body.positions_torch(y)
        assert got.dtype == torch.float64
        assert got.shape == want.shape == (len(y), frames.skeleton.n_joints, 3)
        np.testing.assert_allclose(got.numpy(), want.numpy(), rtol=0, atol=1e-13)
    nan_joints = body.positions_kernel(torch.as_tensor(rows))[-1].numpy()
    assert np.isnan(nan_joints).any() and not np.isnan(nan_joints[0]).any()  # the root stays

    def refuse(*_: object) -> None:
        raise AssertionError("the other path ran")

    y = torch.as_tensor(rows)
    with monkeypatch.context() as m:
        m.setattr(BodyKinematics, "positions_torch", refuse)
        torch.testing.assert_close(
            body.positions(y), body.positions_kernel(y), rtol=0, atol=0, equal_nan=True
        )
    with monkeypatch.context() as m:
        m.setattr(BodyKinematics, "positions_kernel", refuse)
        assert body.positions(y.clone().requires_grad_()).shape == (len(y), frames.skeleton.n_joints, 3)
        m.setattr(body_module, "HAVE_NUMBA", False)
        np.testing.assert_allclose(body.positions(y).numpy(), body.positions_torch(y).numpy())
    monkeypatch.setattr(body_module, "HAVE_NUMBA", False)
    with pytest.raises(MotionManifoldError, match="numba"):
        body.positions_kernel(y)
    monkeypatch.setattr(body_module, "HAVE_NUMBA", True)
    with pytest.raises(MotionManifoldError, match="columns"):
        body.positions_kernel(y[:, :20])


def test_off_a_cpu_the_kinematics_run_in_torch_on_the_rows_device(dataset60: MocapDataset) -> None:
    """On ``meta`` (as on a GPU, a CPU tensor met there fails) the joints come from the torch
    path and stay on the rows' device."""
    frames = PoseFrames.from_dataset(dataset60)
    meta = torch.device("meta")
    body = BodyKinematics(frames.layout, frames.skeleton, frames.stats, meta)
    out = body.positions(torch.zeros(4, frames.Y.shape[1], device=meta))
    assert out.device == meta and out.shape == (4, frames.skeleton.n_joints, 3)
