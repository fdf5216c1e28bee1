"""Algorithm 1 as a function: start states, control schedules and a length -> motion.

Frame 0 is the start state (a training frame or a latent point); step k makes frame k from frame
k - 1, under the control segment that covers frame k, or default control outside every segment.
A trial target's control window is phase-aligned when its segment starts (see :mod:`.phase`) and
then advances one frame per step; a latent-point target is that point repeated n times.
"""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass

import numpy as np
import torch
from numpy.typing import NDArray

from ..dynamics.data import FrameTables, history_index
from ..dynamics.latent import LatentSpace
from ..dynamics.network import DYN
from ..dynamics.rollout import stability
from ..dynamics.train import median_step
from ..errors import MotionManifoldError
from ..mocap.motion import Motion
from .controller import ControlContext, Controller
from .phase import GaitPhases
from .schedule import ControlSegment, Start, check_request

Array = NDArray[np.float64]


@dataclass(frozen=True)
class SynthesisConfig:
    frames: int = 1000
    reset_every: int = 0  # see Controller
    off_manifold: float = 0.5  # GP variance above this fraction of the prior variance is off the manifold

    def __post_init__(self) -> None:
        if self.frames < 2:
            raise MotionManifoldError(f"--frames must be >= 2, got {self.frames}")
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
    """What synthesis needs besides the network: the latent space, its decoder, the gait phases of
    the training frames and the Theta embeddings of every training frame (target control looks
    them up instead of re-embedding)."""

    def __init__(self, model: DYN, latent: LatentSpace, phases: GaitPhases | None = None) -> None:
        self.model = model.eval()
        self.latent = latent
        self.phases = GaitPhases.from_frames(latent.frames) if phases is None else phases
        self.device = next(model.parameters()).device
        tables = FrameTables.build(latent, self.device)
        self.X = tables.X
        with torch.inference_mode():
            self.embedded = model.theta(tables.X, tables.FX_in)
            self.projected = model.psi_inputs(self.embedded)
            far = torch.full((1, latent.dim), 1e3, dtype=torch.float64, device=self.device)
            self.prior_variance = float(latent.decoder.decode_variance(far)[0])
        self.data_step = median_step(latent)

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
        nearest = torch.cdist(x.float(), self.X).argmin(dim=1).cpu().numpy()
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
        check_request(s, sch, T, f.names, ctx.latent.dim) for s, sch in zip(starts, schedules, strict=True)
    ]
    B = len(starts)
    controller = Controller(
        ctx.model, ctx.latent.decoder, torch.stack([ctx.history(s) for s in starts]), config.reset_every
    )
    # which segment covers frame k of character b (-1: default control)
    seg_of = np.full((B, T), -1, dtype=np.int64)
    for b, plan in enumerate(plans):
        for i, s in enumerate(plan):
            seg_of[b, s.start : s.stop] = i
    rows = np.zeros(B, dtype=np.int64)  # last row of each trial target's control window
    points: dict[tuple[int, int], ControlContext] = {}
    latents = [controller.x.clone()]
    poses = [controller.pose.clone()]
    control = np.full((B, T), "", dtype=object)
    for k in range(1, T):
        active = [int(b) for b in np.flatnonzero(seg_of[:, k] >= 0)]
        target: ControlContext | None = None
        mask: torch.Tensor | None = None
        if active:
            idx = np.zeros((B, n), dtype=np.int64)
            use_point = []
            fresh = [b for b in active if k == 1 or seg_of[b, k - 1] != seg_of[b, k]]
            phase_now = ctx.current_phase(controller.x[fresh]) if fresh else np.zeros(0)
            for b in active:
                seg = plans[b][seg_of[b, k]]
                control[b, k] = seg.target
                if seg.point is not None:
                    use_point.append(b)
                    continue
                tk = f.index(seg.trial or "")
                if b in fresh:
                    rows[b] = ctx.phases.align(tk, float(phase_now[fresh.index(b)]), n)
                else:
                    rows[b] = ctx.phases.advance(tk, int(rows[b]), n)
                idx[b] = history_index(f.bounds[tk], int(rows[b]), n)
            it = torch.as_tensor(idx, device=ctx.device)
            states, embedded, projected = ctx.X[it], ctx.embedded[it], ctx.projected[it]
            for b in use_point:
                key = (b, int(seg_of[b, k]))
                if key not in points:
                    p = plans[b][seg_of[b, k]].point or ()
                    one = controller.embed(torch.as_tensor(p, dtype=torch.float32))
                    points[key] = ControlContext(one.states[b], one.embedded[b], one.projected[b])
                pk = points[key]
                states[b], embedded[b], projected[b] = pk.states, pk.embedded, pk.projected
            target = ControlContext(states, embedded, projected)
            if len(active) < B:
                on = np.zeros(B, dtype=bool)
                on[active] = True
                mask = torch.as_tensor(on, device=ctx.device)
        frame = controller.step(target, mask)
        latents.append(frame.latent.clone())
        poses.append(frame.pose.clone())
    path = torch.stack(latents, dim=1).double()
    with torch.inference_mode():
        variance = ctx.latent.decoder.decode_variance(path).cpu().numpy()
    x = path.cpu().numpy()
    y = torch.stack(poses, dim=1).double().cpu().numpy()
    if not (np.all(np.isfinite(x)) and np.all(np.isfinite(y))):
        raise MotionManifoldError("synthesis produced non-finite states (the network diverged)")
    # a decoder without confidence (PCA) has variance 0 everywhere: nothing is off the manifold
    limit = config.off_manifold * ctx.prior_variance if ctx.prior_variance > 0 else np.inf
    st = stability(path, variance, ctx.data_step, limit)
    return Synthesis(x, y, variance, variance > limit, control.astype(str), st.stable_frames)


def to_motion(ctx: SynthesisContext, synthesis: Synthesis, b: int = 0, name: str = "synthesis") -> Motion:
    """Character b's poses as a Motion on the source skeleton, its root integrated from the origin."""
    return ctx.latent.frames.decode(synthesis.poses[b], name=name)
