"""eha_common.jit: a kernel's on-disk cache is invalidated by a change in a kernel of another file it calls
(numba's own cache checks only the function's file), and still serves an unchanged tree.

Each run is a fresh interpreter on a throw-away package pair (`eha_cachetest.callee` / `.caller`), the way
a node or a Dask worker starts after a source change."""

from __future__ import annotations

import json
import os
import subprocess
import sys
import textwrap
from pathlib import Path

import pytest

CALLEE = """
from eha_common.jit import njit

@njit
def offset(x):
    return x + {value}
"""
CALLER = """
from eha_cachetest.callee import offset
from eha_common.jit import njit

@njit
def twice_offset(x):
    return 2.0 * offset(x)
"""
PROBE = """
import json
from eha_cachetest.caller import twice_offset
value = twice_offset(1.0)
hits = sum(twice_offset.stats.cache_hits.values())
print(json.dumps({"value": value, "hits": hits}))
"""


def _run(root: Path, env_extra: dict[str, str] | None = None) -> dict[str, float]:
    env = {**os.environ, "PYTHONPATH": f"{root}{os.pathsep}{os.environ.get('PYTHONPATH', '')}"}
    env.pop("NUMBA_DISABLE_JIT", None)
    env.pop("NUMBA_CACHE_DIR", None)
    env.update(env_extra or {})
    out = subprocess.run(
        [sys.executable, "-c", PROBE], env=env, capture_output=True, text=True, timeout=120, check=False
    )
    assert out.returncode == 0, out.stderr
    result: dict[str, float] = json.loads(out.stdout.strip().splitlines()[-1])
    return result


def _package(root: Path, value: str) -> None:
    pkg = root / "eha_cachetest"
    pkg.mkdir(exist_ok=True)
    (pkg / "__init__.py").write_text("")
    (pkg / "callee.py").write_text(textwrap.dedent(CALLEE.format(value=value)))
    caller = pkg / "caller.py"
    if not caller.exists():  # written once: numba itself notices a change of the caller's own file
        caller.write_text(textwrap.dedent(CALLER))


@pytest.mark.parametrize("user_cache_dir", [False, True], ids=["in-tree", "NUMBA_CACHE_DIR"])
def test_a_changed_callee_in_another_file_recompiles_its_caller(tmp_path: Path, user_cache_dir: bool) -> None:
    env = {"NUMBA_CACHE_DIR": str(tmp_path / "cache")} if user_cache_dir else None
    _package(tmp_path, "1.0")
    first = _run(tmp_path, env)
    assert first == {"value": 4.0, "hits": 0}  # compiled
    assert _run(tmp_path, env) == {"value": 4.0, "hits": 1}  # unchanged tree: served from the cache
    _package(tmp_path, "2.5")  # only the callee's file changes
    assert _run(tmp_path, env) == {"value": 7.0, "hits": 0}  # the caller recompiled with the new callee
    assert _run(tmp_path, env) == {"value": 7.0, "hits": 1}
    if user_cache_dir:
        assert (tmp_path / "cache" / "eha-kernels").is_dir()
        assert not list(tmp_path.glob("eha_cachetest/__pycache__/numba-*"))
