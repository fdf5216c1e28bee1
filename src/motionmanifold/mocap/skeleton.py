"""The ``Skeleton``: joint hierarchy and rest offsets, independent of any file format."""

from __future__ import annotations

from collections.abc import Mapping
from dataclasses import dataclass, field

import numpy as np
from numpy.typing import NDArray

from ..errors import SkeletonMismatchError

ROTATION_DOFS = ("rx", "ry", "rz")


@dataclass(frozen=True, eq=False)
class Skeleton:
    """A joint tree in metres, y up, with every rest-pose joint frame aligned with the world.

    Joint ``j`` is a rotation centre (the start of the bone of the same name in ASF terms).
    ``offsets[j]`` is its rest position relative to its parent joint; the root's offset is zero.
    ``end_sites`` maps a leaf joint to the rest offset of its bone's tip. ``dofs[j]`` lists the
    rotational degrees of freedom the source format animates (a joint with none never rotates
    relative to its parent). ``forward`` is the direction the character faces in the rest pose.
    """

    names: tuple[str, ...]
    parents: tuple[int, ...]
    offsets: NDArray[np.float64]
    end_sites: Mapping[int, NDArray[np.float64]] = field(default_factory=dict)
    dofs: tuple[tuple[str, ...], ...] = ()
    forward: tuple[float, float, float] = (0.0, 0.0, 1.0)
    name: str = ""

    def __post_init__(self) -> None:
        n = len(self.names)
        offsets = np.asarray(self.offsets, dtype=np.float64)
        if offsets.shape != (n, 3):
            raise SkeletonMismatchError(f"skeleton offsets have shape {offsets.shape}, expected ({n}, 3)")
        if len(self.parents) != n or n == 0:
            raise SkeletonMismatchError(f"skeleton has {n} names but {len(self.parents)} parents")
        if self.parents[0] != -1 or any(not 0 <= p < j for j, p in enumerate(self.parents) if j > 0):
            raise SkeletonMismatchError("skeleton joints must be ordered parents first, root at index 0")
        if len(set(self.names)) != n:
            raise SkeletonMismatchError("skeleton joint names are not unique")
        if not np.all(np.isfinite(offsets)):
            raise SkeletonMismatchError("skeleton offsets are not finite")
        object.__setattr__(self, "offsets", offsets)
        object.__setattr__(self, "dofs", tuple(self.dofs) if self.dofs else (ROTATION_DOFS,) * n)
        if len(self.dofs) != n:
            raise SkeletonMismatchError(f"skeleton has {len(self.dofs)} dof lists for {n} joints")
        object.__setattr__(
            self, "end_sites", {int(k): np.asarray(v, dtype=np.float64) for k, v in self.end_sites.items()}
        )

    @property
    def n_joints(self) -> int:
        return len(self.names)

    def index(self, name: str) -> int:
        try:
            return self.names.index(name)
        except ValueError:
            raise SkeletonMismatchError(f"skeleton {self.name!r} has no joint {name!r}") from None

    def children(self, j: int) -> list[int]:
        return [c for c, p in enumerate(self.parents) if p == j]

    @property
    def rotating_joints(self) -> tuple[int, ...]:
        """Joints that have at least one rotational dof (the root always counts)."""
        return tuple(j for j in range(self.n_joints) if j == 0 or self.dofs[j])

    def rest_positions(self) -> NDArray[np.float64]:
        """Joint positions (J, 3) in the rest pose, root at the origin."""
        pos = np.zeros((self.n_joints, 3))
        for j in range(1, self.n_joints):
            pos[j] = pos[self.parents[j]] + self.offsets[j]
        return pos

    def lever_arms(self) -> NDArray[np.float64]:
        """Per joint, the rest-pose distance to the farthest joint or end site it moves (m): how far
        a small rotation of that joint displaces the body, per radian."""
        rest = self.rest_positions()
        points = [(j, rest[j]) for j in range(self.n_joints)]
        points += [(j, rest[j] + off) for j, off in self.end_sites.items()]
        reach = np.zeros(self.n_joints)
        for owner, p in points:
            a = owner
            while a != -1:  # every ancestor of the point (itself included) moves it
                reach[a] = max(reach[a], float(np.linalg.norm(p - rest[a])))
                a = self.parents[a]
        return reach

    def same_topology(self, other: Skeleton, atol: float = 1e-6) -> bool:
        return (
            self.names == other.names
            and self.parents == other.parents
            and bool(np.allclose(self.offsets, other.offsets, atol=atol))
        )

    def bone_lengths(self) -> NDArray[np.float64]:
        """Rest length from each joint's parent to the joint (0 for the root)."""
        return np.asarray(np.linalg.norm(self.offsets, axis=1), dtype=np.float64)
