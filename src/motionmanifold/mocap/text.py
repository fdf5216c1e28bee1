"""Reading mocap text files the way an editor shows them."""

from __future__ import annotations

from pathlib import Path

from ..errors import MocapFormatError


def text_lines(text: str) -> list[str]:
    """Lines split at CR, LF or CRLF only: unlike ``str.splitlines`` a form feed or a cp1252
    ellipsis (0x85) in a comment neither splits it nor shifts every later line number."""
    lines = text.replace("\r\n", "\n").replace("\r", "\n").split("\n")
    if lines and lines[-1] == "":
        lines.pop()
    return lines


def last_line(lines: list[str]) -> int:
    """The line to blame for a problem found at the end of the file (1 for an empty file)."""
    return max(len(lines), 1)


def read_text(path: str | Path, what: str) -> str:
    """A mocap text file; CMU files are plain ASCII, latin-1 reads any byte without failing."""
    p = Path(path)
    try:
        return p.read_text(encoding="latin-1")
    except OSError as e:
        raise MocapFormatError(p, None, f"cannot read {what}: {e.strerror or e}") from None


def is_number_token(token: str) -> bool:
    """A frame number: ASCII digits only (``str.isdigit`` also accepts superscripts)."""
    return token.isascii() and token.isdigit()
