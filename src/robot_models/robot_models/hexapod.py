"""Quanser 6-3-PUS "Hexapod" parallel robot, thesis chapter 5 and appendix B.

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

Dynamics
--------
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

import math
from dataclasses import asdict, dataclass, field, fields

import numpy as np

from ._jit import njit
from .base import BAD_INPUT, ConfigError, KinematicsResult, ModelInputError, PoseState, RobotModel, as_vector
from .friction import friction_coeffs, friction_kernel
from .layout import CHI, CHID, CS, GS, JA as JA_, JAI, MARG, MS, Q, QD, RHO, RHOD, SD, SS, make_offsets, mat, vec
from .projection import project, solve_small
from .util import check_keys
from .util import coulomb_sign
from .util import finite as _finite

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

# ----------------------------------------------------------- parameter vector
# aux = [P[0:NP], phi_guess(3)];  sim_aux = [aux, friction (6x4), smooth]
I_LB, I_L, I_LP, I_H = 0, 1, 2, 3
I_MP, I_DC, I_IPT, I_IPA = 4, 5, 6, 7
I_ML, I_LCL, I_ILT, I_ILA = 8, 9, 10, 11
I_MC, I_IU, I_GRAV = 12, 13, 14
I_TOL, I_MAXIT = 15, 16
I_QLO, I_QHI, I_QH, I_PH = 17, 23, 29, 35
NP = 38
I_GUESS = NP
AUX_SIZE = NP + 3
I_FRIC = AUX_SIZE
I_SMOOTH = AUX_SIZE + 24
SIM_SIZE = AUX_SIZE + 25
#: state-buffer layout: n = 6, m = 9, three singularity measures
MARGIN_NAMES = ("cos_mu", "inv_cond_JA", "inv_cond_Dphi")
OFF = make_offsets(6, 9, len(MARGIN_NAMES))


# ======================================================================= kernels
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


@njit(cache=True)
def _acc_body(M, C, g, cols, Jv, Jvd, Jw, Jwd, m, Iw, w, mg):
    """Add one rigid body to M, C, g (columns ``cols`` of rho)."""
    k = cols.shape[0]
    IJ = np.zeros((3, k))
    IJd = np.zeros((3, k))
    for r in range(3):
        for b in range(k):
            a1 = 0.0
            a2 = 0.0
            for s in range(3):
                a1 += Iw[r, s] * Jw[s, b]
                a2 += Iw[r, s] * Jwd[s, b]
            IJ[r, b] = a1
            IJd[r, b] = a2
    # omega x (I Jw)
    WIJ = np.empty((3, k))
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
def _axisym(e, It, Ia):
    """World inertia It (1 - e e^T) + Ia e e^T of a body axisymmetric about unit e."""
    Iw = np.empty((3, 3))
    d = Ia - It
    for r in range(3):
        for s in range(3):
            Iw[r, s] = d * e[r] * e[s] + (It if r == s else 0.0)
    return Iw


@njit(cache=True)
def _dynamics(rhod, P, N, T, sc, JP, Pd, JPd, rs, p):
    """Non-minimal M (9, 9), C (9, 9) and g (9) as a sum over the rigid bodies."""
    M = np.zeros((9, 9))
    C = np.zeros((9, 9))
    g = np.zeros(9)
    L = p[I_L]
    LP = p[I_LP]
    H = p[I_H]
    grav = p[I_GRAV]
    # ---- carriages (+ rotor reflected) and U-joint crosses
    for j in range(6):
        M[j, j] += p[I_MC]
    for i in range(3):
        M[6 + i, 6 + i] += 2.0 * p[I_IU]
    # ---- legs
    ml = p[I_ML]
    kap = p[I_LCL] / L
    cols = np.empty(3, dtype=np.int64)
    Jv = np.empty((3, 3))
    Jvd = np.empty((3, 3))
    Jw = np.empty((3, 3))
    Jwd = np.empty((3, 3))
    e = np.empty(3)
    w = np.empty(3)
    # a body group without mass and inertia adds nothing (the regressor's unit-parameter calls)
    legs_on = ml != 0.0 or p[I_ILT] != 0.0 or p[I_ILA] != 0.0
    for i in range(3 if legs_on else 0):
        cols[0] = 2 * i
        cols[1] = 2 * i + 1
        cols[2] = 6 + i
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
            Iw = _axisym(e, p[I_ILT], p[I_ILA])
            _acc_body(M, C, g, cols, Jv, Jvd, Jw, Jwd, ml, Iw, w, ml * grav)
    # ---- platform
    mp = p[I_MP]
    if mp == 0.0 and p[I_IPT] == 0.0 and p[I_IPA] == 0.0:
        return M, C, g
    cx = 2.0 / (_SQ3 * LP)
    cz = 2.0 / (_SQ3 * LP * LP)
    Jx = np.zeros((3, 9))
    Jy = np.zeros((3, 9))
    Jz = np.zeros((3, 9))
    Jxd = np.zeros((3, 9))
    Jyd = np.zeros((3, 9))
    Jzd = np.zeros((3, 9))
    Jvp = np.zeros((3, 9))
    Jvpd = np.zeros((3, 9))
    wx = (-cx, 0.5 * cx, 0.5 * cx)
    wy = (0.0, -1.0 / LP, 1.0 / LP)
    a = np.empty(3)
    ad = np.empty(3)
    col3 = np.empty(3)
    tmp = np.empty(3)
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
    exd = np.zeros(3)
    eyd = np.zeros(3)
    ezd = np.zeros(3)
    for k in range(3):
        for c in range(9):
            exd[k] += Jx[k, c] * rhod[c]
            eyd[k] += Jy[k, c] * rhod[c]
            ezd[k] += Jz[k, c] * rhod[c]
    # omega = 1/2 [S(x) Jx + S(y) Jy + S(z) Jz] rho_dot   (5.34, 5.38)
    Jwp = np.zeros((3, 9))
    Jwpd = np.zeros((3, 9))
    ex = R[:, 0].copy()
    ey = R[:, 1].copy()
    ez = R[:, 2].copy()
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
    wp = np.zeros(3)
    for k in range(3):
        for c in range(9):
            wp[k] += Jwp[k, c] * rhod[c]
    Iw = _axisym(ez, p[I_IPT], p[I_IPA])
    cols9 = np.arange(9)
    _acc_body(M, C, g, cols9, Jvp, Jvpd, Jwp, Jwpd, mp, Iw, wp, mp * grav)
    return M, C, g


@njit(cache=True)
def _inverse(A):
    """Gauss-Jordan inverse with partial pivoting: (ok, A^{-1})."""
    n = A.shape[0]
    M = A.copy()
    X = np.eye(n)
    scale = 0.0
    for i in range(n):
        for j in range(n):
            scale = max(scale, abs(M[i, j]))
    if not (scale > 0.0):
        return False, X
    for col in range(n):
        piv = col
        best = abs(M[col, col])
        for r in range(col + 1, n):
            if abs(M[r, col]) > best:
                best = abs(M[r, col])
                piv = r
        if not (best > 1e-14 * scale):
            return False, X
        if piv != col:
            for j in range(n):
                M[col, j], M[piv, j] = M[piv, j], M[col, j]
                X[col, j], X[piv, j] = X[piv, j], X[col, j]
        inv = 1.0 / M[col, col]
        for j in range(n):
            M[col, j] *= inv
            X[col, j] *= inv
        for r in range(n):
            if r != col:
                f = M[r, col]
                if f != 0.0:
                    for j in range(n):
                        M[r, j] -= f * M[col, j]
                        X[r, j] -= f * X[col, j]
    return True, X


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
    okd, Dphi_inv = _inverse(Dphi)
    out[mg + 2] = 3.0 / (_frob(Dphi) * _frob(Dphi_inv)) if okd else 0.0
    S6 = S[:6, :].copy()
    ell = LP / _SQ3
    for r in range(6):
        for c in range(3, 6):
            S6[r, c] /= ell
    okj, JAs = _inverse(S6)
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
            acc = 0.0
            for c in range(6):
                acc += JA[r, c] * qd[c]
            chid[r] = acc
    else:
        for r in range(6):
            chid[r] = vel[r]
    for r in range(9):
        acc = 0.0
        for c in range(6):
            acc += S[r, c] * chid[c]
        rhod[r] = acc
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
    v = np.zeros(9)
    for r in range(9):
        for c in range(6):
            a[r] += S[r, c] * chidd_r[c] + Sd[r, c] * chid_r[c]
            v[r] += S[r, c] * chid_r[c]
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
    okd, Di = _inverse(D[:, 6:].copy())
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
        acc = 0.0
        for c in range(6):
            acc += JR[r, c] * qd[c]
        rhod[6 + r] = acc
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
    M, C, g = _dynamics(rhod, P, N, T, sc, JP, Pd, JPd, rs, p)
    # w = M [0; bb] + C rho_dot + g
    wv = np.empty(9)
    for r in range(9):
        acc = g[r]
        for k in range(3):
            acc += M[r, 6 + k] * bb[k]
        for k in range(9):
            acc += C[r, k] * rhod[k]
        wv[r] = acc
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


# ====================================================================== parameters
@dataclass
class HexapodParams:
    """Geometry (m), inertia (kg, kg*m^2), friction (per rail) of the Hexapod.

    Geometry: thesis 5.4.2 (L_B, L, H_PQ measured on the robot, L_P = L_B/2).
    Everything else is an estimate (see ``robots/hexapod.yaml``, every value is marked
    ASSUMPTION there).  ``carriage_mass`` is the translating mass per rail without the
    rotor; ``rotor_inertia`` (motor rotor + screw, kg*m^2) is reflected through
    ``transmission`` (motor rad per m, 2 pi / lead) as rotor_inertia * transmission^2.
    Friction: N*s/m and N, for positive and negative velocity, one entry per rail.
    """

    L_B: float = 0.866
    L: float = 0.378
    H_PQ: float = 0.091
    L_P: float = 0.433
    platform_mass: float = 3.67
    platform_com_below_F: float = 0.0133
    platform_I_transverse: float = 0.055
    platform_I_axial: float = 0.108
    leg_mass: float = 0.446
    leg_com_from_U: float = 0.185
    leg_I_transverse: float = 0.0079
    leg_I_axial: float = 1.6e-5
    carriage_mass: float = 0.35
    ucross_mass: float = 0.04
    ucross_I_axis: float = 1.0e-5
    rotor_inertia: float = 3.0e-5
    transmission: float = 2.0 * math.pi / 0.01
    gravity: float = 9.81
    fv_pos: list = field(default_factory=lambda: [25.0] * 6)
    fv_neg: list = field(default_factory=lambda: [25.0] * 6)
    fc_pos: list = field(default_factory=lambda: [8.0] * 6)
    fc_neg: list = field(default_factory=lambda: [8.0] * 6)

    _POSITIVE = ("L_B", "L", "H_PQ", "L_P", "platform_mass", "leg_mass", "transmission")

    @classmethod
    def from_dict(cls, d: dict | None, where: str = "hexapod") -> "HexapodParams":
        d = dict(d or {})
        check_keys(d, cls, where)
        p = cls(**d)
        p.validate(where)
        return p

    def validate(self, where: str = "hexapod") -> None:
        for f in fields(self):
            v = getattr(self, f.name)
            if f.name.startswith(("fv_", "fc_")):
                if not isinstance(v, (list, tuple)) or len(v) != 6:
                    raise ConfigError(f"{where}.{f.name}: expected 6 values (one per rail), got {v!r}")
                continue
            if not isinstance(v, (int, float)) or isinstance(v, bool) or not math.isfinite(v) or v < 0:
                raise ConfigError(f"{where}.{f.name}: must be a finite number >= 0, got {v!r}")
            if f.name in self._POSITIVE and v <= 0:
                raise ConfigError(f"{where}.{f.name}: must be > 0, got {v!r}")
        if self.L_P >= self.L_B:
            raise ConfigError(f"{where}.L_P: the platform triangle must be smaller than the base (L_P < L_B)")
        if not (0.0 <= self.leg_com_from_U <= self.L):
            raise ConfigError(f"{where}.leg_com_from_U: must lie on the leg, in [0, L]")
        try:
            friction_coeffs(self.fv_pos, self.fv_neg, self.fc_pos, self.fc_neg)
        except ValueError as exc:
            raise ConfigError(f"{where} friction: {exc}") from None

    def friction_coeffs(self) -> np.ndarray:
        return friction_coeffs(self.fv_pos, self.fv_neg, self.fc_pos, self.fc_neg)

    @property
    def rail_mass(self) -> float:
        """Apparent translating mass per rail: carriage + U cross + reflected rotor."""
        return self.carriage_mass + self.ucross_mass + self.rotor_inertia * self.transmission ** 2

    def as_dict(self) -> dict:
        return asdict(self)


# ====================================================================== the model
class Hexapod(RobotModel):
    """The Quanser 6-3-PUS Hexapod of thesis chapter 5 with the robot-model interface.

    ``home_q`` (m) is the home configuration (5.84); ``joint_limits`` (lower, upper),
    arrays (6,) in m, the rail travel (inverse kinematics refuses poses outside it);
    ``singularity_margin`` the smallest margin that counts as "away from
    singularities" for trajectories and diagnostics.  ``dk_tolerance`` (m of side-length
    error) and ``dk_max_iterations`` tune the Newton-Raphson direct kinematics.
    ``state_from_joints`` is warm-started from the previous solution (kept in the
    model's kernel parameters); :meth:`reset_warm_start` forgets it.
    """

    name = "hexapod"
    n = 6
    m = 9
    joint_names = ("q0", "q1", "q2", "q3", "q4", "q5")
    passive_names = ("phi1", "phi2", "phi3")
    pose_names = ("x", "y", "z", "lambda", "mu", "nu")
    joint_units = ("m",) * 6
    pose_units = ("m", "m", "m", "rad", "rad", "rad")
    effort_units = ("N",) * 6
    angular_pose_indices = (3, 4, 5)
    margin_names = MARGIN_NAMES
    reasons = _REASONS
    state_kernel = staticmethod(state_kernel)
    terms_kernel = staticmethod(terms_kernel)
    pose_kernel = staticmethod(pose_kernel)
    accel_kernel = staticmethod(accel_kernel)
    regressor_kernel = staticmethod(regressor_kernel)
    theta_names = ("platform_mass", "platform_I_transverse", "platform_I_axial", "leg_mass",
                   "leg_I_transverse", "leg_I_axial", "rail_mass", "ucross_I_axis",
                   *(f"fv{j}" for j in range(6)), *(f"fc{j}" for j in range(6)))

    def __init__(self, params: HexapodParams | None = None, home_q=(0.1765,) * 6,
                 singularity_margin: float = 0.05, joint_limits=None,
                 dk_tolerance: float = 1e-13, dk_max_iterations: int = 30):
        self.params = params or HexapodParams()
        self.params.validate()
        if not (0.0 < float(singularity_margin) < 1.0):
            raise ConfigError(f"hexapod singularity_margin: must be in (0, 1), got {singularity_margin!r}")
        self.singularity_margin = float(singularity_margin)
        if not (math.isfinite(dk_tolerance) and 0.0 < dk_tolerance < 1e-6):
            raise ConfigError(f"hexapod dk_tolerance: must be in (0, 1e-6) m, got {dk_tolerance!r}")
        if int(dk_max_iterations) < 1:
            raise ConfigError("hexapod dk_max_iterations: must be >= 1")
        self.dk_tolerance = float(dk_tolerance)
        self.dk_max_iterations = int(dk_max_iterations)
        self._fric = self.params.friction_coeffs()
        self._home = as_vector(home_q, 6, "home_q")
        self._joint_limits = None
        self._static = self._pack_static(np.full(6, -np.inf), np.full(6, np.inf), np.full(3, math.pi / 2))
        # home phi: solve the home configuration from phi = 90 deg
        phi = np.empty(3)
        code, _, _ = _dk_solve(self._home, self._static, np.full(3, math.pi / 2), phi)
        if code != OK:
            raise ConfigError(f"hexapod kinematics.home_q: {self._home.tolist()} is not an assembly: "
                              f"{_REASONS[code]}")
        self._home_phi = phi.copy()
        self.joint_limits = joint_limits
        self._aux = self.kernel_params()

    # ------------------------------------------------------------ parameters
    def _pack_static(self, lo, hi, home_phi) -> np.ndarray:
        p = self.params
        s = np.zeros(NP)
        s[I_LB], s[I_L], s[I_LP], s[I_H] = p.L_B, p.L, p.L_P, p.H_PQ
        s[I_MP], s[I_DC], s[I_IPT], s[I_IPA] = (p.platform_mass, p.platform_com_below_F,
                                                p.platform_I_transverse, p.platform_I_axial)
        s[I_ML], s[I_LCL], s[I_ILT], s[I_ILA] = p.leg_mass, p.leg_com_from_U, p.leg_I_transverse, p.leg_I_axial
        s[I_MC], s[I_IU], s[I_GRAV] = p.rail_mass, p.ucross_I_axis, p.gravity
        s[I_TOL], s[I_MAXIT] = self.dk_tolerance, self.dk_max_iterations
        s[I_QLO:I_QLO + 6] = lo
        s[I_QHI:I_QHI + 6] = hi
        s[I_QH:I_QH + 6] = self._home
        s[I_PH:I_PH + 3] = home_phi
        return s

    @property
    def joint_limits(self):
        return self._joint_limits

    @joint_limits.setter
    def joint_limits(self, limits):
        if limits is None:
            lo, hi = np.full(6, -np.inf), np.full(6, np.inf)
            self._joint_limits = None
        else:
            lo = as_vector(limits[0], 6, "joint_limits.lower")
            hi = as_vector(limits[1], 6, "joint_limits.upper")
            if np.any(lo >= hi):
                raise ConfigError("hexapod joint_limits: lower must be < upper on every rail")
            if np.any(self._home < lo) or np.any(self._home > hi):
                raise ConfigError(f"hexapod joint_limits: home {self._home.tolist()} is outside the limits")
            self._joint_limits = (lo.copy(), hi.copy())
        self._static = self._pack_static(lo, hi, getattr(self, "_home_phi", np.full(3, math.pi / 2)))
        self._aux = self.kernel_params()

    def kernel_params(self) -> np.ndarray:
        """aux = [geometry, inertia, DK settings, rail limits, home q, home phi, phi guess]."""
        return np.concatenate([self._static, self._home_phi])

    def sim_params(self, smooth: float) -> np.ndarray:
        """sim_aux = [aux, friction (6x4), smooth]."""
        return np.concatenate([self.kernel_params(), self._fric.ravel(), [float(smooth)]])

    def theta(self) -> np.ndarray:
        """Nominal parameters of :func:`regressor_kernel`, in ``theta_names`` order."""
        p = self.params
        return np.concatenate([[p.platform_mass, p.platform_I_transverse, p.platform_I_axial, p.leg_mass,
                                p.leg_I_transverse, p.leg_I_axial, p.rail_mass, p.ucross_I_axis],
                               np.asarray(p.fv_pos, dtype=float), np.asarray(p.fc_pos, dtype=float)])

    def pose_terms_with(self, state, theta):
        """(Ms, Cs, gs) with the eight inertial parameters of ``theta`` (friction ignored)."""
        theta = as_vector(theta, N_THETA, "theta")
        aux = self._aux.copy()
        aux[LIN_PARAMS] = theta[:LIN_PARAMS.shape[0]]
        buf = np.zeros_like(state.buf)
        code = terms_kernel(state.rho, state.chi, state.chi_dot, False, aux, buf)
        if code != OK:
            raise ModelInputError(f"hexapod: {_REASONS[code]}")
        lt = self.layout
        return (buf[lt[MS]:lt[MS + 1]].reshape(6, 6).copy(), buf[lt[CS]:lt[CS + 1]].reshape(6, 6).copy(),
                buf[lt[GS]:lt[GS + 1]].copy())

    def reset_warm_start(self) -> None:
        """Forget the previous direct-kinematics solution (next solve starts at home)."""
        self._aux[I_GUESS:I_GUESS + 3] = self._home_phi

    def without_friction(self) -> "Hexapod":
        """A copy of this model with zero friction (same geometry and inertia)."""
        d = self.params.as_dict()
        for k in ("fv_pos", "fv_neg", "fc_pos", "fc_neg"):
            d[k] = [0.0] * 6
        return Hexapod(HexapodParams(**d), home_q=self._home, singularity_margin=self.singularity_margin,
                       joint_limits=self._joint_limits, dk_tolerance=self.dk_tolerance,
                       dk_max_iterations=self.dk_max_iterations)

    @classmethod
    def from_config(cls, cfg: dict) -> "Hexapod":
        """Model from a robot description mapping (``robots/hexapod.yaml``).

        Reads ``geometry`` (L_B, L, H_PQ, L_P), ``inertia`` (the mass and inertia keys of
        :class:`HexapodParams`), ``model`` (friction lists, dk_tolerance,
        dk_max_iterations), ``kinematics`` (home_q, singularity_margin, joint_limits)
        and the ``transmission`` of ``actuators`` (for the reflected rotor inertia)."""
        geo = dict(cfg.get("geometry") or {})
        ine = dict(cfg.get("inertia") or {})
        mod = dict(cfg.get("model") or {})
        kin = dict(cfg.get("kinematics") or {})
        allowed_geo = {"L_B", "L", "H_PQ", "L_P"}
        bad = set(geo) - allowed_geo
        if bad:
            raise ConfigError(f"geometry: unknown keys {sorted(bad)} (expected {sorted(allowed_geo)})")
        dk = {k: mod.pop(k) for k in ("dk_tolerance", "dk_max_iterations") if k in mod}
        fric_keys = {"fv_pos", "fv_neg", "fc_pos", "fc_neg"}
        bad = set(mod) - fric_keys
        if bad:
            raise ConfigError(f"model: unknown keys {sorted(bad)} (expected {sorted(fric_keys)}, "
                              f"dk_tolerance, dk_max_iterations)")
        for k in ("transmission",):
            if k in ine:
                raise ConfigError(f"inertia.{k}: set it in actuators[].transmission")
        acts = cfg.get("actuators")
        if acts:
            tr = [a.get("transmission") for a in acts if isinstance(a, dict)]
            if len(tr) != 6 or any(not isinstance(v, (int, float)) for v in tr):
                raise ConfigError("actuators: need 6 entries with a numeric transmission")
            if max(tr) - min(tr) > 1e-9 * max(tr):
                raise ConfigError("actuators[].transmission: the model assumes the same lead on every rail")
            ine["transmission"] = float(tr[0])
        d = {**geo, **ine, **mod}
        if "L_B" in geo and "L_P" not in geo:
            d["L_P"] = 0.5 * float(geo["L_B"])
        params = HexapodParams.from_dict(d, "hexapod geometry/inertia/model")
        limits = None
        jl = kin.get("joint_limits")
        if jl is not None:
            if not isinstance(jl, dict) or "lower" not in jl or "upper" not in jl:
                raise ConfigError("kinematics.joint_limits: expected a mapping with 'lower' and 'upper'")
            limits = (jl["lower"], jl["upper"])
        bad = set(kin) - {"home_q", "singularity_margin", "joint_limits"}
        if bad:
            raise ConfigError(f"kinematics: unknown keys {sorted(bad)}")
        try:
            return cls(params, home_q=kin.get("home_q", (0.1765,) * 6),
                       singularity_margin=float(kin.get("singularity_margin", 0.05)),
                       joint_limits=limits, **dk)
        except ModelInputError as exc:
            raise ConfigError(f"kinematics: {exc}") from None

    def home(self) -> np.ndarray:
        return self._home.copy()

    @property
    def home_phi(self) -> np.ndarray:
        return self._home_phi.copy()

    # ------------------------------------------------------------ kinematics
    def forward_kinematics(self, q, mode=None, guess=None) -> KinematicsResult:
        """Direct kinematics: phi by Newton-Raphson (warm start ``guess`` = phi (3,) if
        given, else the cold strategy from home), then r_F (5.20) and ZYX angles of 0R_F
        (5.15-5.17).  ``iterations`` and ``residual`` (m) report the solve."""
        q = as_vector(q, 6, "q")
        if mode is not None:
            raise ModelInputError("hexapod forward_kinematics: mode is not supported "
                                  "(only the built assembly branch is physical)")
        g = self._home_phi if guess is None else as_vector(guess, 3, "guess")
        phi = np.empty(3)
        code, it, res = _dk_solve(q, self._static, g, phi)
        if code != OK:
            return KinematicsResult(False, f"{_REASONS[code]} at q = {np.round(q, 6).tolist()} m",
                                    iterations=int(it), residual=float(res))
        rho = np.concatenate([q, phi])
        return KinematicsResult(True, "", q=q, chi=self.pose_of(rho), rho=rho, iterations=int(it),
                                residual=float(res))

    def inverse_kinematics(self, chi, mode=None) -> KinematicsResult:
        """Closed-form inverse kinematics with reach and rail-travel checks."""
        chi = as_vector(chi, 6, "chi")
        if mode is not None:
            raise ModelInputError("hexapod inverse_kinematics: mode is not supported "
                                  "(only the built working mode is physical)")
        rho = np.empty(9)
        code, idx, val, kind = _ik(chi, self._static, rho)
        where = f"pose {np.round(chi, 6).tolist()}"
        if code == UNREACHABLE:
            if kind == 1:
                why = (f"P{idx + 1} is not above the rail {idx + 1} (height {val:.4g} m above the "
                       f"rail plane; the legs cannot point down)")
            else:
                why = (f"P{idx + 1} is {val:.4f} L from the line of rail {idx + 1}; "
                       f"a leg of length L = {self.params.L} m cannot reach it")
            return KinematicsResult(False, f"unreachable: {where}: {why}")
        if code == RAIL_LIMIT:
            lo, hi = self._joint_limits
            return KinematicsResult(
                False, f"unreachable: {where}: rail travel limit, {self.joint_names[idx]} = {val:.5f} m "
                       f"outside [{lo[idx]:.4f}, {hi[idx]:.4f}] m", rho=None)
        return KinematicsResult(True, "", q=rho[:6].copy(), chi=chi, rho=rho)

    def platform_points(self, chi) -> np.ndarray:
        """P_i (rows, m, base frame) of the platform at pose chi."""
        chi = as_vector(chi, 6, "chi")
        R = _rot_zyx(chi[3], chi[4], chi[5])
        pts = _platform_points(self.params.L_P)
        return chi[:3] - self.params.H_PQ * R[:, 2] + pts @ R.T

    def pose_of(self, rho) -> np.ndarray:
        """chi from a configuration rho (5.17, 5.20, ZYX angles); no solve."""
        rho = as_vector(rho, 9, "rho")
        P, *_ = self._legs(rho)
        R, rF = _platform(P, self.params.L_P, self.params.H_PQ)
        return np.concatenate([rF, _euler_zyx(R)])

    def rotation(self, rho) -> np.ndarray:
        """0R_F (5.15-5.17) at configuration rho."""
        P, *_ = self._legs(as_vector(rho, 9, "rho"))
        return _platform(P, self.params.L_P, self.params.H_PQ)[0]

    def _legs(self, rho):
        P, N, T, sc, JP = _leg_buffers()
        code = _legs(rho[:6], rho[6:], self._static, P, N, T, sc, JP)
        if code != OK:
            raise ModelInputError(f"rho = {rho.tolist()}: {_REASONS[code]}")
        return P, N, T, sc, JP

    def state_from_joints(self, q, qd, guess=None) -> PoseState:
        """PoseState from measured joints.

        ``guess`` - the previous configuration rho (9,) or just its phi (3,) - replaces
        the warm start of the Newton-Raphson direct kinematics (which otherwise starts
        from the previous solution of this model object)."""
        if guess is not None:
            g = np.asarray(guess, dtype=float)
            g = g[6:] if g.shape == (9,) else g
            self._aux[I_GUESS:I_GUESS + 3] = as_vector(g, 3, "guess")
        return super().state_from_joints(q, qd)

    # ------------------------------------------------ non-minimal model
    def constraint(self, rho) -> np.ndarray:
        """gamma(rho) (3,), m^2: |P_j - P_i|^2 - L_P^2 for (i, j) = (1,2), (2,3), (3,1)."""
        P, *_ = self._legs(as_vector(rho, 9, "rho"))
        return np.array([np.sum((P[(c + 1) % 3] - P[c]) ** 2) - self.params.L_P ** 2 for c in range(3)])

    def constraint_jacobian(self, rho) -> np.ndarray:
        """D(rho) = d gamma / d rho (3, 9)."""
        P, _, _, _, JP = self._legs(as_vector(rho, 9, "rho"))
        D = np.empty((3, 9))
        _constraint_jacobian(P, JP, D)
        return D

    def _dyn(self, rho, rho_dot):
        rho = as_vector(rho, 9, "rho")
        rho_dot = as_vector(rho_dot, 9, "rho_dot")
        P, N, T, sc, JP = self._legs(rho)
        Pd = np.empty((3, 3))
        JPd = np.empty((3, 3, 3))
        rs = np.empty((3, 4))
        _leg_rates(rho_dot, N, T, sc, JP, Pd, JPd, rs)
        return _dynamics(rho_dot, P, N, T, sc, JP, Pd, JPd, rs, self._static)

    def M(self, rho) -> np.ndarray:
        """Non-minimal inertia matrix M(rho) (9, 9)."""
        return self._dyn(rho, np.zeros(9))[0]

    def C(self, rho, rho_dot) -> np.ndarray:
        """Non-minimal Coriolis/centrifugal matrix C(rho, rho_dot) (9, 9)."""
        return self._dyn(rho, rho_dot)[1]

    def g(self, rho) -> np.ndarray:
        """Non-minimal gravity vector g(rho) (9,), N and N*m."""
        return self._dyn(rho, np.zeros(9))[2]

    def S(self, rho) -> np.ndarray:
        """S(rho) = [J_A^{-1}; J_S] (9, 6): rho_dot = S chi_dot (5.68)."""
        st = self.state_at(rho, np.zeros(6))
        self._require(st, "S")
        return st.S.copy()

    def S_dot(self, rho, chi_dot) -> np.ndarray:
        st = self.state_at(rho, chi_dot, vel_is_joint=False)
        self._require(st, "S_dot")
        return st.S_dot.copy()

    def analytic_jacobian(self, rho) -> np.ndarray:
        """J_A (6, 6): chi_dot = J_A q_dot."""
        st = self.state_at(rho, np.zeros(6))
        self._require(st, "analytic_jacobian")
        return st.J_A.copy()

    def R(self, rho) -> np.ndarray:
        """R(rho) = [I; -(d gamma/d phi)^{-1} d gamma/d q] (9, 6), eq. 5.44."""
        D = self.constraint_jacobian(rho)
        Dphi = D[:, 6:]
        if np.linalg.cond(Dphi) > 1.0 / NUMERICAL_FLOOR ** 2:
            raise ModelInputError(f"R: d gamma / d phi is singular at rho = {np.asarray(rho).tolist()}")
        return np.vstack([np.eye(6), -np.linalg.solve(Dphi, D[:, :6])])

    def _require(self, st, what):
        if not st.ok:
            raise ModelInputError(f"{what}: {st.reason}")

    # --- the appendix-B route, kept for cross-checks (numpy, not in the hot path)
    def point_jacobians(self, rho) -> list[np.ndarray]:
        """J_i = d r_Pi / d rho (3, 9), i = 1..3 (5.39, appendix B.1)."""
        rho = as_vector(rho, 9, "rho")
        _, _, _, _, JP = self._legs(rho)
        out = []
        for i in range(3):
            J = np.zeros((3, 9))
            J[:, [2 * i, 2 * i + 1, 6 + i]] = JP[i]
            out.append(J)
        return out

    def frame_jacobians(self, rho) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """J_x, J_y, J_z = d x_F/d rho, d y_F/d rho, d z_F/d rho (5.40, appendix B.1)."""
        rho = as_vector(rho, 9, "rho")
        P, *_ = self._legs(rho)
        J1, J2, J3 = self.point_jacobians(rho)
        LP = self.params.L_P
        Jx = 2.0 / (math.sqrt(3) * LP) * (-J1 + 0.5 * J2 + 0.5 * J3)
        Jy = (J3 - J2) / LP
        Jz = 2.0 / (math.sqrt(3) * LP ** 2) * (skew(P[2] - P[1]) @ J1 + skew(P[0] - P[2]) @ J2
                                                + skew(P[1] - P[0]) @ J3)
        return Jx, Jy, Jz

    def geometric_jacobian_rho(self, rho) -> np.ndarray:
        """[J_rF; J_o] (6, 9) with (v; omega) = [J_rF; J_o] rho_dot (5.37-5.38)."""
        rho = as_vector(rho, 9, "rho")
        J1, J2, J3 = self.point_jacobians(rho)
        Jx, Jy, Jz = self.frame_jacobians(rho)
        R = self.rotation(rho)
        JrF = (J1 + J2 + J3) / 3.0 + self.params.H_PQ * Jz
        Jo = 0.5 * (skew(R[:, 0]) @ Jx + skew(R[:, 1]) @ Jy + skew(R[:, 2]) @ Jz)
        return np.vstack([JrF, Jo])

    def analytic_jacobian_thesis(self, rho) -> np.ndarray:
        """J_A by the thesis's route: diag(I, T_psi^{-1}) [J_rF; J_o] R (5.60-5.63)."""
        rho = as_vector(rho, 9, "rho")
        lam, mu, _ = self.pose_of(rho)[3:]
        Ti = np.array([[math.cos(lam) * math.tan(mu), math.sin(lam) * math.tan(mu), 1.0],
                       [-math.sin(lam), math.cos(lam), 0.0],
                       [math.cos(lam) / math.cos(mu), math.sin(lam) / math.cos(mu), 0.0]])   # (5.61)
        J = self.geometric_jacobian_rho(rho) @ self.R(rho)
        return np.vstack([J[:3], Ti @ J[3:]])

    def joint_space_terms(self, q, qd):
        """(Mr, Cr, gr) of the minimal joint-space model: J_A^T Ms J_A etc. (5.74)."""
        st = self.state_from_joints(q, qd)
        self._require(st, "joint_space_terms")
        from .projection import joint_from_pose
        return joint_from_pose(st.J_A, st.S_dot[:6], st.Ms, st.Cs, st.gs)

    # ---------------------------------------------------------------- dynamics
    def friction(self, qd, smooth: float = 0.0) -> np.ndarray:
        return friction_kernel(as_vector(qd, 6, "q_dot"), self._fric, float(smooth))

    def pose_friction(self, state, smooth: float = 0.0) -> np.ndarray:
        """fs = J_A^{-T} f(q_dot)."""
        return state.J_A_inv.T @ self.friction(state.qd, smooth)

    def body_frames(self, rho) -> list[dict]:
        """Every rigid body at configuration rho: name, mass, CoM (3,), rotation (3, 3)
        and inertia about the CoM in body axes (3, 3).  Plain numpy from the geometry,
        independent of the Jacobians (the tests differentiate it numerically)."""
        rho = as_vector(rho, 9, "rho")
        p = self.params
        P, N, T, sc, _ = self._legs(rho)
        rin = p.L_B / (2 * math.sqrt(3))
        bodies = []
        for i in range(3):
            X, Y = _XR[i], _YR[i]
            B = -rin * Y
            qbar = sc[i, 1]
            alpha = math.asin(qbar / (2 * p.L))
            Rc = np.column_stack([X, N[i], T[i]])            # R_Ti Rx(phi_i)
            for side, (j, sgn) in enumerate(((2 * i, -1.0), (2 * i + 1, 1.0))):
                D = B + sgn * rho[j] * X
                a = sgn * alpha                               # Rz(-alpha) / Rz(+alpha)
                Rz = np.array([[math.cos(a), -math.sin(a), 0], [math.sin(a), math.cos(a), 0], [0, 0, 1]])
                Rl = Rc @ Rz                                  # leg axis = column 1
                com = D + p.leg_com_from_U * Rl[:, 1]
                bodies.append(dict(name=f"leg{j}", mass=p.leg_mass, com=com, R=Rl,
                                   I=np.diag([p.leg_I_transverse, p.leg_I_axial, p.leg_I_transverse])))
                bodies.append(dict(name=f"carriage{j}", mass=p.carriage_mass + p.ucross_mass, com=D,
                                   R=np.column_stack([X, Y, [0, 0, 1]]), I=np.zeros((3, 3))))
                bodies.append(dict(name=f"ucross{j}", mass=0.0, com=D, R=Rc,
                                   I=np.diag([p.ucross_I_axis, 0.0, 0.0])))
                bodies.append(dict(name=f"rotor{j}", mass=p.rotor_inertia * p.transmission ** 2, com=D,
                                   R=np.eye(3), I=np.zeros((3, 3))))
        R, rF = _platform(P, p.L_P, p.H_PQ)
        bodies.append(dict(name="platform", mass=p.platform_mass, com=rF - p.platform_com_below_F * R[:, 2],
                           R=R, I=np.diag([p.platform_I_transverse, p.platform_I_transverse,
                                           p.platform_I_axial])))
        return bodies

    def potential_energy(self, q) -> float:
        """Gravitational potential energy (J) at joints q (zero at z = 0 of the base)."""
        res = self.forward_kinematics(q, guess=self._aux[I_GUESS:I_GUESS + 3].copy())
        if not res.success:
            raise ModelInputError(f"potential_energy: {res.reason}")
        return self.potential_energy_rho(res.rho)

    def potential_energy_rho(self, rho) -> float:
        p = self.params
        P, N, T, sc, _ = self._legs(as_vector(rho, 9, "rho"))
        R, rF = _platform(P, p.L_P, p.H_PQ)
        z = p.platform_mass * (rF[2] - p.platform_com_below_F * R[2, 2])
        kap = p.leg_com_from_U / p.L
        z += 2 * p.leg_mass * kap * float(np.sum(P[:, 2]))     # the U joints are at z = 0
        return float(p.gravity * z)


def skew(v) -> np.ndarray:
    """S(v) of eq. 5.35: S(v) w = v x w."""
    return np.array([[0.0, -v[2], v[1]], [v[2], 0.0, -v[0]], [-v[1], v[0], 0.0]])
