"""Dynamics kernels of the 2-DOF arm: joint-space M, C, g, the plant and the regressor."""
from __future__ import annotations

import math

import numpy as np

from ..._jit import njit
from ...base import BAD_INPUT
from ...friction import friction_kernel
from ...layout import RHO, RHOD, SD, SS, mat, vec
from ...util import coulomb_sign, finite as _finite
from ..common import OK, SINGULAR


@njit(cache=True)
def _s2_MCg(q, qd, th):
    """Joint-space M, C, g in the motor angles q = (theta1, theta2 - theta1).

    th = [a1, a2, b, g1, g2].  M = P^T M_abs P etc. with theta = P q (see module doc)."""
    a1, a2, b, g1, g2 = th[0], th[1], th[2], th[3], th[4]
    c2 = math.cos(q[1])
    s2 = math.sin(q[1])
    M = np.empty((2, 2))
    C = np.empty((2, 2))
    g = np.empty(2)
    M[0, 0] = a1 + a2 + 2.0 * b * c2
    M[0, 1] = a2 + b * c2
    M[1, 0] = M[0, 1]
    M[1, 1] = a2
    h = b * s2
    C[0, 0] = -h * qd[1]
    C[0, 1] = -h * (qd[0] + qd[1])
    C[1, 0] = h * qd[0]
    C[1, 1] = 0.0
    c12 = math.cos(q[0] + q[1])
    g[0] = g1 * math.cos(q[0]) + g2 * c12
    g[1] = g2 * c12
    return M, C, g


@njit(cache=True)
def s2_accel_kernel(q, qd, tau, sim_aux):
    """Forward dynamics M q_dd = tau - f(q_dot) - C q_dot - g.

    sim_aux = [l1, l2, a1, a2, b, g1, g2, friction (2x4), smooth].  Returns (code, q_dd).
    M is positive definite for every q (it does not degrade at the elbow singularity)."""
    qdd = np.zeros(2)
    if not (_finite(q) and _finite(qd) and _finite(tau)):
        return BAD_INPUT, qdd
    M, C, g = _s2_MCg(q, qd, sim_aux[2:7])
    f = friction_kernel(qd, sim_aux[7:15].reshape((2, 4)), sim_aux[15])
    r0 = tau[0] - f[0] - C[0, 0] * qd[0] - C[0, 1] * qd[1] - g[0]
    r1 = tau[1] - f[1] - C[1, 0] * qd[0] - C[1, 1] * qd[1] - g[1]
    det = M[0, 0] * M[1, 1] - M[0, 1] * M[1, 0]
    if not det > 0.0:
        return SINGULAR, qdd
    qdd[0] = (M[1, 1] * r0 - M[0, 1] * r1) / det
    qdd[1] = (M[0, 0] * r1 - M[1, 0] * r0) / det
    return OK, qdd


@njit(cache=True)
def s2_regressor_kernel(buf, off, chid_r, chidd_r, aux, coulomb_eps):
    """Y (2x9) with Ms chidd_r + Cs chid_r + gs + fs = Y theta.

    theta = [a1, a2, b, g1, g2, fv1, fv2, fc1, fc2] (:meth:`Serial2R.theta`).  The arm moves
    in a vertical plane, so unlike the five-bar the gravity parameters are in Y (the
    adaptive law F = Y theta_hat + Kd s then also learns the load).  Column k is
    S^T (M_k a + C_k(q_dot) v + g_k) with a = S chidd_r + S_dot chid_r, v = S chid_r;
    friction columns are S^T (q_dot_i e_i) and S^T (sign(q_dot_i) e_i)."""
    S = mat(buf, off, SS, 2, 2)
    Sd = mat(buf, off, SD, 2, 2)
    q = vec(buf, off, RHO, 2)
    qd = vec(buf, off, RHOD, 2)
    a = np.zeros(2)
    v = np.zeros(2)
    for i in range(2):
        a[i] = S[i, 0] * chidd_r[0] + S[i, 1] * chidd_r[1] + Sd[i, 0] * chid_r[0] + Sd[i, 1] * chid_r[1]
        v[i] = S[i, 0] * chid_r[0] + S[i, 1] * chid_r[1]
    c2 = math.cos(q[1])
    s2 = math.sin(q[1])
    c1 = math.cos(q[0])
    c12 = math.cos(q[0] + q[1])
    Yj = np.zeros((2, 9))
    Yj[0, 0] = a[0]
    Yj[0, 1] = a[0] + a[1]
    Yj[1, 1] = a[0] + a[1]
    Yj[0, 2] = 2.0 * c2 * a[0] + c2 * a[1] - s2 * qd[1] * v[0] - s2 * (qd[0] + qd[1]) * v[1]
    Yj[1, 2] = c2 * a[0] + s2 * qd[0] * v[0]
    Yj[0, 3] = c1
    Yj[0, 4] = c12
    Yj[1, 4] = c12
    for i in range(2):
        Yj[i, 5 + i] = qd[i]
        Yj[i, 7 + i] = coulomb_sign(qd[i], coulomb_eps)
    Y = np.zeros((2, 9))
    for r in range(2):
        for k in range(9):
            Y[r, k] = S[0, r] * Yj[0, k] + S[1, r] * Yj[1, k]
    return Y
