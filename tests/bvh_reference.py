"""An independent BVH reader and its forward kinematics (nothing from motionmanifold), for tests
that check the BVH files the library writes."""

from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path

import numpy as np
from scipy.spatial.transform import Rotation


@dataclass
class BvhJoint:
    name: str
    parent: int
    offset: np.ndarray
    channels: list[str]
    end_offset: np.ndarray | None = None


@dataclass
class BvhFile:
    joints: list[BvhJoint]
    frame_time: float
    frames: np.ndarray  # (N, total channels)


def parse_bvh(text: str) -> BvhFile:
    tokens = text.split()
    joints: list[BvhJoint] = []
    stack: list[int] = []  # open blocks: joint index, or -1 for an End Site
    assert tokens[0] == "HIERARCHY"
    i = 1
    while tokens[i] != "MOTION":
        t = tokens[i]
        if t in ("ROOT", "JOINT"):
            parent = next((j for j in reversed(stack) if j >= 0), -1)
            joints.append(BvhJoint(tokens[i + 1], parent, np.zeros(3), []))
            stack.append(len(joints) - 1)
            assert tokens[i + 2] == "{"
            i += 3
        elif t == "End":
            assert tokens[i + 1] == "Site" and tokens[i + 2] == "{"
            stack.append(-1)
            i += 3
        elif t == "OFFSET":
            offset = np.array([float(v) for v in tokens[i + 1 : i + 4]])
            if stack[-1] >= 0:
                joints[stack[-1]].offset = offset
            else:
                owner = next(j for j in reversed(stack) if j >= 0)
                joints[owner].end_offset = offset
            i += 4
        elif t == "CHANNELS":
            n = int(tokens[i + 1])
            joints[stack[-1]].channels = tokens[i + 2 : i + 2 + n]
            i += 2 + n
        elif t == "}":
            stack.pop()
            i += 1
        else:
            raise ValueError(f"unexpected token {t!r}")
    assert not stack
    assert tokens[i + 1] == "Frames:" and tokens[i + 3 : i + 5] == ["Frame", "Time:"]
    n_frames = int(tokens[i + 2])
    frame_time = float(tokens[i + 5])
    n_channels = sum(len(j.channels) for j in joints)
    values = np.array([float(v) for v in tokens[i + 6 :]])
    assert values.size == n_frames * n_channels
    return BvhFile(joints, frame_time, values.reshape(n_frames, n_channels))


def bvh_fk(bvh: BvhFile) -> tuple[dict[str, np.ndarray], dict[str, np.ndarray]]:
    """World joint positions and end-site positions by joint name, each (N, 3)."""
    n = bvh.frames.shape[0]
    pos: list[np.ndarray] = []
    rot: list[np.ndarray] = []
    col = 0
    for j in bvh.joints:
        values = {c: bvh.frames[:, col + k] for k, c in enumerate(j.channels)}
        col += len(j.channels)
        rot_channels = [c for c in j.channels if c.endswith("rotation")]
        order = "".join(c[0] for c in rot_channels)  # upper case: intrinsic, in listed order
        angles = np.stack([values[c] for c in rot_channels], axis=1)
        local = Rotation.from_euler(order, angles, degrees=True).as_matrix()
        if j.parent < 0:
            p = np.stack([values[f"{a}position"] for a in "XYZ"], axis=1)
            r = local
        else:
            p = pos[j.parent] + rot[j.parent] @ j.offset
            r = rot[j.parent] @ local
        assert p.shape == (n, 3)
        pos.append(p)
        rot.append(r)
    positions = {j.name: pos[k] for k, j in enumerate(bvh.joints)}
    ends = {
        j.name: pos[k] + rot[k] @ j.end_offset for k, j in enumerate(bvh.joints) if j.end_offset is not None
    }
    return positions, ends


def read_independent(path: Path) -> tuple[BvhFile, dict[str, np.ndarray], dict[str, np.ndarray]]:
    bvh = parse_bvh(path.read_text())
    positions, ends = bvh_fk(bvh)
    return bvh, positions, ends
