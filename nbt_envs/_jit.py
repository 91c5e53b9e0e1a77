"""``numba.njit`` with its disk cache where numba can write one, and without it elsewhere.

numba keeps compiled code next to the source (``__pycache__``) or under the user's cache
directory; a read-only install with an unwritable ``HOME`` has neither, and
``cache=True`` then fails at import. There the kernels compile in memory instead (the
first call of each costs its compile time once per process).
"""

from __future__ import annotations

import numba


def njit(**options):
    """``numba.njit(cache=True, **options)``, or without the cache when numba finds no
    writable cache location for the function's file."""
    def wrap(fn):
        try:
            return numba.njit(cache=True, **options)(fn)
        except RuntimeError as err:
            if "no locator available" not in str(err):
                raise
            return numba.njit(cache=False, **options)(fn)
    return wrap
