"""The lab's two serial arms with the robot-model interface (issue 6).

* :class:`Serial2R` - the 2-DOF arm of seed 000 (Campos-Caldera et al. 2017) in a
  vertical plane, with its closed kinematic phase (:class:`ClosedChain`, the tool
  holding an object against a surface) and a grasp-task simulation that switches from
  the open to the closed phase (:func:`simulate_grasp`).
* :class:`Teachbot` - the 3-DOF anthropomorphic Teachbot-01 of seed 002 (Ramirez Arias &
  Rubiano Fonseca 2012): DH model of Table 1, closed-form inverse kinematics with all
  four branches, damped-least-squares numerical inverse, and dynamics from *estimated*
  masses (the paper gives none; the YAML marks every value ASSUMPTION).

Both are serial, so the non-minimal coordinates are the joints themselves: rho = q,
m = n, S = J_A^{-1}, S_dot = d/dt J_A^{-1} = -J_A^{-1} J_A_dot J_A^{-1}, and M, C, g are
the joint-space Lagrangian terms.  The pose-space terms are Ms = S^T M S,
Cs = S^T (M S_dot + C S), gs = S^T g (:func:`robot_models.projection.project`).
Derivations and the seed errata are in ``docs/SERIAL_ARMS.md``.

Serial2R coordinates
--------------------
The paper uses *absolute* link angles theta = (theta1, theta2), both measured from the
horizontal X0 axis (eqs. 1-2).  The motors sit at the shoulder and at the elbow, so the
encoders measure the *relative* (motor) angles and the amplifiers apply the motor
torques.  The model's active joints are therefore the motor angles::

    q = (q1, q2) = (theta1, theta2 - theta1)        theta = P q,  P = [[1, 0], [1, 1]]

and ``effort`` is the motor torque tau.  By virtual work, tau . dq = Q . dtheta with
dtheta = P dq, so the paper's generalized forces are ``Q = P^{-T} tau = (tau1 - tau2,
tau2)`` and ``tau = P^T Q = (Q1 + Q2, Q2)`` (:meth:`Serial2R.generalized_forces`,
:meth:`Serial2R.motor_torques`).  The absolute formulation of the paper (eqs. 24-29,
corrected) stays available: :meth:`Serial2R.M_absolute`, ``C_absolute``,
``g_absolute``, ``generalized_forces_absolute``, ``jacobian_absolute``.

Gravity acts along -Y0 (the arm moves in a vertical plane).  Working (elbow) mode
``elbow`` = sign(sin q2); elbow = -1 puts the elbow above the line from the shoulder to
the wrist for targets with x > 0 (the paper's upper sign in eqs. 6, 11-12).

Teachbot coordinates
--------------------
q = (theta1, theta2, theta3) are the DH joint variables of Table 1 (theta3 is relative
to link 2, as DH angles are), chi = (x, y, z) the wrist point P in m.  Modes
``(shoulder, elbow)``: shoulder = sign(r) with r = a2 cos theta2 + a3 cos(theta2 +
theta3) the horizontal reach (+1: the arm leans towards P, -1: over the back),
elbow = sign(sin theta3).
"""
from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field

import numpy as np

from ._jit import njit
from .base import (BAD_INPUT, ConfigError, KinematicsResult, ModelInputError, PoseState, RobotModel,
                   as_vector)
from .friction import friction_coeffs, friction_kernel
from .layout import CS, JA as JA_, JAI, MARG, MS, GS, Q, QD, RHO, RHOD, CHI, CHID, SD, SS, make_offsets, mat, vec
from .projection import matmul, matvec, project, solve_small
from .util import coulomb_sign, params_from_dict
from .util import finite as _finite
from .util import wrap_angle as _wrap

# status codes of the kernels
OK = 0
SINGULAR = 1        # a singularity measure below the numerical floor
UNREACHABLE = 2     # IK: pose outside the workspace
_REASONS_2R = {
    BAD_INPUT: "input contains NaN or Inf",
    SINGULAR: "singular configuration (elbow stretched or folded)",
    UNREACHABLE: "unreachable pose (outside the annulus |l1 - l2| <= |chi| <= l1 + l2, or at the shoulder axis)",
}
_REASONS_TB = {
    BAD_INPUT: "input contains NaN or Inf",
    SINGULAR: "singular configuration (elbow stretched/folded or wrist on the base axis)",
    UNREACHABLE: "unreachable pose (distance from the shoulder outside [|a2 - a3|, a2 + a3])",
}
#: below this the kernels refuse to divide (a value, not an exception)
NUMERICAL_FLOOR = 1e-9
#: the grasp simulation stops when |sin(theta3 - theta2)| of the closed chain drops below this
DEAD_POINT_MARGIN = 0.05
#: state-buffer layouts: Serial2R n = m = 2 with one margin, Teachbot n = m = 3 with two
OFF2 = make_offsets(2, 2, 1)
OFF3 = make_offsets(3, 3, 2)


# ------------------------------------------------------------------ helpers
def _check_number(owner: str, name: str, v, positive: bool = False) -> None:
    if isinstance(v, bool) or not isinstance(v, (int, float)) or not math.isfinite(v) or v < 0 \
            or (positive and v <= 0):
        raise ConfigError(f"{owner} model.{name}: must be a finite number {'> 0' if positive else '>= 0'}, "
                          f"got {v!r}")


def _check_friction(owner: str, obj, n: int) -> None:
    for name in ("fv_pos", "fv_neg", "fc_pos", "fc_neg"):
        v = getattr(obj, name)
        if not isinstance(v, (list, tuple)) or len(v) != n:
            raise ConfigError(f"{owner} model.{name}: expected {n} values (one per motor), got {v!r}")
    try:
        friction_coeffs(obj.fv_pos, obj.fv_neg, obj.fc_pos, obj.fc_neg)
    except ValueError as exc:
        raise ConfigError(f"{owner} model friction: {exc}") from None


def _params_from_dict(cls, d, owner):
    return params_from_dict(cls, d, f"{owner} model")


def _kin_float(kin: dict, key: str, default: float, owner: str) -> float:
    v = kin.get(key, default)
    if isinstance(v, bool) or not isinstance(v, (int, float)):
        raise ConfigError(f"{owner} kinematics.{key}: must be a number, got {v!r}")
    return float(v)


def _check_signs(mode, count: int, what: str) -> tuple:
    try:
        vals = tuple(int(v) for v in mode)
        exact = all(float(v) == int(v) for v in mode)
    except (TypeError, ValueError):
        raise ModelInputError(f"{what}: expected {count} signs (+1 or -1), got {mode!r}") from None
    if len(vals) != count or not exact or any(v not in (-1, 1) for v in vals):
        raise ModelInputError(f"{what}: expected {count} signs (+1 or -1), got {mode!r}")
    return vals


def damped_least_squares(fk, jac, chi, q0, damping: float = 0.05, threshold: float = 0.1,
                         tol: float = 1e-12, max_iter: int = 100, max_step: float = 0.5) -> KinematicsResult:
    """Numerical inverse kinematics by damped least squares (the paper's conclusion).

    Iterates ``dq = J^T (J J^T + lambda^2 I)^{-1} (chi - fk(q))`` from ``q0`` with the
    numerically filtered damping of Chiaverini/Nakamura: ``lambda^2 = 0`` while the
    smallest singular value of J is above ``threshold`` (plain Newton steps, quadratic
    convergence) and ``lambda^2 = damping^2 (1 - (sigma_min / threshold)^2)`` near a
    singularity, so the step stays bounded there.  A step longer than ``max_step`` (rad)
    is scaled down.  Returns a :class:`KinematicsResult` with ``iterations`` and
    ``residual`` (|chi - fk(q)| in m); ``success`` is False, with a reason, when the
    residual is still above ``tol`` after ``max_iter`` iterations (typically a pose
    outside the workspace: the iteration then ends at the nearest reachable point).
    """
    q = np.array(q0, dtype=float)
    n = q.shape[0]
    res = math.inf
    for it in range(max_iter + 1):
        e = chi - fk(q)
        res = float(np.linalg.norm(e))
        if res <= tol:
            return KinematicsResult(True, "", q=np.array([_wrap(v) for v in q]), chi=chi.copy(),
                                    rho=np.array([_wrap(v) for v in q]), iterations=it, residual=res)
        if it == max_iter:
            break
        J = jac(q)
        smin = float(np.linalg.svd(J, compute_uv=False)[-1])
        lam2 = 0.0 if smin >= threshold else damping ** 2 * (1.0 - (smin / threshold) ** 2)
        dq = J.T @ np.linalg.solve(J @ J.T + lam2 * np.eye(n), e)
        step = float(np.linalg.norm(dq))
        if step > max_step:
            dq *= max_step / step
        q = q + dq
    return KinematicsResult(False, f"did not converge: residual {res:.3g} m after {max_iter} iterations "
                                   f"(tolerance {tol:.1g} m); the pose is probably outside the workspace",
                            q=np.array([_wrap(v) for v in q]), iterations=max_iter, residual=res)


# ========================================================== Serial2R (seed 000)
@dataclass
class Serial2RParams:
    """Parameters of the 2-DOF arm (seed 000, section "Simulacion y Animacion").

    Lengths m, masses kg, inertias kg*m^2 about each link's centre of mass, gravity m/s^2.
    ``lc_i`` is the distance of link i's centre of mass from its proximal joint.  The
    paper gives m1, m2, l1, l2 and sets I_izz = 0; it does not give lc_i.  ASSUMPTION:
    lc_i = l_i / 2 (symmetric links); see docs/SERIAL_ARMS.md.  Friction (motor joints,
    N*m*s/rad and N*m for positive/negative velocity) is not in the paper: zero.
    """

    l1: float = 0.40
    l2: float = 0.40
    lc1: float = 0.20
    lc2: float = 0.20
    m1: float = 3.03
    m2: float = 6.20
    I1: float = 0.0
    I2: float = 0.0
    gravity: float = 9.81
    fv_pos: list = field(default_factory=lambda: [0.0, 0.0])
    fv_neg: list = field(default_factory=lambda: [0.0, 0.0])
    fc_pos: list = field(default_factory=lambda: [0.0, 0.0])
    fc_neg: list = field(default_factory=lambda: [0.0, 0.0])

    @classmethod
    def from_dict(cls, d: dict | None) -> "Serial2RParams":
        return _params_from_dict(cls, d, "serial2r")

    def validate(self) -> None:
        for name in ("l1", "l2", "lc1", "lc2", "m1", "m2", "I1", "I2", "gravity"):
            _check_number("serial2r", name, getattr(self, name), positive=name in ("l1", "l2", "m2"))
        _check_friction("serial2r", self, 2)
        if self.m1 * self.lc1 ** 2 + self.I1 <= 0 and self.I2 <= 0:
            raise ConfigError("serial2r model: m1 lc1^2 + I1 and I2 are both zero, the inertia matrix is "
                              "singular at sin(q2) = 0; give link 1 or link 2 some inertia")

    def theta_dynamic(self) -> np.ndarray:
        """[a1, a2, b, g1, g2]: the parameters M, C, g are linear in.

        a1 = m1 lc1^2 + m2 l1^2 + I1, a2 = m2 lc2^2 + I2, b = m2 l1 lc2,
        g1 = (m1 lc1 + m2 l1) g, g2 = m2 lc2 g.
        """
        a1 = self.m1 * self.lc1 ** 2 + self.m2 * self.l1 ** 2 + self.I1
        a2 = self.m2 * self.lc2 ** 2 + self.I2
        b = self.m2 * self.l1 * self.lc2
        g1 = (self.m1 * self.lc1 + self.m2 * self.l1) * self.gravity
        g2 = self.m2 * self.lc2 * self.gravity
        return np.array([a1, a2, b, g1, g2])

    def friction_coeffs(self) -> np.ndarray:
        return friction_coeffs(self.fv_pos, self.fv_neg, self.fc_pos, self.fc_neg)

    def as_dict(self) -> dict:
        return asdict(self)


@njit(cache=True)
def _s2_MCg(q, qd, th):
    """Joint-space M, C, g in the motor angles q = (theta1, theta2 - theta1).

    th = [a1, a2, b, g1, g2].  M = P^T M_abs P etc. with theta = P q (see module doc)."""
    a1, a2, b, g1, g2 = th[0], th[1], th[2], th[3], th[4]
    c2 = math.cos(q[1])
    s2 = math.sin(q[1])
    M = np.empty((2, 2))
    C = np.empty((2, 2))
    g = np.empty(2)
    M[0, 0] = a1 + a2 + 2.0 * b * c2
    M[0, 1] = a2 + b * c2
    M[1, 0] = M[0, 1]
    M[1, 1] = a2
    h = b * s2
    C[0, 0] = -h * qd[1]
    C[0, 1] = -h * (qd[0] + qd[1])
    C[1, 0] = h * qd[0]
    C[1, 1] = 0.0
    c12 = math.cos(q[0] + q[1])
    g[0] = g1 * math.cos(q[0]) + g2 * c12
    g[1] = g2 * c12
    return M, C, g


@njit(cache=True)
def _s2_jac(q, qd, l1, l2):
    """(chi, J_A, J_A_dot) of the arm in motor angles."""
    c1 = math.cos(q[0])
    s1 = math.sin(q[0])
    c12 = math.cos(q[0] + q[1])
    s12 = math.sin(q[0] + q[1])
    chi = np.array([l1 * c1 + l2 * c12, l1 * s1 + l2 * s12])
    J = np.empty((2, 2))
    J[0, 0] = -l1 * s1 - l2 * s12
    J[0, 1] = -l2 * s12
    J[1, 0] = l1 * c1 + l2 * c12
    J[1, 1] = l2 * c12
    w = qd[0] + qd[1]                       # absolute rate of link 2
    Jd = np.empty((2, 2))
    Jd[0, 0] = -l1 * c1 * qd[0] - l2 * c12 * w
    Jd[0, 1] = -l2 * c12 * w
    Jd[1, 0] = -l1 * s1 * qd[0] - l2 * s12 * w
    Jd[1, 1] = -l2 * s12 * w
    return chi, J, Jd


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
def _s2_ik(x, y, elbow, l1, l2):
    """Inverse kinematics by Chace's construction (seed 000 eqs. 3-14, corrected).

    C = |P|, v = (l1^2 - l2^2 + C^2) / (2C) (eq. 8), u = sqrt(l1^2 - v^2) (eq. 6 prints
    sqrt(l1^2 - sigma): the square is missing), mu = P / C, lambda = mu x k.
    l1_vec = v mu - s u lambda, l2_vec = (C - v) mu + s u lambda with the paper's sign
    s = -elbow; theta_i = atan2 of the components (eqs. 12, 14 print the ratios).
    Returns (code, q1, q2) in motor angles."""
    C2 = x * x + y * y
    C = math.sqrt(C2)
    tol = 1e-12 * (l1 + l2)
    if C < NUMERICAL_FLOOR or C > l1 + l2 + tol or C < abs(l1 - l2) - tol:
        return UNREACHABLE, 0.0, 0.0
    v = (l1 * l1 - l2 * l2 + C2) / (2.0 * C)
    u = math.sqrt(max(l1 * l1 - v * v, 0.0))
    cp = x / C
    sp = y / C
    s = -elbow
    th1 = math.atan2(v * sp + s * u * cp, v * cp - s * u * sp)
    th2 = math.atan2((C - v) * sp - s * u * cp, (C - v) * cp + s * u * sp)
    return OK, th1, _wrap(th2 - th1)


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


@njit(cache=True)
def s2_accel_kernel(q, qd, tau, sim_aux):
    """Forward dynamics M q_dd = tau - f(q_dot) - C q_dot - g.

    sim_aux = [l1, l2, a1, a2, b, g1, g2, friction (2x4), smooth].  Returns (code, q_dd).
    M is positive definite for every q (it does not degrade at the elbow singularity)."""
    qdd = np.zeros(2)
    if not (_finite(q) and _finite(qd) and _finite(tau)):
        return BAD_INPUT, qdd
    M, C, g = _s2_MCg(q, qd, sim_aux[2:7])
    f = friction_kernel(qd, sim_aux[7:15].reshape((2, 4)), sim_aux[15])
    r0 = tau[0] - f[0] - C[0, 0] * qd[0] - C[0, 1] * qd[1] - g[0]
    r1 = tau[1] - f[1] - C[1, 0] * qd[0] - C[1, 1] * qd[1] - g[1]
    det = M[0, 0] * M[1, 1] - M[0, 1] * M[1, 0]
    if not det > 0.0:
        return SINGULAR, qdd
    qdd[0] = (M[1, 1] * r0 - M[0, 1] * r1) / det
    qdd[1] = (M[0, 0] * r1 - M[1, 0] * r0) / det
    return OK, qdd


@njit(cache=True)
def s2_regressor_kernel(buf, off, chid_r, chidd_r, aux, coulomb_eps):
    """Y (2x9) with Ms chidd_r + Cs chid_r + gs + fs = Y theta.

    theta = [a1, a2, b, g1, g2, fv1, fv2, fc1, fc2] (:meth:`Serial2R.theta`).  The arm moves
    in a vertical plane, so unlike the five-bar the gravity parameters are in Y (the
    adaptive law F = Y theta_hat + Kd s then also learns the load).  Column k is
    S^T (M_k a + C_k(q_dot) v + g_k) with a = S chidd_r + S_dot chid_r, v = S chid_r;
    friction columns are S^T (q_dot_i e_i) and S^T (sign(q_dot_i) e_i)."""
    S = mat(buf, off, SS, 2, 2)
    Sd = mat(buf, off, SD, 2, 2)
    q = vec(buf, off, RHO, 2)
    qd = vec(buf, off, RHOD, 2)
    a = np.zeros(2)
    v = np.zeros(2)
    for i in range(2):
        a[i] = S[i, 0] * chidd_r[0] + S[i, 1] * chidd_r[1] + Sd[i, 0] * chid_r[0] + Sd[i, 1] * chid_r[1]
        v[i] = S[i, 0] * chid_r[0] + S[i, 1] * chid_r[1]
    c2 = math.cos(q[1])
    s2 = math.sin(q[1])
    c1 = math.cos(q[0])
    c12 = math.cos(q[0] + q[1])
    Yj = np.zeros((2, 9))
    Yj[0, 0] = a[0]
    Yj[0, 1] = a[0] + a[1]
    Yj[1, 1] = a[0] + a[1]
    Yj[0, 2] = 2.0 * c2 * a[0] + c2 * a[1] - s2 * qd[1] * v[0] - s2 * (qd[0] + qd[1]) * v[1]
    Yj[1, 2] = c2 * a[0] + s2 * qd[0] * v[0]
    Yj[0, 3] = c1
    Yj[0, 4] = c12
    Yj[1, 4] = c12
    for i in range(2):
        Yj[i, 5 + i] = qd[i]
        Yj[i, 7 + i] = coulomb_sign(qd[i], coulomb_eps)
    Y = np.zeros((2, 9))
    for r in range(2):
        for k in range(9):
            Y[r, k] = S[0, r] * Yj[0, k] + S[1, r] * Yj[1, k]
    return Y


class _SerialBase(RobotModel):
    """What the two arms share: rho = q, mode handling, the Python-side API."""

    _off: np.ndarray
    _mode_names: tuple[str, ...] = ()

    def _mode(self, mode):
        return self.working_mode if mode is None else _check_signs(mode, len(self._mode_names),
                                                                   f"{self.name} working_mode "
                                                                   f"{self._mode_names}")

    def home(self) -> np.ndarray:
        return self._home.copy()

    def _aux_with_mode(self, mode) -> np.ndarray:
        aux = self._aux.copy()
        aux[:len(self._mode_names)] = self._mode(mode)
        return aux

    def state_from_pose(self, chi, chi_dot, mode=None) -> PoseState:
        """PoseState at pose chi (inverse kinematics in working mode ``mode``)."""
        if mode is None:
            return super().state_from_pose(chi, chi_dot)
        buf = np.empty(self.layout[-1])
        code = self.pose_kernel(as_vector(chi, self.n, "chi"), as_vector(chi_dot, self.n, "chi_dot"),
                                self._aux_with_mode(mode), buf)
        return PoseState(code, self.reason_for(code, buf), buf, self.layout_tuple, self.n, self.m,
                         self.margin_names)

    def pose_of(self, rho) -> np.ndarray:
        """chi of configuration rho = q (the direct kinematics)."""
        return self.forward_kinematics(rho).chi

    def _ok_state(self, q, qd, what):
        st = self.state_from_joints(q, qd)
        if not st.ok:
            raise ModelInputError(f"{what} at q = {np.asarray(q).tolist()}: {st.reason}")
        return st

    # ------------------------------------------------------------ kinematics
    def inverse_kinematics_all(self, chi) -> list[KinematicsResult]:
        """Every branch of the closed-form inverse, one per working mode."""
        return [self.inverse_kinematics(chi, mode=m) for m in self.all_modes]

    def analytic_jacobian(self, q) -> np.ndarray:
        """J_A(q) = d chi / d q (n, n)."""
        return self._jac(as_vector(q, self.n, "q"), np.zeros(self.n))[1]

    def jacobian_dot(self, q, qd) -> np.ndarray:
        """J_A_dot(q, q_dot) = d/dt J_A (n, n)."""
        return self._jac(as_vector(q, self.n, "q"), as_vector(qd, self.n, "q_dot"))[2]

    def S(self, q) -> np.ndarray:
        """S = J_A^{-1} (n, n), raises ModelInputError at a singular q."""
        return self._ok_state(q, np.zeros(self.n), "S").S.copy()

    def S_dot(self, q, qd) -> np.ndarray:
        """S_dot = d/dt J_A^{-1} = -J_A^{-1} J_A_dot J_A^{-1} (n, n)."""
        return self._ok_state(q, qd, "S_dot").S_dot.copy()

    def forward_velocity(self, q, qd) -> np.ndarray:
        """chi_dot = J_A q_dot (eqs. 15-16 for the 2R arm)."""
        return self.analytic_jacobian(q) @ as_vector(qd, self.n, "q_dot")

    def forward_acceleration(self, q, qd, qdd) -> np.ndarray:
        """chi_ddot = J_A q_ddot + J_A_dot q_dot."""
        q = as_vector(q, self.n, "q")
        qd = as_vector(qd, self.n, "q_dot")
        _, J, Jd = self._jac(q, qd)
        return J @ as_vector(qdd, self.n, "q_ddot") + Jd @ qd

    def inverse_velocity(self, q, chi_dot) -> np.ndarray:
        """q_dot = J_A^{-1} chi_dot; raises ModelInputError naming the margin if singular."""
        return self.S(q) @ as_vector(chi_dot, self.n, "chi_dot")

    def inverse_acceleration(self, q, qd, chi_ddot) -> np.ndarray:
        """q_ddot = J_A^{-1} (chi_ddot - J_A_dot q_dot) (seed 000, after eq. 16)."""
        q = as_vector(q, self.n, "q")
        qd = as_vector(qd, self.n, "q_dot")
        return self.S(q) @ (as_vector(chi_ddot, self.n, "chi_ddot") - self._jac(q, qd)[2] @ qd)

    def inverse_kinematics_numeric(self, chi, q0=None, **options) -> KinematicsResult:
        """Damped-least-squares inverse from ``q0`` (default home), see
        :func:`damped_least_squares` for the options and what is reported."""
        chi = as_vector(chi, self.n, "chi")
        q0 = self.home() if q0 is None else as_vector(q0, self.n, "q0")
        res = damped_least_squares(lambda q: self._jac(q, np.zeros(self.n))[0],
                                   lambda q: self._jac(q, np.zeros(self.n))[1], chi, q0, **options)
        if res.success:
            res = KinematicsResult(True, "", q=res.q, chi=res.chi, rho=res.rho, mode=self.mode_of(res.q),
                                   iterations=res.iterations, residual=res.residual)
        return res

    # --------------------------------------------------------------- dynamics
    def M(self, q) -> np.ndarray:
        """Joint-space inertia matrix M(q) (n, n), in the model's joints."""
        return self._MCg(as_vector(q, self.n, "q"), np.zeros(self.n), self._th)[0]

    def C(self, q, qd) -> np.ndarray:
        """Coriolis/centrifugal matrix C(q, q_dot) (Christoffel symbols, M_dot - 2C skew)."""
        return self._MCg(as_vector(q, self.n, "q"), as_vector(qd, self.n, "q_dot"), self._th)[1]

    def g(self, q) -> np.ndarray:
        """Gravity torques g(q) = dU/dq (n,)."""
        return self._MCg(as_vector(q, self.n, "q"), np.zeros(self.n), self._th)[2]

    def inverse_dynamics(self, q, qd, qdd) -> np.ndarray:
        """Motor efforts tau = M q_dd + C q_d + g + f(q_d) (n,) [N*m]."""
        q = as_vector(q, self.n, "q")
        qd = as_vector(qd, self.n, "q_dot")
        M, C, g = self._MCg(q, qd, self._th)
        return M @ as_vector(qdd, self.n, "q_ddot") + C @ qd + g + self.friction(qd)

    def joint_space_terms(self, q, qd):
        """(M, C, g) of the joint-space model (R = I for a serial arm)."""
        q = as_vector(q, self.n, "q")
        return self._MCg(q, as_vector(qd, self.n, "q_dot"), self._th)

    def friction(self, qd, smooth: float = 0.0) -> np.ndarray:
        return friction_kernel(as_vector(qd, self.n, "q_dot"), self._fric, float(smooth))

    def pose_friction(self, state, smooth: float = 0.0) -> np.ndarray:
        """fs = J_A^{-T} f(q_dot)."""
        return state.J_A_inv.T @ self.friction(state.qd, smooth)

    def energy(self, q, qd) -> float:
        """Total mechanical energy T + U (J), from the link-by-link oracle."""
        return self.kinetic_energy_links(q, qd) + self.potential_energy(q)


class Serial2R(_SerialBase):
    """The 2-DOF arm of seed 000 in a vertical plane (motor angles, motor torques).

    ``working_mode = (elbow,)`` selects the inverse-kinematics branch (elbow =
    sign(sin q2)); ``singularity_margin`` is the smallest |sin q2| that counts as
    away from the elbow singularity (arm stretched at the workspace boundary, or
    folded).
    """

    name = "serial2r"
    n = 2
    m = 2
    joint_names = ("shoulder", "elbow")
    passive_names = ()
    pose_names = ("x", "y")
    joint_units = ("rad", "rad")
    pose_units = ("m", "m")
    effort_units = ("N*m", "N*m")
    margin_names = ("sin_q2",)
    theta_names = ("a1", "a2", "b", "g1", "g2", "fv1", "fv2", "fc1", "fc2")
    reasons = _REASONS_2R
    all_modes = ((1,), (-1,))
    _mode_names = ("elbow",)
    state_kernel = staticmethod(s2_state_kernel)
    terms_kernel = staticmethod(s2_terms_kernel)
    pose_kernel = staticmethod(s2_pose_kernel)
    accel_kernel = staticmethod(s2_accel_kernel)
    regressor_kernel = staticmethod(s2_regressor_kernel)
    _fill = staticmethod(_s2_fill)
    _MCg = staticmethod(_s2_MCg)

    #: P = d theta / d q: absolute link angles from motor angles, theta = P q
    P = np.array([[1.0, 0.0], [1.0, 1.0]])

    def __init__(self, params: Serial2RParams | None = None, working_mode=(-1,),
                 singularity_margin: float = 0.2, home_q=(1.2100202043556711, -1.8988356252166603),
                 tool_length: float = 0.10):
        self.params = params or Serial2RParams()
        self.params.validate()
        self.working_mode = _check_signs(working_mode, 1, "serial2r working_mode (elbow,)")
        if not (0.0 < float(singularity_margin) < 1.0):
            raise ConfigError(f"serial2r kinematics.singularity_margin: must be in (0, 1), "
                              f"got {singularity_margin!r}")
        self.singularity_margin = float(singularity_margin)
        if isinstance(tool_length, bool) or not isinstance(tool_length, (int, float)) \
                or not math.isfinite(tool_length) or tool_length <= 0:
            raise ConfigError(f"serial2r kinematics.tool_length: must be a finite number > 0, got {tool_length!r}")
        self.tool_length = float(tool_length)
        self._th = self.params.theta_dynamic()
        self._fric = self.params.friction_coeffs()
        self._home = as_vector(home_q, 2, "home_q")
        self._aux = self.kernel_params()

    def kernel_params(self) -> np.ndarray:
        """[elbow, l1, l2, a1, a2, b, g1, g2]."""
        return np.concatenate([[float(self.working_mode[0]), self.params.l1, self.params.l2], self._th])

    def sim_params(self, smooth: float) -> np.ndarray:
        """[l1, l2, a1, a2, b, g1, g2, friction (2x4), smooth]."""
        return np.concatenate([[self.params.l1, self.params.l2], self._th, self._fric.ravel(),
                               [float(smooth)]])

    def _jac(self, q, qd):
        return _s2_jac(q, qd, self.params.l1, self.params.l2)

    @classmethod
    def from_config(cls, cfg: dict) -> "Serial2R":
        kin = dict(cfg.get("kinematics") or {})
        known = {"working_mode", "home_q", "singularity_margin", "joint_limits", "tool_length"}
        unknown = set(kin) - known
        if unknown:
            raise ConfigError(f"serial2r kinematics: unknown keys {sorted(unknown)} (expected {sorted(known)})")
        try:
            return cls(Serial2RParams.from_dict(cfg.get("model")),
                       working_mode=kin.get("working_mode", (-1,)),
                       singularity_margin=_kin_float(kin, "singularity_margin", 0.2, "serial2r"),
                       home_q=kin.get("home_q", (1.2100202043556711, -1.8988356252166603)),
                       tool_length=kin.get("tool_length", 0.10))
        except ModelInputError as exc:
            raise ConfigError(f"serial2r kinematics: {exc}") from None

    def theta(self) -> np.ndarray:
        p = self.params
        return np.concatenate([self._th, [p.fv_pos[0], p.fv_pos[1], p.fc_pos[0], p.fc_pos[1]]])

    def pose_terms_with(self, state, theta):
        """(Ms, Cs, gs) at ``state`` with parameters theta[:5] = [a1, a2, b, g1, g2]."""
        theta = as_vector(theta, 9, "theta")
        M, C, g = _s2_MCg(state.rho, state.rho_dot, theta[:5])
        return project(state.S, state.S_dot, M, C, g)

    # ------------------------------------------------------------- kinematics
    def mode_of(self, q) -> tuple[int]:
        """Elbow mode (sign of sin q2; +1 at exactly sin q2 = 0)."""
        q = as_vector(q, 2, "q")
        return (1 if math.sin(q[1]) >= 0 else -1,)

    def forward_kinematics(self, q, mode=None, guess=None) -> KinematicsResult:
        """Direct kinematics (eqs. 1-2): chi = l1 e(theta1) + l2 e(theta2)."""
        q = as_vector(q, 2, "q")
        chi = self._jac(q, np.zeros(2))[0]
        return KinematicsResult(True, "", q=q, chi=chi, rho=q.copy(), mode=self.mode_of(q))

    def inverse_kinematics(self, chi, mode=None) -> KinematicsResult:
        """Closed-form inverse (eqs. 3-14 corrected) in elbow mode ``mode`` = (elbow,)."""
        chi = as_vector(chi, 2, "chi")
        (e,) = self._mode(mode)
        p = self.params
        code, q1, q2 = _s2_ik(chi[0], chi[1], float(e), p.l1, p.l2)
        if code != OK:
            C = math.hypot(chi[0], chi[1])
            return KinematicsResult(False, f"unreachable: pose ({chi[0]:.6g}, {chi[1]:.6g}) m is at distance "
                                           f"{C:.6g} m from the shoulder; the arm reaches "
                                           f"[{abs(p.l1 - p.l2):.6g}, {p.l1 + p.l2:.6g}] m"
                                           + (" (and the direction is undefined on the shoulder axis)"
                                              if C < NUMERICAL_FLOOR else ""), mode=(e,))
        q = np.array([q1, q2])
        return KinematicsResult(True, "", q=q, chi=chi, rho=q.copy(), mode=(e,))

    # ------------------------------------------------ the paper's absolute angles
    def absolute_angles(self, q) -> np.ndarray:
        """theta = (theta1, theta2) of eqs. 1-2 from the motor angles q."""
        return self.P @ as_vector(q, 2, "q")

    def motor_angles(self, theta) -> np.ndarray:
        """q = (theta1, theta2 - theta1) from absolute link angles."""
        th = as_vector(theta, 2, "theta")
        return np.array([th[0], th[1] - th[0]])

    def jacobian_absolute(self, theta) -> np.ndarray:
        """d chi / d theta of eqs. 15-16."""
        t = as_vector(theta, 2, "theta")
        l1, l2 = self.params.l1, self.params.l2
        return np.array([[-l1 * math.sin(t[0]), -l2 * math.sin(t[1])],
                         [l1 * math.cos(t[0]), l2 * math.cos(t[1])]])

    def M_absolute(self, theta) -> np.ndarray:
        """Eq. 27 corrected: off-diagonal m2 l1 lc2 cos(theta1 - theta2) (the paper drops
        m2 and doubles it)."""
        t = as_vector(theta, 2, "theta")
        a1, a2, b = self._th[0], self._th[1], self._th[2]
        c = math.cos(t[0] - t[1])
        return np.array([[a1, b * c], [b * c, a2]])

    def C_absolute(self, theta, theta_dot) -> np.ndarray:
        """Eq. 28 corrected (coefficient m2 l1 lc2, not 2 l1 lc2)."""
        t = as_vector(theta, 2, "theta")
        td = as_vector(theta_dot, 2, "theta_dot")
        h = self._th[2] * math.sin(t[0] - t[1])
        return np.array([[0.0, h * td[1]], [-h * td[0], 0.0]])

    def g_absolute(self, theta) -> np.ndarray:
        """Eq. 29: ((m1 lc1 + m2 l1) g cos theta1, m2 lc2 g cos theta2)."""
        t = as_vector(theta, 2, "theta")
        return np.array([self._th[3] * math.cos(t[0]), self._th[4] * math.cos(t[1])])

    def generalized_forces_absolute(self, theta, theta_dot, theta_ddot) -> np.ndarray:
        """The paper's "tau" of eqs. 24-25 (corrected): Q = M_abs theta_dd + C_abs theta_d +
        g_abs.  These are generalized forces of the absolute angles, not motor torques;
        :meth:`motor_torques` converts (friction not included)."""
        td = as_vector(theta_dot, 2, "theta_dot")
        return (self.M_absolute(theta) @ as_vector(theta_ddot, 2, "theta_ddot")
                + self.C_absolute(theta, td) @ td + self.g_absolute(theta))

    @staticmethod
    def generalized_forces(tau) -> np.ndarray:
        """Q = (tau1 - tau2, tau2): the elbow motor acts on link 2 and reacts on link 1
        (virtual work tau1 dq1 + tau2 d(theta2 - theta1) = Q1 dtheta1 + Q2 dtheta2)."""
        t = as_vector(tau, 2, "tau")
        return np.array([t[0] - t[1], t[1]])

    @staticmethod
    def motor_torques(Q) -> np.ndarray:
        """tau = (Q1 + Q2, Q2), the inverse of :meth:`generalized_forces`."""
        Q = as_vector(Q, 2, "Q")
        return np.array([Q[0] + Q[1], Q[1]])

    # -------------------------------------------- closed phase: slider-crank 17-19
    def slider_crank_position(self, theta1, height: float = 0.0, branch: int = 1) -> float:
        """Eq. 17 generalised to a slide line y = height: the x of the wrist when the wrist
        slides on that line, C = l1 cos theta1 + branch sqrt(l2^2 - (height - l1 sin theta1)^2).

        height = 0 is the paper's eq. 17 (the line through the shoulder); branch = +1 is
        its printed sign (the wrist ahead of the elbow).  Raises ModelInputError when link 2
        cannot reach the line."""
        th1 = float(as_vector(theta1, 1, "theta1")[0])
        if branch not in (-1, 1):
            raise ModelInputError(f"branch: must be +1 or -1, got {branch!r}")
        l1, l2 = self.params.l1, self.params.l2
        dy = float(height) - l1 * math.sin(th1)
        if abs(dy) > l2:
            raise ModelInputError(f"slider_crank_position: link 2 cannot reach the line y = {height:.6g} m "
                                  f"from theta1 = {th1:.6g} rad (|dy| = {abs(dy):.6g} m > l2)")
        return l1 * math.cos(th1) + branch * math.sqrt(l2 * l2 - dy * dy)

    def slider_crank_inverse(self, C: float, mode=None) -> KinematicsResult:
        """Eqs. 18-19: joint angles with the wrist at (C, 0) on the slide line.

        theta1 = elbow_sign * acos((C^2 + l1^2 - l2^2) / (2 C l1)) and theta2 = -elbow_sign *
        acos((C^2 + l2^2 - l1^2) / (2 C l2)) (the paper prints the magnitudes of the two
        triangle angles; with elbow = -1, the elbow above the line, theta1 > 0 and link 2
        points down, theta2 < 0).  Returned as motor angles q."""
        C = float(as_vector(C, 1, "C")[0])
        (e,) = self._mode(mode)
        l1, l2 = self.params.l1, self.params.l2
        if not (abs(l1 - l2) <= abs(C) <= l1 + l2) or C <= 0:
            return KinematicsResult(False, f"unreachable: slider position C = {C:.6g} m outside "
                                           f"({abs(l1 - l2):.6g}, {l1 + l2:.6g}] m", mode=(e,))
        up = -e
        th1 = up * math.acos(min(1.0, (C * C + l1 * l1 - l2 * l2) / (2 * C * l1)))
        th2 = -up * math.acos(min(1.0, (C * C + l2 * l2 - l1 * l1) / (2 * C * l2)))
        q = self.motor_angles([th1, th2])
        return KinematicsResult(True, "", q=q, chi=np.array([C, 0.0]), rho=q.copy(), mode=(e,))

    # ------------------------------------------------------------------ energy
    def potential_energy(self, q) -> float:
        """U = g [(m1 lc1 + m2 l1) sin theta1 + m2 lc2 sin theta2] (eq. 23, zero at y = 0)."""
        th = self.absolute_angles(q)
        return float(self._th[3] * math.sin(th[0]) + self._th[4] * math.sin(th[1]))

    def kinetic_energy_links(self, q, qd) -> float:
        """Kinetic energy summed link by link from the CoM velocities (eq. 22).

        Independent of M(q): the oracle the tests compare 1/2 q_d^T M q_d to."""
        p = self.params
        th = self.absolute_angles(q)
        thd = self.P @ as_vector(qd, 2, "q_dot")
        e = lambda a: np.array([-math.sin(a), math.cos(a)])   # noqa: E731
        v1 = p.lc1 * thd[0] * e(th[0])
        v2 = p.l1 * thd[0] * e(th[0]) + p.lc2 * thd[1] * e(th[1])
        return float(0.5 * p.m1 * v1 @ v1 + 0.5 * p.I1 * thd[0] ** 2
                     + 0.5 * p.m2 * v2 @ v2 + 0.5 * p.I2 * thd[1] ** 2)

    def closed_chain(self, contact, tool_length: float | None = None) -> "ClosedChain":
        """The closed phase with the tool tip held at ``contact`` (see :class:`ClosedChain`)."""
        return ClosedChain(self, contact, self.tool_length if tool_length is None else tool_length)


# ================================================= Serial2R closed phase (31-38)
@njit(cache=True)
def _cc_terms(qp, qpd, l1, l2, l3, cx, cy, th):
    """Closed-chain terms at q' = (theta1, theta2, theta3) (absolute angles).

    phi(q') = l1 e(theta1) + l2 e(theta2) + l3 e(theta3) - contact  (2 constraints)
    alpha(q') = theta1                                              (independent coordinate)
    gamma = d[phi; alpha]/dq' (3x3), R = gamma^{-1} [0; 0; 1] (3,), R_dot = d/dt R along
    the given q'_dot (a time derivative: it already contains the rate).  M', C', g' are the arm's absolute-angle terms (eqs. 27-29 corrected) padded
    with a zero row/column for the massless tool.
    Returns (code, phi, D, R, R_dot, M', C', g', margin) with margin = |sin(theta3 - theta2)|.
    """
    s1 = math.sin(qp[0])
    c1 = math.cos(qp[0])
    s2 = math.sin(qp[1])
    c2 = math.cos(qp[1])
    s3 = math.sin(qp[2])
    c3 = math.cos(qp[2])
    phi = np.array([l1 * c1 + l2 * c2 + l3 * c3 - cx, l1 * s1 + l2 * s2 + l3 * s3 - cy])
    D = np.array([[-l1 * s1, -l2 * s2, -l3 * s3], [l1 * c1, l2 * c2, l3 * c3]])
    s32 = math.sin(qp[2] - qp[1])
    s31 = math.sin(qp[2] - qp[0])
    s21 = math.sin(qp[1] - qp[0])
    R = np.zeros(3)
    Rd = np.zeros(3)
    M = np.zeros((3, 3))
    C = np.zeros((3, 3))
    g = np.zeros(3)
    a1, a2, b, g1, g2 = th[0], th[1], th[2], th[3], th[4]
    c12 = math.cos(qp[0] - qp[1])
    h = b * math.sin(qp[0] - qp[1])
    M[0, 0] = a1
    M[0, 1] = b * c12
    M[1, 0] = b * c12
    M[1, 1] = a2
    C[0, 1] = h * qpd[1]
    C[1, 0] = -h * qpd[0]
    g[0] = g1 * c1
    g[1] = g2 * c2
    margin = abs(s32)
    if margin < NUMERICAL_FLOOR:
        return SINGULAR, phi, D, R, Rd, M, C, g, margin
    # dot the velocity loop l1 w1 e1' + l2 w2 e2' + l3 w3 e3' = 0 with e(theta3), e(theta2)
    R[0] = 1.0
    R[1] = -l1 * s31 / (l2 * s32)
    R[2] = l1 * s21 / (l3 * s32)
    w1, w2, w3 = qpd[0], qpd[1], qpd[2]
    c32 = math.cos(qp[2] - qp[1])
    c31 = math.cos(qp[2] - qp[0])
    c21 = math.cos(qp[1] - qp[0])
    d32 = c32 * (w3 - w2)
    Rd[1] = -l1 * (c31 * (w3 - w1) * s32 - s31 * d32) / (l2 * s32 * s32)
    Rd[2] = l1 * (c21 * (w2 - w1) * s32 - s21 * d32) / (l3 * s32 * s32)
    return OK, phi, D, R, Rd, M, C, g, margin


@njit(cache=True)
def _cc_accel(qp, u, tau, aux):
    """Reduced closed-chain dynamics M* u_dot + C* u + g* = b . tau (eq. 38 corrected).

    aux = [l1, l2, l3, cx, cy, a1, a2, b, g1, g2].  The motor torques act on alpha through
    R^T Q' with Q' = (tau1 - tau2, tau2, 0) (wrist unactuated).  Returns (code, u_dot,
    q'_dot = R u)."""
    qpd0 = np.zeros(3)
    code, phi, D, R, Rd, M, C, g, margin = _cc_terms(qp, qpd0, aux[0], aux[1], aux[2], aux[3], aux[4],
                                                     aux[5:10])
    if code != OK:
        return code, 0.0, qpd0
    qpd = R * u
    code, phi, D, R, Rd, M, C, g, margin = _cc_terms(qp, qpd, aux[0], aux[1], aux[2], aux[3], aux[4],
                                                     aux[5:10])
    A = R.reshape((3, 1)).copy()
    Ad = Rd.reshape((3, 1)).copy()          # Rd is already d/dt R along q'_dot = R u
    Ms, Cs, gs = project(A, Ad, M, C, g)
    bt = R[0] * (tau[0] - tau[1]) + R[1] * tau[1]
    ud = (bt - Cs[0, 0] * u - gs[0]) / Ms[0, 0]
    return OK, ud, qpd


@njit(cache=True)
def _cc_rk4(qp, u, tau, aux, dt, substeps):
    """RK4 of (q', u) with q'_dot = R(q') u, u_dot from :func:`_cc_accel`."""
    h = dt / substeps
    for _ in range(substeps):
        c1, a1, v1 = _cc_accel(qp, u, tau, aux)
        c2, a2, v2 = _cc_accel(qp + 0.5 * h * v1, u + 0.5 * h * a1, tau, aux)
        c3, a3, v3 = _cc_accel(qp + 0.5 * h * v2, u + 0.5 * h * a2, tau, aux)
        c4, a4, v4 = _cc_accel(qp + h * v3, u + h * a3, tau, aux)
        code = c1 | c2 | c3 | c4
        if code != 0:
            return code, qp, u
        qp = qp + (h / 6.0) * (v1 + 2.0 * v2 + 2.0 * v3 + v4)
        u = u + (h / 6.0) * (a1 + 2.0 * a2 + 2.0 * a3 + a4)
    return 0, qp, u


class ClosedChain:
    """Closed phase of seed 000: the tool holds an object against a surface.

    The tool (gripper plus object) is a massless link of length ``tool_length`` l3
    on a free (unactuated) wrist at the end of link 2; its tip is held at the fixed
    point ``contact`` = (cx, cy) of the surface (the object neither slips nor lifts,
    i.e. a pivot).  With the dependent coordinates q' = (theta1, theta2, theta3)
    (absolute angles, theta3 the tool angle) the loop closure is (eq. 32 corrected)::

        phi(q') = l1 e(theta1) + l2 e(theta2) + l3 e(theta3) - contact = 0

    a four-bar linkage with one degree of freedom; the independent coordinate is
    alpha = theta1 (eq. 31, Theta = [1 0 0]).  gamma = d[phi; alpha]/dq',
    R = gamma^{-1} [0; 0; 1] (eq. 33) and the reduced model (eqs. 34-36, corrected) is::

        M* = R^T M' R,  C* = R^T (M' R_dot + C' R),  g* = R^T g',
        M* alpha_dd + C* alpha_d + g* = R^T Q' = b(q') . tau

    with Q' = (tau1 - tau2, tau2, 0).  Two motors drive one DOF (redundant actuation):
    the motion fixes only b . tau, the rest of tau is an internal force that the
    contact reaction lambda absorbs (:meth:`distribute`).  Singular (dead point of the
    four-bar) when link 2 and the tool are aligned, sin(theta3 - theta2) -> 0: there
    theta1 reverses, so alpha = theta1 (the paper's choice) stops being a coordinate and
    a motion through it switches the assembly mode (:meth:`assembly_of`).  The margin
    |sin(theta3 - theta2)| is :meth:`margin`.
    """

    def __init__(self, model: Serial2R, contact, tool_length: float):
        self.model = model
        self.contact = as_vector(contact, 2, "contact")
        if not (isinstance(tool_length, (int, float)) and math.isfinite(tool_length) and tool_length > 0):
            raise ModelInputError(f"tool_length: must be a finite number > 0, got {tool_length!r}")
        self.l3 = float(tool_length)
        p = model.params
        self._aux = np.concatenate([[p.l1, p.l2, self.l3, self.contact[0], self.contact[1]],
                                    model._th[:5]])

    def _terms(self, qp, qpd=None):
        qp = as_vector(qp, 3, "q'")
        qpd = np.zeros(3) if qpd is None else as_vector(qpd, 3, "q'_dot")
        a = self._aux
        return _cc_terms(qp, qpd, a[0], a[1], a[2], a[3], a[4], a[5:10])

    def _ok_terms(self, qp, qpd=None):
        out = self._terms(qp, qpd)
        if out[0] != OK:
            raise ModelInputError(f"closed chain at q' = {np.asarray(qp).tolist()}: dead point, "
                                  f"|sin(theta3 - theta2)| = {out[8]:.3g}")
        return out

    def constraint(self, qp) -> np.ndarray:
        """phi(q') (2,), zero on the closed chain."""
        return self._terms(qp)[1]

    def constraint_jacobian(self, qp) -> np.ndarray:
        """D = d phi / d q' (2, 3)."""
        return self._terms(qp)[2]

    def gamma(self, qp) -> np.ndarray:
        """gamma = d [phi; alpha] / d q' (3, 3) of eq. 33."""
        return np.vstack([self.constraint_jacobian(qp), [1.0, 0.0, 0.0]])

    def R(self, qp) -> np.ndarray:
        """R(q') (3,), q'_dot = R alpha_dot (eq. 33; eq. 37 as printed is garbled)."""
        return self._ok_terms(qp)[3].copy()

    def R_dot(self, qp, alpha_dot: float) -> np.ndarray:
        """d/dt R along the closed-chain motion with rate alpha_dot."""
        R = self.R(qp)
        return self._ok_terms(qp, R * float(alpha_dot))[4].copy()

    def margin(self, qp) -> float:
        return float(self._terms(qp)[8])

    def input_map(self, qp) -> np.ndarray:
        """b(q') (2,): R^T Q' = R1 (tau1 - tau2) + R2 tau2 = b . tau, b = (R1, R2 - R1), R1 = 1.

        b2 = R2 - R1 is the elbow motor's rate per unit alpha_dot."""
        R = self.R(qp)
        return np.array([R[0], R[1] - R[0]])

    def full_terms(self, qp, qpd):
        """(M', C', g') (3x3, 3x3, 3) of the unconstrained chain arm + massless tool."""
        out = self._terms(qp, qpd)
        return out[5].copy(), out[6].copy(), out[7].copy()

    def reduced_terms(self, qp, alpha_dot: float):
        """(M*, C*, g*) scalars of eqs. 34-36 via :func:`robot_models.projection.project`."""
        R = self.R(qp)
        out = self._ok_terms(qp, R * float(alpha_dot))
        A = R.reshape(3, 1)
        Ad = out[4].reshape(3, 1)             # d/dt R along q'_dot = R alpha_dot
        Ms, Cs, gs = project(A, Ad, out[5], out[6], out[7])
        return float(Ms[0, 0]), float(Cs[0, 0]), float(gs[0])

    def assembly_of(self, qp) -> int:
        """Assembly mode of the four-bar at q': sign((contact - E) x (W - E)), E the elbow,
        W the wrist (+1: the wrist to the left of the line elbow -> contact)."""
        th = as_vector(qp, 3, "q'")
        l1, l2 = self.model.params.l1, self.model.params.l2
        E = l1 * np.array([math.cos(th[0]), math.sin(th[0])])
        W = E + l2 * np.array([math.cos(th[1]), math.sin(th[1])])
        d, w = self.contact - E, W - E
        return 1 if d[0] * w[1] - d[1] * w[0] >= 0 else -1

    def position(self, alpha: float, assembly: int) -> KinematicsResult:
        """Position analysis: q' from alpha = theta1 in assembly mode ``assembly``
        (:meth:`assembly_of`): the elbow E = l1 e(alpha), the wrist W on the circles
        |W - E| = l2 and |W - contact| = l3."""
        a = float(as_vector(alpha, 1, "alpha")[0])
        if assembly not in (-1, 1):
            raise ModelInputError(f"assembly: must be +1 or -1, got {assembly!r}")
        l1, l2, l3 = self.model.params.l1, self.model.params.l2, self.l3
        E = l1 * np.array([math.cos(a), math.sin(a)])
        d = self.contact - E
        dist = float(np.hypot(*d))
        if not (abs(l2 - l3) <= dist <= l2 + l3) or dist < NUMERICAL_FLOOR:
            return KinematicsResult(False, f"no assembly: elbow-to-contact distance {dist:.6g} m outside "
                                           f"[{abs(l2 - l3):.6g}, {l2 + l3:.6g}] m at alpha = {a:.6g} rad",
                                    mode=(assembly,))
        v = (l2 * l2 - l3 * l3 + dist * dist) / (2 * dist)
        hgt = math.sqrt(max(l2 * l2 - v * v, 0.0))
        ux, uy = d / dist
        W = E + v * np.array([ux, uy]) + assembly * hgt * np.array([-uy, ux])
        th2 = math.atan2(W[1] - E[1], W[0] - E[0])
        th3 = math.atan2(self.contact[1] - W[1], self.contact[0] - W[0])
        qp = np.array([a, th2, th3])
        return KinematicsResult(True, "", rho=qp, q=self.model.motor_angles(qp[:2]), mode=(assembly,))

    def distribute(self, qp, alpha_dot: float, alpha_ddot: float, normal_force: float | None = 0.0,
                   normal=(0.0, 1.0)):
        """Motor torques tau (2,) and contact reaction lambda (2,) for a closed-chain motion.

        The full equations M' q'_dd + C' q'_d + g' = B tau + D^T lambda (B maps tau to Q',
        lambda is the force of the surface on the tool tip) with q'_d = R alpha_d,
        q'_dd = R alpha_dd + R_dot alpha_d have a one-parameter family of solutions.
        ``normal_force`` F >= 0 picks the one where the tool presses on the surface with
        F along ``normal`` (lambda . normal = F); ``None`` picks the minimum-norm torques
        (the surface then takes whatever force it must).  Returns (tau, lambda)."""
        qp = as_vector(qp, 3, "q'")
        R = self.R(qp)
        out = self._ok_terms(qp, R * float(alpha_dot))
        D, Rd, M, C, g = out[2], out[4], out[5], out[6], out[7]
        qpd = R * alpha_dot
        qpdd = R * alpha_ddot + Rd * alpha_dot
        h = M @ qpdd + C @ qpd + g
        B = np.array([[1.0, -1.0], [0.0, 1.0], [0.0, 0.0]])
        if normal_force is None:
            bvec = B.T @ R
            fstar = float(R @ h)
            tau = bvec * fstar / float(bvec @ bvec)
            # lambda from the rows D^T lambda = h - B tau (consistent, least squares exact)
            lam = np.linalg.lstsq(D.T, h - B @ tau, rcond=None)[0]
            return tau, lam
        nrm = as_vector(normal, 2, "normal")
        nrm = nrm / np.linalg.norm(nrm)
        tng = np.array([-nrm[1], nrm[0]])
        # unknowns tau1, tau2, lambda_t;  lambda = F n + lambda_t t
        A = np.column_stack([B, D.T @ tng])
        rhs = h - D.T @ (float(normal_force) * nrm)
        ok, x = solve_small(A, rhs)
        if not ok:
            raise ModelInputError("closed chain: the holding force cannot be set at this configuration "
                                  "(tool along the surface)")
        return x[:2].copy(), float(normal_force) * nrm + x[2] * tng

    def kkt_accelerations(self, qp, qpd, tau):
        """Independent check of the reduced model: q'_dd and lambda from the KKT system
        [[M', -D^T], [D, 0]] [q'_dd; lambda] = [B tau - C' q'_d - g'; -D_dot q'_d]."""
        qp = as_vector(qp, 3, "q'")
        qpd = as_vector(qpd, 3, "q'_dot")
        tau = as_vector(tau, 2, "tau")
        _, _, D, _, _, M, C, g, _ = self._terms(qp, qpd)
        l1, l2, l3 = self.model.params.l1, self.model.params.l2, self.l3
        # D_dot q'_d: derivative of the velocity loop (the centripetal terms)
        ls = np.array([l1, l2, l3])
        Ddq = np.array([-(ls * np.cos(qp) * qpd ** 2).sum(), -(ls * np.sin(qp) * qpd ** 2).sum()])
        B = np.array([[1.0, -1.0], [0.0, 1.0], [0.0, 0.0]])
        K = np.zeros((5, 5))
        K[:3, :3] = M
        K[:3, 3:] = -D.T
        K[3:, :3] = D
        rhs = np.concatenate([B @ tau - C @ qpd - g, -Ddq])
        sol = np.linalg.solve(K, rhs)
        return sol[:3], sol[3:]

    def step(self, qp, alpha_dot, tau, dt: float, substeps: int = 2):
        """RK4 step of the reduced closed-chain plant; returns (q', alpha_dot)."""
        code, qp2, u2 = _cc_rk4(as_vector(qp, 3, "q'"), float(alpha_dot), as_vector(tau, 2, "tau"),
                                self._aux, float(dt), int(substeps))
        if code != OK:
            raise ModelInputError(f"closed chain stopped at q' = {np.asarray(qp).tolist()}: dead point")
        return qp2, float(u2)

    def energy(self, qp, alpha_dot: float) -> float:
        """T + U of the arm on the closed chain (the tool is massless)."""
        R = self.R(qp)
        th = np.asarray(qp, dtype=float)
        q = self.model.motor_angles(th[:2])
        qd = self.model.motor_angles((R * alpha_dot)[:2])
        return self.model.energy(q, qd)


# ----------------------------------------------------------- grasp task simulation
@dataclass
class GraspTask:
    """A grasp: move (open phase), grip the object, tilt the tool about it (closed phase).

    Open phase: rest-to-rest quintic of the wrist from the home pose to the point
    ``tool_length`` above ``contact`` in ``open_time``, then ``settle_time`` at rest.
    At the switch the tool hangs vertically with its tip on the object (the contact
    point is taken as the tip position at that instant) and the chain closes (plastic
    impact of the small residual velocity).  Closed phase: alpha = theta1 follows a
    quintic in ``closed_time`` to the value at which the tool angle is
    ``tool_angle_goal`` (rad, absolute), then ``hold_time`` at rest, while the tool
    presses on the surface with ``normal_force`` N (None: minimum-norm torques).
    Control: computed torque, pose space in the open phase (:mod:`controllers`) and on
    alpha in the closed phase, both with natural frequency ``omega`` (rad/s), critically
    damped.  All times in s.
    """

    contact: tuple = (0.55, 0.0)
    open_time: float = 2.0
    settle_time: float = 0.5
    closed_time: float = 2.0
    hold_time: float = 0.5
    tool_angle_goal: float = -math.pi / 2 + 0.5
    normal_force: float | None = 0.0
    omega: float = 30.0
    dt: float = 1e-3
    substeps: int = 2


@dataclass
class GraspRecord:
    t: np.ndarray            # (N,) s
    tau: np.ndarray          # (N, 2) motor torques applied, N*m
    phase: np.ndarray        # (N,) 0 open, 1 closed
    chi: np.ndarray          # (N, 2) wrist position, m
    q: np.ndarray            # (N, 2) motor angles
    tool_angle: np.ndarray   # (N,) theta3 in the closed phase (nan in the open phase)
    lam: np.ndarray          # (N, 2) contact reaction on the tool (closed phase), N
    phi_norm: np.ndarray     # (N,) |phi(q')| constraint residual (closed phase), m
    error: np.ndarray        # (N,) tracking error: |chi_d - chi| (open, m) or |alpha_d - alpha| (closed, rad)
    switch_time: float
    normal_force: float | None
    impact_dv: float         # |change of alpha_dot| at the switch, rad/s
    contact: np.ndarray      # actual contact point (tip at the switch), m

    def summary(self) -> dict:
        """Peak and RMS motor torques per phase and the closed/open ratios."""
        out = {}
        for ph, name in ((0, "open"), (1, "closed")):
            sel = self.phase == ph
            tau = self.tau[sel]
            out[name] = {"peak_abs_nm": [float(v) for v in np.max(np.abs(tau), axis=0)],
                         "rms_nm": [float(v) for v in np.sqrt(np.mean(tau ** 2, axis=0))]}
        out["ratio_peak_closed_over_open"] = [c / o if o > 0 else float("inf") for c, o in
                                              zip(out["closed"]["peak_abs_nm"], out["open"]["peak_abs_nm"])]
        out["ratio_rms_closed_over_open"] = [c / o if o > 0 else float("inf") for c, o in
                                             zip(out["closed"]["rms_nm"], out["open"]["rms_nm"])]
        sel = self.phase == 1
        out["max_constraint_residual_m"] = float(np.max(self.phi_norm[sel]))
        out["normal_force_n"] = self.normal_force
        out["contact_normal_force_range_n"] = [float(self.lam[sel, 1].min()), float(self.lam[sel, 1].max())]
        out["impact_dv_rad_s"] = self.impact_dv
        out["max_error_open_m"] = float(np.max(self.error[self.phase == 0]))
        out["max_error_closed_rad"] = float(np.max(self.error[sel]))
        return out


def _quintic(t, T, a, b):
    u = min(max(t / T, 0.0), 1.0)
    d = b - a
    return (a + d * (10 * u ** 3 - 15 * u ** 4 + 6 * u ** 5), d * (30 * u ** 2 - 60 * u ** 3 + 30 * u ** 4) / T,
            d * (60 * u - 180 * u ** 2 + 120 * u ** 3) / T ** 2)


def simulate_grasp(model: Serial2R, task: GraspTask | None = None, q0=None) -> GraspRecord:
    """Simulate :class:`GraspTask` on ``model``: open phase, switch, closed phase.

    Open phase plant: the 2-DOF arm (``model.accel_kernel``, RK4); closed phase plant:
    the reduced closed-chain model integrated in q' (3) and alpha_dot (q'_dot = R u), so
    |phi(q')| measures the drift of the constrained integration (recorded)."""
    from .controllers import ComputedTorque
    from .engine import rk4_stepper
    from .trajectories import PointToPoint

    task = task or GraspTask()
    dt, sub = float(task.dt), int(task.substeps)
    l3 = model.tool_length
    contact = as_vector(task.contact, 2, "contact")
    q = model.home() if q0 is None else as_vector(q0, 2, "q0")
    qd = np.zeros(2)
    start = model.forward_kinematics(q).chi
    wrist_goal = contact + np.array([0.0, l3])
    ik = model.inverse_kinematics(wrist_goal)
    if not ik:
        raise ModelInputError(f"grasp: {ik.reason}")
    w = float(task.omega)
    ctrl = ComputedTorque(model, {"kp": w * w, "kv": 2 * w})
    traj = PointToPoint(start, wrist_goal, task.open_time, task.open_time + task.settle_time)
    step = rk4_stepper(model.accel_kernel)
    sim_aux = model.sim_params(0.0)
    from .controllers import Reference
    n_open = int(round((task.open_time + task.settle_time) / dt))
    n_closed = int(round((task.closed_time + task.hold_time) / dt))
    N = n_open + n_closed
    rec = dict(tau=np.zeros((N, 2)), chi=np.zeros((N, 2)), q=np.zeros((N, 2)), th3=np.full(N, np.nan),
               lam=np.zeros((N, 2)), phi=np.zeros(N), err=np.zeros(N))
    for k in range(n_open):
        t = k * dt
        st = model.state_from_joints(q, qd)
        ref = Reference(*traj.sample(t))
        out = ctrl.compute(st, ref, dt)
        if not out.ok:
            raise ModelInputError(f"grasp open phase at t = {t:.3f} s: {out.reason}")
        rec["tau"][k] = out.tau
        rec["chi"][k] = st.chi
        rec["q"][k] = q
        rec["err"][k] = float(np.linalg.norm(out.error))
        code, q, qd = step(q, qd, out.tau, sim_aux, dt, sub)
        if code != 0:
            raise ModelInputError(f"grasp open phase: plant stopped at t = {t:.3f} s: {model.reason_for(code)}")
    # ---- switch: the tool hangs vertically and its tip grips the object there
    th = model.absolute_angles(q)
    wrist = model.forward_kinematics(q).chi
    actual_contact = wrist + np.array([0.0, -l3])
    cc = ClosedChain(model, actual_contact, l3)
    qp = np.array([th[0], th[1], -math.pi / 2])
    thd = model.P @ qd
    R = cc.R(qp)
    Mp, _, _ = cc.full_terms(qp, np.zeros(3))
    # plastic impact: alpha_dot+ = (R^T M' R)^{-1} R^T M' q'_dot-  (tool massless: theta3_dot irrelevant)
    qpd_minus = np.array([thd[0], thd[1], 0.0])
    u = float(R @ Mp @ qpd_minus) / float(R @ Mp @ R)
    impact_dv = abs(u - thd[0])
    goal_wrist = actual_contact - l3 * np.array([math.cos(task.tool_angle_goal), math.sin(task.tool_angle_goal)])
    gik = model.inverse_kinematics(goal_wrist)
    if not gik:
        raise ModelInputError(f"grasp: tool angle goal {task.tool_angle_goal:.4f} rad: {gik.reason}")
    a0, a1 = qp[0], gik.q[0]
    for j in range(n_closed):
        k = n_open + j
        t = j * dt
        ad, add_d, addd = _quintic(t, task.closed_time, a0, a1)
        e, ed = ad - qp[0], add_d - u
        acc = addd + w * w * e + 2 * w * ed
        tau, lam = cc.distribute(qp, u, acc, task.normal_force)
        rec["tau"][k] = tau
        rec["lam"][k] = lam
        rec["q"][k] = model.motor_angles(qp[:2])
        rec["chi"][k] = model.forward_kinematics(rec["q"][k]).chi
        rec["th3"][k] = qp[2]
        rec["phi"][k] = float(np.linalg.norm(cc.constraint(qp)))
        rec["err"][k] = abs(e)
        if cc.margin(qp) < DEAD_POINT_MARGIN:
            raise ModelInputError(f"grasp closed phase at t = {t:.3f} s: the four-bar is near a dead point "
                                  f"(|sin(theta3 - theta2)| = {cc.margin(qp):.3g}), where alpha = theta1 "
                                  f"stops being a coordinate; choose a smaller tool_angle_goal")
        qp, u = cc.step(qp, u, tau, dt, sub)
    t_all = np.arange(N) * dt
    phase = np.r_[np.zeros(n_open, dtype=int), np.ones(n_closed, dtype=int)]
    return GraspRecord(t=t_all, tau=rec["tau"], phase=phase, chi=rec["chi"], q=rec["q"], tool_angle=rec["th3"],
                       lam=rec["lam"], phi_norm=rec["phi"], error=rec["err"], switch_time=n_open * dt,
                       normal_force=task.normal_force, impact_dv=float(impact_dv), contact=actual_contact)


def plot_grasp(records: dict, path: str) -> str:
    """Motor torques of both phases for several grasp runs (label -> GraspRecord) into a PNG."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(3, 1, figsize=(9, 9), sharex=True)
    styles = ["-", "--", ":", "-."]
    for i, (label, r) in enumerate(records.items()):
        ls = styles[i % len(styles)]
        axes[0].plot(r.t, r.tau[:, 0], ls, lw=1.0, label=label)
        axes[1].plot(r.t, r.tau[:, 1], ls, lw=1.0, label=label)
        sel = r.phase == 1
        axes[2].plot(r.t[sel], r.lam[sel, 1], ls, lw=1.0, label=label)
    first = next(iter(records.values()))
    for ax in axes:
        ax.axvline(first.switch_time, color="k", lw=0.8, alpha=0.6)
        ax.grid(True, alpha=0.3)
    axes[0].set_ylabel("τ1 shoulder [N·m]")
    axes[1].set_ylabel("τ2 elbow [N·m]")
    axes[2].set_ylabel("surface force on tool, normal [N]")
    axes[2].set_xlabel("t [s]  (open phase | closed phase)")
    axes[0].legend(fontsize=8)
    axes[0].set_title("Serial2R grasp task: motor torques in the open and the closed phase")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


# ========================================================== Teachbot (seed 002)
@dataclass
class TeachbotParams:
    """DH parameters of Table 1 (m) and dynamic parameters.

    The paper gives only the geometry (d1 = 0.28616, a2 = 0.30226, a3 = 0.285 m; reach
    d1 + a2 + a3 = 0.873 m as the paper states).  Every dynamic value is an ASSUMPTION
    (estimated, the robot's YAML says how): ``I1`` inertia of link 1 about the vertical
    axis (its CoM on that axis); links 2 and 3 with mass m_i, CoM at lc_i along the link
    from its proximal joint, principal inertias (Ixx_i along the link, Iyy_i in the arm
    plane, Izz_i about the joint axis) about the CoM in the DH frame axes.
    """

    d1: float = 0.28616
    a2: float = 0.30226
    a3: float = 0.285
    I1: float = 4.0e-3
    m2: float = 0.40
    lc2: float = 0.15113
    Ixx2: float = 1.0e-4
    Iyy2: float = 3.05e-3
    Izz2: float = 3.05e-3
    m3: float = 0.30
    lc3: float = 0.17
    Ixx3: float = 1.0e-4
    Iyy3: float = 2.03e-3
    Izz3: float = 2.03e-3
    gravity: float = 9.81
    fv_pos: list = field(default_factory=lambda: [0.0, 0.0, 0.0])
    fv_neg: list = field(default_factory=lambda: [0.0, 0.0, 0.0])
    fc_pos: list = field(default_factory=lambda: [0.0, 0.0, 0.0])
    fc_neg: list = field(default_factory=lambda: [0.0, 0.0, 0.0])

    @classmethod
    def from_dict(cls, d: dict | None) -> "TeachbotParams":
        return _params_from_dict(cls, d, "teachbot")

    def validate(self) -> None:
        for name in ("d1", "a2", "a3", "I1", "m2", "lc2", "Ixx2", "Iyy2", "Izz2", "m3", "lc3", "Ixx3",
                     "Iyy3", "Izz3", "gravity"):
            _check_number("teachbot", name, getattr(self, name),
                          positive=name in ("a2", "a3", "I1", "Izz2", "Izz3"))
        _check_friction("teachbot", self, 3)

    def dynamic(self) -> np.ndarray:
        """[I1, m2, lc2, Ixx2, Iyy2, Izz2, m3, lc3, Ixx3, Iyy3, Izz3, g] (kernel order)."""
        return np.array([self.I1, self.m2, self.lc2, self.Ixx2, self.Iyy2, self.Izz2, self.m3, self.lc3,
                         self.Ixx3, self.Iyy3, self.Izz3, self.gravity])

    def friction_coeffs(self) -> np.ndarray:
        return friction_coeffs(self.fv_pos, self.fv_neg, self.fc_pos, self.fc_neg)

    def as_dict(self) -> dict:
        return asdict(self)


@njit(cache=True)
def _tb_jac(q, qd, d1, a2, a3):
    """(chi, J_A, J_A_dot) of eqs. 9-11 (P = Rz(theta1) (r, 0, z)), r the horizontal reach."""
    c1 = math.cos(q[0])
    s1 = math.sin(q[0])
    c2 = math.cos(q[1])
    s2 = math.sin(q[1])
    c23 = math.cos(q[1] + q[2])
    s23 = math.sin(q[1] + q[2])
    r = a2 * c2 + a3 * c23
    h = a2 * s2 + a3 * s23
    chi = np.array([c1 * r, s1 * r, d1 + h])
    J = np.empty((3, 3))
    J[0, 0] = -s1 * r
    J[1, 0] = c1 * r
    J[2, 0] = 0.0
    J[0, 1] = -c1 * h
    J[1, 1] = -s1 * h
    J[2, 1] = r
    J[0, 2] = -c1 * a3 * s23
    J[1, 2] = -s1 * a3 * s23
    J[2, 2] = a3 * c23
    w1 = qd[0]
    w23 = qd[1] + qd[2]
    rd = -a2 * s2 * qd[1] - a3 * s23 * w23
    hd = a2 * c2 * qd[1] + a3 * c23 * w23
    Jd = np.empty((3, 3))
    Jd[0, 0] = -c1 * w1 * r - s1 * rd
    Jd[1, 0] = -s1 * w1 * r + c1 * rd
    Jd[2, 0] = 0.0
    Jd[0, 1] = s1 * w1 * h - c1 * hd
    Jd[1, 1] = -c1 * w1 * h - s1 * hd
    Jd[2, 1] = rd
    Jd[0, 2] = s1 * w1 * a3 * s23 - c1 * a3 * c23 * w23
    Jd[1, 2] = -c1 * w1 * a3 * s23 - s1 * a3 * c23 * w23
    Jd[2, 2] = -a3 * s23 * w23
    return chi, J, Jd


@njit(cache=True)
def _tb_MCg(q, qd, a2, th):
    """Joint-space M, C (Christoffel), g of the Teachbot.

    th = [I1, m2, lc2, Ixx2, Iyy2, Izz2, m3, lc3, Ixx3, Iyy3, Izz3, g] (TeachbotParams.dynamic).  The link
    CoMs lie on the DH x axes and the inertias are principal in the DH frames, so M is
    block-diagonal: the yaw inertia M11 and the planar 2x2 block of (theta2, theta3)."""
    I1, m2, lc2, Ix2, Iy2, Iz2 = th[0], th[1], th[2], th[3], th[4], th[5]
    m3, lc3, Ix3, Iy3, Iz3, grav = th[6], th[7], th[8], th[9], th[10], th[11]
    c2 = math.cos(q[1])
    s2 = math.sin(q[1])
    c3 = math.cos(q[2])
    s3 = math.sin(q[2])
    c23 = math.cos(q[1] + q[2])
    s23 = math.sin(q[1] + q[2])
    r3 = a2 * c2 + lc3 * c23                 # horizontal distance of link 3's CoM from the axis
    M = np.zeros((3, 3))
    M[0, 0] = (I1 + m2 * lc2 * lc2 * c2 * c2 + Ix2 * s2 * s2 + Iy2 * c2 * c2 + m3 * r3 * r3
               + Ix3 * s23 * s23 + Iy3 * c23 * c23)
    M[1, 1] = m2 * lc2 * lc2 + Iz2 + m3 * (a2 * a2 + lc3 * lc3 + 2.0 * a2 * lc3 * c3) + Iz3
    M[1, 2] = m3 * (lc3 * lc3 + a2 * lc3 * c3) + Iz3
    M[2, 1] = M[1, 2]
    M[2, 2] = m3 * lc3 * lc3 + Iz3
    # dM[k] = dM/dq_k (only theta2 and theta3 appear)
    dM = np.zeros((3, 3, 3))
    dM[1, 0, 0] = (-2.0 * m2 * lc2 * lc2 * c2 * s2 + 2.0 * (Ix2 - Iy2) * s2 * c2
                   + 2.0 * m3 * r3 * (-a2 * s2 - lc3 * s23) + 2.0 * (Ix3 - Iy3) * s23 * c23)
    dM[2, 0, 0] = 2.0 * m3 * r3 * (-lc3 * s23) + 2.0 * (Ix3 - Iy3) * s23 * c23
    hh = m3 * a2 * lc3 * s3
    dM[2, 1, 1] = -2.0 * hh
    dM[2, 1, 2] = -hh
    dM[2, 2, 1] = -hh
    C = np.zeros((3, 3))
    for i in range(3):
        for j in range(3):
            acc = 0.0
            for k in range(3):
                acc += 0.5 * (dM[k, i, j] + dM[j, i, k] - dM[i, j, k]) * qd[k]
            C[i, j] = acc
    g = np.zeros(3)
    g[1] = ((m2 * lc2 + m3 * a2) * c2 + m3 * lc3 * c23) * grav
    g[2] = m3 * lc3 * c23 * grav
    return M, C, g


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
def _tb_ik(px, py, pz, shoulder, elbow, d1, a2, a3, theta1_axis):
    """Closed-form inverse (seed 002 eqs. 19-43, corrected, SI units).

    theta1 = atan2(Py, Px) (eq. 21; shoulder = -1: atan2(-Py, -Px)); a = Px c1 + Py s1
    (eq. 26), b = Pz - d1 (eq. 27); a cos theta2 + b sin theta2 = c with
    c = (a^2 + b^2 + a2^2 - a3^2) / (2 a2) (eqs. 30-32; the paper's 60452 is 2 a2 =
    604.52 mm and eq. 32 drops the a), solved as theta2 = atan2(b, a) - elbow *
    acos(c / sqrt(a^2 + b^2)) instead of the half-angle form (eqs. 33-41, which divides
    by a + c); theta3 = atan2(-s2 a + c2 b, s2 b + c2 a - a2) (eq. 43).
    On the base axis theta1 is arbitrary: ``theta1_axis`` is used.
    Returns (code, theta1, theta2, theta3)."""
    rxy = math.sqrt(px * px + py * py)
    if rxy < NUMERICAL_FLOOR * (a2 + a3):
        t1 = theta1_axis
    elif shoulder > 0:
        t1 = math.atan2(py, px)
    else:
        t1 = math.atan2(-py, -px)
    c1 = math.cos(t1)
    s1 = math.sin(t1)
    a = px * c1 + py * s1
    b = pz - d1
    rho2 = a * a + b * b
    rho = math.sqrt(rho2)
    tol = 1e-12 * (a2 + a3)
    if rho < NUMERICAL_FLOOR or rho > a2 + a3 + tol or rho < abs(a2 - a3) - tol:
        return UNREACHABLE, 0.0, 0.0, 0.0
    c = (rho2 + a2 * a2 - a3 * a3) / (2.0 * a2)
    ratio = min(1.0, max(-1.0, c / rho))
    t2 = math.atan2(b, a) - elbow * math.acos(ratio)
    c2 = math.cos(t2)
    s2 = math.sin(t2)
    t3 = math.atan2(-s2 * a + c2 * b, s2 * b + c2 * a - a2)
    return OK, _wrap(t1), _wrap(t2), _wrap(t3)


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


@njit(cache=True)
def tb_accel_kernel(q, qd, tau, sim_aux):
    """Forward dynamics; sim_aux = [a2, I1, ..., g, friction (3x4), smooth].  (code, q_dd)."""
    qdd = np.zeros(3)
    if not (_finite(q) and _finite(qd) and _finite(tau)):
        return BAD_INPUT, qdd
    M, C, g = _tb_MCg(q, qd, sim_aux[0], sim_aux[1:13])
    f = friction_kernel(qd, sim_aux[13:25].reshape((3, 4)), sim_aux[25])
    r = np.empty(3)
    for i in range(3):
        r[i] = tau[i] - f[i] - g[i] - (C[i, 0] * qd[0] + C[i, 1] * qd[1] + C[i, 2] * qd[2])
    det = M[1, 1] * M[2, 2] - M[1, 2] * M[2, 1]
    if not (M[0, 0] > 0.0 and det > 0.0):
        return SINGULAR, qdd
    qdd[0] = r[0] / M[0, 0]
    qdd[1] = (M[2, 2] * r[1] - M[1, 2] * r[2]) / det
    qdd[2] = (M[1, 1] * r[2] - M[2, 1] * r[1]) / det
    return OK, qdd


class Teachbot(_SerialBase):
    """Teachbot-01 of seed 002 (3-DOF anthropomorphic arm), chi = (x, y, z) in m.

    ``working_mode = (shoulder, elbow)`` selects the inverse-kinematics branch;
    ``singularity_margin`` is the smallest |sin theta3| and reach r / (a2 + a3) that
    counts as away from singularities.  Dynamics use the estimated masses of
    :class:`TeachbotParams`; there is no linear parametrization (no adaptive law).
    """

    name = "teachbot"
    n = 3
    m = 3
    joint_names = ("theta1", "theta2", "theta3")
    passive_names = ()
    pose_names = ("x", "y", "z")
    joint_units = ("rad", "rad", "rad")
    pose_units = ("m", "m", "m")
    effort_units = ("N*m", "N*m", "N*m")
    margin_names = ("sin_theta3", "reach")
    reasons = _REASONS_TB
    all_modes = ((1, 1), (1, -1), (-1, 1), (-1, -1))
    _mode_names = ("shoulder", "elbow")
    state_kernel = staticmethod(tb_state_kernel)
    terms_kernel = staticmethod(tb_terms_kernel)
    pose_kernel = staticmethod(tb_pose_kernel)
    accel_kernel = staticmethod(tb_accel_kernel)
    regressor_kernel = None
    _fill = staticmethod(_tb_fill)

    def __init__(self, params: TeachbotParams | None = None, working_mode=(1, -1),
                 singularity_margin: float = 0.15, home_q=(0.0, math.pi / 4, -math.pi / 2)):
        self.params = params or TeachbotParams()
        self.params.validate()
        self.working_mode = _check_signs(working_mode, 2, "teachbot working_mode (shoulder, elbow)")
        if not (0.0 < float(singularity_margin) < 1.0):
            raise ConfigError(f"teachbot kinematics.singularity_margin: must be in (0, 1), "
                              f"got {singularity_margin!r}")
        self.singularity_margin = float(singularity_margin)
        p = self.params
        self._th = p.dynamic()
        self._fric = p.friction_coeffs()
        self._home = as_vector(home_q, 3, "home_q")
        self._aux = self.kernel_params()

    def _MCg(self, q, qd, th):
        return _tb_MCg(q, qd, self.params.a2, th)

    def kernel_params(self) -> np.ndarray:
        """[shoulder, elbow, d1, a2, a3, I1, m2, lc2, Ixx2, Iyy2, Izz2, m3, lc3, Ixx3, Iyy3, Izz3, g]."""
        p = self.params
        return np.concatenate([np.array(self.working_mode, dtype=float), [p.d1, p.a2, p.a3], p.dynamic()])

    def sim_params(self, smooth: float) -> np.ndarray:
        """[a2, I1, ..., g, friction (3x4), smooth]."""
        return np.concatenate([[self.params.a2], self._th, self._fric.ravel(), [float(smooth)]])

    def _jac(self, q, qd):
        p = self.params
        return _tb_jac(q, qd, p.d1, p.a2, p.a3)

    @classmethod
    def from_config(cls, cfg: dict) -> "Teachbot":
        kin = dict(cfg.get("kinematics") or {})
        known = {"working_mode", "home_q", "singularity_margin", "joint_limits"}
        unknown = set(kin) - known
        if unknown:
            raise ConfigError(f"teachbot kinematics: unknown keys {sorted(unknown)} (expected {sorted(known)})")
        try:
            return cls(TeachbotParams.from_dict(cfg.get("model")),
                       working_mode=kin.get("working_mode", (1, -1)),
                       singularity_margin=_kin_float(kin, "singularity_margin", 0.15, "teachbot"),
                       home_q=kin.get("home_q", (0.0, math.pi / 4, -math.pi / 2)))
        except ModelInputError as exc:
            raise ConfigError(f"teachbot kinematics: {exc}") from None

    def mode_of(self, q) -> tuple[int, int]:
        """(shoulder, elbow) of configuration q."""
        q = as_vector(q, 3, "q")
        p = self.params
        r = p.a2 * math.cos(q[1]) + p.a3 * math.cos(q[1] + q[2])
        return (1 if r >= 0 else -1, 1 if math.sin(q[2]) >= 0 else -1)

    def dh_table(self) -> list[tuple[float, float, float, float]]:
        """Table 1 as (theta offset, d, a, alpha) per joint, SI units."""
        p = self.params
        return [(0.0, p.d1, 0.0, math.pi / 2), (0.0, 0.0, p.a2, 0.0), (0.0, 0.0, p.a3, 0.0)]

    def dh_transforms(self, q) -> list[np.ndarray]:
        """The homogeneous matrices ^{i-1}A_i of eq. 3 (4x4 each), eqs. 4-6."""
        q = as_vector(q, 3, "q")
        out = []
        for qi, (_, d, a, al) in zip(q, self.dh_table()):
            ct, st, ca, sa = math.cos(qi), math.sin(qi), math.cos(al), math.sin(al)
            out.append(np.array([[ct, -ca * st, sa * st, a * ct], [st, ca * ct, -sa * ct, a * st],
                                 [0.0, sa, ca, d], [0.0, 0.0, 0.0, 1.0]]))
        return out

    def forward_kinematics(self, q, mode=None, guess=None) -> KinematicsResult:
        """Direct kinematics, eqs. 9-11 (the position of T = 0A1 1A2 2A3, eq. 13)."""
        q = as_vector(q, 3, "q")
        chi = self._jac(q, np.zeros(3))[0]
        return KinematicsResult(True, "", q=q, chi=chi, rho=q.copy(), mode=self.mode_of(q))

    def inverse_kinematics(self, chi, mode=None, theta1_on_axis: float = 0.0) -> KinematicsResult:
        """Closed-form inverse in working mode ``mode`` = (shoulder, elbow).

        On the base axis (Px = Py = 0) theta1 is arbitrary; ``theta1_on_axis`` is used and
        ``reason`` says so (success stays True, the pose is reachable)."""
        chi = as_vector(chi, 3, "chi")
        s, e = self._mode(mode)
        p = self.params
        code, t1, t2, t3 = _tb_ik(chi[0], chi[1], chi[2], float(s), float(e), p.d1, p.a2, p.a3,
                                  float(theta1_on_axis))
        if code != OK:
            rho = math.sqrt(chi[0] ** 2 + chi[1] ** 2 + (chi[2] - p.d1) ** 2)
            return KinematicsResult(False, f"unreachable: point ({chi[0]:.6g}, {chi[1]:.6g}, {chi[2]:.6g}) m "
                                           f"is {rho:.6g} m from the shoulder (0, 0, {p.d1:.6g}); the arm "
                                           f"reaches [{abs(p.a2 - p.a3):.6g}, {p.a2 + p.a3:.6g}] m",
                                    mode=(s, e))
        note = ""
        if math.hypot(chi[0], chi[1]) < NUMERICAL_FLOOR * (p.a2 + p.a3):
            note = f"on the base axis: theta1 is arbitrary, {theta1_on_axis:.6g} rad used"
        q = np.array([t1, t2, t3])
        return KinematicsResult(True, note, q=q, chi=chi, rho=q.copy(), mode=(s, e))

    def potential_energy(self, q) -> float:
        """U = g [(m2 lc2 + m3 a2) sin theta2 + m3 lc3 sin(theta2 + theta3)] (+ const)."""
        q = as_vector(q, 3, "q")
        p = self.params
        return float(p.gravity * ((p.m2 * p.lc2 + p.m3 * p.a2) * math.sin(q[1])
                                  + p.m3 * p.lc3 * math.sin(q[1] + q[2])))

    def kinetic_energy_links(self, q, qd) -> float:
        """Kinetic energy from each link's CoM velocity and angular velocity in space
        (built from the DH frames, independent of M(q))."""
        q = as_vector(q, 3, "q")
        qd = as_vector(qd, 3, "q_dot")
        p = self.params
        A = self.dh_transforms(q)
        T1 = A[0]
        T2 = T1 @ A[1]
        T3 = T2 @ A[2]
        z0 = np.array([0.0, 0.0, 1.0])
        z1 = T1[:3, 2]
        z2 = T2[:3, 2]
        o1, o2 = T1[:3, 3], T2[:3, 3]
        w1 = qd[0] * z0
        w2 = w1 + qd[1] * z1
        w3 = w2 + qd[2] * z2
        pc2 = o1 + p.lc2 * T2[:3, 0]
        pc3 = o2 + p.lc3 * T3[:3, 0]
        v2 = np.cross(w1, o1) + np.cross(w2, pc2 - o1)        # o1 is on the base axis: v(o1) = 0
        v3 = np.cross(w2, o2 - o1) + np.cross(w3, pc3 - o2)
        I2 = T2[:3, :3] @ np.diag([p.Ixx2, p.Iyy2, p.Izz2]) @ T2[:3, :3].T
        I3 = T3[:3, :3] @ np.diag([p.Ixx3, p.Iyy3, p.Izz3]) @ T3[:3, :3].T
        return float(0.5 * p.I1 * qd[0] ** 2 + 0.5 * p.m2 * v2 @ v2 + 0.5 * w2 @ I2 @ w2
                     + 0.5 * p.m3 * v3 @ v3 + 0.5 * w3 @ I3 @ w3)
