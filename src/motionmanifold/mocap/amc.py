"""Acclaim AMC motion files (CMU mocap), read against their ASF skeleton by our own parser.

Header keywords ``:FULLY-SPECIFIED`` and ``:DEGREES``/``:RADIANS`` are honoured; frames must be
numbered 1..N without gaps and, being fully specified, list every animated bone exactly once.

Some CMU trials start with a bone's values all exactly 0 for a few frames before the capture finds
it (subject 16: 16_23's right arm for 3 frames, 16_28's for 6, ...): a limb snapped to the bind
pose. Such a leading run (at most ZERO_START_MAX frames, followed by real values) is held at the
bone's first real frame, and a warning names the file, the bones and the frames.
"""

from __future__ import annotations

import logging
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from ..errors import MocapFormatError
from .asf import AsfSkeleton
from .motion import Motion
from .rotations import euler_to_matrix
from .text import is_number_token, last_line, read_text, text_lines

CMU_FPS = 120.0
ZERO_START_MAX = 30  # frames (0.25 s at 120 Hz): a longer leading run of zeros is left as it is

_log = logging.getLogger(__name__)


def read_amc(path: str | Path, asf: AsfSkeleton, fps: float = CMU_FPS, name: str | None = None) -> Motion:
    p = Path(path)
    text = read_text(p, "motion file")
    return parse_amc(text, asf, fps=fps, path=str(p), name=p.stem if name is None else name)


def _channel_layout(asf: AsfSkeleton) -> dict[str, tuple[int, int]]:
    """Column span of each bone's values in one frame's row; the root has six."""
    spans: dict[str, tuple[int, int]] = {"root": (0, 6)}
    col = 6
    for n in asf.joint_order[1:]:
        k = len(asf.bones[n].dofs)
        if k:
            spans[n] = (col, col + k)
            col += k
    return spans


def parse_amc(
    text: str, asf: AsfSkeleton, fps: float = CMU_FPS, path: str | None = None, name: str = ""
) -> Motion:
    """Parse AMC text into a :class:`Motion` on ``asf.to_skeleton()``."""
    spans = _channel_layout(asf)
    width = max(stop for _, stop in spans.values())
    lines = text_lines(text)
    degrees = asf.angle_unit == "deg"
    fully_specified = False

    frame_rows: list[list[tuple[str, list[str], int]]] = []
    current: list[tuple[str, list[str], int]] | None = None
    current_line = 0
    for lineno, raw in enumerate(lines, start=1):
        tokens = raw.split()
        if not tokens or tokens[0].startswith("#"):
            continue
        head = tokens[0]
        if head.startswith(":"):
            if frame_rows or current is not None:
                raise MocapFormatError(path, lineno, f"header keyword {head!r} after the first frame")
            key = head.upper()
            if key == ":FULLY-SPECIFIED":
                fully_specified = True
            elif key == ":DEGREES":
                degrees = True
            elif key == ":RADIANS":
                degrees = False
            else:
                raise MocapFormatError(path, lineno, f"unknown AMC keyword {head!r}")
            continue
        if len(tokens) == 1 and is_number_token(head):
            if current is not None:
                _check_frame(current, spans, path, current_line, lineno)
                frame_rows.append(current)
            expected = len(frame_rows) + 1
            if int(head) != expected:
                raise MocapFormatError(path, lineno, f"frame number {head} where {expected} was expected")
            current, current_line = [], lineno
            continue
        if current is None:
            raise MocapFormatError(path, lineno, f"{head!r} before the first frame number")
        if head not in spans:
            known = head in asf.bones
            why = "has no dof in the skeleton" if known else "is not a bone of the skeleton"
            raise MocapFormatError(path, lineno, f"bone {head!r} {why}")
        current.append((head, tokens[1:], lineno))
    if current is not None:
        _check_frame(current, spans, path, current_line, last_line(lines) + 1)
        frame_rows.append(current)
    if not frame_rows:
        raise MocapFormatError(path, last_line(lines), "no frames (empty or truncated AMC file)")
    if not fully_specified:
        raise MocapFormatError(path, 1, "AMC file is not ':FULLY-SPECIFIED'")

    values = _values_matrix(frame_rows, spans, width, path)
    values, held = hold_zero_start(values, spans)
    if held:
        runs = ", ".join(f"{bone} ({k})" for bone, k in held.items())
        _log.warning(
            "%s: zero-filled first frames held at each bone's first captured frame: %s",
            path or name or "AMC",
            runs,
        )
    return _build_motion(values, spans, asf, np.pi / 180.0 if degrees else 1.0, fps, name)


def hold_zero_start(
    values: NDArray[np.float64], spans: dict[str, tuple[int, int]], longest: int = ZERO_START_MAX
) -> tuple[NDArray[np.float64], dict[str, int]]:
    """``values`` with each bone's leading run of all-zero frames (1..``longest`` frames, then a
    frame with a value that is not 0) replaced by its first such frame; and bone -> frames held.
    The root is left alone (a trial may start at the origin)."""
    out, held = values, {}
    for bone, (start, stop) in spans.items():
        if bone == "root":
            continue
        live = np.flatnonzero(np.any(values[:, start:stop] != 0.0, axis=1))
        if not live.size or not 0 < live[0] <= longest:
            continue
        if out is values:
            out = values.copy()
        k = int(live[0])
        out[:k, start:stop] = values[k, start:stop]
        held[bone] = k
    return out, held


def _check_frame(
    frame: list[tuple[str, list[str], int]],
    spans: dict[str, tuple[int, int]],
    path: str | None,
    frame_line: int,
    next_line: int,
) -> None:
    seen: set[str] = set()
    for bone, vals, lineno in frame:
        start, stop = spans[bone]
        if len(vals) != stop - start:
            raise MocapFormatError(
                path, lineno, f"bone {bone!r} needs {stop - start} values, found {len(vals)}"
            )
        if bone in seen:
            raise MocapFormatError(path, lineno, f"bone {bone!r} appears twice in one frame")
        seen.add(bone)
    missing = [b for b in spans if b not in seen]
    if missing:
        raise MocapFormatError(
            path, frame_line, f"frame lacks bone(s) {', '.join(missing)} (truncated file?)"
        )


def _values_matrix(
    frames: list[list[tuple[str, list[str], int]]],
    spans: dict[str, tuple[int, int]],
    width: int,
    path: str | None,
) -> NDArray[np.float64]:
    """All frames' numbers as an (N, width) matrix in layout order, converted in one numpy call."""
    cols = np.concatenate([np.arange(*spans[b]) for b, _, _ in frames[0]])
    same_order = all(
        len(f) == len(frames[0]) and all(a[0] == b[0] for a, b in zip(f, frames[0], strict=True))
        for f in frames
    )
    tokens = [t for f in frames for _, vals, _ in f for t in vals]
    try:
        flat = np.array(tokens, dtype=np.float64)
    except ValueError:
        flat = None
    if flat is None or not np.all(np.isfinite(flat)):
        for f in frames:
            for bone, vals, lineno in f:
                for t in vals:
                    try:
                        v = float(t)
                    except ValueError:
                        raise MocapFormatError(
                            path, lineno, f"bone {bone!r}: {t!r} is not a number"
                        ) from None
                    if not np.isfinite(v):
                        raise MocapFormatError(path, lineno, f"bone {bone!r}: value {t!r} is not finite")
        raise AssertionError("unreachable: a token failed to convert")
    out = np.empty((len(frames), width))
    if same_order:
        out[:, cols] = flat.reshape(len(frames), width)
        return out
    pos = 0
    for i, f in enumerate(frames):
        for bone, vals, _ in f:
            start, stop = spans[bone]
            out[i, start:stop] = flat[pos : pos + len(vals)]
            pos += len(vals)
    return out


def _build_motion(
    values: NDArray[np.float64],
    spans: dict[str, tuple[int, int]],
    asf: AsfSkeleton,
    angle_scale: float,
    fps: float,
    name: str,
) -> Motion:
    skeleton = asf.to_skeleton()
    n = values.shape[0]
    rotations = np.broadcast_to(np.eye(3), (n, skeleton.n_joints, 3, 3)).copy()
    root_vals = values[:, 0:6]
    order = asf.root_order
    trans = np.stack([root_vals[:, order.index(c)] for c in ("TX", "TY", "TZ")], axis=1)
    rot_channels = [c for c in order if c.startswith("R")]
    root_angles = np.stack([root_vals[:, order.index(c)] for c in rot_channels], axis=1) * angle_scale
    c_root = asf.root_axis_matrix()
    rotations[:, 0] = c_root @ euler_to_matrix(root_angles, "".join(c[1] for c in rot_channels)) @ c_root.T
    for j, bone in enumerate(skeleton.names[1:], start=1):
        if bone not in spans:
            continue
        start, stop = spans[bone]
        dofs = asf.bones[bone].dofs
        c = asf.bone_axis_matrix(bone)
        local = euler_to_matrix(values[:, start:stop] * angle_scale, "".join(d[1].upper() for d in dofs))
        rotations[:, j] = c @ local @ c.T
    root_positions = (trans + asf.root_position) * asf.metres_per_unit
    return Motion(skeleton=skeleton, rotations=rotations, root_positions=root_positions, fps=fps, name=name)
