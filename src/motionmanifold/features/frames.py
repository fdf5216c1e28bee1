"""The pose matrix Y of a whole dataset: every trial's features, stacked and standardized."""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
from numpy.typing import NDArray

from ..errors import DatasetError
from ..mocap.dataset import MocapDataset
from ..mocap.motion import Motion
from ..mocap.skeleton import Skeleton
from .pose import FeatureLayout, FeatureStats, RootStart, decode, encode

Array = NDArray[np.float64]


@dataclass(frozen=True, eq=False)
class PoseFrames:
    """``Y`` (N, D) standardized features of all trials in speed order; trial k is rows
    ``bounds[k]:bounds[k + 1]``. Holds what it takes to decode rows back to motion."""

    names: tuple[str, ...]
    Y: Array
    bounds: tuple[int, ...]
    starts: tuple[RootStart, ...]
    speeds: tuple[float, ...]
    stats: FeatureStats
    layout: FeatureLayout
    skeleton: Skeleton
    fps: float
    hashes: dict[str, str]

    @classmethod
    def from_dataset(cls, dataset: MocapDataset) -> PoseFrames:
        motions = dataset.motions
        first = motions[0]
        for m in motions[1:]:
            if not m.skeleton.same_topology(first.skeleton):
                raise DatasetError(f"trial {m.name!r} has another skeleton than {first.name!r}")
            if m.fps != first.fps:
                raise DatasetError(f"trial {m.name!r} is at {m.fps} Hz, {first.name!r} at {first.fps} Hz")
        layout = FeatureLayout.for_skeleton(first.skeleton)
        encoded = [encode(m, layout) for m in motions]
        raw = np.concatenate([f for f, _ in encoded])
        stats = FeatureStats.fit(raw, layout.groups(), layout.group_weights(first.skeleton))
        bounds = tuple(int(b) for b in np.cumsum([0] + [m.n_frames for m in motions]))
        return cls(
            names=tuple(m.name for m in motions),
            Y=stats.standardize(raw),
            bounds=bounds,
            starts=tuple(s for _, s in encoded),
            speeds=tuple(m.mean_forward_speed() for m in motions),
            stats=stats,
            layout=layout,
            skeleton=first.skeleton,
            fps=first.fps,
            hashes=dict(dataset.hashes),
        )

    @property
    def labels(self) -> NDArray[np.int64]:
        """Trial index (in speed order) of every row of Y."""
        return np.repeat(np.arange(len(self.names)), np.diff(self.bounds))

    def index(self, name: str) -> int:
        if name not in self.names:
            raise DatasetError(f"no trial {name!r} (trials: {', '.join(self.names)})")
        return self.names.index(name)

    def trial(self, name: str) -> Array:
        k = self.index(name)
        return self.Y[self.bounds[k] : self.bounds[k + 1]]

    def decode(self, y: Array, start: RootStart = RootStart(), name: str = "") -> Motion:  # noqa: B008
        """Standardized rows -> Motion on the dataset's skeleton."""
        return decode(
            self.stats.unstandardize(np.asarray(y)), self.layout, self.skeleton, self.fps, start, name
        )

    def decode_trial(self, name: str) -> Motion:
        return self.decode(self.trial(name), self.starts[self.index(name)], name)


def frames_to_arrays(frames: PoseFrames) -> tuple[dict[str, Array], dict[str, object]]:
    """Split into numpy arrays and JSON-able metadata, for a pickle-free file."""
    sk = frames.skeleton
    ends = sorted(sk.end_sites)
    arrays = {
        "Y": frames.Y,
        "stats_mean": frames.stats.mean,
        "stats_std": frames.stats.std,
        "skeleton_offsets": sk.offsets,
        "skeleton_end_offsets": np.array([sk.end_sites[j] for j in ends]).reshape(-1, 3),
    }
    meta: dict[str, object] = {
        "names": list(frames.names),
        "bounds": list(frames.bounds),
        "starts": [[s.x, s.z, s.heading] for s in frames.starts],
        "speeds": list(frames.speeds),
        "fps": frames.fps,
        "hashes": frames.hashes,
        "layout": {
            "joint_names": list(frames.layout.joint_names),
            "joint_indices": list(frames.layout.joint_indices),
        },
        "skeleton": {
            "name": sk.name,
            "names": list(sk.names),
            "parents": list(sk.parents),
            "dofs": [list(d) for d in sk.dofs],
            "forward": list(sk.forward),
            "end_joints": ends,
        },
    }
    return arrays, meta


def frames_from_arrays(arrays: dict[str, Array], meta: dict[str, object]) -> PoseFrames:
    m = meta
    s = m["skeleton"]
    assert isinstance(s, dict)
    ends = [int(j) for j in s["end_joints"]]
    skeleton = Skeleton(
        names=tuple(s["names"]),
        parents=tuple(int(p) for p in s["parents"]),
        offsets=arrays["skeleton_offsets"],
        end_sites={j: arrays["skeleton_end_offsets"][k] for k, j in enumerate(ends)},
        dofs=tuple(tuple(d) for d in s["dofs"]),
        forward=tuple(float(v) for v in s["forward"]),  # type: ignore[arg-type]
        name=str(s["name"]),
    )
    lay = m["layout"]
    assert isinstance(lay, dict)
    return PoseFrames(
        names=tuple(m["names"]),  # type: ignore[arg-type]
        Y=arrays["Y"],
        bounds=tuple(int(b) for b in m["bounds"]),  # type: ignore[attr-defined]
        starts=tuple(RootStart(*map(float, st)) for st in m["starts"]),  # type: ignore[attr-defined]
        speeds=tuple(float(v) for v in m["speeds"]),  # type: ignore[attr-defined]
        stats=FeatureStats(arrays["stats_mean"], arrays["stats_std"]),
        layout=FeatureLayout(tuple(lay["joint_names"]), tuple(int(i) for i in lay["joint_indices"])),
        skeleton=skeleton,
        fps=float(m["fps"]),  # type: ignore[arg-type]
        hashes=dict(m["hashes"]),  # type: ignore[call-overload]
    )
