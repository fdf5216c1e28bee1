"""The quick reproduction end to end on a slice of the real data (3 trials): the report, its figures
and its numbers."""

from __future__ import annotations

import json
import math
import re
import subprocess
import sys
from pathlib import Path
from typing import Any

import numpy as np
import pytest
from PIL import Image

from motionmanifold.evaluation.reproduce import written_files


@pytest.fixture(scope="module")
def small_data(data_dir: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    d = tmp_path_factory.mktemp("slice")
    for name in ("07.asf", "07_04.amc", "07_08.amc", "07_12.amc"):
        (d / name).symlink_to(data_dir / name)
    return d


def test_quick_reproduction(small_data: Path, tmp_path: Path) -> None:
    out = tmp_path / "report"
    cmd = [
        sys.executable,
        "-m",
        "motionmanifold",
        "reproduce",
        str(small_data),
        "-o",
        str(out),
        "--profile",
        "quick",
    ]
    r = subprocess.run(cmd, capture_output=True, text=True, timeout=900)
    assert r.returncode == 0, r.stderr[-2000:]
    for stage in (
        "fit the manifold",
        "train full",
        "train no-gplvm",
        "train full, tracking (2 epochs)",
        "evaluate no-attention",
        "evaluate no-gplvm, tracking",
        "write the report",
    ):
        assert stage in r.stderr
    # progress off a terminal: a line per epoch with its losses, and the fit's iterations
    for v in ("full", "no-attention", "no-gplvm"):
        for e in (1, 2, 3):
            assert re.search(rf"train {v}: epoch {e}/3, train \d+\.\d{{4}} val \d+\.\d{{4}}\n", r.stderr), v
        for e in (1, 2):
            assert re.search(rf"train {v}, tracking: epoch {e}/2, train ", r.stderr), v
    assert re.search(r"fit: 0/130 it, coarse stage, objective -?\d+\.\d, \d+:\d\d:\d\d elapsed\n", r.stderr)
    assert re.search(r"fit: \d+/130 it, full stage, ", r.stderr)
    # --force deletes only what a reproduction writes: that list must hold every file it wrote
    made = {p.relative_to(out).as_posix() for p in out.rglob("*") if p.is_file()}
    assert made <= set(written_files()), made - set(written_files())
    text = (out / "report.md").read_text()
    for heading in (
        "## Stabilization",
        "## Transition",
        "## Motion quality",
        "## Speed control",
        "## How this was made",
    ):
        assert heading in text
    # how it was made: every stage's options, the network's and the experiments' sizes too
    for made in ("Training (paper recipe)", "Training (tracking recipe)", "'n_control': 10", "'samples': 60"):
        assert made in text, made
    for fig in (
        "fig4_stabilization.png",
        "fig6_transition.png",
        "figures/fig3_stabilization.png",
        "figures/fig5_transition.png",
        "figures-tracking/fig3_stabilization.png",
        "figures/speed_control.png",
        "figures-tracking/speed_control.png",
    ):
        assert f"({fig})" in text
        with Image.open(out / fig) as im:
            assert im.size[0] > 600

    def refuse(name: str) -> object:
        raise ValueError(f"results.json is not JSON: it holds {name}")

    res = json.loads((out / "results.json").read_text(), parse_constant=refuse)
    names = {"full", "no-attention", "no-gplvm"}
    assert set(res["variants"]) == names | {f"{v}, tracking" for v in names}
    for v, s in res["variants"].items():
        assert 0.0 <= s["diagonal_mass"] <= s["near_diagonal_mass"] <= 1.0, v
        assert s["transition_kept"] + s["transition_dropped"] == 60
        if s["transition_kept"]:
            assert 0.0 <= s["final_r_q"] <= 1.0 and 0.0 <= s["area_r_q"] <= 1.0
        assert 0.0 <= s["foot_skating"] <= 1.0 and s["jerk"] > 0
        assert math.isfinite(s["npss"]) and s["npss"] >= 0 and math.isfinite(s["val_loss"])
        for row in res["stabilization_ratios"][v]:
            assert sum(row) == pytest.approx(1.0, abs=1e-3)
    assert res["variants"]["no-gplvm"]["gp_variance"] == 0.0  # PCA has no confidence
    assert res["variants"]["no-gplvm, tracking"]["gp_variance"] == 0.0
    assert 0.0 <= res["reference"]["diagonal_mass"] <= 1.0
    # speed control of each recipe's full DYN: 4 commands (1.0-1.6 m/s by 0.2 inside the three
    # trials' 0.91-1.91) from 2 starts
    assert set(res["speed_control"]) == {"full", "full, tracking", "motion matching (baseline)"}
    for v, c in res["speed_control"].items():
        assert c["commands"] == 8, v
        assert 0.0 <= c["mean_abs_error"] <= c["max_abs_error"] and 0.0 <= c["within_005"] <= 1.0, v
        assert math.isfinite(c["ramp_rms"]) and c["ramp_rms"] > 0, v
        assert f"| {v} | 8 | {c['mean_abs_error']:.3f} | {c['max_abs_error']:.3f} |" in text, v
    check_results(res, text)
    # a finished report is not overwritten without --force
    again = subprocess.run(cmd, capture_output=True, text=True, timeout=120)
    assert again.returncode == 2 and "--force" in again.stderr


def check_results(res: dict[str, Any], text: str, trials: int = 3, samples: int = 60) -> None:
    """What results.json and the report must agree on, beyond each number's range: the scalars are
    the matrices' and curves' own summaries, the real reference is far above chance, and the
    report's tables print the same numbers (the quick profile: K = 100, C = 20, 100 after)."""
    variants = set(res["variants"])
    assert set(res["stabilization_ratios"]) == variants and set(res["transition_curves"]) == variants
    near = np.abs(np.arange(trials)[:, None] - np.arange(trials)[None, :]) <= 1
    switch, frames = 101, 221
    for v, s in res["variants"].items():
        r = np.array(res["stabilization_ratios"][v])
        assert r.shape == (trials, trials) and np.all(r >= 0), v
        np.testing.assert_allclose(r.sum(axis=1), 1.0, atol=1e-3)
        assert s["diagonal_mass"] == pytest.approx(np.diag(r).mean(), abs=1e-3), v
        assert s["near_diagonal_mass"] == pytest.approx((r * near).sum(axis=1).mean(), abs=1e-3), v
        assert s["transition_kept"] + s["transition_dropped"] == samples
        curves = res["transition_curves"][v]
        r_p, r_q = np.array(curves["r_p"], dtype=float), np.array(curves["r_q"], dtype=float)
        assert r_p.shape == r_q.shape == (frames,), v
        if s["transition_kept"]:
            assert np.all(r_p + r_q <= 1.0 + 1e-3), v  # shares of one set of samples
            assert r_p[switch - 1] == 1.0, v  # kept: labelled p at the last frame before the switch
            assert s["final_r_q"] == pytest.approx(r_q[-1], abs=1e-3), v
            assert s["area_r_q"] == pytest.approx(r_q[switch:].mean(), abs=1e-3), v
            hit = np.flatnonzero(r_q[switch:] >= 0.5)
            assert (s["frames_to_half_r_q"] is None) == (hit.size == 0), v
            if hit.size:
                assert s["frames_to_half_r_q"] == hit[0], v
        assert "bone_error" not in s  # zero by construction on a fixed skeleton: not a measure
        assert f"| {v} | {s['foot_skating']:.3f} | {s['jerk']:.1f} | {s['npss']:.3f} |" in text, v
    assert res["variants"]["full"]["gp_variance"] > 0.0  # the GPLVM's decoder has a confidence
    ref = res["reference"]
    # the real trials' own windows (in-sample): far above chance, 1 / trials
    assert ref["diagonal_mass"] > 2.0 / trials and ref["near_diagonal_mass"] >= ref["diagonal_mass"]
    # the real row's NPSS is first half against second half of each trial, not a literal 0
    assert "bone_error" not in ref and math.isfinite(ref["npss"]) and ref["npss"] > 0.0
    assert f"| real trials | {ref['foot_skating']:.3f} | {ref['jerk']:.1f} | {ref['npss']:.3f} |" in text
    assert "bone error" not in text
    assert (
        f"| real trials (reference) | {ref['diagonal_mass']:.3f} | {ref['near_diagonal_mass']:.3f} |" in text
    )


def test_the_demo_profile_trains_one_real_model_and_animates_speed_control() -> None:
    """`make demo`'s profile: the tracking recipe's full DYN only, 20 epochs (where its validation
    loss bottoms out), speed measured every 0.1 m/s and the step animated."""
    from motionmanifold.evaluation.reproduce import ReproduceOptions, profile

    demo = profile("demo")
    assert demo.recipes == ("tracking",) and demo.variants == ("full",)
    assert demo.tracking.epochs == 20 and demo.tracking.tracking.samples_per_epoch == 512
    assert demo.figures.speed_gif and demo.speed.step == 0.1
    assert profile("quick").recipes is None and not profile("quick").figures.speed_gif
    assert "figures-tracking/speed_change.gif" in written_files()
    assert ReproduceOptions(out=Path("x"), profile="demo").recipes is None  # the profile decides
    with pytest.raises(Exception, match="paper, quick or demo"):
        profile("fast")
