"""Planar five-bar (RRRRR) parallel robot, thesis chapter 4 and appendix C.1.

Geometry (figure 4.3): motors at A1 = (-l0, 0) and A2 = (+l0, 0) of the base frame
Sigma_0 (origin midway between them, so ``l0`` is *half* the base length).  Leg 1 is
link l1 (angle q1 from X0) then l2 (angle beta1 relative to l1), leg 2 is l3 (q2) then
l4 (beta2); they meet at the end effector P = chi = (x, y).  All angles in rad, lengths
in m.  With theta_i = q_i + beta_i the absolute angle of the distal link::

    B1 = A1 + l1 e(q1),  B2 = A2 + l3 e(q2),  P = B1 + l2 e(theta1) = B2 + l4 e(theta2)

where e(a) = (cos a, sin a) and e_perp(a) = (-sin a, cos a).

Modes
-----
* Working mode (inverse kinematics) ``eps = (eps1, eps2)``, each +-1 as in eqs.
  4.9-4.10.  Geometrically eps_i = -sign(sin beta_i); the thesis's home configuration
  q = (0, 90 deg), beta = (90, 90 deg) is eps = (-1, -1).
* Assembly mode (direct kinematics) ``sigma`` = sign((B2 - B1) x (P - B1)): P to the
  left (+1) or right (-1) of the line B1 -> B2.  Home is sigma = +1.  The thesis
  writes DK as a quadratic in y_m (4.14-4.18), which divides by a'_2 - a'_1 and fails
  when B1 and B2 have the same x; we intersect the two circles directly instead.

Singularities: type 1 (serial) when sin beta_i -> 0 (J_A^{-1}, S blow up); type 2
(parallel) when the distal links are collinear, sin(theta2 - theta1) -> 0 (J_A blows
up).  The margins reported are ``|sin beta1|, |sin beta2|, |sin(theta2 - theta1)|``.

Derivation notes (checked by the tests against finite differences and energy)
---------------------------------------------------------------------------
Projecting P_dot = l1 q1_d e_perp(q1) + l2 theta1_d e_perp(theta1) on e(theta1) gives
``q1_d = e(theta1).P_dot / (l1 sin beta1)``, the first row of J_A^{-1} (4.60); on
e(q1) gives ``beta1_d = -(l1 e(q1) + l2 e(theta1)).P_dot / (l1 l2 sin beta1)``, the row
of J_S.  Inverting J_A^{-1}::

    J_A = 1/sin(theta2 - theta1) [[ l1 s_b1 sin th2, -l3 s_b2 sin th1],
                                  [-l1 s_b1 cos th2,  l3 s_b2 cos th1]]

The thesis's printed (4.59) has the signs of the diagonal entries flipped (it is
not the inverse of its own 4.60); we use the inverse of 4.60.
"""
from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field

import numpy as np

from ._jit import njit
from .base import BAD_INPUT, ConfigError, KinematicsResult, ModelInputError, PoseState, RobotModel, as_vector
from .friction import friction_coeffs, friction_kernel
from .layout import CHI, CHID, CS, JA as JA_, JAI, MARG, MS, Q, QD, RHO, RHOD, SD, SS, make_offsets, mat, vec
from .projection import project
from .util import coulomb_sign, params_from_dict
from .util import finite as _finite
from .util import wrap_angle as _wrap

# status codes of the kernels
OK = 0
COINCIDENT = 1      # B1 == B2: the circles are concentric
NO_ASSEMBLY = 2     # circles do not meet: q is not a configuration of the mechanism
SINGULAR = 3        # a singularity measure below the numerical floor
UNREACHABLE = 4     # IK: pose outside the workspace
_REASONS = {
    BAD_INPUT: "input contains NaN or Inf",
    COINCIDENT: "no assembly: elbows B1 and B2 coincide",
    NO_ASSEMBLY: "no assembly: the distal links cannot meet (|B1B2| outside [|l2-l4|, l2+l4])",
    SINGULAR: "singular configuration",
    UNREACHABLE: "unreachable pose",
}
#: below this the kernels refuse to divide (a value, not an exception)
NUMERICAL_FLOOR = 1e-9
#: state-buffer layout: n = 2, m = 4, three singularity measures
OFF = make_offsets(2, 4, 3)


@dataclass
class FiveBarParams:
    """Kinematic and dynamic parameters; defaults are thesis Tables 4.1 and 4.2.

    Lengths m, masses kg, inertias kg*m^2 about each link's centre of mass.
    ``lc_i`` is measured from the link's proximal joint along the link.
    Friction (active joints only, passive joints frictionless as in 4.5.2):
    N*m*s/rad and N*m, for positive and negative velocity.
    """

    l0: float = 0.127
    l1: float = 0.127
    l2: float = 0.127
    l3: float = 0.127
    l4: float = 0.127
    lc1: float = 0.047
    lc2: float = 0.069
    lc3: float = 0.045
    lc4: float = 0.062
    m1: float = 0.12600
    m2: float = 0.08535
    m3: float = 0.12100
    m4: float = 0.06300
    I1: float = 0.00170
    I2: float = 0.00001
    I3: float = 0.00140
    I4: float = 0.00001
    fv_pos: list = field(default_factory=lambda: [0.010100, 0.004518])
    fv_neg: list = field(default_factory=lambda: [0.010330, 0.004730])
    fc_pos: list = field(default_factory=lambda: [0.028130, 0.030300])
    fc_neg: list = field(default_factory=lambda: [0.032860, 0.033100])

    @classmethod
    def from_dict(cls, d: dict | None) -> "FiveBarParams":
        return params_from_dict(cls, d, "fivebar model")

    def validate(self) -> None:
        for name in ("l0", "l1", "l2", "l3", "l4", "lc1", "lc2", "lc3", "lc4",
                     "m1", "m2", "m3", "m4", "I1", "I2", "I3", "I4"):
            v = getattr(self, name)
            if not isinstance(v, (int, float)) or not math.isfinite(v) or v < 0:
                raise ConfigError(f"fivebar model.{name}: must be a finite number >= 0, got {v!r}")
        for name in ("l0", "l1", "l2", "l3", "l4"):
            if getattr(self, name) <= 0:
                raise ConfigError(f"fivebar model.{name}: link length must be > 0")
        for name in ("fv_pos", "fv_neg", "fc_pos", "fc_neg"):
            v = getattr(self, name)
            if len(v) != 2:
                raise ConfigError(f"fivebar model.{name}: expected 2 values (one per motor), got {v!r}")
        try:
            friction_coeffs(self.fv_pos, self.fv_neg, self.fc_pos, self.fc_neg)
        except ValueError as exc:
            raise ConfigError(f"fivebar model friction: {exc}") from None

    def geometry(self) -> np.ndarray:
        return np.array([self.l0, self.l1, self.l2, self.l3, self.l4])

    def theta_dynamic(self) -> np.ndarray:
        """[delta1, delta2, zeta1, zeta2, xi1, xi2] of thesis 4.6.5."""
        d1 = self.m1 * self.lc1**2 + self.m2 * self.lc2**2 + self.m2 * self.l1**2 + self.I1 + self.I2
        d2 = self.m3 * self.lc3**2 + self.m4 * self.lc4**2 + self.m4 * self.l3**2 + self.I3 + self.I4
        z1 = self.m2 * self.lc2**2 + self.I2
        z2 = self.m4 * self.lc4**2 + self.I4
        x1 = self.m2 * self.l1 * self.lc2
        x2 = self.m4 * self.l3 * self.lc4
        return np.array([d1, d2, z1, z2, x1, x2])

    def friction_coeffs(self) -> np.ndarray:
        return friction_coeffs(self.fv_pos, self.fv_neg, self.fc_pos, self.fc_neg)

    def as_dict(self) -> dict:
        return asdict(self)


# --------------------------------------------------------------------- kernels
@njit(cache=True)
def _dk_point(q1, q2, sigma, g):
    """End-effector position for assembly mode sigma. Returns (code, x, y)."""
    l0, l1, l2, l3, l4 = g[0], g[1], g[2], g[3], g[4]
    b1x = l1 * math.cos(q1) - l0
    b1y = l1 * math.sin(q1)
    b2x = l3 * math.cos(q2) + l0
    b2y = l3 * math.sin(q2)
    dx = b2x - b1x
    dy = b2y - b1y
    d2 = dx * dx + dy * dy
    d = math.sqrt(d2)
    if d < NUMERICAL_FLOOR:
        return COINCIDENT, 0.0, 0.0
    a = (l2 * l2 - l4 * l4 + d2) / (2.0 * d)
    h2 = l2 * l2 - a * a
    if h2 < 0.0:
        return NO_ASSEMBLY, 0.0, 0.0
    h = math.sqrt(h2)
    ux = dx / d
    uy = dy / d
    return OK, b1x + a * ux - sigma * h * uy, b1y + a * uy + sigma * h * ux


@njit(cache=True)
def _passive(q1, q2, x, y, g):
    """beta from q and chi, eqs. 4.12 and 4.13 (wrapped to (-pi, pi])."""
    l0, l1, l3 = g[0], g[1], g[3]
    th1 = math.atan2(y - l1 * math.sin(q1), x - l1 * math.cos(q1) + l0)
    th2 = math.atan2(y - l3 * math.sin(q2), x - l3 * math.cos(q2) - l0)
    return _wrap(th1 - q1), _wrap(th2 - q2)


@njit(cache=True)
def _ik_leg(x, y, eps, la, lb, xa):
    """One leg of eqs. 4.7-4.11: a cos q + b sin q = c.  xa = x of the motor axis."""
    a = 2.0 * la * (x - xa)
    b = 2.0 * y * la
    c = la * la + (x - xa) ** 2 + y * y - lb * lb
    r2 = a * a + b * b
    disc = r2 - c * c
    if r2 < NUMERICAL_FLOOR ** 2 or disc < 0.0:
        return UNREACHABLE, 0.0, disc
    root = math.sqrt(disc)
    s = (b * c + eps * a * root) / r2
    co = (a * c - eps * b * root) / r2
    return OK, math.atan2(s, co), disc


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


# ----------------------------------------------------------------------- model
class FiveBar(RobotModel):
    """The five-bar of thesis chapter 4 with the robot-model interface.

    ``working_mode`` (eps1, eps2) is used by inverse kinematics (the desired motion),
    ``assembly_mode`` (sigma) by direct kinematics (the measured motion).
    ``singularity_margin`` is the smallest |sin beta_i| and |sin(theta2 - theta1)| that
    counts as "away from singularities" for trajectories and diagnostics.
    """

    name = "fivebar"
    n = 2
    m = 4
    joint_names = ("q1", "q2")
    passive_names = ("beta1", "beta2")
    pose_names = ("x", "y")
    joint_units = ("rad", "rad")
    pose_units = ("m", "m")
    effort_units = ("N*m", "N*m")
    theta_names = ("delta1", "delta2", "zeta1", "zeta2", "xi1", "xi2", "fv1", "fv2", "fc1", "fc2")
    margin_names = ("sin_beta1", "sin_beta2", "sin_theta21")
    reasons = _REASONS
    state_kernel = staticmethod(state_kernel)
    pose_kernel = staticmethod(pose_kernel)
    terms_kernel = staticmethod(_fill)
    accel_kernel = staticmethod(_joint_accel)
    regressor_kernel = staticmethod(regressor_kernel)

    def __init__(self, params: FiveBarParams | None = None, working_mode=(-1, -1),
                 assembly_mode: int = 1, singularity_margin: float = 0.1,
                 home_q=(0.0, math.pi / 2), singularity_stop: float = 0.02):
        self.params = params or FiveBarParams()
        self.params.validate()
        self.working_mode = self._check_working_mode(working_mode)
        self.assembly_mode = self._check_assembly_mode(assembly_mode)
        if not (0.0 < float(singularity_margin) < 1.0):
            raise ConfigError(f"fivebar singularity_margin: must be in (0, 1), got {singularity_margin!r}")
        self.singularity_margin = float(singularity_margin)
        if not (0.0 <= float(singularity_stop) < self.singularity_margin):
            raise ConfigError(f"fivebar singularity_stop: must be in [0, singularity_margin), "
                              f"got {singularity_stop!r}")
        self.singularity_stop = float(singularity_stop)
        self._g = self.params.geometry()
        self._th = self.params.theta_dynamic()
        self._fric = self.params.friction_coeffs()
        self._home = as_vector(home_q, 2, "home_q")
        self._aux = self.kernel_params()

    def kernel_params(self) -> np.ndarray:
        """[sigma, eps1, eps2, l0..l4, delta1, delta2, zeta1, zeta2, xi1, xi2]."""
        return np.concatenate([[float(self.assembly_mode)], np.array(self.working_mode, dtype=float),
                               self._g, self._th])

    def sim_params(self, smooth: float) -> np.ndarray:
        """[sigma, l0..l4, delta.., friction (2x4), smooth] for the plant kernel."""
        return np.concatenate([[float(self.assembly_mode)], self._g, self._th,
                               self._fric.ravel(), [float(smooth)]])

    # ------------------------------------------------------------ configuration
    @classmethod
    def from_config(cls, cfg: dict) -> "FiveBar":
        kin = dict(cfg.get("kinematics", {}))
        return cls(FiveBarParams.from_dict(cfg.get("model")),
                   working_mode=tuple(kin.get("working_mode", (-1, -1))),
                   assembly_mode=int(kin.get("assembly_mode", 1)),
                   singularity_margin=float(kin.get("singularity_margin", 0.1)),
                   home_q=kin.get("home_q", (0.0, math.pi / 2)),
                   singularity_stop=float(kin.get("singularity_stop", 0.02)))

    @staticmethod
    def _check_working_mode(mode):
        try:
            e1, e2 = (int(v) for v in mode)
        except (TypeError, ValueError):
            raise ModelInputError(f"working_mode: expected (eps1, eps2) with eps = +-1, got {mode!r}") from None
        if e1 not in (-1, 1) or e2 not in (-1, 1):
            raise ModelInputError(f"working_mode: eps must be +1 or -1, got {mode!r}")
        return (e1, e2)

    @staticmethod
    def _check_assembly_mode(mode):
        if mode not in (-1, 1):
            raise ModelInputError(f"assembly_mode: must be +1 or -1, got {mode!r}")
        return int(mode)

    def home(self) -> np.ndarray:
        return self._home.copy()

    def theta(self) -> np.ndarray:
        p = self.params
        return np.concatenate([self._th, [p.fv_pos[0], p.fv_pos[1], p.fc_pos[0], p.fc_pos[1]]])

    # -------------------------------------------------------------- kinematics
    def forward_kinematics(self, q, mode=None, guess=None) -> KinematicsResult:
        """Direct kinematics (4.2.2) in assembly mode ``mode`` (default: the model's)."""
        q = as_vector(q, 2, "q")
        sigma = self.assembly_mode if mode is None else self._check_assembly_mode(mode)
        code, x, y = _dk_point(q[0], q[1], float(sigma), self._g)
        if code != OK:
            return KinematicsResult(False, _REASONS[code], mode=(sigma,))
        b1, b2 = _passive(q[0], q[1], x, y, self._g)
        return KinematicsResult(True, "", q=q, chi=np.array([x, y]),
                                rho=np.array([q[0], q[1], b1, b2]), mode=(sigma,))

    def forward_kinematics_all(self, q) -> list[KinematicsResult]:
        """Both assembly modes (sigma = +1, -1)."""
        return [self.forward_kinematics(q, mode=s) for s in (1, -1)]

    def inverse_kinematics(self, chi, mode=None) -> KinematicsResult:
        """Inverse kinematics (4.9-4.13) in working mode ``mode`` = (eps1, eps2)."""
        chi = as_vector(chi, 2, "chi")
        e1, e2 = self.working_mode if mode is None else self._check_working_mode(mode)
        g = self._g
        c1, q1, _ = _ik_leg(chi[0], chi[1], float(e1), g[1], g[2], -g[0])
        c2, q2, _ = _ik_leg(chi[0], chi[1], float(e2), g[3], g[4], g[0])
        if c1 != OK or c2 != OK:
            legs = [str(i + 1) for i, c in enumerate((c1, c2)) if c != OK]
            return KinematicsResult(
                False, f"unreachable: pose ({chi[0]:.6g}, {chi[1]:.6g}) m is outside the reach of leg "
                       f"{' and '.join(legs)}", mode=(e1, e2))
        b1, b2 = _passive(q1, q2, chi[0], chi[1], g)
        return KinematicsResult(True, "", q=np.array([q1, q2]), chi=chi,
                                rho=np.array([q1, q2, b1, b2]), mode=(e1, e2))

    def inverse_kinematics_all(self, chi) -> list[KinematicsResult]:
        """The four working modes (eps1, eps2) in {+-1}^2."""
        return [self.inverse_kinematics(chi, mode=(a, b)) for a in (1, -1) for b in (1, -1)]

    def passive_angles(self, q, chi) -> np.ndarray:
        """beta = (beta1, beta2) from q and chi, eqs. 4.12-4.13."""
        q = as_vector(q, 2, "q")
        chi = as_vector(chi, 2, "chi")
        return np.array(_passive(q[0], q[1], chi[0], chi[1], self._g))

    def modes_of(self, rho) -> tuple[tuple[int, int], int]:
        """(working mode eps, assembly mode sigma) of configuration rho."""
        rho = as_vector(rho, 4, "rho")
        eps = tuple(int(-np.sign(np.sin(b))) or 1 for b in rho[2:])
        g = self._g
        b1 = np.array([g[1] * np.cos(rho[0]) - g[0], g[1] * np.sin(rho[0])])
        b2 = np.array([g[3] * np.cos(rho[1]) + g[0], g[3] * np.sin(rho[1])])
        p = b1 + g[2] * np.array([np.cos(rho[0] + rho[2]), np.sin(rho[0] + rho[2])])
        d, e = b2 - b1, p - b1
        return eps, int(np.sign(d[0] * e[1] - d[1] * e[0])) or 1

    def state_from_joints(self, q, qd, guess=None):
        """PoseState from measured joints.

        With ``guess`` (the previous configuration rho) the assembly mode is kept
        continuous: near a type-2 singularity, where the two direct-kinematics
        solutions meet, the one closer to ``guess`` is taken (and becomes the model's
        assembly mode)."""
        st = super().state_from_joints(q, qd)
        if guess is None or st.margins.get("sin_theta21", 1.0) >= self.singularity_margin:
            return st
        guess = as_vector(guess, 4, "guess")
        other_aux = self._aux.copy()
        other_aux[0] = -other_aux[0]
        buf = np.empty(self.layout[-1])
        code = state_kernel(self._input(q, 2, "q"), self._input(qd, 2, "q_dot"), other_aux, buf)
        if code not in (OK, SINGULAR):
            return st
        other = PoseState(code, self.reason_for(code, buf), buf, self.layout_tuple, 2, 4, self.margin_names)
        d_this = np.abs(np.sin(0.5 * (st.rho - guess))).max() if st.code in (OK, SINGULAR) else np.inf
        d_other = np.abs(np.sin(0.5 * (other.rho - guess))).max()
        if d_other < d_this:
            self.assembly_mode = -self.assembly_mode
            self._aux[0] = float(self.assembly_mode)
            return other
        return st

    def state_from_pose(self, chi, chi_dot, mode=None):
        if mode is None:
            return super().state_from_pose(chi, chi_dot)
        aux = self._aux.copy()
        aux[1:3] = self._check_working_mode(mode)
        buf = np.empty(self.layout[-1])
        code = pose_kernel(as_vector(chi, 2, "chi"), as_vector(chi_dot, 2, "chi_dot"), aux, buf)
        return PoseState(code, self.reason_for(code, buf), buf, self.layout, 2, 4, self.margin_names)

    # --------------------------------------------------- non-minimal model (4.38)
    def constraint(self, rho) -> np.ndarray:
        """gamma(rho) (4.34-4.35), zero on the mechanism."""
        q1, q2, b1, b2 = as_vector(rho, 4, "rho")
        l0, l1, l2, l3, l4 = self._g
        return np.array([
            l1 * np.cos(q1) + l2 * np.cos(q1 + b1) - l3 * np.cos(q2) - l4 * np.cos(q2 + b2) - 2 * l0,
            l1 * np.sin(q1) + l2 * np.sin(q1 + b1) - l3 * np.sin(q2) - l4 * np.sin(q2 + b2)])

    def constraint_jacobian(self, rho) -> np.ndarray:
        """D(rho) = d gamma / d rho, (2, 4), eqs. 4.36-4.37."""
        q1, q2, b1, b2 = as_vector(rho, 4, "rho")
        _, l1, l2, l3, l4 = self._g
        t1, t2 = q1 + b1, q2 + b2
        return np.array([
            [-(l1 * np.sin(q1) + l2 * np.sin(t1)), l3 * np.sin(q2) + l4 * np.sin(t2), -l2 * np.sin(t1), l4 * np.sin(t2)],
            [l1 * np.cos(q1) + l2 * np.cos(t1), -(l3 * np.cos(q2) + l4 * np.cos(t2)), l2 * np.cos(t1), -l4 * np.cos(t2)]])

    def pose_of(self, rho) -> np.ndarray:
        """chi from rho by leg 1 (4.30-4.31)."""
        rho = as_vector(rho, 4, "rho")
        l0, l1, l2 = self._g[0], self._g[1], self._g[2]
        return np.array([l1 * np.cos(rho[0]) - l0 + l2 * np.cos(rho[0] + rho[2]),
                         l1 * np.sin(rho[0]) + l2 * np.sin(rho[0] + rho[2])])

    def M(self, rho) -> np.ndarray:
        """Non-minimal inertia matrix M(rho) (4, 4), rho = (q1, q2, beta1, beta2)."""
        return _MC(as_vector(rho, 4, "rho"), np.zeros(4), self._th)[0]

    def C(self, rho, rho_dot) -> np.ndarray:
        """Non-minimal Coriolis matrix C(rho, rho_dot) (4, 4) of 4.38."""
        return _MC(as_vector(rho, 4, "rho"), as_vector(rho_dot, 4, "rho_dot"), self._th)[1]

    def g(self, rho) -> np.ndarray:
        """Gravity vector: zero, the mechanism moves in a horizontal plane (4.27)."""
        as_vector(rho, 4, "rho")
        return np.zeros(4)

    def S(self, rho) -> np.ndarray:
        """S(rho) (4, 2): rho_dot = S chi_dot (appendix C.1)."""
        return self.state_at(rho, np.zeros(2)).S.copy()

    def S_dot(self, rho, chi_dot) -> np.ndarray:
        return self.state_at(rho, chi_dot, vel_is_joint=False).S_dot.copy()

    def R(self, rho) -> np.ndarray:
        """R(rho) = [I; J_R] (4.42) (4, 2): rho_dot = R q_dot."""
        st = self.state_at(rho, np.zeros(2))
        return st.S @ st.J_A

    def R_dot(self, rho, q_dot) -> np.ndarray:
        """Time derivative of R along q_dot: R_dot = S_dot J_A + S J_A_dot."""
        st = self.state_at(rho, q_dot)
        JAd = -st.J_A @ st.S_dot[:2] @ st.J_A
        return st.S_dot @ st.J_A + st.S @ JAd

    def analytic_jacobian(self, rho) -> np.ndarray:
        return self.state_at(rho, np.zeros(2)).J_A.copy()

    def joint_space_terms(self, q, qd):
        """(Mr, Cr, gr) of the minimal joint-space model (4.45): Mr = R^T M R etc."""
        st = self.state_from_joints(q, qd)
        if not st.ok:
            raise ModelInputError(f"joint_space_terms: {st.reason}")
        R, Rd = self.R(st.rho), self.R_dot(st.rho, st.qd)
        M, C = self.M(st.rho), self.C(st.rho, st.rho_dot)
        return R.T @ M @ R, R.T @ M @ Rd + R.T @ C @ R, R.T @ self.g(st.rho)

    # -------------------------------------------------------------- dynamics
    def friction(self, qd, smooth: float = 0.0) -> np.ndarray:
        return friction_kernel(as_vector(qd, 2, "q_dot"), self._fric, float(smooth))

    def pose_friction(self, state, smooth: float = 0.0) -> np.ndarray:
        """fs = J_A^{-T} f(q_dot) (4.66)."""
        return state.J_A_inv.T @ self.friction(state.qd, smooth)

    def pose_terms_with(self, state, theta):
        """(Ms, Cs, gs) at ``state`` with dynamic parameters theta[:6] (4.6.5)."""
        theta = as_vector(theta, 10, "theta")
        M, C = _MC(state.rho, state.rho_dot, theta[:6])
        Ms, Cs, gs = project(state.S, state.S_dot, M, C, np.zeros(4))
        return Ms, Cs, gs

    # ------------------------------------------------------------ energy
    def kinetic_energy_links(self, rho, rho_dot) -> float:
        """Kinetic energy summed link by link from CoM velocities (4.23-4.26).

        Independent of M(rho): it is the oracle the tests compare 1/2 rho_d^T M rho_d to.
        """
        p = self.params
        q1, q2, b1, b2 = as_vector(rho, 4, "rho")
        qd1, qd2, bd1, bd2 = as_vector(rho_dot, 4, "rho_dot")

        def link(m, inertia, base_vel, lc, ang, angd):
            v = base_vel + lc * angd * np.array([-np.sin(ang), np.cos(ang)])
            return 0.5 * m * v @ v + 0.5 * inertia * angd ** 2

        zero = np.zeros(2)
        vb1 = p.l1 * qd1 * np.array([-np.sin(q1), np.cos(q1)])
        vb2 = p.l3 * qd2 * np.array([-np.sin(q2), np.cos(q2)])
        return float(link(p.m1, p.I1, zero, p.lc1, q1, qd1) + link(p.m2, p.I2, vb1, p.lc2, q1 + b1, qd1 + bd1)
                     + link(p.m3, p.I3, zero, p.lc3, q2, qd2) + link(p.m4, p.I4, vb2, p.lc4, q2 + b2, qd2 + bd2))
