"""Figures of syntheses: the paper's Fig. 3 (latent paths over the GP confidence, right-knee height
over time, a strip of poses) and Fig. 5 (a transition from a slow to a brisk walk, poses along the
path with the footprints of the foot contacts)."""

from __future__ import annotations

from collections.abc import Sequence
from dataclasses import dataclass
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from ..mocap.motion import Motion
from .animation import footprints
from .backend import pyplot, save_png

Array = NDArray[np.float64]
KNEE = "rtibia"  # the CMU joint at the right knee (where the tibia starts)


@dataclass(frozen=True, eq=False)
class SynthesisTrace:
    """One synthesis to draw: its label, latent path (T, d) and motion."""

    label: str
    latents: Array
    motion: Motion


def walking_frame(positions: Array) -> tuple[Array, Array]:
    """Unit forward and lateral ground directions of a walk: the root's overall displacement, so a
    side view of a straight walk shows it in profile."""
    d = positions[-1, 0, [0, 2]] - positions[0, 0, [0, 2]]
    norm = float(np.linalg.norm(d))
    fwd = d / norm if norm > 1e-6 else np.array([1.0, 0.0])
    return fwd, np.array([-fwd[1], fwd[0]])


def side_view(positions: Array, forward: Array) -> tuple[Array, Array]:
    """Joint positions (..., J, 3) -> (forward coordinate, height) on the walking plane."""
    return positions[..., 0] * forward[0] + positions[..., 2] * forward[1], positions[..., 1]


def _bones(parents: Sequence[int]) -> list[tuple[int, int]]:
    return [(j, p) for j, p in enumerate(parents) if p >= 0]


def _draw_pose(
    ax: object, u: Array, v: Array, bones: list[tuple[int, int]], colour: object, lw: float = 1.2
) -> None:
    for j, p in bones:
        ax.plot([u[p], u[j]], [v[p], v[j]], "-", color=colour, lw=lw, solid_capstyle="round")  # type: ignore[attr-defined]


def plot_synthesis_overview(
    traces: Sequence[SynthesisTrace],
    path: str | Path,
    background: tuple[Array, Array, Array] | None = None,
    max_variance: float | None = None,
    dims: tuple[int, int] = (0, 1),
    strip_start_s: float = 1.5,
    strip_hz: float = 6.0,
    strip_poses: int = 8,
    title: str = "",
) -> None:
    """Fig. 3: (a) latent paths over the variance heatmap ``background`` (grid A, B, variance from
    :func:`viz.manifold_plot.variance_grid`), (b) right-knee height over time, (c) per trace a strip
    of poses sampled at ``strip_hz`` from ``strip_start_s`` seconds on."""
    plt = pyplot()
    n = len(traces)
    fig = plt.figure(figsize=(13, 4.2 + 1.6 * n), dpi=110)
    grid = fig.add_gridspec(1 + n, 2, height_ratios=[3.2] + [1.4] * n)
    ax_a = fig.add_subplot(grid[0, 0])
    ax_b = fig.add_subplot(grid[0, 1])
    colours = plt.get_cmap("tab10")(np.arange(n))
    if background is not None:
        A, B, var = background
        mesh = ax_a.pcolormesh(A, B, var, cmap="jet_r", shading="auto", vmin=0.0, vmax=max_variance)
        fig.colorbar(mesh, ax=ax_a, label="GP variance (red = confident)")
    for k, t in enumerate(traces):
        ax_a.plot(t.latents[:, dims[0]], t.latents[:, dims[1]], "-", lw=1.0, color=colours[k], label=t.label)
        ax_a.plot(t.latents[0, dims[0]], t.latents[0, dims[1]], "o", color=colours[k], ms=4)
        m = t.motion
        knee = m.joint_positions()[:, m.skeleton.index(KNEE), 1]
        ax_b.plot(np.arange(m.n_frames) / m.fps, knee, "-", lw=1.0, color=colours[k], label=t.label)
    ax_a.set(xlabel=f"latent dim {dims[0] + 1}", ylabel=f"latent dim {dims[1] + 1}", title="(a) latent paths")
    ax_a.legend(fontsize=7, loc="best")
    ax_b.set(xlabel="time (s)", ylabel="right knee height (m)", title="(b) right knee height")
    ax_b.legend(fontsize=7, loc="upper right")
    for k, t in enumerate(traces):
        ax = fig.add_subplot(grid[1 + k, :])
        m = t.motion
        pos = m.joint_positions()
        fwd, _ = walking_frame(pos)
        step = max(1, round(m.fps / strip_hz))
        first = min(round(strip_start_s * m.fps), max(0, m.n_frames - 1))
        frames = list(range(first, m.n_frames, step))[:strip_poses]
        bones = _bones(m.skeleton.parents)
        for i, f in enumerate(frames):
            u, v = side_view(pos[f], fwd)
            # each pose in its own slot, keeping its height above the ground
            _draw_pose(ax, u - u[0] + 1.0 * i, v, bones, colours[k])
        ax.set_aspect("equal")
        ax.set_xticks([])
        ax.set_ylabel("m")
        ax.set_title(
            f"(c) {t.label}: poses at {strip_hz:g} Hz from {strip_start_s:g} s", fontsize=9, loc="left"
        )
    fig.suptitle(title or "Synthesis under default control (cf. the paper's Fig. 3)")
    fig.tight_layout()
    save_png(fig, path)


def plot_transition(
    motion: Motion,
    control: Sequence[str],
    path: str | Path,
    speeds: dict[str, float] | None = None,
    spacing: float = 0.35,
    title: str = "",
) -> None:
    """Fig. 5: the poses of a controlled synthesis drawn every ``spacing`` metres where they are on the
    walk (side view), coloured by the control in force, the footprints of its foot contacts on the
    ground, and below, the forward speed over time against the speeds of the trials in ``speeds``."""
    plt = pyplot()
    pos = motion.joint_positions()
    fwd, _ = walking_frame(pos)
    bones = _bones(motion.skeleton.parents)
    labels = list(dict.fromkeys(c or "default" for c in control))
    cmap = plt.get_cmap("tab10")
    colour = {name: cmap(i) for i, name in enumerate(labels)}
    fig, (ax, ax_s) = plt.subplots(2, 1, figsize=(14, 6.5), dpi=110, height_ratios=[2.2, 1.0])
    last = -np.inf
    for f in range(motion.n_frames):
        u, v = side_view(pos[f], fwd)
        # a pose each ``spacing`` metres of progress, so slow and fast stretches read alike
        if u[0] - last >= spacing or f == motion.n_frames - 1:
            _draw_pose(ax, u, v, bones, colour[control[f] or "default"], lw=0.9)
            last = u[0]
    ground = float(np.quantile(pos[:, :, 1], 0.005))
    for fp in footprints(pos, motion.skeleton, motion.fps):
        u = fp.x * fwd[0] + fp.z * fwd[1]
        marker = "^" if fp.foot == "left" else "v"
        ax.plot(u, ground - 0.04, marker, ms=5, color="tab:blue" if fp.foot == "left" else "tab:red")
    ax.axhline(ground, color="0.6", lw=0.8)
    ax.set_aspect("equal")
    ax.set(xlabel="forward (m)", ylabel="height (m)")
    handles = [plt.Line2D([], [], color=colour[n], lw=2, label=n) for n in labels]
    handles += [
        plt.Line2D([], [], ls="", marker="^", color="tab:blue", label="left footprint"),
        plt.Line2D([], [], ls="", marker="v", color="tab:red", label="right footprint"),
    ]
    ax.legend(handles=handles, fontsize=7, loc="lower left", bbox_to_anchor=(0.0, 1.0), ncol=len(handles))
    t = np.arange(motion.n_frames) / motion.fps
    root = pos[:, 0, [0, 2]]
    speed = np.zeros(motion.n_frames)
    speed[1:] = (np.diff(root, axis=0) @ fwd) * motion.fps
    speed[0] = speed[1] if motion.n_frames > 1 else 0.0
    width = max(1, round(0.25 * motion.fps))  # a quarter-second mean: the within-stride surge averages out
    smooth = np.convolve(speed, np.ones(width) / width, mode="same")
    ax_s.plot(t, smooth, "k-", lw=1.2, label="synthesis (0.25 s mean)")
    for name, sp in (speeds or {}).items():
        ax_s.axhline(sp, ls="--", lw=0.9, color=colour.get(name, "0.5"), label=f"{name} ({sp:.2f} m/s)")
    on = np.array([c != "" for c in control])
    if on.any():
        ax_s.fill_between(
            t, 0, 1, where=on, color="0.85", transform=ax_s.get_xaxis_transform(), label="target control"
        )
    ax_s.set(xlabel="time (s)", ylabel="forward speed (m/s)")
    ax_s.legend(fontsize=7, loc="lower right")
    fig.suptitle(title or "Transition under target control (cf. the paper's Fig. 5)")
    fig.tight_layout()
    save_png(fig, path)


@dataclass(frozen=True, eq=False)
class SpeedTrace:
    """Commanded against achieved speed over time for one synthesis (all (T,), m/s): the command
    (NaN where none), the centred 1-s speed of the root, and the trial speeds it blends between."""

    title: str
    fps: float
    command: Array
    achieved: Array
    trial_speeds: Sequence[float] = ()


def plot_speed_control(traces: Sequence[SpeedTrace], path: str | Path) -> None:
    """One panel per trace: the commanded speed (dashed) and the achieved centred 1-s speed (solid)
    over time, the trials' speeds as faint lines, and the 0.1 m/s band around the command."""
    plt = pyplot()
    fig, axes = plt.subplots(len(traces), 1, figsize=(10, 3.0 * len(traces)), dpi=110, squeeze=False)
    for ax, tr in zip(axes[:, 0], traces, strict=True):
        t = np.arange(len(tr.command)) / tr.fps
        for sp in tr.trial_speeds:
            ax.axhline(sp, color="0.88", lw=0.8, zorder=0)
        ax.fill_between(t, tr.command - 0.1, tr.command + 0.1, color="tab:orange", alpha=0.15, lw=0,
                        label="command +- 0.1 m/s")  # fmt: skip
        ax.plot(t, tr.command, "--", color="tab:orange", lw=1.5, label="commanded")
        ax.plot(t, tr.achieved, "-", color="k", lw=1.2, label="achieved (centred 1-s mean)")
        ax.set(xlabel="time (s)", ylabel="forward speed (m/s)", title=tr.title)
        ax.legend(fontsize=7, loc="lower right")
    fig.tight_layout()
    save_png(fig, path)
