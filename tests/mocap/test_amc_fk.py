"""An independent check of the ASF/AMC reader and forward kinematics on the real CMU subject-07 data.

The reader and FK below are written from the Acclaim/CMU conventions only (nothing from
``motionmanifold`` is used for them): for each bone, C = axis rotation (extrinsic xyz, i.e.
Rz @ Ry @ Rx for ``axis ... XYZ``), M = its motion rotation from the AMC dofs (missing dofs 0),
world L_bone = L_parent @ C @ M @ C^T, and a bone's end = parent end + length * L_bone @ direction.
The library's joint j (the start of bone j) must sit at the end of j's parent bone.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import numpy as np
import pytest
from scipy.spatial.transform import Rotation

from motionmanifold.mocap.amc import hold_zero_start, read_amc
from motionmanifold.mocap.asf import AsfSkeleton
from motionmanifold.mocap.kinematics import forward_kinematics

pytestmark = pytest.mark.realdata

METRES_PER_UNIT = (1.0 / 0.45) * 0.0254  # CMU: ASF lengths are inches * 0.45
TOL = 1e-6  # metres


# ---------------------------------------------------------------------------------------------
# Minimal independent ASF / AMC reader and classic CMU forward kinematics
# ---------------------------------------------------------------------------------------------


@dataclass
class Bone:
    name: str
    direction: np.ndarray = field(default_factory=lambda: np.zeros(3))
    length: float = 0.0
    axis: np.ndarray = field(default_factory=lambda: np.zeros(3))
    dofs: list[str] = field(default_factory=list)


@dataclass
class Asf:
    length_unit: float
    root_order: list[str]
    root_position: np.ndarray
    root_orientation: np.ndarray
    bones: dict[str, Bone]
    children: dict[str, list[str]]


def parse_asf_minimal(path: Path) -> Asf:
    section = ""
    bones: dict[str, Bone] = {}
    children: dict[str, list[str]] = {}
    root: dict[str, list[str]] = {}
    length_unit = 1.0
    bone: Bone | None = None
    for raw in path.read_text(encoding="latin-1").splitlines():
        t = raw.split()
        if not t or t[0].startswith("#"):
            continue
        if t[0].startswith(":"):
            section = t[0]
            continue
        if section == ":units" and t[0] == "length":
            length_unit = float(t[1])
        elif section == ":root":
            root[t[0]] = t[1:]
        elif section == ":bonedata":
            if t[0] == "begin":
                bone = Bone(name="")
            elif t[0] == "end":
                assert bone is not None
                bones[bone.name] = bone
                bone = None
            elif bone is not None and t[0] == "name":
                bone.name = t[1]
            elif bone is not None and t[0] == "direction":
                bone.direction = np.array([float(v) for v in t[1:4]])
            elif bone is not None and t[0] == "length":
                bone.length = float(t[1])
            elif bone is not None and t[0] == "axis":
                assert t[4] == "XYZ", "this minimal reader only knows the XYZ axis order CMU uses"
                bone.axis = np.array([float(v) for v in t[1:4]])
            elif bone is not None and t[0] == "dof":
                bone.dofs = t[1:]
        elif section == ":hierarchy" and t[0] not in ("begin", "end"):
            children[t[0]] = t[1:]
    assert root["axis"] == ["XYZ"]
    return Asf(
        length_unit=length_unit,
        root_order=root["order"],
        root_position=np.array([float(v) for v in root["position"]]),
        root_orientation=np.array([float(v) for v in root["orientation"]]),
        bones=bones,
        children=children,
    )


def parse_amc_minimal(path: Path) -> list[dict[str, list[float]]]:
    frames: list[dict[str, list[float]]] = []
    for raw in path.read_text(encoding="latin-1").splitlines():
        t = raw.split()
        if not t or t[0].startswith(("#", ":")):
            continue
        if len(t) == 1 and t[0].isdigit():
            assert int(t[0]) == len(frames) + 1
            frames.append({})
        else:
            frames[-1][t[0]] = [float(v) for v in t[1:]]
    return frames


def held_zero_start(frames: list[dict[str, list[float]]], longest: int = 30) -> list[dict[str, list[float]]]:
    """The data README's quirk, undone as the reader documents it: a bone's leading all-zero
    frames (07_05's right foot for 7 frames, ...) take the values of its first captured frame."""
    out = [dict(f) for f in frames]
    for bone in frames[0]:
        if bone == "root":
            continue
        first = next((i for i, f in enumerate(frames) if any(v != 0.0 for v in f[bone])), None)
        if first is not None and 0 < first <= longest:
            for f in out[:first]:
                f[bone] = frames[first][bone]
    return out


@dataclass
class ClassicFk:
    root_position: np.ndarray  # (N, 3) metres
    root_matrix: np.ndarray  # (N, 3, 3)
    start: dict[str, np.ndarray]  # bone -> (N, 3), where the bone begins (its parent's end)
    end: dict[str, np.ndarray]  # bone -> (N, 3)
    world: dict[str, np.ndarray]  # bone -> (N, 3, 3), L_bone


def classic_cmu_fk(asf: Asf, frames: list[dict[str, list[float]]]) -> ClassicFk:
    n = len(frames)
    scale = METRES_PER_UNIT
    assert abs(scale - 0.0254 / asf.length_unit) < 1e-15
    root_vals = np.array([f["root"] for f in frames])
    col = {c.upper(): i for i, c in enumerate(asf.root_order)}
    trans = root_vals[:, [col["TX"], col["TY"], col["TZ"]]]
    root_rot = root_vals[:, [col["RX"], col["RY"], col["RZ"]]]
    c_root = Rotation.from_euler("xyz", asf.root_orientation, degrees=True).as_matrix()
    m_root = Rotation.from_euler("xyz", root_rot, degrees=True).as_matrix()
    root_matrix = c_root @ m_root @ c_root.T
    root_position = (trans + asf.root_position) * scale

    start: dict[str, np.ndarray] = {}
    end: dict[str, np.ndarray] = {}
    world: dict[str, np.ndarray] = {}
    # breadth-first from the root
    queue = [("root", child) for child in asf.children["root"]]
    while queue:
        parent, name = queue.pop(0)
        b = asf.bones[name]
        c = Rotation.from_euler("xyz", b.axis, degrees=True).as_matrix()
        angles = np.zeros((n, 3))
        for k, dof in enumerate(b.dofs):
            angles[:, "xyz".index(dof[1])] = [f[name][k] for f in frames]
        m = Rotation.from_euler("xyz", angles, degrees=True).as_matrix()
        l_parent = root_matrix if parent == "root" else world[parent]
        world[name] = l_parent @ c @ m @ c.T
        start[name] = root_position if parent == "root" else end[parent]
        end[name] = start[name] + b.length * scale * (world[name] @ b.direction)
        queue.extend((name, child) for child in asf.children.get(name, []))
    return ClassicFk(root_position, root_matrix, start, end, world)


# ---------------------------------------------------------------------------------------------
# Fixtures
# ---------------------------------------------------------------------------------------------


@pytest.fixture(scope="module")
def asf_minimal(data_dir: Path) -> Asf:
    return parse_asf_minimal(data_dir / "07.asf")


@pytest.fixture(scope="module")
def classic(data_dir: Path, asf_minimal: Asf) -> dict[str, ClassicFk]:
    return {
        trial: classic_cmu_fk(asf_minimal, held_zero_start(parse_amc_minimal(data_dir / f"{trial}.amc")))
        for trial in ("07_01", "07_12")
    }


# ---------------------------------------------------------------------------------------------
# The library against the classic FK
# ---------------------------------------------------------------------------------------------


@pytest.mark.parametrize("trial", ["07_01", "07_12"])
def test_joint_positions_match_classic_cmu_fk(trial: str, dataset, classic) -> None:
    ref = classic[trial]
    motion = dataset[trial]
    pos = motion.joint_positions()
    names = motion.skeleton.names
    assert set(names) == {"root", *ref.end}
    assert pos.shape == (len(ref.root_position), len(names), 3)
    np.testing.assert_allclose(pos[:, names.index("root")], ref.root_position, rtol=0, atol=TOL)
    for j, name in enumerate(names):
        if name == "root":
            continue
        # library joint j = start of bone j = end of its parent bone (root position for root children)
        err = np.abs(pos[:, j] - ref.start[name]).max()
        assert err < TOL, f"{trial} joint {name}: {err:.3g} m from the classic CMU FK"


@pytest.mark.parametrize("trial", ["07_01", "07_12"])
def test_library_parents_follow_the_asf_hierarchy(trial: str, dataset, asf_minimal: Asf) -> None:
    sk = dataset[trial].skeleton
    parent_of = {c: p for p, kids in asf_minimal.children.items() for c in kids}
    for j, name in enumerate(sk.names):
        if name == "root":
            assert sk.parents[j] == -1
        else:
            assert sk.names[sk.parents[j]] == parent_of[name]


@pytest.mark.parametrize("trial", ["07_01", "07_12"])
def test_world_rotations_match_classic_cmu_fk(trial: str, dataset, classic) -> None:
    ref = classic[trial]
    motion = dataset[trial]
    sk = motion.skeleton
    _, world_rot = forward_kinematics(sk.parents, sk.offsets, motion.rotations, motion.root_positions)
    np.testing.assert_allclose(world_rot[:, 0], ref.root_matrix, rtol=0, atol=1e-9)
    for j, name in enumerate(sk.names[1:], start=1):
        np.testing.assert_allclose(world_rot[:, j], ref.world[name], rtol=0, atol=1e-9, err_msg=name)


@pytest.mark.parametrize("trial", ["07_01", "07_12"])
def test_end_sites_give_leaf_bone_ends(trial: str, dataset, classic, asf_minimal: Asf) -> None:
    ref = classic[trial]
    motion = dataset[trial]
    sk = motion.skeleton
    leaves = {b for b in asf_minimal.bones if not asf_minimal.children.get(b)}
    assert {sk.names[j] for j in sk.end_sites} == leaves
    pos, world_rot = forward_kinematics(sk.parents, sk.offsets, motion.rotations, motion.root_positions)
    for j, tip in sk.end_sites.items():
        name = sk.names[j]
        b = asf_minimal.bones[name]
        # ASF directions are unit vectors to ~6 digits; the library normalises them, we do not
        np.testing.assert_allclose(tip, b.direction * b.length * METRES_PER_UNIT, rtol=0, atol=1e-7)
        end = pos[:, j] + world_rot[:, j] @ tip
        err = np.abs(end - ref.end[name]).max()
        assert err < TOL, f"{trial} end of leaf bone {name}: {err:.3g} m from the classic CMU FK"


def test_read_amc_directly_matches_classic_fk(data_dir: Path, asf, classic) -> None:
    """Not through the dataset loader: read_amc on the ASF fixture gives the same positions."""
    motion = read_amc(data_dir / "07_12.amc", asf)
    ref = classic["07_12"]
    pos = motion.joint_positions()
    for j, name in enumerate(motion.skeleton.names[1:], start=1):
        np.testing.assert_allclose(pos[:, j], ref.start[name], rtol=0, atol=TOL, err_msg=name)


# ---------------------------------------------------------------------------------------------
# Absolute facts about the real data (each could be false under a wrong reader)
# ---------------------------------------------------------------------------------------------


def test_07_01_has_316_frames_at_120_hz(dataset, data_dir: Path) -> None:
    assert dataset["07_01"].n_frames == 316
    assert dataset["07_01"].fps == 120.0
    assert len(parse_amc_minimal(data_dir / "07_01.amc")) == 316


def test_first_root_position(dataset) -> None:
    expected = np.array([8.87208, 15.7511, -31.7081]) * METRES_PER_UNIT
    got = dataset["07_01"].root_positions[0]
    np.testing.assert_allclose(got, expected, rtol=0, atol=1e-9)
    # the rounded factor quoted for CMU data, 0.056444 m per unit
    np.testing.assert_allclose(got, np.array([8.87208, 15.7511, -31.7081]) * 0.056444, rtol=1e-5)


def test_lfemur_rest_length(dataset, asf) -> None:
    sk = dataset["07_01"].skeleton
    # the femur runs from the lfemur joint to the ltibia joint
    ltibia = sk.index("ltibia")
    assert sk.names[sk.parents[ltibia]] == "lfemur"
    expected = 6.92462 * METRES_PER_UNIT
    assert sk.bone_lengths()[ltibia] == pytest.approx(expected, abs=1e-9)
    assert expected == pytest.approx(6.92462 * 0.056444, rel=1e-5)
    assert asf.bones["lfemur"].length == pytest.approx(6.92462)


@pytest.mark.parametrize("trial", ["07_01", "07_12"])
def test_feet_reach_the_floor_and_head_height(trial: str, dataset) -> None:
    motion = dataset[trial]
    sk = motion.skeleton
    pos = motion.joint_positions()
    for side in "lr":
        feet = [sk.index(f"{side}foot"), sk.index(f"{side}toes")]
        lowest = pos[:, feet, 1].min()
        assert -0.03 < lowest < 0.04, f"{trial} {side} foot lowest at {lowest:.3f} m"
    all_feet = [sk.index(n) for n in ("lfoot", "ltoes", "rfoot", "rtoes")]
    assert abs(pos[:, all_feet, 1].min()) < 0.03
    # no joint goes far below the floor
    assert pos[..., 1].min() > -0.05
    head = pos[:, sk.index("head"), 1]
    assert np.all(head > 1.3)
    assert np.all(head < 1.8)
    # the head is the highest joint in every frame of a walk
    assert np.all(pos[..., 1].argmax(axis=1) == sk.index("head"))


def test_zero_filled_first_frames_are_held_and_reported(
    data_dir: Path, asf: AsfSkeleton, caplog: pytest.LogCaptureFixture
) -> None:
    """07_05's right foot is all zeros for its first 7 frames (the data README): the reader holds
    them at frame 8 and says so; other bones and other trials are left as they are."""
    with caplog.at_level("WARNING"):
        m = read_amc(data_dir / "07_05.amc", asf)
    assert "07_05.amc: zero-filled first frames held" in caplog.text and "rfoot (7), rtoes (7)" in caplog.text
    j = m.skeleton.names.index("rfoot")
    np.testing.assert_array_equal(m.rotations[:7, j], np.broadcast_to(m.rotations[7, j], (7, 3, 3)))
    assert not np.allclose(m.rotations[7, j], m.rotations[30, j])
    caplog.clear()
    with caplog.at_level("WARNING"):
        read_amc(data_dir / "07_01.amc", asf)
    assert caplog.text == ""


def test_hold_zero_start_only_touches_short_leading_runs() -> None:
    spans = {"root": (0, 6), "a": (6, 8), "b": (8, 9), "c": (9, 10), "d": (10, 11)}
    v = np.ones((50, 11))
    v[:3, 6:8] = 0.0  # a: 3 zero frames, then values: held
    v[:40, 8] = 0.0  # b: a run longer than ZERO_START_MAX: left
    v[:, 9] = 0.0  # c: zero throughout (a bone that does not move): left
    v[:5, 0:6] = 0.0  # the root: left
    v[10:12, 10] = 0.0  # d: zeros later on: left
    out, held = hold_zero_start(v, spans)
    assert held == {"a": 3}
    np.testing.assert_array_equal(out[:3, 6:8], np.ones((3, 2)))
    np.testing.assert_array_equal(np.delete(out, [6, 7], axis=1), np.delete(v, [6, 7], axis=1))
    assert v[0, 6] == 0.0  # the input is not changed
