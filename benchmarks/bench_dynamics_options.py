"""Which DYN options learn best: head (delta vs state), learning rate, rollout training, input noise.

    python benchmarks/bench_dynamics_options.py RUN [--epochs 12] [--frames 600]

Trains the full variant with each option set for ``--epochs`` epochs (same seed) on the manifold in
RUN and prints the best validation latent and pose terms, next to the "stay put" predictor
X_{t+1} = X_t, whose latent term any useful dynamics must beat. Then it synthesizes ``--frames``
frames under default control from the start of every trial's held-out part and reports how long
the 12 characters keep walking (median frames before freezing or leaving the manifold), the latent
speed at the end relative to the data's, the mean GP variance along the paths, and how far the
forward speed of the last 300 frames is from the start trial's (mean relative error: default control
should keep the character's own speed).
"""

from __future__ import annotations

import argparse
import tempfile
import time
from dataclasses import replace
from itertools import pairwise
from pathlib import Path

import numpy as np
import torch

from motionmanifold.dynamics.config import NetworkConfig, TrainConfig
from motionmanifold.dynamics.latent import LatentSpace
from motionmanifold.dynamics.rollout import autoregress, stability
from motionmanifold.dynamics.train import train
from motionmanifold.manifold.io import load_manifold


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("run", type=Path)
    ap.add_argument("--epochs", type=int, default=12)
    ap.add_argument("--frames", type=int, default=600)
    ap.add_argument("--latent", choices=["gplvm", "pca"], default="gplvm", help="pca: the no-gplvm latents")
    ap.add_argument("--only", default="", help="comma-separated option rows to run, e.g. 0,4")
    ap.add_argument("--seed", type=int, default=0, help="seed of every row")
    args = ap.parse_args()
    latent = LatentSpace.from_manifold(load_manifold(args.run / "manifold.npz"), args.latent)
    b = latent.frames.bounds
    steps = np.concatenate([np.diff(latent.X[lo:hi], axis=0) for lo, hi in pairwise(b)])
    print(f"stay-put latent term: {(steps**2).sum(1).mean():.4f} (all frames)")
    data_step = float(np.median(np.linalg.norm(steps, axis=1)))
    # half the prior variance of the GP; a linear decoder has none, so nothing is off-manifold
    max_var = 0.5 * float(
        latent.decoder.decode_variance(torch.full((1, latent.dim), 1e3, dtype=torch.float64))[0]
    )
    cuts = [hi - round(0.2 * (hi - lo)) for lo, hi in pairwise(b)]
    base_net = NetworkConfig(variant="no-gplvm" if args.latent == "pca" else "full")
    base_cfg = TrainConfig(epochs=args.epochs)  # the paper's schedule, the project's defaults
    options = [
        ("default: delta head, lr 1e-4", base_net, base_cfg),
        ("state head", replace(base_net, predict_delta=False), base_cfg),
        ("lr 1e-3", base_net, replace(base_cfg, lr=1e-3)),
        ("rollout 10", base_net, replace(base_cfg, rollout=10)),
        ("input noise 0.5", base_net, replace(base_cfg, input_noise=0.5)),
        ("input noise 1", base_net, replace(base_cfg, input_noise=1.0)),
        ("input noise 2", base_net, replace(base_cfg, input_noise=2.0)),
        ("input noise 1, rollout 10", base_net, replace(base_cfg, input_noise=1.0, rollout=10)),
        ("widths 64", replace(base_net, hidden=64, embed=64, mlp_hidden=64), base_cfg),
        ("n = 5", replace(base_net, n_control=5), base_cfg),
        ("n = 20", replace(base_net, n_control=20), base_cfg),
        ("seed 1", base_net, replace(base_cfg, seed=1)),
    ]
    if args.only:
        options = [options[int(i)] for i in args.only.split(",")]
    options = [(name, net, replace(cfg, seed=cfg.seed + args.seed)) for name, net, cfg in options]
    print(
        f"{'options':<34} {'best val latent':>15} {'(epoch)':>7} {'val pose':>9} "
        f"{'train latent':>12} {'s/epoch':>8} {'walks (frames)':>14} {'end speed':>9} {'variance':>8} "
        f"{'speed err':>9}"
    )
    for name, net, cfg in options:
        with tempfile.TemporaryDirectory() as tmp:
            t0 = time.perf_counter()
            model, log = train(latent, net, cfg, Path(tmp))
            sec = (time.perf_counter() - t0) / len(log)
        best = min(log, key=lambda e: e.val_latent)
        hist = torch.stack([torch.as_tensor(latent.X[c - net.n_control : c]) for c in cuts])
        path = autoregress(model, latent.decoder, hist, args.frames)
        with torch.no_grad():
            variance = latent.decoder.decode_variance(path.double()).cpu().numpy()
        st = stability(path, variance, data_step, max_var)
        with torch.no_grad():
            poses = latent.decoder.decode_mean(path.double()).cpu().numpy()
        # forward speed over the last 300 frames against the start trial's own speed
        tail = [latent.frames.decode(p[-300:]).mean_forward_speed() for p in poses]
        speed_err = float(np.mean([abs(v - s) / s for v, s in zip(tail, latent.frames.speeds, strict=True)]))
        print(
            f"{name:<34} {best.val_latent:>15.4f} {best.epoch:>7d} {best.val_pose:>9.3f} "
            f"{log[-1].train_latent:>12.4f} {sec:>8.2f} {int(np.median(st.stable_frames)):>14d} "
            f"{float(np.median(st.step_ratio)):>9.2f} {float(st.variance.mean()):>8.3f} {speed_err:>9.2f}"
        )


if __name__ == "__main__":
    main()
