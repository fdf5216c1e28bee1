"""DYN training speed per variant on the real 60 Hz frames, and where a training step's time goes.

    python benchmarks/bench_dynamics.py RUN [--epochs 3] [--variants full no-attention no-gplvm]

RUN is a folder from `motionmanifold fit`. For each variant it trains ``--epochs`` epochs of the
paper's schedule (batch 32, T = 20) in a temporary folder and prints s/epoch and the projection
to 200 epochs, with two more rows for the full variant: the loss through the float64 decoder
instead of its float32 copy, and without input noise; then it profiles one batch of the full
variant (top operators by self CPU time).
"""

from __future__ import annotations

import argparse
import tempfile
import time
from dataclasses import replace
from pathlib import Path

import torch
from torch.profiler import ProfilerActivity, profile

from motionmanifold.dynamics.config import NetworkConfig, TrainConfig
from motionmanifold.dynamics.data import FrameTables, make_windows
from motionmanifold.dynamics.latent import LatentSpace, decoder_in
from motionmanifold.dynamics.network import DYN
from motionmanifold.dynamics.train import median_step, train, window_loss
from motionmanifold.manifold.io import load_manifold


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("run", type=Path)
    ap.add_argument("--epochs", type=int, default=3)
    ap.add_argument("--variants", nargs="+", default=["full", "no-attention", "no-gplvm"])
    args = ap.parse_args()
    manifold = load_manifold(args.run / "manifold.npz")
    print(f"frames {manifold.X.shape[0]}, torch threads {torch.get_num_threads()}")
    print(f"{'variant':<14} {'s/epoch':>8} {'200 epochs (min)':>17} {'train loss':>11} {'val loss':>9}")
    base = TrainConfig(epochs=args.epochs)
    rows = [(v, v, base) for v in args.variants] + [
        ("full, f64 dec", "full", replace(base, decoder_precision="float64")),
        ("full, no noise", "full", replace(base, input_noise=0.0)),
    ]
    for name, variant, cfg in rows:
        latent = LatentSpace.from_manifold(manifold, "pca" if variant == "no-gplvm" else "gplvm")
        with tempfile.TemporaryDirectory() as tmp:
            t0 = time.perf_counter()
            _, log = train(latent, NetworkConfig(variant=variant), cfg, Path(tmp))
            per_epoch = (time.perf_counter() - t0) / args.epochs
        print(
            f"{name:<14} {per_epoch:>8.2f} {per_epoch * 200 / 60:>17.1f} {log[-1].train_loss:>11.4f} "
            f"{log[-1].val_loss:>9.4f}"
        )

    latent = LatentSpace.from_manifold(manifold)
    net = NetworkConfig()
    tables = FrameTables.build(latent, torch.device("cpu"))
    windows, _ = make_windows(latent.frames.bounds, 20, net.n_control, 0.2)
    model = DYN(latent.dim, latent.pose_dim, net)
    opt = torch.optim.Adam(model.parameters(), lr=1e-4)
    inp, ctl = windows.inputs[:32], windows.controls[:32]

    decoder = decoder_in(latent.decoder, base.decoder_precision)
    noise = base.input_noise * median_step(latent)

    def step() -> None:
        loss, _, _ = window_loss(model, decoder, tables.perturbed(noise, decoder), inp, ctl, 0.1)
        opt.zero_grad()
        loss.backward()  # type: ignore[no-untyped-call]
        opt.step()

    step()
    with profile(activities=[ProfilerActivity.CPU]) as prof:
        for _ in range(5):
            step()
    print("one training step of the full variant, 5 repeats, top operators:")
    print(prof.key_averages().table(sort_by="self_cpu_time_total", row_limit=10))


if __name__ == "__main__":
    main()
