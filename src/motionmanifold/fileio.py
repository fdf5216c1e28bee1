"""Atomic file writes: a temp file in the destination folder, then an atomic rename, so an
interrupted write never leaves a half-written file under the final name."""

from __future__ import annotations

import contextlib
import csv
import glob
import io
import json
import math
import os
import tempfile
from collections.abc import Iterable, Iterator, Sequence
from pathlib import Path
from typing import IO

import numpy as np


@contextlib.contextmanager
def atomic_path(path: str | Path, suffix: str | None = None) -> Iterator[Path]:
    """Yield a temporary path beside ``path``; on success rename it onto ``path``.

    ``suffix`` defaults to the destination's own suffix, for writers that check the extension.
    """
    dest = Path(path)
    if not dest.parent.exists():
        raise FileNotFoundError(f"directory does not exist: {dest.parent}")
    fd, tmp_name = tempfile.mkstemp(
        prefix=f".{dest.name}.", suffix=suffix if suffix is not None else dest.suffix, dir=dest.parent
    )
    os.close(fd)
    tmp = Path(tmp_name)
    # mkstemp makes the file private (0600); give it the permissions a plain open() would
    umask = os.umask(0)
    os.umask(umask)
    os.chmod(tmp, 0o666 & ~umask)
    try:
        yield tmp
        os.replace(tmp, dest)
    finally:
        if tmp.exists():
            tmp.unlink()


@contextlib.contextmanager
def atomic_open(path: str | Path, mode: str = "w") -> Iterator[IO[str]]:
    """Open a text file for writing that appears under ``path`` only once fully written."""
    with atomic_path(path) as tmp, open(tmp, mode, encoding="utf-8") as fh:
        yield fh


def atomic_write_bytes(path: str | Path, data: bytes) -> None:
    with atomic_path(path) as tmp:
        tmp.write_bytes(data)


def json_safe(obj: object) -> object:
    """``obj`` with every non-finite float (NaN, +-inf) replaced by None and numpy scalars made
    plain: ``json`` would write bare ``NaN``/``Infinity``, which is not JSON and which strict parsers
    (and most languages' JSON libraries) refuse."""
    if isinstance(obj, np.generic):
        obj = obj.item()
    if isinstance(obj, float):
        return obj if math.isfinite(obj) else None
    if isinstance(obj, dict):
        return {k: json_safe(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [json_safe(v) for v in obj]
    return obj


def atomic_write_json(path: str | Path, payload: object) -> None:
    """Write ``payload`` as strict JSON: a missing value (NaN) is written as null."""
    text = json.dumps(json_safe(payload), indent=2, default=str, allow_nan=False)
    with atomic_open(path) as fh:
        fh.write(text + "\n")


def atomic_write_csv(path: str | Path, header: Sequence[str], rows: Iterable[Sequence[object]]) -> None:
    buf = io.StringIO()
    w = csv.writer(buf)
    w.writerow(header)
    w.writerows(rows)
    atomic_write_bytes(path, buf.getvalue().encode())


def remove_written(folder: str | Path, names: Iterable[str]) -> list[Path]:
    """Delete the files ``names`` (paths relative to ``folder``) that a run wrote, with the temp
    files an interrupted :func:`atomic_path` of them left behind, and nothing else; a subfolder
    left empty goes too. A folder the user shares with a run keeps the user's own files, which is
    why a run is never cleared with ``rmtree``. Returns the paths deleted."""
    root = Path(folder)
    removed: list[Path] = []
    parents: set[Path] = set()
    for name in names:
        dest = root / name
        if dest.parent != root:
            parents.add(dest.parent)
        leftovers = dest.parent.glob(f".{glob.escape(dest.name)}.*") if dest.parent.is_dir() else ()
        for p in (dest, *leftovers):
            # a folder under a run's file name is not something a run wrote: leave it
            if p.is_symlink() or p.is_file():
                p.unlink()
                removed.append(p)
    for d in sorted(parents, key=lambda p: len(p.parts), reverse=True):  # deepest first
        with contextlib.suppress(OSError):  # not empty (the user's files) or already gone
            d.rmdir()
    return removed
