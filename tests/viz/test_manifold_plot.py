"""The latent-space figure stays inside its canvas: a legend per trial for a few trials, a speed
colour bar for many (48 trials of subject 16 made the legend run off the figure)."""

from __future__ import annotations

from pathlib import Path

import numpy as np
import pytest
import torch

from motionmanifold.viz.backend import pyplot
from motionmanifold.viz.manifold_plot import LEGEND_TRIALS_MAX, draw_manifold, plot_manifold


class FlatDecoder:
    """A decoder whose variance grows with the distance from the origin."""

    Z = torch.zeros(1, 3, dtype=torch.float64)
    log_variance = torch.tensor(0.0, dtype=torch.float64)

    def decode_variance(self, x: torch.Tensor) -> torch.Tensor:
        return 1.0 - torch.exp(-(x**2).sum(-1))


def trials(n: int) -> tuple[np.ndarray, list[int], list[str], list[float]]:
    rng = np.random.default_rng(0)
    X = np.concatenate([np.cumsum(rng.normal(0, 0.05, (40, 3)), axis=0) + k * 0.05 for k in range(n)])
    names = [f"16_{k:02d}" for k in range(n)]
    return X, list(range(0, 40 * n + 1, 40)), names, list(np.linspace(0.7, 4.2, n))


def inside(fig: object, artist: object) -> bool:
    canvas = fig.canvas  # type: ignore[attr-defined]
    canvas.draw()
    box = artist.get_window_extent(canvas.get_renderer())  # type: ignore[attr-defined]
    w, h = canvas.get_width_height()
    return bool(box.x0 >= -1 and box.y0 >= -1 and box.x1 <= w + 1 and box.y1 <= h + 1)


@pytest.mark.parametrize("n", [12, 48])
def test_the_figure_holds_its_legend_or_colour_bar(n: int, tmp_path: Path) -> None:
    X, bounds, names, speeds = trials(n)
    fig = draw_manifold(FlatDecoder(), X, bounds, names, speeds)
    try:
        ax = fig.axes[0]
        legend = ax.get_legend()
        if n <= LEGEND_TRIALS_MAX:
            assert legend is not None and len(legend.get_texts()) == n
            assert inside(fig, legend)
        else:
            assert legend is None
            labels = [a.get_ylabel() for a in fig.axes[1:]]
            assert any("trial speed" in t and "48 trials" in t for t in labels)
            assert all(inside(fig, a) for a in fig.axes)
    finally:
        pyplot().close(fig)
    plot_manifold(FlatDecoder(), X, bounds, names, speeds, tmp_path / "m.png")
    assert (tmp_path / "m.png").stat().st_size > 10_000
