from __future__ import annotations

from dataclasses import replace

import numpy as np
import pytest

from motionmanifold.errors import MotionManifoldError
from motionmanifold.evaluation.metrics import largest_pose_change
from motionmanifold.features.contacts import foot_skating
from motionmanifold.features.footlock import (
    FootLockConfig,
    Ground,
    eased_target,
    foot_lock,
    knee_axis,
    leg_chains,
    two_bone_ik,
)
from motionmanifold.mocap.dataset import MocapDataset
from motionmanifold.mocap.kinematics import forward_kinematics
from motionmanifold.mocap.motion import Motion
from motionmanifold.mocap.skeleton import Skeleton


def _rotation(rng: np.random.Generator) -> np.ndarray:
    q, r = np.linalg.qr(rng.normal(size=(3, 3)))
    q = q * np.sign(np.diag(r))
    return q if np.linalg.det(q) > 0 else -q


@pytest.mark.parametrize("seed", range(5))
def test_two_bone_ik_puts_the_ankle_on_a_reachable_target(seed: int) -> None:
    rng = np.random.default_rng(seed)
    thigh, shin = np.array([0.0, -0.4, 0.0]), np.array([0.0, -0.42, 0.0])
    g_hip, g_knee = _rotation(rng), _rotation(rng)
    hip = rng.normal(size=3)
    knee = hip + g_hip @ thigh
    ankle = knee + g_knee @ shin
    # a target 0.3-0.75 m from the hip: inside what 0.40 + 0.42 m of leg reach
    direction = rng.normal(size=3)
    target = hip + direction / np.linalg.norm(direction) * rng.uniform(0.3, 0.75)
    h2, k2 = two_bone_ik(hip, knee, ankle, target, g_hip, g_knee)
    new_knee = hip + h2 @ thigh
    new_ankle = new_knee + k2 @ shin
    np.testing.assert_allclose(new_ankle, target, atol=1e-9)
    for g in (h2, k2):  # still rotations: the bones keep their lengths
        np.testing.assert_allclose(g @ g.T, np.eye(3), atol=1e-12)
        assert np.linalg.det(g) == pytest.approx(1.0)


def test_two_bone_ik_stretches_toward_a_target_out_of_reach() -> None:
    hip, g = np.zeros(3), np.eye(3)
    knee = np.array([0.0, -0.4, 0.05])
    ankle = np.array([0.0, -0.8, 0.0])
    g_hip = _look(knee - hip)
    g_knee = _look(ankle - knee)
    target = np.array([0.0, -2.0, 1.0])
    h2, k2 = two_bone_ik(hip, knee, ankle, target, g_hip @ g, g_knee @ g)
    a = np.linalg.norm(knee - hip)
    new_knee = hip + h2 @ np.array([0.0, -a, 0.0])
    new_ankle = new_knee + k2 @ np.array([0.0, -np.linalg.norm(ankle - knee), 0.0])
    direction = (target - hip) / np.linalg.norm(target - hip)
    reach = np.linalg.norm(new_ankle - hip)
    np.testing.assert_allclose((new_ankle - hip) / reach, direction, atol=1e-6)
    assert reach == pytest.approx(np.linalg.norm(knee - hip) + np.linalg.norm(ankle - knee), rel=1e-5)


def _look(v: np.ndarray) -> np.ndarray:
    """A rotation taking -y onto the direction of v."""
    y = -v / np.linalg.norm(v)
    x = np.cross(y, [0.0, 0.0, 1.0])
    x /= np.linalg.norm(x)
    z = np.cross(x, y)
    return np.stack([x, y, z], axis=1)


def _wobbled(m: Motion, amplitude: float = 0.04, hz: float = 2.5) -> Motion:
    """The trial with its root shaken back and forth: the standing feet slide."""
    t = np.arange(m.n_frames) / m.fps
    root = m.root_positions.copy()
    root[:, 2] += amplitude * np.sin(2 * np.pi * hz * t)
    return replace(m, root_positions=root)


def test_foot_lock_plants_feet_that_a_shaken_root_makes_slide(dataset60: MocapDataset) -> None:
    real = dataset60["07_01"]
    slid = _wobbled(real)
    before, real_skating = foot_skating(slid), foot_skating(real)
    assert before > real_skating + 0.15  # the wobble makes the feet slide
    locked = foot_lock(slid)
    after = foot_skating(locked)
    assert after < before - 0.15
    # only the legs move: root, upper body and skeleton stay as they were
    np.testing.assert_array_equal(locked.root_positions, slid.root_positions)
    legs = {j for c in leg_chains(slid) for j in (c.hip, c.knee, c.ankle)}
    others = [j for j in range(slid.skeleton.n_joints) if j not in legs]
    np.testing.assert_array_equal(locked.rotations[:, others], slid.rotations[:, others])
    pos = locked.joint_positions()
    head = slid.skeleton.index("head")
    np.testing.assert_allclose(pos[:, head], slid.joint_positions()[:, head], atol=1e-12)
    # the feet moved by IK stay within reach of where the pose had them
    ankles = [c.ankle for c in leg_chains(slid)]
    moved = np.linalg.norm(pos[:, ankles] - slid.joint_positions()[:, ankles], axis=-1)
    assert moved.max() <= FootLockConfig().max_shift + 1e-9
    assert np.isfinite(locked.rotations).all()


def test_foot_lock_leaves_real_walking_nearly_as_it_is(dataset60: MocapDataset) -> None:
    real = dataset60["07_04"]
    locked = foot_lock(real)
    assert foot_skating(locked) <= foot_skating(real) + 1e-9
    moved = np.linalg.norm(locked.joint_positions() - real.joint_positions(), axis=-1)
    assert np.median(moved) < 0.005  # m: most frames are untouched or barely touched


def test_foot_lock_is_causal_given_the_ground(dataset60: MocapDataset) -> None:
    m = _wobbled(dataset60["07_01"])
    cfg = FootLockConfig()
    feet = sorted({j for c in leg_chains(m) for j in (c.ankle, c.toe)})
    pos, world = forward_kinematics(m.skeleton.parents, m.skeleton.offsets, m.rotations, m.root_positions)
    ground = Ground.of(pos, feet, m.fps, cfg, world, leg_chains(m))
    assert len(ground.knees) == 2  # both knees bend about their axes, taken from the whole motion
    whole = foot_lock(m, cfg, ground)
    k = m.n_frames // 2
    part = foot_lock(m.slice(0, k), cfg, ground)
    np.testing.assert_allclose(part.rotations, whole.rotations[:k], atol=1e-12)


def test_foot_lock_needs_legs_and_checks_its_thresholds() -> None:
    sk = Skeleton(
        names=("root", "a", "b"),
        parents=(-1, 0, 1),
        offsets=np.array([[0.0, 0.0, 0.0], [0.0, -0.5, 0.0], [0.0, -0.5, 0.0]]),
    )
    n = 5
    m = Motion(
        skeleton=sk,
        rotations=np.broadcast_to(np.eye(3), (n, 3, 3, 3)).copy(),
        root_positions=np.zeros((n, 3)),
        fps=60.0,
    )
    assert foot_lock(m) is m  # no CMU feet: nothing to lock
    with pytest.raises(MotionManifoldError, match="thresholds"):
        FootLockConfig(height=0.0)


def test_a_lock_holds_through_a_brief_spike_of_speed(dataset60: MocapDataset) -> None:
    """A standing foot whose pose jumps once (its leg swings 0.1 rad about the hip in one frame,
    some 8 cm at the ankle, about 5 m/s) stays where it stood; let go at the spike (hold = 0), it is
    locked again where the jump put it."""
    real = dataset60["07_01"]
    chain = leg_chains(real)[0]
    pos = real.joint_positions()
    height = pos[:, chain.ankle, 1] - np.quantile(pos[:, chain.ankle, 1], 0.1)
    speed = np.linalg.norm(np.diff(pos[:, chain.ankle, ::2], axis=0), axis=-1) * real.fps
    # the middle of the first stance of 24 frames or more: the heel down and still
    still = np.r_[(height[1:] < 0.02) & (speed < 0.3), False]
    runs = np.flatnonzero(np.diff(np.r_[0, still.astype(int)]) == 1)
    start = next(int(s) for s in runs if still[s : s + 24].all())
    k = start + 12
    _, world = forward_kinematics(
        real.skeleton.parents, real.skeleton.offsets, real.rotations, real.root_positions
    )
    parent = world[k:, real.skeleton.parents[chain.hip]]
    swing = np.array([[1.0, 0.0, 0.0], [0.0, np.cos(0.1), -np.sin(0.1)], [0.0, np.sin(0.1), np.cos(0.1)]])
    rotations = real.rotations.copy()  # from frame k on, the thigh turned about the world's x axis
    rotations[k:, chain.hip] = np.swapaxes(parent, 1, 2) @ swing @ parent @ real.rotations[k:, chain.hip]
    jumped = replace(real, rotations=rotations)
    moved = jumped.joint_positions()[k, chain.ankle, ::2] - pos[k, chain.ankle, ::2]
    assert 0.06 < np.linalg.norm(moved) < 0.1

    def drift(cfg: FootLockConfig) -> float:
        p = foot_lock(jumped, cfg).joint_positions()[:, chain.ankle, ::2]
        return float(np.linalg.norm(p[k + 6] - p[k - 1]))

    assert drift(FootLockConfig()) < 0.01  # m: held where it stood
    assert drift(FootLockConfig(hold=0.0)) > 0.05  # re-locked where the jump put it
    with pytest.raises(MotionManifoldError, match="thresholds"):
        FootLockConfig(hold=-0.1)


def _paced(m: Motion, k: float) -> Motion:
    """The trial with its root's horizontal path scaled by ``k`` about its start: its feet, locked,
    pull the legs longer (k > 1) or bend them more (k < 1) than the pose has them."""
    root = m.root_positions.copy()
    root[:, [0, 2]] = root[0, [0, 2]] + k * (root[:, [0, 2]] - root[0, [0, 2]])
    return replace(m, root_positions=root)


def test_the_knee_axis_is_the_one_the_data_bends_about(dataset60: MocapDataset) -> None:
    real = dataset60["07_04"]
    pos, world = forward_kinematics(
        real.skeleton.parents, real.skeleton.offsets, real.rotations, real.root_positions
    )
    for c in leg_chains(real):
        axis = knee_axis(pos, world, c)
        assert axis is not None and np.linalg.norm(axis) == pytest.approx(1.0)
        n = np.cross(pos[:, c.hip] - pos[:, c.knee], pos[:, c.ankle] - pos[:, c.knee])
        bent = np.linalg.norm(n, axis=1) > 0.05  # m^2: clearly bent
        along = np.einsum("nij,j->ni", world[bent, c.knee], axis)
        cos = (along * n[bent]).sum(axis=1) / np.linalg.norm(n[bent], axis=1)
        assert cos.min() > 0.999  # one degree of freedom: every bent frame about the same axis
    straight = replace(real, rotations=np.broadcast_to(np.eye(3), real.rotations.shape).copy())
    p, w = forward_kinematics(
        straight.skeleton.parents, straight.skeleton.offsets, straight.rotations, straight.root_positions
    )
    assert knee_axis(p, w, leg_chains(straight)[0]) is None  # never bent: no axis to find


def test_two_bone_ik_bends_an_overextended_knee_forward_about_its_axis() -> None:
    """A leg overextended by 5 degrees (its knee bent the wrong way) and a target nearer the hip:
    in the pose's bending plane the knee folds further the wrong way; about its flexion axis it
    bends as a knee does, and the ankle still lands on the target."""
    # bends in the y-z plane about -x: the knee ahead (+z) of the hip-ankle line, the foot behind
    hip, axis = np.zeros(3), np.array([-1.0, 0.0, 0.0])
    thigh, shin = 0.4, 0.42
    knee = hip + thigh * np.array([0.0, -1.0, 0.0])
    back = np.radians(5.0)  # the shin 5 degrees past straight, its foot ahead (+z)
    ankle = knee + shin * np.array([0.0, -np.cos(back), np.sin(back)])
    g_hip = _look(knee - hip)
    g_knee = _look(ankle - knee)
    target = hip + np.array([0.0, -0.7, 0.0])

    def placed(flexion: np.ndarray | None) -> tuple[np.ndarray, np.ndarray]:
        h2, k2 = two_bone_ik(hip, knee, ankle, target, g_hip, g_knee, flexion)
        new_knee = hip + h2 @ np.array([0.0, -thigh, 0.0])
        return new_knee, new_knee + k2 @ np.array([0.0, -shin, 0.0])

    for flexion, forward in ((axis, True), (None, False)):
        new_knee, new_ankle = placed(flexion)
        np.testing.assert_allclose(new_ankle, target, atol=1e-9)
        # a knee bent as a knee bends lies ahead of the hip-ankle line (+z)
        assert (new_knee[2] > 0.05) == forward, flexion


def test_the_eased_target_is_the_target_within_the_pose_and_short_of_full_length_beyond() -> None:
    hip, ankle, length = np.zeros(3), np.array([0.0, -0.8, 0.0]), 0.82
    near = np.array([0.0, -0.5, 0.2])  # nearer the hip than the pose's ankle: as it is
    np.testing.assert_array_equal(eased_target(hip, ankle, near, length), near)
    reach = [
        np.linalg.norm(eased_target(hip, ankle, np.array([0.0, -d, 0.0]), length))
        for d in np.linspace(0.8, 2, 50)
    ]
    assert np.all(np.diff(reach) >= -1e-12) and reach[1] > reach[0] and max(reach) <= length + 1e-12
    assert reach[3] < length - 1e-4  # 0.87 m wanted: the leg is still short of straight
    # slope 1 where it starts: a small correction stays what it was
    assert eased_target(hip, ankle, np.array([0.0, -0.801, 0.0]), length)[1] == pytest.approx(
        -0.801, abs=3e-5
    )
    direction = np.array([0.0, -3.0, 1.0]) / np.sqrt(10.0)
    out = eased_target(hip, ankle, 2.0 * direction, length)
    np.testing.assert_allclose(out / np.linalg.norm(out), direction)  # along the target's direction


def test_locked_legs_neither_snap_nor_bend_backwards(dataset60: MocapDataset) -> None:
    """A walk whose root is slowed (feet locked behind the body: knees bend more) or hurried
    (legs pulled long): in the pose's bending plane the slowed walk's knees flipped, 0.21 m in a
    frame; clamped at full reach the hurried walk's knees snapped, 0.13 m. With the knee's axis and
    the eased target, the largest move in a frame stays near the unlocked walk's, and the feet
    are as planted."""
    real = dataset60["07_04"]
    for k, old in ((0.7, FootLockConfig(knee_axis=False)), (1.3, FootLockConfig(ease=False))):
        m = _paced(real, k)
        now, before = foot_lock(m), foot_lock(m, old)
        assert largest_pose_change(now) < largest_pose_change(m) + 0.04, k
        assert largest_pose_change(before) > largest_pose_change(now) + 0.04, k  # the old way popped
        assert foot_skating(now) <= foot_skating(before) + 0.02, k
