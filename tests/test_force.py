"""``--force`` replaces only what a run wrote, and the JSON a run writes is strict JSON."""

from __future__ import annotations

import json
import math
import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from motionmanifold.dynamics.config import NetworkConfig, TrainConfig
from motionmanifold.dynamics.run import TRAIN_FILES, TrainOptions, dynamics_dir, train_run
from motionmanifold.errors import MotionManifoldError
from motionmanifold.evaluation.reproduce import PLAN, prepare_folder, written_files
from motionmanifold.fileio import atomic_write_json
from motionmanifold.manifold.io import Manifold, save_manifold


def _strict(text: str) -> object:
    def refuse(name: str) -> object:
        raise ValueError(f"not JSON: {name}")

    return json.loads(text, parse_constant=refuse)


def test_json_holds_null_where_a_value_is_missing(tmp_path: Path) -> None:
    path = tmp_path / "results.json"
    payload = {
        "npss": float("nan"),
        "area": float("inf"),
        "ok": 0.5,
        "n": 3,
        "nested": {"curve": [1.0, float("nan"), -float("inf")], "pair": (np.float32("nan"), np.float64(2.0))},
        "flag": True,
        "name": "full",
        "none": None,
    }
    atomic_write_json(path, payload)
    assert _strict(path.read_text()) == {
        "npss": None,
        "area": None,
        "ok": 0.5,
        "n": 3,
        "nested": {"curve": [1.0, None, None], "pair": [None, 2.0]},
        "flag": True,
        "name": "full",
        "none": None,
    }
    # the caller's payload is left as it was
    assert math.isnan(payload["npss"])  # type: ignore[arg-type]


def _user_files(folder: Path) -> dict[str, bytes]:
    return {p.relative_to(folder).as_posix(): p.read_bytes() for p in folder.rglob("*") if p.is_file()}


def _reproduce_cli(*args: str) -> subprocess.CompletedProcess[str]:
    return subprocess.run(
        [sys.executable, "-m", "motionmanifold", "reproduce", *args],
        capture_output=True,
        text=True,
        env={k: v for k, v in os.environ.items() if k != "MOTIONMANIFOLD_DATA"},
        timeout=120,
    )


def test_reproduce_refuses_a_folder_that_is_not_a_reproduction(data_dir: Path, tmp_path: Path) -> None:
    mine = tmp_path / "mine"
    (mine / "thesis").mkdir(parents=True)
    (mine / "config.json").write_text('{"my": "settings"}')  # a name a reproduction also writes
    (mine / "report.md").write_text("my own report")  # looks finished: --force used to rmtree it
    (mine / "thesis" / "chapter1.tex").write_text("\\section{Walking}")
    before = _user_files(mine)
    for force in ((), ("--force",)):
        r = _reproduce_cli(str(data_dir), "-o", str(mine), *force)
        assert r.returncode == 2, r.stderr
        assert len(r.stderr.strip().splitlines()) == 1 and "Traceback" not in r.stderr
        assert "no reproduction" in r.stderr and PLAN in r.stderr
        assert _user_files(mine) == before


def _fake_reproduction(out: Path, finished: bool) -> None:
    for name in written_files():
        if name == "report.md" and not finished:
            continue
        p = out / name
        p.parent.mkdir(parents=True, exist_ok=True)
        p.write_text(json.dumps({"plan": {"profile": "quick"}}) if name == PLAN else "made by a run")
    # what an atomic write killed halfway leaves beside its file
    (out / ".results.json.k2j4h1xq.json").write_text("half")
    (out / "figures" / ".fig3_stabilization.png.abcd1234.png").write_text("half")


def test_reproduce_force_deletes_only_what_a_reproduction_wrote(tmp_path: Path) -> None:
    out = tmp_path / "report"
    _fake_reproduction(out, finished=True)
    (out / "notes.txt").write_text("the user's")
    (out / "figures" / "my_sketch.png").write_bytes(b"png")
    (out / "dynamics-full" / "notes.txt").write_text("the user's too")
    (out / "dynamics-other").mkdir()
    (out / "dynamics-other" / "model.pt").write_bytes(b"not a variant this reproduction trains")
    (out / "checkpoint.pt").write_bytes(b"a name of a training file, but not where a training writes it")
    user = {k: v for k, v in _user_files(out).items() if k not in written_files() and "/." not in f"/{k}"}
    assert len(user) == 5

    with pytest.raises(MotionManifoldError, match="finished report; pass --force"):
        prepare_folder(out, force=False)
    assert all((out / n).is_file() for n in written_files())  # refused: nothing deleted

    prepare_folder(out, force=True)
    assert _user_files(out) == user  # the reproduction's files and leftovers gone, the user's kept
    assert not (out / "dynamics-no-gplvm").exists()  # a folder that held only a run's files goes
    assert (out / "figures").is_dir() and (out / "dynamics-full").is_dir()  # these hold the user's


def test_an_interrupted_reproduction_continues_and_an_empty_folder_is_used(tmp_path: Path) -> None:
    out = tmp_path / "report"
    _fake_reproduction(out, finished=False)
    before = _user_files(out)
    prepare_folder(out, force=False)  # continues: every stage done so far is kept
    assert _user_files(out) == before
    empty = tmp_path / "empty"
    empty.mkdir()
    prepare_folder(empty, force=True)
    prepare_folder(tmp_path / "new" / "report", force=False)
    assert (tmp_path / "new" / "report").is_dir()
    (tmp_path / "file").write_text("x")
    with pytest.raises(MotionManifoldError, match="is a file"):
        prepare_folder(tmp_path / "file", force=True)


def test_train_force_keeps_the_users_files(manifold: Manifold, tmp_path: Path) -> None:
    run = tmp_path / "run"
    run.mkdir()
    save_manifold(manifold, run / "manifold.npz")
    opts = TrainOptions(
        run=run,
        network=NetworkConfig(hidden=16, embed=16, mlp_hidden=16, n_control=4),
        train=TrainConfig(epochs=1, window=8, batch_size=16),
    )
    out = train_run(opts)
    assert out == dynamics_dir(run, "full")
    (out / "notes.txt").write_text("why I trained this")
    (out / "old").mkdir()
    (out / "old" / "model.pt").write_bytes(b"an earlier model the user kept")
    (out / ".losses.csv.zz9x8y7w.csv").write_text("half")  # an interrupted write's leftover
    for name in TRAIN_FILES:  # mark the first training's files, to see them replaced
        os.utime(out / name, ns=(0, 0))
    train_run(TrainOptions(run=run, network=opts.network, train=opts.train, force=True))
    assert (out / "notes.txt").read_text() == "why I trained this"
    assert (out / "old" / "model.pt").read_bytes() == b"an earlier model the user kept"
    assert not (out / ".losses.csv.zz9x8y7w.csv").exists()
    assert all((out / name).stat().st_mtime_ns > 0 for name in TRAIN_FILES)  # all written again
    assert json.loads((out / "config.json").read_text())["status"] == "done"
