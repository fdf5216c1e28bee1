"""Load + forward-kinematics time for a folder of trials (default: $MOTIONMANIFOLD_DATA).

    python benchmarks/bench_load_fk.py [DATA] [--repeat 7]

Prints the median and best of each stage over the repeats, in one run so the figures compare.
"""

from __future__ import annotations

import argparse
import statistics
import time
from collections.abc import Callable
from typing import TypeVar

from motionmanifold.features.frames import PoseFrames
from motionmanifold.mocap.dataset import load_dataset, resolve_data_dir

T = TypeVar("T")


def timed(fn: Callable[[], T], repeat: int) -> tuple[T, list[float]]:
    times = []
    out = fn()
    for _ in range(repeat):
        t0 = time.perf_counter()
        out = fn()
        times.append(time.perf_counter() - t0)
    return out, times


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__)
    ap.add_argument("data", nargs="?")
    ap.add_argument("--repeat", type=int, default=7)
    args = ap.parse_args()
    root = resolve_data_dir(args.data)

    ds, t_load = timed(lambda: load_dataset(root), args.repeat)
    _, t_fk = timed(lambda: [m.joint_positions() for m in ds], args.repeat)
    ds60, t_resample = timed(lambda: ds.resample(60.0), args.repeat)
    _, t_feat = timed(lambda: PoseFrames.from_dataset(ds60), args.repeat)

    frames = sum(m.n_frames for m in ds)
    frames60 = sum(m.n_frames for m in ds60)
    print(f"data: {root}  trials: {len(ds)}  frames: {frames} at 120 Hz, {frames60} at 60 Hz")
    print(f"{'stage':<34} {'median_s':>9} {'best_s':>9}")
    rows = [
        ("load (parse ASF + 12 AMC, hashes)", t_load),
        ("forward kinematics (all frames)", t_fk),
        ("resample 120 -> 60 Hz", t_resample),
        ("pose features Y at 60 Hz", t_feat),
    ]
    for name, ts in rows:
        print(f"{name:<34} {statistics.median(ts):>9.4f} {min(ts):>9.4f}")
    total = statistics.median(t_load) + statistics.median(t_fk)
    print(f"{'load + FK':<34} {total:>9.4f}  ({frames / total:,.0f} frames/s)")


if __name__ == "__main__":
    main()
