"""Algorithm 1 as a function: start states, control schedules and a length -> motion.

Frame 0 is the start state (a training frame or a latent point); step k makes frame k from frame
k - 1, under the control segment that covers frame k, or default control outside every segment.

How a trial target becomes control states depends on the recipe DYN was trained with:
- "paper": the window is phase-aligned when its segment starts (see :mod:`.phase`) and then
  advances one frame per step (open loop);
- "tracking": at every step the window ends at the target trial's row nearest to the character's
  current latent state (closed loop, the rule it was trained with; see dynamics/tracking.py).
A latent-point target is that point repeated n times.

Default control is the paper's (the character's own n latest states) unless ``default="hold"``:
then frames outside every segment keep following the last trial target before them, or the start
trial, so that "keep this gait" is guaranteed by the control rather than learned.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import torch
from numpy.typing import NDArray

from ..dynamics.data import FrameTables, history_index
from ..dynamics.latent import LatentSpace, PoseDecoder
from ..dynamics.network import DYN
from ..dynamics.rollout import stability
from ..dynamics.run import TrainedDynamics
from ..dynamics.streaming import StreamingDYN
from ..dynamics.tracking import TrackTable
from ..dynamics.train import median_step
from ..errors import MotionManifoldError
from ..mocap.motion import Motion
from .controller import ControlContext, Controller
from .phase import GaitPhases
from .schedule import ControlSegment, Start, check_request
from .targets import FileTarget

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

    def __post_init__(self) -> None:
        if not 0.0 <= self.track_gain <= 1.0:
            raise MotionManifoldError(f"--track-gain must be in [0, 1], got {self.track_gain}")
        if self.frames < 2:
            raise MotionManifoldError(f"--frames must be >= 2, got {self.frames}")
        if self.default not in DEFAULT_MODES:
            raise MotionManifoldError(f"--default must be own or hold, got {self.default!r}")
        if not 0.0 < self.off_manifold <= 1.0:
            raise MotionManifoldError(f"off-manifold fraction must be in (0, 1], got {self.off_manifold}")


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

    def __len__(self) -> int:
        return int(self.latents.shape[0])


class SynthesisContext:
    """What synthesis needs besides the network: the latent space, its decoder, and the control
    tracks: every training trial, and any target file added with :meth:`add_target` after them,
    with their rows' latents (``track_X``) and Psi input projections (target control looks them
    up instead of re-embedding) and gait phases."""

    def __init__(
        self, model: DYN, latent: LatentSpace, phases: GaitPhases | None = None, recipe: str = "paper"
    ) -> None:
        self.model = model.eval()
        self.latent = latent
        self.recipe = recipe
        self.phases = GaitPhases.from_frames(latent.frames) if phases is None else phases
        self.device = next(model.parameters()).device
        tables = FrameTables.build(latent, self.device)
        self.X = tables.X
        self.net = StreamingDYN(model, latent.decoder)
        with torch.inference_mode():
            self.projected = self.net.embed(tables.X, tables.FX_in)[1]
            far = torch.full((1, latent.dim), 1e3, dtype=torch.float64, device=self.device)
            self.prior_variance = float(latent.decoder.decode_variance(far)[0])
        self.data_step = median_step(latent)
        self.track_names: list[str] = list(latent.frames.names)
        self.track_X = self.X
        self.tracks = TrackTable.build(latent.frames.bounds, self.n, self.device)

    def track_index(self, name: str) -> int:
        if name not in self.track_names:
            raise MotionManifoldError(f"no control track {name!r} (trials: {', '.join(self.track_names)})")
        return self.track_names.index(name)

    def add_target(self, target: FileTarget) -> None:
        """Make a target file's projected path a control track named ``target.name``."""
        if target.name in self.track_names:
            return
        if target.phase is None and self.recipe == "paper":
            raise MotionManifoldError(
                f"--control target {target.name}: fewer than two right-foot touch-downs, so no gait phase "
                "to align the paper recipe's track to"
            )
        x = torch.as_tensor(target.latents, dtype=torch.float32, device=self.device)
        with torch.inference_mode():
            self.projected = torch.cat([self.projected, self.net.embed_window(x)])
        self.track_X = torch.cat([self.track_X, x])
        bounds = (*self.phases.bounds, self.phases.bounds[-1] + len(x))
        phase = target.phase if target.phase is not None else np.zeros(len(x))
        self.phases = GaitPhases(
            np.concatenate([self.phases.phase, phase]), bounds, np.append(self.phases.periods, target.period)
        )
        self.tracks = TrackTable.build(bounds, self.n, self.device)
        self.track_names.append(target.name)

    @classmethod
    def for_trained(cls, trained: TrainedDynamics, phases: GaitPhases | None = None) -> SynthesisContext:
        """The context of a finished training, with its recipe's track rule."""
        return cls(trained.model, trained.latent, phases, trained.recipe)

    @property
    def n(self) -> int:
        return self.model.cfg.n_control

    def start_row(self, start: Start) -> int:
        f = self.latent.frames
        k = f.index(start.trial or "")
        lo, hi = f.bounds[k], f.bounds[k + 1]
        return lo + int(start.phase * (hi - lo))

    def history(self, start: Start) -> torch.Tensor:
        """The n states up to the start (clamped at the trial's first frame), or a point repeated."""
        if start.point is not None:
            return torch.as_tensor(start.point, dtype=torch.float32).expand(self.n, -1).to(self.device)
        row = self.start_row(start)
        k = self.latent.frames.index(start.trial or "")
        return self.X[torch.as_tensor(history_index(self.latent.frames.bounds[k], row, self.n))]

    def current_phase(self, x: torch.Tensor) -> Array:
        """Gait phase of the training frame nearest to each latent state (B, d)."""
        nearest = torch.cdist(x.float(), self.X).argmin(dim=1).cpu().numpy()  # training rows only
        return np.asarray(self.phases.phase[nearest], dtype=np.float64)


def synthesize(
    ctx: SynthesisContext,
    starts: Sequence[Start],
    schedules: Sequence[Sequence[ControlSegment]],
    config: SynthesisConfig,
) -> Synthesis:
    """Algorithm 1 for B characters at once (one start and one schedule each)."""
    if len(starts) != len(schedules) or not starts:
        raise MotionManifoldError("synthesis needs one schedule per start, and at least one start")
    T, n, f = config.frames, ctx.n, ctx.latent.frames
    plans = [
        check_request(s, sch, T, ctx.track_names, ctx.latent.dim, f.names)
        for s, sch in zip(starts, schedules, strict=True)
    ]
    B = len(starts)
    controller = Controller(
        ctx.model, ctx.latent.decoder, torch.stack([ctx.history(s) for s in starts]), config.reset_every
    )
    # which segment covers frame k of character b (-1: default control), and which trial's track a
    # frame follows (-1: none; under default "hold" the last trial target or the start trial)
    seg_of = np.full((B, T), -1, dtype=np.int64)
    track_of = np.full((B, T), -1, dtype=np.int64)
    hold = config.default == "hold"
    for b, plan in enumerate(plans):
        trial = starts[b].trial
        held, free = (-1 if trial is None else f.index(trial)), 0  # free: first frame after the last segment
        for i, s in enumerate(plan):
            if hold:
                track_of[b, free : s.start] = held
            seg_of[b, s.start : s.stop] = i
            if s.trial is not None:
                held = ctx.track_index(s.trial)
                track_of[b, s.start : s.stop] = held
            free = s.stop
        if hold:
            track_of[b, free:] = held
    rows = np.zeros(B, dtype=np.int64)  # last row of each trial target's control window
    points: dict[tuple[int, int], ControlContext] = {}
    latents = [controller.x.clone()]
    poses = [controller.pose.clone()]
    control = np.full((B, T), "", dtype=object)
    for k in range(1, T):
        on_track = [int(b) for b in np.flatnonzero(track_of[:, k] >= 0)]
        use_point = [int(b) for b in np.flatnonzero((seg_of[:, k] >= 0) & (track_of[:, k] < 0))]
        for c in np.flatnonzero(seg_of[:, k] >= 0):
            control[c, k] = plans[c][seg_of[c, k]].target
        for b in on_track:
            if seg_of[b, k] < 0:
                control[b, k] = f"hold {ctx.track_names[track_of[b, k]]}"
        target: ControlContext | None = None
        mask: torch.Tensor | None = None
        pull: tuple[torch.Tensor, torch.Tensor] | None = None
        if on_track or use_point:
            idx = np.zeros((B, n), dtype=np.int64)
            if on_track:
                rows[on_track] = _track_rows(
                    ctx, controller.x, on_track, track_of[:, k], track_of[:, k - 1], rows, k
                )
                for b in on_track:
                    idx[b] = ctx.tracks.history[int(rows[b])].cpu().numpy()
            it = torch.as_tensor(idx, device=ctx.device)
            states, projected = ctx.track_X[it], ctx.projected[it]
            for b in use_point:
                key = (b, int(seg_of[b, k]))
                if key not in points:
                    p = plans[b][seg_of[b, k]].point or ()
                    one = controller.embed(torch.as_tensor(p, dtype=torch.float32))
                    points[key] = ControlContext(one.states[b], one.projected[b])
                pk = points[key]
                states[b], projected[b] = pk.states, pk.projected
            target = ControlContext(states, projected)
            if on_track and config.track_gain > 0:
                gains = np.zeros(B)
                gains[on_track] = config.track_gain
                hi = np.asarray(ctx.phases.bounds)[track_of[:, k] + 1] - 1  # last row of each track
                goal_rows = np.minimum(rows + 1, hi)
                goal_rows[gains == 0] = 0
                goals = ctx.track_X[torch.as_tensor(goal_rows, device=ctx.device)]
                pull = (goals, torch.as_tensor(gains, device=ctx.device))
            if len(on_track) + len(use_point) < B:
                on = np.zeros(B, dtype=bool)
                on[on_track + use_point] = True
                mask = torch.as_tensor(on, device=ctx.device)
        frame = controller.step(target, mask, pull)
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
    return Synthesis(x, y, variance, variance > limit, control.astype(str), st.stable_frames)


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


def _track_rows(
    ctx: SynthesisContext,
    x: torch.Tensor,
    chars: list[int],
    track: NDArray[np.int64],
    before: NDArray[np.int64],
    rows: NDArray[np.int64],
    k: int,
) -> NDArray[np.int64]:
    """The last row of each of ``chars``' control windows at step k, by the recipe's rule."""
    c = np.asarray(chars, dtype=np.int64)
    if ctx.recipe == "tracking":
        trials = torch.as_tensor(track[c], device=ctx.device)
        return np.asarray(ctx.tracks.align(x[c], trials, ctx.track_X).cpu().numpy(), dtype=np.int64)
    n, out = ctx.n, np.zeros(len(c), dtype=np.int64)
    fresh = [i for i, b in enumerate(c) if k == 1 or before[b] != track[b]]
    phase = ctx.current_phase(x[c[fresh]]) if fresh else np.zeros(0)
    for i, b in enumerate(c):
        if i in fresh:
            out[i] = ctx.phases.align(int(track[b]), float(phase[fresh.index(i)]), n)
        else:
            out[i] = ctx.phases.advance(int(track[b]), int(rows[b]), n)
    return out


def to_motion(ctx: SynthesisContext, synthesis: Synthesis, b: int = 0, name: str = "synthesis") -> Motion:
    """Character b's poses as a Motion on the source skeleton, its root integrated from the origin."""
    return ctx.latent.frames.decode(synthesis.poses[b], name=name)
