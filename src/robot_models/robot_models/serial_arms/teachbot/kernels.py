"""State kernels of the Teachbot (the layout contract of :mod:`robot_models.layout`)."""
from __future__ import annotations

import math

import numpy as np

from ..._jit import njit
from ...base import BAD_INPUT
from ...layout import CHI, CHID, CS, GS, JA as JA_, JAI, MARG, MS, Q, QD, RHO, RHOD, SD, SS, make_offsets, mat
from ...projection import matmul, matvec, project
from ...util import finite as _finite
from ..common import NUMERICAL_FLOOR, OK, SINGULAR
from .dynamics import _tb_MCg
from .kinematics import _tb_ik, _tb_jac

#: state-buffer layout: n = m = 3 with two margins
OFF3 = make_offsets(3, 3, 2)


@njit(cache=True)
def _tb_fill(q, vel, vel_is_joint, aux, out):
    """Every term of the state at joints q into ``out`` (layout OFF3).

    aux = [shoulder, elbow, d1, a2, a3, I1, m2, ..., g] (see Teachbot.kernel_params)."""
    d1, a2, a3 = aux[2], aux[3], aux[4]
    out[:] = 0.0
    zero = np.zeros(3)
    chi, J, _ = _tb_jac(q, zero, d1, a2, a3)
    for i in range(3):
        out[OFF3[Q] + i] = q[i]
        out[OFF3[RHO] + i] = q[i]
        out[OFF3[CHI] + i] = chi[i]
    s3 = math.sin(q[2])
    c23 = math.cos(q[1] + q[2])
    s23 = math.sin(q[1] + q[2])
    r = a2 * math.cos(q[1]) + a3 * c23
    h = a2 * math.sin(q[1]) + a3 * s23
    out[OFF3[MARG]] = abs(s3)
    out[OFF3[MARG] + 1] = abs(r) / (a2 + a3)
    if abs(s3) < NUMERICAL_FLOOR or abs(r) < NUMERICAL_FLOOR * (a2 + a3):
        return SINGULAR
    c1 = math.cos(q[0])
    s1 = math.sin(q[0])
    den = a2 * a3 * s3                        # det of the planar block; det J_A = r a2 a3 s3
    Ji = np.empty((3, 3))
    Ji[0, 0] = -s1 / r
    Ji[0, 1] = c1 / r
    Ji[0, 2] = 0.0
    Ji[1, 0] = a3 * c23 * c1 / den
    Ji[1, 1] = a3 * c23 * s1 / den
    Ji[1, 2] = a3 * s23 / den
    Ji[2, 0] = -r * c1 / den
    Ji[2, 1] = -r * s1 / den
    Ji[2, 2] = -h / den
    if vel_is_joint:
        qd = vel.copy()
        chid = matvec(J, qd)
    else:
        chid = vel.copy()
        qd = matvec(Ji, chid)
    _, _, Jd = _tb_jac(q, qd, d1, a2, a3)
    Sd = -matmul(matmul(Ji, Jd), Ji)
    M, C, g = _tb_MCg(q, qd, a2, aux[5:17])
    Ms, Cs, gs = project(Ji, Sd, M, C, g)
    for i in range(3):
        out[OFF3[QD] + i] = qd[i]
        out[OFF3[RHOD] + i] = qd[i]
        out[OFF3[CHID] + i] = chid[i]
        out[OFF3[GS] + i] = gs[i]
    mat(out, OFF3, JA_, 3, 3)[:, :] = J
    mat(out, OFF3, JAI, 3, 3)[:, :] = Ji
    mat(out, OFF3, SS, 3, 3)[:, :] = Ji
    mat(out, OFF3, SD, 3, 3)[:, :] = Sd
    mat(out, OFF3, MS, 3, 3)[:, :] = Ms
    mat(out, OFF3, CS, 3, 3)[:, :] = Cs
    return OK


@njit(cache=True)
def tb_state_kernel(q, qd, aux, out):
    """State from measured joints (layout contract)."""
    if not (_finite(q) and _finite(qd)):
        return BAD_INPUT
    return _tb_fill(q, qd, True, aux, out)


@njit(cache=True)
def tb_terms_kernel(rho, chi, vel, vel_is_joint, aux, out):
    """State at configuration rho = q (layout contract); chi follows from q."""
    return _tb_fill(rho, vel, vel_is_joint, aux, out)


@njit(cache=True)
def tb_pose_kernel(chi, chid, aux, out):
    """State at pose chi (inverse kinematics in working mode aux[0:2])."""
    if not (_finite(chi) and _finite(chid)):
        return BAD_INPUT
    code, t1, t2, t3 = _tb_ik(chi[0], chi[1], chi[2], aux[0], aux[1], aux[2], aux[3], aux[4], 0.0)
    if code != OK:
        out[:] = 0.0
        return code
    return _tb_fill(np.array([t1, t2, t3]), chid, False, aux, out)
