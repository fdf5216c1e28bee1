"""Sparse GPLVM (Titsias bound, M inducing points) fit time and peak memory at scale.

    python benchmarks/bench_sparse_scale.py [DATA] [--sizes 20000 50000 100000] [--inducing 100] [--iters 50]

Frames are the real 60 Hz poses repeated with small noise (std 0.05 in standardized units) up to
each size. Each size runs in a fresh subprocess so that its peak resident memory is its own.
"""

from __future__ import annotations

import argparse
import json
import resource
import subprocess
import sys
import time

import numpy as np


def child(data: str | None, n: int, m: int, iters: int) -> None:
    from motionmanifold.features.frames import PoseFrames
    from motionmanifold.manifold.gplvm import GPLVMConfig, fit_gplvm
    from motionmanifold.mocap.dataset import load_dataset

    Y0 = PoseFrames.from_dataset(load_dataset(data, fps=60.0)).Y
    rng = np.random.default_rng(0)
    reps = -(-n // len(Y0))
    Y = np.tile(Y0, (reps, 1))[:n] + 0.05 * rng.normal(size=(n, Y0.shape[1]))
    base = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    t0 = time.perf_counter()
    fit = fit_gplvm(Y, GPLVMConfig(max_iters=iters, inducing=m))
    seconds = time.perf_counter() - t0
    peak = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    print(
        json.dumps(
            {
                "n": n,
                "m": m,
                "iters": len(fit.history) - 1,
                "seconds": seconds,
                "s_per_iter": seconds / max(1, len(fit.history) - 1),
                "peak_mib": peak / 1024,
                "before_fit_mib": base / 1024,
                "objective": fit.objective,
            }
        )
    )


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("data", nargs="?")
    ap.add_argument("--sizes", type=int, nargs="+", default=[20000, 50000, 100000])
    ap.add_argument("--inducing", type=int, default=100)
    ap.add_argument("--iters", type=int, default=50)
    ap.add_argument("--child", type=int, help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.child:
        child(args.data, args.child, args.inducing, args.iters)
        return
    print(
        f"{'frames':>8} {'M':>4} {'iters':>5} {'fit_s':>8} {'s/iter':>7} {'peak_MiB':>9} {'before_MiB':>10}"
    )
    for n in args.sizes:
        cmd = [
            sys.executable,
            __file__,
            "--child",
            str(n),
            "--inducing",
            str(args.inducing),
            "--iters",
            str(args.iters),
        ]
        if args.data:
            cmd.insert(2, args.data)
        out = subprocess.run(cmd, capture_output=True, text=True, check=True).stdout.strip().splitlines()[-1]
        r = json.loads(out)
        print(
            f"{r['n']:>8} {r['m']:>4} {r['iters']:>5} {r['seconds']:>8.1f} {r['s_per_iter']:>7.2f} "
            f"{r['peak_mib']:>9.0f} {r['before_fit_mib']:>10.0f}"
        )


if __name__ == "__main__":
    main()
