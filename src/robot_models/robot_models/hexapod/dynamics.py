"""Dynamics of the Hexapod: non-minimal model, regressor and joint-space plant.

The thesis takes M, C, g from its reference [24], which is not available, so the
non-minimal model is built here as a sum over rigid bodies (19 of the thesis's 25;
the rest are lumped):

* platform (with the three S-joint housings lumped into it): mass, CoM on the Z_F axis
  ``com_below_F`` under r_F, inertia axisymmetric about Z_F (threefold symmetry);
* six legs (rod + U-joint upper yoke + ball end lumped): CoM ``leg_com_from_U`` from D_j
  along the leg, inertia axisymmetric about the leg axis.  The leg rotation is
  ``R_Ti Rx(phi_i) Rz(-+alpha_i)`` (figure 5.3), ``sin alpha_i = qbar_i / (2 L)``, so
  ``omega = phi_i_dot X_Ti -+ (qbar_i_dot / (2 h_i)) t_i``;
* six carriages (the P-U links) with the lower U yoke, plus the motor rotor and lead
  screw reflected through the transmission, ``J_rotor (2 pi / lead)^2``: pure
  translation along the rail;
* six U-joint crosses: translate with the carriage, rotate by phi_i about X_Ti.

``M = sum_b Jv^T m Jv + Jw^T I_b Jw``, ``C = sum_b Jv^T m Jv_dot + Jw^T (I_b Jw_dot +
S(omega_b) I_b Jw)`` (so M_dot - 2 C is skew along the motion), ``g = -sum_b m Jv^T g0``
with g0 = (0, 0, -gravity).  Projected with S (pose space, the controllers) and with R
(joint space, the plant); friction is viscous + Coulomb per rail.  Linear
parametrization: M, C and g are linear in the eight mass and inertia parameters
(``Hexapod.theta``, CoM offsets and geometry fixed), friction in its viscous and
Coulomb coefficients, so the adaptive law runs with the 20-parameter ``regressor_kernel``.
"""
from __future__ import annotations

import numpy as np

from .._jit import njit
from ..base import BAD_INPUT
from ..friction import friction_kernel
from ..layout import RHO, RHOD, SD, SS, mat, vec
from ..projection import inverse_small, row_dot, solve_small
from ..util import coulomb_sign
from ..util import finite as _finite
from .kinematics import (_SQ3, _XR, OK, SINGULAR, _constraint_jacobian, _cross, _dk_solve, _leg_buffers, _leg_rates,
                         _legs, _platform)
from .parameters import (I_DC, I_FRIC, I_GRAV, I_GUESS, I_H, I_ILA, I_ILT, I_IPA, I_IPT, I_IU, I_L, I_LCL, I_LP, I_MC,
                         I_ML, I_MP, I_SMOOTH)


#: the columns of rho each leg's bodies touch: q_{2i}, q_{2i+1}, phi_i (the 3x3 blocks of M)
_LEG_COLS = np.array([[0, 1, 6], [2, 3, 7], [4, 5, 8]], dtype=np.int64)
_ALL_COLS = np.arange(9, dtype=np.int64)


@njit(cache=True)
def _acc_body(M, C, g, cols, Jv, Jvd, Jw, Jwd, m, Iw, w, mg, V, B, wk):
    """Add one rigid body to M, C, g (columns ``cols`` of rho); ``wk`` (3, 3, 9) scratch.

    With V empty, C is the matrix (dense form).  With V, B (9,), C is not formed
    (pass it empty): g receives the whole bias ``M B + C V + g`` as the generalized
    force of the body's acceleration terms, Jv^T m (Jvd V + Jv B) + Jw^T (I (Jwd V +
    Jw B) + omega x (I Jw V)), and M is the same."""
    k = cols.shape[0]
    IJ = wk[0]
    IJd = wk[1]
    WIJ = wk[2]
    vector = V.shape[0] != 0
    for r in range(3):
        for b in range(k):
            a1 = 0.0
            for s in range(3):
                a1 += Iw[r, s] * Jw[s, b]
            IJ[r, b] = a1
    if vector:
        # body accelerations lin (WIJ[:, 0]), alpha (WIJ[:, 1]), omega_J = Jw V (WIJ[:, 2])
        for r in range(3):
            lin = 0.0
            al = 0.0
            u = 0.0
            for a in range(k):
                ga = cols[a]
                lin += Jvd[r, a] * V[ga] + Jv[r, a] * B[ga]
                al += Jwd[r, a] * V[ga] + Jw[r, a] * B[ga]
                u += Jw[r, a] * V[ga]
            WIJ[r, 0] = m * lin
            WIJ[r, 1] = al
            WIJ[r, 2] = u
        WIJ[2, 0] += mg
        for r in range(3):         # I alpha (IJd[:, 0]) and I omega_J (IJd[:, 1])
            IJd[r, 0] = Iw[r, 0] * WIJ[0, 1] + Iw[r, 1] * WIJ[1, 1] + Iw[r, 2] * WIJ[2, 1]
            IJd[r, 1] = Iw[r, 0] * WIJ[0, 2] + Iw[r, 1] * WIJ[1, 2] + Iw[r, 2] * WIJ[2, 2]
        IJd[0, 2] = IJd[0, 0] + w[1] * IJd[2, 1] - w[2] * IJd[1, 1]     # body torque
        IJd[1, 2] = IJd[1, 0] + w[2] * IJd[0, 1] - w[0] * IJd[2, 1]
        IJd[2, 2] = IJd[2, 0] + w[0] * IJd[1, 1] - w[1] * IJd[0, 1]
        for a in range(k):
            ga = cols[a]
            g[ga] += (Jv[0, a] * WIJ[0, 0] + Jv[1, a] * WIJ[1, 0] + Jv[2, a] * WIJ[2, 0]
                      + Jw[0, a] * IJd[0, 2] + Jw[1, a] * IJd[1, 2] + Jw[2, a] * IJd[2, 2])
            for b in range(k):
                mv = 0.0
                mw = 0.0
                for r in range(3):
                    mv += Jv[r, a] * Jv[r, b]
                    mw += Jw[r, a] * IJ[r, b]
                M[ga, cols[b]] += m * mv + mw
        return
    for r in range(3):
        for b in range(k):
            a2 = 0.0
            for s in range(3):
                a2 += Iw[r, s] * Jwd[s, b]
            IJd[r, b] = a2
    # omega x (I Jw)
    for b in range(k):
        WIJ[0, b] = w[1] * IJ[2, b] - w[2] * IJ[1, b]
        WIJ[1, b] = w[2] * IJ[0, b] - w[0] * IJ[2, b]
        WIJ[2, b] = w[0] * IJ[1, b] - w[1] * IJ[0, b]
    for a in range(k):
        ga = cols[a]
        g[ga] += mg * Jv[2, a]
        for b in range(k):
            gb = cols[b]
            mv = 0.0
            cv = 0.0
            mw = 0.0
            cw = 0.0
            for r in range(3):
                mv += Jv[r, a] * Jv[r, b]
                cv += Jv[r, a] * Jvd[r, b]
                mw += Jw[r, a] * IJ[r, b]
                cw += Jw[r, a] * (IJd[r, b] + WIJ[r, b])
            M[ga, gb] += m * mv + mw
            C[ga, gb] += m * cv + cw


@njit(cache=True)
def _axisym(e, It, Ia, Iw):
    """World inertia It (1 - e e^T) + Ia e e^T of a body axisymmetric about unit e, into Iw."""
    d = Ia - It
    for r in range(3):
        for s in range(3):
            Iw[r, s] = d * e[r] * e[s] + (It if r == s else 0.0)


@njit(cache=True)
def _dynamics(rhod, P, N, T, sc, JP, Pd, JPd, rs, p):
    """Non-minimal M (9, 9), C (9, 9) and g (9) as a sum over the rigid bodies."""
    M = np.zeros((9, 9))
    C = np.zeros((9, 9))
    g = np.zeros(9)
    none = np.empty(0)
    _body_sum(rhod, P, N, T, sc, JP, Pd, JPd, rs, p, none, none, M, C, g)
    return M, C, g


@njit(cache=True)
def _dynamics_bias(rhod, P, N, T, sc, JP, Pd, JPd, rs, p, B):
    """M (9, 9) and the bias M B + C rho_dot + g (9) without forming C (the plant)."""
    M = np.zeros((9, 9))
    h = np.zeros(9)
    _body_sum(rhod, P, N, T, sc, JP, Pd, JPd, rs, p, rhod, B, M, np.empty((0, 0)), h)
    return M, h


@njit(cache=True)
def _body_sum(rhod, P, N, T, sc, JP, Pd, JPd, rs, p, V, B, M, C, g):
    """Add every rigid body into M, C, g (:func:`_acc_body`'s dense or bias form)."""
    L = p[I_L]
    LP = p[I_LP]
    H = p[I_H]
    grav = p[I_GRAV]
    # ---- carriages (+ rotor reflected) and U-joint crosses
    for j in range(6):
        M[j, j] += p[I_MC]
    for i in range(3):
        M[6 + i, 6 + i] += 2.0 * p[I_IU]
    if V.shape[0] != 0:
        for i in range(3):
            g[6 + i] += 2.0 * p[I_IU] * B[6 + i]
        for j in range(6):
            g[j] += p[I_MC] * B[j]
    # one allocation for the work arrays (each numba allocation costs ~50 ns)
    wk = np.empty((3, 3, 9))
    mats = np.zeros((15, 3, 9))
    vecs = np.empty((12, 3))
    # ---- legs
    ml = p[I_ML]
    kap = p[I_LCL] / L
    Jv = mats[10, :, :3]
    Jvd = mats[11, :, :3]
    Jw = mats[12, :, :3]
    Jwd = mats[13, :, :3]
    Iw = mats[14, :, :3]
    e = vecs[0]
    w = vecs[1]
    # a body group without mass and inertia adds nothing (the regressor's unit-parameter calls)
    legs_on = ml != 0.0 or p[I_ILT] != 0.0 or p[I_ILA] != 0.0
    for i in range(3 if legs_on else 0):
        cols = _LEG_COLS[i]
        qbar = sc[i, 1]
        h = sc[i, 2]
        qbd, hd, phd = rs[i, 0], rs[i, 1], rs[i, 2]
        for side in range(2):
            sg = -1.0 if side == 0 else 1.0      # leg from D_{2i-2} (-alpha) or D_{2i-1}
            for k in range(3):
                x = _XR[i, k]
                n = N[i, k]
                t = T[i, k]
                for col in range(3):
                    Jv[k, col] = kap * JP[i, k, col]
                    Jvd[k, col] = kap * JPd[i, k, col]
                if side == 0:
                    Jv[k, 0] -= (1.0 - kap) * x
                else:
                    Jv[k, 1] += (1.0 - kap) * x
                Jw[k, 0] = sg * t / (2.0 * h)
                Jw[k, 1] = Jw[k, 0]
                Jw[k, 2] = x
                Jwd[k, 0] = sg * (-phd * n / (2.0 * h) - hd * t / (2.0 * h * h))
                Jwd[k, 1] = Jwd[k, 0]
                Jwd[k, 2] = 0.0
                e[k] = (-sg * 0.5 * qbar * x + h * n) / L
                w[k] = phd * x + sg * qbd / (2.0 * h) * t
            _axisym(e, p[I_ILT], p[I_ILA], Iw)
            _acc_body(M, C, g, cols, Jv, Jvd, Jw, Jwd, ml, Iw, w, ml * grav, V, B, wk)
    # ---- platform
    mp = p[I_MP]
    if mp == 0.0 and p[I_IPT] == 0.0 and p[I_IPA] == 0.0:
        return
    cx = 2.0 / (_SQ3 * LP)
    cz = 2.0 / (_SQ3 * LP * LP)
    Jx = mats[0]
    Jy = mats[1]
    Jz = mats[2]
    Jxd = mats[3]
    Jyd = mats[4]
    Jzd = mats[5]
    Jvp = mats[6]
    Jvpd = mats[7]
    wx = (-cx, 0.5 * cx, 0.5 * cx)
    wy = (0.0, -1.0 / LP, 1.0 / LP)
    a = vecs[2]
    ad = vecs[3]
    col3 = vecs[4]
    tmp = vecs[5]
    for i in range(3):
        j = (i + 1) % 3
        kk = (i + 2) % 3
        for k in range(3):
            a[k] = P[kk, k] - P[j, k]          # Jz block of leg i: cz S(P_k - P_j) J_Pi
            ad[k] = Pd[kk, k] - Pd[j, k]
        for col in range(3):
            gcol = 2 * i + col if col < 2 else 6 + i
            for k in range(3):
                Jvp[k, gcol] += JP[i, k, col] / 3.0
                Jvpd[k, gcol] += JPd[i, k, col] / 3.0
                Jx[k, gcol] += wx[i] * JP[i, k, col]
                Jxd[k, gcol] += wx[i] * JPd[i, k, col]
                Jy[k, gcol] += wy[i] * JP[i, k, col]
                Jyd[k, gcol] += wy[i] * JPd[i, k, col]
                col3[k] = JP[i, k, col]
            _cross(a, col3, tmp)
            for k in range(3):
                Jz[k, gcol] += cz * tmp[k]
            _cross(ad, col3, tmp)
            for k in range(3):
                Jzd[k, gcol] += cz * tmp[k]
            for k in range(3):
                col3[k] = JPd[i, k, col]
            _cross(a, col3, tmp)
            for k in range(3):
                Jzd[k, gcol] += cz * tmp[k]
    R, _ = _platform(P, LP, H)
    lz = H - p[I_DC]                               # CoM above the P-triangle centroid
    for k in range(3):
        for c in range(9):
            Jvp[k, c] += lz * Jz[k, c]
            Jvpd[k, c] += lz * Jzd[k, c]
    # frame rates e_dot = J_e rho_dot
    exd = vecs[6]
    eyd = vecs[7]
    ezd = vecs[8]
    for k in range(3):
        exd[k] = 0.0
        eyd[k] = 0.0
        ezd[k] = 0.0
        for c in range(9):
            exd[k] += Jx[k, c] * rhod[c]
            eyd[k] += Jy[k, c] * rhod[c]
            ezd[k] += Jz[k, c] * rhod[c]
    # omega = 1/2 [S(x) Jx + S(y) Jy + S(z) Jz] rho_dot   (5.34, 5.38)
    Jwp = mats[8]
    Jwpd = mats[9]
    ex = vecs[9]
    ey = vecs[10]
    ez = vecs[11]
    for k in range(3):
        ex[k] = R[k, 0]
        ey[k] = R[k, 1]
        ez[k] = R[k, 2]
    for c in range(9):
        for (ev, evd, Je, Jed) in ((ex, exd, Jx, Jxd), (ey, eyd, Jy, Jyd), (ez, ezd, Jz, Jzd)):
            for k in range(3):
                col3[k] = Je[k, c]
            _cross(ev, col3, tmp)
            for k in range(3):
                Jwp[k, c] += 0.5 * tmp[k]
            _cross(evd, col3, tmp)
            for k in range(3):
                Jwpd[k, c] += 0.5 * tmp[k]
            for k in range(3):
                col3[k] = Jed[k, c]
            _cross(ev, col3, tmp)
            for k in range(3):
                Jwpd[k, c] += 0.5 * tmp[k]
    wp = vecs[0]
    for k in range(3):
        wp[k] = 0.0
        for c in range(9):
            wp[k] += Jwp[k, c] * rhod[c]
    Iw = mats[14, :, :3]
    _axisym(ez, p[I_IPT], p[I_IPA], Iw)
    _acc_body(M, C, g, _ALL_COLS, Jvp, Jvpd, Jwp, Jwpd, mp, Iw, wp, mp * grav, V, B, wk)


#: aux entries the dynamics are linear in (with the CoM offsets, geometry and gravity fixed)
LIN_PARAMS = np.array([I_MP, I_IPT, I_IPA, I_ML, I_ILT, I_ILA, I_MC, I_IU], dtype=np.int64)
N_THETA = 8 + 12


@njit(cache=True)
def regressor_kernel(buf, off, chid_r, chidd_r, aux, coulomb_eps):
    """Y (6, 20) with Ms chidd_r + Cs chid_r + gs + fs = Y theta (:meth:`Hexapod.theta`).

    M, C and g are sums over the bodies of terms linear in each body's mass and
    inertia, so column k is S^T (M_k a + C_k v + g_k) with a = S chidd_r + S_dot chid_r,
    v = S chid_r and M_k, C_k, g_k the non-minimal model with parameter k set to 1 and
    the other seven to 0 (C at the measured rho_dot, as in the Slotine-Li law).  The
    friction columns are S^T (q_dot_i e_i) and S^T (sign(q_dot_i) e_i) (symmetric
    friction: theta holds fv_pos, fc_pos)."""
    Y = np.zeros((6, N_THETA))
    S = mat(buf, off, SS, 9, 6)
    Sd = mat(buf, off, SD, 9, 6)
    rho = vec(buf, off, RHO, 9)
    rhod = vec(buf, off, RHOD, 9).copy()
    q = rho[:6].copy()
    phi = rho[6:].copy()
    P, N, T, sc, JP = _leg_buffers()
    if _legs(q, phi, aux, P, N, T, sc, JP) != OK:
        return Y
    Pd = np.empty((3, 3))
    JPd = np.empty((3, 3, 3))
    rs = np.empty((3, 4))
    _leg_rates(rhod, N, T, sc, JP, Pd, JPd, rs)
    a = np.zeros(9)
    for r in range(9):
        for c in range(6):
            a[r] += S[r, c] * chidd_r[c] + Sd[r, c] * chid_r[c]
    v = np.zeros(9)
    for r in range(9):
        v[r] = row_dot(S, r, chid_r)
    pk = aux.copy()
    for k in range(LIN_PARAMS.shape[0]):
        for j in range(LIN_PARAMS.shape[0]):
            pk[LIN_PARAMS[j]] = 1.0 if j == k else 0.0
        M, C, g = _dynamics(rhod, P, N, T, sc, JP, Pd, JPd, rs, pk)
        for r in range(9):
            w = g[r]
            for c in range(9):
                w += M[r, c] * a[c] + C[r, c] * v[c]
            for i in range(6):
                Y[i, k] += S[r, i] * w
    n_lin = LIN_PARAMS.shape[0]
    for j in range(6):
        sgn = coulomb_sign(rhod[j], coulomb_eps)
        for i in range(6):
            Y[i, n_lin + j] = S[j, i] * rhod[j]
            Y[i, n_lin + 6 + j] = S[j, i] * sgn
    return Y


@njit(cache=True)
def accel_kernel(q, qd, tau, sim_aux):
    """Forward dynamics of the joint-space model with friction: (code, q_ddot).

    ``Mr q_dd + R^T (M R_dot q_dot + C rho_dot + g) + f(q_dot) = tau`` with
    R = [I; J_R], J_R = -(d gamma/d phi)^{-1} d gamma/d q (5.44) and R_dot q_dot =
    [0; -(d gamma/d phi)^{-1} D_dot rho_dot].  phi comes from a Newton-Raphson solve
    warm-started from sim_aux[I_GUESS:], which is updated in place."""
    qdd = np.zeros(6)
    if not (_finite(q) and _finite(qd) and _finite(tau)):
        return BAD_INPUT, qdd
    p = sim_aux
    guess = sim_aux[I_GUESS:I_GUESS + 3]
    phi = np.empty(3)
    code, _, _ = _dk_solve(q, p, guess, phi)
    if code != OK:
        return code, qdd
    for i in range(3):
        guess[i] = phi[i]
    P, N, T, sc, JP = _leg_buffers()
    _legs(q, phi, p, P, N, T, sc, JP)
    D = np.empty((3, 9))
    _constraint_jacobian(P, JP, D)
    okd, Di = inverse_small(D[:, 6:].copy())
    if not okd:
        return SINGULAR, qdd
    JR = np.zeros((3, 6))
    for r in range(3):
        for c in range(6):
            acc = 0.0
            for k in range(3):
                acc -= Di[r, k] * D[k, c]
            JR[r, c] = acc
    rhod = np.empty(9)
    for c in range(6):
        rhod[c] = qd[c]
    for r in range(3):
        rhod[6 + r] = row_dot(JR, r, qd)
    Pd = np.empty((3, 3))
    JPd = np.empty((3, 3, 3))
    rs = np.empty((3, 4))
    _leg_rates(rhod, N, T, sc, JP, Pd, JPd, rs)
    # D_dot rho_dot: gamma_dd = 2 |d_dot|^2 + 2 d . (a_j - a_i), a_i = JPd_i rho_dot_i
    aP = np.zeros((3, 3))
    for i in range(3):
        for k in range(3):
            aP[i, k] = (JPd[i, k, 0] * rhod[2 * i] + JPd[i, k, 1] * rhod[2 * i + 1]
                        + JPd[i, k, 2] * rhod[6 + i])
    Ddr = np.empty(3)
    for c in range(3):
        j = (c + 1) % 3
        acc = 0.0
        for k in range(3):
            dd = Pd[j, k] - Pd[c, k]
            acc += 2.0 * dd * dd + 2.0 * (P[j, k] - P[c, k]) * (aP[j, k] - aP[c, k])
        Ddr[c] = acc
    bb = np.empty(3)
    for r in range(3):
        bb[r] = -(Di[r, 0] * Ddr[0] + Di[r, 1] * Ddr[1] + Di[r, 2] * Ddr[2])
    # w = M [0; bb] + C rho_dot + g, C never formed
    Rdq = np.zeros(9)
    for r in range(3):
        Rdq[6 + r] = bb[r]
    M, wv = _dynamics_bias(rhod, P, N, T, sc, JP, Pd, JPd, rs, p, Rdq)
    # MR = M R (9x6),  Mr = R^T M R
    MR = np.empty((9, 6))
    for r in range(9):
        for c in range(6):
            acc = M[r, c]
            for k in range(3):
                acc += M[r, 6 + k] * JR[k, c]
            MR[r, c] = acc
    Mr = np.empty((6, 6))
    rhs = np.empty(6)
    fric = sim_aux[I_FRIC:I_FRIC + 24].copy().reshape((6, 4))
    f = friction_kernel(qd, fric, sim_aux[I_SMOOTH])
    for r in range(6):
        acc = wv[r]
        for k in range(3):
            acc += JR[k, r] * wv[6 + k]
        rhs[r] = tau[r] - f[r] - acc
        for c in range(6):
            acc2 = MR[r, c]
            for k in range(3):
                acc2 += JR[k, r] * MR[6 + k, c]
            Mr[r, c] = acc2
    ok, x = solve_small(Mr, rhs)
    if not ok:
        return SINGULAR, qdd
    return OK, x
