"""Optional just-in-time compilation of the plant's scalar functions.

The plant model (`rig.plant`) is written as plain Python on scalars and NumPy arrays so
that it reads as the equations do. Decorating it with :func:`jit` compiles it with numba
(cached on disk) when numba is importable, which makes the identifier's inner loops fast;
without numba, or with the environment variable ``RIG_NO_JIT=1``, the same functions run
as ordinary Python and give the same numbers, only slower.
"""

from __future__ import annotations

import os

try:  # numba is a declared dependency; the fallback keeps the model usable without it
    if os.environ.get("RIG_NO_JIT"):
        raise ImportError("RIG_NO_JIT is set")
    import numba as _numba
except ImportError:  # pragma: no cover - exercised only where numba is missing
    _numba = None

JIT_ENABLED = _numba is not None


def jit(function):
    """Compile ``function`` in numba's nopython mode (cached), or return it unchanged."""
    if _numba is None:
        return function
    return _numba.njit(cache=True, fastmath=False)(function)
