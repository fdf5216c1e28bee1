"""BVH writing checked by a second, independent BVH reader (written here, using scipy only), and
BVH reading, round trips, atomic writes and the ``convert`` command on the real CMU subject-07 data.
The independent reader lives in ``tests/bvh_reference.py``."""

from __future__ import annotations

import subprocess
import sys
from dataclasses import replace
from pathlib import Path

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from bvh_reference import read_independent
from motionmanifold.mocap.bvh import read_bvh, write_bvh
from motionmanifold.mocap.kinematics import forward_kinematics

MM = 1e-3  # metres

# ---------------------------------------------------------------------------------------------
# Helpers on the library side
# ---------------------------------------------------------------------------------------------


def library_end_sites(motion) -> dict[str, np.ndarray]:
    sk = motion.skeleton
    pos, world_rot = forward_kinematics(sk.parents, sk.offsets, motion.rotations, motion.root_positions)
    return {sk.names[j]: pos[:, j] + world_rot[:, j] @ tip for j, tip in sk.end_sites.items()}


def max_joint_error(motion, positions: dict[str, np.ndarray]) -> float:
    assert set(positions) == set(motion.skeleton.names)
    ours = motion.joint_positions()
    return max(float(np.abs(positions[n] - ours[:, j]).max()) for j, n in enumerate(motion.skeleton.names))


def assert_same_fk(a, b, tol: float = MM) -> None:
    """Two library motions have the same world joint positions (matched by name)."""
    pa, pb = a.joint_positions(), b.joint_positions()
    for j, n in enumerate(a.skeleton.names):
        k = b.skeleton.index(n)
        err = np.abs(pa[:, j] - pb[:, k]).max()
        assert err < tol, f"joint {n}: {err * 1000:.3f} mm apart"


TRIALS_120 = ["07_01", "07_04", "07_12"]


def real_motion(request: pytest.FixtureRequest, trial: str, fps: int):
    ds = request.getfixturevalue("dataset" if fps == 120 else "dataset60")
    return ds[trial]


CASES = [pytest.param(t, 120, id=f"{t}@120") for t in TRIALS_120] + [pytest.param("07_01", 60, id="07_01@60")]


# ---------------------------------------------------------------------------------------------
# (a) what we write, read by the independent reader
# ---------------------------------------------------------------------------------------------


@pytest.mark.realdata
@pytest.mark.parametrize(("trial", "fps"), CASES)
def test_written_bvh_read_independently(trial: str, fps: int, request, tmp_path: Path) -> None:
    motion = real_motion(request, trial, fps)
    assert motion.fps == fps
    out = tmp_path / f"{trial}.bvh"
    write_bvh(motion, out)
    bvh, positions, ends = read_independent(out)

    assert bvh.frames.shape[0] == motion.n_frames
    assert bvh.frame_time == pytest.approx(1.0 / fps, rel=1e-9)
    root = bvh.joints[0]
    assert root.parent == -1 and root.name == motion.skeleton.names[0]
    np.testing.assert_array_equal(root.offset, 0.0)
    assert root.channels == ["Xposition", "Yposition", "Zposition", "Zrotation", "Yrotation", "Xrotation"]
    assert all(j.channels == ["Zrotation", "Yrotation", "Xrotation"] for j in bvh.joints[1:])
    # same hierarchy, by name
    sk = motion.skeleton
    for j in bvh.joints[1:]:
        parent = bvh.joints[j.parent].name
        assert sk.names[sk.parents[sk.index(j.name)]] == parent

    err = max_joint_error(motion, positions)
    assert err < MM, f"{trial}@{fps}: joints {err * 1000:.3f} mm from motion.joint_positions()"

    lib_ends = library_end_sites(motion)
    assert set(ends) == set(lib_ends)
    assert len(ends) == 7  # ltoes, rtoes, head, lfingers, lthumb, rfingers, rthumb
    for name, p in lib_ends.items():
        e = np.abs(ends[name] - p).max()
        assert e < MM, f"{trial}@{fps}: end site of {name} {e * 1000:.3f} mm off"


# ---------------------------------------------------------------------------------------------
# (b) write then read_bvh;  (c) write -> read -> write -> read is stable
# ---------------------------------------------------------------------------------------------


@pytest.mark.realdata
@pytest.mark.parametrize(("trial", "fps"), CASES)
def test_write_then_read_bvh(trial: str, fps: int, request, tmp_path: Path) -> None:
    motion = real_motion(request, trial, fps)
    out = tmp_path / "m.bvh"
    write_bvh(motion, out)
    back = read_bvh(out)
    assert back.skeleton.names == motion.skeleton.names
    assert back.skeleton.parents == motion.skeleton.parents
    assert back.n_frames == motion.n_frames
    assert back.fps == pytest.approx(fps, rel=1e-9)
    assert back.name == "m"
    np.testing.assert_allclose(back.skeleton.offsets, motion.skeleton.offsets, rtol=0, atol=1e-6)
    assert sorted(back.skeleton.end_sites) == sorted(motion.skeleton.end_sites)
    for j, tip in motion.skeleton.end_sites.items():
        np.testing.assert_allclose(back.skeleton.end_sites[j], tip, rtol=0, atol=1e-6)
    assert_same_fk(motion, back)
    back_ends, ends = library_end_sites(back), library_end_sites(motion)
    for name, p in ends.items():
        assert np.abs(back_ends[name] - p).max() < MM, name


@pytest.mark.realdata
@pytest.mark.parametrize("trial", ["07_01", "07_12"])
def test_round_trip_is_stable(trial: str, dataset, tmp_path: Path) -> None:
    motion = dataset[trial]
    first, second = tmp_path / "first.bvh", tmp_path / "second.bvh"
    write_bvh(motion, first)
    once = read_bvh(first)
    write_bvh(once, second)
    twice = read_bvh(second)
    assert twice.n_frames == motion.n_frames
    assert twice.skeleton.names == motion.skeleton.names
    assert_same_fk(motion, twice)
    assert_same_fk(once, twice)
    _, positions, _ = read_independent(second)
    assert max_joint_error(motion, positions) < MM


# ---------------------------------------------------------------------------------------------
# (d) atomic writes
# ---------------------------------------------------------------------------------------------


@pytest.mark.realdata
def test_write_leaves_only_the_final_file(dataset, tmp_path: Path) -> None:
    folder = tmp_path / "out"
    folder.mkdir()
    write_bvh(dataset["07_12"], folder / "walk.bvh")
    assert [p.name for p in folder.iterdir()] == ["walk.bvh"]
    assert read_bvh(folder / "walk.bvh").n_frames == dataset["07_12"].n_frames


@pytest.mark.realdata
def test_write_replaces_an_existing_file(dataset, tmp_path: Path) -> None:
    target = tmp_path / "walk.bvh"
    target.write_text("not a bvh file at all\n" * 1000)
    short = dataset["07_12"].slice(0, 10)
    write_bvh(short, target)
    assert [p.name for p in tmp_path.iterdir()] == ["walk.bvh"]
    assert "not a bvh" not in target.read_text()
    assert read_bvh(target).n_frames == 10
    # and a longer motion over a shorter file
    write_bvh(dataset["07_12"], target)
    assert [p.name for p in tmp_path.iterdir()] == ["walk.bvh"]
    bvh, positions, _ = read_independent(target)
    assert bvh.frames.shape[0] == dataset["07_12"].n_frames
    assert max_joint_error(dataset["07_12"], positions) < MM


@pytest.mark.realdata
def test_failed_write_keeps_the_old_file_and_no_temp(dataset, tmp_path: Path, monkeypatch) -> None:
    import pybvh

    target = tmp_path / "walk.bvh"
    write_bvh(dataset["07_12"].slice(0, 5), target)
    before = target.read_bytes()

    def broken_writer(b, path, *args, **kwargs):
        Path(path).write_text("HIERARCHY\nROOT half")
        raise OSError("disk full")

    monkeypatch.setattr(pybvh, "write_bvh_file", broken_writer)
    with pytest.raises(OSError, match="disk full"):
        write_bvh(dataset["07_12"], target)
    assert target.read_bytes() == before
    assert [p.name for p in tmp_path.iterdir()] == ["walk.bvh"]


# ---------------------------------------------------------------------------------------------
# (e) a hand-written BVH with a rotation-first root and XYZ joints
# ---------------------------------------------------------------------------------------------

HAND_BVH = """\
HIERARCHY
ROOT hips
{
  OFFSET 0 0 0
  CHANNELS 6 Zrotation Xrotation Yrotation Xposition Yposition Zposition
  JOINT knee
  {
    OFFSET 0 -0.5 0
    CHANNELS 3 Xrotation Yrotation Zrotation
    JOINT ankle
    {
      OFFSET 0 -0.4 0.1
      CHANNELS 3 Xrotation Yrotation Zrotation
      End Site
      {
        OFFSET 0 0 0.2
      }
    }
  }
}
MOTION
Frames: 2
Frame Time: 0.04
10 20 30 1 2 3 40 -50 60 15 25 -35
0 90 0 0.5 1.0 -0.5 90 0 0 0 0 90
"""


def _hand_expected() -> tuple[np.ndarray, np.ndarray]:
    """Joint positions (2, 3, 3) and end-site positions (2, 3) of HAND_BVH."""

    def r(order: str, angles: list[float]) -> np.ndarray:
        return Rotation.from_euler(order, angles, degrees=True).as_matrix()

    # frame 0 with scipy, intrinsic rotations in channel order
    r_hips = r("ZXY", [10, 20, 30])
    r_knee = r_hips @ r("XYZ", [40, -50, 60])
    r_ankle = r_knee @ r("XYZ", [15, 25, -35])
    hips = np.array([1.0, 2.0, 3.0])
    knee = hips + r_hips @ [0, -0.5, 0]
    ankle = knee + r_knee @ [0, -0.4, 0.1]
    end0 = ankle + r_ankle @ [0, 0, 0.2]
    # frame 1 by hand: the root is Rx(90), the knee adds Rx(90) (so Rx(180)), the ankle Rz(90):
    # knee = hips + Rx90 (0,-0.5,0) = hips + (0,0,-0.5);
    # ankle = knee + Rx180 (0,-0.4,0.1) = knee + (0,0.4,-0.1);
    # end = ankle + Rx180 Rz90 (0,0,0.2) = ankle + (0,0,-0.2)
    frame1 = np.array([[0.5, 1.0, -0.5], [0.5, 1.0, -1.0], [0.5, 1.4, -1.1]])
    end1 = np.array([0.5, 1.4, -1.3])
    return np.stack([np.stack([hips, knee, ankle]), frame1]), np.stack([end0, end1])


def test_hand_written_bvh(tmp_path: Path) -> None:
    path = tmp_path / "hand.bvh"
    path.write_text(HAND_BVH)
    motion = read_bvh(path)
    assert motion.skeleton.names == ("hips", "knee", "ankle")
    assert motion.skeleton.parents == (-1, 0, 1)
    assert motion.n_frames == 2
    assert motion.fps == pytest.approx(25.0)
    np.testing.assert_allclose(motion.root_positions, [[1, 2, 3], [0.5, 1.0, -0.5]], atol=1e-12)
    joints, ends = _hand_expected()
    np.testing.assert_allclose(motion.joint_positions(), joints, rtol=0, atol=1e-9)
    np.testing.assert_allclose(library_end_sites(motion)["ankle"], ends, rtol=0, atol=1e-9)
    # the independent reader agrees with the hand computation too
    _, positions, ind_ends = read_independent(path)
    np.testing.assert_allclose(
        np.stack([positions[n] for n in ("hips", "knee", "ankle")], 1), joints, atol=1e-9
    )
    np.testing.assert_allclose(ind_ends["ankle"], ends, atol=1e-9)


def test_hand_written_bvh_units_and_rewrite(tmp_path: Path) -> None:
    """metres_per_unit scales offsets and root positions; writing the motion again keeps its FK."""
    path = tmp_path / "hand.bvh"
    path.write_text(HAND_BVH)
    cm = read_bvh(path, metres_per_unit=0.01)
    joints, _ = _hand_expected()
    np.testing.assert_allclose(cm.joint_positions(), joints * 0.01, rtol=0, atol=1e-11)
    again = tmp_path / "again.bvh"
    write_bvh(read_bvh(path), again)
    _, positions, ends = read_independent(again)
    np.testing.assert_allclose(
        np.stack([positions[n] for n in ("hips", "knee", "ankle")], 1), joints, atol=1e-5
    )
    np.testing.assert_allclose(ends["ankle"], _hand_expected()[1], atol=1e-5)


# ---------------------------------------------------------------------------------------------
# (f) the convert command
# ---------------------------------------------------------------------------------------------


def _cli(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "motionmanifold", *args], capture_output=True, text=True, timeout=300
    )


@pytest.mark.realdata
def test_convert_amc_to_bvh_and_resample(data_dir: Path, dataset, dataset60, tmp_path: Path) -> None:
    out60 = tmp_path / "OUT.bvh"
    done = _cli("convert", str(data_dir / "07_01.amc"), "-o", str(out60), "--fps", "60")
    assert done.returncode == 0, done.stderr
    n = dataset["07_01"].n_frames
    assert n == 316
    bvh, positions, ends = read_independent(out60)
    assert bvh.frames.shape[0] == -(-n // 2) == 158
    assert bvh.frame_time == pytest.approx(1 / 60, rel=1e-9)
    m60 = dataset60["07_01"]
    assert m60.n_frames == 158
    assert max_joint_error(m60, positions) < MM
    for name, p in library_end_sites(m60).items():
        assert np.abs(ends[name] - p).max() < MM, name
    # 120 -> 60 Hz keeps every other frame, so the file also matches frames 0, 2, 4... at 120 Hz
    assert max_joint_error(_every(dataset["07_01"], 2), positions) < MM

    out30 = tmp_path / "OUT30.bvh"
    done = _cli("convert", str(out60), "-o", str(out30), "--fps", "30")
    assert done.returncode == 0, done.stderr
    bvh30, positions30, _ = read_independent(out30)
    assert bvh30.frames.shape[0] == 79
    assert bvh30.frame_time == pytest.approx(1 / 30, rel=1e-9)
    assert read_bvh(out30).n_frames == 79
    assert max_joint_error(_every(dataset["07_01"], 4), positions30) < MM
    assert sorted(p.name for p in tmp_path.iterdir()) == ["OUT.bvh", "OUT30.bvh"]


def _every(motion, step: int):
    """Every ``step``-th frame (frames 0, step, 2 step, ...)."""
    return replace(motion, rotations=motion.rotations[::step], root_positions=motion.root_positions[::step])
