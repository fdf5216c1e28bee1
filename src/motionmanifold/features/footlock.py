"""Foot locking: keep a foot that stands on the ground where it stands, by two-bone IK of its leg.

A synthesized pose comes through the GP mean, which averages neighbouring training poses: the
legs swing a little less or a little out of step with the root's motion, and a foot that should
stand slides (``features.contacts.foot_skating``; on CMU subject 16's d = 3 manifold the GP mean
of the training frames themselves slides 0.76 against 0.38 for the real frames
(``benchmarks/bench_latent_dim.py``), and nearly all of it is in the legs, not the root: on the
straight trials, the decoded legs on the real root slide 0.71, the real legs on the decoded root
0.40). Game engines and motion
synthesis papers clean this up after the fact; this module does it the same way, as an option on
the way out (``synthesize --foot-lock``), never inside the model: the latent path, the root
trajectory and every other joint stay as synthesized.

Per foot (its ankle and toe, ``contacts.CMU_FEET``), frame by frame:

1. Contact: the ankle (heel) or else the toe is within ``height`` of its stance level (the
   ``stance_quantile`` of its heights above the fitted ground plane, as in ``features.contacts``)
   and moves slower horizontally than ``speed`` or ``speed_ratio`` times the root's speed, whichever
   is more: a swing that brushes the ground moves about twice as fast as the body and is not
   locked. The ground and the stance levels come from the whole motion unless given
   (:class:`Ground`); given them, frame t depends on frames <= t only, so a live stream could
   run it too.
2. Lock: at the first contact frame the joint's ground position (x, z) is kept; while contact lasts
   the ankle's IK target is that point (for a toe lock: the point less the toe's current offset
   from the ankle), at the ankle's own height. A heel lock that turns into a toe lock (heel-off)
   starts the toe's point where the locked toe is, so the foot does not jump. A locked joint that
   stays within ``height`` but moves faster than a stance for up to ``hold`` seconds keeps its lock
   (a synthesized stance foot's speed spikes for one to three frames; let go there, it was locked
   again where it had slid to). A lock that the leg would have to stretch more than ``max_shift``
   to keep is let go.
3. Release: after a lock ends, the ankle's correction fades out linearly over ``blend`` seconds.
4. IK: the knee bends about its own flexion axis (``knee_axis``: a CMU knee has one degree of
   freedom) so the hip-ankle distance is the hip-target distance, then the leg swings about the
   hip onto the target; the foot keeps its world orientation, so the toe follows the ankle. A
   target further from the hip than the pose's ankle is eased towards the leg's full length
   (``eased_target``), never clamped straight. Only the hip's and the knee's local rotations and
   the foot's change. Bent in the pose's own bending plane, whose normal flips side as a leg
   passes straight, a locked knee bent backwards for a frame (subject 07's held speeds: a joint
   moving 0.16-0.38 m in a frame, against 0.08 unlocked); clamped at full reach and let in again,
   it snapped straight and back (subject 16's walk -> run, 0.19 m against 0.09).
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from ..errors import MotionManifoldError
from ..mocap.kinematics import forward_kinematics
from ..mocap.motion import Motion
from .contacts import CMU_FEET, ContactConfig, ground_plane, heights_above, horizontal_speed

Array = NDArray[np.float64]


@dataclass(frozen=True)
class FootLockConfig:
    height: float = 0.04  # m above the joint's stance level: in contact
    # a joint faster than this (m/s, horizontal) swings and is never locked: ``speed`` or, when
    # the root moves faster, ``speed_ratio`` times the root's speed (a standing foot is still, a
    # swinging one moves about twice as fast as the body, a sliding one in between)
    speed: float = 1.5
    speed_ratio: float = 1.5
    blend: float = 0.15  # s over which a released foot's correction fades out
    # s a locked joint may move faster than the swing speed while it stays within ``height``
    # before its lock is let go: a synthesized stance foot's speed spikes for 1-3 frames, and
    # letting go there re-locked it where it had slid to
    hold: float = 0.05
    # m the ankle may be moved from its pose; beyond it the lock is let go. A synthesized stance
    # foot slides 15-30 cm from where it touched down. Measured with the knee axis and the eased
    # target (subject 07's 38 held speeds within the real trials' most skating; 14 of them, the
    # largest joint move in a frame, real trials' most 0.080 m; subject 16's walk -> run, the 2 s
    # after, against the real runs' most 0.66): 0.25 m 34/38, 0.102 m, 0.69; 0.30 m 0.107 m,
    # 0.66; 0.35 m 35/38, 0.113 m, 0.64; 0.40 m 0.117 m, 0.64. A longer lock plants more of the
    # stance, and its release fades a larger correction out (over ``blend``)
    max_shift: float = 0.35
    # ease the leg's extension (see eased_target): a lock that pulls a leg straight and lets go
    # snapped its knee from 180 to 141 degrees in a frame (subject 16's walk -> run, the shin's
    # joint 0.19 m in a frame against 0.09 unlocked); False: the target as it is, clamped at reach
    ease: bool = True
    # bend each knee about its own flexion axis (knee_axis, two_bone_ik's ``flexion``), not in
    # the pose's bending plane, which flips as a leg passes straight; False: the plane
    knee_axis: bool = True
    stance_quantile: float = 0.1
    plane_band: float = 0.03  # m, as in ContactConfig

    def __post_init__(self) -> None:
        if not (
            self.height > 0
            and self.speed > 0
            and self.speed_ratio >= 0
            and self.blend >= 0
            and self.hold >= 0
            and self.max_shift > 0
        ):
            raise MotionManifoldError(f"foot lock thresholds must be positive, got {self}")


@dataclass(frozen=True)
class LegChain:
    """The joints of one leg: hip (orients the thigh), knee (orients the shin), ankle, toe."""

    hip: int
    knee: int
    ankle: int
    toe: int


def leg_chains(motion: Motion) -> list[LegChain]:
    """Each foot of CMU_FEET whose joints the skeleton has, with the knee and hip above its ankle."""
    sk = motion.skeleton
    out = []
    for ankle_name, toe_name in CMU_FEET.values():
        if ankle_name not in sk.names or toe_name not in sk.names:
            continue
        ankle, toe = sk.index(ankle_name), sk.index(toe_name)
        knee = int(sk.parents[ankle])
        hip = int(sk.parents[knee]) if knee > 0 else -1
        if hip <= 0:  # the leg needs two bones below a joint that is not the root
            continue
        out.append(LegChain(hip, knee, ankle, toe))
    return out


@dataclass(frozen=True)
class Ground:
    """The ground plane y = a x + b z + c, each foot joint's stance height above it (m), and each
    leg's knee flexion axis in the knee's frame (by the leg's ankle joint; see :func:`knee_axis`):
    what foot locking takes from the whole motion unless given, so that, given them, a frame
    depends on the frames before it only."""

    plane: tuple[float, float, float]
    levels: dict[int, float]
    knees: dict[int, Array] = field(default_factory=dict)

    @classmethod
    def of(
        cls,
        positions: Array,
        joints: list[int],
        fps: float,
        config: FootLockConfig,
        world: Array | None = None,
        chains: Sequence[LegChain] = (),
    ) -> Ground:
        """Fitted to world joint positions (N, J, 3), as features.contacts fits it; the knee axes
        of ``chains`` from the world rotations ``world`` (N, J, 3, 3) where given (a knee with
        none, or never bent, bends in the pose's plane)."""
        speed = horizontal_speed(positions, fps)
        plane = ground_plane(positions, joints, speed, ContactConfig().speed_threshold, config.plane_band)
        height = heights_above(positions, plane)
        knees = {}
        for c in chains:
            axis = None if world is None else knee_axis(positions, world, c)
            if axis is not None:
                knees[c.ankle] = axis
        return cls(
            plane, {j: float(np.quantile(height[:, j], config.stance_quantile)) for j in joints}, knees
        )


def _rotation(axis: Array, angle: float) -> Array:
    """Rotation matrix about a unit axis (Rodrigues)."""
    x, y, z = axis
    k = np.array([[0.0, -z, y], [z, 0.0, -x], [-y, x, 0.0]])
    return np.asarray(np.eye(3) + np.sin(angle) * k + (1.0 - np.cos(angle)) * (k @ k), dtype=np.float64)


def _unit(v: Array) -> Array | None:
    n = float(np.linalg.norm(v))
    return v / n if n > 1e-9 else None


def _angle(u: Array, v: Array) -> float:
    return float(np.arccos(np.clip(np.dot(u, v) / (np.linalg.norm(u) * np.linalg.norm(v)), -1.0, 1.0)))


def eased_target(hip: Array, ankle: Array, target: Array, length: float) -> Array:
    """The IK target for a leg of full ``length`` (thigh + shin) whose pose has its ankle at
    ``ankle``: ``target`` where it is no further from the hip than the pose's ankle; beyond, its
    distance eased from the pose's towards full length (never reached), with slope 1 where it
    starts, so that a small correction stays small. The knee's angle changes without bound per
    unit of reach near full extension: a target clamped at reach for some frames and then let in
    again turns the knee through tens of degrees in one frame; eased, it bends and unbends
    smoothly, and the foot falls a little short of a far lock instead (also of one a bent leg
    could reach: eased only within the last 6% or 10% of the leg's length instead, subject 07's
    locked walks were the same, subject 16's walk -> run skated 0.62 / 0.64 against 0.65 and
    moved a joint 0.157 / 0.144 m in a frame against 0.144)."""
    natural = float(np.linalg.norm(ankle - hip))
    offset = target - hip
    wanted = float(np.linalg.norm(offset))
    room = length - natural
    if wanted <= natural or room <= 1e-9 or wanted < 1e-12:
        return target
    reach = natural + room * (1.0 - math.exp(-(wanted - natural) / room))
    return np.asarray(hip + offset * (reach / wanted), dtype=np.float64)


def knee_axis(positions: Array, world: Array, chain: LegChain, straight: float = 160.0) -> Array | None:
    """The knee's flexion axis in its own frame (unit), from the frames (N of world joint positions
    (N, J, 3) and world rotations (N, J, 3, 3)) in which it bends more than to ``straight``
    degrees: the median of their bending planes' normals (hip - knee) x (ankle - knee), each in
    the knee's frame. A knee with one degree of freedom (CMU's) has one, the same to the digit in
    every frame of subjects 07 and 16; None where no frame bends the knee."""
    u = positions[:, chain.hip] - positions[:, chain.knee]
    v = positions[:, chain.ankle] - positions[:, chain.knee]
    n = np.cross(u, v)
    cos = (u * v).sum(axis=1) / (np.linalg.norm(u, axis=1) * np.linalg.norm(v, axis=1) + 1e-12)
    bent = np.degrees(np.arccos(np.clip(cos, -1.0, 1.0))) < straight
    if not bent.any():
        return None
    n = n[bent] / np.linalg.norm(n[bent], axis=1, keepdims=True)
    local = np.einsum("nji,nj->ni", world[bent, chain.knee], n)  # R^T n, in the knee's frame
    return _unit(np.median(local, axis=0))


def two_bone_ik(
    hip: Array,
    knee: Array,
    ankle: Array,
    target: Array,
    g_hip: Array,
    g_knee: Array,
    flexion: Array | None = None,
) -> tuple[Array, Array]:
    """New world rotations of the hip and knee joints that put the ankle on ``target`` (or as near
    as the two bones reach). The knee bends about ``flexion`` (its world flexion axis, unit, e.g.
    from :func:`knee_axis`), its angle measured about that axis, so that a knee nearly straight or
    a little overextended in the pose still bends the way a knee does; without it, in its current
    bending plane, whose normal flips side as the leg passes straight (a knee bent backwards: the
    shin's joint 0.2-0.4 m in one frame on subject 07's locked walks)."""
    a, b = float(np.linalg.norm(knee - hip)), float(np.linalg.norm(ankle - knee))
    reach = float(np.clip(np.linalg.norm(target - hip), abs(a - b) + 1e-6, (a + b) * (1 - 1e-6)))
    # 1. the knee: interior angle from the law of cosines
    want = float(np.arccos(np.clip((a * a + b * b - reach * reach) / (2 * a * b), -1.0, 1.0)))
    u, v = hip - knee, ankle - knee
    if flexion is not None:
        # the angle from the thigh to the shin about the axis, in [0, 2 pi): past pi overextended
        now = math.atan2(float(np.dot(np.cross(u, v), flexion)), float(np.dot(u, v))) % (2 * math.pi)
        normal: Array | None = flexion
        turn = want - now
    else:
        normal = _unit(np.cross(u, v))
        if normal is None:  # a straight leg has no bending plane: bend it the way the thigh faces
            normal = _unit(np.cross(knee - hip, g_hip @ np.array([1.0, 0.0, 0.0])))
        turn = want - _angle(u, v)
    r_knee = np.eye(3) if normal is None else _rotation(normal, turn)
    new_ankle = knee + r_knee @ (ankle - knee)
    g_knee = r_knee @ g_knee
    # 2. the whole leg about the hip, onto the target
    u, v = new_ankle - hip, target - hip
    axis = _unit(np.cross(u, v))
    r_hip = np.eye(3) if axis is None else _rotation(axis, _angle(u, v))
    return r_hip @ g_hip, r_hip @ g_knee


def foot_lock(
    motion: Motion, config: FootLockConfig = FootLockConfig(), ground: Ground | None = None
) -> Motion:
    """The motion with its standing feet locked (see the module docstring); same root, same
    skeleton, same frames. ``ground``: the floor, the stance levels and the knee axes (default:
    fitted to this motion; a knee the ground has no axis for bends in the pose's own plane, as
    with ``knee_axis=False``: give ``Ground.of`` the world rotations and the legs)."""
    chains = leg_chains(motion)
    if not chains or motion.n_frames < 2:
        return motion
    sk = motion.skeleton
    pos, world = forward_kinematics(sk.parents, sk.offsets, motion.rotations, motion.root_positions)
    feet = sorted({j for c in chains for j in (c.ankle, c.toe)})
    if ground is None:
        ground = Ground.of(pos, feet, motion.fps, config, world if config.knee_axis else None, chains)
    height = heights_above(pos, ground.plane)
    level = ground.levels
    vel = horizontal_speed(pos, motion.fps)
    swing = np.maximum(config.speed, config.speed_ratio * horizontal_speed(motion.root_positions, motion.fps))
    fade = max(1, round(config.blend * motion.fps))
    hold = round(config.hold * motion.fps)
    rotations = motion.rotations.copy()
    # each leg's full length, thigh + shin (by its ankle), what eased_target eases towards
    lengths = {
        c.ankle: float(np.linalg.norm(sk.offsets[c.knee]) + np.linalg.norm(sk.offsets[c.ankle]))
        for c in chains
    }
    # each knee's flexion axis in its frame (config.knee_axis), None: bend in the pose's plane
    axes = {c.ankle: ground.knees.get(c.ankle) if config.knee_axis else None for c in chains}
    for c in chains:
        lock: Array | None = None  # the locked joint's ground point (x, z)
        on_toe = False
        shift = np.zeros(3)  # the ankle's correction at the last locked frame
        since = fade  # frames since the last lock ended
        fast = 0  # frames the locked joint has been low but faster than a stance
        for t in range(motion.n_frames):
            heel_low = height[t, c.ankle] - level[c.ankle] < config.height
            toe_low = height[t, c.toe] - level[c.toe] < config.height
            heel = heel_low and vel[t, c.ankle] < swing[t]
            toe = toe_low and vel[t, c.toe] < swing[t]
            if heel or toe:
                fast = 0
            elif lock is not None and (toe_low if on_toe else heel_low) and fast < hold:
                # a brief spike of speed in a stance: the lock holds, on the joint it holds
                fast += 1
                heel, toe = not on_toe, on_toe
            ankle, toe_pos = pos[t, c.ankle], pos[t, c.toe]
            # what the ankle is moved by now, unless a lock says otherwise: fading after a release
            residual = shift * max(0.0, 1.0 - since / fade) if lock is None else shift
            target = ankle + residual
            if heel or toe:
                if lock is None or on_toe != (not heel):
                    # a new lock (or heel-off / toe-down): where the corrected joint is now, so
                    # the foot does not jump
                    lock, on_toe = ((ankle if heel else toe_pos) + residual)[[0, 2]].copy(), not heel
                point = lock - (toe_pos - ankle)[[0, 2]] if on_toe else lock
                locked = np.array([point[0], ankle[1], point[1]])
                if np.linalg.norm(locked - ankle) <= config.max_shift:
                    target, shift, since = locked, locked - ankle, 0
                else:  # the leg cannot keep it: let go, and fade out from the last correction
                    lock = None
            elif lock is not None:
                lock = None
            if lock is None:
                since += 1
            if np.linalg.norm(target - ankle) < 1e-9:
                continue
            if config.ease:
                target = eased_target(pos[t, c.hip], ankle, target, lengths[c.ankle])
            parent = world[t, sk.parents[c.hip]]
            axis = axes[c.ankle]
            g_hip, g_knee = two_bone_ik(
                pos[t, c.hip],
                pos[t, c.knee],
                ankle,
                target,
                world[t, c.hip],
                world[t, c.knee],
                None if axis is None else world[t, c.knee] @ axis,
            )
            rotations[t, c.hip] = parent.T @ g_hip
            rotations[t, c.knee] = g_hip.T @ g_knee
            rotations[t, c.ankle] = g_knee.T @ world[t, c.ankle]  # the foot keeps its orientation
    return Motion(
        skeleton=sk,
        rotations=rotations,
        root_positions=motion.root_positions,
        fps=motion.fps,
        name=motion.name,
    )
