"""BVH read and write, behind our own small interface; pybvh does the parsing and writing.

We validate a file's structure ourselves first, so every defect is reported with its line, and
convert between pybvh's Euler channels and our :class:`Motion` (rotation matrices, metres).
Files we write hold metres, y up, zero root offset and ``Z Y X`` rotation channels.
"""

from __future__ import annotations

import math
import warnings
from pathlib import Path

import numpy as np
import pybvh

from ..errors import MocapFormatError
from ..fileio import atomic_path
from .motion import Motion
from .rotations import bvh_euler_to_matrix, matrix_to_bvh_euler
from .skeleton import Skeleton
from .text import is_number_token, last_line, read_text, text_lines

_CHANNELS = {f"{a}{k}" for a in "XYZ" for k in ("position", "rotation")}
WRITE_ORDER = "ZYX"
MIN_FRAME_TIME = 1e-6  # a million frames per second; below that 1 / t overflows in readers


def validate_bvh_text(text: str, path: str | None = None) -> int:
    """Check the structure of BVH text; return the number of channels per frame.

    Supports what pybvh models: one root with 3 position and 3 rotation channels, joints with
    exactly 3 rotation channels, end sites with an offset only.
    """
    lines = text_lines(text)
    depth = 0
    n_channels = 0
    expect_brace = False
    node: str | None = None  # "ROOT", "JOINT" or "End" of the block being read
    has_offset = has_channels = False
    roots = 0
    motion_line = 0
    names: set[str] = set()
    for lineno, raw in enumerate(lines, start=1):
        tokens = raw.split()
        if not tokens:
            continue
        head = tokens[0]
        if expect_brace:
            if head != "{":
                raise MocapFormatError(path, lineno, f"expected '{{' after the {node} line, found {head!r}")
            expect_brace = False
            depth += 1
            continue
        if head == "HIERARCHY" and lineno == _first_content_line(lines):
            continue
        if head in ("ROOT", "JOINT") or (head == "End" and tokens[1:2] == ["Site"]):
            if node is not None and not (has_offset and (has_channels or node == "End")):
                raise MocapFormatError(path, lineno, f"{node} block lacks OFFSET or CHANNELS")
            if head == "ROOT":
                roots += 1
                if roots > 1 or depth != 0:
                    raise MocapFormatError(path, lineno, "only one ROOT, at the top level, is supported")
            elif depth == 0 or node == "End":
                raise MocapFormatError(path, lineno, f"{head} outside a joint block")
            if head != "End":
                if len(tokens) != 2:
                    raise MocapFormatError(path, lineno, f"{head} needs exactly one name")
                if not tokens[1].isascii() or not tokens[1].isprintable():
                    raise MocapFormatError(path, lineno, f"joint name {tokens[1]!r} is not plain ASCII")
                if tokens[1] in names:
                    raise MocapFormatError(path, lineno, f"joint name {tokens[1]!r} is used twice")
                names.add(tokens[1])
            node, has_offset, has_channels, expect_brace = head, False, False, True
        elif head == "OFFSET":
            if node is None or has_offset:
                raise MocapFormatError(path, lineno, "OFFSET outside a joint block or given twice")
            _numbers(tokens[1:], 3, path, lineno, "OFFSET")
            has_offset = True
        elif head == "CHANNELS":
            if node in (None, "End") or has_channels:
                raise MocapFormatError(path, lineno, "CHANNELS outside a joint block or given twice")
            n_channels += _check_channels(tokens, node == "ROOT", path, lineno)
            has_channels = True
        elif head == "}":
            if depth == 0:
                raise MocapFormatError(path, lineno, "unmatched '}'")
            if node is not None and not (has_offset and (has_channels or node == "End")):
                raise MocapFormatError(path, lineno, f"{node} block lacks OFFSET or CHANNELS")
            depth -= 1
            node = None
            has_offset = has_channels = True
        elif head == "MOTION":
            if depth != 0 or roots == 0:
                raise MocapFormatError(path, lineno, "MOTION before a complete hierarchy")
            motion_line = lineno
            break
        else:
            raise MocapFormatError(path, lineno, f"unexpected {head!r} in the hierarchy")
    if motion_line == 0:
        raise MocapFormatError(path, last_line(lines), "no MOTION section (truncated or not a BVH file?)")
    return _check_motion(lines, motion_line, n_channels, path)


def _first_content_line(lines: list[str]) -> int:
    return next((i for i, raw in enumerate(lines, start=1) if raw.strip()), 0)


def _numbers(tokens: list[str], n: int, path: str | None, lineno: int, what: str) -> None:
    if len(tokens) != n:
        raise MocapFormatError(path, lineno, f"{what} needs {n} numbers, found {len(tokens)}")
    for t in tokens:
        try:
            v = float(t)
        except ValueError:
            raise MocapFormatError(path, lineno, f"{what}: {t!r} is not a number") from None
        if not math.isfinite(v):
            raise MocapFormatError(path, lineno, f"{what}: {t!r} is not finite")


def _check_channels(tokens: list[str], is_root: bool, path: str | None, lineno: int) -> int:
    try:
        count = int(tokens[1])
    except (IndexError, ValueError):
        raise MocapFormatError(path, lineno, "CHANNELS needs a count") from None
    names = tokens[2:]
    if count != len(names):
        raise MocapFormatError(path, lineno, f"CHANNELS declares {count} but lists {len(names)}")
    unknown = [c for c in names if c not in _CHANNELS]
    if unknown:
        raise MocapFormatError(path, lineno, f"unknown channel {unknown[0]!r}")
    pos = sorted(c[0] for c in names if c.endswith("position"))
    rot = sorted(c[0] for c in names if c.endswith("rotation"))
    want_pos = ["X", "Y", "Z"] if is_root else []
    if pos != want_pos or rot != ["X", "Y", "Z"]:
        kind = "the root needs X/Y/Z position and rotation" if is_root else "a joint needs X/Y/Z rotation"
        raise MocapFormatError(path, lineno, f"unsupported channels {' '.join(names)} ({kind})")
    return count


def _check_motion(lines: list[str], motion_line: int, n_channels: int, path: str | None) -> int:
    rest = [(i, raw.split()) for i, raw in enumerate(lines[motion_line:], start=motion_line + 1)]
    rest = [(i, t) for i, t in rest if t]
    if len(rest) < 2:
        raise MocapFormatError(path, last_line(lines), "MOTION section lacks 'Frames:' and 'Frame Time:'")
    (fl, frames), (tl, ftime) = rest[0], rest[1]
    if frames[0] != "Frames:" or len(frames) != 2 or not is_number_token(frames[1]) or int(frames[1]) < 1:
        raise MocapFormatError(path, fl, "expected 'Frames: N' with N >= 1")
    try:
        ok = (
            ftime[:2] == ["Frame", "Time:"]
            and len(ftime) == 3
            and MIN_FRAME_TIME <= float(ftime[2]) < math.inf
        )
    except ValueError:
        ok = False
    if not ok:
        raise MocapFormatError(
            path, tl, f"expected 'Frame Time: SECONDS' with {MIN_FRAME_TIME:g} <= SECONDS < inf"
        )
    data = rest[2:]
    n_frames = int(frames[1])
    for lineno, tokens in data:
        if len(tokens) != n_channels:
            raise MocapFormatError(
                path, lineno, f"frame has {len(tokens)} values, the hierarchy needs {n_channels}"
            )
        _numbers(tokens, n_channels, path, lineno, "frame")
    if len(data) != n_frames:
        last = data[-1][0] if data else tl
        raise MocapFormatError(
            path, last, f"'Frames: {n_frames}' but {len(data)} frame lines (truncated file?)"
        )
    return n_channels


def read_bvh(path: str | Path, metres_per_unit: float = 1.0, name: str | None = None) -> Motion:
    """Read a BVH file as a :class:`Motion`; ``metres_per_unit`` scales lengths (1.0 for our files,
    0.01 for centimetres). The root's OFFSET is ignored, as pybvh and Blender do."""
    p = Path(path)
    validate_bvh_text(read_text(p, "BVH file"), str(p))
    try:
        with warnings.catch_warnings():
            warnings.simplefilter("ignore")
            b = pybvh.read_bvh_file(p, world_up="+y")
    except (ValueError, IndexError, KeyError) as e:  # validated above; kept as a safety net
        raise MocapFormatError(p, None, f"BVH parse failed: {e}") from None
    return _from_pybvh(b, metres_per_unit, p.stem if name is None else name)


def _from_pybvh(b: pybvh.Bvh, metres_per_unit: float, name: str) -> Motion:
    joints = [n for n in b.nodes if not n.is_end_site()]
    index = {n.name: i for i, n in enumerate(joints)}
    parents = tuple(-1 if n.parent is None else index[n.parent.name] for n in joints)
    offsets = np.array([n.offset for n in joints], dtype=np.float64) * metres_per_unit
    offsets[0] = 0.0
    end_sites = {
        index[n.parent.name]: np.asarray(n.offset, dtype=np.float64) * metres_per_unit
        for n in b.nodes
        if n.is_end_site()
    }
    angles = np.asarray(b.joint_angles, dtype=np.float64)
    rotations = np.empty((angles.shape[0], len(joints), 3, 3))
    for j, n in enumerate(joints):
        rotations[:, j] = bvh_euler_to_matrix(angles[:, j], "".join(n.rot_channels))
    skeleton = Skeleton(names=tuple(index), parents=parents, offsets=offsets, end_sites=end_sites, name=name)
    return Motion(
        skeleton=skeleton,
        rotations=rotations,
        root_positions=np.asarray(b.root_pos, dtype=np.float64) * metres_per_unit,
        fps=1.0 / float(b.frame_time),
        name=name,
    )


def _depth_first(skeleton: Skeleton) -> list[int]:
    order: list[int] = []
    stack = [0]
    while stack:
        j = stack.pop()
        order.append(j)
        stack.extend(reversed(skeleton.children(j)))
    return order


def write_bvh(motion: Motion, path: str | Path) -> None:
    """Write ``motion`` as BVH (metres), atomically."""
    sk = motion.skeleton
    order = _depth_first(sk)
    nodes: dict[int, pybvh.BvhJoint] = {}
    node_list: list[object] = []
    for j in order:
        parent = None if sk.parents[j] < 0 else nodes[sk.parents[j]]
        offset = np.zeros(3) if j == 0 else sk.offsets[j]
        if j == 0:
            node = pybvh.bvhnode.BvhRoot(sk.names[j], offset, ["X", "Y", "Z"], list(WRITE_ORDER), [], None)
        else:
            node = pybvh.bvhnode.BvhJoint(sk.names[j], offset, list(WRITE_ORDER), [], parent)
            parent.children = [*parent.children, node]  # type: ignore[union-attr]
        nodes[j] = node
        node_list.append(node)
        if j in sk.end_sites:
            end = pybvh.bvhnode.BvhEndSite(f"{sk.names[j]}_end", sk.end_sites[j], node)
            node.children = [*node.children, end]
            node_list.append(end)
    angles = matrix_to_bvh_euler(motion.rotations[:, order], WRITE_ORDER)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore")
        b = pybvh.Bvh(
            nodes=node_list,
            root_pos=motion.root_positions,
            joint_angles=angles,
            frame_time=1.0 / motion.fps,
            world_up="+y",
        )
    with atomic_path(path, suffix=".bvh") as tmp:
        pybvh.write_bvh_file(b, tmp)
