"""Which latent dimension d: per d, the fit's time and lengthscales, reconstruction of the training
frames and of held-out ones, and the held-out frames' structure, beside PCA of the same d.

    python benchmarks/bench_latent_dim.py [DATA] [--dims 3,4,5,6,7,8] [--inducing 512] [--iters 80]
                                          [--objective likelihood|reconstruction]

Held out: the last 20% of every trial. The GPLVM is fitted on the first 80%, the held-out poses are
projected into it (Y* -> X*, manifold/projection.py, by ``--objective``: the GP likelihood, which
may move a pose unlike the training ones where the variance explains it, or the pose error alone)
and decoded again; ``nearest cm`` is the error of the nearest training pose, what a lookup gets;
``skating`` is the foot skating (evaluation.metrics) of the training frames as the GP mean decodes
them, per trial, beside the real trials' (printed in the header): a synthesis decoded by that mean
slides its feet at least as much; errors are mean joint
position errors in cm (pose in the heading frame). Structure: 5-NN accuracy of each held-out
frame's trial and speed group (slow / medium / fast thirds of the trials) against the training
latents. ``lengthscale / spread`` is each lengthscale over the latents' standard deviation along
it; below settings.COLLAPSE_RATIO the dimension has collapsed (``fit`` reports it). With
``--inducing 0`` the exact model (O(N^3) per iteration: minutes for subject 07, tens for 16).
"""

from __future__ import annotations

import argparse
import time

import numpy as np
import torch

from motionmanifold.errors import MotionManifoldError
from motionmanifold.evaluation.metrics import foot_skating
from motionmanifold.features.frames import PoseFrames
from motionmanifold.features.pose import encode
from motionmanifold.manifold.gplvm import GPLVMConfig, fit_gplvm, pca
from motionmanifold.manifold.projection import project
from motionmanifold.manifold.quality import (
    collapsed_dims,
    knn_accuracy,
    lengthscale_spread,
    local_joint_positions,
    speed_groups,
)
from motionmanifold.manifold.settings import COLLAPSE_RATIO
from motionmanifold.mocap.dataset import MocapDataset, load_dataset


def error_cm(frames: PoseFrames, Y: np.ndarray, Y_hat: np.ndarray) -> float:
    """Mean joint position error (cm) between standardized rows and their reconstruction."""
    a = local_joint_positions(frames.decode(Y))
    b = local_joint_positions(frames.decode(Y_hat))
    return float(np.linalg.norm(a - b, axis=-1).mean() * 100)


def skating(frames: PoseFrames, Y: np.ndarray) -> float:
    """Mean foot skating (evaluation.metrics.foot_skating) over the trials of rows Y (frames' rows)."""
    b = frames.bounds
    return float(np.mean([foot_skating(frames.decode(Y[b[k] : b[k + 1]])) for k in range(len(b) - 1)]))


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("data", nargs="?")
    ap.add_argument("--dims", default="3,4,5,6,7,8")
    ap.add_argument("--inducing", type=int, default=512, help="M inducing points (0: the exact model)")
    ap.add_argument("--iters", type=int, default=80)
    ap.add_argument("--objective", choices=("likelihood", "reconstruction"), default="likelihood")
    args = ap.parse_args()
    ds = load_dataset(args.data, fps=60.0)
    cut = {m.name: int(0.8 * m.n_frames) for m in ds}
    train = PoseFrames.from_dataset(
        MocapDataset(ds.root, tuple(m.slice(0, cut[m.name]) for m in ds), ds.hashes)
    )
    held, trial_of = [], []
    for k, name in enumerate(train.names):
        feats, _ = encode(ds[name], train.layout)
        held.append(train.stats.standardize(feats[cut[name] :]))
        trial_of += [k] * (ds[name].n_frames - cut[name])
    Y_test, y_test = np.concatenate(held), np.asarray(trial_of)
    groups = speed_groups(list(train.speeds))
    nearest_rows = train.Y[
        torch.cdist(torch.as_tensor(Y_test), torch.as_tensor(train.Y)).argmin(dim=1).numpy()
    ]
    y_train = train.labels
    model = f"sparse M={args.inducing}" if args.inducing else "exact"
    print(
        f"{ds.root}: {len(train.names)} trials, {train.Y.shape[0]} training and {len(Y_test)} held-out "
        f"frames at 60 Hz; GPLVM {model}, {args.iters} iterations; projection by {args.objective}; "
        f"torch {torch.get_num_threads()} threads; "
        f"the real trials' foot skating {skating(train, train.Y):.2f}"
    )
    print(
        f"{'d':>2} {'fit s':>6} {'train cm':>8} {'held cm':>7} {'PCA held':>8} {'nearest cm':>10} "
        f"{'skating':>7} {'trial 5-NN':>10} "
        f"{'PCA':>5} {'speed 5-NN':>10} {'PCA':>5}  lengthscale / spread"
    )
    for d in (int(v) for v in args.dims.split(",")):
        cfg = GPLVMConfig(latent_dim=d, inducing=args.inducing or None, max_iters=args.iters)
        t0 = time.perf_counter()
        try:
            fit = fit_gplvm(train.Y, cfg, segments=train.bounds)
        except MotionManifoldError as e:  # a fit that fails is a result too: say so, go on
            print(f"{d:>2} {time.perf_counter() - t0:>6.0f}  the fit failed: {e}", flush=True)
            continue
        seconds = time.perf_counter() - t0
        with torch.no_grad():
            rec = fit.decoder.decode_mean(torch.as_tensor(fit.X)).numpy()
        X_test, _ = project(
            fit.decoder,
            torch.as_tensor(Y_test),
            torch.as_tensor(fit.X),
            torch.as_tensor(train.Y),
            objective=args.objective,
        )
        with torch.no_grad():
            rec_test = fit.decoder.decode_mean(X_test).numpy()
        scores, loadings, mean = pca(train.Y, d)
        pca_test = (Y_test - mean) @ np.linalg.pinv(loadings)
        lengthscales = np.asarray(fit.params.as_dict()["lengthscales"], dtype=np.float64)
        spread = lengthscale_spread(lengthscales, fit.X)
        collapsed = collapsed_dims(lengthscales, fit.X, COLLAPSE_RATIO)
        Xt = X_test.numpy()
        errors = (
            error_cm(train, train.Y, rec),
            error_cm(train, Y_test, rec_test),
            error_cm(train, Y_test, pca_test @ loadings + mean),
            error_cm(train, Y_test, nearest_rows),
        )
        accuracy = (
            knn_accuracy(fit.X, y_train, Xt, y_test),
            knn_accuracy(scores, y_train, pca_test, y_test),
            knn_accuracy(fit.X, groups[y_train], Xt, groups[y_test]),
            knn_accuracy(scores, groups[y_train], pca_test, groups[y_test]),
        )
        print(
            f"{d:>2} {seconds:>6.0f} {errors[0]:>8.2f} {errors[1]:>7.2f} {errors[2]:>8.2f} "
            f"{errors[3]:>10.2f} {skating(train, rec):>7.2f} "
            f"{accuracy[0]:>10.3f} {accuracy[1]:>5.3f} {accuracy[2]:>10.3f} {accuracy[3]:>5.3f}  "
            + " ".join(f"{v:.2f}" for v in spread)
            + (f"  collapsed: dim {', '.join(str(k + 1) for k in collapsed)}" if collapsed else ""),
            flush=True,
        )


if __name__ == "__main__":
    main()
