"""Per-trial summary: length, speed and gait, as ``motionmanifold summary`` prints it."""

from __future__ import annotations

from dataclasses import asdict, dataclass

from ..mocap.dataset import MocapDataset
from ..mocap.motion import Motion
from .contacts import ContactConfig, gait_stats


@dataclass(frozen=True)
class TrialSummary:
    name: str
    frames: int
    fps: float
    duration_s: float
    speed_m_s: float  # mean root velocity along the heading
    stride_length_m: float  # NaN when the trial holds no full stride
    stride_period_s: float
    strides: int

    def as_dict(self) -> dict[str, object]:
        return asdict(self)


def summarize_motion(motion: Motion, contacts: ContactConfig = ContactConfig()) -> TrialSummary:  # noqa: B008
    gait = gait_stats(motion.joint_positions(), motion.skeleton, motion.fps, contacts)
    return TrialSummary(
        name=motion.name,
        frames=motion.n_frames,
        fps=motion.fps,
        duration_s=motion.duration,
        speed_m_s=motion.mean_forward_speed(),
        stride_length_m=gait.stride_length,
        stride_period_s=gait.stride_period,
        strides=gait.n_strides,
    )


def summarize(dataset: MocapDataset, contacts: ContactConfig = ContactConfig()) -> list[TrialSummary]:  # noqa: B008
    return [summarize_motion(m, contacts) for m in dataset]
