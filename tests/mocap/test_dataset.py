from __future__ import annotations

import shutil
from pathlib import Path

import pytest

from motionmanifold.errors import DatasetError
from motionmanifold.mocap.dataset import DATA_ENV, MocapDataset, load_dataset, resolve_data_dir


def test_real_dataset_is_the_12_trials_in_speed_order(dataset: MocapDataset) -> None:
    assert len(dataset) == 12
    assert sorted(dataset.names) == [f"07_{k:02d}" for k in range(1, 13)]
    assert sum(m.n_frames for m in dataset) == 4350
    assert all(m.fps == 120.0 for m in dataset)
    speeds = [m.mean_forward_speed() for m in dataset]
    assert speeds == sorted(speeds)
    assert (
        dataset.names[0] in ("07_04", "07_05") and dataset.names[-1] == "07_12"
    )  # the slow walks, the brisk
    assert 0.85 < speeds[0] < 1.0 and 1.85 < speeds[-1] < 2.0
    assert len(dataset.hashes) == 13 and all(len(h) == 64 for h in dataset.hashes.values())


def test_resampled_dataset(dataset60: MocapDataset) -> None:
    # every other frame from the first: ceil(N / 2) per trial
    assert sum(m.n_frames for m in dataset60) == 2179
    assert all(m.fps == 60.0 for m in dataset60)


def test_lookup_by_name(dataset: MocapDataset) -> None:
    assert dataset["07_03"].n_frames == 415
    with pytest.raises(DatasetError, match="no trial '07_99'"):
        dataset["07_99"]


def test_data_dir_from_environment(monkeypatch: pytest.MonkeyPatch, data_dir: Path, tmp_path: Path) -> None:
    monkeypatch.setenv(DATA_ENV, str(data_dir))
    assert resolve_data_dir(None) == data_dir
    assert resolve_data_dir(tmp_path) == tmp_path  # an explicit folder wins
    monkeypatch.delenv(DATA_ENV)
    with pytest.raises(DatasetError, match=DATA_ENV):
        resolve_data_dir(None)


def test_folder_problems(tmp_path: Path, data_dir: Path) -> None:
    with pytest.raises(DatasetError, match="does not exist"):
        load_dataset(tmp_path / "nope")
    with pytest.raises(DatasetError, match=r"no \.amc or \.bvh"):
        load_dataset(tmp_path)
    shutil.copy(data_dir / "07_01.amc", tmp_path / "07_01.amc")
    with pytest.raises(DatasetError, match=r"no \.asf"):
        load_dataset(tmp_path)


def test_mixed_amc_and_bvh_folder(tmp_path: Path, data_dir: Path, dataset: MocapDataset) -> None:
    from motionmanifold.mocap.bvh import write_bvh

    for f in ("07.asf", "07_01.amc"):
        shutil.copy(data_dir / f, tmp_path / f)
    write_bvh(dataset["07_12"], tmp_path / "brisk.bvh")
    ds = load_dataset(tmp_path)
    assert ds.names == ("07_01", "brisk")  # ordered by speed
    write_bvh(dataset["07_01"], tmp_path / "07_01.bvh")
    with pytest.raises(DatasetError, match="appear twice"):
        load_dataset(tmp_path)
