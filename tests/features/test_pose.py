from __future__ import annotations

import dataclasses
from pathlib import Path

import numpy as np
import pytest

from motionmanifold.errors import SkeletonMismatchError
from motionmanifold.features import pose as pose_module
from motionmanifold.features.frames import PoseFrames
from motionmanifold.features.pose import (
    FORWARD,
    HEIGHT,
    JOINTS_START,
    LATERAL,
    YAW_RATE,
    FeatureLayout,
    FeatureStats,
    advance_root,
    advance_root_numpy,
    decode,
    encode,
    world_root,
)
from motionmanifold.mocap.dataset import MocapDataset
from motionmanifold.mocap.kinematics import integrate_heading_velocities
from motionmanifold.mocap.motion import Motion
from motionmanifold.mocap.rotations import yaw_matrix

MM = 1e-3


def _yawed(m: Motion, angle: float, shift: tuple[float, float]) -> Motion:
    """The same motion turned about the vertical by ``angle`` and moved on the ground."""
    r = yaw_matrix(np.array(angle))
    rot = m.rotations.copy()
    rot[:, 0] = r @ rot[:, 0]
    pos = m.root_positions @ r.T + np.array([shift[0], 0.0, shift[1]])
    return dataclasses.replace(m, rotations=rot, root_positions=pos)


def test_layout_documents_every_column(dataset: MocapDataset) -> None:
    layout = FeatureLayout.for_skeleton(dataset.motions[0].skeleton)
    cols = layout.columns()
    assert len(cols) == layout.dim == 10 + 6 * 28  # 30 bones, hip joints have no dof
    assert cols[:4] == ["root_height", "root_vel_forward", "root_vel_lateral", "root_yaw_rate"]
    assert "lhipjoint" not in layout.joint_names and "lfemur" in layout.joint_names
    assert cols[layout.joint_columns("lfemur")][0] == "lfemur.r6d0"


@pytest.mark.parametrize("fps", [120.0, 60.0])
def test_round_trip_real_trials(dataset: MocapDataset, fps: float) -> None:
    """AMC -> features -> Motion: every joint within 1 mm, root drift under 1 cm, every trial."""
    for source in dataset:
        m = source.resample(fps)
        feats, start = encode(m)
        back = decode(feats, FeatureLayout.for_skeleton(m.skeleton), m.skeleton, m.fps, start)
        err = np.linalg.norm(back.joint_positions() - m.joint_positions(), axis=-1)
        assert err.max() < 1 * MM, f"{m.name} at {fps} Hz: {err.max() * 1000:.3f} mm"
        drift = np.linalg.norm(back.root_positions[-1] - m.root_positions[-1])
        assert drift < 0.01, f"{m.name}: root drift {drift * 100:.2f} cm"


def test_features_are_heading_invariant(dataset: MocapDataset) -> None:
    m = dataset["07_01"]
    a, _ = encode(m)
    b, start = encode(_yawed(m, 2.5, (3.0, -1.0)))
    np.testing.assert_allclose(a, b, atol=1e-9)
    # ...and the start carries the placement: decoding with it reproduces the moved motion
    moved = _yawed(m, 2.5, (3.0, -1.0))
    back = decode(b, FeatureLayout.for_skeleton(m.skeleton), m.skeleton, m.fps, start)
    np.testing.assert_allclose(back.joint_positions(), moved.joint_positions(), atol=1e-6)


def test_root_channels_have_physical_meaning(dataset: MocapDataset) -> None:
    for m in dataset:
        f, _ = encode(m)
        assert 0.8 < f[:, HEIGHT].mean() < 1.0  # pelvis height of a walking adult (m)
        assert np.mean(f[:, FORWARD]) == pytest.approx(m.mean_forward_speed(), rel=0.02)
        assert abs(np.mean(f[:, LATERAL])) < 0.15 * np.mean(f[:, FORWARD])  # straight walking
        # the pelvis yaw jitters by up to ~0.05 rad per frame; a heading flip would be ~pi per frame
        assert np.abs(f[:, YAW_RATE]).max() < 10.0
    fast = encode(dataset["07_12"])[0][:, FORWARD].mean()
    slow = encode(dataset["07_04"])[0][:, FORWARD].mean()
    assert fast > 1.8 > 1.0 > slow


def test_decode_noisy_features_gives_valid_motion(dataset: MocapDataset) -> None:
    m = dataset["07_04"]
    f, start = encode(m)
    rng = np.random.default_rng(1)
    f[:, JOINTS_START:] += rng.normal(scale=0.2, size=f[:, JOINTS_START:].shape)
    back = decode(f, FeatureLayout.for_skeleton(m.skeleton), m.skeleton, m.fps, start)
    r = back.rotations
    np.testing.assert_allclose(r @ np.swapaxes(r, -1, -2), np.broadcast_to(np.eye(3), r.shape), atol=1e-9)
    # the skeleton is rigid whatever the features say
    p = back.joint_positions()
    sk = m.skeleton
    for j in range(1, sk.n_joints):
        lengths = np.linalg.norm(p[:, j] - p[:, sk.parents[j]], axis=-1)
        np.testing.assert_allclose(lengths, np.linalg.norm(sk.offsets[j]), atol=1e-9)


def test_decode_rejects_bad_features(dataset: MocapDataset) -> None:
    m = dataset["07_01"]
    layout = FeatureLayout.for_skeleton(m.skeleton)
    f, _ = encode(m)
    with pytest.raises(SkeletonMismatchError, match="shape"):
        decode(f[:, :-1], layout, m.skeleton, m.fps)
    f[3, 7] = np.nan
    with pytest.raises(SkeletonMismatchError, match="NaN"):
        decode(f, layout, m.skeleton, m.fps)


def test_standardization(dataset60: MocapDataset) -> None:
    frames = PoseFrames.from_dataset(dataset60)
    assert frames.Y.shape == (2179, frames.layout.dim)
    assert frames.names == dataset60.names and frames.bounds[-1] == 2179
    np.testing.assert_allclose(frames.Y.mean(axis=0), 0.0, atol=1e-9)
    groups = frames.layout.groups()
    weights = frames.layout.group_weights(frames.skeleton)
    assert sum(g.stop - g.start for g in groups) == frames.layout.dim
    for g, w in zip(groups, weights, strict=True):
        block = frames.Y[:, g]
        if np.all(frames.stats.std[g] == 1.0) and block.var() < 1e-12:
            continue  # a joint that never moves maps to 0
        # one scale per group: mean variance weight^2, and the block's internal proportions kept
        assert block.var(axis=0).mean() == pytest.approx(w**2, rel=1e-9)
        assert np.ptp(frames.stats.std[g]) == 0.0
    # the hip swings the whole leg, a finger only itself: Y distances follow body displacement
    w_of = dict(zip(["root"] * 5 + list(frames.layout.joint_names), weights, strict=True))
    assert w_of["lfemur"] > 0.6 > 0.1 > w_of["lfingers"] and w_of["lowerback"] > w_of["head"]
    # the near-constant cosine of the upper back's small rotation is not inflated to unit variance
    k = frames.layout.columns().index("upperback.r6d4")
    assert frames.Y[:, k].std() < 0.2
    stats = FeatureStats.fit(frames.stats.unstandardize(frames.Y), groups, weights)
    np.testing.assert_allclose(stats.mean, frames.stats.mean, atol=1e-9)
    np.testing.assert_allclose(stats.std, frames.stats.std, rtol=1e-9)
    # decoding a trial's rows restores the trial
    m = dataset60["07_09"]
    back = frames.decode_trial("07_09")
    assert np.abs(back.joint_positions() - m.joint_positions()).max() < MM
    lo, hi = frames.bounds[3], frames.bounds[4]
    assert list(frames.labels[lo:hi]) == [3] * (hi - lo)


def test_features_back_to_bvh(dataset60: MocapDataset, tmp_path: Path) -> None:
    """Features -> Motion -> BVH on the source skeleton -> re-read: the same FK within 1 mm."""
    from motionmanifold.mocap.bvh import read_bvh, write_bvh

    m = dataset60["07_05"]
    feats, start = encode(m)
    back = decode(feats, FeatureLayout.for_skeleton(m.skeleton), m.skeleton, m.fps, start)
    write_bvh(back, tmp_path / "07_05.bvh")
    again = read_bvh(tmp_path / "07_05.bvh")
    assert again.skeleton.names == m.skeleton.names and again.fps == pytest.approx(60.0)
    assert np.abs(again.joint_positions() - m.joint_positions()).max() < MM


def test_a_group_with_zero_weight_stays_finite() -> None:
    # a joint with a dof and no child has lever arm 0: its group weight is 0
    rng = np.random.default_rng(0)
    feats = rng.normal(size=(50, 8))
    stats = FeatureStats.fit(feats, [slice(0, 2), slice(2, 8)], [1.0, 0.0])
    assert bool(np.isfinite(stats.std).all())
    y = stats.standardize(feats)
    assert bool(np.isfinite(y).all())
    np.testing.assert_allclose(stats.unstandardize(y), feats, atol=1e-12)


@pytest.mark.parametrize("numba", [True, False], ids=["kernel", "numpy"])
def test_advance_root_one_frame_at_a_time_is_decodes_integration(
    numba: bool, monkeypatch: pytest.MonkeyPatch
) -> None:
    """The streaming root (the public API's) sums the same steps as decoding a whole sequence, for
    several characters turning at different rates, by the kernel and by the NumPy path."""
    monkeypatch.setattr(pose_module, "HAVE_NUMBA", numba and pose_module.HAVE_NUMBA)
    rng = np.random.default_rng(0)
    B, N, fps = 3, 200, 60.0
    f = np.zeros((B, N, 4))
    f[..., FORWARD] = 1.0 + 0.3 * rng.standard_normal((B, N))
    f[..., LATERAL] = 0.1 * rng.standard_normal((B, N))
    f[..., YAW_RATE] = np.array([0.0, 0.5, -1.5])[:, None] + 0.2 * rng.standard_normal((B, N))
    start_xz, start_heading = np.array([[0.0, 0.0], [1.0, 2.0], [-3.0, 0.5]]), np.array([0.0, 1.0, -2.0])
    xz, heading = start_xz.copy(), start_heading.copy()
    for t in range(1, N):
        xz, heading = advance_root(xz, heading, f[:, t], fps)
    for b in range(B):
        ref_xz, ref_heading = integrate_heading_velocities(
            f[b, :, FORWARD], f[b, :, LATERAL], f[b, :, YAW_RATE], fps, tuple(start_xz[b]), start_heading[b]
        )
        assert np.allclose(xz[b], ref_xz[-1], atol=1e-10) and heading[b] == pytest.approx(ref_heading[-1])
    assert np.ptp(heading) > 1.0  # they turned, differently


@pytest.mark.skipif(not pose_module.HAVE_NUMBA, reason="numba is not installed: no kernel to compare")
def test_advance_root_kernel_is_the_numpy_path() -> None:
    """The kernel takes the NumPy path's sums (to rounding of cos and sin), for strided and float32
    rows and for an empty batch; rows that do not fit are refused, not read out of bounds."""
    rng = np.random.default_rng(1)
    for B in (0, 1, 7, 300):
        xz, heading = rng.standard_normal((B, 2)), rng.standard_normal(B)
        wide = rng.standard_normal((B, 12))
        for f in (wide, wide[:, ::2], wide.astype(np.float32)):
            got, want = advance_root(xz, heading, f, 60.0), advance_root_numpy(xz, heading, f, 60.0)
            assert got[0].shape == (B, 2) and got[1].shape == (B,)
            np.testing.assert_allclose(got[0], want[0], rtol=0, atol=1e-14)
            np.testing.assert_allclose(got[1], want[1], rtol=0, atol=1e-15)
    with pytest.raises(ValueError, match="do not fit"):
        advance_root(np.zeros((2, 2)), np.zeros(2), np.zeros((2, 3)), 60.0)
    with pytest.raises(ValueError, match="do not fit"):
        advance_root(np.zeros((2, 2)), np.zeros(3), np.zeros((2, 4)), 60.0)


@pytest.mark.parametrize("numba", [True, False])
def test_world_root_unstandardizes_and_advances_in_place(
    numba: bool, monkeypatch: pytest.MonkeyPatch
) -> None:
    """world_root is advance_root on the unstandardized rows (float32 or float64, strided or
    not), moving the positions and headings on in place, or (advance=False) only reading them;
    the kernel and the NumPy path agree. Rows that do not fit are refused."""
    if numba and not pose_module.HAVE_NUMBA:
        pytest.skip("numba is not installed: no kernel")
    monkeypatch.setattr(pose_module, "HAVE_NUMBA", numba)
    rng = np.random.default_rng(2)
    stats = FeatureStats(rng.standard_normal(12), 0.5 + rng.random(12))
    for B in (0, 1, 5):
        wide = rng.standard_normal((B, 24))
        for pose in (wide[:, :12], wide[:, ::2], wide[:, :12].astype(np.float32)):
            xz, heading = rng.standard_normal((B, 2)), rng.standard_normal(B)
            features = np.asarray(pose, dtype=np.float64) * stats.std + stats.mean
            want_xz, want_heading = advance_root_numpy(xz, heading, features, 60.0)
            before_xz, before_heading = xz.copy(), heading.copy()
            still = world_root(xz, heading, pose, stats, 60.0, advance=False)
            np.testing.assert_array_equal(xz, before_xz)
            np.testing.assert_array_equal(heading, before_heading)
            np.testing.assert_allclose(still[:, [0, 2]], xz, rtol=0, atol=0)
            root = world_root(xz, heading, pose, stats, 60.0)
            np.testing.assert_allclose(xz, want_xz, rtol=0, atol=1e-14)
            np.testing.assert_allclose(heading, want_heading, rtol=0, atol=1e-15)
            np.testing.assert_allclose(root[:, [0, 2]], xz, rtol=0, atol=0)
            np.testing.assert_allclose(root[:, 1], features[:, HEIGHT], rtol=0, atol=1e-14)
            np.testing.assert_allclose(still[:, 1], root[:, 1], rtol=0, atol=0)
    with pytest.raises(ValueError, match="do not fit"):
        world_root(np.zeros((2, 2)), np.zeros(2), np.zeros((2, 3)), stats, 60.0)
    with pytest.raises(ValueError, match="do not fit"):
        world_root(np.zeros((2, 2)), np.zeros(3), np.zeros((2, 12)), stats, 60.0)
    with pytest.raises(ValueError, match="do not fit"):  # an int array cannot be moved in place
        world_root(np.zeros((2, 2), dtype=np.int64), np.zeros(2), np.zeros((2, 12)), stats, 60.0)
