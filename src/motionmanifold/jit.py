"""numba's ``njit`` as the project's kernels take it, in one place: compiled once and cached on
disk, run without the GIL. numba is a dependency; where an install lacks it, ``HAVE_NUMBA`` is
False, ``jit`` hands the Python function back, and each caller takes its NumPy or torch path
(each module reads ``HAVE_NUMBA`` through its own name, so that a test can switch one off).

numba renews a kernel's disk cache only when the file that defines it changes, so a kernel calls
only kernels of its own file."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any, Literal, overload

try:
    import numba

    HAVE_NUMBA = True
except ImportError:  # pragma: no cover - exercised by monkeypatching in the tests
    numba = None  # type: ignore[assignment]
    HAVE_NUMBA = False


ErrorModel = Literal["python", "numpy"]


@overload
def jit(fn: Callable[..., Any]) -> Any: ...
@overload
def jit(fn: None = None, *, error_model: ErrorModel = "python") -> Callable[[Callable[..., Any]], Any]: ...
def jit(fn: Callable[..., Any] | None = None, *, error_model: ErrorModel = "python") -> Any:
    """``@jit`` or ``@jit(error_model="numpy")`` (a division by zero gives inf or NaN, as NumPy and
    torch do, rather than an exception)."""

    def wrap(f: Callable[..., Any]) -> Any:
        return numba.njit(cache=True, nogil=True, error_model=error_model)(f) if HAVE_NUMBA else f

    return wrap if fn is None else wrap(fn)
