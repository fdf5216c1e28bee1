"""Tests of the CMU downloader against a real local HTTP server (no internet)."""

from __future__ import annotations

from pathlib import Path
from typing import TYPE_CHECKING, Any

import pytest
from hypothesis import given
from hypothesis import strategies as st

from motionmanifold.errors import DownloadError, MotionManifoldError
from motionmanifold.mocap.download import (
    CMU_BASE_URL,
    DownloadConfig,
    default_cache_dir,
    download_cmu,
    normalize_subject,
    normalize_trial,
)

if TYPE_CHECKING:
    from conftest import Server

# Small synthetic files in the CMU formats (made up here, not copied from the CMU data).
ASF_TEXT = """# synthetic test skeleton
:version 1.10
:name test
:units
  mass 1.0
  length 0.45
  angle deg
:root
  order TX TY TZ RX RY RZ
  axis XYZ
  position 0 0 0
  orientation 0 0 0
:bonedata
  begin
     id 1
     name lhipjoint
     direction 0.6 -0.7 0.3
     length 2.4
     axis 0 0 0  XYZ
  end
:hierarchy
  begin
    root lhipjoint
  end
"""


def amc_text(n_frames: int, offset: float = 0.0) -> str:
    lines = ["#!OML:ASF synthetic.asf", ":FULLY-SPECIFIED", ":DEGREES"]
    for i in range(1, n_frames + 1):
        lines += [str(i), f"root {offset + i:.2f} 17.0 -3.5 -1.0 2.0 3.0", "lhipjoint 0 0 0"]
    return "\n".join(lines) + "\n"


HTML_PAGE = "<!DOCTYPE html>\n<html><head><title>Sign in to Wi-Fi</title></head><body>Accept</body></html>\n"


@pytest.fixture
def server(http_server: Server) -> Server:
    http_server.write("07/07.asf", ASF_TEXT)
    http_server.write("07/07_01.amc", amc_text(3))
    http_server.write("07/07_02.amc", amc_text(2, offset=10.0))
    return http_server


@pytest.fixture
def cache(tmp_path: Path) -> Path:
    return tmp_path / "cache"


def config_for(server: Server, cache: Path, **kw: Any) -> DownloadConfig:
    return DownloadConfig(cache_dir=cache, base_url=server.base_url, timeout_s=5.0, **kw)


def amc_names(folder: Path) -> list[str]:
    return sorted(p.name for p in folder.glob("*.amc"))


def test_explicit_trials_download(server: Server, cache: Path) -> None:
    messages: list[str] = []
    folder = download_cmu("7", ["1"], config_for(server, cache), progress=messages.append)
    assert folder == cache / "cmu" / "07"
    assert (folder / "07.asf").read_text(encoding="utf-8") == ASF_TEXT
    assert (folder / "07_01.amc").read_text(encoding="utf-8") == amc_text(3)
    assert amc_names(folder) == ["07_01.amc"]
    assert sorted(server.requests) == ["/07/07.asf", "/07/07_01.amc"]
    assert len(messages) == 2
    assert messages[1].startswith("07_01.amc: ")
    assert list(folder.glob(".*")) == []  # no temp files left beside the data


def test_trial_given_as_a_single_string(server: Server, cache: Path) -> None:
    folder = download_cmu("07", "07_02", config_for(server, cache))
    assert amc_names(folder) == ["07_02.amc"]


def test_discovery_stops_at_first_404(server: Server, cache: Path) -> None:
    folder = download_cmu("07", config=config_for(server, cache))
    assert amc_names(folder) == ["07_01.amc", "07_02.amc"]
    amc_requests = [p for p in server.requests if p.endswith(".amc")]
    assert amc_requests == ["/07/07_01.amc", "/07/07_02.amc", "/07/07_03.amc"]


def test_discovery_ignores_trials_after_a_gap(server: Server, cache: Path) -> None:
    server.write("07/07_04.amc", amc_text(1))
    folder = download_cmu("07", config=config_for(server, cache))
    assert amc_names(folder) == ["07_01.amc", "07_02.amc"]


def test_rerun_skips_cached_files(server: Server, cache: Path) -> None:
    cfg = config_for(server, cache)
    folder = download_cmu("07", ["01", "02"], cfg)
    server.requests.clear()
    server.write("07/07_01.amc", amc_text(5))  # the server's copy changes; the cached one must not
    messages: list[str] = []
    assert download_cmu("07", ["01", "02"], cfg, progress=messages.append) == folder
    assert server.requests == []
    assert (folder / "07_01.amc").read_text(encoding="utf-8") == amc_text(3)
    assert messages == ["07.asf: cached", "07_01.amc: cached", "07_02.amc: cached"]

    download_cmu("07", config=cfg)  # discovery only needs to ask for the next trial
    assert server.requests == ["/07/07_03.amc"]


def test_empty_cached_file_is_fetched_again(server: Server, cache: Path) -> None:
    folder = cache / "cmu" / "07"
    folder.mkdir(parents=True)
    (folder / "07_01.amc").write_bytes(b"")
    download_cmu("07", ["01"], config_for(server, cache))
    assert (folder / "07_01.amc").read_text(encoding="utf-8") == amc_text(3)


def test_force_redownloads(server: Server, cache: Path) -> None:
    folder = download_cmu("07", ["01"], config_for(server, cache))
    server.requests.clear()
    server.write("07/07_01.amc", amc_text(5))
    download_cmu("07", ["01"], config_for(server, cache, force=True))
    assert sorted(server.requests) == ["/07/07.asf", "/07/07_01.amc"]
    assert (folder / "07_01.amc").read_text(encoding="utf-8") == amc_text(5)


def test_missing_requested_trial_raises(server: Server, cache: Path) -> None:
    with pytest.raises(DownloadError) as info:
        download_cmu("07", ["01", "05"], config_for(server, cache))
    message = str(info.value)
    assert "trial 05" in message and "subject 07" in message
    assert "07_05.amc" in message
    assert not (cache / "cmu" / "07" / "07_05.amc").exists()


def test_unknown_subject_raises(server: Server, cache: Path) -> None:
    with pytest.raises(DownloadError, match="subject 42"):
        download_cmu("42", config=config_for(server, cache))


def test_server_error_raises(server: Server, cache: Path) -> None:
    server.statuses["/07/07_02.amc"] = 503
    with pytest.raises(DownloadError) as info:
        download_cmu("07", config=config_for(server, cache))  # not a 404, so discovery must not stop
    assert "HTTP 503" in str(info.value) and "07_02.amc" in str(info.value)
    assert amc_names(cache / "cmu" / "07") == ["07_01.amc"]


def test_redirect_to_directory_listing_is_refused(server: Server, cache: Path) -> None:
    # A folder where a file should be makes SimpleHTTPRequestHandler answer 301 -> listing; a
    # directory listing is HTML, so it must be refused like any other non-mocap page.
    (server.root / "07" / "07_03.amc").mkdir()
    with pytest.raises(DownloadError, match=r"07_03\.amc"):
        download_cmu("07", ["03"], config_for(server, cache))
    assert not (cache / "cmu" / "07" / "07_03.amc").exists()


@pytest.mark.parametrize(
    "body",
    [HTML_PAGE, "   \n<html><body>portal</body></html>", "\x00\x01\x02garbage", "hello world\n", ""],
    ids=["html", "html-indented", "binary", "text", "empty"],
)
def test_bad_amc_is_refused_and_not_written(server: Server, cache: Path, body: str) -> None:
    server.write("07/07_01.amc", body)
    with pytest.raises(DownloadError) as info:
        download_cmu("07", ["01"], config_for(server, cache))
    assert f"{server.base_url}/07/07_01.amc" in str(info.value)
    folder = cache / "cmu" / "07"
    assert not (folder / "07_01.amc").exists()
    assert sorted(p.name for p in folder.iterdir()) == ["07.asf"]  # no temp file either


def test_html_asf_is_refused_and_not_written(server: Server, cache: Path) -> None:
    server.write("08/08.asf", HTML_PAGE)
    server.write("08/08_01.amc", amc_text(2))
    with pytest.raises(DownloadError, match=r"08\.asf"):
        download_cmu("08", ["01"], config_for(server, cache))
    assert list((cache / "cmu" / "08").iterdir()) == []


def test_amc_without_fully_specified_but_with_header_and_frames_is_accepted(
    server: Server, cache: Path
) -> None:
    server.write("07/07_01.amc", "#!OML:ASF x.asf\n:DEGREES\n1\nroot 0 0 0 0 0 0\n")
    folder = download_cmu("07", ["01"], config_for(server, cache))
    assert (folder / "07_01.amc").exists()


def test_offline_gives_one_line_error(cache: Path) -> None:
    cfg = DownloadConfig(cache_dir=cache, base_url="http://127.0.0.1:1", timeout_s=5.0)
    with pytest.raises(DownloadError) as info:
        download_cmu("07", ["01"], cfg)
    message = str(info.value)
    assert "\n" not in message
    assert "offline" in message
    assert "cannot reach http://127.0.0.1:1/07/07.asf" in message
    assert isinstance(info.value, MotionManifoldError)


@pytest.mark.parametrize("text", ["7", "07", "007", " 7 "])
def test_normalize_subject_accepts(text: str) -> None:
    assert normalize_subject(text) == "07"


@pytest.mark.parametrize("text", ["", "x7", "7a", "0", "00", "1000", "-7", "+7", "7.0", "07_01", "٧"])
def test_normalize_subject_rejects(text: str) -> None:
    with pytest.raises(DownloadError) as info:
        normalize_subject(text)
    assert repr(text) in str(info.value)
    assert "\n" not in str(info.value)


@pytest.mark.parametrize("text", ["1", "01", "001", "07_01", "7_1", " 01 "])
def test_normalize_trial_accepts(text: str) -> None:
    assert normalize_trial("07", text) == "01"


@pytest.mark.parametrize("text", ["", "a", "0", "1000", "08_01", "07_", "_01", "07_01_02", "07-01"])
def test_normalize_trial_rejects(text: str) -> None:
    with pytest.raises(DownloadError) as info:
        normalize_trial("07", text)
    assert repr(text) in str(info.value)


def test_normalize_trial_names_the_other_subject() -> None:
    with pytest.raises(DownloadError, match="names subject 08, not subject 07"):
        normalize_trial("7", "08_01")


@given(st.integers(1, 999), st.integers(1, 999))
def test_normalize_roundtrip(subject: int, trial: int) -> None:
    s = normalize_subject(str(subject))
    assert s == f"{subject:02d}" and int(s) == subject
    assert normalize_trial(str(subject), f"{subject}_{trial}") == f"{trial:02d}"
    assert normalize_trial(s, str(trial)) == f"{trial:02d}"


@given(st.integers().filter(lambda n: not 1 <= n <= 999))
def test_normalize_rejects_out_of_range(n: int) -> None:
    with pytest.raises(DownloadError):
        normalize_subject(str(n))
    with pytest.raises(DownloadError):
        normalize_trial("07", str(n))


def test_default_cache_dir_honours_motionmanifold_cache(
    monkeypatch: pytest.MonkeyPatch, tmp_path: Path
) -> None:
    monkeypatch.setenv("MOTIONMANIFOLD_CACHE", str(tmp_path / "mm"))
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "xdg"))
    assert default_cache_dir() == tmp_path / "mm"


def test_default_cache_dir_falls_back_to_xdg_then_home(
    monkeypatch: pytest.MonkeyPatch, tmp_path: Path
) -> None:
    monkeypatch.delenv("MOTIONMANIFOLD_CACHE", raising=False)
    monkeypatch.setenv("XDG_CACHE_HOME", str(tmp_path / "xdg"))
    assert default_cache_dir() == tmp_path / "xdg" / "motionmanifold"
    monkeypatch.delenv("XDG_CACHE_HOME")
    monkeypatch.setenv("HOME", str(tmp_path / "home"))
    assert default_cache_dir() == tmp_path / "home" / ".cache" / "motionmanifold"


def test_download_uses_env_cache_by_default(
    server: Server, monkeypatch: pytest.MonkeyPatch, tmp_path: Path
) -> None:
    monkeypatch.setenv("MOTIONMANIFOLD_CACHE", str(tmp_path / "envcache"))
    folder = download_cmu("07", ["02"], DownloadConfig(base_url=server.base_url + "/"))
    assert folder == tmp_path / "envcache" / "cmu" / "07"
    assert (folder / "07_02.amc").read_text(encoding="utf-8") == amc_text(2, offset=10.0)


def test_config_defaults_and_validation() -> None:
    cfg = DownloadConfig()
    assert cfg.base_url == CMU_BASE_URL == "http://mocap.cs.cmu.edu/subjects"
    assert cfg.cache_dir is None and cfg.force is False and cfg.timeout_s == 30.0
    with pytest.raises(DownloadError, match="timeout"):
        DownloadConfig(timeout_s=0)
