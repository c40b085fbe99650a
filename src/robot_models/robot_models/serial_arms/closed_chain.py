"""The closed phase of the 2-DOF arm (Campos-Caldera et al. 2017, eqs. 31-38, corrected):
the tool holds an object against a surface; :class:`ClosedChain`."""
from __future__ import annotations

import math
from typing import TYPE_CHECKING

import numpy as np

from .._jit import njit
from ..base import KinematicsResult, ModelInputError, as_vector
from ..integrators import rk4_system
from ..projection import project, solve_small
from .common import NUMERICAL_FLOOR, OK, SINGULAR

if TYPE_CHECKING:
    from .serial2r import Serial2R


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


#: RK4 of (q', u) with q'_dot = R(q') u, u_dot from :func:`_cc_accel`
_cc_rk4 = rk4_system(_cc_accel)


class ClosedChain:
    """Closed phase of the 2-DOF arm of Campos-Caldera et al. (2017): the tool holds an object against a surface.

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
