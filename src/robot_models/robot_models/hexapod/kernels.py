"""State kernels of the Hexapod (the layout contract of :mod:`robot_models.layout`).

:func:`_fill` writes every term of one sample into the state buffer: the rows of
S = [J_A^{-1}; J_S] and their exact time derivative, J_A by one 6x6 inversion, the
singularity margins and the dynamics projected with S.  :func:`state_kernel` (measured
joints, warm-started direct kinematics), :func:`pose_kernel` (a pose, inverse
kinematics) and :func:`terms_kernel` (a known configuration) call it.
"""
from __future__ import annotations

import math

import numpy as np

from .._jit import njit
from ..base import BAD_INPUT
from ..layout import CHI, CHID, CS, GS, JA as JA_, JAI, MARG, MS, Q, QD, RHO, RHOD, SD, SS, make_offsets, mat, vec
from ..projection import inverse_small, project, row_dot
from ..util import finite as _finite
from .dynamics import _dynamics
from .kinematics import (_SQ3, _XR, NUMERICAL_FLOOR, OK, SINGULAR, _constraint_jacobian, _cross, _dk_solve, _euler_zyx,
                         _ik, _leg_buffers, _leg_rates, _legs, _platform)
from .parameters import I_GUESS, I_H, I_LP

#: state-buffer layout: n = 6, m = 9, three singularity measures
MARGIN_NAMES = ("cos_mu", "inv_cond_JA", "inv_cond_Dphi")
OFF = make_offsets(6, 9, len(MARGIN_NAMES))


@njit(cache=True)
def _frob(A):
    acc = 0.0
    for i in range(A.shape[0]):
        for j in range(A.shape[1]):
            acc += A[i, j] * A[i, j]
    return math.sqrt(acc)


@njit(cache=True)
def _s_rows(P, N, T, sc, rF, Tm, S, avec, rvec):
    """Rows of S = [J_A^{-1}; J_S]: [a^T, ((P_i - r_F) x a)^T T_psi] (module docstring);
    also returns the vectors a (avec, 9 x 3) and P_i - r_F (rvec) for S_dot."""
    rxa = np.empty(3)
    for i in range(3):
        h = sc[i, 2]
        kq = 2.0 * h / sc[i, 1]
        for k in range(3):
            rvec[i, k] = P[i, k] - rF[k]
            avec[2 * i, k] = -kq * N[i, k] - _XR[i, k]
            avec[2 * i + 1, k] = -kq * N[i, k] + _XR[i, k]
            avec[6 + i, k] = T[i, k] / h
        for row in (2 * i, 2 * i + 1, 6 + i):
            _cross(rvec[i], avec[row], rxa)
            for k in range(3):
                S[row, k] = avec[row, k]
            for c in range(3):
                S[row, 3 + c] = rxa[0] * Tm[0, c] + rxa[1] * Tm[1, c] + rxa[2] * Tm[2, c]


@njit(cache=True)
def _s_dot_rows(N, T, sc, rs, rvec, avec, Tm, Td, w, Sd):
    """Exact time derivative of the rows of _s_rows (omega = w, T_psi_dot = Td)."""
    ad = np.empty(3)
    rd = np.empty(3)
    t1 = np.empty(3)
    t2 = np.empty(3)
    rxa = np.empty(3)
    for i in range(3):
        qbar = sc[i, 1]
        h = sc[i, 2]
        qbd, hd, phd = rs[i, 0], rs[i, 1], rs[i, 2]
        kq = 2.0 * h / qbar
        kqd = 2.0 * hd / qbar - 2.0 * h * qbd / (qbar * qbar)
        _cross(w, rvec[i], rd)                 # d/dt (P_i - r_F) = omega x (P_i - r_F)
        for row in (2 * i, 2 * i + 1, 6 + i):
            for k in range(3):
                if row == 6 + i:
                    ad[k] = -phd * N[i, k] / h - hd * T[i, k] / (h * h)
                else:
                    ad[k] = -kqd * N[i, k] - kq * phd * T[i, k]
            _cross(rd, avec[row], t1)
            _cross(rvec[i], ad, t2)
            _cross(rvec[i], avec[row], rxa)
            for k in range(3):
                Sd[row, k] = ad[k]
                t1[k] += t2[k]
            for c in range(3):
                Sd[row, 3 + c] = (t1[0] * Tm[0, c] + t1[1] * Tm[1, c] + t1[2] * Tm[2, c]
                                  + rxa[0] * Td[0, c] + rxa[1] * Td[1, c] + rxa[2] * Td[2, c])


@njit(cache=True)
def _fill(q, phi, chi_in, qd_in, chid_in, p, out):
    """Write every term of the state at configuration rho = (q, phi) into ``out``.

    ``chi_in`` (6,) is used as the pose (inverse kinematics); if it is empty the pose is
    computed from rho (5.17, 5.20, ZYX angles).  The velocity is ``qd_in`` (6,) if that
    is not empty, else ``chid_in`` (6,).  (Array sizes rather than bool flags select the
    variants at run time, so numba compiles one specialization, not one per literal.)
    Returns OK or SINGULAR (then rho, chi and the margins are written and the matrices
    are zero)."""
    have_chi = chi_in.shape[0] == 6
    vel_is_joint = qd_in.shape[0] == 6
    vel = qd_in if vel_is_joint else chid_in
    for i in range(out.shape[0]):
        out[i] = 0.0
    LP = p[I_LP]
    H = p[I_H]
    P, N, T, sc, JP = _leg_buffers()
    code = _legs(q, phi, p, P, N, T, sc, JP)
    if code != OK:
        return code
    R, rF = _platform(P, LP, H)
    chi = np.empty(6)
    if have_chi:
        for k in range(6):
            chi[k] = chi_in[k]
    else:
        lam, mu, nu = _euler_zyx(R)
        chi[0] = rF[0]
        chi[1] = rF[1]
        chi[2] = rF[2]
        chi[3] = lam
        chi[4] = mu
        chi[5] = nu
    o = OFF
    for j in range(6):
        out[o[Q] + j] = q[j]
        out[o[RHO] + j] = q[j]
        out[o[CHI] + j] = chi[j]
    for i in range(3):
        out[o[RHO] + 6 + i] = phi[i]
    cl, sl = math.cos(chi[3]), math.sin(chi[3])
    cm, sm = math.cos(chi[4]), math.sin(chi[4])
    Tm = np.zeros((3, 3))              # omega = T_psi psi_dot (5.58)
    Tm[0, 1] = -sl
    Tm[0, 2] = cl * cm
    Tm[1, 1] = cl
    Tm[1, 2] = sl * cm
    Tm[2, 0] = 1.0
    Tm[2, 2] = -sm
    # ---- S = [J_A^{-1}; J_S] row by row
    S = mat(out, o, SS, 9, 6)
    avec = np.empty((9, 3))            # the world vector a of each row
    rvec = np.empty((3, 3))            # P_i - r_F
    _s_rows(P, N, T, sc, rF, Tm, S, avec, rvec)
    # ---- margins
    mg = o[MARG]
    out[mg] = abs(cm)
    D = np.empty((3, 9))
    _constraint_jacobian(P, JP, D)
    Dphi = D[:, 6:].copy()
    okd, Dphi_inv = inverse_small(Dphi)
    out[mg + 2] = 3.0 / (_frob(Dphi) * _frob(Dphi_inv)) if okd else 0.0
    S6 = S[:6, :].copy()
    ell = LP / _SQ3
    for r in range(6):
        for c in range(3, 6):
            S6[r, c] /= ell
    okj, JAs = inverse_small(S6)
    out[mg + 1] = 6.0 / (_frob(S6) * _frob(JAs)) if okj else 0.0
    if not (out[mg] > NUMERICAL_FLOOR and out[mg + 1] > NUMERICAL_FLOOR and out[mg + 2] > NUMERICAL_FLOOR):
        for k in range(o[SS], o[SS + 1]):
            out[k] = 0.0
        return SINGULAR
    JA = mat(out, o, JA_, 6, 6)
    JAi = mat(out, o, JAI, 6, 6)
    for r in range(6):
        for c in range(6):
            JAi[r, c] = S[r, c]
            JA[r, c] = JAs[r, c] / ell if r >= 3 else JAs[r, c]
    # ---- velocities
    qd = vec(out, o, QD, 6)
    chid = vec(out, o, CHID, 6)
    rhod = vec(out, o, RHOD, 9)
    if vel_is_joint:
        for r in range(6):
            qd[r] = vel[r]
        for r in range(6):
            chid[r] = row_dot(JA, r, qd)
    else:
        for r in range(6):
            chid[r] = vel[r]
    for r in range(9):
        rhod[r] = row_dot(S, r, chid)
    if vel_is_joint:
        for r in range(6):
            rhod[r] = qd[r]
    else:
        for r in range(6):
            qd[r] = rhod[r]
    # ---- S_dot: exact time derivative of the rows above
    Pd = np.empty((3, 3))
    JPd = np.empty((3, 3, 3))
    rs = np.empty((3, 4))
    _leg_rates(rhod, N, T, sc, JP, Pd, JPd, rs)
    psid0, psid1 = chid[3], chid[4]
    w = np.zeros(3)
    for k in range(3):
        w[k] = Tm[k, 0] * chid[3] + Tm[k, 1] * chid[4] + Tm[k, 2] * chid[5]
    Td = np.zeros((3, 3))
    Td[0, 1] = -cl * psid0
    Td[0, 2] = -sl * cm * psid0 - cl * sm * psid1
    Td[1, 1] = -sl * psid0
    Td[1, 2] = cl * cm * psid0 - sl * sm * psid1
    Td[2, 2] = -cm * psid1
    Sd = mat(out, o, SD, 9, 6)
    _s_dot_rows(N, T, sc, rs, rvec, avec, Tm, Td, w, Sd)
    # ---- dynamics, projected with S
    M, C, g = _dynamics(rhod, P, N, T, sc, JP, Pd, JPd, rs, p)
    Ms, Cs, gs = project(S, Sd, M, C, g)
    # element loops, not slice assignment: numba 0.68 builds a formatted shape-mismatch
    # error for every broadcast setitem, which costs ~10 s of compile time here
    for r in range(6):
        out[o[GS] + r] = gs[r]
        for c in range(6):
            out[o[MS] + 6 * r + c] = Ms[r, c]
            out[o[CS] + 6 * r + c] = Cs[r, c]
    return OK


@njit(cache=True)
def state_kernel(q, qd, aux, out):
    """State from measured joints (layout contract); warm start phi in aux[I_GUESS:]."""
    if not (_finite(q) and _finite(qd)):
        return BAD_INPUT
    guess = aux[I_GUESS:I_GUESS + 3]
    phi = np.empty(3)
    code, _, _ = _dk_solve(q, aux, guess, phi)
    if code != OK:
        for i in range(out.shape[0]):
            out[i] = 0.0
        return code
    for i in range(3):
        guess[i] = phi[i]
    return _fill(q, phi, np.empty(0), qd, np.empty(0), aux, out)


@njit(cache=True)
def pose_kernel(chi, chid, aux, out):
    """State at pose chi by closed-form inverse kinematics (layout contract)."""
    if not (_finite(chi) and _finite(chid)):
        return BAD_INPUT
    rho = np.empty(9)
    code, _, _, _ = _ik(chi, aux, rho)
    if code != OK:
        for i in range(out.shape[0]):
            out[i] = 0.0
        return code
    q = rho[:6].copy()          # contiguous copies: the same _fill specialization as state_kernel
    phi = rho[6:].copy()
    return _fill(q, phi, chi, np.empty(0), chid, aux, out)


@njit(cache=True)
def terms_kernel(rho, chi, vel, vel_is_joint, aux, out):
    """State at a known configuration rho and pose chi (layout contract; no solve)."""
    if not (_finite(rho) and _finite(chi) and _finite(vel)):
        return BAD_INPUT
    none = np.empty(0)
    q = rho[:6].copy()
    phi = rho[6:].copy()
    if vel_is_joint:
        return _fill(q, phi, chi, vel, none, aux, out)
    return _fill(q, phi, chi, none, vel, aux, out)
