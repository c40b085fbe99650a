"""Compiled closed-loop simulation engine.

One compiled loop per robot model (built from the model's kernels, see
:mod:`robot_models.layout`) runs the whole closed loop - trajectory sample, signal
chain, state evaluation, control law, plant integration - without returning to
Python, calling the same kernels as the Python API:

=====================  ===============================================
trajectory             :func:`robot_models.trajectories.sample_kernel`
measured state         ``model.state_kernel``
desired state          ``model.pose_kernel`` (PD with precompensation)
regressor              ``model.regressor_kernel`` (adaptive law)
control law            :func:`robot_models.control.laws.control_step`
signal chain           :mod:`robot_models.simulation.signal_chain` kernels
plant                  :func:`robot_models.integrators.rk4_stepper` over ``model.accel_kernel``
=====================  ===============================================

Per sample k (t = k dt): read the measurement of the plant state, compute the
command, apply it (after ``delay`` samples) as a zero-order hold for [t, t + dt).
"""
from __future__ import annotations

import numpy as np

from .._jit import njit
from ..control import laws
from ..integrators import rk4_stepper
from ..trajectories import sample_kernel
from .signal_chain import apply_kernel, command_kernel, counts_kernel, decode_kernel, velocity_kernel

# indices of the int64 ``stats`` output
CONTROL_FAILURES, SATURATIONS, PLANT_CODE, LAST_STEP, FIRST_FAIL_CODE, FIRST_FAIL_STEP = range(6)

_ENGINES: dict = {}


@njit(cache=True)
def _no_regressor(buf, off, chid_r, chidd_r, aux, eps):
    return np.zeros((chid_r.shape[0], 1))


def make_engine(state_k, pose_k, regressor_k, accel_k):
    """Compile the closed loop for one model's kernels (cached per kernel set)."""
    reg_k = _no_regressor if regressor_k is None else regressor_k
    key = (id(state_k), id(pose_k), id(reg_k), id(accel_k))
    if key in _ENGINES:
        return _ENGINES[key]
    rk4 = rk4_stepper(accel_k)

    @njit
    def run(law, K, Gamma, zlim, theta, th_min, th_max, climit, margin_stop, coulomb_eps, angular,
            tkind, tparams, n, off, aux, sim_aux, q0, dt, steps, substeps,
            use_chain, cp, vpc, dmin, dmax, mod, home, alpha, delay,
            rec_chi, rec_chi_true, rec_chid, rec_tcmd, rec_tapp, rec_q, rec_theta, rec_every, stats):
        size = off[off.shape[0] - 1]
        buf = np.zeros(size)
        tbuf = np.zeros(size)
        dbuf = np.zeros(size)
        aux_true = aux.copy()
        ref = np.zeros(3 * n)
        err = np.zeros(2 * n)
        rm = np.zeros(3 * n)
        out = np.zeros(3 * n)
        z = np.zeros(n)
        Y = np.zeros((n, theta.shape[0]))
        q = q0.copy()
        qd = np.zeros(n)
        # measurement chain state
        counts = np.zeros(n, dtype=np.int64)
        prev = np.zeros(n, dtype=np.int64)
        accum = np.zeros(n, dtype=np.int64)
        qm = np.zeros(n)
        q_prev = np.zeros(n)
        vm = np.zeros(n)
        codes = np.zeros(n, dtype=np.int64)
        flags = np.zeros(n, dtype=np.int64)
        tau_now = np.zeros(n)
        pend = np.zeros((max(delay, 1), n))
        pidx = 0
        tcmd = np.zeros(n)
        for k in range(steps + 1):
            t = k * dt
            # --- measurement
            if use_chain:
                counts_kernel(q, home, cp, mod, counts)
                decode_kernel(counts, prev, accum, home, cp, mod, k == 0, qm)
                if k == 0:
                    q_prev[:] = qm
                else:
                    velocity_kernel(qm, q_prev, vm, alpha, dt)
                code = state_k(qm, vm, aux, buf)
            else:
                code = state_k(q, qd, aux, buf)
            # --- reference and control
            sample_kernel(tkind, tparams, n, t, ref)
            ccode = code
            tcmd[:] = 0.0
            if code == 0:
                laws.pose_errors(buf, off, n, ref, angular, err)
                if law == laws.PD_PRECOMPENSATION:
                    ccode = pose_k(ref[:n], ref[n:2 * n], aux, dbuf)
                elif law == laws.ADAPTIVE:
                    laws.reference_motion(ref, err, K[3], n, rm)
                    Y = reg_k(buf, off, rm[:n], rm[n:2 * n], aux, coulomb_eps)
                if ccode == 0:
                    ccode = laws.control_step(law, buf, off, n, dbuf, Y, ref, err, K, Gamma, z, zlim,
                                              theta, th_min, th_max, rm, climit, margin_stop, dt, out)
                if ccode == 0:
                    tcmd[:] = out[:n]
                    for i in range(n):
                        if out[2 * n + i] > 0.5:
                            stats[SATURATIONS] += 1
                            break
            if ccode != 0:
                stats[CONTROL_FAILURES] += 1
                if stats[CONTROL_FAILURES] == 1:
                    stats[FIRST_FAIL_CODE] = ccode
                    stats[FIRST_FAIL_STEP] = k
            # --- actuation
            if use_chain:
                if command_kernel(tcmd, cp, vpc, dmin, dmax, codes, flags) != 0:
                    stats[SATURATIONS] += 1
                apply_kernel(codes, cp, vpc, dmin, dmax, tau_now, flags)
            else:
                tau_now[:] = tcmd
            if delay > 0:
                tau_app = pend[pidx].copy()
                pend[pidx] = tau_now
                pidx = (pidx + 1) % delay
            else:
                tau_app = tau_now.copy()
            # --- record
            for i in range(n):
                rec_chid[k, i] = ref[i]
                rec_tcmd[k, i] = tcmd[i]
                rec_tapp[k, i] = tau_app[i]
                rec_q[k, i] = q[i]
            if code == 0:
                for i in range(n):
                    rec_chi[k, i] = buf[off[4] + i]
            else:
                for i in range(n):
                    rec_chi[k, i] = np.nan
            if use_chain:
                tc = state_k(q, qd, aux_true, tbuf)
                for i in range(n):
                    rec_chi_true[k, i] = tbuf[off[4] + i] if tc == 0 else np.nan
            else:
                for i in range(n):
                    rec_chi_true[k, i] = rec_chi[k, i]
            if rec_every > 0 and k % rec_every == 0:
                r = k // rec_every
                for j in range(theta.shape[0]):
                    rec_theta[r, j] = theta[j]
            stats[LAST_STEP] = k
            if k == steps:
                break
            # --- plant
            pcode, q, qd = rk4(q, qd, tau_app, sim_aux, dt, substeps)
            if pcode != 0:
                stats[PLANT_CODE] = pcode
                break
        return z, theta

    _ENGINES[key] = run
    return run
