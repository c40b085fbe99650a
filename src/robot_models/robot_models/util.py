"""Small helpers shared by every robot module (compiled kernels and configuration).

:func:`params_from_dict` and :func:`check_params` are the one validation of the robots'
parameter dataclasses (``FiveBarParams``, ``HexapodParams``, ``Serial2RParams``,
``TeachbotParams``): every field is a finite number >= 0 (a bool is not a number), the
friction fields are lists with one such number per joint, and each class adds its own
geometric checks after :func:`check_params` in its ``validate``.
"""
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


#: the friction fields of every parameter dataclass: one coefficient per joint
FRICTION_FIELDS = ("fv_pos", "fv_neg", "fc_pos", "fc_neg")


def _number(v, positive: bool) -> bool:
    return (not isinstance(v, bool) and isinstance(v, (int, float)) and math.isfinite(v)
            and (v > 0 if positive else v >= 0))


def check_params(p, where: str, joints: int, positive=()) -> None:
    """ConfigError naming ``where.field`` unless every field of dataclass ``p`` is valid.

    A field is a finite number >= 0 (> 0 if its name is in ``positive``), bools refused;
    the :data:`FRICTION_FIELDS` are lists (or tuples) of ``joints`` such numbers."""
    for f in fields(p):
        v = getattr(p, f.name)
        if f.name in FRICTION_FIELDS:
            if not isinstance(v, (list, tuple)) or len(v) != joints:
                raise ConfigError(f"{where}.{f.name}: expected {joints} values (one per joint), got {v!r}")
            for i, x in enumerate(v):
                if not _number(x, False):
                    raise ConfigError(f"{where}.{f.name}[{i}]: must be a finite number >= 0, got {x!r}")
        elif not _number(v, f.name in positive):
            raise ConfigError(f"{where}.{f.name}: must be a finite number {'> 0' if f.name in positive else '>= 0'}, "
                              f"got {v!r}")


def params_from_dict(cls, d: dict | None, where: str):
    """A validated parameter dataclass from a mapping; errors name the key."""
    d = dict(d or {})
    check_keys(d, cls, where)
    p = cls(**d)
    p.validate(where)
    return p
