"""Algorithm 1 as a function: start states, control schedules and a length -> motion.

Frame 0 is the start state (a training frame or a latent point); step k makes frame k from frame
k - 1, under the control segment that covers frame k, or default control outside every segment.

How a trial target becomes control states depends on the recipe DYN was trained with:
- "paper": the window is phase-aligned when its segment starts (see :mod:`.phase`) and then
  advances one frame per step (open loop);
- "tracking": at every step the window ends at the target trial's row nearest to the character's
  current latent state (closed loop, the rule it was trained with; see dynamics/tracking.py).
A latent-point target is that point repeated n times; a speed target (``speed=1.4``) blends the
tracks of the two trials that bracket it, under a governor on the walked speed (see :mod:`.speed`).

Default control is the paper's (the character's own n latest states) unless ``default="hold"``:
then frames outside every segment keep following the last trial target before them, or the start
trial (or the last speed), so that "keep this gait" is guaranteed by the control rather than
learned. The per-step work is :class:`.driver.Driver`'s; this module turns schedules into commands.
"""

from __future__ import annotations

import math
from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
import torch
from numpy.typing import NDArray

from ..dynamics.latent import PoseDecoder
from ..dynamics.rollout import stability
from ..errors import MotionManifoldError
from ..mocap.motion import Motion
from .context import SynthesisContext
from .driver import Command, Driver, HeadingCommand, PointCommand, SpeedCommand, StopCommand, TrackCommand
from .heading import HeadingConfig
from .schedule import ControlSegment, Start, check_request
from .speed import SpeedConfig

Array = NDArray[np.float64]


DEFAULT_MODES = ("own", "hold")


@dataclass(frozen=True)
class SynthesisConfig:
    frames: int = 1000
    reset_every: int = 0  # see Controller
    off_manifold: float = 0.5  # GP variance above this fraction of the prior variance is off the manifold
    default: str = "own"  # default control: "own" latest states (the paper) or "hold" the last trial
    # beyond the paper: a character following a trial's track moves this fraction of the way from
    # DYN's prediction to the track's next state (the successor of the window's last row) before
    # its pose is decoded; 0 is DYN alone (benchmarks/bench_steering.py --track-gain)
    track_gain: float = 0.0
    speed: SpeedConfig = field(default_factory=SpeedConfig)  # how speed targets are governed
    heading: HeadingConfig = field(default_factory=HeadingConfig)  # how heading targets turn
    # beyond the paper: each new state whose GP variance is above this fraction of the prior
    # variance is moved back towards the nearest training latent until it is not (the least move
    # along that line; control/confidence.py); 0 is off, None the recipe's default (0.45 under the
    # tracking recipe, off under the paper's: confidence.TRACKING_CONFINE). Below off_manifold, it
    # keeps every frame on the manifold by construction: what it costs the gait is measured apart
    # (bench_speed.py --also confine=F, bench_steering.py --confine F)
    confine: float | None = None
    # beyond the paper: each part of the shown body (a joint's rotation, the root's tilt and
    # height) moves at most this multiple of the training frames' 99.9th-percentile change from
    # one frame to the next (control/gate.py); 0 is off, None the recipe's default (1 under the
    # tracking recipe, off under the paper's). The root's motion is not gated
    pose_gate: float | None = None
    # beyond the paper: no joint of the shown body moves further in a frame, relative to the
    # root, than this multiple of the training frames' largest move (their 99.9th percentile;
    # control/gate.py's JointGate); 0 is off, None the recipe's default (1 under the tracking
    # recipe, off under the paper's). After the pose gate; the root's motion is not gated
    joint_gate: float | None = None

    def __post_init__(self) -> None:
        if not 0.0 <= self.track_gain <= 1.0:
            raise MotionManifoldError(f"--track-gain must be in [0, 1], got {self.track_gain}")
        if self.frames < 2:
            raise MotionManifoldError(f"--frames must be >= 2, got {self.frames}")
        if self.default not in DEFAULT_MODES:
            raise MotionManifoldError(f"--default must be own or hold, got {self.default!r}")
        if not 0.0 < self.off_manifold <= 1.0:
            raise MotionManifoldError(f"off-manifold fraction must be in (0, 1], got {self.off_manifold}")
        if self.confine is not None and not 0.0 <= self.confine <= 1.0:
            raise MotionManifoldError(f"--confine must be in [0, 1] (0: off), got {self.confine}")
        if self.pose_gate is not None and not (math.isfinite(self.pose_gate) and self.pose_gate >= 0):
            raise MotionManifoldError(f"--pose-gate must be a number >= 0 (0: off), got {self.pose_gate}")
        if self.joint_gate is not None and not (math.isfinite(self.joint_gate) and self.joint_gate >= 0):
            raise MotionManifoldError(f"--joint-gate must be a number >= 0 (0: off), got {self.joint_gate}")


@dataclass(frozen=True, eq=False)
class Synthesis:
    """B syntheses of T frames: latents (B, T, d), standardized poses (B, T, D), GP variance
    (B, T), which frames left the manifold (B, T), and the control each frame was made under
    (B, T) ("" for default control)."""

    latents: Array
    poses: Array
    variance: Array
    off_manifold: NDArray[np.bool_]
    control: NDArray[np.str_]
    stable_frames: NDArray[np.int64]  # frames before the path froze or left the manifold
    # (B, T) which frames' states SynthesisConfig.confine moved back within its variance limit
    confined: NDArray[np.bool_]
    # (B, T) the commanded speed of each frame under a speed target (m/s), NaN elsewhere
    speed_command: Array | None = None
    # (B, T) the goal heading of each frame under a heading target (radians, + left), NaN elsewhere
    heading_command: Array | None = None
    # (B, T) which frames' shown poses a gate held back (SynthesisConfig.pose_gate, joint_gate)
    gated: NDArray[np.bool_] | None = None

    def __len__(self) -> int:
        return int(self.latents.shape[0])


def synthesize(
    ctx: SynthesisContext,
    starts: Sequence[Start],
    schedules: Sequence[Sequence[ControlSegment]],
    config: SynthesisConfig,
) -> Synthesis:
    """Algorithm 1 for B characters at once (one start and one schedule each)."""
    if len(starts) != len(schedules) or not starts:
        raise MotionManifoldError("synthesis needs one schedule per start, and at least one start")
    T, f = config.frames, ctx.latent.frames
    plans = [
        check_request(s, sch, T, ctx.track_names, ctx.latent.dim, f.names)
        for s, sch in zip(starts, schedules, strict=True)
    ]
    for plan in plans:
        for seg in plan:
            speed = seg.speed_target
            if speed is not None:
                for v in {speed.start, speed.end}:
                    ctx.speeds.check(v, f"--control {seg.spec}", config.speed.extrapolate)
    B = len(starts)
    driver = Driver(
        ctx,
        torch.stack([ctx.history(s) for s in starts]),
        config.reset_every,
        config.track_gain,
        config.speed,
        default=config.default,
        start_tracks=[None if s.trial is None else ctx.track_index(s.trial) for s in starts],
        heading=config.heading,
        confine=config.confine,
        pose_gate=config.pose_gate,
        joint_gate=config.joint_gate,
    )
    # the frames at which each character's command changes, and to what
    changes: dict[int, dict[int, Command]] = {}
    for b, plan in enumerate(plans):
        for k, cmd in _timeline(ctx, plan, T):
            changes.setdefault(k, {})[b] = cmd
    latents = [driver.controller.x.clone()]
    poses = [driver.controller.pose.clone()]
    control = np.full((B, T), "", dtype=object)
    labels = np.array([driver.label(b) for b in range(B)], dtype=object)
    commanded = np.full((B, T), np.nan)
    goals = np.full((B, T), np.nan)
    confined = np.zeros((B, T), dtype=bool)
    gated = np.zeros((B, T), dtype=bool)
    for k in range(1, T):
        for b, cmd in changes.get(k, {}).items():
            driver.command(b, cmd)
            labels[b] = driver.label(b)
        control[:, k] = labels
        commanded[:, k] = driver.commanded_speeds()
        goals[:, k] = driver.goal
        frame = driver.step()
        confined[:, k] = driver.confined
        gated[:, k] = driver.gated
        latents.append(frame.latent.clone())
        poses.append(frame.pose.clone())
    path = torch.stack(latents, dim=1).double()
    variance = path_variance(ctx.latent.decoder, path)
    x = path.cpu().numpy()
    y = torch.stack(poses, dim=1).double().cpu().numpy()
    if not (np.all(np.isfinite(x)) and np.all(np.isfinite(y))):
        raise MotionManifoldError("synthesis produced non-finite states (the network diverged)")
    # a decoder without confidence (PCA) has variance 0 everywhere: nothing is off the manifold
    limit = config.off_manifold * ctx.prior_variance if ctx.prior_variance > 0 else np.inf
    st = stability(path, variance, ctx.data_step, limit)
    return Synthesis(
        x,
        y,
        variance,
        variance > limit,
        control.astype(str),
        st.stable_frames,
        confined,
        commanded,
        goals,
        gated,
    )


def segment_command(ctx: SynthesisContext, seg: ControlSegment) -> Command:
    """What a control segment asks of the driver."""
    if seg.stopping:
        return StopCommand()
    if seg.heading is not None:
        return HeadingCommand(seg.heading, seg.target)
    if seg.speed is not None:
        return SpeedCommand(seg.speed, seg.target)
    if seg.trial is not None:
        return TrackCommand(ctx.track_index(seg.trial), seg.target)
    return PointCommand(seg.point or (), seg.target)


def _timeline(
    ctx: SynthesisContext, plan: Sequence[ControlSegment], frames: int
) -> list[tuple[int, Command]]:
    """(frame, command from that frame on) of one character's resolved plan; None (default control,
    which the driver resolves under "hold") on the frames outside every segment."""
    out: list[tuple[int, Command]] = []
    free = 1  # the first frame after the last segment (frame 0 is the start state)
    for seg in plan:
        if free < seg.start:
            out.append((free, None))
        out.append((seg.start, segment_command(ctx, seg)))
        free = seg.stop
    if free < frames:
        out.append((free, None))
    return out


# latent points per call of the decoder's variance: each holds a (points x N) float64 kernel and a
# solve of the same size, 2 x 20,000 x 2179 x 8 bytes = 0.7 GB on subject 07 (36 characters x 10,000
# frames at once took 23 GB and were killed for memory)
VARIANCE_CHUNK = 20_000


def path_variance(decoder: PoseDecoder, path: torch.Tensor) -> Array:
    """The GP variance (eq. 4) of every latent point of ``path`` (..., d), decoded in chunks."""
    flat = path.reshape(-1, path.shape[-1])
    with torch.inference_mode():
        parts = [
            decoder.decode_variance(flat[k : k + VARIANCE_CHUNK]).cpu()
            for k in range(0, len(flat), VARIANCE_CHUNK)
        ]
    out = torch.cat(parts) if parts else torch.zeros(0, dtype=torch.float64)
    return np.asarray(out.reshape(path.shape[:-1]).numpy(), dtype=np.float64)


def to_motion(ctx: SynthesisContext, synthesis: Synthesis, b: int = 0, name: str = "synthesis") -> Motion:
    """Character b's poses as a Motion on the source skeleton, its root integrated from the origin."""
    return ctx.latent.frames.decode(synthesis.poses[b], name=name)
