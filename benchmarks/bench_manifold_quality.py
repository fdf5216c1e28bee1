"""Manifold quality on the real 60 Hz trials: reconstruction, speed structure, loops.

    python benchmarks/bench_manifold_quality.py [DATA] [--iters 100] [--inducing 100]

1. Reconstruction: mean joint-position error (cm, pose in the heading frame) of the 12 trials
   through X -> F_GP(X), for the exact GPLVM, the sparse one, and PCA with the same d.
2. Structure: fit on the first 80% of every trial, project the last 20% into the manifold
   (Y* -> X*), and classify each held-out frame's speed group (slow / medium / fast, 4 trials each)
   and trial by 5-NN on the training latents; the same with PCA latents as the baseline.
3. Loops: per trial, latent distance to the state one stride period later / latent extent.
"""

from __future__ import annotations

import argparse
import time
from dataclasses import replace
from itertools import pairwise

import numpy as np
import torch

from motionmanifold.features.frames import PoseFrames
from motionmanifold.features.pose import encode
from motionmanifold.features.summary import summarize
from motionmanifold.manifold.gplvm import GPLVMConfig, fit_gplvm, pca
from motionmanifold.manifold.projection import project
from motionmanifold.manifold.quality import knn_accuracy, loop_closure, reconstruction_error_cm, speed_groups
from motionmanifold.mocap.dataset import MocapDataset, load_dataset


def decode_all(fit: object, X: np.ndarray) -> np.ndarray:
    with torch.no_grad():
        return fit.decoder.decode_mean(torch.as_tensor(X)).numpy()  # type: ignore[attr-defined, no-any-return]


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("data", nargs="?")
    ap.add_argument("--iters", type=int, default=100)
    ap.add_argument("--inducing", type=int, default=100)
    ap.add_argument("--latent-dim", type=int, default=3)
    ap.add_argument("--back-constraint", type=int, default=1000, help="basis poses of the BC variant")
    args = ap.parse_args()
    d = args.latent_dim
    ds = load_dataset(args.data, fps=60.0)
    frames = PoseFrames.from_dataset(ds)
    cfg = GPLVMConfig(latent_dim=d, max_iters=args.iters)

    t0 = time.perf_counter()
    exact = fit_gplvm(frames.Y, cfg, segments=frames.bounds)
    t_exact = time.perf_counter() - t0
    t0 = time.perf_counter()
    sparse = fit_gplvm(frames.Y, replace(cfg, inducing=args.inducing), segments=frames.bounds)
    t_sparse = time.perf_counter() - t0
    bc_cfg = replace(cfg, back_constraint_basis=args.back_constraint)
    t0 = time.perf_counter()
    bc = fit_gplvm(frames.Y, bc_cfg, segments=frames.bounds)
    t_bc = time.perf_counter() - t0
    scores, loadings, mean = pca(frames.Y, d)
    print(f"== reconstruction of the {len(frames.names)} trials, {frames.Y.shape[0]} frames, d={d} ==")
    rows = [
        (f"GPLVM exact ({t_exact:.0f} s)", decode_all(exact, exact.X)),
        (f"GPLVM sparse M={args.inducing} ({t_sparse:.0f} s)", decode_all(sparse, sparse.X)),
        (f"GPLVM back-constrained ({t_bc:.0f} s)", decode_all(bc, bc.X)),
        ("PCA", scores @ loadings + mean),
    ]
    for name, Y_hat in rows:
        err, per = reconstruction_error_cm(frames, Y_hat)
        worst = max(per, key=lambda k: per[k])
        print(f"{name:<32} mean joint error {err:6.2f} cm   (worst trial {worst}: {per[worst]:.2f} cm)")

    print("== held-out speed structure (train: first 80% of each trial; test: last 20%) ==")
    cut = {m.name: int(0.8 * m.n_frames) for m in ds}
    train_ds = MocapDataset(ds.root, tuple(m.slice(0, cut[m.name]) for m in ds), ds.hashes)
    train = PoseFrames.from_dataset(train_ds)
    groups = speed_groups(list(train.speeds))
    test_Y, test_trial = [], []
    for k, name in enumerate(train.names):
        feats, _ = encode(ds[name], train.layout)
        test_Y.append(train.stats.standardize(feats[cut[name] :]))
        test_trial += [k] * (ds[name].n_frames - cut[name])
    Yte = np.concatenate(test_Y)
    yte = np.array(test_trial)
    p_scores, p_load, p_mean = pca(train.Y, d)
    variants = [("PCA", p_scores, (Yte - p_mean) @ np.linalg.pinv(p_load))]
    for name, c in (("GPLVM", cfg), ("GPLVM-BC", bc_cfg)):
        tr_fit = fit_gplvm(train.Y, c, segments=train.bounds)
        Xte, _ = project(
            tr_fit.decoder, torch.as_tensor(Yte), torch.as_tensor(tr_fit.X), torch.as_tensor(train.Y)
        )
        variants.append((name, tr_fit.X, Xte.numpy()))
    ytr = train.labels
    for name, Xtr, Xt in variants:
        acc_g = knn_accuracy(Xtr, groups[ytr], Xt, groups[yte])
        acc_t = knn_accuracy(Xtr, ytr, Xt, yte)
        print(
            f"{name:<8} 5-NN speed group accuracy {acc_g:.3f} (chance 0.33), trial accuracy {acc_t:.3f} "
            f"(chance {1 / len(train.names):.2f}), {len(yte)} held-out frames"
        )

    print("== loops: latent distance one stride later / latent extent (0 = closes exactly) ==")
    periods = [r.stride_period_s for r in summarize(ds)]
    rng = np.random.default_rng(0)
    for name, X in (("GPLVM", exact.X), ("GPLVM-BC", bc.X), ("PCA", scores)):
        loops = loop_closure(X, frames.bounds, frames.fps, periods)
        shuffled = loop_closure(rng.permutation(X), frames.bounds, frames.fps, periods)
        steps = np.concatenate(
            [np.linalg.norm(np.diff(X[a:b], axis=0), axis=1) for a, b in pairwise(frames.bounds)]
        )
        print(
            f"  {name:<8} mean {np.nanmean(loops):.3f} (shuffled frames: {np.nanmean(shuffled):.3f}); "
            f"frame-to-frame step / extent: median {np.median(steps) / np.ptp(X, axis=0).mean():.3f}, "
            f"95th percentile {np.percentile(steps, 95) / np.ptp(X, axis=0).mean():.3f}"
        )


if __name__ == "__main__":
    main()
