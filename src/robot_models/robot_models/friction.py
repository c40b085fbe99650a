"""Static joint friction: viscous + Coulomb with direction-dependent coefficients.

Thesis eq. 4.49, f(q_dot) = Fv q_dot + Fc sign(q_dot), with the asymmetric values of
Table 4.2 (one set of coefficients for positive and one for negative velocity).

``coeffs`` is an (n, 4) array, one row per joint: ``[fv_pos, fv_neg, fc_pos, fc_neg]``
(N*m*s/rad and N*m for revolute joints, N*s/m and N for prismatic ones).

``smooth`` > 0 replaces sign(v) by tanh(v / smooth) (a smooth Coulomb approximation
used by the simulator so that a fixed-step integrator can cross v = 0; ``smooth`` is
a velocity in the joint's unit per second).  ``smooth = 0`` is the exact law with
sign(0) = 0.
"""
from __future__ import annotations

import numpy as np

from ._jit import njit
from .util import coulomb_sign


@njit(cache=True)
def friction_kernel(qd, coeffs, smooth):
    n = qd.shape[0]
    out = np.empty(n)
    for i in range(n):
        v = qd[i]
        if v >= 0.0:
            fv = coeffs[i, 0]
            fc = coeffs[i, 2]
        else:
            fv = coeffs[i, 1]
            fc = coeffs[i, 3]
        out[i] = fv * v + fc * coulomb_sign(v, smooth)
    return out


def friction_coeffs(fv_pos, fv_neg, fc_pos, fc_neg) -> np.ndarray:
    """Stack per-joint coefficient lists into the (n, 4) layout, checking signs."""
    arr = np.column_stack([np.asarray(v, dtype=float) for v in (fv_pos, fv_neg, fc_pos, fc_neg)])
    if not np.all(np.isfinite(arr)) or np.any(arr < 0):
        raise ValueError(f"friction coefficients must be finite and >= 0, got {arr.tolist()}")
    return arr


def friction_power(qd, coeffs, smooth=0.0) -> float:
    """Power dissipated by friction, f(q_dot) . q_dot (W), always >= 0."""
    qd = np.asarray(qd, dtype=float)
    return float(friction_kernel(qd, coeffs, smooth) @ qd)
