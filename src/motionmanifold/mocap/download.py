"""Fetch CMU Graphics Lab mocap trials (ASF skeleton + AMC motions) into a local cache.

Files land in ``<cache>/cmu/<SUBJECT>/`` as ``<SUBJECT>.asf`` and ``<SUBJECT>_<TRIAL>.amc``, where the
cache is :func:`default_cache_dir` unless :class:`DownloadConfig` names another. Only the standard
library is used for HTTP. Every failure the user can cause or fix (offline, unknown subject or trial,
a captive-portal page instead of mocap data) is a :class:`~motionmanifold.errors.DownloadError` with a
one-line message.
"""

from __future__ import annotations

import http.client
import os
import re
import urllib.error
import urllib.request
from collections.abc import Callable, Sequence
from dataclasses import dataclass
from pathlib import Path

from motionmanifold.errors import DownloadError
from motionmanifold.fileio import atomic_write_bytes

__all__ = [
    "CMU_BASE_URL",
    "DownloadConfig",
    "default_cache_dir",
    "download_cmu",
    "normalize_subject",
    "normalize_trial",
]

CMU_BASE_URL = "http://mocap.cs.cmu.edu/subjects"

_MAX_NUMBER = 999
_USER_AGENT = "motionmanifold/0.1 (+https://mocap.cs.cmu.edu)"
_NUMBER_RE = re.compile(r"[0-9]+")
_TRIAL_RE = re.compile(r"(?:(?P<subject>[0-9]+)_)?(?P<trial>[0-9]+)")
_FRAME_LINE_RE = re.compile(r"[0-9]+")


def default_cache_dir() -> Path:
    """The cache root: ``$MOTIONMANIFOLD_CACHE`` if set, else ``$XDG_CACHE_HOME/motionmanifold``, else
    ``~/.cache/motionmanifold``. CMU data goes under ``<cache>/cmu/<SUBJECT>/``."""
    explicit = os.environ.get("MOTIONMANIFOLD_CACHE")
    if explicit:
        return Path(explicit).expanduser()
    xdg = os.environ.get("XDG_CACHE_HOME")
    if xdg:
        return Path(xdg).expanduser() / "motionmanifold"
    return Path.home() / ".cache" / "motionmanifold"


@dataclass(frozen=True)
class DownloadConfig:
    """Where and how to download. ``cache_dir=None`` means :func:`default_cache_dir` at call time;
    ``force`` re-downloads files that are already cached."""

    cache_dir: Path | None = None
    base_url: str = CMU_BASE_URL
    timeout_s: float = 30.0
    force: bool = False

    def __post_init__(self) -> None:
        if not self.timeout_s > 0:
            raise DownloadError(f"timeout must be positive, got {self.timeout_s!r}")


def _one_line(text: object) -> str:
    return " ".join(str(text).split())


def _parse_number(text: str, what: str, original: str) -> int:
    if not _NUMBER_RE.fullmatch(text):
        raise DownloadError(f"bad CMU {what} {original!r}: expected a number such as '07'")
    value = int(text)
    if not 1 <= value <= _MAX_NUMBER:
        raise DownloadError(f"bad CMU {what} {original!r}: must be between 1 and {_MAX_NUMBER}")
    return value


def normalize_subject(s: str) -> str:
    """``"7"`` or ``"07"`` -> ``"07"``; raises DownloadError for anything that is not a number 1..999."""
    if not isinstance(s, str):
        raise DownloadError(f"bad CMU subject {s!r}: expected a string such as '07'")
    return f"{_parse_number(s.strip(), 'subject', s):02d}"


def normalize_trial(subject: str, t: str) -> str:
    """``"1"``, ``"01"`` or ``"07_01"`` (for subject 07) -> ``"01"``.

    Raises DownloadError for a non-number, a number outside 1..999, or a ``SS_TT`` name whose subject
    part is not ``subject``.
    """
    subj = normalize_subject(subject)
    if not isinstance(t, str):
        raise DownloadError(f"bad CMU trial {t!r}: expected a string such as '01' or '{subj}_01'")
    m = _TRIAL_RE.fullmatch(t.strip())
    if m is None:
        raise DownloadError(f"bad CMU trial {t!r}: expected a number such as '01' or '{subj}_01'")
    named_subject = m.group("subject")
    if named_subject is not None:
        other = f"{_parse_number(named_subject, 'trial', t):02d}"
        if other != subj:
            raise DownloadError(f"bad CMU trial {t!r}: it names subject {other}, not subject {subj}")
    return f"{_parse_number(m.group('trial'), 'trial', t):02d}"


def _fetch(url: str, timeout_s: float) -> bytes | None:
    """The body at ``url``; None on HTTP 404; DownloadError for every other failure."""
    request = urllib.request.Request(url, headers={"User-Agent": _USER_AGENT})
    try:
        with urllib.request.urlopen(request, timeout=timeout_s) as response:
            data: bytes = response.read()
            return data
    except urllib.error.HTTPError as err:
        code, reason = err.code, _one_line(err.reason)
        err.close()
        if code == 404:
            return None
        raise DownloadError(f"HTTP {code} {reason} from {url}") from None
    except urllib.error.URLError as err:
        raise DownloadError(f"cannot reach {url}: {_one_line(err.reason)} (are you offline?)") from None
    except TimeoutError:
        raise DownloadError(
            f"cannot reach {url}: timed out after {timeout_s:g} s (are you offline?)"
        ) from None
    except (OSError, http.client.HTTPException) as err:
        reason = _one_line(err) or type(err).__name__
        raise DownloadError(f"cannot reach {url}: {reason} (are you offline?)") from None


def _lines(data: bytes) -> list[str]:
    return [line.strip() for line in data.decode("latin-1").splitlines() if line.strip()]


def _looks_binary_or_html(data: bytes) -> bool:
    head = data.lstrip()[:512].lower()
    return b"\x00" in data or head.startswith(b"<")


def _is_asf(data: bytes) -> bool:
    if _looks_binary_or_html(data):
        return False
    return any(line.lower().startswith(":bonedata") for line in _lines(data))


def _is_amc(data: bytes) -> bool:
    if _looks_binary_or_html(data):
        return False
    lines = _lines(data)
    if not lines:
        return False
    if any(line.upper().startswith(":FULLY-SPECIFIED") for line in lines):
        return True
    return lines[0][0] in "#:" and any(_FRAME_LINE_RE.fullmatch(line) for line in lines)


def _format_size(n: int) -> str:
    if n < 1000:
        return f"{n} B"
    if n < 1_000_000:
        return f"{n / 1000:.0f} kB"
    return f"{n / 1_000_000:.1f} MB"


def _is_cached(path: Path) -> bool:
    try:
        return path.is_file() and path.stat().st_size > 0
    except OSError:
        return False


def _store(path: Path, data: bytes) -> None:
    try:
        atomic_write_bytes(path, data)
    except OSError as err:
        raise DownloadError(f"cannot write {path}: {_one_line(err.strerror or err)}") from None


def download_cmu(
    subject: str,
    trials: Sequence[str] = (),
    config: DownloadConfig = DownloadConfig(),
    progress: Callable[[str], None] | None = None,
) -> Path:
    """Download subject ``subject``'s ASF skeleton and AMC trials; return ``<cache>/cmu/<SUBJECT>/``.

    ``trials`` lists trial numbers (``"1"``, ``"01"`` or ``"07_01"``). With no trials given, trials
    are discovered by fetching ``_01``, ``_02``, ... until the first HTTP 404, so a subject whose
    numbering has a gap gets only the trials before the gap (name the others explicitly). Files that
    are already cached and non-empty are not fetched again unless ``config.force``. Each file is
    checked (an ASF needs a ``:bonedata`` section, an AMC a ``:FULLY-SPECIFIED`` or comment/keyword
    header and numbered frames) before it is written atomically, so an HTML page or other garbage
    never reaches the cache. ``progress`` gets one short message per file, e.g. ``"07_01.amc: 243 kB"``.

    Raises DownloadError when offline, for an unknown subject, for a requested trial that does not
    exist, for a response that is not mocap data, and when the cache cannot be written.
    """
    subj = normalize_subject(subject)
    if isinstance(trials, str):  # a lone "01" is a Sequence[str] too; don't split it into characters
        trials = (trials,)
    wanted = list(dict.fromkeys(normalize_trial(subj, t) for t in trials))

    root = config.cache_dir.expanduser() if config.cache_dir is not None else default_cache_dir()
    folder = root / "cmu" / subj
    try:
        folder.mkdir(parents=True, exist_ok=True)
    except OSError as err:
        raise DownloadError(
            f"cannot create cache folder {folder}: {_one_line(err.strerror or err)}"
        ) from None
    base = config.base_url.rstrip("/")

    def report(message: str) -> None:
        if progress is not None:
            progress(message)

    def get(name: str, check: Callable[[bytes], bool], kind: str) -> bool:
        """Fetch ``name`` into the folder unless cached; False if the server says 404."""
        path = folder / name
        if not config.force and _is_cached(path):
            report(f"{name}: cached")
            return True
        url = f"{base}/{subj}/{name}"
        data = _fetch(url, config.timeout_s)
        if data is None:
            return False
        if not check(data):
            raise DownloadError(f"{url} did not return {kind} (an HTML or error page?); nothing was saved")
        _store(path, data)
        report(f"{name}: {_format_size(len(data))}")
        return True

    asf = f"{subj}.asf"
    if not get(asf, _is_asf, "an ASF skeleton"):
        raise DownloadError(f"CMU subject {subj} not found: {base}/{subj}/{asf} returned 404")

    if wanted:
        for trial in wanted:
            amc = f"{subj}_{trial}.amc"
            if not get(amc, _is_amc, "an AMC motion"):
                raise DownloadError(
                    f"CMU subject {subj} has no trial {trial}: {base}/{subj}/{amc} returned 404"
                )
    else:
        found = 0
        for number in range(1, _MAX_NUMBER + 1):
            if not get(f"{subj}_{number:02d}.amc", _is_amc, "an AMC motion"):
                break
            found += 1
        if found == 0:
            raise DownloadError(f"CMU subject {subj} has no trials: {base}/{subj}/{subj}_01.amc returned 404")
    return folder
