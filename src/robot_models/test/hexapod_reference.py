"""Reference implementations the Hexapod tests compare the model with (tests only).

The thesis's appendix-B route to the analytic Jacobian (point Jacobians J_i, frame
Jacobians J_x, J_y, J_z, eqs. 5.37-5.40 and 5.60-5.63) in plain numpy, and the poses of
every rigid body, built from the geometry independently of every Jacobian (the
dynamics tests differentiate them numerically).  The model itself computes J_A by the
inverse of S's rows (:mod:`robot_models.hexapod.kernels`).
"""
from __future__ import annotations

import math

import numpy as np

from robot_models.base import as_vector


def skew(v) -> np.ndarray:
    """S(v) of eq. 5.35: S(v) w = v x w."""
    return np.array([[0.0, -v[2], v[1]], [v[2], 0.0, -v[0]], [-v[1], v[0], 0.0]])


def point_jacobians(model, rho) -> list[np.ndarray]:
    """J_i = d r_Pi / d rho (3, 9), i = 1..3 (5.39, appendix B.1)."""
    rho = as_vector(rho, 9, "rho")
    _, _, _, _, JP = model._legs(rho)
    out = []
    for i in range(3):
        J = np.zeros((3, 9))
        J[:, [2 * i, 2 * i + 1, 6 + i]] = JP[i]
        out.append(J)
    return out


def frame_jacobians(model, rho) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """J_x, J_y, J_z = d x_F/d rho, d y_F/d rho, d z_F/d rho (5.40, appendix B.1)."""
    rho = as_vector(rho, 9, "rho")
    P, *_ = model._legs(rho)
    J1, J2, J3 = point_jacobians(model, rho)
    LP = model.params.L_P
    Jx = 2.0 / (math.sqrt(3) * LP) * (-J1 + 0.5 * J2 + 0.5 * J3)
    Jy = (J3 - J2) / LP
    Jz = 2.0 / (math.sqrt(3) * LP ** 2) * (skew(P[2] - P[1]) @ J1 + skew(P[0] - P[2]) @ J2
                                            + skew(P[1] - P[0]) @ J3)
    return Jx, Jy, Jz


def geometric_jacobian_rho(model, rho) -> np.ndarray:
    """[J_rF; J_o] (6, 9) with (v; omega) = [J_rF; J_o] rho_dot (5.37-5.38)."""
    rho = as_vector(rho, 9, "rho")
    J1, J2, J3 = point_jacobians(model, rho)
    Jx, Jy, Jz = frame_jacobians(model, rho)
    R = model.rotation(rho)
    JrF = (J1 + J2 + J3) / 3.0 + model.params.H_PQ * Jz
    Jo = 0.5 * (skew(R[:, 0]) @ Jx + skew(R[:, 1]) @ Jy + skew(R[:, 2]) @ Jz)
    return np.vstack([JrF, Jo])


def analytic_jacobian_thesis(model, rho) -> np.ndarray:
    """J_A by the thesis's route: diag(I, T_psi^{-1}) [J_rF; J_o] R (5.60-5.63)."""
    rho = as_vector(rho, 9, "rho")
    lam, mu, _ = model.pose_of(rho)[3:]
    Ti = np.array([[math.cos(lam) * math.tan(mu), math.sin(lam) * math.tan(mu), 1.0],
                   [-math.sin(lam), math.cos(lam), 0.0],
                   [math.cos(lam) / math.cos(mu), math.sin(lam) / math.cos(mu), 0.0]])   # (5.61)
    J = geometric_jacobian_rho(model, rho) @ model.R(rho)
    return np.vstack([J[:3], Ti @ J[3:]])


def body_frames(model, rho) -> list[dict]:
    """The model's own ``Hexapod.body_frames`` (plain numpy from the geometry, independent
    of the Jacobians): kept here under its old name for the tests."""
    return model.body_frames(rho)


def dense_joint_acceleration(model, q, qd, tau, sim_aux):
    """The plant's q_ddot by the dense route the accel kernel took before issue 15: the
    9x9 M and C of the non-minimal model, then ``Mr = R^T M R`` and ``R^T (M R_dot q_dot
    + C rho_dot + g)`` as matrix products, one 6x6 solve (sim_aux's warm start kept)."""
    from robot_models.friction import friction_kernel
    from robot_models.hexapod import kinematics as hk
    from robot_models.hexapod.dynamics import _dynamics
    from robot_models.hexapod.parameters import I_FRIC, I_GUESS, I_SMOOTH

    q = np.asarray(q, dtype=float)
    qd = np.asarray(qd, dtype=float)
    phi = np.empty(3)
    code, _, _ = hk._dk_solve(q, sim_aux, sim_aux[I_GUESS:I_GUESS + 3].copy(), phi)
    assert code == hk.OK, code
    P, N, T, sc, JP = hk._leg_buffers()
    hk._legs(q, phi, sim_aux, P, N, T, sc, JP)
    D = np.empty((3, 9))
    hk._constraint_jacobian(P, JP, D)
    Di = np.linalg.inv(D[:, 6:])
    JR = -Di @ D[:, :6]
    rhod = np.concatenate([qd, JR @ qd])
    Pd, JPd, rs = np.empty((3, 3)), np.empty((3, 3, 3)), np.empty((3, 4))
    hk._leg_rates(rhod, N, T, sc, JP, Pd, JPd, rs)
    aP = np.array([JPd[i] @ rhod[[2 * i, 2 * i + 1, 6 + i]] for i in range(3)])
    Ddr = np.array([2.0 * (Pd[(c + 1) % 3] - Pd[c]) @ (Pd[(c + 1) % 3] - Pd[c])
                    + 2.0 * (P[(c + 1) % 3] - P[c]) @ (aP[(c + 1) % 3] - aP[c]) for c in range(3)])
    M, C, g = _dynamics(rhod, P, N, T, sc, JP, Pd, JPd, rs, sim_aux)
    R = np.vstack([np.eye(6), JR])
    Rdq = np.concatenate([np.zeros(6), -Di @ Ddr])
    f = friction_kernel(qd, sim_aux[I_FRIC:I_FRIC + 24].reshape((6, 4)).copy(), sim_aux[I_SMOOTH])
    return np.linalg.solve(R.T @ M @ R, tau - f - R.T @ (M @ Rdq + C @ rhod + g))
