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
