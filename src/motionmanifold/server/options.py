"""The server's settings and limits, in one place."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path


@dataclass(frozen=True)
class ServerOptions:
    host: str = "127.0.0.1"  # loopback unless told otherwise
    port: int = 8000
    characters_max: int = 16  # per session
    sessions_max: int = 64
    # all sessions' characters together: what one 2-core machine steps at 60 Hz
    # (benchmarks/bench_serve.py)
    characters_total_max: int = 64
    message_bytes_max: int = 1024  # a client's message; bigger ones are refused
    commands_per_second: float = 30.0  # a client's sustained rate (token bucket) ...
    commands_burst: int = 60  # ... and its burst
    flood_strikes: int = 200  # refused messages before a flooding client is disconnected
    idle_seconds: float = 600.0  # a session with no message for this long is closed
    record_seconds: float = 120.0  # each character's recording kept for "Save BVH"
    record: Path | None = None  # --record: every character shown saved as BVH when it leaves
    record_seconds_with_file: float = 3600.0  # how much --record keeps per character
    precision: str = "float32"  # the decoder's (see control.controller)
    # how a speed command's two trials are blended (control.speed.SpeedConfig.blend): the blend of
    # their projections costs 43% less per character than re-embedding blended states, holds
    # speeds as well and ramps a little worse (benchmarks/bench_speed.py --blend; README)
    blend: str = "projections"
    # the confidence bound (control.synthesis.SynthesisConfig.confine), off here though on by
    # default elsewhere under the tracking recipe: it adds a GP variance per character and step
    # (0.81 -> 1.29 ms per frame per character under speed commands, benchmarks/bench_speed.py),
    # and 50 clients are at the 60 Hz limit without it (README, bench_serve.py)
    confine: float = 0.0
    threads: int = 1  # torch's: the event loop needs the other core (benchmarks/bench_serve.py)
    device: str = "cpu"
    recipe: str = "tracking"  # the trained recipe the characters are driven by
    spacing: float = 1.5  # metres between characters added side by side
