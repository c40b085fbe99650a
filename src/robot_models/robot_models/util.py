"""Small helpers shared by every robot module (compiled kernels and configuration)."""
from __future__ import annotations

import math
from dataclasses import fields

from ._jit import njit
from .base import ConfigError


@njit(cache=True)
def finite(x):
    """True when every entry of the 1-D array x is finite (a kernel's input check)."""
    for i in range(x.shape[0]):
        if not math.isfinite(x[i]):
            return False
    return True


@njit(cache=True)
def wrap_angle(a):
    """a wrapped to [-pi, pi)."""
    return (a + math.pi) % (2.0 * math.pi) - math.pi


@njit(cache=True)
def coulomb_sign(v, eps):
    """sign(v) (with sign(0) = 0), or its smooth stand-in tanh(v / eps) when eps > 0."""
    if eps > 0.0:
        return math.tanh(v / eps)
    if v > 0.0:
        return 1.0
    if v < 0.0:
        return -1.0
    return 0.0


def check_keys(d: dict, cls, where: str) -> None:
    """ConfigError naming ``where`` when ``d`` has keys that are not fields of dataclass ``cls``."""
    names = {f.name for f in fields(cls)}
    unknown = set(d) - names
    if unknown:
        raise ConfigError(f"{where}: unknown keys {sorted(unknown)} (expected {sorted(names)})")


def params_from_dict(cls, d: dict | None, where: str):
    """A validated parameter dataclass from a mapping; errors name the key."""
    d = dict(d or {})
    check_keys(d, cls, where)
    p = cls(**d)
    p.validate()
    return p
