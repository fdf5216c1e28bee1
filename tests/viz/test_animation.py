from __future__ import annotations

import itertools
import os
import stat
import sys
from pathlib import Path

import matplotlib as mpl
import numpy as np
import pytest
from matplotlib import animation
from PIL import Image

from motionmanifold.errors import MotionManifoldError
from motionmanifold.features.contacts import FootContacts
from motionmanifold.mocap.amc import read_amc
from motionmanifold.mocap.asf import AsfSkeleton
from motionmanifold.mocap.motion import Motion
from motionmanifold.mocap.skeleton import Skeleton
from motionmanifold.viz.animation import Footprint, _title_lines, animate, footprints, frame_indices
from motionmanifold.viz.backend import pyplot

FEET_NAMES = ("root", "lfoot", "ltoes", "rfoot", "rtoes")


def feet_skeleton() -> Skeleton:
    """Root at the hips, each foot a rigid ankle-toe pair hanging from it, and a head."""
    return Skeleton(
        names=(*FEET_NAMES, "head"),
        parents=(-1, 0, 1, 0, 3, 0),
        offsets=np.array(
            [[0, 0, 0], [0.1, -0.9, 0], [0, -0.05, 0.15], [-0.1, -0.9, 0], [0, -0.05, 0.15], [0, 0.7, 0]]
        ),
    )


def glide(n: int, fps: float, z: np.ndarray | None = None) -> Motion:
    """The rigid figure carried along z (1 m/s unless ``z`` gives the root's path), standing upright."""
    if z is None:
        z = np.arange(n) / fps
    rot = np.broadcast_to(np.eye(3), (n, 6, 3, 3)).copy()
    root = np.stack([np.zeros(n), np.full(n, 0.95), z], axis=1)
    return Motion(feet_skeleton(), rot, root, fps, "glide")


def stop_go(fps: float) -> Motion:
    """Three 0.5 s stops 0.4 m apart joined by 0.3 s moves: both feet plant at each stop."""
    hold, move = int(0.5 * fps), int(0.3 * fps)
    ramp = np.arange(1, move + 1) / move
    z = np.concatenate([np.zeros(hold), 0.4 * ramp, np.full(hold, 0.4), 0.4 + 0.4 * ramp, np.full(hold, 0.8)])
    return glide(len(z), fps, z)


def frames(path: Path) -> list[np.ndarray]:
    with Image.open(path) as im:
        out = []
        for k in range(im.n_frames):
            im.seek(k)
            out.append(np.asarray(im.convert("RGB"), dtype=np.int32))
    return out


def near(img: np.ndarray, rgb: tuple[int, int, int], tol: int = 30, alpha: float = 1.0) -> np.ndarray:
    """Pixels within ``tol`` of ``rgb`` drawn at ``alpha`` over white."""
    target = alpha * np.array(rgb) + (1 - alpha) * 255
    return np.asarray(np.abs(img - target).max(axis=-1) <= tol)


def test_frame_indices_subsample_to_the_output_rate() -> None:
    idx, rate = frame_indices(9, 60.0, 30.0)
    assert idx.tolist() == [0, 2, 4, 6, 8] and rate == 30.0
    idx, rate = frame_indices(13, 120.0, 50.0)  # 2.4 source frames per output frame
    assert idx.tolist() == [0, 2, 5, 7, 10, 12] and rate == 50.0
    idx, rate = frame_indices(4, 30.0, 60.0)  # never repeat a frame to reach a faster rate
    assert idx.tolist() == [0, 1, 2, 3] and rate == 30.0
    assert frame_indices(100, 60.0, 30.0, max_frames=7)[0].tolist() == [0, 2, 4, 6, 8, 10, 12]


def test_footprints_of_given_contacts() -> None:
    sk = feet_skeleton()
    n = 50
    pos = np.random.default_rng(0).normal(size=(n, sk.n_joints, 3))  # swing frames: anywhere
    flags = {"left": np.zeros(n, bool), "right": np.zeros(n, bool)}
    runs = [("left", 0, 9, 0.1, 0.0), ("right", 15, 34, -0.1, 0.6), ("left", 30, 49, 0.1, 1.2)]
    for foot, s, e, x, z in runs:
        flags[foot][s : e + 1] = True
        ankle, toe = (sk.index(foot[0] + "foot"), sk.index(foot[0] + "toes"))
        pos[s : e + 1, ankle] = [x, 0.07, z - 0.05]
        pos[s : e + 1, toe] = [x, 0.02, z + 0.05]
    fc = FootContacts(contacts=flags, heights={}, plane=(0.0, 0.0, 0.0))
    got = footprints(pos, sk, 60.0, fc)
    assert got == [Footprint(f, s, e, pytest.approx(x), pytest.approx(z)) for f, s, e, x, z in runs]


def test_footprints_of_a_synthetic_walk() -> None:
    """Feet planted 0.6 s of every 1 s cycle, the right half a cycle behind, landing 1.2 m apart."""
    fps = 60.0
    sk = feet_skeleton()
    t = np.arange(int(4 * fps)) / fps
    pos = np.zeros((len(t), sk.n_joints, 3))
    for ankle, toe, x, phase in ((1, 2, 0.1, 0.0), (3, 4, -0.1, 0.5)):
        cycle = (t + phase) % 1.0
        s = np.where(cycle >= 0.6, (cycle - 0.6) / 0.4, 0.0)
        z = 1.2 * (np.floor(t + phase) + s)
        lift = 0.1 * np.sin(np.pi * s)
        pos[:, ankle] = np.stack([np.full_like(t, x), 0.07 + lift, z], axis=1)
        pos[:, toe] = np.stack([np.full_like(t, x), 0.02 + lift, z + 0.15], axis=1)
    pos[:, 0] = [0, 0.95, 0]
    pos[:, 0, 2] = pos[:, [1, 3], 2].mean(axis=1)
    prints = footprints(pos, sk, fps)
    left = [p for p in prints if p.foot == "left"]
    right = [p for p in prints if p.foot == "right"]
    assert len(left) == 4 and len(right) == 5  # the right foot is also down in the first 0.1 s
    assert [p.start for p in prints] == sorted(p.start for p in prints)
    for feet, starts, x in ((left, [0, 60, 120, 180], 0.1), (right, [0, 30, 90, 150, 210], -0.1)):
        assert np.abs(np.array([p.start for p in feet]) - starts).max() <= 2
        # ankle and toe average to 7.5 cm ahead of the ankle's foothold
        np.testing.assert_allclose([p.z for p in feet], 1.2 * np.arange(len(feet)) + 0.075, atol=0.02)
        np.testing.assert_allclose([p.x for p in feet], x, atol=1e-12)
        assert all(0.5 * fps <= p.stop - p.start + 1 <= 0.62 * fps for p in feet if 0 < p.start < 200)


def test_gif_has_one_frame_per_output_step(tmp_path: Path) -> None:
    out = animate(glide(81, 60.0), tmp_path / "walk.gif", title="glide")
    assert out == tmp_path / "walk.gif"
    with Image.open(out) as im:
        assert im.format == "GIF" and im.n_frames == 41 and im.size == (480, 320)
        assert im.info["duration"] in (30, 33)  # GIF keeps centiseconds
    short = animate(glide(81, 60.0), tmp_path / "short.GIF", max_frames=5, size=(3.0, 2.0), dpi=50)
    with Image.open(short) as im:
        assert im.format == "GIF" and im.n_frames == 5 and im.size == (150, 100)
    assert sorted(os.listdir(tmp_path)) == ["short.GIF", "walk.gif"]  # no temp files left
    assert pyplot().get_fignums() == []


def test_footprints_appear_as_contacts_start(tmp_path: Path) -> None:
    m = stop_go(30.0)
    prints = footprints(m.joint_positions(), m.skeleton, m.fps)
    assert [(p.foot, p.start) for p in prints] == [
        ("left", 0), ("right", 0), ("left", 24), ("right", 24), ("left", 48), ("right", 48)
    ]  # fmt: skip
    imgs = frames(animate(m, tmp_path / "stops.gif", fps_out=30.0))
    # tab:blue and tab:red markers, drawn at alpha 0.8
    blue = [int(near(f, (31, 119, 180), alpha=0.8).sum()) for f in imgs]
    red = [int(near(f, (214, 39, 40), alpha=0.8).sum()) for f in imgs]
    for counts in (blue, red):
        # a new footprint the moment each contact starts (the foot has not moved yet) ...
        assert counts[0] > 0 and counts[24] - counts[23] >= 10 and counts[48] - counts[47] >= 10
        # ... and none vanish (a few pixels come and go as the foot bone uncovers its print)
        assert all(b >= a - 3 for a, b in itertools.pairwise(counts))


def _centroid(mask: np.ndarray) -> np.ndarray:
    """Mean pixel of ``mask`` as (right, up), leaving out the legend in the bottom-left corner."""
    mask = mask.copy()
    h, w = mask.shape
    mask[int(0.8 * h) :, : int(0.25 * w)] = False
    rows, cols = np.nonzero(mask)
    return np.array([cols.mean(), -rows.mean()])


def test_the_picture_is_not_mirrored(tmp_path: Path) -> None:
    """Seen from above, a right-handed y-up world turns clockwise from +x (the left foot's side of
    a figure facing +z) to +z; mapping y up onto matplotlib's z axis must not flip that."""
    imgs = frames(animate(stop_go(30.0), tmp_path / "stops.gif", follow=False))

    def blue(k: int) -> np.ndarray:
        return near(imgs[k], (31, 119, 180), alpha=0.8)

    left0 = _centroid(blue(0))  # x = +0.1, z = 0
    right0 = _centroid(near(imgs[0], (214, 39, 40), alpha=0.8))  # x = -0.1, z = 0
    left1 = _centroid(blue(24) & ~blue(23))  # the second left print: x = +0.1, z = 0.4
    x, z = left0 - right0, left1 - left0
    assert x[0] * z[1] - x[1] * z[0] < 0


def _dark_centre(img: np.ndarray) -> float:
    body = near(img, (38, 38, 38), tol=30)
    body[int(0.85 * len(body)) :] = False  # the legend and clock sit in the bottom rows
    return float(np.flatnonzero(body.any(axis=0)).mean())


def test_follow_keeps_a_long_walk_in_view(tmp_path: Path) -> None:
    m = glide(121, 30.0)  # 4 m along z
    fixed = frames(animate(m, tmp_path / "fixed.gif", follow=False, fps_out=5.0))
    moving = frames(animate(m, tmp_path / "follow.gif", fps_out=5.0))
    assert len(fixed) == len(moving) == 21
    width = fixed[0].shape[1]
    assert abs(_dark_centre(moving[-1]) - _dark_centre(moving[0])) < 0.02 * width
    assert abs(_dark_centre(fixed[-1]) - _dark_centre(fixed[0])) > 0.2 * width


@pytest.mark.realdata
def test_real_walk_renders(asf: AsfSkeleton, data_dir: Path, tmp_path: Path) -> None:
    m = read_amc(data_dir / "07_01.amc", asf).resample(60.0).slice(0, 40)
    assert footprints(m.joint_positions(), m.skeleton, m.fps)
    with Image.open(animate(m, tmp_path / "07_01.gif", fps_out=60.0, title="07_01")) as im:
        assert im.n_frames == 40


def test_unknown_suffix_is_refused(tmp_path: Path) -> None:
    with pytest.raises(MotionManifoldError, match=r"walk\.avi.*\.gif or \.mp4"):
        animate(glide(10, 60.0), tmp_path / "walk.avi")
    with pytest.raises(MotionManifoldError, match="walk"):
        animate(glide(10, 60.0), tmp_path / "walk")
    assert os.listdir(tmp_path) == []


def test_bad_arguments_are_refused(tmp_path: Path) -> None:
    with pytest.raises(MotionManifoldError, match="does not exist"):
        animate(glide(10, 60.0), tmp_path / "nowhere" / "walk.gif")
    with pytest.raises(MotionManifoldError, match="frame rate"):
        animate(glide(10, 60.0), tmp_path / "walk.gif", fps_out=0.0)
    with pytest.raises(MotionManifoldError, match="max_frames"):
        animate(glide(10, 60.0), tmp_path / "walk.gif", max_frames=0)
    with pytest.raises(MotionManifoldError, match="figure size"):
        animate(glide(10, 60.0), tmp_path / "walk.gif", size=(0.0, 4.0))
    assert os.listdir(tmp_path) == []


def test_a_failed_render_leaves_nothing_behind(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    (tmp_path / "walk.gif").write_bytes(b"old")
    grab = animation.PillowWriter.grab_frame
    calls = []

    def failing_grab(self: animation.PillowWriter) -> None:
        calls.append(1)
        if len(calls) == 3:
            raise RuntimeError("disk on fire")
        grab(self)

    monkeypatch.setattr(animation.PillowWriter, "grab_frame", failing_grab)
    with pytest.raises(RuntimeError, match="disk on fire"):
        animate(glide(20, 60.0), tmp_path / "walk.gif")
    # the old file is untouched, no temp file is left, and the figure is closed
    assert os.listdir(tmp_path) == ["walk.gif"] and (tmp_path / "walk.gif").read_bytes() == b"old"
    assert pyplot().get_fignums() == []


def test_mp4_needs_ffmpeg(tmp_path: Path) -> None:
    path = tmp_path / "walk.mp4"
    if animation.writers.is_available("ffmpeg"):
        animate(glide(20, 60.0), path)
        assert path.read_bytes()[4:8] == b"ftyp"
    else:
        with pytest.raises(MotionManifoldError, match=r"ffmpeg not found; write a \.gif instead"):
            animate(glide(20, 60.0), path)
        assert os.listdir(tmp_path) == []


def test_mp4_without_ffmpeg_is_a_clear_error(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    monkeypatch.setattr(animation.writers, "is_available", lambda name: False)
    with pytest.raises(MotionManifoldError, match=r"walk\.mp4: ffmpeg not found; write a \.gif instead"):
        animate(glide(20, 60.0), tmp_path / "walk.mp4")
    assert os.listdir(tmp_path) == []


def _fake_ffmpeg(tmp_path: Path, rc: int) -> Path:
    """A stand-in ffmpeg: swallows the raw frames, writes their byte count to the output file."""
    exe = tmp_path / f"ffmpeg{rc}"
    exe.write_text(
        f"#!{sys.executable}\n"
        "import sys\n"
        "n = len(sys.stdin.buffer.read())\n"
        f"open(sys.argv[-1], 'w').write(str(n))\n"
        f"sys.exit({rc})\n"
    )
    exe.chmod(exe.stat().st_mode | stat.S_IXUSR)
    return exe


@pytest.mark.skipif(sys.platform == "win32", reason="shebang script")
def test_mp4_goes_through_ffmpeg_atomically(tmp_path: Path, monkeypatch: pytest.MonkeyPatch) -> None:
    out = tmp_path / "out"
    out.mkdir()
    monkeypatch.setitem(mpl.rcParams, "animation.ffmpeg_path", str(_fake_ffmpeg(tmp_path, 0)))
    animate(glide(20, 60.0), out / "walk.mp4", size=(3.0, 2.0), dpi=50)
    assert os.listdir(out) == ["walk.mp4"]
    assert int((out / "walk.mp4").read_text()) == 10 * 150 * 100 * 4  # ten RGBA frames
    monkeypatch.setitem(mpl.rcParams, "animation.ffmpeg_path", str(_fake_ffmpeg(tmp_path, 1)))
    with pytest.raises(MotionManifoldError, match="ffmpeg failed"):
        animate(glide(20, 60.0), out / "again.mp4", size=(3.0, 2.0), dpi=50)
    assert os.listdir(out) == ["walk.mp4"]
    assert pyplot().get_fignums() == []


def test_a_long_title_is_wrapped_to_the_frame_and_cut_after_two_lines() -> None:
    assert _title_lines("", 4.8) == []
    assert _title_lines("full, tracking: 07_04@0.3", 4.8) == ["full, tracking: 07_04@0.3"]
    chars = int(4.8 * 72 / 6)  # the width in average glyphs of the title's size
    title = "full, tracking: 16_16@0.3 60:speed=1 180:speed=1,turn=90 420:speed=2.2 660:stop"
    lines = _title_lines(title, 4.8)
    assert len(lines) == 2 and all(len(line) <= chars for line in lines)
    assert " ".join(lines) == title  # every word kept when two lines hold it
    many = _title_lines(" ".join(f"{k}:speed=1.{k % 10}" for k in range(60, 1200, 60)), 4.8)
    assert len(many) == 2 and many[-1].endswith("...") and len(many[-1]) <= chars
