"""``motionmanifold fit`` end to end on a small slice of the real data."""

from __future__ import annotations

import csv
import json
import shutil
import subprocess
import sys
from pathlib import Path

import pytest
import torch
from PIL import Image

from motionmanifold.manifold.io import load_manifold


@pytest.fixture(scope="module")
def slice_dir(data_dir: Path, tmp_path_factory: pytest.TempPathFactory) -> Path:
    d = tmp_path_factory.mktemp("slice")
    for f in ("07.asf", "07_04.amc", "07_12.amc"):
        shutil.copy(data_dir / f, d / f)
    return d


def fit(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "motionmanifold", "fit", *args], capture_output=True, text=True, timeout=300
    )


def test_fit_writes_a_complete_run(slice_dir: Path, tmp_path: Path) -> None:
    run = tmp_path / "run"
    r = fit(str(slice_dir), "-o", str(run), "--iters", "8", "--seed", "3")
    assert r.returncode == 0, r.stderr
    for name in ("manifold.npz", "config.json", "fit_log.csv", "manifold.png"):
        assert (run / name).is_file(), name
    cfg = json.loads((run / "config.json").read_text())
    assert cfg["status"] == "done" and cfg["gplvm"]["seed"] == 3 and cfg["gplvm"]["latent_dim"] == 3
    assert set(cfg["data_hashes"]) == {"07.asf", "07_04.amc", "07_12.amc"}
    assert cfg["provenance"]["versions"]["torch"].startswith("2.13.0")
    assert cfg["data"]["frames"] == 225 + 122
    rows = list(csv.DictReader((run / "fit_log.csv").open()))
    assert rows[-1]["stage"] == "full" and float(rows[-1]["objective"]) < float(rows[0]["objective"])
    assert cfg["result"]["objective"] == pytest.approx(float(rows[-1]["objective"]), rel=1e-6)
    assert len(cfg["result"]["lengthscale_spread"]) == 3 and cfg["result"]["collapsed_dims"] == []
    img = Image.open(run / "manifold.png")
    assert img.size[0] > 600 and img.size[1] > 500
    m = load_manifold(run / "manifold.npz")
    assert m.X.shape == (347, 3) and m.frames.names == ("07_04", "07_12")
    assert torch.isfinite(m.decoder.decode_variance(torch.as_tensor(m.X))).all()


def test_fit_is_reproducible_and_refuses_to_overwrite(slice_dir: Path, tmp_path: Path) -> None:
    a, b = tmp_path / "a", tmp_path / "b"
    assert fit(str(slice_dir), "-o", str(a), "--iters", "4").returncode == 0
    assert fit(str(slice_dir), "-o", str(b), "--iters", "4").returncode == 0
    assert (load_manifold(a / "manifold.npz").X == load_manifold(b / "manifold.npz").X).all()
    again = fit(str(slice_dir), "-o", str(a), "--iters", "4")
    assert again.returncode == 2 and "--force" in again.stderr and "Traceback" not in again.stderr
    assert fit(str(slice_dir), "-o", str(a), "--iters", "2", "--force").returncode == 0


def test_fit_bad_options(slice_dir: Path, tmp_path: Path) -> None:
    r = fit(str(slice_dir), "-o", str(tmp_path / "r"), "--latent-dim", "0")
    assert r.returncode == 2 and "latent-dim" in r.stderr
    r = fit(str(slice_dir), "-o", str(tmp_path / "r"), "--inducing", "100000")
    assert r.returncode == 2 and "inducing" in r.stderr
    if not torch.cuda.is_available():
        r = fit(str(slice_dir), "-o", str(tmp_path / "r"), "--device", "cuda")
        assert r.returncode == 2 and "CUDA" in r.stderr
    r = fit(str(slice_dir), "-o", str(tmp_path / "r"), "--acceleration", "-1")
    assert r.returncode == 2 and "--acceleration must be >= 0" in r.stderr and "Traceback" not in r.stderr
    r = fit(str(slice_dir), "-o", str(tmp_path / "r"), "--dims", "0", "5")
    assert r.returncode == 2 and "dims" in r.stderr
    r = fit(str(slice_dir), "-o", str(tmp_path / "r"), "--exclude", "07_99")
    assert r.returncode == 2 and "no trial 07_99" in r.stderr and "Traceback" not in r.stderr
    r = fit(str(slice_dir), "-o", str(tmp_path / "r"), "--exclude", "07_04", "--exclude", "07_12")
    assert r.returncode == 2 and "leaves no trial" in r.stderr
    assert not (tmp_path / "r" / "manifold.npz").exists()


def test_fit_leaves_out_excluded_trials(slice_dir: Path, tmp_path: Path) -> None:
    run = tmp_path / "run"
    r = fit(str(slice_dir), "-o", str(run), "--iters", "2", "--exclude", "07_12")
    assert r.returncode == 0, r.stderr
    m = load_manifold(run / "manifold.npz")
    assert m.frames.names == ("07_04",) and m.X.shape == (225, 3)
    cfg = json.loads((run / "config.json").read_text())
    assert cfg["options"]["exclude"] == ["07_12"] and set(cfg["data_hashes"]) == {"07.asf", "07_04.amc"}


def test_fit_records_the_acceleration_prior(slice_dir: Path, tmp_path: Path) -> None:
    run = tmp_path / "run"
    r = fit(str(slice_dir), "-o", str(run), "--iters", "2", "--acceleration", "50")
    assert r.returncode == 0, r.stderr
    assert json.loads((run / "config.json").read_text())["gplvm"]["temporal_acceleration"] == 50.0
    assert load_manifold(run / "manifold.npz").model.config.temporal_acceleration == 50.0


def test_large_data_gets_a_sparse_model_unless_told(
    slice_dir: Path, tmp_path: Path, caplog: pytest.LogCaptureFixture
) -> None:
    """Above FitOptions.sparse_above frames (the command line: 4,000) the fit is sparse and says so;
    ``--inducing 0`` keeps the exact model, a given M is kept."""
    from motionmanifold.manifold.gplvm import GPLVMConfig
    from motionmanifold.manifold.run import FitOptions, fit_run

    cfg = GPLVMConfig(max_iters=2, warm_start_iters=2)
    with caplog.at_level("WARNING"):
        m = fit_run(
            FitOptions(out=tmp_path / "auto", data=slice_dir, gplvm=cfg, sparse_above=300, sparse_inducing=40)
        )
    assert m.model.decoder.is_sparse and m.model.decoder.Z.shape[0] <= 40
    assert json.loads((tmp_path / "auto" / "config.json").read_text())["gplvm"]["inducing"] == 40
    assert "347 frames (more than 300): a sparse GPLVM with 40 inducing points" in caplog.text
    exact = fit_run(FitOptions(out=tmp_path / "exact", data=slice_dir, gplvm=cfg, sparse_above=400))
    assert not exact.model.decoder.is_sparse
    # the command line: below 4,000 frames exact; --inducing 0 is the exact model, a negative M refused
    r = fit(str(slice_dir), "-o", str(tmp_path / "cli"), "--iters", "2", "--inducing", "0")
    assert r.returncode == 0, r.stderr
    assert json.loads((tmp_path / "cli" / "config.json").read_text())["gplvm"]["inducing"] is None
    r = fit(str(slice_dir), "-o", str(tmp_path / "neg"), "--inducing", "-3")
    assert r.returncode == 2 and "--inducing must be >= 0" in r.stderr
