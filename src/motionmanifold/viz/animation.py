"""A motion as a movie: a 3D stick figure over a ground grid, leaving footprints where its feet
touch down (GIF through Pillow, MP4 through ffmpeg where it is installed)."""

from __future__ import annotations

import contextlib
import math
import subprocess
import textwrap
from collections.abc import Mapping
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np
from matplotlib import animation
from numpy.typing import NDArray

from ..errors import MotionManifoldError
from ..features.contacts import CMU_FEET, ContactConfig, FootContacts, foot_contacts
from ..fileio import atomic_path
from ..mocap.motion import Motion
from ..mocap.skeleton import Skeleton
from .backend import pyplot

Array = NDArray[np.float64]

FOOT_COLOURS = {"left": "tab:blue", "right": "tab:red"}
GRID_STEP = 0.5  # m between ground grid lines
MARGIN = 0.3  # m of room around the figure inside the view box
VIEW = (15.0, -25.0)  # camera elevation and azimuth, degrees


TITLE_SIZE = 10  # points


def _title_lines(title: str, width_inches: float, most: int = 2) -> list[str]:
    """The title wrapped to the figure's width (a long --control list ran off both edges of the
    frame), at most ``most`` lines, the last cut short with "..." if it still does not fit."""
    if not title:
        return []
    # an average glyph of the default sans-serif font is about 0.6 of its size wide
    chars = max(16, int(width_inches * 72 / (0.6 * TITLE_SIZE)))
    lines = textwrap.wrap(title, chars, break_on_hyphens=False) or [title[:chars]]
    if len(lines) > most:
        lines = lines[:most]
        lines[-1] = lines[-1][: chars - 3].rstrip() + "..."
    return lines


@dataclass(frozen=True)
class Footprint:
    """One contact run of one foot: frames ``start`` to ``stop`` (both in contact, inclusive) and
    the mean ground position (x, z) of the foot's joints over them."""

    foot: str
    start: int
    stop: int
    x: float
    z: float


def _runs(flags: NDArray[np.bool_]) -> list[tuple[int, int]]:
    """(first, last) frame of every run of True, last inclusive."""
    d = np.diff(np.concatenate([[0], flags.astype(np.int8), [0]]))
    starts, ends = np.flatnonzero(d == 1), np.flatnonzero(d == -1) - 1
    return list(zip(starts.tolist(), ends.tolist(), strict=True))


def footprints(
    positions: Array,
    skeleton: Skeleton,
    fps: float,
    contacts: FootContacts | None = None,
    *,
    feet: Mapping[str, tuple[str, ...]] = CMU_FEET,
) -> list[Footprint]:
    """Footprints of world joint positions (N, J, 3), ordered by start frame. ``contacts`` defaults
    to ``foot_contacts`` with ``feet``; ``feet`` names each contact's foot joints."""
    if contacts is None:
        contacts = foot_contacts(positions, skeleton, fps, ContactConfig(feet=dict(feet)))
    prints: list[Footprint] = []
    for foot, flags in contacts.contacts.items():
        if foot not in feet:
            raise MotionManifoldError(f"contacts name a foot {foot!r} that has no joints in {sorted(feet)}")
        js = [skeleton.index(n) for n in feet[foot]]
        for s, e in _runs(np.asarray(flags, dtype=bool)):
            x, z = positions[s : e + 1, js][:, :, [0, 2]].reshape(-1, 2).mean(axis=0)
            prints.append(Footprint(foot, s, e, float(x), float(z)))
    prints.sort(key=lambda p: (p.start, p.foot))
    return prints


def frame_indices(
    n_frames: int, fps: float, fps_out: float, max_frames: int | None = None
) -> tuple[NDArray[np.int64], float]:
    """Source frames to show and the rate to play them at: the frame nearest each ``1 / fps_out``
    step, never repeating a frame (a faster ``fps_out`` plays every frame at ``fps``)."""
    step = max(1.0, fps / fps_out)
    n_out = math.floor((n_frames - 1) / step + 1e-9) + 1
    if max_frames is not None:
        n_out = min(n_out, max_frames)
    idx = np.minimum(np.round(np.arange(n_out) * step).astype(np.int64), n_frames - 1)
    return idx, fps / step


def _writer(path: Path, fps: float) -> animation.AbstractMovieWriter:
    suffix = path.suffix.lower()
    if suffix == ".gif":
        # the stubs say int, but both writers take any positive rate (ffmpeg as -framerate 29.97)
        return animation.PillowWriter(fps=fps)  # type: ignore[arg-type]
    if suffix == ".mp4":
        if not animation.writers.is_available("ffmpeg"):
            raise MotionManifoldError(f"cannot write {path}: ffmpeg not found; write a .gif instead")
        return animation.FFMpegWriter(fps=fps)  # type: ignore[arg-type]
    raise MotionManifoldError(f"cannot write {path}: unknown movie type {path.suffix!r} (use .gif or .mp4)")


def _available_feet(skeleton: Skeleton) -> dict[str, tuple[str, ...]]:
    return {f: names for f, names in CMU_FEET.items() if all(n in skeleton.names for n in names)}


def _ground_y(plane: tuple[float, float, float], x: Array, z: Array) -> Array:
    a, b, c = plane
    return np.asarray(a * x + b * z + c, dtype=np.float64)


def _grid(y: float, x0: float, x1: float, z0: float, z1: float) -> Array:
    """Ground grid lines at height ``y`` inside [x0, x1] x [z0, z1] as one NaN-separated polyline
    (M, 3), on the world's grid spacing so that the floor seems to stay put as the camera moves."""
    xs = np.arange(math.ceil(x0 / GRID_STEP), math.floor(x1 / GRID_STEP) + 1) * GRID_STEP
    zs = np.arange(math.ceil(z0 / GRID_STEP), math.floor(z1 / GRID_STEP) + 1) * GRID_STEP
    ends = [((x, z0), (x, z1)) for x in xs] + [((x0, z), (x1, z)) for z in zs]
    pts = np.full((len(ends), 3, 3), np.nan)
    for k, (p, q) in enumerate(ends):
        pts[k, 0, [0, 2]] = p
        pts[k, 1, [0, 2]] = q
    pts[:, :2, 1] = y
    return pts.reshape(-1, 3)


def _set_line(line: Any, pts: Array) -> None:
    # data (x, y, z), y up -> matplotlib (x, z, y), z up
    line.set_data_3d(pts[:, 0], pts[:, 2], pts[:, 1])


def animate(
    motion: Motion,
    path: str | Path,
    *,
    fps_out: float = 30.0,
    title: str = "",
    follow: bool = True,
    size: tuple[float, float] = (6.0, 4.0),
    dpi: int = 80,
    max_frames: int | None = None,
) -> Path:
    """Render ``motion`` to ``path`` (.gif, or .mp4 with ffmpeg) and return the path.

    ``follow`` keeps the view box centred on the root horizontally; otherwise it spans the whole
    motion. Footprints (CMU foot joints, where the skeleton has them) appear as each contact starts.
    """
    path = Path(path)
    if not (math.isfinite(fps_out) and fps_out > 0):
        raise MotionManifoldError(f"output frame rate {fps_out} is not positive")
    if max_frames is not None and max_frames < 1:
        raise MotionManifoldError(f"max_frames must be at least 1, got {max_frames}")
    if dpi < 1 or not all(math.isfinite(v) and v > 0 for v in size):
        raise MotionManifoldError(f"figure size {size} at {dpi} dpi is not positive")
    if motion.n_frames == 0:
        raise MotionManifoldError(f"motion {motion.name!r} has no frames to animate")
    idx, rate = frame_indices(motion.n_frames, motion.fps, fps_out, max_frames)
    writer = _writer(path, rate)  # before any rendering, so a bad path fails at once
    if not path.parent.is_dir():
        raise MotionManifoldError(f"cannot write {path}: directory {path.parent} does not exist")

    sk = motion.skeleton
    pos = motion.joint_positions()
    feet = _available_feet(sk)
    prints: list[Footprint] = []
    if feet:
        fc = foot_contacts(pos, sk, motion.fps, ContactConfig(feet=feet))
        prints = footprints(pos, sk, motion.fps, fc, feet=feet)
        plane = fc.plane
    else:
        plane = (0.0, 0.0, float(pos[:, :, 1].min()))
    root = pos[:, 0]

    # one view box size for the whole movie, so the scale never jumps
    if follow:
        reach = float(np.linalg.norm(pos[:, :, [0, 2]] - root[:, None, [0, 2]], axis=-1).max())
        half = np.full(2, max(1.0, reach + MARGIN))
        centres = root[:, [0, 2]]
    else:
        lo, hi = pos[:, :, [0, 2]].min(axis=(0, 1)), pos[:, :, [0, 2]].max(axis=(0, 1))
        half = np.maximum(1.0, (hi - lo) / 2 + MARGIN)
        centres = np.broadcast_to((lo + hi) / 2, (motion.n_frames, 2))
    # the grid is drawn level at the floor height under the root: the fitted plane is exact near
    # the feet, but its sideways tilt is poorly determined by a straight walk and would tip a
    # grid a metre wide visibly
    ground = _ground_y(plane, root[:, 0], root[:, 2])
    y0 = float(min(ground.min(), pos[:, :, 1].min())) - 0.05
    y1 = float(pos[:, :, 1].max()) + 0.1

    bones = np.array([(p, j) for j, p in enumerate(sk.parents) if p >= 0], dtype=np.int64).reshape(-1, 2)
    starts = {f: np.array([p.start for p in prints if p.foot == f], dtype=np.int64) for f in feet}
    spots = {
        f: np.array([[p.x, 0.0, p.z] for p in prints if p.foot == f], dtype=np.float64).reshape(-1, 3)
        for f in feet
    }
    for s in spots.values():
        s[:, 1] = _ground_y(plane, s[:, 0], s[:, 2]) + 0.002  # just above the grid

    plt = pyplot()
    fig = plt.figure(figsize=size, dpi=dpi)
    try:
        lines = _title_lines(title, size[0])
        ax = fig.add_axes(
            (0.0, 0.0, 1.0, 1.0 - 0.07 * len(lines) - (0.01 if lines else 0.0)), projection="3d"
        )
        ax.set_axis_off()
        # the camera looks down on the floor, so a fixed draw order is right and saves depth sorting
        ax.computed_zorder = False
        ax.set_box_aspect((2 * half[0], 2 * half[1], y1 - y0), zoom=1.15)
        ax.view_init(elev=VIEW[0], azim=VIEW[1])
        ax.set_zlim(y0, y1)
        grid_line = ax.plot([], [], [], color="0.75", lw=0.6, zorder=1)[0]
        foot_lines = {
            f: ax.plot(
                [],
                [],
                [],
                ls="none",
                marker="o",
                ms=5,
                color=FOOT_COLOURS.get(f, "tab:green"),
                alpha=0.8,
                zorder=2,
                label=f"{f} foot",
            )[0]
            for f in feet
        }
        body = ax.plot([], [], [], color="0.15", lw=2.0, solid_capstyle="round", zorder=3)[0]
        if lines:
            fig.suptitle("\n".join(lines), fontsize=TITLE_SIZE)
        if feet:
            fig.legend(handles=list(foot_lines.values()), loc="lower left", fontsize=8, frameon=False)
        clock = fig.text(0.98, 0.02, "", ha="right", va="bottom", fontsize=8, family="monospace")

        with atomic_path(path, suffix=path.suffix.lower()) as tmp:
            writer.setup(fig, tmp, dpi=dpi)
            try:
                for f in idx.tolist():
                    cx, cz = centres[f]
                    x0, x1, z0, z1 = cx - half[0], cx + half[0], cz - half[1], cz + half[1]
                    # matplotlib's x, y, z = data x, z, y is a mirror image (x cross z = -y);
                    # reversing the x axis puts the left foot back on the character's left
                    ax.set_xlim(x1, x0)
                    ax.set_ylim(z0, z1)
                    _set_line(grid_line, _grid(float(ground[f]), x0, x1, z0, z1))
                    for foot, line in foot_lines.items():
                        s = spots[foot][: np.searchsorted(starts[foot], f, side="right")]
                        inside = (s[:, 0] >= x0) & (s[:, 0] <= x1) & (s[:, 2] >= z0) & (s[:, 2] <= z1)
                        _set_line(line, s[inside])
                    seg = np.full((len(bones), 3, 3), np.nan)
                    seg[:, 0], seg[:, 1] = pos[f, bones[:, 0]], pos[f, bones[:, 1]]
                    _set_line(body, seg.reshape(-1, 3))
                    clock.set_text(f"{f / motion.fps:6.2f} s")
                    writer.grab_frame()
            except BaseException:
                if isinstance(writer, animation.MovieWriter):
                    # reap the ffmpeg child; the half-written file goes with the temp path
                    with contextlib.suppress(Exception):
                        writer.finish()
                raise
            try:
                writer.finish()
            except subprocess.CalledProcessError as e:
                raise MotionManifoldError(f"cannot write {path}: ffmpeg failed ({e})") from None
    finally:
        plt.close(fig)
    return path
