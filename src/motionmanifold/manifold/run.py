"""``motionmanifold fit``: the process around the model. Reads the data, fits, and writes RUN/:

- ``manifold.npz``  the fitted manifold (see :mod:`.io`)
- ``config.json``   options, kernel, objective, jitter, timings, versions, data hashes
- ``fit_log.csv``   objective per iteration
- ``manifold.png``  the latent space over its GP variance
"""

from __future__ import annotations

import logging
from collections.abc import Callable
from dataclasses import dataclass, field, replace
from pathlib import Path

import numpy as np

from ..errors import MotionManifoldError
from ..features.frames import PoseFrames
from ..fileio import atomic_write_csv, atomic_write_json
from ..mocap.dataset import MocapDataset, load_dataset
from ..provenance import provenance
from ..viz.manifold_plot import plot_manifold
from .gplvm import GPLVMConfig, IterationLog, fit_gplvm
from .io import Manifold, save_manifold
from .quality import collapsed_dims, lengthscale_spread
from .settings import AUTO_INDUCING, COLLAPSE_RATIO

MANIFOLD_FILE = "manifold.npz"
_log = logging.getLogger(__name__)


@dataclass(frozen=True)
class FitOptions:
    out: Path
    data: Path | None = None
    fps: float = 60.0
    force: bool = False
    plot_dims: tuple[int, int] = (0, 1)
    gplvm: GPLVMConfig = field(default_factory=GPLVMConfig)
    exclude: tuple[str, ...] = ()  # trials left out of the fit (to test control by unseen motion)
    # with gplvm.inducing None, a sparse model of ``sparse_inducing`` points above this many frames
    # (None: never); the command line's default is settings.AUTO_SPARSE_FRAMES
    sparse_above: int | None = None
    sparse_inducing: int = AUTO_INDUCING


def without(dataset: MocapDataset, exclude: tuple[str, ...]) -> MocapDataset:
    """The dataset less the trials ``exclude`` (and their files' hashes)."""
    if not exclude:
        return dataset
    unknown = sorted(set(exclude) - set(dataset.names))
    if unknown:
        raise MotionManifoldError(
            f"--exclude: no trial {', '.join(unknown)} in {dataset.root} (trials: {', '.join(dataset.names)})"
        )
    motions = tuple(m for m in dataset.motions if m.name not in exclude)
    if len(motions) < 1:
        raise MotionManifoldError("--exclude leaves no trial to fit")
    hashes = {k: v for k, v in dataset.hashes.items() if Path(k).stem not in exclude}
    return MocapDataset(dataset.root, motions, hashes)


def fit_run(opts: FitOptions, progress: Callable[[IterationLog], None] | None = None) -> Manifold:
    out = opts.out
    if (out / MANIFOLD_FILE).exists() and not opts.force:
        raise MotionManifoldError(f"{out} already holds a fitted manifold; pass --force to overwrite it")
    d = opts.gplvm.latent_dim
    if any(not 0 <= k < d for k in opts.plot_dims) or opts.plot_dims[0] == opts.plot_dims[1]:
        raise MotionManifoldError(f"--dims {opts.plot_dims} must be two different dims in 0..{d - 1}")
    dataset = without(load_dataset(opts.data, fps=opts.fps), opts.exclude)
    frames = PoseFrames.from_dataset(dataset)
    gplvm = opts.gplvm
    n = int(frames.Y.shape[0])
    if opts.sparse_above is not None and gplvm.inducing is None and n > opts.sparse_above:
        gplvm = replace(gplvm, inducing=opts.sparse_inducing)
        _log.warning(
            "fit: %d frames (more than %d): a sparse GPLVM with %d inducing points "
            "(--inducing 0 for the exact one)",
            n,
            opts.sparse_above,
            opts.sparse_inducing,
        )
    out.mkdir(parents=True, exist_ok=True)
    record: dict[str, object] = {
        "stage": "manifold",
        "status": "running",
        "options": {
            "data": str(dataset.root),
            "fps": opts.fps,
            "plot_dims": list(opts.plot_dims),
            "exclude": list(opts.exclude),
        },
        "gplvm": gplvm.as_dict(),
        "data": {
            "trials": list(frames.names),
            "frames": int(frames.Y.shape[0]),
            "dim": int(frames.Y.shape[1]),
        },
        "data_hashes": dataset.hashes,
        "provenance": provenance(),
    }
    atomic_write_json(out / "config.json", record)
    model = fit_gplvm(frames.Y, gplvm, progress, segments=frames.bounds)
    manifold = Manifold(model=model, frames=frames)
    save_manifold(manifold, out / MANIFOLD_FILE)
    _write_log(out / "fit_log.csv", model.history)
    plot_manifold(
        model.decoder,
        model.X,
        frames.bounds,
        frames.names,
        frames.speeds,
        out / "manifold.png",
        dims=opts.plot_dims,
        title=f"GPLVM latent space (d={d}{', M=' + str(gplvm.inducing) if gplvm.inducing else ''})",
    )
    lengthscales = np.asarray(model.params.as_dict()["lengthscales"], dtype=np.float64)
    spread = lengthscale_spread(lengthscales, model.X)
    collapsed = collapsed_dims(lengthscales, model.X, COLLAPSE_RATIO)
    for k in collapsed:
        _log.warning(
            "fit: latent dimension %d's lengthscale collapsed to %.3g, %.2g of the latents' spread along it "
            "(the others: %s): the manifold folds into thin bands; try the sparse model (--inducing 512) "
            "or another --latent-dim",
            k + 1,
            lengthscales[k],
            spread[k],
            ", ".join(f"{v:.2g}" for i, v in enumerate(spread) if i != k) or "none",
        )
    record.update(
        status="done",
        result={
            "lengthscale_spread": [float(v) for v in spread],
            "collapsed_dims": collapsed,
            "objective": model.objective,
            "iterations": len(model.history) - 1,
            "kernel": model.params.as_dict(),
            "jitter": model.jitter,
            "fit_seconds": model.fit_seconds,
            "pose_hash": manifold.data_hash(),
        },
    )
    atomic_write_json(out / "config.json", record)
    return manifold


def _write_log(path: Path, history: tuple[IterationLog, ...]) -> None:
    rows = ([h.iteration, h.stage, f"{h.objective:.6f}", f"{h.seconds:.3f}"] for h in history)
    atomic_write_csv(path, ["iteration", "stage", "objective", "seconds"], rows)


__all__ = ["MANIFOLD_FILE", "FitOptions", "fit_run"]
