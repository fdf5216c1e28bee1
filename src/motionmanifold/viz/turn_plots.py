"""Figures of heading control: top-down root paths of commanded turns over the real turning trials'
paths, and speed and heading against their commands over time."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from .backend import pyplot, save_png

Array = NDArray[np.float64]


@dataclass(frozen=True, eq=False)
class GroundPath:
    """A root path on the ground (T, 2 as x, z) from where a turn starts, and the heading there
    (radians): drawn rotated so that every path starts at the origin facing up."""

    label: str
    xz: Array
    start: int = 0
    heading: float = 0.0
    stop: int | None = None  # drawn up to this frame (None: the end)

    def aligned(self) -> Array:
        """The path moved to start at the origin and turned to face +y (up) on the figure; a left
        turn goes left (x on the figure is the character's right, mirrored: -lateral)."""
        d = self.xz - self.xz[self.start]
        c, s = np.cos(self.heading), np.sin(self.heading)
        forward = d[:, 0] * s + d[:, 1] * c  # along the heading (yaw 0 faces +z)
        left = d[:, 0] * c - d[:, 1] * s  # +x is to the left of a character facing +z
        return np.stack([-left, forward], axis=1)


def plot_turn_paths(
    real: Sequence[GroundPath], synthesized: Sequence[GroundPath], path: str | Path, title: str = ""
) -> None:
    """Real turning trials' paths (grey) under the synthesized ones (coloured), each from where its
    turn starts, facing up."""
    plt = pyplot()
    fig, ax = plt.subplots(figsize=(6.5, 6.0))
    for i, p in enumerate(real):
        a = p.aligned()[p.start : p.stop]
        ax.plot(a[:, 0], a[:, 1], "-", color="0.7", lw=1.0, label="real turning trials" if i == 0 else None)
    colours = plt.get_cmap("tab10")
    for i, p in enumerate(synthesized):
        a = p.aligned()[p.start : p.stop]
        ax.plot(a[:, 0], a[:, 1], "-", color=colours(i % 10), lw=1.8, label=p.label)
        ax.plot(a[-1, 0], a[-1, 1], "o", color=colours(i % 10), ms=4)
    ax.plot([0], [0], "k^", ms=7)
    ax.set_aspect("equal", adjustable="datalim")
    ax.set_xlabel("right of the start direction (m)")
    ax.set_ylabel("along the start direction (m)")
    ax.grid(alpha=0.3)
    ax.legend(fontsize=7, loc="best")
    ax.set_title(title or "commanded turns (colour) over the real turning trials (grey)", fontsize=9)
    save_png(fig, path)
    plt.close(fig)


@dataclass(frozen=True, eq=False)
class SteeringTrace:
    """One synthesis: per frame its speed and heading (degrees) and their commands (NaN: none)."""

    label: str
    speed: Array
    speed_command: Array
    heading: Array
    heading_command: Array


def plot_steering(traces: Sequence[SteeringTrace], fps: float, path: str | Path) -> None:
    """Speed and heading against their commands over time, one column per trace."""
    plt = pyplot()
    n = max(1, len(traces))
    fig, axes = plt.subplots(2, n, figsize=(4.2 * n, 5.2), squeeze=False, sharex="col")
    for j, t in enumerate(traces):
        s = np.arange(len(t.speed)) / fps
        top, bottom = axes[0][j], axes[1][j]
        top.plot(s, t.speed, color="tab:blue", lw=1.2, label="walked (1-s mean)")
        top.plot(s, t.speed_command, "--", color="k", lw=1.0, label="commanded")
        top.set_ylabel("speed (m/s)")
        top.set_title(t.label, fontsize=9)
        bottom.plot(s, t.heading, color="tab:red", lw=1.2, label="heading")
        bottom.plot(s, t.heading_command, "--", color="k", lw=1.0, label="commanded")
        bottom.set_ylabel("heading (degrees, + left)")
        bottom.set_xlabel("time (s)")
        for ax in (top, bottom):
            ax.grid(alpha=0.3)
            ax.legend(fontsize=7, loc="best")
    save_png(fig, path)
    plt.close(fig)
