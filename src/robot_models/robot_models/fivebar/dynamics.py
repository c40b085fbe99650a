"""Dynamics of the five-bar: the non-minimal M and C (4.38), the joint-space plant
(4.45 with friction 4.49) and the regressor of the linear parametrization (4.6.5)."""
from __future__ import annotations

import math

import numpy as np

from .._jit import njit
from ..friction import friction_kernel
from ..layout import RHO, RHOD, SD, SS, mat, vec
from ..util import coulomb_sign
from .kinematics import NUMERICAL_FLOOR, OK, SINGULAR, _dk_point


@njit(cache=True)
def _MC(rho, rho_dot, th):
    """Non-minimal M(rho) and C(rho, rho_dot) of 4.38 in the parametrization of 4.6.5.

    th = [delta1, delta2, zeta1, zeta2, xi1, xi2]; rho = (q1, q2, beta1, beta2)."""
    d1, d2, z1, z2, x1, x2 = th[0], th[1], th[2], th[3], th[4], th[5]
    cb1 = math.cos(rho[2])
    sb1 = math.sin(rho[2])
    cb2 = math.cos(rho[3])
    sb2 = math.sin(rho[3])
    qd1, qd2, bd1, bd2 = rho_dot[0], rho_dot[1], rho_dot[2], rho_dot[3]
    M = np.zeros((4, 4))
    C = np.zeros((4, 4))
    M[0, 0] = d1 + 2.0 * x1 * cb1
    M[0, 2] = z1 + x1 * cb1
    M[2, 0] = M[0, 2]
    M[2, 2] = z1
    M[1, 1] = d2 + 2.0 * x2 * cb2
    M[1, 3] = z2 + x2 * cb2
    M[3, 1] = M[1, 3]
    M[3, 3] = z2
    C[0, 0] = -x1 * sb1 * bd1
    C[0, 2] = -x1 * sb1 * (qd1 + bd1)
    C[2, 0] = x1 * sb1 * qd1
    C[1, 1] = -x2 * sb2 * bd2
    C[1, 3] = -x2 * sb2 * (qd2 + bd2)
    C[3, 1] = x2 * sb2 * qd2
    return M, C


@njit(cache=True)
def _joint_accel(q, qd, tau, aux):
    """Forward dynamics of the joint-space model (4.45 with friction).

    aux = [sigma, l0..l4, delta1, delta2, zeta1, zeta2, xi1, xi2, friction (2x4), smooth].
    Uses R = [I; J_R] with J_R = -D_beta^{-1} D_q (4.42), which stays finite at type-1
    singularities; only the type-2 singularity (D_beta singular) is refused.
    Returns (code, q_ddot).
    """
    sigma = aux[0]
    g = aux[1:6]
    d1, d2, z1, z2, x1, x2 = aux[6], aux[7], aux[8], aux[9], aux[10], aux[11]
    fric = aux[12:20].reshape((2, 4))
    smooth = aux[20]
    l1, l2, l3, l4 = g[1], g[2], g[3], g[4]
    qdd = np.zeros(2)
    code, x, y = _dk_point(q[0], q[1], sigma, g)
    if code != OK:
        return code, qdd
    c1 = math.cos(q[0])
    s1 = math.sin(q[0])
    c2 = math.cos(q[1])
    s2 = math.sin(q[1])
    ct1 = (x - (l1 * c1 - g[0])) / l2
    st1 = (y - l1 * s1) / l2
    ct2 = (x - (l3 * c2 + g[0])) / l4
    st2 = (y - l3 * s2) / l4
    cb1 = c1 * ct1 + s1 * st1
    sb1 = c1 * st1 - s1 * ct1
    cb2 = c2 * ct2 + s2 * st2
    sb2 = c2 * st2 - s2 * ct2
    # D_beta = [l2 e_perp(th1), -l4 e_perp(th2)],  D_q = [l1 e_perp(q1) + l2 e_perp(th1), -(...)]
    a11 = -l2 * st1
    a12 = l4 * st2
    a21 = l2 * ct1
    a22 = -l4 * ct2
    det = a11 * a22 - a12 * a21          # = l2 l4 sin(theta1 - theta2)
    if abs(det) < NUMERICAL_FLOOR * l2 * l4:
        return SINGULAR, qdd
    dq11 = -(l1 * s1 + l2 * st1)
    dq12 = l3 * s2 + l4 * st2
    dq21 = l1 * c1 + l2 * ct1
    dq22 = -(l3 * c2 + l4 * ct2)
    i11 = a22 / det
    i12 = -a12 / det
    i21 = -a21 / det
    i22 = a11 / det
    jr11 = -(i11 * dq11 + i12 * dq21)
    jr12 = -(i11 * dq12 + i12 * dq22)
    jr21 = -(i21 * dq11 + i22 * dq21)
    jr22 = -(i21 * dq12 + i22 * dq22)
    bd1 = jr11 * qd[0] + jr12 * qd[1]
    bd2 = jr21 * qd[0] + jr22 * qd[1]
    w1 = qd[0] + bd1
    w2 = qd[1] + bd2
    # velocity-product part of gamma_dd and beta_dd = J_R q_dd + bb
    hx = -l1 * qd[0] ** 2 * c1 - l2 * w1 * w1 * ct1 + l3 * qd[1] ** 2 * c2 + l4 * w2 * w2 * ct2
    hy = -l1 * qd[0] ** 2 * s1 - l2 * w1 * w1 * st1 + l3 * qd[1] ** 2 * s2 + l4 * w2 * w2 * st2
    bb1 = -(i11 * hx + i12 * hy)
    bb2 = -(i21 * hx + i22 * hy)
    M11 = d1 + 2.0 * x1 * cb1
    M13 = z1 + x1 * cb1
    M33 = z1
    M22 = d2 + 2.0 * x2 * cb2
    M24 = z2 + x2 * cb2
    M44 = z2
    # w = M (R_dot q_dot) + C rho_dot, with R_dot q_dot = [0, 0, bb1, bb2]
    u1 = M13 * bb1 + (-x1 * sb1 * bd1) * qd[0] + (-x1 * sb1 * w1) * bd1
    u3 = M33 * bb1 + (x1 * sb1 * qd[0]) * qd[0]
    u2 = M24 * bb2 + (-x2 * sb2 * bd2) * qd[1] + (-x2 * sb2 * w2) * bd2
    u4 = M44 * bb2 + (x2 * sb2 * qd[1]) * qd[1]
    # Mr = R^T M R
    m11 = M11 + 2.0 * M13 * jr11 + M33 * jr11 * jr11 + M44 * jr21 * jr21
    m22 = M22 + 2.0 * M24 * jr22 + M44 * jr22 * jr22 + M33 * jr12 * jr12
    m12 = M13 * jr12 + M33 * jr11 * jr12 + M24 * jr21 + M44 * jr21 * jr22
    f = friction_kernel(qd, fric, smooth)
    r1 = tau[0] - f[0] - (u1 + jr11 * u3 + jr21 * u4)
    r2 = tau[1] - f[1] - (u2 + jr12 * u3 + jr22 * u4)
    detm = m11 * m22 - m12 * m12
    qdd[0] = (m22 * r1 - m12 * r2) / detm
    qdd[1] = (m11 * r2 - m12 * r1) / detm
    return OK, qdd


@njit(cache=True)
def regressor_kernel(buf, off, chid_r, chidd_r, aux, coulomb_eps):
    """Y (2x10) of Ms chidd_r + Cs chid_r + fs = Y theta, theta as in 4.6.5.

    Column k is S^T (M_k a + C_k(rho_dot) v) with a = S chidd_r + S_dot chid_r and
    v = S chid_r, where M_k, C_k are the coefficient matrices of parameter k; the
    friction columns are J_A^{-T} (q_dot_i e_i) and J_A^{-T} (sign(q_dot_i) e_i).
    """
    S = mat(buf, off, SS, 4, 2)
    Sd = mat(buf, off, SD, 4, 2)
    rho = vec(buf, off, RHO, 4)
    rho_dot = vec(buf, off, RHOD, 4)
    a = np.zeros(4)
    v = np.zeros(4)
    for i in range(4):
        a[i] = S[i, 0] * chidd_r[0] + S[i, 1] * chidd_r[1] + Sd[i, 0] * chid_r[0] + Sd[i, 1] * chid_r[1]
        v[i] = S[i, 0] * chid_r[0] + S[i, 1] * chid_r[1]
    Y = np.zeros((2, 10))
    for leg in range(2):
        iq = leg          # row of q_i in rho
        ib = 2 + leg      # row of beta_i
        cb = math.cos(rho[ib])
        sb = math.sin(rho[ib])
        qdi = rho_dot[iq]
        bdi = rho_dot[ib]
        # generalized forces on (q_i, beta_i) per unit of each parameter
        fd_q = a[iq]                                   # delta_i: M_qq
        fz_q = a[ib]                                   # zeta_i:  M_qb = M_bq = M_bb
        fz_b = a[iq] + a[ib]
        fx_q = 2.0 * cb * a[iq] + cb * a[ib] - sb * bdi * v[iq] - sb * (qdi + bdi) * v[ib]
        fx_b = cb * a[iq] + sb * qdi * v[iq]          # xi_i
        sg = coulomb_sign(qdi, coulomb_eps)
        for r in range(2):
            Y[r, 0 + leg] = S[iq, r] * fd_q
            Y[r, 2 + leg] = S[iq, r] * fz_q + S[ib, r] * fz_b
            Y[r, 4 + leg] = S[iq, r] * fx_q + S[ib, r] * fx_b
            Y[r, 6 + leg] = S[iq, r] * qdi
            Y[r, 8 + leg] = S[iq, r] * sg
    return Y
