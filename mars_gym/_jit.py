"""One place that sets how numba compiles the kernels.

The kernels are cached on disk. numba keys a cached kernel on its own file only, so a kernel
would keep a stale copy of a callee edited in another file; the cache therefore lives in a folder
named after a hash of all of mars_gym's sources (``mars_gym/__pycache__/numba-<hash>``), and any
edit starts a fresh one. ``NUMBA_CACHE_DIR`` set by the user wins; ``MARS_GYM_NUMBA_CACHE=0``
turns caching off.
"""

import hashlib
import os
from pathlib import Path

import numba

CACHE = os.environ.get("MARS_GYM_NUMBA_CACHE", "1") != "0"


def _cache_dir() -> Path:
    package = Path(__file__).resolve().parent
    digest = hashlib.sha1()
    for path in sorted(package.rglob("*.py")):
        digest.update(path.relative_to(package).as_posix().encode())
        digest.update(path.read_bytes())
    return package / "__pycache__" / f"numba-{digest.hexdigest()[:12]}"


if CACHE and not os.environ.get("NUMBA_CACHE_DIR"):
    numba.config.CACHE_DIR = str(_cache_dir())


def njit(*args, **kwargs):
    """``numba.njit`` with the project's defaults (cached, no Python fallback)."""
    kwargs.setdefault("cache", CACHE)
    kwargs.setdefault("nogil", True)
    kwargs.setdefault("error_model", "numpy")
    return numba.njit(*args, **kwargs)
