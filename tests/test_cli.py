"""The command line, run as a user runs it (a subprocess), on the real data."""

from __future__ import annotations

import json
import os
import shutil
import subprocess
import sys
from pathlib import Path
from typing import TYPE_CHECKING

import numpy as np

from motionmanifold.mocap.bvh import read_bvh

if TYPE_CHECKING:
    from conftest import Server


def run(*args: str, env_data: Path | None = None) -> subprocess.CompletedProcess[str]:
    env = dict(os.environ)
    env.pop("MOTIONMANIFOLD_DATA", None)
    if env_data is not None:
        env["MOTIONMANIFOLD_DATA"] = str(env_data)
    return subprocess.run(
        [sys.executable, "-m", "motionmanifold", *args], capture_output=True, text=True, env=env, timeout=120
    )


def test_summary_table(data_dir: Path) -> None:
    r = run("summary", env_data=data_dir)
    assert r.returncode == 0, r.stderr
    lines = r.stdout.splitlines()
    rows = [ln.split() for ln in lines if ln.startswith("07_")]
    assert len(rows) == 12
    assert rows[-1][0] == "07_12" and float(rows[-1][4]) > 1.8
    assert float(rows[0][4]) < 1.0
    assert lines[-1].split()[:3] == ["12", "trials", "4350"]


def test_summary_json_at_60hz(data_dir: Path) -> None:
    r = run("summary", str(data_dir), "--json", "--fps", "60")
    assert r.returncode == 0, r.stderr
    payload = json.loads(r.stdout)
    trials = payload["trials"]
    assert [t["name"] for t in trials][-1] == "07_12"
    assert sum(t["frames"] for t in trials) == 2179 and {t["fps"] for t in trials} == {60.0}
    for t in trials:
        assert t["stride_length_m"] > 1.0 and 0.8 < t["stride_period_s"] < 1.6
        assert abs(t["duration_s"] - t["frames"] / 60.0) < 1e-9


def test_data_option_and_missing_data(data_dir: Path, tmp_path: Path) -> None:
    assert run("summary", "--data", str(data_dir)).returncode == 0
    r = run("summary")
    assert r.returncode == 2 and "MOTIONMANIFOLD_DATA" in r.stderr
    assert len(r.stderr.strip().splitlines()) == 1 and "Traceback" not in r.stderr


def test_convert_amc_to_bvh(data_dir: Path, tmp_path: Path) -> None:
    out = tmp_path / "walk.bvh"
    r = run("convert", str(data_dir / "07_04.amc"), "--asf", str(data_dir / "07.asf"), "-o", str(out))
    assert r.returncode == 0, r.stderr
    m = read_bvh(out)
    assert m.n_frames == 449 and m.fps == 120.0
    # the skeleton is inferred from the subject when --asf is left out
    out2 = tmp_path / "walk2.bvh"
    assert run("convert", str(data_dir / "07_04.amc"), "-o", str(out2)).returncode == 0
    np.testing.assert_allclose(read_bvh(out2).joint_positions(), m.joint_positions(), atol=1e-9)


def test_download_through_a_mirror(http_server: Server, data_dir: Path, tmp_path: Path) -> None:
    # the mirror serves (temporary copies of) two real files, laid out like the CMU site
    (http_server.root / "07").mkdir(parents=True)
    for f in ("07.asf", "07_03.amc"):
        shutil.copy(data_dir / f, http_server.root / "07" / f)
    cache = tmp_path / "cache"
    r = run("download", "cmu", "7", "3", "--cache", str(cache), "--mirror", http_server.base_url)
    assert r.returncode == 0, r.stderr
    folder = Path(r.stdout.strip())
    assert folder == cache / "cmu" / "07"
    assert (folder / "07_03.amc").read_bytes() == (data_dir / "07_03.amc").read_bytes()
    s = run("summary", str(folder), "--json")
    assert [t["frames"] for t in json.loads(s.stdout)["trials"]] == [415]


def test_download_offline_is_one_line(tmp_path: Path) -> None:
    r = run("download", "cmu", "07", "01", "--cache", str(tmp_path), "--mirror", "http://127.0.0.1:1")
    assert r.returncode == 2
    assert len(r.stderr.strip().splitlines()) == 1 and "offline" in r.stderr
    assert not list((tmp_path / "cmu" / "07").glob("*.amc"))
    r = run("download", "mocapdb", "07")
    assert r.returncode == 2 and "unknown data source" in r.stderr
