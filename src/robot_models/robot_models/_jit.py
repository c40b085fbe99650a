"""Optional numba compilation of the hot kernels.

The models' per-sample kernels are written as plain numpy/scalar Python so that they
read like the equations.  When numba is importable they are compiled; set
``ROBOT_MODELS_NO_JIT=1`` to run them as ordinary Python (slow, but handy for a
debugger or for coverage).  Behaviour is identical either way; only speed differs.
"""
from __future__ import annotations

import os

JIT_ENABLED = os.environ.get("ROBOT_MODELS_NO_JIT", "") not in ("1", "true", "yes")

try:  # pragma: no cover - exercised implicitly
    if not JIT_ENABLED:
        raise ImportError
    import numba as _numba
except ImportError:  # pragma: no cover
    _numba = None
    JIT_ENABLED = False


def njit(*args, **kwargs):
    """``numba.njit`` when available, identity otherwise.

    Usable as ``@njit`` or ``@njit(cache=True)``.
    """
    if _numba is None:
        if len(args) == 1 and callable(args[0]) and not kwargs:
            return args[0]
        return lambda f: f
    kwargs.setdefault("fastmath", False)
    kwargs.setdefault("error_model", "numpy")
    return _numba.njit(*args, **kwargs)
