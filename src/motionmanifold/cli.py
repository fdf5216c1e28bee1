"""The ``motionmanifold`` command line: parses arguments and calls the library, nothing more.

User errors print one line to stderr and exit with code 2.
"""

from __future__ import annotations

import contextlib
import dataclasses
import datetime
import json
import math
import sys
import time
from collections.abc import Callable, Iterator
from pathlib import Path
from typing import TYPE_CHECKING, Annotated

import typer

from .control.speed import SpeedConfig
from .errors import MotionManifoldError

if TYPE_CHECKING:
    from .dynamics.train import EpochLog
    from .manifold.gplvm import GPLVMConfig, IterationLog

app = typer.Typer(
    add_completion=False,
    pretty_exceptions_enable=False,
    no_args_is_help=True,
    help="Controllable human motion synthesis on a GPLVM motion manifold.",
)

DataArg = Annotated[
    Path | None,
    typer.Argument(help="Folder of trials (.asf/.amc or .bvh); default: --data or $MOTIONMANIFOLD_DATA."),
]
DataOpt = Annotated[Path | None, typer.Option("--data", help="Folder of trials (same as DATA).")]
# the training recipe whose DYN to use (RUN/dynamics-VARIANT for "paper", -RECIPE otherwise)
DEFAULT_RECIPE = "tracking"
RecipeOpt = Annotated[
    str,
    typer.Option(
        help="Training recipe: tracking (trained to follow the control) or paper (the paper's eq. 11 as "
        "published)."
    ),
]


def _data_dir(data: Path | None, data_opt: Path | None) -> Path | None:
    if data is not None and data_opt is not None and data != data_opt:
        raise typer.BadParameter("give the data folder once, as DATA or as --data")
    return data if data is not None else data_opt


def _fmt(x: float, digits: int) -> str:
    return "-" if math.isnan(x) else f"{x:.{digits}f}"


PLAIN_EVERY_S = 10.0  # off a terminal, the longest silence between two progress lines


class PlainProgress:
    """Progress as plain lines, for output that is not a terminal (a log file, a pipe, CI, a job
    scheduler): rich draws its live bar only on a terminal, and elsewhere would print nothing until
    the stage ends. ``line`` prints a milestone (a stage, an epoch) at once and anything else at
    most every ``every`` seconds, so a long stage still shows it is alive."""

    def __init__(
        self,
        label: str,
        every: float = PLAIN_EVERY_S,
        err: bool = False,
        clock: Callable[[], float] = time.monotonic,
    ) -> None:
        self.label, self.every, self.err, self.clock = label, every, err, clock
        self.start = clock()
        self.last: float | None = None

    def line(self, text: str, milestone: bool = True) -> None:
        now = self.clock()
        if milestone or self.last is None or now - self.last >= self.every:
            self.last = now
            elapsed = datetime.timedelta(seconds=int(now - self.start))
            typer.echo(f"{self.label}: {text}, {elapsed} elapsed", err=self.err)


# update(done, figures, milestone): ``done`` of the total, the figures to show beside it
ProgressUpdate = Callable[[int, str, bool], None]


def _on_terminal() -> bool:
    from rich.console import Console

    return Console().is_terminal  # rich's own test, so plain lines appear exactly where no bar would


@contextlib.contextmanager
def _progress(label: str, total: int, count: str) -> Iterator[tuple[ProgressUpdate, bool]]:
    """A live rich bar on a terminal, plain lines elsewhere; yields the update and whether the bar
    is live. ``count`` shows the progress, with ``{done}`` and ``{total}`` in it (e.g.
    ``"epoch {done}/{total}"``)."""
    if not _on_terminal():
        plain = PlainProgress(label)
        yield (
            lambda done, figures, milestone: plain.line(
                ", ".join(t for t in (count.format(done=done, total=total), figures) if t), milestone
            ),
            False,
        )
        return
    from rich.progress import BarColumn, Progress, TextColumn, TimeElapsedColumn

    with Progress(
        TextColumn(label),
        BarColumn(),
        TextColumn(count.format(done="{task.completed}", total="{task.total}")),
        TextColumn("{task.fields[figures]}"),
        TimeElapsedColumn(),
        transient=False,
    ) as bar:
        task = bar.add_task(label, total=total, figures="")
        yield lambda done, figures, _: bar.update(task, completed=done, figures=figures), True


def _fit_iterations(cfg: GPLVMConfig) -> int:
    """The most iterations a fit reports: the warm start's on a coarse subset, then the full fit's."""
    warm = cfg.inducing is None and cfg.back_constraint_basis == 0 and cfg.warm_start_stride > 1
    return cfg.max_iters + (cfg.warm_start_iters if warm else 0)


def _fit_reporter(update: ProgressUpdate) -> Callable[[IterationLog], None]:
    """Each iteration to ``update``; the first of each stage (coarse warm start, full) is a milestone."""
    stage = [""]

    def report(h: IterationLog) -> None:
        new_stage, stage[0] = h.stage != stage[0], h.stage
        update(h.iteration, f"{h.stage} stage, objective {h.objective:.1f}", new_stage)

    return report


@app.command()
def summary(
    data: DataArg = None,
    data_opt: DataOpt = None,
    fps: Annotated[float | None, typer.Option(help="Resample to this frame rate first.")] = None,
    as_json: Annotated[bool, typer.Option("--json", help="Print JSON instead of a table.")] = False,
) -> None:
    """One row per trial, slowest first: frames, fps, duration, forward speed, stride length and period."""
    from .features.summary import summarize
    from .mocap.dataset import load_dataset

    ds = load_dataset(_data_dir(data, data_opt), fps=fps)
    rows = summarize(ds)
    if as_json:
        payload = {
            "data": str(ds.root),
            "trials": [
                {k: (None if isinstance(v, float) and math.isnan(v) else v) for k, v in r.as_dict().items()}
                for r in rows
            ],
        }
        typer.echo(json.dumps(payload, indent=2))
        return
    header = (
        f"{'trial':<10} {'frames':>7} {'fps':>6} {'duration_s':>10} "
        f"{'speed_m/s':>9} {'stride_m':>8} {'period_s':>8}"
    )
    typer.echo(header)
    typer.echo("-" * len(header))
    for r in rows:
        typer.echo(
            f"{r.name:<10} {r.frames:>7d} {r.fps:>6.1f} {r.duration_s:>10.3f} {r.speed_m_s:>9.2f} "
            f"{_fmt(r.stride_length_m, 2):>8} {_fmt(r.stride_period_s, 2):>8}"
        )
    typer.echo("-" * len(header))
    total_frames = sum(r.frames for r in rows)
    total_time = sum(r.duration_s for r in rows)
    typer.echo(f"{f'{len(rows)} trials':<10} {total_frames:>7d} {'':>6} {total_time:>10.3f}")


@app.command()
def convert(
    source: Annotated[Path, typer.Argument(help="Input motion: .amc (with its .asf) or .bvh.")],
    output: Annotated[Path, typer.Option("-o", "--output", help="Output .bvh file.")],
    asf: Annotated[
        Path | None, typer.Option(help="Skeleton of an .amc input (default: SUBJECT.asf beside it).")
    ] = None,
    fps: Annotated[float | None, typer.Option(help="Resample to this frame rate.")] = None,
    amc_fps: Annotated[
        float, typer.Option(help="Capture rate of an .amc input (AMC does not store it).")
    ] = 120.0,
    bvh_unit: Annotated[float, typer.Option(help="Metres per length unit of a .bvh input.")] = 1.0,
) -> None:
    """Convert AMC -> BVH, or resample BVH -> BVH."""
    from .mocap.convert import convert_motion

    motion = convert_motion(source, output, asf=asf, fps=fps, amc_fps=amc_fps, bvh_unit=bvh_unit)
    typer.echo(f"wrote {output}: {motion.n_frames} frames at {motion.fps:g} Hz")


@app.command()
def download(
    source: Annotated[str, typer.Argument(help="Data source; only 'cmu' is known.")],
    subject: Annotated[str, typer.Argument(help="CMU subject number, e.g. 07.")],
    trials: Annotated[list[str] | None, typer.Argument(help="Trial numbers (default: all).")] = None,
    cache: Annotated[
        Path | None, typer.Option(help="Cache folder (default: $MOTIONMANIFOLD_CACHE or ~/.cache).")
    ] = None,
    force: Annotated[bool, typer.Option(help="Fetch again files already cached.")] = False,
    mirror: Annotated[str | None, typer.Option(help="Base URL of a CMU subjects mirror.")] = None,
) -> None:
    """Fetch mocap trials from the CMU Graphics Lab site into a local cache."""
    from .errors import DownloadError
    from .mocap.download import DownloadConfig, download_cmu

    if source.lower() != "cmu":
        raise DownloadError(f"unknown data source {source!r} (known: cmu)")
    config = DownloadConfig(cache_dir=cache, force=force)
    if mirror is not None:
        config = dataclasses.replace(config, base_url=mirror)
    folder = download_cmu(subject, trials or (), config, progress=lambda m: typer.echo(m, err=True))
    typer.echo(str(folder))
    typer.echo(f"use it with --data {folder} or MOTIONMANIFOLD_DATA={folder}", err=True)


@app.command()
def fit(
    data: DataArg = None,
    output: Annotated[Path, typer.Option("-o", "--output", help="Run folder to write.")] = Path(
        "runs/manifold"
    ),
    data_opt: DataOpt = None,
    latent_dim: Annotated[int, typer.Option(help="Latent dimension d.")] = 3,
    inducing: Annotated[
        int | None,
        typer.Option(
            help="Sparse model with M inducing points; 0: the exact model "
            "(default: exact up to 4,000 frames, else M=512)."
        ),
    ] = None,
    fps: Annotated[float, typer.Option(help="Frame rate of the poses (the paper: 60).")] = 60.0,
    iters: Annotated[int, typer.Option(help="L-BFGS iterations at full resolution.")] = 80,
    seed: Annotated[int, typer.Option(help="Seed (random init, inducing points).")] = 0,
    device: Annotated[str, typer.Option(help="cpu or cuda.")] = "cpu",
    back_constraint: Annotated[
        int,
        typer.Option(help="Kernel back-constraint X = K(Y, Y_basis) A with this many basis poses (0: off)."),
    ] = 0,
    smoothness: Annotated[
        float | None,
        typer.Option(
            help="Weight of the scale-free smoothness prior on the latent paths (0: the paper's plain GPLVM)."
        ),
    ] = None,
    acceleration: Annotated[
        float | None,
        typer.Option(
            help="Beyond the paper: weight of the scale-free prior on the latent paths' second "
            "differences (0: off, the default)."
        ),
    ] = None,
    dims: Annotated[tuple[int, int], typer.Option(help="Latent dims to plot (0-based).")] = (0, 1),
    exclude: Annotated[
        list[str] | None,
        typer.Option(help="Leave this trial out of the fit (repeatable), e.g. to control by it as a file."),
    ] = None,
    force: Annotated[bool, typer.Option(help="Overwrite a run that already holds a manifold.")] = False,
) -> None:
    """Fit the GPLVM manifold to the pose frames (paper Section 2.1); writes RUN/."""
    from .manifold.gplvm import GPLVMConfig
    from .manifold.run import FitOptions, fit_run
    from .manifold.settings import AUTO_SPARSE_FRAMES

    _check_device(device)
    if inducing is not None and inducing < 0:
        raise MotionManifoldError(f"--inducing must be >= 0 (0: the exact model), got {inducing}")
    cfg = GPLVMConfig(
        latent_dim=latent_dim,
        max_iters=iters,
        inducing=inducing or None,
        seed=seed,
        device=device,
        back_constraint_basis=back_constraint,
    )
    if smoothness is not None:
        cfg = dataclasses.replace(cfg, temporal_smoothness=smoothness)
    if acceleration is not None:
        cfg = dataclasses.replace(cfg, temporal_acceleration=acceleration)
    opts = FitOptions(
        out=output,
        data=_data_dir(data, data_opt),
        fps=fps,
        force=force,
        plot_dims=dims,
        gplvm=cfg,
        exclude=tuple(exclude or ()),
        sparse_above=AUTO_SPARSE_FRAMES if inducing is None else None,
    )
    with _progress("fit", _fit_iterations(cfg), "{done}/{total} it") as (update, _):
        manifold = fit_run(opts, _fit_reporter(update))
    m = manifold.model
    typer.echo(
        f"wrote {output}: {m.X.shape[0]} frames -> d={latent_dim}, objective {m.objective:.1f}, "
        f"{m.fit_seconds:.1f} s" + (f", jitter {m.jitter:.2g}" if m.jitter else "")
    )


@app.command()
def train(
    run: Annotated[Path, typer.Argument(help="Run folder holding a fitted manifold (from `fit`).")],
    variant: Annotated[str, typer.Option(help="full, no-attention or no-gplvm.")] = "full",
    recipe: RecipeOpt = DEFAULT_RECIPE,
    epochs: Annotated[int | None, typer.Option(help="Epochs (the recipe's: paper 200, tracking 40).")] = None,
    batch_size: Annotated[
        int | None, typer.Option(help="Windows (paper: 32) or rollout samples (tracking: 64) per batch.")
    ] = None,
    lr: Annotated[
        float | None,
        typer.Option(help="Adam learning rate (paper: 1e-4 x0.95 per epoch; tracking: 5e-4 x0.95)."),
    ] = None,
    n_control: Annotated[int, typer.Option(help="Control states n.")] = 10,
    rollout: Annotated[
        int, typer.Option(help="Feed back own predictions for the last K steps of a window.")
    ] = 0,
    predict: Annotated[
        str, typer.Option(help="What the head predicts: delta (X_t+1 - X_t) or state.")
    ] = "delta",
    input_noise: Annotated[
        float | None,
        typer.Option(help="Noise on input latents, in median latent steps (0: the paper's training)."),
    ] = None,
    track_align: Annotated[
        str | None,
        typer.Option(
            help="Beyond the paper, tracking recipe: how a rollout step's track row is found, trail (by "
            "the state now and 0.1 s ago, as synthesis aligns a followed trial by default), nearest "
            "(the state alone, the recipe as first built) or trail-default (trail for the samples under "
            "default control, nearest for the others)."
        ),
    ] = None,
    device: Annotated[str, typer.Option(help="cpu or cuda.")] = "cpu",
    seed: Annotated[int, typer.Option(help="Seed (weights, shuffling, dropout).")] = 0,
    resume: Annotated[
        bool, typer.Option(help="Continue an interrupted training from its checkpoint.")
    ] = False,
    force: Annotated[bool, typer.Option(help="Start again over a finished or unfinished training.")] = False,
) -> None:
    """Train the dynamics network DYN on a fitted manifold (paper Section 2.2)."""
    from .dynamics.config import NetworkConfig, TrackingConfig, recipe_config
    from .dynamics.run import TrainOptions, train_run
    from .errors import MotionManifoldError

    _check_device(device)
    if predict not in ("delta", "state"):
        raise MotionManifoldError(f"--predict must be delta or state, got {predict!r}")
    net = NetworkConfig(variant=variant, n_control=n_control, predict_delta=predict == "delta")
    given: dict[str, object] = {
        "epochs": epochs,
        "batch_size": batch_size,
        "lr": lr,
        "input_noise": input_noise,
    }
    if track_align is not None:
        if recipe != "tracking":
            raise MotionManifoldError("--track-align is an option of --recipe tracking")
        given["tracking"] = TrackingConfig(align=track_align)
    cfg = recipe_config(
        recipe, rollout=rollout, seed=seed, device=device, **{k: v for k, v in given.items() if v is not None}
    )
    opts = TrainOptions(run=run, network=net, train=cfg, resume=resume, force=force)
    with _progress(f"train {variant} ({recipe})", cfg.epochs, "epoch {done}/{total}") as (update, live):
        done = [0]

        def on_epoch(e: EpochLog) -> None:
            done[0] = e.epoch
            rollout = "" if math.isnan(e.val_rollout) else f" val rollout {e.val_rollout:.3f}"
            update(e.epoch, f"train {e.train_loss:.4f} val {e.val_loss:.4f}{rollout}", True)

        def on_batch(b: int, n: int, loss: float) -> None:
            # off a terminal only: an epoch of a large subject can take minutes without a line
            update(done[0], f"next epoch at batch {b}/{n}, batch loss {loss:.4f}", False)

        out = train_run(opts, progress=on_epoch, batch_progress=None if live else on_batch)
    typer.echo(f"wrote {out}")


@app.command()
def synthesize(
    run: Annotated[Path, typer.Argument(help="Run folder with a fitted manifold and a trained DYN.")],
    start: Annotated[
        str, typer.Option(help="Initial state: TRIAL@PHASE (PHASE in [0, 1)) or a latent point x1,x2,...")
    ],
    output: Annotated[Path, typer.Option("--output", "-o", help="BVH file to write.")],
    frames: Annotated[int, typer.Option(help="Frames to synthesize (60 Hz), the start included.")] = 1000,
    control: Annotated[
        list[str] | None,
        typer.Option(
            help="FRAME:TARGET[+COUNT], e.g. 100:07_12+20 or 300:07_12 (held to the next segment or the "
            "end); a target is a trial, a latent point, a motion file (.amc/.bvh), a speed (300:speed=1.4) "
            "a speed ramp (300:speed=1.0..1.8+240: over 240 frames, then held), a turn "
            "(300:speed=1.0,turn=90: 90 degrees left, negative right, then straight on) or a heading "
            "(300:heading=-45: walk towards -45 degrees, 0 the start direction; needs turning trials, "
            "e.g. CMU subject 16); repeatable."
        ),
    ] = None,
    variant: Annotated[str, typer.Option(help="Which trained DYN: full, no-attention or no-gplvm.")] = "full",
    gif: Annotated[
        Path | None, typer.Option(help="Also write a stick-figure animation (.gif or .mp4).")
    ] = None,
    json_out: Annotated[
        Path | None, typer.Option("--json", help="Also write the latent path, variance and controls as JSON.")
    ] = None,
    reset_every: Annotated[
        int | None,
        typer.Option(help="Re-derive the GRU state from the control context every K frames (0: never)."),
    ] = None,
    default: Annotated[
        str,
        typer.Option(
            help="Default control: own (the character's own latest states, the paper's) or hold "
            "(keep following the last trial target, or the start trial)."
        ),
    ] = "own",
    track_gain: Annotated[
        float,
        typer.Option(
            help="Beyond the paper: while following a trial, move each new state this fraction of "
            "the way to the trial's next state (0: DYN alone)."
        ),
    ] = 0.0,
    extrapolate: Annotated[
        bool,
        typer.Option(
            help="Accept speed targets outside the training trials' speeds (the blend is extrapolated; "
            "expect a worse gait)."
        ),
    ] = False,
    warp: Annotated[
        float,
        typer.Option(
            help="Beyond the paper: under a speed target, play the gait up to 1 +- WARP times "
            "faster or slower than DYN steps it, to meet speeds between the trained gaits (0: off).",
        ),
    ] = SpeedConfig.warp,
    track_warp: Annotated[
        float,
        typer.Option(
            help="Beyond the paper: while following a trial, play the gait up to 1 +- TRACK_WARP times "
            "faster or slower to keep the trial's speed (0: off).",
        ),
    ] = SpeedConfig.track_warp,
    own_warp: Annotated[
        float,
        typer.Option(
            help="Beyond the paper: under default control, play the gait up to 1 +- OWN_WARP times "
            "faster or slower to keep the speed of the gait last followed (the start trial's or the "
            "last target's; 0: off).",
        ),
    ] = SpeedConfig.own_warp,
    top_stride: Annotated[
        float,
        typer.Option(
            help="Beyond the paper: under a speed target the fastest trial cannot reach, lengthen the "
            "root's steps up to 1 + TOP_STRIDE times (0: off).",
        ),
    ] = SpeedConfig.top_stride,
    pace: Annotated[
        float,
        typer.Option(
            help="Beyond the paper: rescale each warped step towards the training trials' latent step "
            "length at that place, by (theirs / the network's) ** PACE (0: off, 1: their pace), so "
            "that the legs swing at the data's cadence.",
        ),
    ] = SpeedConfig.pace,
    cadence: Annotated[
        float,
        typer.Option(
            help="Beyond the paper: the gain (1/s) of a governor that rescales each warped step so that "
            "the gait phase goes round at the training trials' stride rate at the speed walked "
            "(0: off).",
        ),
    ] = SpeedConfig.cadence,
    blend: Annotated[
        str,
        typer.Option(
            help="Beyond the paper: how a speed between two trials' becomes control states: projections "
            "(the mean of the two trials' windows' Psi input projections), states (the mean of the windows' "
            "states, embedded again) or nearest (the window of the trial nearer in speed; the warp covers "
            "the rest).",
        ),
    ] = SpeedConfig.blend,
    align: Annotated[
        str,
        typer.Option(
            help="Beyond the paper: where a speed's two trials' windows sit: trail (at each trial's row "
            "whose pair of states, 0.1 s apart, lies nearest the character's last two such states), "
            "nearest (at the row nearest the character's state, the tracking recipe's rule) or phase "
            "(the second trial's at the gait phase of the first's row).",
        ),
    ] = SpeedConfig.align,
    track_align: Annotated[
        str,
        typer.Option(
            help="Beyond the paper: where a followed trial's window sits under the tracking recipe: trail "
            "(at the trial's row whose pair of states, 0.1 s apart, lies nearest the character's) or "
            "nearest (at the row nearest the character's state, the recipe's training rule).",
        ),
    ] = SpeedConfig.track_align,
    stay: Annotated[
        float,
        typer.Option(
            help="Beyond the paper, with --blend nearest: keep following the trial a speed-commanded "
            "character follows while the speed is within STAY (a fraction) of that trial's, instead "
            "of changing trials at every midpoint between two trials' speeds (0: off).",
        ),
    ] = SpeedConfig.stay,
    confine: Annotated[
        float | None,
        typer.Option(
            help="Beyond the paper: move each new latent state whose GP variance is above CONFINE times "
            "the prior variance back towards the nearest training latent until it is not (0: off; "
            "default 0.45 under the tracking recipe, off under the paper's).",
        ),
    ] = None,
    pose_gate: Annotated[
        float | None,
        typer.Option(
            help="Beyond the paper: let each part of the shown body (a joint's rotation, the root's "
            "tilt and height) move at most POSE_GATE times the training frames' 99.9th-percentile "
            "change from one frame to the next; the root's motion is not gated (0: off; default 1 "
            "under the tracking recipe, off under the paper's).",
        ),
    ] = None,
    joint_gate: Annotated[
        float | None,
        typer.Option(
            help="Beyond the paper: let no joint of the shown body move further in a frame, relative "
            "to the root, than JOINT_GATE times the training frames' largest move (their 99.9th "
            "percentile); the root's motion is not gated (0: off; default 1 under the tracking "
            "recipe, off under the paper's).",
        ),
    ] = None,
    foot_lock: Annotated[
        bool,
        typer.Option(
            help="Beyond the paper: lock the feet that stand on the ground (two-bone IK of the legs; "
            "root and latent path unchanged) in the BVH and animation written."
        ),
    ] = False,
    recipe: RecipeOpt = DEFAULT_RECIPE,
    device: Annotated[str, typer.Option(help="cpu or cuda.")] = "cpu",
) -> None:
    """Synthesize motion with default and target control (the paper's Algorithm 1)."""
    from .control.run import SynthesizeOptions, synthesize_run
    from .control.schedule import parse_control, parse_start
    from .control.synthesis import SynthesisConfig
    from .features.footlock import FootLockConfig

    _check_device(device)
    synthesis = SynthesisConfig(
        frames=frames,
        default=default,
        track_gain=track_gain,
        speed=SpeedConfig(
            extrapolate=extrapolate,
            warp=warp,
            track_warp=track_warp,
            own_warp=own_warp,
            top_stride=top_stride,
            pace=pace,
            cadence=cadence,
            blend=blend,
            align=align,
            track_align=track_align,
            stay=stay,
        ),
    )
    if reset_every is not None:
        synthesis = dataclasses.replace(synthesis, reset_every=reset_every)
    if confine is not None:
        synthesis = dataclasses.replace(synthesis, confine=confine)
    if pose_gate is not None:
        synthesis = dataclasses.replace(synthesis, pose_gate=pose_gate)
    if joint_gate is not None:
        synthesis = dataclasses.replace(synthesis, joint_gate=joint_gate)
    opts = SynthesizeOptions(
        run=run,
        start=parse_start(start),
        output=output,
        schedule=tuple(parse_control(c) for c in control or []),
        variant=variant,
        recipe=recipe,
        synthesis=synthesis,
        gif=gif,
        json=json_out,
        device=device,
        foot_lock=FootLockConfig() if foot_lock else None,
    )
    r = synthesize_run(opts)
    typer.echo(
        f"wrote {output}: {r.frames} frames ({r.seconds:.1f} s), forward speed {r.forward_speed:.2f} m/s, "
        f"stride {_fmt(r.stride_length, 2)} m / {_fmt(r.stride_period, 2)} s, "
        f"{r.off_manifold} frames off the manifold, walking for {r.stable_frames} frames, "
        f"foot skating {_fmt(r.foot_skating, 2)}"
        + (f" ({_fmt(r.foot_skating_unlocked, 2)} before the foot lock)" if opts.foot_lock else "")
        + (f", {r.confined} frames confined" if r.confine > 0 else "")
        + (f", {r.gated} frames' poses gated" if r.pose_gate > 0 or r.joint_gate > 0 else "")
        + (
            f"; commanded {r.commanded_speed:.2f} m/s at the end, "
            f"walked {r.walked_speed:.2f} m/s over the last 10 s"
            if math.isfinite(r.commanded_speed)
            else ""
        )
        + (
            f"; heading {r.heading:+.0f} deg over the last 0.5 s, commanded {r.commanded_heading:+.0f}"
            if math.isfinite(r.commanded_heading)
            else ""
        )
    )


@app.command()
def figures(
    run: Annotated[Path, typer.Argument(help="Run folder with a fitted manifold and a trained DYN.")],
    output: Annotated[
        Path | None, typer.Option("--output", "-o", help="Folder for the PNGs (default RUN/figures-VARIANT).")
    ] = None,
    variant: Annotated[str, typer.Option(help="Which trained DYN: full, no-attention or no-gplvm.")] = "full",
    recipe: RecipeOpt = DEFAULT_RECIPE,
    device: Annotated[str, typer.Option(help="cpu or cuda.")] = "cpu",
) -> None:
    """Fig. 3 (three syntheses: latent paths, knee height, pose strips), Fig. 5 (a transition),
    speed control, and on data with turning trials the turns and steering figures."""
    from .control.context import SynthesisContext
    from .control.figures import make_figures
    from .control.styles import TURN, of_kind
    from .control.synthesis import SynthesisConfig
    from .dynamics.run import dynamics_dir, load_trained
    from .evaluation.turning import turn_figures

    _check_device(device)
    trained = load_trained(run, variant, device, recipe)
    out = output if output is not None else run / f"figures-{dynamics_dir(run, variant, recipe).name[9:]}"
    ctx = SynthesisContext.for_trained(trained)
    for p in make_figures(ctx, out):
        typer.echo(f"wrote {p}")
    if of_kind(ctx.styles, (TURN,)):  # data that turns (CMU subject 16): heading control too
        for p in turn_figures(ctx, out, SynthesisConfig()):
            typer.echo(f"wrote {p}")


@app.command()
def reproduce(
    data: DataArg = None,
    data_opt: DataOpt = None,
    output: Annotated[Path, typer.Option("--output", "-o", help="Report folder.")] = Path("report"),
    profile: Annotated[
        str,
        typer.Option(
            help="paper (the paper's schedule, hours), quick (the same pipeline in minutes: numbers "
            "that only show it runs) or demo (one model of the tracking recipe trained long enough "
            "to be real, speed control measured and animated, about 5 minutes)."
        ),
    ] = "quick",
    seed: Annotated[int, typer.Option(help="Seed of every stage.")] = 0,
    device: Annotated[str, typer.Option(help="cpu or cuda.")] = "cpu",
    force: Annotated[
        bool,
        typer.Option(
            help="Start again: delete what an earlier reproduction wrote in REPORT (its own files only)."
        ),
    ] = False,
    recipe: Annotated[
        list[str] | None,
        typer.Option(
            help="Training recipe(s) to measure, repeatable (default: paper and tracking; the demo "
            "profile: tracking)."
        ),
    ] = None,
) -> None:
    """Fit, train the three variants (each with the paper's and the tracking recipe), run both
    experiments of the paper, write REPORT/report.md."""
    from .evaluation.reproduce import ReproduceOptions
    from .evaluation.reproduce import profile as make_profile
    from .evaluation.reproduce import reproduce as run_reproduce

    _check_device(device)
    recipes = tuple(recipe) if recipe else None
    opts = ReproduceOptions(
        out=output,
        data=_data_dir(data, data_opt),
        profile=profile,
        seed=seed,
        device=device,
        force=force,
        recipes=recipes,
    )
    # no live bar here: a line per stage and per epoch, and one per ~10 s of the fit, on stderr
    # whether it is a terminal or a log file
    t0 = time.perf_counter()
    iterations = _fit_iterations(make_profile(profile, seed, device).gplvm)
    fit_lines = PlainProgress(" " * 12 + "fit", err=True)

    def stage(name: str) -> None:
        typer.echo(f"[{time.perf_counter() - t0:7.1f} s] {name}", err=True)

    def epoch(variant: str, e: EpochLog, total: int) -> None:
        typer.echo(
            f"{' ' * 12}train {variant}: epoch {e.epoch}/{total}, "
            f"train {e.train_loss:.4f} val {e.val_loss:.4f}",
            err=True,
        )

    on_fit = _fit_reporter(
        lambda done, figures, milestone: fit_lines.line(f"{done}/{iterations} it, {figures}", milestone)
    )
    path = run_reproduce(opts, stage, epoch, on_fit)
    typer.echo(f"wrote {path}")


@app.command()
def serve(
    run: Annotated[Path, typer.Argument(help="Run folder (fit + train).")],
    host: Annotated[
        str, typer.Option(help="Address to listen on (loopback unless told otherwise).")
    ] = "127.0.0.1",
    port: Annotated[int, typer.Option(help="Port to listen on (0: any free one).")] = 8000,
    characters_max: Annotated[int, typer.Option(help="Characters per session.")] = 16,
    sessions_max: Annotated[int, typer.Option(help="Sessions (browser tabs) at once.")] = 64,
    characters_total_max: Annotated[
        int, typer.Option(help="Characters of all sessions together (what the machine steps at 60 Hz).")
    ] = 64,
    record: Annotated[
        Path | None,
        typer.Option(help="Save every character shown as BVH when it leaves (out.bvh, out_2.bvh, ...)."),
    ] = None,
    recipe: Annotated[str, typer.Option(help="Trained recipe to drive: tracking or paper.")] = "tracking",
    device: Annotated[str, typer.Option(help="cpu or cuda.")] = "cpu",
    web: Annotated[
        Path | None, typer.Option(help="The page's folder (default: the repository's web/).")
    ] = None,
) -> None:
    """Live control in the browser: a local web server streaming characters you steer."""
    from .errors import MotionManifoldError
    from .server.app import serve as run_server
    from .server.options import ServerOptions

    _check_device(device)
    for name, value in (
        ("--characters-max", characters_max),
        ("--sessions-max", sessions_max),
        ("--characters-total-max", characters_total_max),
    ):
        if value < 1:
            raise MotionManifoldError(f"{name} must be >= 1, got {value}")
    if not 0 <= port < 65536:
        raise MotionManifoldError(f"--port must be in 0-65535, got {port}")
    opts = ServerOptions(
        host=host,
        port=port,
        characters_max=characters_max,
        sessions_max=sessions_max,
        characters_total_max=characters_total_max,
        record=record,
        device=device,
        recipe=recipe,
    )
    run_server(run, opts, web)


def _check_device(device: str) -> None:
    from .devices import check_device

    check_device(device)


def main() -> None:
    try:
        app()
    except MotionManifoldError as e:
        typer.echo(f"motionmanifold: error: {e}", err=True)
        sys.exit(2)
    except OSError as e:  # a file system refusal (permissions, disk full) is the user's to fix
        where = f": {e.filename}" if e.filename else ""
        typer.echo(f"motionmanifold: error: {e.strerror or e}{where}", err=True)
        sys.exit(2)
    except KeyboardInterrupt:
        typer.echo("motionmanifold: interrupted", err=True)
        sys.exit(130)
