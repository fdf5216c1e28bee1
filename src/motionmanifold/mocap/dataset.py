"""A folder of trials: every ``*.amc`` (with its subject's ``*.asf``) and ``*.bvh`` inside it.

Trials are labelled by file stem and ordered by mean forward walking speed, slowest first, as the
paper orders its labels.
"""

from __future__ import annotations

import hashlib
import os
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

from ..errors import DatasetError
from .amc import CMU_FPS, read_amc
from .asf import AsfSkeleton, read_asf
from .bvh import read_bvh
from .motion import Motion

DATA_ENV = "MOTIONMANIFOLD_DATA"


@dataclass(frozen=True)
class MocapDataset:
    """Trials in speed order; ``hashes`` maps each source file name to its SHA-256."""

    root: Path
    motions: tuple[Motion, ...]
    hashes: dict[str, str]

    def __iter__(self) -> Iterator[Motion]:
        return iter(self.motions)

    def __len__(self) -> int:
        return len(self.motions)

    @property
    def names(self) -> tuple[str, ...]:
        return tuple(m.name for m in self.motions)

    def __getitem__(self, name: str) -> Motion:
        for m in self.motions:
            if m.name == name:
                return m
        raise DatasetError(f"no trial {name!r} in {self.root} (trials: {', '.join(self.names)})")

    def resample(self, fps: float) -> MocapDataset:
        return MocapDataset(self.root, tuple(m.resample(fps) for m in self.motions), self.hashes)


def resolve_data_dir(data: str | Path | None) -> Path:
    """``data`` if given, else ``$MOTIONMANIFOLD_DATA``; a clear error when neither names a folder."""
    if data is None:
        env = os.environ.get(DATA_ENV)
        if not env:
            raise DatasetError(f"no data folder: pass one (--data DIR) or set {DATA_ENV}")
        data = env
    p = Path(data).expanduser()
    if not p.is_dir():
        raise DatasetError(f"data folder {p} does not exist or is not a folder")
    return p


def _sha256(path: Path) -> str:
    return hashlib.sha256(path.read_bytes()).hexdigest()


def _skeleton_for(amc: Path, skeletons: dict[str, AsfSkeleton]) -> AsfSkeleton:
    subject = amc.stem.split("_")[0]
    if subject in skeletons:
        return skeletons[subject]
    if len(skeletons) == 1:
        return next(iter(skeletons.values()))
    raise DatasetError(f"{amc}: no skeleton {subject}.asf beside it, and no single .asf to fall back on")


def load_dataset(
    data: str | Path | None = None, fps: float | None = None, amc_fps: float = CMU_FPS
) -> MocapDataset:
    """Load every trial in the folder (``amc_fps`` is the capture rate AMC files do not record),
    optionally resampled to ``fps``."""
    root = resolve_data_dir(data)
    asf_files = sorted(root.glob("*.asf"))
    amc_files = sorted(root.glob("*.amc"))
    bvh_files = sorted(root.glob("*.bvh"))
    if not amc_files and not bvh_files:
        raise DatasetError(f"data folder {root} holds no .amc or .bvh trials")
    if amc_files and not asf_files:
        raise DatasetError(f"data folder {root} has .amc trials but no .asf skeleton")
    skeletons = {p.stem: read_asf(p) for p in asf_files}
    motions = [read_amc(p, _skeleton_for(p, skeletons), fps=amc_fps) for p in amc_files]
    motions += [read_bvh(p) for p in bvh_files]
    names = [m.name for m in motions]
    dupes = sorted({n for n in names if names.count(n) > 1})
    if dupes:
        raise DatasetError(f"data folder {root}: trial name(s) {', '.join(dupes)} appear twice")
    if fps is not None:
        motions = [m.resample(fps) for m in motions]
    motions.sort(key=lambda m: (m.mean_forward_speed(), m.name))
    hashes = {p.name: _sha256(p) for p in [*asf_files, *amc_files, *bvh_files]}
    return MocapDataset(root=root, motions=tuple(motions), hashes=hashes)
