"""Progress off a terminal: with stdout a pipe or a file, ``fit`` and ``train`` print plain lines
(a live rich bar shows only on a terminal and would leave the log empty until the stage ends)."""

from __future__ import annotations

import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

from motionmanifold.cli import PlainProgress

ELAPSED = r"\d+:\d\d:\d\d elapsed"


class Clock:
    def __init__(self) -> None:
        self.now = 100.0

    def __call__(self) -> float:
        return self.now


def test_plain_progress_prints_milestones_and_a_line_per_interval(capsys: pytest.CaptureFixture[str]) -> None:
    clock = Clock()
    p = PlainProgress("fit", every=10.0, clock=clock)
    p.line("0/9 it", milestone=False)  # the first line always shows
    clock.now = 105.0
    p.line("1/9 it", milestone=False)  # 5 s after the last line: held back
    clock.now = 111.0
    p.line("2/9 it", milestone=False)  # 11 s: shown
    clock.now = 112.0
    p.line("epoch 1/2")  # a milestone shows at once
    clock.now = 3800.0
    p.line("3/9 it", milestone=False)
    out, err = capsys.readouterr()
    assert out.splitlines() == [
        "fit: 0/9 it, 0:00:00 elapsed",
        "fit: 2/9 it, 0:00:11 elapsed",
        "fit: epoch 1/2, 0:00:12 elapsed",
        "fit: 3/9 it, 1:01:40 elapsed",
    ]
    assert err == ""
    PlainProgress("reproduce", err=True, clock=clock).line("stage")
    out, err = capsys.readouterr()
    assert out == "" and err == "reproduce: stage, 0:00:00 elapsed\n"


def _cli(*args: str) -> subprocess.CompletedProcess[str]:
    env = dict(os.environ)
    for k in ("FORCE_COLOR", "FORCE_TERMINAL", "TTY_COMPATIBLE", "TTY_INTERACTIVE"):
        env.pop(k, None)  # these would make rich draw its bar into the pipe
    return subprocess.run(
        [sys.executable, "-m", "motionmanifold", *args],
        capture_output=True,  # stdout is a pipe, as under nohup, CI or a job scheduler
        text=True,
        env=env,
        timeout=600,
    )


def test_fit_and_train_print_plain_lines_into_a_pipe(data_dir: Path, tmp_path: Path) -> None:
    data = tmp_path / "slice"
    data.mkdir()
    for name in ("07.asf", "07_04.amc", "07_12.amc"):
        (data / name).symlink_to(data_dir / name)
    run = tmp_path / "run"
    r = _cli("fit", str(data), "-o", str(run), "--iters", "3")
    assert r.returncode == 0, r.stderr[-2000:]
    assert "\x1b" not in r.stdout and "━" not in r.stdout  # no bar, no terminal codes
    fit = [ln for ln in r.stdout.splitlines() if ln.startswith("fit: ")]
    pattern = re.compile(rf"fit: (\d+)/(\d+) it, (coarse|full) stage, objective -?\d+\.\d, {ELAPSED}")
    parsed = [pattern.fullmatch(ln) for ln in fit]
    assert fit and all(parsed), fit
    # a line as each stage starts (the warm start, then the full fit), however quick the stage
    stages = [m.group(3) for m in parsed if m]
    assert stages[0] == "coarse" and "full" in stages, fit
    assert {int(m.group(2)) for m in parsed if m} == {3 + 300}  # of the most iterations
    assert r.stdout.splitlines()[-1].startswith(f"wrote {run}")

    r = _cli("train", str(run), "--recipe", "paper", "--epochs", "2", "--batch-size", "64")
    assert r.returncode == 0, r.stderr[-2000:]
    assert "\x1b" not in r.stdout and "━" not in r.stdout
    epochs = [
        ln
        for ln in r.stdout.splitlines()
        if re.fullmatch(
            rf"train full( \(paper\))?: epoch \d/2, train \d+\.\d{{4}} val \d+\.\d{{4}}, {ELAPSED}", ln
        )
    ]
    assert [ln.split(": ")[1].split(",")[0] for ln in epochs] == ["epoch 1/2", "epoch 2/2"], r.stdout
    assert r.stdout.splitlines()[-1] == f"wrote {run / 'dynamics-full'}"
