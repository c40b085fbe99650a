"""State kernels of the 2-DOF arm (the layout contract of :mod:`robot_models.layout`)."""
from __future__ import annotations

import math

import numpy as np

from ..._jit import njit
from ...base import BAD_INPUT
from ...layout import CHI, CHID, CS, GS, JA as JA_, JAI, MARG, MS, Q, QD, RHO, RHOD, SD, SS, make_offsets, mat
from ...projection import matmul, matvec, project
from ...util import finite as _finite
from ..common import NUMERICAL_FLOOR, OK, SINGULAR
from .dynamics import _s2_MCg
from .kinematics import _s2_ik, _s2_jac

#: state-buffer layout: n = m = 2 with one margin
OFF2 = make_offsets(2, 2, 1)


@njit(cache=True)
def _s2_fill(q, vel, vel_is_joint, aux, out):
    """Every term of the state at joints q into ``out`` (layout OFF2).

    aux = [elbow, l1, l2, a1, a2, b, g1, g2].  vel is q_dot (vel_is_joint) or chi_dot.
    Returns OK or SINGULAR (then q, chi and the margin are written, the rest is zero)."""
    l1, l2 = aux[1], aux[2]
    out[:] = 0.0
    zero = np.zeros(2)
    chi, J, _ = _s2_jac(q, zero, l1, l2)
    for i in range(2):
        out[OFF2[Q] + i] = q[i]
        out[OFF2[RHO] + i] = q[i]
        out[OFF2[CHI] + i] = chi[i]
    s2 = math.sin(q[1])
    out[OFF2[MARG]] = abs(s2)
    if abs(s2) < NUMERICAL_FLOOR:
        return SINGULAR
    det = l1 * l2 * s2                        # det J_A
    Ji = np.empty((2, 2))
    Ji[0, 0] = J[1, 1] / det
    Ji[0, 1] = -J[0, 1] / det
    Ji[1, 0] = -J[1, 0] / det
    Ji[1, 1] = J[0, 0] / det
    if vel_is_joint:
        qd = vel.copy()
        chid = matvec(J, qd)
    else:
        chid = vel.copy()
        qd = matvec(Ji, chid)
    _, _, Jd = _s2_jac(q, qd, l1, l2)
    Sd = -matmul(matmul(Ji, Jd), Ji)
    M, C, g = _s2_MCg(q, qd, aux[3:8])
    Ms, Cs, gs = project(Ji, Sd, M, C, g)
    for i in range(2):
        out[OFF2[QD] + i] = qd[i]
        out[OFF2[RHOD] + i] = qd[i]
        out[OFF2[CHID] + i] = chid[i]
        out[OFF2[GS] + i] = gs[i]
    mat(out, OFF2, JA_, 2, 2)[:, :] = J
    mat(out, OFF2, JAI, 2, 2)[:, :] = Ji
    mat(out, OFF2, SS, 2, 2)[:, :] = Ji
    mat(out, OFF2, SD, 2, 2)[:, :] = Sd
    mat(out, OFF2, MS, 2, 2)[:, :] = Ms
    mat(out, OFF2, CS, 2, 2)[:, :] = Cs
    return OK


@njit(cache=True)
def s2_state_kernel(q, qd, aux, out):
    """State from measured motor angles (layout contract)."""
    if not (_finite(q) and _finite(qd)):
        return BAD_INPUT
    return _s2_fill(q, qd, True, aux, out)


@njit(cache=True)
def s2_terms_kernel(rho, chi, vel, vel_is_joint, aux, out):
    """State at configuration rho = q (layout contract); chi follows from q."""
    return _s2_fill(rho, vel, vel_is_joint, aux, out)


@njit(cache=True)
def s2_pose_kernel(chi, chid, aux, out):
    """State at pose chi (inverse kinematics in elbow mode aux[0])."""
    if not (_finite(chi) and _finite(chid)):
        return BAD_INPUT
    code, q1, q2 = _s2_ik(chi[0], chi[1], aux[0], aux[1], aux[2])
    if code != OK:
        out[:] = 0.0
        return code
    return _s2_fill(np.array([q1, q2]), chid, False, aux, out)
