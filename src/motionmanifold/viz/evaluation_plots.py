"""Figures of the evaluation: the stabilization heatmaps (the paper's Fig. 4) and the transition
curves r_p(t), r_q(t) (Fig. 6)."""

from __future__ import annotations

from collections.abc import Mapping, Sequence
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from .backend import pyplot, save_png

Array = NDArray[np.float64]


def plot_heatmaps(matrices: Mapping[str, Array], names: Sequence[str], path: str | Path) -> None:
    """One 12 x 12 MMD-label ratio matrix per model (row: initial trial; column: label; both in
    speed order), side by side on one colour scale."""
    plt = pyplot()
    k = len(matrices)
    # at most four a row: the reference and three variants per recipe stay readable
    cols = min(k, 4)
    rows = (k + cols - 1) // cols
    fig, axes = plt.subplots(
        rows,
        cols,
        figsize=(4.8 * cols, 4.4 * rows),
        dpi=110,
        squeeze=False,
        gridspec_kw={"wspace": 0.5, "hspace": 0.6},
    )
    for ax in axes.flat[k:]:
        ax.set_axis_off()
    im = None
    for ax, (label, r) in zip(axes.flat, matrices.items(), strict=False):
        im = ax.imshow(r, cmap="viridis", vmin=0.0, vmax=1.0)
        ax.set_title(f"{label}\ndiagonal {np.mean(np.diag(r)):.2f}", fontsize=9)
        ax.set_xticks(range(len(names)), names, rotation=90, fontsize=6)
        ax.set_yticks(range(len(names)), names, fontsize=6)
        ax.set_xlabel("MMD label (slow to fast)", fontsize=8)
        ax.set_ylabel("initial trial", fontsize=8)
    if im is not None:
        fig.colorbar(im, ax=axes.ravel().tolist(), shrink=0.8, label="ratio")
    fig.suptitle("Stabilization: share of 40-frame windows per MMD label (cf. the paper's Fig. 4)")
    save_png(fig, path)


def plot_transition_curves(
    curves: Mapping[str, tuple[Array, Array]], switch: int, control: int, path: str | Path, fps: float = 60.0
) -> None:
    """(a) r_p(t) and (b) r_q(t) of each model; ``curves`` maps a label to (r_p, r_q)."""
    plt = pyplot()
    fig, (ax_p, ax_q) = plt.subplots(1, 2, figsize=(12, 4), dpi=110, sharey=True)
    for label, (r_p, r_q) in curves.items():
        t = np.arange(len(r_p))
        ax_p.plot(t, r_p, lw=1.3, label=label)
        ax_q.plot(t, r_q, lw=1.3, label=label)
    for ax, name in ((ax_p, "(a) r_p: initial state p"), (ax_q, "(b) r_q: target state q")):
        ax.axvspan(switch, switch + control, color="0.85", label="target control by q")
        ax.set(xlabel=f"frame ({fps:g} Hz)", title=name, ylim=(0, 1))
        ax.legend(fontsize=8)
    ax_p.set_ylabel("ratio of samples")
    fig.suptitle("Transition agility (cf. the paper's Fig. 6)")
    fig.tight_layout()
    save_png(fig, path)
