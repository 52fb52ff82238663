"""One place that sets how numba compiles the kernels.

``MARS_GYM_NUMBA_CACHE=0`` turns the on-disk cache off (numba's cache does not notice edits to a
kernel's callees in other files, so developers editing kernels may want it off).
"""

import os

import numba

CACHE = os.environ.get("MARS_GYM_NUMBA_CACHE", "1") != "0"


def njit(*args, **kwargs):
    """``numba.njit`` with the project's defaults (cached, no Python fallback)."""
    kwargs.setdefault("cache", CACHE)
    kwargs.setdefault("nogil", True)
    kwargs.setdefault("error_model", "numpy")
    return numba.njit(*args, **kwargs)
