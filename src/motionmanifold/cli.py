"""The ``motionmanifold`` command line: parses arguments and calls the library, nothing more.

User errors print one line to stderr and exit with code 2.
"""

from __future__ import annotations

import dataclasses
import json
import math
import sys
from pathlib import Path
from typing import Annotated

import typer

from .errors import MotionManifoldError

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


def _data_dir(data: Path | None, data_opt: Path | None) -> Path | None:
    if data is not None and data_opt is not None and data != data_opt:
        raise typer.BadParameter("give the data folder once, as DATA or as --data")
    return data if data is not None else data_opt


def _fmt(x: float, digits: int) -> str:
    return "-" if math.isnan(x) else f"{x:.{digits}f}"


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
    inducing: Annotated[int | None, typer.Option(help="Sparse model with M inducing points.")] = None,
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
    dims: Annotated[tuple[int, int], typer.Option(help="Latent dims to plot (0-based).")] = (0, 1),
    force: Annotated[bool, typer.Option(help="Overwrite a run that already holds a manifold.")] = False,
) -> None:
    """Fit the GPLVM manifold to the pose frames (paper Section 2.1); writes RUN/."""
    from rich.progress import BarColumn, Progress, TextColumn, TimeElapsedColumn

    from .manifold.gplvm import GPLVMConfig
    from .manifold.run import FitOptions, fit_run

    _check_device(device)
    cfg = GPLVMConfig(
        latent_dim=latent_dim,
        max_iters=iters,
        inducing=inducing,
        seed=seed,
        device=device,
        back_constraint_basis=back_constraint,
    )
    if smoothness is not None:
        cfg = dataclasses.replace(cfg, temporal_smoothness=smoothness)
    opts = FitOptions(
        out=output, data=_data_dir(data, data_opt), fps=fps, force=force, plot_dims=dims, gplvm=cfg
    )
    with Progress(
        TextColumn("fit"),
        BarColumn(),
        TextColumn("{task.completed}/{task.total} it"),
        TextColumn("objective {task.fields[objective]}"),
        TimeElapsedColumn(),
        transient=False,
    ) as bar:
        warm = cfg.inducing is None and cfg.back_constraint_basis == 0 and cfg.warm_start_stride > 1
        task = bar.add_task("fit", total=iters + (cfg.warm_start_iters if warm else 0), objective="-")
        manifold = fit_run(
            opts, lambda h: bar.update(task, completed=h.iteration, objective=f"{h.objective:.1f}")
        )
    m = manifold.model
    typer.echo(
        f"wrote {output}: {m.X.shape[0]} frames -> d={latent_dim}, objective {m.objective:.1f}, "
        f"{m.fit_seconds:.1f} s" + (f", jitter {m.jitter:.2g}" if m.jitter else "")
    )


@app.command()
def train(
    run: Annotated[Path, typer.Argument(help="Run folder holding a fitted manifold (from `fit`).")],
    variant: Annotated[str, typer.Option(help="full, no-attention or no-gplvm.")] = "full",
    epochs: Annotated[int, typer.Option(help="Epochs (the paper: 200).")] = 200,
    batch_size: Annotated[int, typer.Option(help="Windows per batch.")] = 32,
    lr: Annotated[float, typer.Option(help="Adam learning rate (x0.95 after each epoch).")] = 1e-4,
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
    device: Annotated[str, typer.Option(help="cpu or cuda.")] = "cpu",
    seed: Annotated[int, typer.Option(help="Seed (weights, shuffling, dropout).")] = 0,
    resume: Annotated[
        bool, typer.Option(help="Continue an interrupted training from its checkpoint.")
    ] = False,
    force: Annotated[bool, typer.Option(help="Start again over a finished or unfinished training.")] = False,
) -> None:
    """Train the dynamics network DYN on a fitted manifold (paper Section 2.2)."""
    from rich.progress import BarColumn, Progress, TextColumn, TimeElapsedColumn

    from .dynamics.config import NetworkConfig, TrainConfig
    from .dynamics.run import TrainOptions, train_run
    from .errors import MotionManifoldError

    _check_device(device)
    if predict not in ("delta", "state"):
        raise MotionManifoldError(f"--predict must be delta or state, got {predict!r}")
    net = NetworkConfig(variant=variant, n_control=n_control, predict_delta=predict == "delta")
    cfg = TrainConfig(
        epochs=epochs,
        batch_size=batch_size,
        lr=lr,
        rollout=rollout,
        seed=seed,
        device=device,
    )
    if input_noise is not None:
        cfg = dataclasses.replace(cfg, input_noise=input_noise)
    opts = TrainOptions(run=run, network=net, train=cfg, resume=resume, force=force)
    with Progress(
        TextColumn(f"train {variant}"),
        BarColumn(),
        TextColumn("epoch {task.completed}/{task.total}"),
        TextColumn("{task.fields[losses]}"),
        TimeElapsedColumn(),
    ) as bar:
        task = bar.add_task("train", total=epochs, losses="")
        out = train_run(
            opts,
            progress=lambda e: bar.update(
                task, completed=e.epoch, losses=f"train {e.train_loss:.4f} val {e.val_loss:.4f}"
            ),
        )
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
        typer.Option(help="FRAME:TARGET+COUNT, e.g. 100:07_12+20 (a trial or a latent point); repeatable."),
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
    device: Annotated[str, typer.Option(help="cpu or cuda.")] = "cpu",
) -> None:
    """Synthesize motion with default and target control (the paper's Algorithm 1)."""
    from .control.run import SynthesizeOptions, synthesize_run
    from .control.schedule import parse_control, parse_start
    from .control.synthesis import SynthesisConfig

    _check_device(device)
    opts = SynthesizeOptions(
        run=run,
        start=parse_start(start),
        output=output,
        schedule=tuple(parse_control(c) for c in control or []),
        variant=variant,
        synthesis=SynthesisConfig(frames=frames)
        if reset_every is None
        else SynthesisConfig(frames=frames, reset_every=reset_every),
        gif=gif,
        json=json_out,
        device=device,
    )
    r = synthesize_run(opts)
    typer.echo(
        f"wrote {output}: {r.frames} frames ({r.seconds:.1f} s), forward speed {r.forward_speed:.2f} m/s, "
        f"stride {_fmt(r.stride_length, 2)} m / {_fmt(r.stride_period, 2)} s, "
        f"{r.off_manifold} frames off the manifold, walking for {r.stable_frames} frames"
    )


@app.command()
def figures(
    run: Annotated[Path, typer.Argument(help="Run folder with a fitted manifold and a trained DYN.")],
    output: Annotated[
        Path | None, typer.Option("--output", "-o", help="Folder for the PNGs (default RUN/figures-VARIANT).")
    ] = None,
    variant: Annotated[str, typer.Option(help="Which trained DYN: full, no-attention or no-gplvm.")] = "full",
    device: Annotated[str, typer.Option(help="cpu or cuda.")] = "cpu",
) -> None:
    """Fig. 3 (three syntheses: latent paths, knee height, pose strips) and Fig. 5 (a transition)."""
    from .control.figures import make_figures
    from .control.synthesis import SynthesisContext
    from .dynamics.run import load_trained

    _check_device(device)
    trained = load_trained(run, variant, device)
    out = output if output is not None else run / f"figures-{variant}"
    for p in make_figures(SynthesisContext(trained.model, trained.latent), out):
        typer.echo(f"wrote {p}")


@app.command()
def reproduce(
    data: DataArg = None,
    data_opt: DataOpt = None,
    output: Annotated[Path, typer.Option("--output", "-o", help="Report folder.")] = Path("report"),
    profile: Annotated[
        str, typer.Option(help="paper (the paper's schedule, hours) or quick (the same pipeline in minutes).")
    ] = "quick",
    seed: Annotated[int, typer.Option(help="Seed of every stage.")] = 0,
    device: Annotated[str, typer.Option(help="cpu or cuda.")] = "cpu",
    force: Annotated[bool, typer.Option(help="Make a finished report again.")] = False,
) -> None:
    """Fit, train the three variants, run both experiments of the paper, write REPORT/report.md."""
    from .evaluation.reproduce import ReproduceOptions
    from .evaluation.reproduce import reproduce as run_reproduce

    _check_device(device)
    opts = ReproduceOptions(
        out=output, data=_data_dir(data, data_opt), profile=profile, seed=seed, device=device, force=force
    )
    import time

    t0 = time.perf_counter()

    def stage(name: str) -> None:
        typer.echo(f"[{time.perf_counter() - t0:7.1f} s] {name}", err=True)

    def epoch(variant: str, e: int, total: int) -> None:
        if e == total or e % max(1, total // 10) == 0:
            typer.echo(f"            train {variant}: epoch {e}/{total}", err=True)

    path = run_reproduce(opts, stage, epoch)
    typer.echo(f"wrote {path}")


def _check_device(device: str) -> None:
    import torch

    from .errors import MotionManifoldError

    if device not in ("cpu", "cuda") and not device.startswith("cuda:"):
        raise MotionManifoldError(f"--device must be cpu or cuda, got {device!r}")
    if device.startswith("cuda") and not torch.cuda.is_available():
        raise MotionManifoldError("--device cuda: no CUDA device is available here")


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
