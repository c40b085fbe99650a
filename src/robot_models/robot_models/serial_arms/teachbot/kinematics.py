"""Kinematics kernels of the Teachbot: pose and Jacobians of the DH model, closed-form inverse."""
from __future__ import annotations

import math

import numpy as np

from ..._jit import njit
from ...base import BAD_INPUT
from ...util import wrap_angle as _wrap
from ..common import NUMERICAL_FLOOR, OK, SINGULAR, UNREACHABLE

REASONS = {
    BAD_INPUT: "input contains NaN or Inf",
    SINGULAR: "singular configuration (elbow stretched/folded or wrist on the base axis)",
    UNREACHABLE: "unreachable pose (distance from the shoulder outside [|a2 - a3|, a2 + a3])",
}


@njit(cache=True)
def _tb_jac(q, qd, d1, a2, a3):
    """(chi, J_A, J_A_dot) of eqs. 9-11 (P = Rz(theta1) (r, 0, z)), r the horizontal reach."""
    c1 = math.cos(q[0])
    s1 = math.sin(q[0])
    c2 = math.cos(q[1])
    s2 = math.sin(q[1])
    c23 = math.cos(q[1] + q[2])
    s23 = math.sin(q[1] + q[2])
    r = a2 * c2 + a3 * c23
    h = a2 * s2 + a3 * s23
    chi = np.array([c1 * r, s1 * r, d1 + h])
    J = np.empty((3, 3))
    J[0, 0] = -s1 * r
    J[1, 0] = c1 * r
    J[2, 0] = 0.0
    J[0, 1] = -c1 * h
    J[1, 1] = -s1 * h
    J[2, 1] = r
    J[0, 2] = -c1 * a3 * s23
    J[1, 2] = -s1 * a3 * s23
    J[2, 2] = a3 * c23
    w1 = qd[0]
    w23 = qd[1] + qd[2]
    rd = -a2 * s2 * qd[1] - a3 * s23 * w23
    hd = a2 * c2 * qd[1] + a3 * c23 * w23
    Jd = np.empty((3, 3))
    Jd[0, 0] = -c1 * w1 * r - s1 * rd
    Jd[1, 0] = -s1 * w1 * r + c1 * rd
    Jd[2, 0] = 0.0
    Jd[0, 1] = s1 * w1 * h - c1 * hd
    Jd[1, 1] = -c1 * w1 * h - s1 * hd
    Jd[2, 1] = rd
    Jd[0, 2] = s1 * w1 * a3 * s23 - c1 * a3 * c23 * w23
    Jd[1, 2] = -c1 * w1 * a3 * s23 - s1 * a3 * c23 * w23
    Jd[2, 2] = -a3 * s23 * w23
    return chi, J, Jd


@njit(cache=True)
def _tb_ik(px, py, pz, shoulder, elbow, d1, a2, a3, theta1_axis):
    """Closed-form inverse (Ramírez Arias & Rubiano Fonseca 2012, eqs. 19-43, corrected, SI units).

    theta1 = atan2(Py, Px) (eq. 21; shoulder = -1: atan2(-Py, -Px)); a = Px c1 + Py s1
    (eq. 26), b = Pz - d1 (eq. 27); a cos theta2 + b sin theta2 = c with
    c = (a^2 + b^2 + a2^2 - a3^2) / (2 a2) (eqs. 30-32; the paper's 60452 is 2 a2 =
    604.52 mm and eq. 32 drops the a), solved as theta2 = atan2(b, a) - elbow *
    acos(c / sqrt(a^2 + b^2)) instead of the half-angle form (eqs. 33-41, which divides
    by a + c); theta3 = atan2(-s2 a + c2 b, s2 b + c2 a - a2) (eq. 43).
    On the base axis theta1 is arbitrary: ``theta1_axis`` is used.
    Returns (code, theta1, theta2, theta3)."""
    rxy = math.sqrt(px * px + py * py)
    if rxy < NUMERICAL_FLOOR * (a2 + a3):
        t1 = theta1_axis
    elif shoulder > 0:
        t1 = math.atan2(py, px)
    else:
        t1 = math.atan2(-py, -px)
    c1 = math.cos(t1)
    s1 = math.sin(t1)
    a = px * c1 + py * s1
    b = pz - d1
    rho2 = a * a + b * b
    rho = math.sqrt(rho2)
    tol = 1e-12 * (a2 + a3)
    if rho < NUMERICAL_FLOOR or rho > a2 + a3 + tol or rho < abs(a2 - a3) - tol:
        return UNREACHABLE, 0.0, 0.0, 0.0
    c = (rho2 + a2 * a2 - a3 * a3) / (2.0 * a2)
    ratio = min(1.0, max(-1.0, c / rho))
    t2 = math.atan2(b, a) - elbow * math.acos(ratio)
    c2 = math.cos(t2)
    s2 = math.sin(t2)
    t3 = math.atan2(-s2 * a + c2 * b, s2 * b + c2 * a - a2)
    return OK, _wrap(t1), _wrap(t2), _wrap(t3)
