"""Acclaim ASF skeleton files (the CMU mocap skeleton format), parsed by our own reader.

What is read: ``:units`` (length scale, angle unit), ``:root`` (channel ``order``, ``axis``,
``position``, ``orientation``), every bone's ``direction``, ``length``, ``axis`` (Euler angles and
order of its local frame), ``dof`` and ``limits``, and the ``:hierarchy``. Lengths become metres
with CMU's rule: metres = value / length_scale * 0.0254 (ASF lengths are inches times the scale).
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
from numpy.typing import NDArray

from ..errors import MocapFormatError
from .rotations import euler_to_matrix
from .skeleton import Skeleton
from .text import last_line, read_text, text_lines

INCH = 0.0254
ROT_DOFS = ("rx", "ry", "rz")
ROOT_CHANNELS = ("TX", "TY", "TZ", "RX", "RY", "RZ")


@dataclass(frozen=True, eq=False)
class AsfBone:
    name: str
    direction: NDArray[np.float64]  # unit vector, world frame at rest
    length: float  # file units
    axis_angles: NDArray[np.float64]  # in the file's angle unit
    axis_order: str  # e.g. "XYZ"
    dofs: tuple[str, ...]
    limits: tuple[tuple[float, float], ...]
    line: int  # where the bone's block begins, for error messages


@dataclass(frozen=True, eq=False)
class AsfSkeleton:
    """Everything an ASF file says, in its own units; :meth:`to_skeleton` converts to metres."""

    name: str
    length_scale: float
    angle_unit: str  # "deg" or "rad"
    root_order: tuple[str, ...]
    root_axis: str
    root_position: NDArray[np.float64]
    root_orientation: NDArray[np.float64]
    bones: dict[str, AsfBone]
    hierarchy: dict[str, tuple[str, ...]]  # parent -> children, in file order
    path: str | None = None
    joint_order: tuple[str, ...] = field(default=())

    @property
    def metres_per_unit(self) -> float:
        return INCH / self.length_scale

    def angle_to_radians(self, values: NDArray[np.float64]) -> NDArray[np.float64]:
        return np.deg2rad(values) if self.angle_unit == "deg" else np.asarray(values, dtype=np.float64)

    def bone_axis_matrix(self, name: str) -> NDArray[np.float64]:
        """C of a bone: its local frame's rotation from the world axes (ASF ``axis``)."""
        b = self.bones[name]
        return euler_to_matrix(self.angle_to_radians(b.axis_angles), b.axis_order)

    def root_axis_matrix(self) -> NDArray[np.float64]:
        return euler_to_matrix(self.angle_to_radians(self.root_orientation), self.root_axis)

    def to_skeleton(self) -> Skeleton:
        """Joints are the root and every bone (depth-first in hierarchy order); a bone's joint
        sits at its parent bone's tip, and leaf bones' tips become end sites."""
        names = self.joint_order
        index = {n: i for i, n in enumerate(names)}
        parents = [-1] * len(names)
        for parent, kids in self.hierarchy.items():
            for k in kids:
                parents[index[k]] = index[parent]
        tips = {n: b.direction * b.length * self.metres_per_unit for n, b in self.bones.items()}
        offsets = np.zeros((len(names), 3))
        for j in range(1, len(names)):
            p = names[parents[j]]
            offsets[j] = tips[p] if p != "root" else 0.0
        leaves = {j: tips[n] for j, n in enumerate(names) if n != "root" and not self.hierarchy.get(n)}
        dofs = tuple(ROT_DOFS if n == "root" else self.bones[n].dofs for n in names)
        return Skeleton(
            names=names, parents=tuple(parents), offsets=offsets, end_sites=leaves, dofs=dofs, name=self.name
        )


def read_asf(path: str | Path) -> AsfSkeleton:
    return parse_asf(read_text(path, "skeleton file"), str(path))


def _floats(tokens: list[str], n: int | None, path: str | None, line: int, what: str) -> NDArray[np.float64]:
    if n is not None and len(tokens) != n:
        raise MocapFormatError(path, line, f"{what} needs {n} numbers, found {len(tokens)}")
    try:
        values = np.array([float(t) for t in tokens], dtype=np.float64)
    except ValueError:
        raise MocapFormatError(path, line, f"{what} is not numeric: {' '.join(tokens)!r}") from None
    if not np.all(np.isfinite(values)):
        raise MocapFormatError(path, line, f"{what} is not finite: {' '.join(tokens)!r}")
    return values


def _euler_order(token: str, path: str | None, line: int) -> str:
    order = token.upper()
    if len(order) != 3 or sorted(order) != ["X", "Y", "Z"]:
        raise MocapFormatError(path, line, f"bad rotation order {token!r} (expected a permutation of XYZ)")
    return order


def parse_asf(text: str, path: str | None = None) -> AsfSkeleton:
    """Parse ASF text; any defect raises :class:`MocapFormatError` naming the line."""
    lines = text_lines(text)
    section = ""
    name = ""
    length_scale = 1.0
    angle_unit = "deg"
    root: dict[str, tuple[list[str], int]] = {}
    bones: dict[str, AsfBone] = {}
    hierarchy: dict[str, tuple[str, ...]] = {}
    bone: dict[str, tuple[list[str], int]] | None = None
    bone_line = 0
    last_key = ""
    hierarchy_open = False
    hierarchy_closed = False

    for lineno, raw in enumerate(lines, start=1):
        tokens = raw.split()
        if not tokens or tokens[0].startswith("#"):
            continue
        head = tokens[0]
        if head.startswith(":"):
            if bone is not None:
                raise MocapFormatError(path, lineno, f"bone block opened at line {bone_line} has no 'end'")
            if section == ":hierarchy" and hierarchy_open:
                raise MocapFormatError(path, lineno, "':hierarchy' block has no 'end'")
            section = head.lower()
            if section == ":name":
                name = " ".join(tokens[1:])
            elif section == ":version" or section in (":units", ":documentation", ":root", ":bonedata"):
                pass
            elif section == ":hierarchy":
                hierarchy_open = hierarchy_closed = False
            else:
                raise MocapFormatError(path, lineno, f"unknown ASF section {head!r}")
            continue
        if section == ":units":
            key = head.lower()
            if key == "length":
                scale = _floats(tokens[1:], 1, path, lineno, "length unit")[0]
                if scale <= 0:
                    raise MocapFormatError(path, lineno, f"length unit must be positive, got {scale}")
                length_scale = float(scale)
            elif key == "angle":
                if len(tokens) != 2 or tokens[1].lower() not in ("deg", "rad"):
                    raise MocapFormatError(path, lineno, "angle unit must be 'deg' or 'rad'")
                angle_unit = tokens[1].lower()
            elif key != "mass":
                raise MocapFormatError(path, lineno, f"unknown unit {head!r}")
        elif section == ":root":
            key = head.lower()
            if key not in ("order", "axis", "position", "orientation"):
                raise MocapFormatError(path, lineno, f"unknown root field {head!r}")
            root[key] = (tokens[1:], lineno)
        elif section == ":bonedata":
            key = head.lower()
            if key == "begin":
                if bone is not None:
                    raise MocapFormatError(
                        path, lineno, f"bone block opened at line {bone_line} has no 'end'"
                    )
                bone, bone_line, last_key = {}, lineno, ""
            elif bone is None:
                raise MocapFormatError(path, lineno, f"{head!r} outside a bone's begin/end block")
            elif key == "end":
                b = _make_bone(bone, bone_line, path, lineno)
                if b.name in bones or b.name == "root":
                    raise MocapFormatError(path, bone_line, f"bone {b.name!r} is defined twice")
                bones[b.name] = b
                bone = None
            elif key in ("id", "name", "direction", "length", "axis", "dof", "limits", "bodymass", "cofmass"):
                bone[key] = (tokens[1:], lineno)
                last_key = key
            elif head.startswith("(") and last_key == "limits":
                prev, first = bone["limits"]
                bone["limits"] = (prev + tokens, first)
            else:
                raise MocapFormatError(path, lineno, f"unknown bone field {head!r}")
        elif section == ":hierarchy":
            if head.lower() == "begin" and not hierarchy_open and not hierarchy_closed:
                hierarchy_open = True
            elif head.lower() == "end" and hierarchy_open:
                hierarchy_open, hierarchy_closed = False, True
            elif hierarchy_open:
                parent = head
                if parent != "root" and parent not in bones:
                    raise MocapFormatError(path, lineno, f"hierarchy names unknown bone {parent!r}")
                if parent in hierarchy:
                    raise MocapFormatError(path, lineno, f"hierarchy lists {parent!r} twice as a parent")
                for child in tokens[1:]:
                    if child not in bones:
                        raise MocapFormatError(path, lineno, f"hierarchy names unknown bone {child!r}")
                hierarchy[parent] = tuple(tokens[1:])
            else:
                raise MocapFormatError(path, lineno, f"unexpected {head!r} in ':hierarchy'")
        elif section == ":documentation":
            continue
        else:
            raise MocapFormatError(path, lineno, f"unexpected {head!r} outside any section")

    end = last_line(lines)
    if bone is not None:
        raise MocapFormatError(path, end, f"file ends inside the bone block opened at line {bone_line}")
    if not bones:
        raise MocapFormatError(path, end, "no ':bonedata' bones found (truncated or not an ASF file?)")
    if not hierarchy_closed:
        raise MocapFormatError(path, end, "no complete ':hierarchy' begin/end block (truncated file?)")

    order, order_line = root.get("order", (list(ROOT_CHANNELS), 0))
    order_u = tuple(t.upper() for t in order)
    if sorted(order_u) != sorted(ROOT_CHANNELS):
        raise MocapFormatError(path, order_line, f"root order must list {' '.join(ROOT_CHANNELS)} once each")
    axis_tokens, axis_line = root.get("axis", (["XYZ"], 0))
    if len(axis_tokens) != 1:
        raise MocapFormatError(path, axis_line, "root axis must be one rotation order such as XYZ")
    root_axis = _euler_order(axis_tokens[0], path, axis_line)
    pos_tokens, pos_line = root.get("position", (["0", "0", "0"], 0))
    ori_tokens, ori_line = root.get("orientation", (["0", "0", "0"], 0))

    joint_order = _depth_first(hierarchy, bones, path, end)
    return AsfSkeleton(
        name=name,
        length_scale=length_scale,
        angle_unit=angle_unit,
        root_order=order_u,
        root_axis=root_axis,
        root_position=_floats(pos_tokens, 3, path, pos_line, "root position"),
        root_orientation=_floats(ori_tokens, 3, path, ori_line, "root orientation"),
        bones=bones,
        hierarchy=hierarchy,
        path=path,
        joint_order=joint_order,
    )


def _make_bone(fields: dict[str, tuple[list[str], int]], begin: int, path: str | None, end: int) -> AsfBone:
    for required in ("name", "direction", "length", "axis"):
        if required not in fields:
            raise MocapFormatError(path, end, f"bone block from line {begin} has no '{required}'")
    name_tokens, name_line = fields["name"]
    if len(name_tokens) != 1:
        raise MocapFormatError(path, name_line, "bone name must be one word")
    d_tokens, d_line = fields["direction"]
    direction = _floats(d_tokens, 3, path, d_line, "direction")
    norm = float(np.linalg.norm(direction))
    if norm < 1e-12:
        raise MocapFormatError(path, d_line, "direction is the zero vector")
    length = float(_floats(fields["length"][0], 1, path, fields["length"][1], "length")[0])
    if length < 0:
        raise MocapFormatError(path, fields["length"][1], f"bone length is negative ({length})")
    a_tokens, a_line = fields["axis"]
    if len(a_tokens) != 4:
        raise MocapFormatError(path, a_line, "axis needs three angles and an order, e.g. '0 0 20 XYZ'")
    axis_angles = _floats(a_tokens[:3], 3, path, a_line, "axis")
    axis_order = _euler_order(a_tokens[3], path, a_line)
    dofs: tuple[str, ...] = ()
    if "dof" in fields:
        dof_tokens, dof_line = fields["dof"]
        dofs = tuple(t.lower() for t in dof_tokens)
        for t in dofs:
            if t in ("tx", "ty", "tz", "l"):
                raise MocapFormatError(path, dof_line, f"translational dof {t!r} is not supported")
            if t not in ROT_DOFS:
                raise MocapFormatError(path, dof_line, f"unknown dof {t!r}")
        if len(set(dofs)) != len(dofs):
            raise MocapFormatError(path, dof_line, "a dof is listed twice")
    limits: tuple[tuple[float, float], ...] = ()
    if "limits" in fields:
        lim_tokens, lim_line = fields["limits"]
        flat = " ".join(lim_tokens).replace("(", " ").replace(")", " ").split()
        values = _floats(flat, 2 * len(dofs), path, lim_line, "limits")
        limits = tuple((float(values[2 * i]), float(values[2 * i + 1])) for i in range(len(dofs)))
    return AsfBone(
        name=name_tokens[0],
        direction=direction / norm,
        length=length,
        axis_angles=axis_angles,
        axis_order=axis_order,
        dofs=dofs,
        limits=limits,
        line=begin,
    )


def _depth_first(
    hierarchy: dict[str, tuple[str, ...]], bones: dict[str, AsfBone], path: str | None, end: int
) -> tuple[str, ...]:
    if "root" not in hierarchy:
        raise MocapFormatError(path, end, "':hierarchy' does not start from 'root'")
    order: list[str] = []
    seen: set[str] = set()
    stack = ["root"]
    while stack:
        n = stack.pop()
        if n in seen:
            raise MocapFormatError(path, end, f"bone {n!r} has two parents (or the hierarchy has a cycle)")
        seen.add(n)
        order.append(n)
        stack.extend(reversed(hierarchy.get(n, ())))
    missing = [b for b in bones if b not in seen]
    if missing:
        raise MocapFormatError(
            path, end, f"bone(s) not reachable from root in ':hierarchy': {', '.join(missing)}"
        )
    return tuple(order)
