"""The paper's Fig. 3 and Fig. 5 from a trained DYN: three syntheses under default control from a
slow, a medium and a fast trial, and a transition from the slowest walk to the fastest."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

from ..manifold.decoder import GPDecoder
from ..viz.manifold_plot import variance_grid
from ..viz.synthesis_plots import SynthesisTrace, plot_synthesis_overview, plot_transition
from .schedule import ControlSegment, Start
from .synthesis import SynthesisConfig, SynthesisContext, synthesize, to_motion


@dataclass(frozen=True)
class FigureOptions:
    overview_frames: int = 600
    overview_phase: float = 0.3
    transition_frames: int = 480
    transition_at: int = 100
    transition_count: int = 20  # the paper's C
    reset_every: int = SynthesisConfig.reset_every


def speed_picks(ctx: SynthesisContext) -> tuple[str, str, str]:
    """The slowest, the middle and the fastest trial (the frames are in speed order)."""
    names = ctx.latent.frames.names
    return names[0], names[len(names) // 2], names[-1]


def make_figures(ctx: SynthesisContext, out: Path, opts: FigureOptions = FigureOptions()) -> list[Path]:
    """Write ``fig3_stabilization.png`` and ``fig5_transition.png`` into ``out``."""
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
    return [fig3, fig5]
