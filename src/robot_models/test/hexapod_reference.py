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
from robot_models.hexapod.kinematics import _XR, _YR, _platform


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
    """Every rigid body at configuration rho: name, mass, CoM (3,), rotation (3, 3)
    and inertia about the CoM in body axes (3, 3).  Plain numpy from the geometry,
    independent of the Jacobians (the tests differentiate it numerically)."""
    rho = as_vector(rho, 9, "rho")
    p = model.params
    P, N, T, sc, _ = model._legs(rho)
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
