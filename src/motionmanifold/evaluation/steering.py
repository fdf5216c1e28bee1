"""Does control steer? Measures of the gait a synthesis keeps or reaches, against the real trials.

- own gait: default control (or ``default="hold"``) from every trial at several phases for a long
  synthesis; the forward speed of the last 10 s against the start trial's, as a regression slope
  and per trial, and the stride length and cadence;
- held target control: every ordered pair (p, q) of trials, a random phase of p, control by q held
  from a frame on; the settling time (the first frame from which the 1-s speed stays within 10% of
  q's to the end), and stride and cadence after settling;
- released control: hold q, then release to default control: does the speed stay at q's?
- a real gait, not a shuffle: stride length and cadence (from the period of the legs' swing, see
  :func:`stride_period`) against the relation the real trials show
  at the same speed (a straight line fitted to the 12 trials), foot skating against the real
  trials' own, and the largest frame-to-frame pose change against the real trials' largest.

Speeds are the horizontal root displacement over a trailing window (1 s: a stride at these speeds
takes 0.9-1.5 s, so the window averages over the within-stride oscillation).
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from ..control.context import SynthesisContext
from ..control.schedule import ControlSegment, Start
from ..control.speed import SpeedConfig
from ..control.synthesis import SynthesisConfig, synthesize
from ..features.frames import PoseFrames
from ..mocap.kinematics import windowed_speed
from ..mocap.motion import Motion
from .experiments import TrialLabeller
from .metrics import foot_skating, largest_pose_change

Array = NDArray[np.float64]


def window_speed(motion: Motion, window: int) -> Array:
    """Per frame, the horizontal root speed over the trailing ``window`` frames (m/s); the first
    ``window`` frames use what they have (NaN for frame 0)."""
    return windowed_speed(motion.root_positions, motion.fps, window, centred=False)


def settling_frame(speed: Array, target: float, tolerance: float, start: int, stop: int) -> int | None:
    """Frames after ``start`` until the speed enters ``tolerance`` (relative) of ``target`` and stays
    there up to ``stop``; None if it never does."""
    ok = np.abs(speed[start:stop] - target) <= tolerance * target
    if not ok[-1]:
        return None
    bad = np.flatnonzero(~ok)
    return 0 if bad.size == 0 else int(bad[-1] + 1)


@dataclass(frozen=True)
class GaitRelation:
    """Stride length (m) and cadence (steps/min) as straight lines in the speed (m/s), fitted by
    least squares on the real trials (speed = stride x cadence / 120 ties the two)."""

    stride: tuple[float, float]  # intercept, slope
    cadence: tuple[float, float]

    @classmethod
    def fit(
        cls, speeds: Sequence[float], strides: Sequence[float], cadences: Sequence[float]
    ) -> GaitRelation:
        v = np.asarray(speeds, dtype=np.float64)
        s = np.polyfit(v, np.asarray(strides, dtype=np.float64), 1)
        c = np.polyfit(v, np.asarray(cadences, dtype=np.float64), 1)
        return cls((float(s[1]), float(s[0])), (float(c[1]), float(c[0])))

    def expected(self, speed: float) -> tuple[float, float]:
        return self.stride[0] + self.stride[1] * speed, self.cadence[0] + self.cadence[1] * speed


def stride_period(motion: Motion, shortest: float = 0.6, longest: float = 2.0) -> float:
    """The stride period (s): the shortest lag, between ``shortest`` and ``longest`` seconds, whose
    autocorrelation peak is within 80% of the highest, of the feet's fore-aft separation (left foot
    minus right foot along the heading), which swings through one cycle per stride.

    Why not the foot contacts (features.contacts.gait_stats): a contact split by a 2-3 cm flicker
    of the foot's height adds a touch-down, and a stride of half the length: the real 07_04
    decoded through the GP (0.14 cm mean error) measures cadence 110 against 82 from its own poses.
    The separation signal is smooth, and its period does not depend on thresholds."""
    sk = motion.skeleton
    pos = motion.joint_positions()
    sep = pos[:, sk.index("lfoot"), :] - pos[:, sk.index("rfoot"), :]
    h = motion.headings()
    signal = sep[:, 0] * np.sin(h) + sep[:, 2] * np.cos(h)
    signal = signal - signal.mean()
    lo, hi = round(shortest * motion.fps), min(round(longest * motion.fps), len(signal) - 2)
    if hi <= lo or not np.any(signal):
        return float("nan")
    n = len(signal)
    ac = (
        np.array([np.dot(signal[: n - k], signal[k:]) / (n - k) for k in range(hi + 2)])
        / np.dot(signal, signal)
        * n
    )
    lags = np.arange(lo, hi + 1)
    peaks = [k for k in lags if ac[k] >= ac[k - 1] and ac[k] >= ac[k + 1]]
    if not peaks:
        return float("nan")
    top = max(ac[k] for k in peaks)
    if top < 0.2:  # no periodic swing of the legs: not a gait
        return float("nan")
    # the shortest lag that is nearly as periodic as the best: a motion with period P also peaks
    # at 2P, and on a long synthesis that peak can be a shade higher
    best = min(k for k in peaks if ac[k] >= 0.8 * top)
    return float(best / motion.fps)


@dataclass(frozen=True)
class GaitSample:
    """The gait of one stretch of motion."""

    speed: float  # m/s, mean forward speed
    stride: float  # m, speed x stride period
    cadence: float  # steps per minute, two steps a stride
    skating: float
    max_pose_change: float  # largest frame-to-frame change of any joint position (m)

    @classmethod
    def of(cls, motion: Motion) -> GaitSample:
        speed = motion.mean_forward_speed()
        period = stride_period(motion)
        return cls(speed, speed * period, 120.0 / period, foot_skating(motion), largest_pose_change(motion))


@dataclass(frozen=True)
class RealGait:
    """The reference: each real trial's gait, and the speed-stride and speed-cadence relations."""

    names: tuple[str, ...]
    samples: tuple[GaitSample, ...]
    relation: GaitRelation

    @classmethod
    def of(cls, ctx: SynthesisContext) -> RealGait:
        return cls.of_frames(ctx.latent.frames)

    @classmethod
    def of_frames(cls, f: PoseFrames) -> RealGait:
        samples = tuple(GaitSample.of(f.decode_trial(name)) for name in f.names)
        rel = GaitRelation.fit(
            [s.speed for s in samples], [s.stride for s in samples], [s.cadence for s in samples]
        )
        return cls(f.names, samples, rel)

    @property
    def speeds(self) -> Array:
        return np.array([s.speed for s in self.samples])

    def gait_error(self, g: GaitSample) -> tuple[float, float]:
        """Relative error of stride and cadence against the real relation at the sample's speed."""
        stride, cadence = self.relation.expected(g.speed)
        return abs(g.stride - stride) / stride, abs(g.cadence - cadence) / cadence


@dataclass(frozen=True)
class OwnGait:
    """Default control (or hold) from every trial and phase: the last-``tail``-frames gait."""

    initial: NDArray[np.int64]  # (S,) start trial of each synthesis
    start_speed: Array  # (S,) the start trial's speed
    tail: tuple[GaitSample, ...]
    off_manifold: NDArray[np.int64]  # (S,) frames
    finite: bool
    confined: int = 0  # frames, all syntheses: states SynthesisConfig.confine moved

    @property
    def slope(self) -> float:
        """Slope of the regression of the tail speed on the start trial's speed (1 = kept)."""
        v = np.array([g.speed for g in self.tail])
        return float(np.polyfit(self.start_speed, v, 1)[0])

    def per_trial_error(self) -> Array:
        """Per start trial, |mean tail speed - trial speed| / trial speed."""
        K = int(self.initial.max()) + 1
        v = np.array([g.speed for g in self.tail])
        out = np.zeros(K)
        for k in range(K):
            sel = self.initial == k
            out[k] = abs(v[sel].mean() - self.start_speed[sel][0]) / self.start_speed[sel][0]
        return out


def _motions(ctx: SynthesisContext, poses: Array) -> list[Motion]:
    return [ctx.latent.frames.decode(p) for p in poses]


def _synthesis(
    frames: int,
    default: str,
    track_gain: float,
    speed: SpeedConfig | None,
    confine: float | None,
    pose_gate: float | None,
    joint_gate: float | None,
) -> SynthesisConfig:
    """The synthesis options the steering measures share (None: the defaults)."""
    return SynthesisConfig(
        frames=frames,
        default=default,
        track_gain=track_gain,
        speed=speed or SpeedConfig(),
        confine=confine,
        pose_gate=pose_gate,
        joint_gate=joint_gate,
    )


def own_gait(
    ctx: SynthesisContext,
    real: RealGait,
    frames: int,
    phases: int = 3,
    default: str = "own",
    tail: int = 600,
    seed: int = 0,
    batch: int = 36,
    track_gain: float = 0.0,
    speed: SpeedConfig | None = None,
    confine: float | None = None,
    pose_gate: float | None = None,
    joint_gate: float | None = None,
) -> OwnGait:
    """Every trial x ``phases`` random phases, ``frames`` frames under default control."""
    rng = np.random.default_rng(seed)
    names = ctx.latent.frames.names
    starts = [Start(trial=n, phase=float(rng.uniform(0, 0.9))) for n in names for _ in range(phases)]
    initial = np.repeat(np.arange(len(names)), phases)
    cfg = _synthesis(frames, default, track_gain, speed, confine, pose_gate, joint_gate)
    tails: list[GaitSample] = []
    off: list[int] = []
    finite = True
    confined = 0
    for lo in range(0, len(starts), batch):
        chunk = starts[lo : lo + batch]
        s = synthesize(ctx, chunk, [[] for _ in chunk], cfg)
        finite &= bool(np.isfinite(s.poses).all())
        off += [int(o.sum()) for o in s.off_manifold]
        confined += int(s.confined.sum())
        tails += [GaitSample.of(m.slice(frames - tail, frames)) for m in _motions(ctx, s.poses)]
    return OwnGait(initial, real.speeds[initial], tuple(tails), np.array(off), finite, confined)


@dataclass(frozen=True)
class HeldControl:
    """Control by q held from frame ``switch`` (and optionally released at ``release``)."""

    pairs: NDArray[np.int64]  # (S, 2) p, q
    settle: Array  # (S,) frames to settle within the tolerance of q's speed (NaN: never)
    after: tuple[GaitSample, ...]  # gait over the held part after ``settle_window`` frames
    released_speed: Array  # (S,) mean speed over the released part (NaN without release)
    released_in_band: Array  # (S,) share of released frames whose 1-s speed is within tolerance
    off_manifold: NDArray[np.int64]
    q_speed: Array
    windows: list[Array] = field(repr=False)  # standardized poses after settling, for MMD labels
    confined: int = 0  # frames, all syntheses: states SynthesisConfig.confine moved

    def settled_within(self, frames: int) -> float:
        return float(np.mean(np.nan_to_num(self.settle, nan=np.inf) <= frames))

    def label_share(self, labeller: TrialLabeller, window: int = 40) -> float:
        """Of the consecutive ``window``-frame windows after settling, the share labelled q by MMD."""
        hits = total = 0
        for (_, q), y in zip(self.pairs, self.windows, strict=True):
            n = len(y) // window
            if n == 0:
                continue
            labels = labeller.label(y[: n * window].reshape(n, window, -1))
            hits += int(np.sum(labels == q))
            total += n
        return hits / total if total else float("nan")


def held_control(
    ctx: SynthesisContext,
    real: RealGait,
    switch: int = 300,
    hold: int = 600,
    release: int = 0,
    tolerance: float = 0.1,
    default: str = "own",
    seed: int = 0,
    batch: int = 44,
    pairs: Sequence[tuple[int, int]] | None = None,
    track_gain: float = 0.0,
    speed: SpeedConfig | None = None,
    confine: float | None = None,
    pose_gate: float | None = None,
    joint_gate: float | None = None,
) -> HeldControl:
    """Every ordered pair (p, q), p != q (or ``pairs``), from a random phase of p: default control
    until ``switch``, q for ``hold`` frames, then ``release`` frames of default control."""
    rng = np.random.default_rng(seed)
    names = ctx.latent.frames.names
    K = len(names)
    todo = list(pairs) if pairs is not None else [(p, q) for p in range(K) for q in range(K) if p != q]
    frames = switch + hold + release
    settle, released, in_band, off = [], [], [], []
    after: list[GaitSample] = []
    windows: list[Array] = []
    window = round(ctx.latent.frames.fps)
    confined = 0
    cfg = _synthesis(frames, default, track_gain, speed, confine, pose_gate, joint_gate)
    for lo in range(0, len(todo), batch):
        chunk = todo[lo : lo + batch]
        starts = [Start(trial=names[p], phase=float(rng.uniform(0, 0.9))) for p, _ in chunk]
        schedules = [[ControlSegment(switch, hold, trial=names[q])] for _, q in chunk]
        s = synthesize(ctx, starts, schedules, cfg)
        confined += int(s.confined.sum())
        for (_, q), m, o, y in zip(chunk, _motions(ctx, s.poses), s.off_manifold, s.poses, strict=True):
            v = window_speed(m, window)
            target = float(real.speeds[q])
            t = settling_frame(v, target, tolerance, switch, switch + hold)
            settle.append(np.nan if t is None else float(t))
            begin = switch + (t if t is not None else hold // 2)
            begin = min(begin, switch + hold - window)
            after.append(GaitSample.of(m.slice(begin, switch + hold)))
            windows.append(y[begin : switch + hold])
            off.append(int(o.sum()))
            if release:
                r = m.slice(switch + hold, frames)
                released.append(r.mean_forward_speed())
                vr = v[switch + hold + window : frames]
                in_band.append(float(np.mean(np.abs(vr - target) <= tolerance * target)))
            else:
                released.append(np.nan)
                in_band.append(np.nan)
    arr = np.asarray(todo, dtype=np.int64)
    return HeldControl(
        arr,
        np.asarray(settle),
        tuple(after),
        np.asarray(released),
        np.asarray(in_band),
        np.asarray(off),
        real.speeds[arr[:, 1]],
        windows,
        confined,
    )
