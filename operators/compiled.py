"""Numba compilation for the methods' per-sample loops, with numba's on-disk cache where it can have one."""

from __future__ import annotations

import numba


def compiled(function):
    """``function`` compiled by numba (``njit``), cached on disk where numba finds a writable cache directory (set
    ``NUMBA_CACHE_DIR`` to choose it), compiled anew in each process where it finds none.

    >>> compiled(lambda a, b: a * b)(3.0, 2.0)
    6.0
    """
    try:
        return numba.njit(cache=True)(function)
    except RuntimeError:  # numba found no writable place for the cache
        return numba.njit(function)
