"""Kinematics kernels of the 2-DOF arm: pose and Jacobians, Chace's inverse kinematics."""
from __future__ import annotations

import math

import numpy as np

from ..._jit import njit
from ...base import BAD_INPUT
from ...util import wrap_angle as _wrap
from ..common import NUMERICAL_FLOOR, OK, SINGULAR, UNREACHABLE

REASONS = {
    BAD_INPUT: "input contains NaN or Inf",
    SINGULAR: "singular configuration (elbow stretched or folded)",
    UNREACHABLE: "unreachable pose (outside the annulus |l1 - l2| <= |chi| <= l1 + l2, or at the shoulder axis)",
}


@njit(cache=True)
def _s2_jac(q, qd, l1, l2):
    """(chi, J_A, J_A_dot) of the arm in motor angles."""
    c1 = math.cos(q[0])
    s1 = math.sin(q[0])
    c12 = math.cos(q[0] + q[1])
    s12 = math.sin(q[0] + q[1])
    chi = np.array([l1 * c1 + l2 * c12, l1 * s1 + l2 * s12])
    J = np.empty((2, 2))
    J[0, 0] = -l1 * s1 - l2 * s12
    J[0, 1] = -l2 * s12
    J[1, 0] = l1 * c1 + l2 * c12
    J[1, 1] = l2 * c12
    w = qd[0] + qd[1]                       # absolute rate of link 2
    Jd = np.empty((2, 2))
    Jd[0, 0] = -l1 * c1 * qd[0] - l2 * c12 * w
    Jd[0, 1] = -l2 * c12 * w
    Jd[1, 0] = -l1 * s1 * qd[0] - l2 * s12 * w
    Jd[1, 1] = -l2 * s12 * w
    return chi, J, Jd


@njit(cache=True)
def _s2_ik(x, y, elbow, l1, l2):
    """Inverse kinematics by Chace's construction (Campos-Caldera et al. 2017, eqs. 3-14, corrected).

    C = |P|, v = (l1^2 - l2^2 + C^2) / (2C) (eq. 8), u = sqrt(l1^2 - v^2) (eq. 6 prints
    sqrt(l1^2 - sigma): the square is missing), mu = P / C, lambda = mu x k.
    l1_vec = v mu - s u lambda, l2_vec = (C - v) mu + s u lambda with the paper's sign
    s = -elbow; theta_i = atan2 of the components (eqs. 12, 14 print the ratios).
    Returns (code, q1, q2) in motor angles."""
    C2 = x * x + y * y
    C = math.sqrt(C2)
    tol = 1e-12 * (l1 + l2)
    if C < NUMERICAL_FLOOR or C > l1 + l2 + tol or C < abs(l1 - l2) - tol:
        return UNREACHABLE, 0.0, 0.0
    v = (l1 * l1 - l2 * l2 + C2) / (2.0 * C)
    u = math.sqrt(max(l1 * l1 - v * v, 0.0))
    cp = x / C
    sp = y / C
    s = -elbow
    th1 = math.atan2(v * sp + s * u * cp, v * cp - s * u * sp)
    th2 = math.atan2((C - v) * sp - s * u * cp, (C - v) * cp + s * u * sp)
    return OK, th1, _wrap(th2 - th1)
