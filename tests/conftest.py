"""Shared fixtures. The real CMU subject-07 trials are read by path, never copied into the repo:
``$MOTIONMANIFOLD_DATA`` if set, else ``../shared/data/cmu/07`` beside the checkout."""

from __future__ import annotations

import http.server
import os
import threading
from collections.abc import Iterator
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import pytest

from motionmanifold.dynamics.config import NetworkConfig, TrackingConfig, TrainConfig, recipe_config
from motionmanifold.dynamics.run import TrainedDynamics, TrainOptions, load_trained, train_run
from motionmanifold.features.frames import PoseFrames
from motionmanifold.manifold.gplvm import GPLVMConfig, fit_gplvm
from motionmanifold.manifold.io import Manifold, save_manifold
from motionmanifold.mocap.asf import AsfSkeleton, read_asf
from motionmanifold.mocap.dataset import MocapDataset, load_dataset

REPO = Path(__file__).resolve().parents[1]


def _real_data_dir() -> Path:
    env = os.environ.get("MOTIONMANIFOLD_DATA")
    return Path(env) if env else REPO.parent / "shared" / "data" / "cmu" / "07"


def _subject_dir(d: Path, subject: str, variable: str) -> Path:
    """``d`` if it holds the subject's skeleton; otherwise the test fails, naming the variable."""
    if not (d / f"{subject}.asf").is_file():
        pytest.fail(f"real CMU data (subject {subject}) not found at {d}; set {variable} to its folder")
    return d


@pytest.fixture(scope="session")
def data_dir() -> Path:
    return _subject_dir(_real_data_dir(), "07", "MOTIONMANIFOLD_DATA")


@pytest.fixture(scope="session")
def asf(data_dir: Path) -> AsfSkeleton:
    return read_asf(data_dir / "07.asf")


@pytest.fixture(scope="session")
def dataset(data_dir: Path) -> MocapDataset:
    return load_dataset(data_dir)


@pytest.fixture(scope="session")
def dataset60(dataset: MocapDataset) -> MocapDataset:
    return dataset.resample(60.0)


@dataclass
class Server:
    base_url: str
    root: Path
    requests: list[str] = field(default_factory=list)
    statuses: dict[str, int] = field(default_factory=dict)  # path -> HTTP error status to answer

    def write(self, rel: str, text: str) -> None:
        path = self.root / rel
        path.parent.mkdir(parents=True, exist_ok=True)
        path.write_text(text, encoding="utf-8")


@pytest.fixture
def http_server(tmp_path: Path) -> Iterator[Server]:
    """A real HTTP server on 127.0.0.1 serving ``srv.root``; answers ``statuses`` paths with errors."""
    root = tmp_path / "srv"
    requests: list[str] = []
    statuses: dict[str, int] = {}
    lock = threading.Lock()

    class Handler(http.server.SimpleHTTPRequestHandler):
        def __init__(self, *args: Any, **kwargs: Any) -> None:
            super().__init__(*args, directory=str(root), **kwargs)

        def do_GET(self) -> None:
            with lock:
                requests.append(self.path)
            if self.path in statuses:
                self.send_error(statuses[self.path])
                return
            super().do_GET()

        def log_message(self, format: str, *args: Any) -> None:
            pass

    httpd = http.server.ThreadingHTTPServer(("127.0.0.1", 0), Handler)
    thread = threading.Thread(target=httpd.serve_forever, kwargs={"poll_interval": 0.01}, daemon=True)
    thread.start()
    srv = Server(
        base_url=f"http://127.0.0.1:{httpd.server_address[1]}",
        root=root,
        requests=requests,
        statuses=statuses,
    )
    try:
        yield srv
    finally:
        httpd.shutdown()
        httpd.server_close()
        thread.join(timeout=5)
    assert not thread.is_alive()


@pytest.fixture(scope="session")
def manifold(dataset60: MocapDataset) -> Manifold:
    """A quick GPLVM on two trials at 60 Hz (the slowest and the fastest walk)."""
    ds = MocapDataset(dataset60.root, (dataset60["07_04"], dataset60["07_12"]), dataset60.hashes)
    frames = PoseFrames.from_dataset(ds)
    model = fit_gplvm(frames.Y, GPLVMConfig(max_iters=20, warm_start_iters=30), segments=frames.bounds)
    return Manifold(model, frames)


# a run folder with a quick manifold and a quickly trained tiny DYN of each recipe, shared by the
# control and API tests
TINY = NetworkConfig(hidden=16, embed=16, mlp_hidden=16, n_control=4)


@pytest.fixture(scope="session")
def trained_run(manifold: Manifold, tmp_path_factory: pytest.TempPathFactory) -> Path:
    run = tmp_path_factory.mktemp("run")
    save_manifold(manifold, run / "manifold.npz")
    cfg = TrainConfig(epochs=2, window=8, batch_size=16, lr=3e-3, input_noise=1.0)
    train_run(TrainOptions(run=run, network=TINY, train=cfg))
    # and the tracking recipe, which the command line uses by default
    quick = TrackingConfig(warmup=2, horizon=6, settle=3, samples_per_epoch=64)
    tracking = recipe_config("tracking", epochs=2, batch_size=32, tracking=quick)
    train_run(TrainOptions(run=run, network=TINY, train=tracking))
    return run


@pytest.fixture(scope="session")
def trained(trained_run: Path) -> TrainedDynamics:
    return load_trained(trained_run)


def _subject16_dir() -> Path:
    env = os.environ.get("MOTIONMANIFOLD_DATA16")
    return _subject_dir(Path(env) if env else _real_data_dir().parent / "16", "16", "MOTIONMANIFOLD_DATA16")


@pytest.fixture(scope="session")
def subject16_dir() -> Path:
    return _subject16_dir()


# straight walks at two speeds, a 90-degree turn to each side and a veer (CMU subject 16)
TURNING_TRIALS = ("16_16", "16_21", "16_17", "16_19", "16_11")


def _subject16_run(factory: pytest.TempPathFactory, name: str, trials: tuple[str, ...]) -> Path:
    """A run folder with a quick manifold of these subject-16 trials and a tiny DYN of the
    tracking recipe."""
    from motionmanifold.mocap.amc import read_amc

    d = _subject16_dir()
    asf = read_asf(d / "16.asf")
    motions = sorted(
        (read_amc(d / f"{t}.amc", asf).resample(60.0) for t in trials),
        key=lambda m: (m.mean_forward_speed(), m.name),
    )
    frames = PoseFrames.from_dataset(MocapDataset(d, tuple(motions), {}))
    model = fit_gplvm(frames.Y, GPLVMConfig(max_iters=20, warm_start_iters=30), segments=frames.bounds)
    run = factory.mktemp(name)
    save_manifold(Manifold(model, frames), run / "manifold.npz")
    quick = TrackingConfig(warmup=2, horizon=6, settle=3, samples_per_epoch=64)
    train = recipe_config("tracking", epochs=2, batch_size=32, tracking=quick)
    train_run(TrainOptions(run=run, network=TINY, train=train))
    return run


@pytest.fixture(scope="session")
def turning_run(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """Five subject-16 trials that walk straight, turn and veer: heading control's mechanics."""
    return _subject16_run(tmp_path_factory, "turning", TURNING_TRIALS)


@pytest.fixture(scope="session")
def stopping_run(tmp_path_factory: pytest.TempPathFactory) -> Path:
    """A straight walk, a slow walk that stops (16_33) and a turn: the stop command's mechanics."""
    return _subject16_run(tmp_path_factory, "stopping", ("16_16", "16_33", "16_17"))
