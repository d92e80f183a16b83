"""numba `njit` with on-disk caching, or a no-op decorator when NUMBA_DISABLE_JIT=1 for debugging."""

from __future__ import annotations

from collections.abc import Callable
from typing import Any, TypeVar

import numba

F = TypeVar("F", bound=Callable[..., Any])


def njit(func: F) -> F:
    """Compile `func` in nopython mode, caching the machine code next to the source."""
    return numba.njit(cache=True, fastmath=False, nogil=True)(func)  # type: ignore[return-value]
