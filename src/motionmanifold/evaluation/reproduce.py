"""``motionmanifold reproduce``: the paper's experiments from one command.

Stages: fit the manifold; train the three variants (full, no-attention, no-gplvm); for each, the
stabilization and transition experiments and the motion-quality measures; the figures; and
``REPORT/report.md``. A stage whose output is already in REPORT (made with the same options) is
not redone, so an interrupted reproduction continues where it stopped; a finished report is not
overwritten without ``force``. ``force`` starts again from nothing, but deletes only the files a
reproduction writes (:func:`written_files`); a folder that holds other files and no reproduction is
refused, with or without ``force``, so that ``-o`` pointed at the wrong folder loses nothing.
"""

from __future__ import annotations

import json
import time
from collections.abc import Callable
from dataclasses import asdict, dataclass, field, replace
from pathlib import Path

import numpy as np
import torch

from ..control.context import SynthesisContext
from ..control.figures import FigureOptions, make_figures
from ..control.matching import MatchingConfig
from ..control.speed import SpeedMap
from ..control.styles import speed_trials, trial_styles
from ..control.synthesis import SynthesisConfig, path_variance
from ..dynamics.config import RECIPES, VARIANTS, NetworkConfig, TrackingConfig, TrainConfig, recipe_config
from ..dynamics.run import TRAIN_FILES, TrainOptions, dynamics_dir, load_trained, train_run
from ..dynamics.train import CHECKPOINT, MODEL, EpochLog
from ..errors import MotionManifoldError
from ..features.frames import PoseFrames
from ..fileio import atomic_write_json, remove_written
from ..manifold.gplvm import GPLVMConfig, IterationLog
from ..manifold.io import load_manifold
from ..manifold.run import MANIFOLD_FILE, FitOptions, fit_run
from ..manifold.settings import AUTO_INDUCING, AUTO_SPARSE_FRAMES
from ..provenance import provenance
from .experiments import (
    Stabilization,
    StabilizationConfig,
    Transition,
    TransitionConfig,
    TrialLabeller,
    stabilization,
    transition,
)
from .metrics import forward_speed, motion_quality, npss
from .report import REPORT, REPORT_FILES, write_report
from .speed import SpeedExperimentConfig, dyn_synthesizer, matching_synthesizer, speed_experiment
from .steering import RealGait
from .types import Profile, VariantResult

PLAN = "reproduce.json"
FIGURES = "figures"
# what fit_run writes into its run folder (manifold/run.py) and make_figures into FIGURES
# (control/figures.py): the files of a reproduction that come from those stages
FIT_FILES = (MANIFOLD_FILE, "config.json", "fit_log.csv", "manifold.png")
FIGURE_FILES = ("fig3_stabilization.png", "fig5_transition.png", "speed_control.png", "speed_change.gif")


def profile(name: str, seed: int = 0, device: str = "cpu") -> Profile:
    """``paper``: the paper's schedule and experiment sizes; ``quick``: the same pipeline in a few
    minutes (a shorter fit, 3 epochs, fewer and shorter syntheses); ``demo``: `make demo`'s."""
    if name == "paper":
        return Profile(
            "paper",
            GPLVMConfig(seed=seed, device=device),
            TrainConfig(seed=seed, device=device),
            StabilizationConfig(seed=seed),
            TransitionConfig(seed=seed),
            FigureOptions(),
            recipe_config("tracking", seed=seed, device=device),
        )
    if name == "quick":
        return Profile(
            "quick",
            GPLVMConfig(seed=seed, device=device, max_iters=30, warm_start_iters=100),
            TrainConfig(seed=seed, device=device, epochs=3),
            StabilizationConfig(seed=seed, phases=1, frames=400),
            TransitionConfig(seed=seed, samples=60, after=100),
            FigureOptions(overview_frames=300, transition_frames=300),
            recipe_config(
                "tracking",
                seed=seed,
                device=device,
                epochs=2,
                tracking=TrackingConfig(horizon=20, samples_per_epoch=128),
            ),
            SpeedExperimentConfig(step=0.2, frames=900, tail=300),
        )
    if name == "demo":
        # the product in about five minutes: the quick profile's fit and experiment sizes, one
        # model trained long enough to be real (the validation loss of the tracking recipe bottoms
        # out near epoch 20; 512 rollouts per epoch instead of 2,048 keep it to ~2 minutes here),
        # speed control measured every 0.1 m/s, shown and animated
        quick = profile("quick", seed, device)
        return replace(
            quick,
            name="demo",
            figures=replace(quick.figures, speed_gif=True),
            tracking=recipe_config(
                "tracking",
                seed=seed,
                device=device,
                epochs=20,
                tracking=TrackingConfig(samples_per_epoch=512),
            ),
            speed=replace(quick.speed, step=0.1),
            recipes=("tracking",),
            variants=("full",),
        )
    raise MotionManifoldError(f"--profile must be paper, quick or demo, got {name!r}")


@dataclass(frozen=True)
class ReproduceOptions:
    out: Path
    data: Path | None = None
    profile: str = "quick"
    seed: int = 0
    device: str = "cpu"
    force: bool = False
    variants: tuple[str, ...] | None = None  # None: the profile's (every variant but for the demo)
    recipes: tuple[str, ...] | None = None  # each variant is trained and measured with each recipe
    network: NetworkConfig = field(default_factory=NetworkConfig)

    def __post_init__(self) -> None:
        for r in self.recipes or ():
            if r not in RECIPES:
                raise MotionManifoldError(f"--recipe must be one of {', '.join(RECIPES)}, got {r!r}")


Stage = Callable[[str], None]
# (variant, the epoch just done, epochs in all)
EpochProgress = Callable[[str, EpochLog, int], None]


def written_files() -> tuple[str, ...]:
    """Every file a reproduction writes, relative to REPORT: what ``force`` deletes."""
    dyn = tuple(
        str(dynamics_dir(Path(), v, r) / name) for v in VARIANTS for r in RECIPES for name in TRAIN_FILES
    )
    figures = tuple(f"{figures_dir(r)}/{f}" for r in RECIPES for f in FIGURE_FILES)
    return (PLAN, *REPORT_FILES, *FIT_FILES, *figures, *dyn)


def figures_dir(recipe: str) -> str:
    return FIGURES if recipe == "paper" else f"{FIGURES}-{recipe}"


def row_name(variant: str, recipe: str) -> str:
    """A result's name in the report: the variant, and the recipe where it is not the paper's."""
    return variant if recipe == "paper" else f"{variant}, {recipe}"


def is_reproduction(out: Path) -> bool:
    """Whether ``out`` holds a reproduction's plan, the first file a reproduction writes."""
    try:
        found = json.loads((out / PLAN).read_text())
    except (OSError, ValueError):
        return False
    return isinstance(found, dict) and isinstance(found.get("plan"), dict)


def prepare_folder(out: Path, force: bool) -> None:
    """Make ``out`` ready for a reproduction: create it, or continue the one it holds, or, with
    ``force``, delete what an earlier reproduction wrote there (its files only)."""
    if out.exists() and not out.is_dir():
        raise MotionManifoldError(f"{out} is a file; give -o a folder")
    if out.is_dir() and not is_reproduction(out) and any(out.iterdir()):
        # not ours to write into (a reproduction would overwrite config.json and the like) nor
        # to clear: the user's own files are never deleted, so --force does not help here either
        raise MotionManifoldError(
            f"{out} holds other files and no reproduction ({PLAN}); give -o a new or empty folder"
        )
    if (out / REPORT).exists() and not force:
        raise MotionManifoldError(f"{out} holds a finished report; pass --force to make it again")
    if force:
        remove_written(out, written_files())
    out.mkdir(parents=True, exist_ok=True)


def reproduce(
    opts: ReproduceOptions,
    stage: Stage | None = None,
    on_epoch: EpochProgress | None = None,
    on_fit: Callable[[IterationLog], None] | None = None,
) -> Path:
    """Run every stage into ``opts.out``; ``stage`` hears the name of each stage as it starts,
    ``on_epoch`` each training epoch, ``on_fit`` each iteration of the manifold fit."""
    say = stage or (lambda _: None)
    prof = profile(opts.profile, opts.seed, opts.device)
    recipes = opts.recipes or prof.recipes or RECIPES
    variants = opts.variants or prof.variants or VARIANTS
    out = opts.out
    prepare_folder(out, opts.force)
    plan = {
        "profile": prof.name,
        "seed": opts.seed,
        "gplvm": prof.gplvm.as_dict(),
        "train": {r: prof.train_for(r).as_dict() for r in recipes},
    }
    plan_file = out / PLAN
    if plan_file.exists() and json.loads(plan_file.read_text()).get("plan") != json.loads(
        json.dumps(plan, default=str)
    ):
        raise MotionManifoldError(
            f"{out} holds a reproduction with other options; pass --force or another -o"
        )
    atomic_write_json(plan_file, {"plan": plan, "provenance": provenance()})
    timings: dict[str, float] = {}  # stages that ran; reused ones are listed apart
    reused: list[str] = []

    t0 = time.perf_counter()
    if (out / MANIFOLD_FILE).exists():
        # a profile that leaves the inducing points to the data accepts the sparse fit that `fit`
        # makes above AUTO_SPARSE_FRAMES
        auto = ("inducing",) if prof.gplvm.inducing is None and _made_sparse(out) else ()
        _check_made_with(out / "config.json", "gplvm", prof.gplvm.as_dict(), ignore=("device", *auto))
        reused.append("fit")
    else:
        say("fit the manifold")
        # as `fit` does: a sparse model above AUTO_SPARSE_FRAMES (subject 16), exact below (07)
        fit = FitOptions(
            out=out, data=opts.data, gplvm=prof.gplvm, force=True, sparse_above=AUTO_SPARSE_FRAMES
        )
        fit_run(fit, on_fit)
        timings["fit"] = time.perf_counter() - t0
    runs = [(r, v) for r in recipes for v in variants]
    for r, v in runs:
        t0 = time.perf_counter()
        folder = dynamics_dir(out, v, r)
        net = replace(opts.network, variant=v)
        cfg = prof.train_for(r)
        name = row_name(v, r)
        if (folder / MODEL).exists():
            _check_made_with(folder / "config.json", "train", cfg.as_dict(), ignore=("device",))
            _check_made_with(folder / "config.json", "network", asdict(net))
            reused.append(f"train {name}")
        else:
            say(f"train {name} ({cfg.epochs} epochs)")
            train_run(
                TrainOptions(run=out, network=net, train=cfg, resume=(folder / CHECKPOINT).exists()),
                progress=_epoch_reporter(on_epoch, name, cfg.epochs),
            )
            timings[f"train {name}"] = time.perf_counter() - t0

    manifold = load_manifold(out / MANIFOLD_FILE, device=opts.device)
    frames = manifold.frames
    labeller = TrialLabeller(frames.Y, frames.bounds, opts.device)
    # the speed-control measures' reference and range, the same for every controller
    real = RealGait.of_frames(frames)
    # the range of speed control: its trials' (the straight ones where some turn or stop), and
    # the slowest and fastest of them as the starts
    chosen = speed_trials(trial_styles(frames), frames.speeds)
    blended = SpeedMap.of([frames.speeds[k] for k in chosen], chosen)  # as SynthesisContext.speeds
    speeds = (blended.low, blended.high)
    ends = (frames.names[blended.tracks[0]], frames.names[blended.tracks[-1]])
    results: list[VariantResult] = []
    for r, v in runs:
        t0 = time.perf_counter()
        name = row_name(v, r)
        say(f"evaluate {name}")
        ctx, result = evaluate_variant(
            out, v, labeller, prof.stabilization, prof.transition, opts.device, recipe=r
        )
        timings[f"evaluate {name}"] = time.perf_counter() - t0
        if v == "full":
            t0 = time.perf_counter()
            say(f"speed control ({r})")
            synth = dyn_synthesizer(ctx, SynthesisConfig())
            result = replace(
                result, speed_control=speed_experiment(frames, real, synth, speeds, prof.speed, ends)
            )
            timings[f"speed control ({r})"] = time.perf_counter() - t0
            t0 = time.perf_counter()
            say(f"figures 3 and 5 ({r})")
            make_figures(ctx, out / figures_dir(r), prof.figures)
            timings[f"figures 3 and 5 ({r})"] = time.perf_counter() - t0
        results.append(result)
    # the baseline a game developer would use, under the same speed commands and measures
    t0 = time.perf_counter()
    say("speed control (motion matching)")
    matching = matching_synthesizer(frames, MatchingConfig())
    baselines = {
        "motion matching (baseline)": speed_experiment(frames, real, matching, speeds, prof.speed, ends)
    }
    timings["speed control (motion matching)"] = time.perf_counter() - t0
    say("write the report")
    reference = _reference(frames)
    path = write_report(
        out, prof, results, reference, labeller.sigma, timings, manifold, reused, opts.network, baselines
    )
    return path


def _made_sparse(out: Path) -> bool:
    """Whether the run's fit chose the automatic sparse model (AUTO_INDUCING points)."""
    try:
        found = json.loads((out / "config.json").read_text()).get("gplvm", {})
    except (OSError, ValueError, AttributeError):
        return False
    return isinstance(found, dict) and found.get("inducing") == AUTO_INDUCING


def _check_made_with(
    config: Path, key: str, expected: dict[str, object], ignore: tuple[str, ...] = ()
) -> None:
    """Refuse to reuse a stage made with other options than this reproduction's."""
    try:
        found = json.loads(config.read_text()).get(key)
    except (OSError, ValueError):
        found = None
    want = json.loads(json.dumps(expected, default=str))
    if isinstance(found, dict):
        found = {k: v for k, v in found.items() if k not in ignore}
        want = {k: v for k, v in want.items() if k not in ignore}
    if found != want:
        raise MotionManifoldError(
            f"{config.parent}: made with other {key} options than this profile; pass --force or another -o"
        )


def evaluate_variant(
    run: Path,
    variant: str,
    labeller: TrialLabeller,
    stab_cfg: StabilizationConfig,
    trans_cfg: TransitionConfig,
    device: str = "cpu",
    recipe: str = "paper",
) -> tuple[SynthesisContext, VariantResult]:
    """Both experiments and the quality measures for the trained ``variant`` of RUN."""
    trained = load_trained(run, variant, device, recipe)
    ctx = SynthesisContext.for_trained(trained)
    stab = stabilization(ctx, labeller, stab_cfg)
    trans = transition(ctx, labeller, trans_cfg)
    return ctx, _variant_result(row_name(variant, recipe), ctx, stab, trans, trained.log[-1].val_loss)


def _epoch_reporter(
    on_epoch: EpochProgress | None, variant: str, epochs: int
) -> Callable[[EpochLog], None] | None:
    if on_epoch is None:
        return None
    report = on_epoch
    return lambda e: report(variant, e, epochs)


def _variant_result(
    v: str, ctx: SynthesisContext, stab: Stabilization, trans: Transition, val_loss: float
) -> VariantResult:
    f = ctx.latent.frames
    quality = []
    n_scores = []
    for i, b in enumerate(stab.initial):
        m = f.decode(stab.poses[i])
        quality.append(motion_quality(m))
        lo, hi = f.bounds[b], f.bounds[b + 1]
        n = min(hi - lo, stab.poses.shape[1])
        n_scores.append(npss(f.Y[lo : lo + n], stab.poses[i, :n]))
    speed_err = []
    for i, (_, q) in enumerate(trans.pairs):
        m = f.decode(trans.poses[i])
        speed_err.append(abs(forward_speed(m, last=60) - f.speeds[q]) / f.speeds[q])
    with np.errstate(all="ignore"):
        return VariantResult(
            variant=v,
            stabilization=stab,
            transition=trans,
            foot_skating=float(np.nanmean([q.foot_skating for q in quality])),
            jerk=float(np.nanmean([q.jerk for q in quality])),
            npss=float(np.nanmean(n_scores)),
            variance=float(
                np.mean(path_variance(ctx.latent.decoder, torch.as_tensor(stab.latents, device=ctx.device)))
            ),
            speed_error=float(np.mean(speed_err)) if speed_err else float("nan"),
            val_loss=val_loss,
        )


def _reference(frames: PoseFrames) -> dict[str, float]:
    """The motion-quality measures of the real trials, the row every variant is read against.
    NPSS of a trial against itself is 0 by definition; the real row's NPSS is instead each trial's
    first half against its second half (mean over trials): how far real walking's spectrum drifts
    within one trial, the level below which a synthesis cannot be told from the data."""
    q = [motion_quality(frames.decode_trial(n)) for n in frames.names]
    halves = []
    for lo, hi in zip(frames.bounds[:-1], frames.bounds[1:], strict=True):
        h = (hi - lo) // 2
        halves.append(npss(frames.Y[lo : lo + h], frames.Y[lo + h : lo + 2 * h]))
    with np.errstate(all="ignore"):
        return {
            "foot_skating": float(np.nanmean([x.foot_skating for x in q])),
            "jerk": float(np.nanmean([x.jerk for x in q])),
            "npss": float(np.nanmean(halves)),
        }
