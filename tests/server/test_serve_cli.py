"""`motionmanifold serve` as a user starts it: it refuses a missing or half-trained run, a page
without three.js and a busy port with one line, and otherwise prints its URL, serves the page and
stops cleanly on Ctrl-C."""

from __future__ import annotations

import shutil
import signal
import socket
import subprocess
import sys
import urllib.request
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[2]


def serve(*args: str, timeout: float = 120) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "motionmanifold", "serve", *args],
        capture_output=True,
        text=True,
        timeout=timeout,
    )


def one_line_error(r: subprocess.CompletedProcess[str], text: str) -> None:
    assert r.returncode == 2, r.stderr
    lines = r.stderr.strip().splitlines()
    assert len(lines) == 1 and lines[0].startswith("motionmanifold: error:") and text in lines[0], r.stderr


def test_serve_refuses_what_it_cannot_serve(tmp_path: Path, trained_run: Path, fake_web: Path) -> None:
    web = ("--web", str(fake_web))
    one_line_error(serve(str(tmp_path / "missing"), *web), "no such run folder")
    half = tmp_path / "half"
    half.mkdir()
    shutil.copy(trained_run / "manifold.npz", half / "manifold.npz")  # fitted, never trained
    one_line_error(serve(str(half), *web), "no trained model")
    bare = tmp_path / "bare"
    bare.mkdir()
    (bare / "index.html").write_text("<!doctype html>")
    one_line_error(serve(str(trained_run), "--web", str(bare)), "three.js is not installed")
    one_line_error(serve(str(trained_run), *web, "--characters-max", "0"), "--characters-max must be >= 1")
    with socket.socket() as busy:
        busy.bind(("127.0.0.1", 0))
        busy.listen()
        port = str(busy.getsockname()[1])
        one_line_error(serve(str(trained_run), *web, "--port", port), f"cannot listen on 127.0.0.1:{port}")
    one_line_error(
        serve(str(trained_run), *web, "--record", str(tmp_path / "no" / "x.bvh")), "does not exist"
    )


def test_serve_prints_its_url_serves_and_stops_on_ctrl_c(trained_run: Path, fake_web: Path) -> None:
    proc = subprocess.Popen(
        [
            sys.executable,
            "-m",
            "motionmanifold",
            "serve",
            str(trained_run),
            "--port",
            "0",
            "--web",
            str(fake_web),
        ],
        stdout=subprocess.PIPE,
        stderr=subprocess.PIPE,
        text=True,
    )
    try:
        assert proc.stdout is not None
        line = proc.stdout.readline()
        assert line.startswith("motionmanifold: serving") and "http://127.0.0.1:" in line, line
        url = line.split(" at ")[1].split()[0]
        page = urllib.request.urlopen(url, timeout=20).read().decode()
        assert "motionmanifold" in page
        proc.send_signal(signal.SIGINT)
        assert proc.wait(timeout=20) in (0, 130)
    finally:
        if proc.poll() is None:
            proc.kill()
            pytest.fail("serve did not stop on SIGINT")
