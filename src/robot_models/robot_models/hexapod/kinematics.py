"""Kinematics of the Hexapod (thesis chapter 5 and appendix B): coordinates, kernels.

Coordinates (SI: m, rad, N)
---------------------------
* active joints ``q = (q0 .. q5)`` [m]: q_{2i-2}, q_{2i-1} are the distances from the
  mid-point B_i of base side i to the universal-joint centres D_{2i-2}, D_{2i-1}
  (eq. 5.2);
* non-minimal ``rho = (q0 .. q5, phi1, phi2, phi3)`` (eq. 5.4): phi_i is the tilt of leg
  triangle D_{2i-2}-P_i-D_{2i-1} about the rail axis X_Ti, measured from Y_Ti;
* pose ``chi = (x, y, z, lambda, mu, nu)`` (eq. 5.3): r_F, the origin of Sigma_F on the
  top surface of the platform, and ZYX Euler angles, ``0R_F = Rz(lambda) Ry(mu) Rx(nu)``.

Geometry (section 5.1), base frame Sigma_0 at the centre of the base triangle T1-T2-T3
(side L_B) at the height of the U-joint centres, X_0 towards T2, Z_0 up.  Rail i has
the frame Sigma_Ti = Rz(beta_i), beta = (270, 30, 150) deg (eq. 5.1); its mid-point is
``B_i = -L_B/(2 sqrt 3) Y_Ti`` (5.6), so Y_Ti points from B_i to the centre.  With
``u_i = (q_{2i-1} - q_{2i-2})/2`` (5.10), ``qbar_i = q_{2i-2} + q_{2i-1}`` (5.12) and the
height of the isosceles leg triangle ``h_i = sqrt(4 L^2 - qbar_i^2)/2`` (5.11)::

    P_i = B_i + u_i X_Ti + h_i n_i,   n_i = cos(phi_i) Y_Ti + sin(phi_i) Z_0        (5.9)

and ``t_i = -sin(phi_i) Y_Ti + cos(phi_i) Z_0`` is the direction of increasing phi_i.
The platform carries P1-P2-P3 (side L_P = L_B/2) a height H_PQ below the surface
triangle Q1-Q2-Q3.  0R_F has the columns of (5.17); r_F is the centroid of the P_i
plus H_PQ z_F (5.20).  Home q = 0.1765 m on every rail gives phi_i = 90 deg, P_i above
B_i and r_F = (0, 0, sqrt(L^2 - 0.1765^2) + H_PQ) = (0, 0, 0.42526) m; the thesis
prints 0.424 (5.85).

Kinematics
----------
* Inverse kinematics is closed form: P_i follows from the pose; in Sigma_Ti,
  ``R_Ti^T (P_i - B_i) = (u_i, h_i cos phi_i, h_i sin phi_i)`` gives u_i, h_i and phi_i
  (atan2); the isosceles triangle gives ``qbar_i = 2 sqrt(L^2 - h_i^2)``, then
  ``q_{2i-2} = qbar_i/2 - u_i`` and ``q_{2i-1} = qbar_i/2 + u_i``.  The working mode is
  the built one: qbar_i > 0 (carriages not crossed) and 0 < phi_i < pi (P_i above the
  rail plane).  P_i farther than L from its rail line, or below it, or a rail outside
  its travel limits is reported (``success`` False, a reason), never a NaN.
* Direct kinematics solves the three constraints ``gamma_c = |P_j - P_i|^2 - L_P^2 = 0``
  ((i, j) = (1, 2), (2, 3), (3, 1), eq. 5.14) for phi by Newton-Raphson, warm-started
  from the previous solution, step-limited, with an iteration cap and a residual
  tolerance in metres of side-length error.  If the warm start fails (or jumps more than
  0.5 rad) it restarts from phi = home (90 deg) and then by continuation in q from the
  home configuration, which keeps the physically assembled branch (platform up,
  0 < phi_i < pi).
* Expanding gamma_c gives the thesis's form (5.22)
  ``a cos(phi_i) + b cos(phi_j) + c cos(phi_i) cos(phi_j) + d sin(phi_i) sin(phi_j) + e``
  with, writing u = r_BC, h = r_CP,
  ``a = -sqrt3 h_i (u_j + L_B/2)``, ``b = sqrt3 h_j (u_i - L_B/2)``, ``c = h_i h_j``,
  ``d = -2 h_i h_j``, ``e = L_B^2/4 + L_B (u_j - u_i)/2 + u_i u_j + u_i^2 + u_j^2 + h_i^2
  + h_j^2 - L_P^2``: our derivation agrees with the printed (5.23)-(5.27), and the test
  suite checks the printed coefficients and the printed B.2 entries (Gamma, Phi) against
  our gamma and finite differences.  The kernels use the vector form, whose Jacobian
  is ``D[c] = 2 (P_j - P_i)^T (J_Pj - J_Pi)``.

Velocity kinematics and S
-------------------------
``P_i_dot = v_F + omega x (P_i - r_F)`` and ``omega = T_psi(psi) psi_dot`` (5.57-5.58; the
printed T_psi and its inverse (5.61) are correct for ZYX).  Projecting P_i_dot on
X_Ti, n_i and t_i gives ``u_i_dot``, ``h_i_dot`` and ``h_i phi_i_dot``; with
``qbar_i_dot = -4 h_i h_i_dot / qbar_i``, every row of S = [J_A^{-1}; J_S] (5.68) is
``[a^T, ((P_i - r_F) x a)^T T_psi]`` with ``a = -k_i n_i - X_Ti`` (q_{2i-2}),
``-k_i n_i + X_Ti`` (q_{2i-1}), ``t_i / h_i`` (phi_i), ``k_i = 2 h_i / qbar_i``.  This is
(5.55)-(5.60) read backwards (the inverse of the geometric Jacobian, times T_A), so
J_A = (J_A^{-1})^{-1} needs one 6x6 inversion and no (d gamma/d phi)^{-1}.  S_dot is the
exact time derivative of these rows (no finite differences).  R (5.44) is built as
printed, ``[I; -(d gamma/d phi)^{-1} d gamma/d q]``, and drives the joint-space plant;
the tests check R = S J_A, D S = D R = 0, J_A against the appendix-B route (J_i, J_x,
J_y, J_z, eqs. 5.62-5.63) and against finite differences of the direct kinematics.

Singularities (margins, 1 = far, 0 = singular)
----------------------------------------------
``cos_mu`` = |cos mu| (ZYX representation singularity at mu = +-90 deg, T_psi singular);
``inv_cond_JA`` = 6 / (||A||_F ||A^{-1}||_F) for the dimensionless A = J_A^{-1} with the
angular columns divided by the platform radius L_P/sqrt3 (serial, parallel and
representation singularities all drive it to 0); ``inv_cond_Dphi`` = 3/kappa_F of
d gamma/d phi (parallel, type-2: the platform moves with the rails locked).  Below
``NUMERICAL_FLOOR`` the kernels refuse (status SINGULAR) instead of dividing.

The dynamics are described in :mod:`.dynamics`.
"""
from __future__ import annotations

import math

import numpy as np

from .._jit import njit
from ..base import BAD_INPUT
from .parameters import I_H, I_L, I_LB, I_LP, I_MAXIT, I_PH, I_QH, I_QHI, I_QLO, I_TOL

# ----------------------------------------------------------------- status codes
OK = 0
NO_CONVERGENCE = 1   # direct kinematics: Newton-Raphson did not converge
NO_ASSEMBLY = 2      # a leg triangle cannot close (qbar <= 0 or qbar >= 2 L)
SINGULAR = 3         # a singularity measure below the numerical floor
UNREACHABLE = 4      # inverse kinematics: pose outside the reach of a leg
RAIL_LIMIT = 5       # inverse kinematics: a carriage outside its rail travel
WRONG_BRANCH = 6     # direct kinematics converged to a non-physical assembly
_REASONS = {
    BAD_INPUT: "input contains NaN or Inf",
    NO_CONVERGENCE: "direct kinematics did not converge (no assembly of the platform near the home branch)",
    NO_ASSEMBLY: "no assembly: a leg triangle cannot close (need 0 < q_{2i-2} + q_{2i-1} < 2 L)",
    SINGULAR: "singular configuration",
    UNREACHABLE: "unreachable pose",
    RAIL_LIMIT: "unreachable pose: a carriage is outside its rail travel",
    WRONG_BRANCH: "direct kinematics found only a non-physical assembly (platform upside down or a leg below its rail)",
}
#: below this a singularity measure makes the kernels refuse (status SINGULAR)
NUMERICAL_FLOOR = 1e-7
#: largest change of phi (rad) a warm-started solve may make before it is distrusted
_JUMP = 0.5
_SQ3 = math.sqrt(3.0)

#: rail frames Sigma_Ti = Rz(beta_i), eq. 5.1
BETA = np.radians(np.array([270.0, 30.0, 150.0]))
_XR = np.array([[math.cos(b), math.sin(b), 0.0] for b in BETA])
_YR = np.array([[-math.sin(b), math.cos(b), 0.0] for b in BETA])


@njit(cache=True)
def _leg_buffers():
    """Work arrays P, N, T (3, 3), sc (3, 4), JP (3, 3, 3) for :func:`_legs`."""
    return (np.empty((3, 3)), np.empty((3, 3)), np.empty((3, 3)), np.empty((3, 4)),
            np.empty((3, 3, 3)))


@njit(cache=True)
def _legs(q, phi, p, P, N, T, sc, JP):
    """Leg-triangle geometry (eqs. 5.6-5.12) and the point Jacobians of P_i.

    Fills P, N, T (3, 3): rows P_i, n_i, t_i (world); sc (3, 4): rows
    (u_i, qbar_i, h_i, dh_i/dqbar_i); JP (3, 3, 3): JP[i] = dP_i/d(q_{2i-2}, q_{2i-1},
    phi_i) (appendix B.1, the non-zero columns of J_i).  Returns OK or NO_ASSEMBLY.
    """
    L = p[I_L]
    rin = p[I_LB] / (2.0 * _SQ3)
    for i in range(3):
        qa = q[2 * i]
        qb = q[2 * i + 1]
        qbar = qa + qb
        u = 0.5 * (qb - qa)
        h2 = L * L - 0.25 * qbar * qbar
        if not (qbar > 0.0) or not (h2 > 0.0):
            return NO_ASSEMBLY
        h = math.sqrt(h2)
        nh = -qbar / (4.0 * h)
        c = math.cos(phi[i])
        s = math.sin(phi[i])
        sc[i, 0] = u
        sc[i, 1] = qbar
        sc[i, 2] = h
        sc[i, 3] = nh
        for k in range(3):
            y = _YR[i, k]
            zk = 1.0 if k == 2 else 0.0
            n = c * y + s * zk
            t = -s * y + c * zk
            x = _XR[i, k]
            N[i, k] = n
            T[i, k] = t
            P[i, k] = -rin * y + u * x + h * n
            JP[i, k, 0] = -0.5 * x + nh * n
            JP[i, k, 1] = 0.5 * x + nh * n
            JP[i, k, 2] = h * t
    return OK


@njit(cache=True)
def _nr(q, phi, p, maxit, tol):
    """Newton-Raphson on gamma(q, phi) = 0 for phi (in place).

    Returns (code, iterations, residual) with the residual max |gamma_c| / (2 L_P), a
    side-length error in m.  Steps are limited to 0.3 rad."""
    P, N, T, sc, JP = _leg_buffers()
    LP = p[I_LP]
    g = np.empty(3)
    A = np.zeros((3, 3))
    res = math.inf
    for it in range(maxit + 1):
        code = _legs(q, phi, p, P, N, T, sc, JP)
        if code != OK:
            return code, it, math.inf
        res = 0.0
        for c in range(3):
            j = (c + 1) % 3
            dd = 0.0
            ai = 0.0
            aj = 0.0
            for k in range(3):
                d = P[j, k] - P[c, k]
                dd += d * d
                ai += d * T[c, k]
                aj += d * T[j, k]
            g[c] = dd - LP * LP
            A[c, c] = -2.0 * sc[c, 2] * ai
            A[c, j] = 2.0 * sc[j, 2] * aj
            r = abs(g[c])
            if r > res:
                res = r
        res = res / (2.0 * LP)
        if res < tol:
            return OK, it, res
        if it == maxit:
            break
        # A has the pattern [[a00 a01 0] [0 a11 a12] [a20 0 a22]]
        a00, a01, a11, a12, a20, a22 = A[0, 0], A[0, 1], A[1, 1], A[1, 2], A[2, 0], A[2, 2]
        det = a00 * a11 * a22 + a01 * a12 * a20
        scale = abs(a00 * a11 * a22) + abs(a01 * a12 * a20)
        if not (abs(det) > 1e-14 * scale) or scale == 0.0:
            return SINGULAR, it, res
        d0 = (a11 * a22 * g[0] - a01 * a22 * g[1] + a01 * a12 * g[2]) / det
        d1 = (a12 * a20 * g[0] + a00 * a22 * g[1] - a00 * a12 * g[2]) / det
        d2 = (-a11 * a20 * g[0] + a01 * a20 * g[1] + a00 * a11 * g[2]) / det
        big = max(abs(d0), max(abs(d1), abs(d2)))
        f = 1.0 if big <= 0.3 else 0.3 / big
        phi[0] -= f * d0
        phi[1] -= f * d1
        phi[2] -= f * d2
    return NO_CONVERGENCE, maxit, res


@njit(cache=True)
def _branch_ok(q, phi, p):
    """True on the built assembly: 0 < phi_i < pi and the platform normal up."""
    for i in range(3):
        if not (0.0 < phi[i] < math.pi):
            return False
    P, N, T, sc, JP = _leg_buffers()
    if _legs(q, phi, p, P, N, T, sc, JP) != OK:
        return False
    ax, ay = P[2, 0] - P[1, 0], P[2, 1] - P[1, 1]     # r23
    bx, by = P[0, 0] - P[1, 0], P[0, 1] - P[1, 1]     # r21
    return ax * by - ay * bx > 0.0                     # (r23 x r21) . Z0 > 0


@njit(cache=True)
def _dk_solve(q, p, guess, phi):
    """Direct kinematics phi(q): warm start from ``guess``, then cold strategies.

    Returns (code, total iterations, residual); phi holds the solution on success."""
    maxit = int(p[I_MAXIT])
    tol = p[I_TOL]
    total = 0
    for i in range(3):
        phi[i] = guess[i]
    code, it, res = _nr(q, phi, p, maxit, tol)
    total += it
    if code == NO_ASSEMBLY:
        return code, total, res
    warm_ok = code == OK and _branch_ok(q, phi, p)
    warm = phi.copy()
    warm_res = res
    if warm_ok:
        jump = 0.0
        for i in range(3):
            jump = max(jump, abs(phi[i] - guess[i]))
        if jump < _JUMP:
            return OK, total, res
    # cold: Newton from the home phi, then continuation in q from the home configuration
    qh = p[I_QH:I_QH + 6]
    ph = p[I_PH:I_PH + 3]
    last = NO_CONVERGENCE if code == OK else code
    for K in (1, 8, 32, 128):
        for i in range(3):
            phi[i] = ph[i]
        ok = True
        qk = np.empty(6)
        for k in range(1, K + 1):
            f = k / K
            for j in range(6):
                qk[j] = qh[j] + f * (q[j] - qh[j])
            code, it, res = _nr(qk, phi, p, maxit, tol)
            total += it
            if code != OK:
                ok = False
                last = code
                break
        if ok:
            if _branch_ok(q, phi, p):
                return OK, total, res
            last = WRONG_BRANCH
    if warm_ok:          # the cold path found nothing: keep the (jumped) warm solution
        for i in range(3):
            phi[i] = warm[i]
        return OK, total, warm_res
    return last, total, res


@njit(cache=True)
def _platform(P, LP, H):
    """0R_F columns (5.17) and r_F (5.20) from the P_i. Returns (R (3x3), rF (3))."""
    R = np.empty((3, 3))
    rF = np.empty(3)
    cx = 2.0 / (_SQ3 * LP)
    cz = 2.0 / (_SQ3 * LP * LP)
    r23 = P[2] - P[1]
    r21 = P[0] - P[1]
    z0 = r23[1] * r21[2] - r23[2] * r21[1]
    z1 = r23[2] * r21[0] - r23[0] * r21[2]
    z2 = r23[0] * r21[1] - r23[1] * r21[0]
    for k in range(3):
        R[k, 0] = cx * (0.5 * r23[k] - r21[k])
        R[k, 1] = r23[k] / LP
    R[0, 2] = cz * z0
    R[1, 2] = cz * z1
    R[2, 2] = cz * z2
    for k in range(3):
        rF[k] = (P[0, k] + P[1, k] + P[2, k]) / 3.0 + H * R[k, 2]
    return R, rF


@njit(cache=True)
def _euler_zyx(R):
    """(lambda, mu, nu) of R = Rz(lambda) Ry(mu) Rx(nu)."""
    lam = math.atan2(R[1, 0], R[0, 0])
    mu = math.atan2(-R[2, 0], math.sqrt(R[0, 0] ** 2 + R[1, 0] ** 2))
    nu = math.atan2(R[2, 1], R[2, 2])
    return lam, mu, nu


@njit(cache=True)
def _rot_zyx(lam, mu, nu):
    cl, sl = math.cos(lam), math.sin(lam)
    cm, sm = math.cos(mu), math.sin(mu)
    cn, sn = math.cos(nu), math.sin(nu)
    R = np.empty((3, 3))
    R[0, 0] = cl * cm
    R[0, 1] = cl * sm * sn - sl * cn
    R[0, 2] = cl * sm * cn + sl * sn
    R[1, 0] = sl * cm
    R[1, 1] = sl * sm * sn + cl * cn
    R[1, 2] = sl * sm * cn - cl * sn
    R[2, 0] = -sm
    R[2, 1] = cm * sn
    R[2, 2] = cm * cn
    return R


@njit(cache=True)
def _platform_points(LP):
    """P_i relative to the centroid of P1-P2-P3, in Sigma_F axes (rows)."""
    a = LP / _SQ3
    out = np.zeros((3, 3))
    out[0, 0] = -a
    out[1, 0] = 0.5 * a
    out[1, 1] = -0.5 * LP
    out[2, 0] = 0.5 * a
    out[2, 1] = 0.5 * LP
    return out


@njit(cache=True)
def _ik(chi, p, rho):
    """Closed-form inverse kinematics into rho. Returns (code, index, value, kind).

    kind 0: UNREACHABLE by reach, index = leg, value = h_i / L >= 1;
    kind 1: UNREACHABLE, P_i not above the rail plane, value = its height (m);
    kind 2: RAIL_LIMIT, index = rail j, value = q_j."""
    L = p[I_L]
    LP = p[I_LP]
    H = p[I_H]
    rin = p[I_LB] / (2.0 * _SQ3)
    R = _rot_zyx(chi[3], chi[4], chi[5])
    pts = _platform_points(LP)
    for i in range(3):
        w = np.empty(3)
        for k in range(3):
            acc = chi[k] - H * R[k, 2]
            for m in range(3):
                acc += R[k, m] * pts[i, m]
            w[k] = acc + rin * _YR[i, k]        # P_i - B_i
        u = w[0] * _XR[i, 0] + w[1] * _XR[i, 1]
        py = w[0] * _YR[i, 0] + w[1] * _YR[i, 1]
        pz = w[2]
        if not (pz > 0.0):
            return UNREACHABLE, i, pz, 1
        h = math.sqrt(py * py + pz * pz)
        if not (h < L):
            return UNREACHABLE, i, h / L, 0
        qbar = 2.0 * math.sqrt(L * L - h * h)
        rho[2 * i] = 0.5 * qbar - u
        rho[2 * i + 1] = 0.5 * qbar + u
        rho[6 + i] = math.atan2(pz, py)
    for j in range(6):
        if rho[j] < p[I_QLO + j] or rho[j] > p[I_QHI + j]:
            return RAIL_LIMIT, j, rho[j], 2
    return OK, -1, 0.0, -1


@njit(cache=True)
def _cross(a, b, out):
    out[0] = a[1] * b[2] - a[2] * b[1]
    out[1] = a[2] * b[0] - a[0] * b[2]
    out[2] = a[0] * b[1] - a[1] * b[0]


@njit(cache=True)
def _leg_rates(rhod, N, T, sc, JP, Pd, JPd, rs):
    """Velocities of the legs: Pd (3, 3) = P_i_dot; JPd = d/dt JP; rs (3, 4) rows
    (qbar_dot, h_dot, phi_dot, d/dt(dh/dqbar))."""
    for i in range(3):
        qbar = sc[i, 1]
        h = sc[i, 2]
        nh = sc[i, 3]
        qbd = rhod[2 * i] + rhod[2 * i + 1]
        ud = 0.5 * (rhod[2 * i + 1] - rhod[2 * i])
        phd = rhod[6 + i]
        hd = nh * qbd
        nhd = -qbd / (4.0 * h) + qbar * hd / (4.0 * h * h)
        rs[i, 0] = qbd
        rs[i, 1] = hd
        rs[i, 2] = phd
        rs[i, 3] = nhd
        for k in range(3):
            n = N[i, k]
            t = T[i, k]
            Pd[i, k] = ud * _XR[i, k] + hd * n + h * phd * t
            JPd[i, k, 0] = nhd * n + nh * phd * t
            JPd[i, k, 1] = JPd[i, k, 0]
            JPd[i, k, 2] = hd * t - h * phd * n


@njit(cache=True)
def _constraint_jacobian(P, JP, D):
    """D = d gamma / d rho (3, 9) for gamma_c = |P_j - P_i|^2 - L_P^2."""
    for c in range(3):
        for k in range(9):
            D[c, k] = 0.0
    for c in range(3):
        j = (c + 1) % 3
        for col in range(3):
            gi = 2 * c + col if col < 2 else 6 + c
            gj = 2 * j + col if col < 2 else 6 + j
            si = 0.0
            sj = 0.0
            for k in range(3):
                d = P[j, k] - P[c, k]
                si += d * JP[c, k, col]
                sj += d * JP[j, k, col]
            D[c, gi] -= 2.0 * si
            D[c, gj] += 2.0 * sj
