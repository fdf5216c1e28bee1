"""Foot contacts and the gait measures derived from them (stride length and period).

The rule, per foot (its joints, by default ankle and ball of the foot):

1. Ground: the floor of CMU captures is tilted (about 2 cm per metre), so a plane
   y = a x + b z + c is fitted, robustly, to every foot joint's position in its slow frames and
   refitted to the points within ``plane_band`` of it; heights are measured from that plane.
2. Each joint's own stance level is the ``stance_quantile`` of its heights (an ankle stands ~7 cm
   above the ground, a toe ~2 cm).
3. A foot is in contact when any of its joints is within ``height_threshold`` of its stance level
   while moving slower than ``speed_threshold`` horizontally.
4. Runs of contact shorter than ``min_duration`` are dropped, and gaps shorter than it are filled.

A stride is the interval between two successive touch-downs of the same foot: its period is the
time between them, its length the ground distance between the two footholds (the foot's mean
position over each contact).
"""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from ..mocap.motion import Motion
from ..mocap.skeleton import Skeleton

Array = NDArray[np.float64]

CMU_FEET = {"left": ("lfoot", "ltoes"), "right": ("rfoot", "rtoes")}


@dataclass(frozen=True)
class ContactConfig:
    height_threshold: float = 0.03  # m above the joint's own stance level
    speed_threshold: float = 0.5  # m/s, horizontal
    min_duration: float = 0.05  # s
    stance_quantile: float = 0.1
    plane_band: float = 0.03  # m
    feet: Mapping[str, tuple[str, ...]] = field(default_factory=lambda: dict(CMU_FEET))


@dataclass(frozen=True, eq=False)
class FootContacts:
    contacts: dict[str, NDArray[np.bool_]]  # foot -> (N,) contact flags
    heights: dict[str, Array]  # foot -> (N,) lowest joint height above the ground plane
    plane: tuple[float, float, float]  # a, b, c of y = a x + b z + c


@dataclass(frozen=True)
class GaitStats:
    stride_length: float  # m, NaN when no full stride was seen
    stride_period: float  # s
    n_strides: int
    duty_factor: float  # fraction of frames in contact, mean over feet


def fit_ground_plane(points: Array, band: float) -> tuple[float, float, float]:
    """Plane y = a x + b z + c through the lower envelope of ``points`` (M, 3)."""
    A = np.column_stack([points[:, 0], points[:, 2], np.ones(len(points))])
    y = points[:, 1]
    keep = np.ones(len(points), dtype=bool)
    coef: Array = np.zeros(3)
    for _ in range(4):
        coef = np.asarray(np.linalg.lstsq(A[keep], y[keep], rcond=None)[0], dtype=np.float64)
        resid = y - A @ coef
        # the lowest points of each joint stand on the floor; keep the ones near the lower envelope
        floor = np.quantile(resid, 0.05)
        keep = resid < floor + band
        if keep.sum() < 3:
            break
    return float(coef[0]), float(coef[1]), float(coef[2])


def _clean_runs(flags: NDArray[np.bool_], min_len: int) -> NDArray[np.bool_]:
    out = flags.copy()
    for value in (False, True):  # fill short gaps, then drop short contacts
        runs = _runs(out == value)
        for s, e in runs:
            if e - s < min_len and s > 0 and e < len(out):
                out[s:e] = not value
    return out


def _runs(flags: NDArray[np.bool_]) -> list[tuple[int, int]]:
    d = np.diff(np.concatenate([[0], flags.astype(np.int8), [0]]))
    return list(zip(np.flatnonzero(d == 1).tolist(), np.flatnonzero(d == -1).tolist(), strict=True))


def horizontal_speed(positions: Array, fps: float) -> Array:
    """Per frame, each joint's horizontal speed (m/s) from the frame before (frame 0: frame 1's),
    from positions (N, ..., 3)."""
    vel = np.zeros(positions.shape[:-1])
    if len(positions) > 1:
        vel[1:] = np.linalg.norm(np.diff(positions[..., [0, 2]], axis=0), axis=-1) * fps
        vel[0] = vel[1]
    return vel


def ground_plane(
    positions: Array, joints: list[int], speed: Array, slow: float, band: float
) -> tuple[float, float, float]:
    """The ground (rule 1) under the ``joints`` of positions (N, J, 3): fitted to their positions
    in the frames where they move slower than ``slow`` (``speed`` (N, J), m/s), or to all of them
    when fewer than three are that slow."""
    pts = positions[:, joints][speed[:, joints] < slow]
    if len(pts) < 3:
        pts = positions[:, joints].reshape(-1, 3)
    return fit_ground_plane(pts, band)


def heights_above(positions: Array, plane: tuple[float, float, float]) -> Array:
    """Heights (N, J) of positions (N, J, 3) above the plane y = a x + b z + c."""
    a, b, c = plane
    return np.asarray(positions[..., 1] - (a * positions[..., 0] + b * positions[..., 2] + c))


def foot_contacts(
    positions: Array,
    skeleton: Skeleton,
    fps: float,
    config: ContactConfig = ContactConfig(),
) -> FootContacts:
    """Contacts of each foot from world joint positions (N, J, 3)."""
    feet = {foot: [skeleton.index(n) for n in names] for foot, names in config.feet.items()}
    joints = sorted({j for js in feet.values() for j in js})
    vel = horizontal_speed(positions, fps)
    a, b, c = ground_plane(positions, joints, vel, config.speed_threshold, config.plane_band)
    height = heights_above(positions, (a, b, c))
    min_len = max(1, round(config.min_duration * fps))
    contacts: dict[str, NDArray[np.bool_]] = {}
    heights: dict[str, Array] = {}
    for foot, js in feet.items():
        level = np.quantile(height[:, js], config.stance_quantile, axis=0)
        low = (height[:, js] - level) < config.height_threshold
        still = vel[:, js] < config.speed_threshold
        contacts[foot] = _clean_runs(np.any(low & still, axis=1), min_len)
        heights[foot] = height[:, js].min(axis=1)
    return FootContacts(contacts=contacts, heights=heights, plane=(a, b, c))


def gait_stats(
    positions: Array,
    skeleton: Skeleton,
    fps: float,
    config: ContactConfig = ContactConfig(),
) -> GaitStats:
    fc = foot_contacts(positions, skeleton, fps, config)
    lengths: list[float] = []
    periods: list[float] = []
    for foot, flags in fc.contacts.items():
        js = [skeleton.index(n) for n in config.feet[foot]]
        runs = _runs(flags)
        # a contact cut by the clip's first frame has no true touch-down
        runs = [r for r in runs if r[0] > 0]
        holds = [positions[s:e, js][:, :, [0, 2]].reshape(-1, 2).mean(axis=0) for s, e in runs]
        for k in range(1, len(runs)):
            periods.append((runs[k][0] - runs[k - 1][0]) / fps)
            lengths.append(float(np.linalg.norm(holds[k] - holds[k - 1])))
    duty = float(np.mean([f.mean() for f in fc.contacts.values()])) if fc.contacts else float("nan")
    if not periods:
        return GaitStats(float("nan"), float("nan"), 0, duty)
    return GaitStats(float(np.mean(lengths)), float(np.mean(periods)), len(periods), duty)


def foot_skating(motion: Motion, height: float = 0.05, speed: float = 0.5) -> float:
    """Of the frame pairs in which a foot (its lowest joint) is within ``height`` of the ground in
    both frames, the share in which it slides faster than ``speed`` m/s horizontally (all of its
    joints do)."""
    pos = motion.joint_positions()
    fc = foot_contacts(pos, motion.skeleton, motion.fps)
    low_pairs = 0
    sliding = 0
    for foot, names in CMU_FEET.items():
        if foot not in fc.heights:
            continue
        joints = [motion.skeleton.index(n) for n in names]
        low = fc.heights[foot] < height
        both = low[1:] & low[:-1]
        v = np.linalg.norm(np.diff(pos[:, joints][:, :, [0, 2]], axis=0), axis=-1).min(axis=1) * motion.fps
        low_pairs += int(both.sum())
        sliding += int((both & (v > speed)).sum())
    return sliding / low_pairs if low_pairs else float("nan")
