"""Training curves of DYN: total, latent and pose terms, train and validation, per epoch."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Protocol

from ..fileio import atomic_path
from .backend import pyplot


class EpochLosses(Protocol):
    """What the plot reads of one epoch (``dynamics.train.EpochLog`` has it): described here, not
    imported, because viz draws for the packages above it and never imports them."""

    @property
    def epoch(self) -> int: ...
    @property
    def train_loss(self) -> float: ...
    @property
    def val_loss(self) -> float: ...
    @property
    def train_latent(self) -> float: ...
    @property
    def val_latent(self) -> float: ...
    @property
    def train_pose(self) -> float: ...
    @property
    def val_pose(self) -> float: ...


def plot_losses(log: Sequence[EpochLosses], path: str | Path, title: str = "") -> None:
    plt = pyplot()
    epochs = [e.epoch for e in log]
    fig, axes = plt.subplots(1, 3, figsize=(13, 3.8), dpi=110)
    for ax, (name, tr, va) in zip(
        axes,
        [
            ("loss (eq. 11)", [e.train_loss for e in log], [e.val_loss for e in log]),
            ("latent term", [e.train_latent for e in log], [e.val_latent for e in log]),
            ("pose term", [e.train_pose for e in log], [e.val_pose for e in log]),
        ],
        strict=True,
    ):
        ax.plot(epochs, tr, label="train")
        ax.plot(epochs, va, label="validation")
        ax.set_yscale("log")
        ax.set_xlabel("epoch")
        ax.set_title(name)
        ax.legend()
    fig.suptitle(title)
    fig.tight_layout()
    with atomic_path(path, suffix=".png") as tmp:
        fig.savefig(tmp, format="png")
    plt.close(fig)
