"""The latent space over its GP confidence (the paper's Fig. 3a): a variance heatmap behind the
training paths, one colour per trial, legend ordered by speed; past LEGEND_TRIALS_MAX trials the
paths are coloured by speed on a colour bar instead (a legend of 48 trials runs off the figure)."""

from __future__ import annotations

from collections.abc import Sequence
from pathlib import Path
from typing import Any, Protocol

import numpy as np
import torch
from numpy.typing import NDArray

from ..fileio import atomic_path
from .backend import pyplot

LEGEND_TRIALS_MAX = 16


class VarianceDecoder(Protocol):
    """What the plot asks of the GP (``manifold.decoder.GPDecoder`` has it): described here, not
    imported, because viz draws for the packages above it (manifold among them) and never imports
    them."""

    @property
    def Z(self) -> torch.Tensor: ...  # the points the GP conditions on: their device and dtype
    @property
    def log_variance(self) -> torch.Tensor: ...  # the kernel's signal variance (log)
    def decode_variance(self, x: torch.Tensor) -> torch.Tensor: ...


def variance_grid(
    decoder: VarianceDecoder, X: NDArray[np.float64], dims: tuple[int, int], resolution: int = 120
) -> tuple[NDArray[np.float64], NDArray[np.float64], NDArray[np.float64]]:
    """GP variance on a grid over latent ``dims``. With more than two latent dims, each grid point
    takes its other coordinates from the training latent nearest to it in the plotted plane: the
    confidence on the sheet that the data spans."""
    i, j = dims
    lo, hi = X[:, [i, j]].min(axis=0), X[:, [i, j]].max(axis=0)
    pad = 0.15 * (hi - lo)
    gi = np.linspace(lo[0] - pad[0], hi[0] + pad[0], resolution)
    gj = np.linspace(lo[1] - pad[1], hi[1] + pad[1], resolution)
    A, B = np.meshgrid(gi, gj)
    plane = np.stack([A.ravel(), B.ravel()], axis=1)
    dev = decoder.Z.device
    with torch.no_grad():
        Xt = torch.as_tensor(X, dtype=decoder.Z.dtype, device=dev)
        pts = Xt[torch.cdist(torch.as_tensor(plane, dtype=Xt.dtype, device=dev), Xt[:, [i, j]]).argmin(dim=1)]
        pts[:, i] = torch.as_tensor(plane[:, 0], dtype=Xt.dtype, device=dev)
        pts[:, j] = torch.as_tensor(plane[:, 1], dtype=Xt.dtype, device=dev)
        var = torch.cat([decoder.decode_variance(pts[k : k + 2048]) for k in range(0, len(pts), 2048)])
    return A, B, var.cpu().numpy().reshape(A.shape)


def plot_manifold(
    decoder: VarianceDecoder,
    X: NDArray[np.float64],
    bounds: Sequence[int],
    names: Sequence[str],
    speeds: Sequence[float],
    path: str | Path,
    dims: tuple[int, int] = (0, 1),
    title: str = "",
    paths: Sequence[tuple[str, NDArray[np.float64]]] = (),
) -> None:
    """Write the figure to ``path`` (PNG). ``bounds`` splits X into trials (in speed order);
    ``paths`` adds extra latent paths (e.g. syntheses), drawn dashed."""
    plt = pyplot()
    fig = draw_manifold(decoder, X, bounds, names, speeds, dims, title, paths)
    with atomic_path(path, suffix=".png") as tmp:
        fig.savefig(tmp, format="png")
    plt.close(fig)


def draw_manifold(
    decoder: VarianceDecoder,
    X: NDArray[np.float64],
    bounds: Sequence[int],
    names: Sequence[str],
    speeds: Sequence[float],
    dims: tuple[int, int] = (0, 1),
    title: str = "",
    paths: Sequence[tuple[str, NDArray[np.float64]]] = (),
) -> Any:
    """The figure of :func:`plot_manifold` (a matplotlib Figure), laid out, not yet written."""
    plt = pyplot()
    from matplotlib import patheffects
    from matplotlib.cm import ScalarMappable
    from matplotlib.colors import Normalize

    A, B, var = variance_grid(decoder, X, dims)
    fig, ax = plt.subplots(figsize=(8, 6.5), dpi=120)
    # confidence = low variance; red high, blue low, as in the paper's Fig. 3a
    mesh = ax.pcolormesh(
        A, B, var, cmap="jet_r", shading="auto", vmin=0.0, vmax=float(decoder.log_variance.exp())
    )
    fig.colorbar(mesh, ax=ax, label="GP variance (eq. 4): red = high confidence, blue = low")
    halo = [patheffects.withStroke(linewidth=2.4, foreground="white")]
    many = len(names) > LEGEND_TRIALS_MAX
    viridis = plt.get_cmap("viridis")
    if many:
        norm = Normalize(min(speeds), max(speeds))
        colours = viridis(norm(np.asarray(speeds, dtype=np.float64)))
        fig.colorbar(ScalarMappable(norm, viridis), ax=ax, label=f"trial speed (m/s), {len(names)} trials")
    else:
        colours = viridis(np.linspace(0, 1, len(names)))
    for k, (name, speed) in enumerate(zip(names, speeds, strict=True)):
        seg = X[bounds[k] : bounds[k + 1]]
        label = None if many else f"{name} ({speed:.2f} m/s)"
        ax.plot(
            seg[:, dims[0]], seg[:, dims[1]], "-", lw=1.1, color=colours[k], path_effects=halo, label=label
        )
        ax.plot(seg[0, dims[0]], seg[0, dims[1]], "o", ms=3, color=colours[k])
    for label, p in paths:
        ax.plot(p[:, dims[0]], p[:, dims[1]], "--", lw=1.5, label=label)
    ax.set_xlabel(f"latent dim {dims[0] + 1}")
    ax.set_ylabel(f"latent dim {dims[1] + 1}")
    ax.set_title(title or "Latent manifold: training paths over the GP variance")
    if not many or paths:
        ax.legend(
            fontsize=7,
            loc="upper left",
            bbox_to_anchor=(1.32 if not many else 1.5, 1.0),
            title="path" if many else "trial (slow to fast)",
        )
    fig.tight_layout()
    return fig
