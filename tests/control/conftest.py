"""A run folder with a quick manifold and a quickly trained tiny DYN, shared by the control tests."""

from __future__ import annotations

from collections.abc import Iterator
from pathlib import Path

import pytest
import torch

from motionmanifold.control.controller import Controller
from motionmanifold.dynamics.config import NetworkConfig, TrackingConfig, TrainConfig, recipe_config
from motionmanifold.dynamics.run import TrainedDynamics, TrainOptions, load_trained, train_run
from motionmanifold.manifold.io import Manifold, save_manifold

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


@pytest.fixture
def spy() -> Iterator[list[tuple[torch.Tensor, torch.Tensor]]]:
    """Every controller step's (target states or empty, the state the step starts from)."""
    seen: list[tuple[torch.Tensor, torch.Tensor]] = []
    original = Controller.step

    def step(self: Controller, target=None, mask=None, pull=None):  # type: ignore[no-untyped-def]
        seen.append((target.states.clone() if target is not None else torch.empty(0), self.x.clone()))
        return original(self, target, mask, pull)

    Controller.step = step  # type: ignore[method-assign]
    try:
        yield seen
    finally:
        Controller.step = original  # type: ignore[method-assign]
