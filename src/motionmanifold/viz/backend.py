"""Headless matplotlib: every figure is rendered with the Agg backend, whatever the machine has."""

from __future__ import annotations

from pathlib import Path
from types import ModuleType

from ..fileio import atomic_path


def pyplot() -> ModuleType:
    import matplotlib

    matplotlib.use("Agg", force=True)
    import matplotlib.pyplot as plt

    return plt


def save_png(fig: object, path: str | Path) -> None:
    """Write a figure as PNG atomically and close it."""
    plt = pyplot()
    with atomic_path(path, suffix=".png") as tmp:
        fig.savefig(tmp, format="png", bbox_inches="tight")  # type: ignore[attr-defined]
    plt.close(fig)
