"""What every run directory records about how it was made: versions, command, time."""

from __future__ import annotations

import platform
import sys
from datetime import UTC, datetime
from importlib import metadata


def versions() -> dict[str, str]:
    out = {"python": platform.python_version()}
    for pkg in ("motionmanifold", "numpy", "scipy", "torch", "pybvh", "matplotlib"):
        try:
            out[pkg] = metadata.version(pkg)
        except metadata.PackageNotFoundError:
            out[pkg] = "not installed"
    return out


def provenance() -> dict[str, object]:
    return {
        "created": datetime.now(UTC).isoformat(timespec="seconds"),
        "command": sys.argv,
        "platform": platform.platform(),
        "versions": versions(),
    }
