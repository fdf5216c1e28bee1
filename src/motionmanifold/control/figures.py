"""The paper's Fig. 3 and Fig. 5 from a trained DYN: three syntheses under default control from a
slow, a medium and a fast trial, and a transition from the slowest walk to the fastest; and beyond
the paper, speed control: commanded against achieved speed for a step and for a ramp."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..errors import MotionManifoldError
from ..features.footlock import foot_lock
from ..manifold.decoder import GPDecoder
from ..mocap.kinematics import windowed_speed
from ..viz.manifold_plot import variance_grid
from ..viz.synthesis_plots import (
    SpeedTrace,
    SynthesisTrace,
    plot_speed_control,
    plot_synthesis_overview,
    plot_transition,
)
from .context import SynthesisContext
from .schedule import ControlSegment, Start
from .speed import SpeedTarget
from .synthesis import SynthesisConfig, synthesize, to_motion


@dataclass(frozen=True)
class FigureOptions:
    overview_frames: int = 600
    overview_phase: float = 0.3
    transition_frames: int = 480
    transition_at: int = 100
    transition_count: int = 20  # the paper's C
    reset_every: int = SynthesisConfig.reset_every
    speed_frames: int = 1080  # 18 s: a command from 2 s, a step (or a 4-s ramp) at 8 s
    speed_gif: bool = False  # also animate the step (speed_change.gif; ~20 s to write)
    foot_lock: bool = True  # the animation's standing feet locked (features.footlock), as it says


def speed_picks(ctx: SynthesisContext) -> tuple[str, str, str]:
    """The slowest, the middle and the fastest of the trials speed control blends (on subject 07
    every trial; where some turn or stop, the straight ones)."""
    names = [ctx.latent.frames.names[k] for k in ctx.speeds.tracks]  # in speed order
    return names[0], names[len(names) // 2], names[-1]


def make_figures(ctx: SynthesisContext, out: Path, opts: FigureOptions = FigureOptions()) -> list[Path]:
    """Write ``fig3_stabilization.png``, ``fig5_transition.png`` and ``speed_control.png`` (and with
    ``speed_gif``, ``speed_change.gif``) into ``out``."""
    out.mkdir(parents=True, exist_ok=True)
    slow, medium, fast = speed_picks(ctx)
    starts = [Start(trial=t, phase=opts.overview_phase) for t in (slow, medium, fast)]
    cfg = SynthesisConfig(frames=opts.overview_frames, reset_every=opts.reset_every)
    s = synthesize(ctx, starts, [[], [], []], cfg)
    f = ctx.latent.frames
    speed = dict(zip(f.names, f.speeds, strict=True))
    traces = [
        SynthesisTrace(
            f"{kind}: from {st.trial} ({speed[st.trial or '']:.2f} m/s)", s.latents[b], to_motion(ctx, s, b)
        )
        for b, (kind, st) in enumerate(zip(("slow", "medium", "fast"), starts, strict=True))
    ]
    decoder = ctx.latent.decoder
    background = variance_grid(decoder, ctx.latent.X, (0, 1)) if isinstance(decoder, GPDecoder) else None
    fig3 = out / "fig3_stabilization.png"
    plot_synthesis_overview(traces, fig3, background, ctx.prior_variance or None)
    plan = [ControlSegment(opts.transition_at, opts.transition_count, trial=fast)]
    t = synthesize(
        ctx,
        [Start(trial=slow, phase=opts.overview_phase)],
        [plan],
        SynthesisConfig(frames=opts.transition_frames, reset_every=opts.reset_every),
    )
    fig5 = out / "fig5_transition.png"
    plot_transition(
        to_motion(ctx, t, 0),
        list(t.control[0]),
        fig5,
        speeds={slow: speed[slow], fast: speed[fast]},
        title=f"{slow} -> {fast}: target control at frames {opts.transition_at}-"
        f"{opts.transition_at + opts.transition_count - 1}, then default control",
    )
    return [fig3, fig5, *plot_speed_figure(ctx, out / "speed_control.png", opts)]


def speed_schedules(ctx: SynthesisContext, frames: int) -> list[tuple[str, list[ControlSegment]]]:
    """A step and a ramp inside the trials' speeds (1.2 -> 1.7 and 1.0 -> 1.8 m/s on subject 07),
    each commanded from 2 s on, the change at 8 s."""
    fps = ctx.latent.frames.fps
    lo, hi = ctx.speeds.low, ctx.speeds.high

    def at(share: float) -> float:
        """A round speed at this share of the trials' range, kept inside it."""
        return float(np.clip(round(lo + share * (hi - lo), 1), lo, hi))

    a, b, c, d = at(0.3), at(0.8), at(0.1), at(0.9)
    first, change, ramp = round(2 * fps), round(8 * fps), round(4 * fps)
    if change + ramp >= frames:
        raise MotionManifoldError(f"the speed figure needs more than {change + ramp} frames, got {frames}")
    return [
        (
            f"step {a:g} -> {b:g} m/s at {change / fps:g} s",
            [
                ControlSegment(first, change - first, speed=SpeedTarget.hold(a)),
                ControlSegment(change, None, speed=SpeedTarget.hold(b)),
            ],
        ),
        (
            f"ramp {c:g} -> {d:g} m/s over {ramp / fps:g} s from {change / fps:g} s",
            [
                ControlSegment(first, change - first, speed=SpeedTarget.hold(c)),
                ControlSegment(change, None, speed=SpeedTarget(c, d, ramp)),
            ],
        ),
    ]


def plot_speed_figure(ctx: SynthesisContext, path: Path, opts: FigureOptions = FigureOptions()) -> list[Path]:
    """Commanded against achieved speed for a step and a ramp, from the slowest trial (and with
    ``opts.speed_gif`` the step animated, beside ``path`` as speed_change.gif)."""
    plans = speed_schedules(ctx, opts.speed_frames)
    start = Start(trial=speed_picks(ctx)[0], phase=opts.overview_phase)
    cfg = SynthesisConfig(frames=opts.speed_frames, reset_every=opts.reset_every)
    s = synthesize(ctx, [start] * len(plans), [p for _, p in plans], cfg)
    fps = ctx.latent.frames.fps
    assert s.speed_command is not None
    traces = [
        SpeedTrace(
            f"{title}, from {start.trial}@{start.phase:g} ({ctx.recipe} recipe)",
            fps,
            s.speed_command[b],
            windowed_speed(to_motion(ctx, s, b).root_positions, fps, round(fps)),
            ctx.speeds.speeds,
        )
        for b, (title, _) in enumerate(plans)
    ]
    plot_speed_control(traces, path)
    if not opts.speed_gif:
        return [path]
    from ..viz.animation import animate

    gif = path.with_name("speed_change.gif")
    # 12 s around the step: from 2 s (the first command) to 14 s, the step at 8 s
    motion = to_motion(ctx, s, 0, "speed_change")
    if opts.foot_lock:
        motion = foot_lock(motion)
    lo, hi = round(2 * fps), min(motion.n_frames, round(14 * fps))
    locked = ", feet locked" if opts.foot_lock else ""
    animate(motion.slice(lo, hi), gif, title=f"{plans[0][0]} (clock from 2 s: the step at 6 s{locked})")
    return [path, gif]
