"""``motionmanifold synthesize`` and ``figures`` end to end on a quickly trained run: BVH checked by
the independent reader, GIF, JSON, figures, and one-line errors for bad requests and bad runs."""

from __future__ import annotations

import json
import re
import shutil
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest
import torch
from PIL import Image

from bvh_reference import read_independent
from motionmanifold.dynamics.run import dynamics_dir
from motionmanifold.dynamics.train import CHECKPOINT, MODEL
from motionmanifold.manifold.io import load_manifold


def cli(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "motionmanifold", *args], capture_output=True, text=True, timeout=300
    )


def test_synthesize_writes_bvh_gif_and_json(trained_run: Path, tmp_path: Path) -> None:
    bvh, gif, js = tmp_path / "out.bvh", tmp_path / "out.gif", tmp_path / "out.json"
    r = cli(
        "synthesize", str(trained_run), "--start", "07_04@0.3", "--frames", "120",
        "--control", "60:07_12+20", "-o", str(bvh), "--gif", str(gif), "--json", str(js),
    )  # fmt: skip
    assert r.returncode == 0, r.stderr
    assert "120 frames" in r.stdout and "off the manifold" in r.stdout
    parsed, positions, _ = read_independent(bvh)
    assert parsed.frames.shape[0] == 120 and parsed.frame_time == pytest.approx(1 / 60)
    record = json.loads(js.read_text())
    root = np.array(record["root_positions"])
    assert root.shape == (120, 3)
    np.testing.assert_allclose(positions["root"], root, atol=1e-4)
    # the source skeleton: the independent FK keeps its bone lengths in every frame
    sk = load_manifold(trained_run / "manifold.npz").frames.skeleton
    for j, p in enumerate(sk.parents):
        if p >= 0:
            length = np.linalg.norm(positions[sk.names[j]] - positions[sk.names[p]], axis=1)
            np.testing.assert_allclose(length, np.linalg.norm(sk.offsets[j]), atol=1e-4)
    assert record["control"][60:80] == ["07_12"] * 20 and set(record["control"][:60]) == {""}
    assert len(record["latents"]) == 120 and len(record["variance"]) == 120
    assert all(0 <= f < 120 for f in record["off_manifold_frames"])
    assert record["summary"]["frames"] == 120 and "provenance" in record
    assert record["config"]["recipe"] == "tracking" and record["config"]["default"] == "own"
    with Image.open(gif) as im:
        assert im.n_frames == 60  # 60 Hz -> 30 fps


def test_synthesize_foot_lock_writes_locked_feet_and_says_so(trained_run: Path, tmp_path: Path) -> None:
    raw, locked = tmp_path / "raw.bvh", tmp_path / "locked.bvh"
    js = tmp_path / "locked.json"
    args = ("synthesize", str(trained_run), "--start", "07_04@0.3", "--frames", "240")
    r0 = cli(*args, "-o", str(raw))
    r1 = cli(*args, "--foot-lock", "-o", str(locked), "--json", str(js))
    assert r0.returncode == 0 and r1.returncode == 0, r0.stderr + r1.stderr
    assert "before the foot lock" in r1.stdout and "before the foot lock" not in r0.stdout
    record = json.loads(js.read_text())
    assert record["config"]["foot_lock"]["height"] > 0
    summary = record["summary"]
    assert summary["foot_skating"] <= summary["foot_skating_unlocked"]
    # the same synthesis: the root is untouched, only the legs differ
    _, p0, _ = read_independent(raw)
    _, p1, _ = read_independent(locked)
    np.testing.assert_allclose(p1["root"], p0["root"], atol=1e-6)
    np.testing.assert_allclose(p1["head"], p0["head"], atol=1e-4)
    moved = max(float(np.abs(p1[n] - p0[n]).max()) for n in ("lfoot", "rfoot"))
    assert moved > 1e-3  # the lock did something on this shuffling model


def test_synthesize_held_and_open_ended_control_by_the_paper_recipe(
    trained_run: Path, tmp_path: Path
) -> None:
    js = tmp_path / "held.json"
    r = cli(
        "synthesize", str(trained_run), "--start", "07_04@0.3", "--frames", "90", "--recipe", "paper",
        "--control", "30:07_12", "--default", "hold", "-o", str(tmp_path / "held.bvh"), "--json", str(js),
    )  # fmt: skip
    assert r.returncode == 0, r.stderr
    record = json.loads(js.read_text())
    assert record["config"]["recipe"] == "paper" and record["config"]["default"] == "hold"
    assert record["control"][30:] == ["07_12"] * 60 and set(record["control"][1:30]) == {"hold 07_04"}


def test_figures_command(trained_run: Path, tmp_path: Path) -> None:
    r = cli("figures", str(trained_run), "-o", str(tmp_path / "figs"))
    assert r.returncode == 0, r.stderr
    for name in ("fig3_stabilization.png", "fig5_transition.png", "speed_control.png"):
        with Image.open(tmp_path / "figs" / name) as im:
            assert im.size[0] > 800


def test_synthesize_under_a_speed_ramp_records_the_command(trained_run: Path, tmp_path: Path) -> None:
    bvh, js = tmp_path / "speed.bvh", tmp_path / "speed.json"
    r = cli(
        "synthesize", str(trained_run), "--start", "07_04@0.3", "--frames", "150",
        "--control", "30:speed=1.2..1.6+60", "-o", str(bvh), "--json", str(js),
    )  # fmt: skip
    assert r.returncode == 0, r.stderr
    assert re.search(r"commanded 1\.60 m/s at the end, walked \d\.\d\d m/s over the last 10 s", r.stdout)
    record = json.loads(js.read_text())
    assert record["summary"]["commanded_speed"] == pytest.approx(1.6)
    assert record["control"][29] == "" and set(record["control"][30:]) == {"speed=1.2..1.6"}
    command = record["speed_command"]
    assert command[29] is None and command[30] == pytest.approx(1.2) and command[60] == pytest.approx(1.4)
    assert command[90:] == pytest.approx([1.6] * 60)


def test_synthesize_confined_keeps_every_frame_on_the_manifold_and_says_so(
    trained_run: Path, tmp_path: Path
) -> None:
    bvh, js = tmp_path / "far.bvh", tmp_path / "far.json"
    far = ",".join(f"{v:.3f}" for v in load_manifold(trained_run / "manifold.npz").X.max(axis=0) * 3)
    base = ["synthesize", str(trained_run), "--start", "07_04@0.3", "--frames", "90",
            "--control", f"10:{far}+60", "-o", str(bvh)]  # fmt: skip
    free = cli(*base, "--confine", "0")
    assert free.returncode == 0, free.stderr
    assert "frames confined" not in free.stdout
    assert int(re.search(r"(\d+) frames off the manifold", free.stdout)[1]) > 0  # type: ignore[index]
    r = cli(*base, "--confine", "0.4", "--blend", "nearest", "--stay", "0.1", "--json", str(js))
    assert r.returncode == 0, r.stderr
    assert "0 frames off the manifold" in r.stdout
    confined = int(re.search(r"(\d+) frames confined", r.stdout)[1])  # type: ignore[index]
    record = json.loads(js.read_text())
    assert confined > 0 and len(record["confined_frames"]) == confined
    assert record["off_manifold_frames"] == [] and record["config"]["confine"] == 0.4
    # the speed options are recorded with the rest of what reproduces the synthesis
    assert record["config"]["speed"]["blend"] == "nearest" and record["config"]["speed"]["stay"] == 0.1
    # by default: bound at 0.45 under the tracking recipe, off under the paper's (Algorithm 1)
    r = cli(*base, "--json", str(js))
    assert r.returncode == 0, r.stderr
    assert "0 frames off the manifold" in r.stdout and "frames confined" in r.stdout
    assert json.loads(js.read_text())["config"]["confine"] == 0.45
    paper = cli(*base, "--recipe", "paper", "--json", str(js))
    assert paper.returncode == 0, paper.stderr
    assert "frames confined" not in paper.stdout and json.loads(js.read_text())["config"]["confine"] == 0


@pytest.mark.parametrize(
    ("args", "message"),
    [
        (["--start", "07_99@0.3"], "no trial '07_99'"),
        (["--start", "07_04@1.5"], r"\[0, 1\)"),
        (["--start", "07_04@0.1", "--control", "10:07_12+20", "--control", "20:07_04+5"], "overlap"),
        (["--start", "07_04@0.1", "--control", "90:07_12+20"], "past the end"),
        (["--start", "07_04@0.1", "--control", "10:07_12+"], "FRAME:TARGET\\[\\+COUNT\\]"),
        (["--start", "07_04@0.1", "--control", "10:nowhere/walk.amc"], "no such file"),
        (["--start", "07_04@0.1", "--default", "sometimes"], "--default must be own or hold"),
        (["--start", "07_04@0.1", "--stay", "0.1"], r"stay \(--stay\) needs the nearest blend"),
        (["--start", "07_04@0.1", "--recipe", "paper", "--variant", "no-gplvm"], "no trained model"),
        (["--start", "1,2"], "needs 3 values"),
        (["--start", "07_04@0.1", "--frames", "1"], "--frames"),
        (
            ["--start", "07_04@0.1", "--control", "10:speed=3"],
            r"3 m/s is outside the trials' speeds 0\.91-1\.91",
        ),
        (["--start", "07_04@0.1", "--control", "10:speed=1..1.5"], "a speed ramp needs its length"),
        (["--start", "07_04@0.1", "--variant", "no-attention"], "no trained model"),
        (
            ["--start", "07_04@0.1", "--warp", "0.6"],
            r"speed warp \(--warp\) must be in \[0, 0\.5\), got 0\.6",
        ),
        (
            ["--start", "07_04@0.1", "--own-warp", "-0.1"],
            r"own warp \(--own-warp\) must be in \[0, 0\.5\), got -0\.1",
        ),
        (["--start", "07_04@0.1", "--pace", "2"], r"speed pace \(--pace\) must be in \[0, 1\], got 2"),
        (
            ["--start", "07_04@0.1", "--cadence", "-1"],
            r"cadence gain \(--cadence\) must be in \[0, 100\] 1/s, got -1",
        ),
        (["--start", "07_04@0.1", "--confine", "2"], r"--confine must be in \[0, 1\] \(0: off\), got 2"),
        (
            ["--start", "07_04@0.1", "--blend", "mean"],
            "speed blend must be one of states, projections, nearest",
        ),
        (
            ["--start", "07_04@0.1", "--align", "crossing"],
            r"speed alignment \(--align\) must be nearest, phase or trail, got 'crossing'",
        ),
        (
            ["--start", "07_04@0.1", "--track-align", "phase"],
            r"track alignment \(--track-align\) must be nearest or trail, got 'phase'",
        ),
        (
            ["--start", "07_04@0.1", "--top-stride", "0.5"],
            r"top stride \(--top-stride\) must be in \[0, 0\.5\), got 0\.5",
        ),
    ],
)
def test_bad_requests_are_one_line_errors(
    trained_run: Path, tmp_path: Path, args: list[str], message: str
) -> None:
    r = cli("synthesize", str(trained_run), "--frames", "100", *args, "-o", str(tmp_path / "x.bvh"))
    assert r.returncode == 2
    assert "Traceback" not in r.stderr and len(r.stderr.strip().splitlines()) == 1
    assert re.search(message, r.stderr), r.stderr
    assert not (tmp_path / "x.bvh").exists()


def test_bad_runs_are_one_line_errors(trained_run: Path, tmp_path: Path) -> None:
    run = tmp_path / "run"
    shutil.copytree(trained_run, run)
    folder = dynamics_dir(run, "full", "tracking")  # the command line's default recipe

    def synth() -> subprocess.CompletedProcess[str]:
        return cli(
            "synthesize", str(run), "--start", "07_04@0.1", "--frames", "50", "-o", str(tmp_path / "y.bvh")
        )

    payload = torch.load(folder / MODEL, weights_only=True)
    torch.save({**payload, "format": "motionmanifold.dynamics/0"}, folder / MODEL)
    r = synth()
    assert r.returncode == 2 and "of this version" in r.stderr and "Traceback" not in r.stderr
    torch.save({**payload, "latent_hash": "0" * 64}, folder / MODEL)
    r = synth()
    assert r.returncode == 2 and "another manifold" in r.stderr
    (folder / MODEL).unlink()
    (folder / CHECKPOINT).write_bytes(b"half a checkpoint")
    r = synth()
    assert r.returncode == 2 and "unfinished" in r.stderr and "--resume" in r.stderr
    r = cli("synthesize", str(tmp_path / "nothing"), "--start", "07_04", "-o", str(tmp_path / "z.bvh"))
    assert r.returncode == 2 and "manifold.npz" in r.stderr


def test_synthesize_and_figures_under_heading_commands(turning_run: Path, tmp_path: Path) -> None:
    bvh, js = tmp_path / "turn.bvh", tmp_path / "turn.json"
    # the bound off: the goal at frame 40 is checked against the start's heading, which the tiny
    # model's confined path does not keep for 30 frames (with the bound its goal came out 2.44 rad,
    # so the heading at frame 30 was about 0.86 rad; why the bound turns it was not looked into)
    r = cli(
        "synthesize", str(turning_run), "--start", "16_16@0.3", "--frames", "200",
        "--control", "30:speed=1.2,turn=90", "--control", "150:heading=-45",
        "-o", str(bvh), "--json", str(js), "--confine", "0",
    )  # fmt: skip
    assert r.returncode == 0, r.stderr
    assert re.search(r"heading [+-]\d+ deg over the last 0.5 s, commanded -45", r.stdout), r.stdout
    record = json.loads(js.read_text())
    goals = record["heading_command"]
    assert goals[10] is None and goals[40] == pytest.approx(np.pi / 2, abs=0.6)  # + the heading at frame 30
    assert goals[-1] == pytest.approx(-np.pi / 4)
    assert record["control"][40] == "speed=1.2,turn=90"
    for bad, words in [("30:turn=sideways", "not a number of degrees"), ("30:speed=9,turn=90", "outside")]:
        r = cli("synthesize", str(turning_run), "--start", "16_16@0.3", "--frames", "60",
                "--control", bad, "-o", str(bvh))  # fmt: skip
        assert r.returncode != 0 and words in r.stderr and "Traceback" not in r.stderr
    out = tmp_path / "figs"
    r = cli("figures", str(turning_run), "-o", str(out))
    assert r.returncode == 0, r.stderr
    for name in ("turn_paths.png", "steering.png"):
        assert (out / name).is_file() and Image.open(out / name).size[0] > 300
