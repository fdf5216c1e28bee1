"""Read any supported motion file and write it as BVH, optionally resampled."""

from __future__ import annotations

from pathlib import Path

from ..errors import MotionManifoldError
from .amc import CMU_FPS, read_amc
from .asf import read_asf
from .bvh import read_bvh, write_bvh
from .motion import Motion


def find_asf(amc: Path) -> Path:
    """The skeleton of an AMC trial: ``SUBJECT.asf`` beside it, else the only .asf there."""
    sibling = amc.with_name(amc.stem.split("_")[0] + ".asf")
    if sibling.is_file():
        return sibling
    candidates = sorted(amc.parent.glob("*.asf"))
    if len(candidates) == 1:
        return candidates[0]
    raise MotionManifoldError(f"{amc}: no skeleton found beside it; pass --asf SKELETON.asf")


def read_motion(
    path: Path, asf: Path | None = None, amc_fps: float = CMU_FPS, bvh_unit: float = 1.0
) -> Motion:
    suffix = path.suffix.lower()
    if suffix == ".amc":
        return read_amc(path, read_asf(asf if asf is not None else find_asf(path)), fps=amc_fps)
    if suffix == ".bvh":
        return read_bvh(path, metres_per_unit=bvh_unit)
    raise MotionManifoldError(f"{path}: unknown motion format {path.suffix!r} (expected .amc or .bvh)")


def convert_motion(
    source: Path,
    output: Path,
    asf: Path | None = None,
    fps: float | None = None,
    amc_fps: float = CMU_FPS,
    bvh_unit: float = 1.0,
) -> Motion:
    if output.suffix.lower() != ".bvh":
        raise MotionManifoldError(f"{output}: output must be a .bvh file")
    if output.is_dir():
        raise MotionManifoldError(f"{output}: is a folder; name the .bvh file to write")
    if not output.parent.is_dir():
        raise MotionManifoldError(f"{output}: folder {output.parent} does not exist")
    motion = read_motion(source, asf, amc_fps, bvh_unit)
    if fps is not None:
        motion = motion.resample(fps)
    write_bvh(motion, output)
    return motion
