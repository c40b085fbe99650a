"""Dynamics kernels of the Teachbot: joint-space M, C (Christoffel), g and the plant."""
from __future__ import annotations

import math

import numpy as np

from ..._jit import njit
from ...base import BAD_INPUT
from ...friction import friction_kernel
from ...util import finite as _finite
from ..common import OK, SINGULAR


@njit(cache=True)
def _tb_MCg(q, qd, a2, th):
    """Joint-space M, C (Christoffel), g of the Teachbot.

    th = [I1, m2, lc2, Ixx2, Iyy2, Izz2, m3, lc3, Ixx3, Iyy3, Izz3, g] (TeachbotParams.dynamic).  The link
    CoMs lie on the DH x axes and the inertias are principal in the DH frames, so M is
    block-diagonal: the yaw inertia M11 and the planar 2x2 block of (theta2, theta3)."""
    I1, m2, lc2, Ix2, Iy2, Iz2 = th[0], th[1], th[2], th[3], th[4], th[5]
    m3, lc3, Ix3, Iy3, Iz3, grav = th[6], th[7], th[8], th[9], th[10], th[11]
    c2 = math.cos(q[1])
    s2 = math.sin(q[1])
    c3 = math.cos(q[2])
    s3 = math.sin(q[2])
    c23 = math.cos(q[1] + q[2])
    s23 = math.sin(q[1] + q[2])
    r3 = a2 * c2 + lc3 * c23                 # horizontal distance of link 3's CoM from the axis
    M = np.zeros((3, 3))
    M[0, 0] = (I1 + m2 * lc2 * lc2 * c2 * c2 + Ix2 * s2 * s2 + Iy2 * c2 * c2 + m3 * r3 * r3
               + Ix3 * s23 * s23 + Iy3 * c23 * c23)
    M[1, 1] = m2 * lc2 * lc2 + Iz2 + m3 * (a2 * a2 + lc3 * lc3 + 2.0 * a2 * lc3 * c3) + Iz3
    M[1, 2] = m3 * (lc3 * lc3 + a2 * lc3 * c3) + Iz3
    M[2, 1] = M[1, 2]
    M[2, 2] = m3 * lc3 * lc3 + Iz3
    # dM[k] = dM/dq_k (only theta2 and theta3 appear)
    dM = np.zeros((3, 3, 3))
    dM[1, 0, 0] = (-2.0 * m2 * lc2 * lc2 * c2 * s2 + 2.0 * (Ix2 - Iy2) * s2 * c2
                   + 2.0 * m3 * r3 * (-a2 * s2 - lc3 * s23) + 2.0 * (Ix3 - Iy3) * s23 * c23)
    dM[2, 0, 0] = 2.0 * m3 * r3 * (-lc3 * s23) + 2.0 * (Ix3 - Iy3) * s23 * c23
    hh = m3 * a2 * lc3 * s3
    dM[2, 1, 1] = -2.0 * hh
    dM[2, 1, 2] = -hh
    dM[2, 2, 1] = -hh
    C = np.zeros((3, 3))
    for i in range(3):
        for j in range(3):
            acc = 0.0
            for k in range(3):
                acc += 0.5 * (dM[k, i, j] + dM[j, i, k] - dM[i, j, k]) * qd[k]
            C[i, j] = acc
    g = np.zeros(3)
    g[1] = ((m2 * lc2 + m3 * a2) * c2 + m3 * lc3 * c23) * grav
    g[2] = m3 * lc3 * c23 * grav
    return M, C, g


@njit(cache=True)
def tb_accel_kernel(q, qd, tau, sim_aux):
    """Forward dynamics; sim_aux = [a2, I1, ..., g, friction (3x4), smooth].  (code, q_dd)."""
    qdd = np.zeros(3)
    if not (_finite(q) and _finite(qd) and _finite(tau)):
        return BAD_INPUT, qdd
    M, C, g = _tb_MCg(q, qd, sim_aux[0], sim_aux[1:13])
    f = friction_kernel(qd, sim_aux[13:25].reshape((3, 4)), sim_aux[25])
    r = np.empty(3)
    for i in range(3):
        r[i] = tau[i] - f[i] - g[i] - (C[i, 0] * qd[0] + C[i, 1] * qd[1] + C[i, 2] * qd[2])
    det = M[1, 1] * M[2, 2] - M[1, 2] * M[2, 1]
    if not (M[0, 0] > 0.0 and det > 0.0):
        return SINGULAR, qdd
    qdd[0] = r[0] / M[0, 0]
    qdd[1] = (M[2, 2] * r[1] - M[1, 2] * r[2]) / det
    qdd[2] = (M[1, 1] * r[2] - M[2, 1] * r[1]) / det
    return OK, qdd
