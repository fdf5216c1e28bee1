"""``motionmanifold train RUN``: trains DYN on the manifold fitted in RUN and writes
RUN/dynamics-<variant>/: ``checkpoint.pt`` (every epoch), ``model.pt`` (when done),
``losses.csv``, ``losses.png`` and ``config.json`` (options, versions, data hashes)."""

from __future__ import annotations

from collections.abc import Callable
from dataclasses import asdict, dataclass, field
from pathlib import Path

import torch

from ..errors import MotionManifoldError
from ..fileio import atomic_write_csv, atomic_write_json, remove_written
from ..manifold.io import load_manifold
from ..manifold.run import MANIFOLD_FILE
from ..provenance import provenance
from ..viz.loss_plot import plot_losses
from .config import NetworkConfig, TrainConfig
from .latent import LatentSpace
from .network import DYN
from .train import CHECKPOINT, MODEL, EpochLog, load_checkpoint, train

# every file train_run writes into RUN/dynamics-<variant>: all that --force may delete there
TRAIN_FILES = (CHECKPOINT, MODEL, "losses.csv", "losses.png", "config.json")


@dataclass(frozen=True)
class TrainOptions:
    run: Path
    network: NetworkConfig = field(default_factory=NetworkConfig)
    train: TrainConfig = field(default_factory=TrainConfig)
    resume: bool = False
    force: bool = False


def dynamics_dir(run: Path, variant: str, recipe: str = "paper") -> Path:
    """RUN/dynamics-VARIANT for the paper's recipe (the reproduction's folders), and
    RUN/dynamics-VARIANT-RECIPE for another recipe, so that both can live in one run."""
    return run / (f"dynamics-{variant}" if recipe == "paper" else f"dynamics-{variant}-{recipe}")


def train_run(
    opts: TrainOptions,
    progress: Callable[[EpochLog], None] | None = None,
    batch_progress: Callable[[int, int, float], None] | None = None,
) -> Path:
    manifold_file = opts.run / MANIFOLD_FILE
    if not manifold_file.is_file():
        raise MotionManifoldError(
            f"{opts.run}: no {MANIFOLD_FILE}; run `motionmanifold fit -o {opts.run}` first"
        )
    out = dynamics_dir(opts.run, opts.network.variant, opts.train.recipe)
    if opts.force:
        # only the training's own files: whatever else the user keeps in the folder stays
        remove_written(out, TRAIN_FILES)
    elif (out / MODEL).exists():
        raise MotionManifoldError(f"{out} holds a finished training; pass --force to train it again")
    elif (out / CHECKPOINT).exists() and not opts.resume:
        raise MotionManifoldError(
            f"{out} holds an unfinished training; pass --resume to continue it or --force"
        )
    manifold = load_manifold(manifold_file, device=opts.train.device)
    latent = LatentSpace.from_manifold(manifold, "pca" if opts.network.variant == "no-gplvm" else "gplvm")
    out.mkdir(parents=True, exist_ok=True)
    record: dict[str, object] = {
        "stage": "dynamics",
        "status": "running",
        "network": asdict(opts.network),
        "train": opts.train.as_dict(),
        "latent": latent.kind,
        "manifold": {"file": str(manifold_file), "pose_hash": manifold.data_hash()},
        "data_hashes": manifold.frames.hashes,
        "provenance": provenance(),
    }
    atomic_write_json(out / "config.json", record)
    _, log = train(latent, opts.network, opts.train, out, opts.resume, progress, batch_progress)
    _write_csv(out / "losses.csv", log)
    plot_losses(log, out / "losses.png", title=f"DYN ({opts.network.variant}) on {opts.run.name}")
    record.update(
        status="done",
        result={
            "epochs": len(log),
            "final": asdict(log[-1]),
            "seconds": sum(e.seconds for e in log),
        },
    )
    atomic_write_json(out / "config.json", record)
    return out


def _write_csv(path: Path, log: list[EpochLog]) -> None:
    atomic_write_csv(path, list(asdict(log[0])), (list(asdict(e).values()) for e in log))


@dataclass(frozen=True, eq=False)
class TrainedDynamics:
    """A finished training of RUN/dynamics-<variant>, ready for synthesis."""

    model: DYN
    latent: LatentSpace
    network: NetworkConfig
    log: list[EpochLog]
    folder: Path
    train: TrainConfig

    @property
    def recipe(self) -> str:
        return self.train.recipe


def load_trained(
    run: Path, variant: str = "full", device: str = "cpu", recipe: str = "paper"
) -> TrainedDynamics:
    """The trained DYN of RUN and the latent space it steps in; refuses an unfinished training, a
    model from another version, or one trained on another manifold than RUN's."""
    folder = dynamics_dir(run, variant, recipe)
    flag = "" if recipe == "paper" else f" --recipe {recipe}"
    manifold_file = run / MANIFOLD_FILE
    if not manifold_file.is_file():
        raise MotionManifoldError(f"{run}: no {MANIFOLD_FILE}; is this a motionmanifold run folder?")
    if not (folder / MODEL).is_file():
        if (folder / CHECKPOINT).is_file():
            raise MotionManifoldError(
                f"{folder}: training is unfinished; "
                f"run `motionmanifold train {run} --variant {variant}{flag} --resume`"
            )
        raise MotionManifoldError(
            f"{folder}: no trained model; run `motionmanifold train {run} --variant {variant}{flag}`"
        )
    payload = load_checkpoint(folder / MODEL)
    manifold = load_manifold(manifold_file, device=device)
    try:
        net = NetworkConfig(**payload["network"])  # type: ignore[arg-type]
        cfg = TrainConfig.from_dict(payload["train"])  # type: ignore[arg-type]
    except TypeError as e:
        raise MotionManifoldError(f"{folder / MODEL}: options of another version ({e})") from None
    latent = LatentSpace.from_manifold(manifold, str(payload["latent_kind"]))
    if payload.get("latent_hash") != latent.fingerprint():
        raise MotionManifoldError(f"{folder / MODEL}: trained on another manifold than {manifold_file}")
    if (latent.dim, latent.pose_dim) != (payload["latent_dim"], payload["pose_dim"]):
        raise MotionManifoldError(f"{folder / MODEL}: made for a latent space of another shape than {run}'s")
    model = DYN(latent.dim, latent.pose_dim, net)
    try:
        model.load_state_dict(payload["model"])  # type: ignore[arg-type]
    except RuntimeError as e:
        raise MotionManifoldError(
            f"{folder / MODEL}: weights do not fit the network ({str(e).splitlines()[0]})"
        ) from None
    model = model.to(torch.device(device)).eval()
    log = [EpochLog(**e) for e in payload["log"]]  # type: ignore[attr-defined]
    return TrainedDynamics(model, latent, net, log, folder, cfg)
