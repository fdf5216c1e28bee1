"""Load on `motionmanifold serve`: N WebSocket clients on loopback, one character each, for a fixed
time; per N, the frame rate each client gets, the 99th-percentile interval between its frames and
the CPU the server and the clients use. Goal (issue 13): 60 Hz and a p99 interval <= 25 ms for >= 50
characters on a 2-core machine.

    python benchmarks/bench_serve.py RUN [--clients 1,10,50] [--seconds 10]

The server runs as a subprocess (`motionmanifold serve RUN --port 0`, as a user starts it); the
clients share one asyncio process, so on 2 cores they compete with the server for the CPU, as a
browser on the same machine would. Each client commands a speed at the start (the speed governor
runs for every character) and otherwise only reads.
"""

from __future__ import annotations

import argparse
import asyncio
import json
import os
import signal
import subprocess
import sys
import time
import urllib.request
from pathlib import Path

import numpy as np
import websockets

TICK = os.sysconf("SC_CLK_TCK")


def cpu_seconds(pid: int) -> float:
    """User + system CPU time of a process so far (s), from /proc."""
    fields = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    return (int(fields[11]) + int(fields[12])) / TICK


async def client(url: str, speed: float, seconds: float, warmup: float, arrivals: list[float]) -> int:
    """One client: a speed command, then frames read for warmup + seconds; arrival times of the
    frames after the warm-up go into ``arrivals``. Returns the bytes of the last frame."""
    size = 0
    async with websockets.connect(url, max_size=2**20) as ws:
        json.loads(await ws.recv())  # hello
        await ws.send(json.dumps({"type": "speed", "character": 0, "value": speed}))
        start = time.perf_counter()
        end = start + warmup + seconds
        while (now := time.perf_counter()) < end:
            try:
                msg = await asyncio.wait_for(ws.recv(), end - now)
            except TimeoutError:
                break
            if isinstance(msg, bytes):
                t = time.perf_counter()
                if t - start >= warmup:
                    arrivals.append(t)
                size = len(msg)
    return size


async def load(
    url: str, n: int, seconds: float, warmup: float, speeds: list[float]
) -> tuple[list[list[float]], int]:
    arrivals: list[list[float]] = [[] for _ in range(n)]
    sizes = await asyncio.gather(
        *(client(url, speeds[k % len(speeds)], seconds, warmup, arrivals[k]) for k in range(n))
    )
    return arrivals, max(sizes)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("run", type=Path)
    p.add_argument("--clients", default="1,10,50", help="client counts, comma-separated")
    p.add_argument("--seconds", type=float, default=10.0, help="measured time per count")
    p.add_argument("--warmup", type=float, default=2.0, help="unmeasured time first")
    p.add_argument("--port", type=int, default=0, help="the server's port (0: any free one)")
    args = p.parse_args()
    counts = [int(c) for c in args.clients.split(",")]
    cmd = [sys.executable, "-m", "motionmanifold", "serve", str(args.run), "--port", str(args.port)]
    cmd += ["--characters-total-max", str(max(64, max(counts))), "--sessions-max", str(max(64, max(counts)))]
    server = subprocess.Popen(cmd, stdout=subprocess.PIPE, text=True)
    try:
        assert server.stdout is not None
        line = server.stdout.readline()
        if " at " not in line:
            sys.exit(f"bench_serve: the server did not start: {line!r}")
        base = line.split(" at ")[1].split()[0].rstrip("/")
        info = json.loads(urllib.request.urlopen(base + "/api/info", timeout=30).read())
        lo, hi = info["speed_range"]
        speeds = list(np.linspace(lo + 0.1, hi - 0.1, 7))
        url = base.replace("http://", "ws://") + "/ws"
        print(f"server {base} (pid {server.pid}); {os.cpu_count()} CPUs; {args.seconds:g} s per count")
        print(
            f"{'clients':>7} {'fps/client':>10} {'min fps':>8} {'p50 ms':>7} {'p99 ms':>7} {'max ms':>7} "
            f"{'server CPU':>10} {'client CPU':>10} {'tick p99':>8} {'frame B':>7}"
        )
        for n in counts:
            s0, c0, t0 = cpu_seconds(server.pid), time.process_time(), time.perf_counter()
            arrivals, size = asyncio.run(load(url, n, args.seconds, args.warmup, speeds))
            wall = time.perf_counter() - t0
            s1, c1 = cpu_seconds(server.pid), time.process_time()
            rates = [(len(a) - 1) / (a[-1] - a[0]) if len(a) > 1 else 0.0 for a in arrivals]
            gaps = np.concatenate([np.diff(a) for a in arrivals if len(a) > 1]) * 1e3
            tick = json.loads(urllib.request.urlopen(base + "/api/info", timeout=30).read())["tick_ms_p99"]
            print(
                f"{n:>7} {np.mean(rates):>10.1f} {np.min(rates):>8.1f} {np.percentile(gaps, 50):>7.1f} "
                f"{np.percentile(gaps, 99):>7.1f} {gaps.max():>7.1f} {100 * (s1 - s0) / wall:>9.0f}% "
                f"{100 * (c1 - c0) / wall:>9.0f}% {tick:>8.1f} {size:>7}",
                flush=True,
            )
            time.sleep(1.0)  # the sessions close before the next count
    finally:
        server.send_signal(signal.SIGINT)
        try:
            server.wait(timeout=20)
        except subprocess.TimeoutExpired:
            server.kill()


if __name__ == "__main__":
    main()
