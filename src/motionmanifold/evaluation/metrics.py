"""Motion-quality measures beyond the paper, for syntheses and, as the reference, for the real trials.

- foot skating: of the frame pairs in which a foot (its lowest joint) is within 5 cm of the ground
  in both frames, the share in which it slides faster than 0.5 m/s horizontally;
- jerk: the mean norm of the third time derivative of the joint positions (m/s^3);
- NPSS (Gopalakrishnan et al. 2019): the power-spectrum similarity of two feature sequences, the
  earth mover's distance between their normalised spectra per feature, weighted by the reference's
  power (0 = identical spectra);
- speed tracking: the relative error of the forward speed reached after a transition against the
  target trial's mean speed.

There is no bone-length measure: every pose, real or synthesized, is decoded to joint rotations on
the trial's fixed skeleton, so its bone lengths are the skeleton's by construction (FK rounding,
1e-14) for every model, and a column that cannot differ between models tells nothing.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from ..features.contacts import foot_skating as foot_skating  # re-exported: defined beside the contacts
from ..mocap.motion import Motion

Array = NDArray[np.float64]


@dataclass(frozen=True)
class MotionQuality:
    foot_skating: float
    jerk: float

    def as_dict(self) -> dict[str, float]:
        return {"foot_skating": self.foot_skating, "jerk": self.jerk}


def mean_jerk(motion: Motion) -> float:
    pos = motion.joint_positions()
    if len(pos) < 4:
        return float("nan")
    jerk = np.diff(pos, n=3, axis=0) * motion.fps**3
    return float(np.linalg.norm(jerk, axis=-1).mean())


def pose_changes(motion: Motion) -> Array:
    """(N - 1,) each frame's largest move of any joint from the frame before, relative to the
    root (m): a pose that pops shows here, however smooth the root."""
    local = motion.joint_positions() - motion.root_positions[:, None, :]
    return np.asarray(np.linalg.norm(np.diff(local, axis=0), axis=-1).max(axis=1), dtype=np.float64)


def largest_pose_change(motion: Motion) -> float:
    """The largest of :func:`pose_changes` (0 for a single frame)."""
    return float(pose_changes(motion).max()) if motion.n_frames > 1 else 0.0


def motion_quality(motion: Motion) -> MotionQuality:
    return MotionQuality(foot_skating(motion), mean_jerk(motion))


def npss(reference: Array, candidate: Array) -> float:
    """NPSS between two (T, D) feature sequences of the same length (lower is more similar)."""
    if reference.shape != candidate.shape or reference.ndim != 2:
        raise ValueError(
            f"NPSS needs two (T, D) sequences of one shape, got {reference.shape}, {candidate.shape}"
        )
    p_ref = np.abs(np.fft.rfft(reference, axis=0)) ** 2
    p_can = np.abs(np.fft.rfft(candidate, axis=0)) ** 2
    tot_ref = p_ref.sum(axis=0)
    tot_can = p_can.sum(axis=0)
    live = (tot_ref > 1e-12) & (tot_can > 1e-12)
    if not live.any():
        return float("nan")
    c_ref = np.cumsum(p_ref[:, live] / tot_ref[live], axis=0)
    c_can = np.cumsum(p_can[:, live] / tot_can[live], axis=0)
    emd = np.abs(c_ref - c_can).sum(axis=0)
    w = tot_ref[live] / tot_ref[live].sum()
    return float((emd * w).sum())


def forward_speed(motion: Motion, last: int | None = None) -> float:
    """Mean forward speed (m/s) over the whole motion or its last ``last`` frames."""
    m = (
        motion
        if last is None or last >= motion.n_frames
        else motion.slice(motion.n_frames - last, motion.n_frames)
    )
    return m.mean_forward_speed()
