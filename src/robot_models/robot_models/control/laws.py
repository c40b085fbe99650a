"""Compiled pose-space control laws: the one implementation of each law.

:mod:`robot_models.control.controllers` wraps these for Python callers (the ROS controller
node, tests); :mod:`robot_models.simulation.engine` calls them from the compiled closed-loop
simulator.  The equations and the choice between the thesis's variants are
documented in :mod:`robot_models.control.controllers`.

Gains are packed as ``K[5, n, n] = [Kp, Kv, Ki, Lambda, Kd]`` (unused ones zero).
"""
from __future__ import annotations

import math

import numpy as np

from .._jit import njit
from ..layout import CHI, CHID, CS, GS, JA, MARG, MS, mat, vec
from ..projection import row_dot

PD, PID, PD_PRECOMPENSATION, PD_PLUS, PD_COMPENSATION, COMPUTED_TORQUE, ADAPTIVE = range(7)
LAW_IDS = {"pd": PD, "pid": PID, "pd_precompensation": PD_PRECOMPENSATION, "pd_plus": PD_PLUS,
           "pd_compensation": PD_COMPENSATION, "computed_torque": COMPUTED_TORQUE, "adaptive": ADAPTIVE}
NONFINITE = 100       # control_step status: the effort came out NaN/Inf
NEAR_SINGULAR = 101   # control_step status: a singularity measure is below margin_stop


@njit(cache=True)
def pose_errors(buf, off, n, ref, angular, err):
    """err[:n] = chi_d - chi (angles wrapped to (-pi, pi]), err[n:] = chi_dot_d - chi_dot."""
    chi = vec(buf, off, CHI, n)
    chid = vec(buf, off, CHID, n)
    for i in range(n):
        e = ref[i] - chi[i]
        if angular[i]:
            e = (e + math.pi) % (2.0 * math.pi) - math.pi
        err[i] = e
        err[n + i] = ref[n + i] - chid[i]


@njit(cache=True)
def reference_motion(ref, err, Lam, n, out):
    """Slotine-Li reference motion: out = [chi_dot_r, chi_ddot_r, s] (3n)."""
    e = err[:n]
    ed = err[n:2 * n]
    for i in range(n):
        a = row_dot(Lam, i, e)
        out[i] = ref[n + i] + a                            # chi_dot_r = chi_dot_d + Lambda e
        out[n + i] = ref[2 * n + i] + row_dot(Lam, i, ed)  # chi_ddot_r = chi_ddot_d + Lambda e_dot
        out[2 * n + i] = err[n + i] + a                    # s = e_dot + Lambda e


@njit(cache=True)
def _mv_add(A, x, out, scale):
    """out += scale * A x."""
    for i in range(out.shape[0]):
        out[i] += scale * row_dot(A, i, x)


@njit(cache=True)
def control_step(law, buf, off, n, dbuf, Y, ref, err, K, Gamma, z, zlim, theta, th_min, th_max,
                 rm, effort_limit, margin_stop, dt, out):
    """One control step; returns a status (0 = ok) and fills ``out`` = [tau, F, sat] (3n).

    ``buf`` is the measured state, ``dbuf`` the desired state (PD with precompensation
    only), ``Y`` the regressor at the reference motion ``rm`` (adaptive only).  On
    success the integral ``z`` (PID) or the estimate ``theta`` (adaptive) is advanced
    in place.  ``effort_limit[i] <= 0`` means no limit on axis i.  A measured state
    whose smallest singularity measure is below ``margin_stop`` is refused
    (NEAR_SINGULAR, zero output): the model-based terms grow without bound there.
    """
    for i in range(off[MARG + 1] - off[MARG]):
        if buf[off[MARG] + i] < margin_stop:
            for j in range(3 * n):
                out[j] = 0.0
            return NEAR_SINGULAR
    e = err[:n]
    ed = err[n:2 * n]
    chid_d = ref[n:2 * n]
    chidd_d = ref[2 * n:3 * n]
    Kp = K[0]
    Kv = K[1]
    F = np.zeros(n)
    if law == COMPUTED_TORQUE:
        a = chidd_d.copy()
        _mv_add(Kv, ed, a, 1.0)
        _mv_add(Kp, e, a, 1.0)
        _mv_add(mat(buf, off, MS, n, n), a, F, 1.0)
        _mv_add(mat(buf, off, CS, n, n), vec(buf, off, CHID, n), F, 1.0)
        for i in range(n):
            F[i] += buf[off[GS] + i]
    elif law == ADAPTIVE:
        _mv_add(Y, theta, F, 1.0)
        _mv_add(K[4], rm[2 * n:3 * n], F, 1.0)
    else:
        _mv_add(Kp, e, F, 1.0)
        _mv_add(Kv, ed, F, 1.0)
        if law == PID:
            _mv_add(K[2], z, F, 1.0)
        elif law == PD_PRECOMPENSATION or law == PD_PLUS:
            src = dbuf if law == PD_PRECOMPENSATION else buf
            _mv_add(mat(src, off, MS, n, n), chidd_d, F, 1.0)
            _mv_add(mat(src, off, CS, n, n), chid_d, F, 1.0)
            for i in range(n):
                F[i] += src[off[GS] + i]
        elif law == PD_COMPENSATION:
            Lam = K[3]
            a = chidd_d.copy()
            _mv_add(Lam, ed, a, 1.0)
            v = chid_d.copy()
            _mv_add(Lam, e, v, 1.0)
            _mv_add(mat(buf, off, MS, n, n), a, F, 1.0)
            _mv_add(mat(buf, off, CS, n, n), v, F, 1.0)
            for i in range(n):
                F[i] += buf[off[GS] + i]
    JAm = mat(buf, off, JA, n, n)
    finite = True
    any_sat = False
    JAT = JAm.T
    for i in range(n):
        acc = row_dot(JAT, i, F)             # tau = J_A^T F
        if not math.isfinite(acc):
            finite = False
        lim = effort_limit[i]
        s = 0.0
        if lim > 0.0 and acc > lim:
            acc = lim
            s = 1.0
        elif lim > 0.0 and acc < -lim:
            acc = -lim
            s = 1.0
        if s > 0.0:
            any_sat = True
        out[i] = acc
        out[n + i] = F[i]
        out[2 * n + i] = s
    if not finite:
        for i in range(3 * n):
            out[i] = 0.0
        return NONFINITE
    if law == PID and not any_sat:
        for i in range(n):
            v = z[i] + e[i] * dt                 # conditional integration + clamp
            if v > zlim[i]:
                v = zlim[i]
            elif v < -zlim[i]:
                v = -zlim[i]
            z[i] = v
    elif law == ADAPTIVE:
        p = theta.shape[0]
        s = rm[2 * n:3 * n]
        YT = Y.T
        YTs = np.zeros(p)
        for k in range(p):
            YTs[k] = row_dot(YT, k, s)
        ok = True
        new = np.zeros(p)
        for k in range(p):
            v = theta[k] + dt * row_dot(Gamma, k, YTs)
            if not math.isfinite(v):
                ok = False
            new[k] = min(max(v, th_min[k]), th_max[k])
        if ok:
            for k in range(p):
                theta[k] = new[k]
    return 0
