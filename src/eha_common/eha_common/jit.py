"""numba `njit` with an on-disk cache that a changed dependency invalidates, or a no-op when NUMBA_DISABLE_JIT=1;
`njit_noalloc` is the same for kernels that allocate nothing, compiled without numba's reference counting.

numba's cache checks only the source file of the function it caches (a documented limitation, numba
issue 1833): a kernel whose callee in another file changed would load its stale machine code, with the old
callee compiled in - wrong results, or a crash when an argument's type changed (a workspace tuple gaining a
member segfaulted the bank step this way during development). So each function's cache lives in a
directory named after a hash of the source of its own file and of every eha file it depends on: the files
of the compiled functions, modules and classes its module refers to, transitively (`dependency_files`).
Any edit to one of them selects a new, empty directory; a cache is never read across a change. The
directories sit under $NUMBA_CACHE_DIR/eha-kernels when that is set, else in the `__pycache__` beside the
source (numba's own default place).
"""

from __future__ import annotations

import hashlib
import os
import sys
import types
from collections.abc import Callable, Mapping
from pathlib import Path
from typing import Any, TypeVar

import numba
from numba.core.dispatcher import Dispatcher

_NUMBA_CONFIG: Any = numba.config  # CACHE_DIR is set at run time (numba.config has no static stubs)

F = TypeVar("F", bound=Callable[..., Any])

_PACKAGE_PREFIX = "eha_"  # the project's packages: only their files are tracked
_DEPENDENCIES: dict[str, frozenset[str]] = {}  # source file of compiled functions -> files it depends on
_DIGESTS: dict[tuple[str, int, int], str] = {}  # (file, mtime_ns, size) -> sha256 of its bytes


def _project_file(value: object) -> str | None:
    """The eha source file `value` (a compiled function, module, function or class) comes from, or None."""
    if isinstance(value, Dispatcher):
        value = value.py_func
    path: object
    if isinstance(value, types.ModuleType):
        name: object = value.__name__
        path = getattr(value, "__file__", None)
    else:
        name = getattr(value, "__module__", None)
        if not isinstance(name, str):
            return None
        path = getattr(sys.modules.get(name), "__file__", None)
    if not isinstance(path, str) or not isinstance(name, str) or not name.startswith(_PACKAGE_PREFIX):
        return None
    return str(Path(path).resolve())


def dependency_files(own_file: str, module_globals: Mapping[str, object]) -> frozenset[str]:
    """own_file and every eha file its module's globals come from, with those files' own dependencies
    when they hold compiled functions (registered as they were decorated: a module is imported, so its
    kernels decorated, before the module importing it runs on)."""
    own = str(Path(own_file).resolve())
    files = {own}
    for value in list(module_globals.values()):
        path = _project_file(value)
        if path is not None and path != own:
            files |= _DEPENDENCIES.get(path, frozenset({path}))
    return frozenset(files)


def _digest(path: str) -> str:
    st = os.stat(path)
    key = (path, st.st_mtime_ns, st.st_size)
    if key not in _DIGESTS:
        _DIGESTS[key] = hashlib.sha256(Path(path).read_bytes()).hexdigest()
    return _DIGESTS[key]


def cache_directory(func: Callable[..., Any]) -> str:
    """The cache directory of `func`: keyed by the hash of its dependency files' contents (module docstring)."""
    own = func.__code__.co_filename
    files = dependency_files(own, func.__globals__)
    _DEPENDENCIES[str(Path(own).resolve())] = files
    key = hashlib.sha256("".join(f"{f}\0{_digest(f)}\0" for f in sorted(files)).encode()).hexdigest()[:16]
    base = os.environ.get("NUMBA_CACHE_DIR")
    root = Path(base) / "eha-kernels" if base else Path(own).resolve().parent / "__pycache__"
    return str(root / f"numba-{key}")


def _compile(func: F, runtime: bool) -> F:
    previous = _NUMBA_CONFIG.CACHE_DIR
    # numba picks a function's cache directory when it is decorated, from numba.config.CACHE_DIR.
    _NUMBA_CONFIG.CACHE_DIR = cache_directory(func)
    try:
        # `_nrt` (numba's runtime on or off) is a compiler option numba's stubs do not list.
        options: dict[str, Any] = {"cache": True, "fastmath": False, "nogil": True, "_nrt": runtime}
        return numba.njit(**options)(func)  # type: ignore[no-any-return]
    finally:
        _NUMBA_CONFIG.CACHE_DIR = previous


def njit(func: F) -> F:
    """Compile `func` in nopython mode, caching the machine code under `cache_directory(func)`."""
    return _compile(func, runtime=True)


def njit_noalloc(func: F) -> F:
    """`njit` for a kernel that allocates no array: it reads and writes caller-owned ones, in place.

    Compiled without numba's runtime (NRT), so the kernel does no reference counting: with the runtime,
    every array argument, view and workspace member a call touches costs an atomic increment and decrement
    of its owner's count, which numba's pruning pass leaves in functions with several exits or loops (in the
    fused closed loop they were about a fifth of the compiled time). The arithmetic is the same, bit for bit.
    A kernel that allocates (np.empty, .copy(), an array-to-array slice assignment) fails to compile here,
    naming the line ("NRT required but not enabled"); its callers hold the arrays it is given for the call.
    """
    return _compile(func, runtime=False)
