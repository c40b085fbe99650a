"""State kernels of the five-bar (the layout contract of :mod:`robot_models.layout`).

:func:`_fill` writes every term of one sample (J_A, S, S_dot, Ms, Cs, margins) into the
state buffer at a known configuration; :func:`state_kernel` (measured joints, direct
kinematics) and :func:`pose_kernel` (a pose, inverse kinematics) solve for the
configuration first.
"""
from __future__ import annotations

import math

import numpy as np

from .._jit import njit
from ..base import BAD_INPUT
from ..layout import CHI, CHID, CS, JA as JA_, JAI, MARG, MS, Q, QD, RHO, RHOD, SD, SS, make_offsets, mat, vec
from ..projection import project
from ..util import finite as _finite
from .dynamics import _MC
from .kinematics import NUMERICAL_FLOOR, OK, SINGULAR, UNREACHABLE, _dk_point, _ik_leg, _passive

#: state-buffer layout: n = 2, m = 4, three singularity measures
OFF = make_offsets(2, 4, 3)


@njit(cache=True)
def _fill(rho, chi, vel, vel_is_joint, aux, out):
    """Write every term of the state at configuration rho into ``out`` (layout OFF).

    vel is q_dot (vel_is_joint) or chi_dot.  Returns OK or SINGULAR; on SINGULAR the
    configuration, pose and margins are written and the matrices are zero.
    """
    l1, l2, l3, l4 = aux[4], aux[5], aux[6], aux[7]
    q1, q2, b1, b2 = rho[0], rho[1], rho[2], rho[3]
    c1 = math.cos(q1)
    s1 = math.sin(q1)
    c2 = math.cos(q2)
    s2 = math.sin(q2)
    ct1 = math.cos(q1 + b1)
    st1 = math.sin(q1 + b1)
    ct2 = math.cos(q2 + b2)
    st2 = math.sin(q2 + b2)
    sb1 = math.sin(b1)
    cb1 = math.cos(b1)
    sb2 = math.sin(b2)
    cb2 = math.cos(b2)
    s21 = st2 * ct1 - ct2 * st1          # sin(theta2 - theta1)
    out[:] = 0.0
    for i in range(4):
        out[OFF[RHO] + i] = rho[i]
    out[OFF[Q]] = q1
    out[OFF[Q] + 1] = q2
    out[OFF[CHI]] = chi[0]
    out[OFF[CHI] + 1] = chi[1]
    mg = OFF[MARG]
    out[mg] = abs(sb1)
    out[mg + 1] = abs(sb2)
    out[mg + 2] = abs(s21)
    if abs(sb1) < NUMERICAL_FLOOR or abs(sb2) < NUMERICAL_FLOOR or abs(s21) < NUMERICAL_FLOOR:
        return SINGULAR
    JA = mat(out, OFF, JA_, 2, 2)
    JAi = mat(out, OFF, JAI, 2, 2)
    # J_A^{-1} (4.60) and its inverse J_A
    JAi[0, 0] = ct1 / (l1 * sb1)
    JAi[0, 1] = st1 / (l1 * sb1)
    JAi[1, 0] = ct2 / (l3 * sb2)
    JAi[1, 1] = st2 / (l3 * sb2)
    JA[0, 0] = l1 * sb1 * st2 / s21
    JA[0, 1] = -l3 * sb2 * st1 / s21
    JA[1, 0] = -l1 * sb1 * ct2 / s21
    JA[1, 1] = l3 * sb2 * ct1 / s21
    qd = vec(out, OFF, QD, 2)
    chid = vec(out, OFF, CHID, 2)
    if vel_is_joint:
        qd[0] = vel[0]
        qd[1] = vel[1]
        chid[0] = JA[0, 0] * qd[0] + JA[0, 1] * qd[1]
        chid[1] = JA[1, 0] * qd[0] + JA[1, 1] * qd[1]
    else:
        chid[0] = vel[0]
        chid[1] = vel[1]
        qd[0] = JAi[0, 0] * chid[0] + JAi[0, 1] * chid[1]
        qd[1] = JAi[1, 0] * chid[0] + JAi[1, 1] * chid[1]
    # absolute distal-link rates from e_perp(theta).P_dot = l_a q_d cos(beta) + l_b theta_d
    thd1 = (-st1 * chid[0] + ct1 * chid[1] - l1 * cb1 * qd[0]) / l2
    thd2 = (-st2 * chid[0] + ct2 * chid[1] - l3 * cb2 * qd[1]) / l4
    bd1 = thd1 - qd[0]
    bd2 = thd2 - qd[1]
    rhod = vec(out, OFF, RHOD, 4)
    rhod[0] = qd[0]
    rhod[1] = qd[1]
    rhod[2] = bd1
    rhod[3] = bd2
    # S = [J_A^{-1}; J_S]  (appendix C.1) and its time derivative
    S = mat(out, OFF, SS, 4, 2)
    Sd = mat(out, OFF, SD, 4, 2)
    S[0, 0] = JAi[0, 0]
    S[0, 1] = JAi[0, 1]
    S[1, 0] = JAi[1, 0]
    S[1, 1] = JAi[1, 1]
    k1 = l1 * l2 * sb1
    k2 = l3 * l4 * sb2
    n1x = l1 * c1 + l2 * ct1
    n1y = l1 * s1 + l2 * st1
    n2x = l3 * c2 + l4 * ct2
    n2y = l3 * s2 + l4 * st2
    S[2, 0] = -n1x / k1
    S[2, 1] = -n1y / k1
    S[3, 0] = -n2x / k2
    S[3, 1] = -n2y / k2
    den1 = l1 * sb1 * sb1
    den2 = l3 * sb2 * sb2
    Sd[0, 0] = (-thd1 * st1 * sb1 - ct1 * cb1 * bd1) / den1
    Sd[0, 1] = (thd1 * ct1 * sb1 - st1 * cb1 * bd1) / den1
    Sd[1, 0] = (-thd2 * st2 * sb2 - ct2 * cb2 * bd2) / den2
    Sd[1, 1] = (thd2 * ct2 * sb2 - st2 * cb2 * bd2) / den2
    nd1x = -l1 * qd[0] * s1 - l2 * thd1 * st1
    nd1y = l1 * qd[0] * c1 + l2 * thd1 * ct1
    nd2x = -l3 * qd[1] * s2 - l4 * thd2 * st2
    nd2y = l3 * qd[1] * c2 + l4 * thd2 * ct2
    Sd[2, 0] = -nd1x / k1 + n1x * cb1 * bd1 / (k1 * sb1)
    Sd[2, 1] = -nd1y / k1 + n1y * cb1 * bd1 / (k1 * sb1)
    Sd[3, 0] = -nd2x / k2 + n2x * cb2 * bd2 / (k2 * sb2)
    Sd[3, 1] = -nd2y / k2 + n2y * cb2 * bd2 / (k2 * sb2)
    M, C = _MC(rho, rhod, aux[8:14])
    Ms, Cs, _ = project(S, Sd, M, C, np.zeros(4))
    mat(out, OFF, MS, 2, 2)[:, :] = Ms
    mat(out, OFF, CS, 2, 2)[:, :] = Cs
    return OK


@njit(cache=True)
def state_kernel(q, qd, aux, out):
    """State from measured joints in assembly mode aux[0] (layout contract)."""
    if not (_finite(q) and _finite(qd)):
        return BAD_INPUT
    g = aux[3:8]
    code, x, y = _dk_point(q[0], q[1], aux[0], g)
    if code != OK:
        out[:] = 0.0
        return code
    b1, b2 = _passive(q[0], q[1], x, y, g)
    rho = np.array([q[0], q[1], b1, b2])
    return _fill(rho, np.array([x, y]), qd, True, aux, out)


@njit(cache=True)
def pose_kernel(chi, chid, aux, out):
    """State at pose chi (inverse kinematics in working mode aux[1:3])."""
    if not (_finite(chi) and _finite(chid)):
        return BAD_INPUT
    g = aux[3:8]
    c1, q1, _ = _ik_leg(chi[0], chi[1], aux[1], g[1], g[2], -g[0])
    c2, q2, _ = _ik_leg(chi[0], chi[1], aux[2], g[3], g[4], g[0])
    if c1 != OK or c2 != OK:
        out[:] = 0.0
        return UNREACHABLE
    b1, b2 = _passive(q1, q2, chi[0], chi[1], g)
    return _fill(np.array([q1, q2, b1, b2]), chi, chid, False, aux, out)
