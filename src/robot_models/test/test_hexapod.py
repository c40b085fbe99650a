"""Tests of the Hexapod model (thesis chapter 5, appendix B): kinematics round trips,
every Jacobian against finite differences and against the thesis's printed formulas,
the structure of the dynamic model, energy conservation of the plant, exact-model
computed torque, and clear failures on bad input."""
from __future__ import annotations

import importlib.util
import itertools
import math
from pathlib import Path

import numpy as np
import pytest

from robot_models.base import BAD_INPUT, ModelInputError
from robot_models.control import ComputedTorque, Reference, make_controller
from robot_models.base import ConfigError
from robot_models.description import load_description
from robot_models.hexapod import Hexapod, HexapodParams
from robot_models.hexapod import kinematics as hk
from robot_models.hexapod.kernels import _fill
from robot_models.hexapod.parameters import I_GUESS
from robot_models.simulation import Plant, run_closed_loop
from robot_models.trajectories import TrajectoryError, make_trajectory

# the test-only reference implementations (pytest imports test modules by path)
_spec = importlib.util.spec_from_file_location("hexapod_reference", Path(__file__).with_name("hexapod_reference.py"))
ref = importlib.util.module_from_spec(_spec)
_spec.loader.exec_module(ref)

SQ3 = math.sqrt(3.0)


@pytest.fixture(scope="module")
def desc():
    return load_description("hexapod")


@pytest.fixture(scope="module")
def model(desc):
    return desc.model


@pytest.fixture(scope="module")
def free(model):
    """The same robot without friction (the exact-model experiments)."""
    return model.without_friction()


@pytest.fixture(scope="module")
def z0(model):
    return float(model.forward_kinematics(model.home()).chi[2])


def workspace_grid(z0):
    """Poses spanning the thesis workspace and beyond (216 poses)."""
    out = []
    for x, y, dz, lam, mu, nu in itertools.product((-0.05, 0.0, 0.04), (-0.04, 0.0, 0.05),
                                                   (-0.12, -0.06, -0.01), (-0.2, 0.15), (-0.12, 0.1),
                                                   (-0.1, 0.12)):
        out.append(np.array([x, y, z0 + dz, lam, mu, nu]))
    return out


def sample_poses(z0, k=6, seed=1):
    rng = np.random.default_rng(seed)
    lo = np.array([-0.04, -0.04, z0 - 0.09, -0.2, -0.12, -0.12])
    hi = np.array([0.04, 0.04, z0 + 0.005, 0.2, 0.12, 0.12])
    return [lo + (hi - lo) * rng.random(6) for _ in range(k)]


def rot_angle_error(R1, R2):
    c = (np.trace(R1.T @ R2) - 1.0) / 2.0
    return math.acos(max(-1.0, min(1.0, c)))


def rot_zyx(lam, mu, nu):
    cz, sz, cy, sy, cx, sx = (math.cos(lam), math.sin(lam), math.cos(mu), math.sin(mu), math.cos(nu),
                              math.sin(nu))
    Rz = np.array([[cz, -sz, 0], [sz, cz, 0], [0, 0, 1]])
    Ry = np.array([[cy, 0, sy], [0, 1, 0], [-sy, 0, cy]])
    Rx = np.array([[1, 0, 0], [0, cx, -sx], [0, sx, cx]])
    return Rz @ Ry @ Rx


# ------------------------------------------------------------------ home pose
def test_home_pose_is_the_thesis_figure(model):
    fk = model.forward_kinematics([0.1765] * 6)
    assert fk.success
    L, H = model.params.L, model.params.H_PQ
    z_expected = math.sqrt(L ** 2 - 0.1765 ** 2) + H            # eq. 5.20 with phi = 90 deg
    assert z_expected == pytest.approx(0.425263, abs=1e-6)
    np.testing.assert_allclose(fk.chi, [0, 0, z_expected, 0, 0, 0], atol=1e-12)
    np.testing.assert_allclose(fk.rho[6:], np.full(3, math.pi / 2), atol=1e-12)
    assert abs(fk.chi[2] - 0.424) < 1.5e-3                       # the thesis rounds it (5.85)
    # P_i sits above the mid-point B_i of its side, and the P-triangle has side L_B / 2
    P = model.platform_points(fk.chi)
    rin = model.params.L_B / (2 * SQ3)
    for i, beta in enumerate(np.radians([270, 30, 150])):
        B = -rin * np.array([-math.sin(beta), math.cos(beta), 0.0])
        np.testing.assert_allclose(P[i, :2], B[:2], atol=1e-12)
    for i in range(3):
        assert np.linalg.norm(P[(i + 1) % 3] - P[i]) == pytest.approx(model.params.L_B / 2, abs=1e-12)


def test_base_frame_conventions(model):
    """X0 towards T2, Y0 parallel to T1-T3, X_Ti along T_k -> T_i (section 5.1)."""
    R0 = model.params.L_B / SQ3
    T = {i + 1: R0 * np.array([math.cos(a), math.sin(a), 0]) for i, a in enumerate(np.radians([240, 0, 120]))}
    assert T[2][1] == pytest.approx(0) and T[2][0] > 0
    assert abs(T[1][0] - T[3][0]) < 1e-12
    for (i, k) in ((1, 3), (2, 1), (3, 2)):
        d = (T[i] - T[k]) / np.linalg.norm(T[i] - T[k])
        np.testing.assert_allclose(hk._XR[i - 1], d, atol=1e-12)
        np.testing.assert_allclose(-model.params.L_B / (2 * SQ3) * hk._YR[i - 1], (T[i] + T[k]) / 2, atol=1e-12)


# --------------------------------------------------------------- round trips
def test_ik_then_fk_round_trip_over_the_workspace(model, z0):
    """Over a grid wider than the rail travel (so the model without rail limits)."""
    limited = model
    model = Hexapod(model.params)
    worst_p = worst_o = 0.0
    n_ok = n_limited = 0
    for chi in workspace_grid(z0):
        lim = limited.inverse_kinematics(chi)
        assert lim.success or "rail travel" in lim.reason
        n_limited += lim.success
        ik = model.inverse_kinematics(chi)
        assert ik.success, ik.reason
        assert np.all(np.isfinite(ik.q))
        fk = model.forward_kinematics(ik.q)
        assert fk.success, fk.reason
        assert fk.residual < 1e-12
        worst_p = max(worst_p, np.max(np.abs(fk.chi[:3] - chi[:3])))
        worst_o = max(worst_o, rot_angle_error(rot_zyx(*fk.chi[3:]), rot_zyx(*chi[3:])),
                      np.max(np.abs(model.pose_error(fk.chi, chi)[3:])))
        np.testing.assert_allclose(fk.rho[6:], ik.rho[6:], atol=1e-9)
        n_ok += 1
    assert n_ok == 216 and n_limited > 150
    assert worst_p < 1e-11 and worst_o < 1e-11


def test_fk_then_ik_round_trip(model):
    rng = np.random.default_rng(3)
    for _ in range(40):
        q = model.home() + rng.uniform(-0.06, 0.06, 6)
        fk = model.forward_kinematics(q)
        assert fk.success, fk.reason
        ik = model.inverse_kinematics(fk.chi)
        assert ik.success, ik.reason
        np.testing.assert_allclose(ik.q, q, atol=1e-11)
        np.testing.assert_allclose(ik.rho[6:], fk.rho[6:], atol=1e-10)
        # the rotation of the platform (5.15-5.17) is orthonormal and matches ZYX
        R = model.rotation(fk.rho)
        np.testing.assert_allclose(R.T @ R, np.eye(3), atol=1e-12)
        np.testing.assert_allclose(R, rot_zyx(*fk.chi[3:]), atol=1e-12)


def test_direct_kinematics_warm_start_and_branch(model, z0):
    chi = np.array([0.02, -0.01, z0 - 0.04, 0.05, 0.03, -0.02])
    q = model.inverse_kinematics(chi).q
    cold = model.forward_kinematics(q)
    warm = model.forward_kinematics(q + 1e-5, guess=cold.rho[6:])
    assert warm.success and warm.iterations <= 3
    assert cold.iterations > warm.iterations
    # a guess on another branch (phi beyond pi) is distrusted: the physical branch comes back
    odd = model.forward_kinematics(q, guess=cold.rho[6:] + np.array([2.5, -2.0, 2.2]))
    assert odd.success
    np.testing.assert_allclose(odd.chi, chi, atol=1e-11)
    assert np.all((odd.rho[6:] > 0) & (odd.rho[6:] < np.pi))
    # the kernel keeps its own warm start between samples
    model.reset_warm_start()
    st = model.state_from_joints(q, np.zeros(6))
    assert st.ok
    np.testing.assert_allclose(model._aux[I_GUESS:I_GUESS + 3], st.rho[6:], atol=0)


# ------------------------------------------------------------- constraints
def thesis_constraint(model, rho):
    """gamma of eqs. 5.22-5.27 as printed (a_i .. e_i)."""
    LB, L, LP = model.params.L_B, model.params.L, model.params.L_P
    q, phi = rho[:6], rho[6:]
    u = [(q[2 * i + 1] - q[2 * i]) / 2 for i in range(3)]                        # (5.10)
    h = [math.sqrt(4 * L ** 2 - (q[2 * i + 1] + q[2 * i]) ** 2) / 2 for i in range(3)]  # (5.11)
    out = []
    for i in range(3):
        j = (i + 1) % 3
        a = -SQ3 * h[i] * (u[j] + 0.5 * LB)                                    # (5.23)
        b = SQ3 * h[j] * (u[i] - 0.5 * LB)                                     # (5.24)
        c = h[i] * h[j]                                                        # (5.25)
        d = -2 * h[i] * h[j]                                                   # (5.26)
        e = (0.25 * LB ** 2 + 0.5 * LB * (u[j] - u[i]) + u[i] * u[j] + u[i] ** 2 + h[i] ** 2
             + u[j] ** 2 + h[j] ** 2 - LP ** 2)                                # (5.27)
        pi, pj = phi[i], phi[j]
        out.append(a * math.cos(pi) + b * math.cos(pj) + c * math.cos(pi) * math.cos(pj)
                   + d * math.sin(pi) * math.sin(pj) + e)                      # (5.22)
    return np.array(out)


def test_thesis_constraint_coefficients_match_the_derivation(model):
    """(5.22)-(5.27) equal |r_Pj - r_Pi|^2 - L_P^2 for any rho (an identity in rho)."""
    rng = np.random.default_rng(5)
    for _ in range(30):
        rho = np.concatenate([rng.uniform(0.05, 0.35, 6), rng.uniform(0.3, 2.8, 3)])
        np.testing.assert_allclose(thesis_constraint(model, rho), model.constraint(rho), atol=1e-14)


def test_constraints_vanish_on_the_mechanism(model, z0):
    for chi in sample_poses(z0, 10):
        rho = model.inverse_kinematics(chi).rho
        assert np.max(np.abs(model.constraint(rho))) < 1e-14


def fd(f, x, eps=1e-6):
    x = np.asarray(x, dtype=float)
    cols = []
    for k in range(x.size):
        d = np.zeros_like(x)
        d[k] = eps
        cols.append((np.asarray(f(x + d)) - np.asarray(f(x - d))) / (2 * eps))
    return np.stack(cols, axis=-1)


def test_constraint_jacobian_D_against_finite_differences(model, z0):
    rng = np.random.default_rng(7)
    for _ in range(8):
        rho = np.concatenate([rng.uniform(0.08, 0.3, 6), rng.uniform(0.8, 2.3, 3)])   # off the mechanism too
        D = model.constraint_jacobian(rho)
        np.testing.assert_allclose(D, fd(model.constraint, rho), rtol=0, atol=1e-9 * np.abs(D).max())


def test_thesis_appendix_B2_against_finite_differences(model, z0):
    """The printed Gamma (d gamma/d q) and Phi ((d gamma/d phi)^{-1}) of B.2, entry by entry."""
    LB, L = model.params.L_B, model.params.L
    for chi in sample_poses(z0, 4, seed=11):
        rho = model.inverse_kinematics(chi).rho
        q, ph = rho[:6], rho[6:]
        u1, u2, u3 = [(q[2 * i + 1] - q[2 * i]) / 2 for i in range(3)]
        h1, h2, h3 = [math.sqrt(4 * L ** 2 - (q[2 * i + 1] + q[2 * i]) ** 2) / 2 for i in range(3)]
        n1, n2, n3 = -(q[0] + q[1]) / (4 * h1), -(q[2] + q[3]) / (4 * h2), -(q[4] + q[5]) / (4 * h3)
        c1, c2, c3 = np.cos(ph)
        s1, s2, s3 = np.sin(ph)
        r3 = SQ3
        G = np.zeros((3, 6))
        G[0, 0] = -r3 * n1 * (u2 + .5 * LB) * c1 - .5 * r3 * h2 * c2 + n1 * h2 * c1 * c2 - 2 * n1 * h2 * s1 * s2 + (.25 * LB - .5 * u2 - u1 + 2 * h1 * n1)
        G[0, 1] = -r3 * n1 * (u2 + .5 * LB) * c1 + .5 * r3 * h2 * c2 + n1 * h2 * c1 * c2 - 2 * n1 * h2 * s1 * s2 + (-.25 * LB + .5 * u2 + u1 + 2 * h1 * n1)
        G[0, 2] = .5 * r3 * h1 * c1 + r3 * n2 * (u1 - .5 * LB) * c2 + n2 * h1 * c2 * c1 - 2 * n2 * h1 * s2 * s1 + (-.25 * LB - .5 * u1 - u2 + 2 * h2 * n2)
        G[0, 3] = -.5 * r3 * h1 * c1 + r3 * n2 * (u1 - .5 * LB) * c2 + n2 * h1 * c2 * c1 - 2 * n2 * h1 * s2 * s1 + (.25 * LB + .5 * u1 + u2 + 2 * h2 * n2)
        G[1, 2] = -r3 * n2 * (u3 + .5 * LB) * c2 - .5 * r3 * h3 * c3 + n2 * h3 * c2 * c3 - 2 * n2 * h3 * s2 * s3 + (.25 * LB - .5 * u3 - u2 + 2 * h2 * n2)
        G[1, 3] = -r3 * n2 * (u3 + .5 * LB) * c2 + .5 * r3 * h3 * c3 + n2 * h3 * c2 * c3 - 2 * n2 * h3 * s2 * s3 + (-.25 * LB + .5 * u3 + u2 + 2 * h2 * n2)
        G[1, 4] = .5 * r3 * h2 * c2 + r3 * n3 * (u2 - .5 * LB) * c3 + n3 * h2 * c3 * c2 - 2 * n3 * h2 * s3 * s2 + (-.25 * LB - .5 * u2 - u3 + 2 * h3 * n3)
        G[1, 5] = -.5 * r3 * h2 * c2 + r3 * n3 * (u2 - .5 * LB) * c3 + n3 * h2 * c3 * c2 - 2 * n3 * h2 * s3 * s2 + (.25 * LB + .5 * u2 + u3 + 2 * h3 * n3)
        G[2, 0] = .5 * r3 * h3 * c3 + r3 * n1 * (u3 - .5 * LB) * c1 + n1 * h3 * c1 * c3 - 2 * n1 * h3 * s1 * s3 + (-.25 * LB - .5 * u3 - u1 + 2 * h1 * n1)
        G[2, 1] = -.5 * r3 * h3 * c3 + r3 * n1 * (u3 - .5 * LB) * c1 + n1 * h3 * c1 * c3 - 2 * n1 * h3 * s1 * s3 + (.25 * LB + .5 * u3 + u1 + 2 * h1 * n1)
        G[2, 4] = -r3 * n3 * (u1 + .5 * LB) * c3 - .5 * r3 * h1 * c1 + n3 * h1 * c3 * c1 - 2 * n3 * h1 * s3 * s1 + (.25 * LB - .5 * u1 - u3 + 2 * h3 * n3)
        G[2, 5] = -r3 * n3 * (u1 + .5 * LB) * c3 + .5 * r3 * h1 * c1 + n3 * h1 * c3 * c1 - 2 * n3 * h1 * s3 * s1 + (-.25 * LB + .5 * u1 + u3 + 2 * h3 * n3)
        Dq = fd(lambda qq: thesis_constraint(model, np.concatenate([qq, ph])), q)
        np.testing.assert_allclose(G, Dq, atol=1e-8)
        np.testing.assert_allclose(G, model.constraint_jacobian(rho)[:, :6], atol=1e-12)
        # Phi: coefficient functions a_i, b_i, c_i, d_i, then the printed adjugate
        a = [-r3 * h1 * (u2 + .5 * LB), -r3 * h2 * (u3 + .5 * LB), -r3 * h3 * (u1 + .5 * LB)]
        b = [r3 * h2 * (u1 - .5 * LB), r3 * h3 * (u2 - .5 * LB), r3 * h1 * (u3 - .5 * LB)]
        cc = [h1 * h2, h2 * h3, h3 * h1]
        d = [-2 * x for x in cc]
        A1 = -a[0] * s1 - cc[0] * s1 * c2 + d[0] * c1 * s2
        B1 = -b[0] * s2 - cc[0] * c1 * s2 + d[0] * s1 * c2
        A2 = -a[1] * s2 - cc[1] * s2 * c3 + d[1] * c2 * s3
        B2 = -b[1] * s3 - cc[1] * c2 * s3 + d[1] * s2 * c3
        A3 = -a[2] * s3 - cc[2] * s3 * c1 + d[2] * c3 * s1
        B3 = -b[2] * s1 - cc[2] * c3 * s1 + d[2] * s3 * c1
        Phi = np.array([[A2 * A3, -B1 * A3, B1 * B2],
                        [B2 * B3, A1 * A3, -A1 * B2],
                        [-A2 * B3, B3 * B1, A1 * A2]]) / (A1 * A2 * A3 + B3 * B1 * B2)
        Dphi = fd(lambda pp: thesis_constraint(model, np.concatenate([q, pp])), ph)
        np.testing.assert_allclose(Phi @ Dphi, np.eye(3), atol=1e-7)
        np.testing.assert_allclose(Phi @ model.constraint_jacobian(rho)[:, 6:], np.eye(3), atol=1e-12)


# ------------------------------------------------------------------ Jacobians
def test_analytic_jacobian_against_fd_of_direct_kinematics_and_the_thesis_route(model, z0):
    for chi in sample_poses(z0, 6, seed=2):
        ik = model.inverse_kinematics(chi)
        JA = model.analytic_jacobian(ik.rho)
        guess = ik.rho[6:]
        Jfd = fd(lambda q: model.forward_kinematics(q, guess=guess).chi, ik.q)
        np.testing.assert_allclose(JA, Jfd, atol=2e-9 * np.abs(JA).max())
        # eqs. 5.60-5.63 with the appendix-B.1 Jacobians J_i, J_x, J_y, J_z and R (5.44)
        np.testing.assert_allclose(ref.analytic_jacobian_thesis(model, ik.rho), JA, atol=1e-12 * np.abs(JA).max())


def test_point_and_frame_jacobians_against_fd(model, z0):
    rho = model.inverse_kinematics(sample_poses(z0, 1, seed=4)[0]).rho
    P = lambda r: model._legs(r)[0]
    for i, J in enumerate(ref.point_jacobians(model, rho)):
        np.testing.assert_allclose(J, fd(lambda r: P(r)[i], rho), atol=1e-9)
    Jx, Jy, Jz = ref.frame_jacobians(model, rho)
    for k, J in enumerate((Jx, Jy, Jz)):
        np.testing.assert_allclose(J, fd(lambda r: model.rotation(r)[:, k], rho), atol=1e-8)


def test_geometric_jacobian_gives_the_twist(model, z0):
    """[J_rF; J_o] R q_dot is (v, omega) of the platform, omega from R_dot R^T."""
    chi = sample_poses(z0, 1, seed=6)[0]
    ik = model.inverse_kinematics(chi)
    qd = np.array([0.01, -0.02, 0.015, 0.005, -0.01, 0.02])
    J = ref.geometric_jacobian_rho(model, ik.rho) @ model.R(ik.rho)
    tw = J @ qd
    h = 1e-6
    fp = model.forward_kinematics(ik.q + h * qd, guess=ik.rho[6:])
    fm = model.forward_kinematics(ik.q - h * qd, guess=ik.rho[6:])
    np.testing.assert_allclose(tw[:3], (fp.chi[:3] - fm.chi[:3]) / (2 * h), atol=1e-9)
    W = (model.rotation(fp.rho) - model.rotation(fm.rho)) / (2 * h) @ model.rotation(ik.rho).T
    np.testing.assert_allclose(tw[3:], [W[2, 1], W[0, 2], W[1, 0]], atol=1e-8)


def test_representation_jacobian_T_psi(model):
    """omega = T_psi psi_dot (5.58) and the printed inverse (5.61)."""
    psi = np.array([0.3, -0.4, 0.7])
    psid = np.array([0.2, -0.5, 0.3])
    h = 1e-6
    W = (rot_zyx(*(psi + h * psid)) - rot_zyx(*(psi - h * psid))) / (2 * h) @ rot_zyx(*psi).T
    lam, mu = psi[0], psi[1]
    T = np.array([[0, -math.sin(lam), math.cos(lam) * math.cos(mu)],
                  [0, math.cos(lam), math.sin(lam) * math.cos(mu)], [1, 0, -math.sin(mu)]])
    np.testing.assert_allclose([W[2, 1], W[0, 2], W[1, 0]], T @ psid, atol=1e-9)
    Ti = np.array([[math.cos(lam) * math.tan(mu), math.sin(lam) * math.tan(mu), 1],
                   [-math.sin(lam), math.cos(lam), 0],
                   [math.cos(lam) / math.cos(mu), math.sin(lam) / math.cos(mu), 0]])
    np.testing.assert_allclose(Ti @ T, np.eye(3), atol=1e-14)
    np.testing.assert_allclose(hk._rot_zyx(*psi), rot_zyx(*psi), atol=1e-15)


def test_S_against_fd_of_inverse_kinematics_and_null_space(model, z0):
    for chi in sample_poses(z0, 6, seed=8):
        ik = model.inverse_kinematics(chi)
        S = model.S(ik.rho)
        Sfd = fd(lambda c: model.inverse_kinematics(c).rho, chi)
        np.testing.assert_allclose(S, Sfd, atol=1e-9 * np.abs(S).max())
        D = model.constraint_jacobian(ik.rho)
        R = model.R(ik.rho)
        JA = model.analytic_jacobian(ik.rho)
        assert np.abs(D @ S).max() < 1e-13 * np.abs(D).max() * np.abs(S).max() * 10
        assert np.abs(D @ R).max() < 1e-13 * np.abs(D).max() * np.abs(R).max() * 10
        np.testing.assert_allclose(R, S @ JA, atol=1e-12 * np.abs(R).max())          # S = R J_A^{-1}
        np.testing.assert_allclose(S[:6] @ JA, np.eye(6), atol=1e-12)


def test_R_against_fd_of_direct_kinematics(model, z0):
    chi = sample_poses(z0, 1, seed=9)[0]
    ik = model.inverse_kinematics(chi)
    R = model.R(ik.rho)
    Rfd = fd(lambda q: model.forward_kinematics(q, guess=ik.rho[6:]).rho, ik.q)
    np.testing.assert_allclose(R, Rfd, atol=1e-8)


def test_S_dot_against_fd_along_a_motion(model, z0):
    rng = np.random.default_rng(10)
    for chi in sample_poses(z0, 4, seed=12):
        chid = rng.uniform(-1, 1, 6) * np.array([0.05, 0.05, 0.05, 0.3, 0.3, 0.3])
        rho = model.inverse_kinematics(chi).rho
        Sd = model.S_dot(rho, chid)
        h = 1e-5
        Sp = model.S(model.inverse_kinematics(chi + h * chid).rho)
        Sm = model.S(model.inverse_kinematics(chi - h * chid).rho)
        np.testing.assert_allclose(Sd, (Sp - Sm) / (2 * h), atol=1e-8 * np.abs(Sd).max())
        # the state from joints gives the same S_dot (velocity through J_A)
        st = model.state_at(rho, model.S(rho)[:6] @ chid, vel_is_joint=True)
        np.testing.assert_allclose(st.chi_dot, chid, atol=1e-13)
        np.testing.assert_allclose(st.S_dot, Sd, atol=1e-12 * np.abs(Sd).max())


# ------------------------------------------------------------------ dynamics
def test_Ms_symmetric_positive_definite_and_projection(model, z0):
    for chi in sample_poses(z0, 6, seed=13):
        chid = np.array([0.02, -0.01, 0.03, 0.1, -0.2, 0.15])
        st = model.state_from_pose(chi, chid)
        assert st.ok, st.reason
        M = model.M(st.rho)
        np.testing.assert_allclose(M, M.T, atol=1e-14 * np.abs(M).max())
        np.testing.assert_allclose(st.Ms, st.S.T @ M @ st.S, atol=1e-12 * np.abs(st.Ms).max())
        np.testing.assert_allclose(st.Ms, st.Ms.T, atol=1e-12 * np.abs(st.Ms).max())
        assert np.linalg.eigvalsh(st.Ms).min() > 0
        C = model.C(st.rho, st.rho_dot)
        np.testing.assert_allclose(st.Cs, st.S.T @ (M @ st.S_dot + C @ st.S), atol=1e-12 * np.abs(st.Cs).max())
        np.testing.assert_allclose(st.gs, st.S.T @ model.g(st.rho), atol=1e-12 * np.abs(st.gs).max())


@pytest.mark.parametrize("rotor", [True, False])
def test_Ms_dot_minus_2Cs_is_skew_symmetric(model, z0, rotor):
    model = model if rotor else no_rotor(model)
    rng = np.random.default_rng(14)
    for chi in sample_poses(z0, 4, seed=15):
        chid = rng.uniform(-1, 1, 6) * np.array([0.05, 0.05, 0.05, 0.4, 0.4, 0.4])
        h = 1e-5
        Msp = model.state_from_pose(chi + h * chid, chid).Ms
        Msm = model.state_from_pose(chi - h * chid, chid).Ms
        st = model.state_from_pose(chi, chid)
        N = (Msp - Msm) / (2 * h) - 2 * st.Cs
        assert np.abs(N + N.T).max() < 1e-7 * np.abs(N).max()
        # the same holds for the non-minimal M, C along the motion
        rp = model.inverse_kinematics(chi + h * chid).rho
        rm = model.inverse_kinematics(chi - h * chid).rho
        Nn = (model.M(rp) - model.M(rm)) / (2 * h) - 2 * model.C(st.rho, st.rho_dot)
        assert np.abs(Nn + Nn.T).max() < 1e-7 * np.abs(Nn).max()


def no_rotor(model):
    """The robot without the (dominant, diagonal) reflected rotor inertia: the coupled
    platform and leg terms then carry the whole model."""
    return Hexapod(HexapodParams(**{**model.params.as_dict(), "rotor_inertia": 0.0}))


def test_Cs_is_the_coriolis_vector_of_the_reduced_lagrangian(model, z0):
    """Cs chi_dot = Ms_dot chi_dot - 1/2 grad_chi (chi_dot^T Ms chi_dot), with Ms(chi)
    differentiated numerically through the inverse kinematics: checks C, not only M."""
    for mod in (model, no_rotor(model)):
        for chi in sample_poses(z0, 3, seed=21):
            chid = np.array([0.03, -0.02, 0.04, 0.3, -0.2, 0.1])
            st = mod.state_from_pose(chi, chid)
            Ms = lambda c: mod.state_from_pose(c, np.zeros(6)).Ms
            h = 1e-5
            Msd = (Ms(chi + h * chid) - Ms(chi - h * chid)) / (2 * h)
            cor = Msd @ chid - 0.5 * fd(lambda c: chid @ Ms(c) @ chid, chi)
            np.testing.assert_allclose(st.Cs @ chid, cor, atol=1e-8 * np.abs(cor).max())


def body_kinetic_energy(model, chi, chid, h=1e-6):
    """Sum over bodies of 1/2 m |v|^2 + 1/2 w^T I w, v and w by differencing the body
    poses of model.body_frames along the motion (independent of every Jacobian)."""
    bp = ref.body_frames(model, model.inverse_kinematics(chi + h * chid).rho)
    bm = ref.body_frames(model, model.inverse_kinematics(chi - h * chid).rho)
    b0 = ref.body_frames(model, model.inverse_kinematics(chi).rho)
    ke = 0.0
    for p, m_, c in zip(bp, bm, b0):
        v = (p["com"] - m_["com"]) / (2 * h)
        W = (p["R"] - m_["R"]) / (2 * h) @ c["R"].T
        w_body = c["R"].T @ np.array([W[2, 1], W[0, 2], W[1, 0]])
        ke += 0.5 * c["mass"] * v @ v + 0.5 * w_body @ c["I"] @ w_body
    return ke


@pytest.mark.parametrize("rotor", [True, False])
def test_kinetic_energy_body_by_body_matches_the_model(model, z0, rotor):
    model = model if rotor else no_rotor(model)
    rng = np.random.default_rng(16)
    for chi in sample_poses(z0, 4, seed=17):
        chid = rng.uniform(-1, 1, 6) * np.array([0.05, 0.05, 0.05, 0.4, 0.4, 0.4])
        st = model.state_from_pose(chi, chid)
        ke_model = 0.5 * st.rho_dot @ model.M(st.rho) @ st.rho_dot
        assert ke_model == pytest.approx(0.5 * chid @ st.Ms @ chid, rel=1e-12)
        assert body_kinetic_energy(model, chi, chid) == pytest.approx(ke_model, rel=1e-7)


def test_gravity_is_the_gradient_of_the_potential(model, z0):
    for chi in sample_poses(z0, 3, seed=18):
        st = model.state_from_pose(chi, np.zeros(6))
        V = lambda c: model.potential_energy_rho(model.inverse_kinematics(c).rho)
        np.testing.assert_allclose(st.gs, fd(V, chi), atol=1e-7 * np.abs(st.gs).max())
        # and body by body: V = sum m g z_com
        vb = sum(b["mass"] * b["com"][2] for b in ref.body_frames(model, st.rho)) * model.params.gravity
        assert model.potential_energy(st.q) == pytest.approx(vb, rel=1e-12)


def test_plant_agrees_with_the_pose_space_model(model, z0):
    """Joint-space forward dynamics (R route, 5.44) vs Ms chi_dd + Cs chi_d + gs = J_A^{-T}(tau - f)."""
    rng = np.random.default_rng(19)
    for chi in sample_poses(z0, 4, seed=20):
        chid = rng.uniform(-1, 1, 6) * np.array([0.05, 0.05, 0.05, 0.4, 0.4, 0.4])
        st = model.state_from_pose(chi, chid)
        tau = rng.uniform(-50, 50, 6)
        qdd = model.joint_acceleration(st.q, st.qd, tau, smooth=0.0)
        chidd = st.J_A @ (qdd - st.S_dot[:6] @ st.chi_dot)        # d/dt(J_A) = -J_A S6_dot J_A
        lhs = st.Ms @ chidd + st.Cs @ st.chi_dot + st.gs
        rhs = st.J_A_inv.T @ (tau - model.friction(st.qd))
        np.testing.assert_allclose(lhs, rhs, atol=1e-10 * np.abs(rhs).max())
        Mr, Cr, gr = model.joint_space_terms(st.q, st.qd)
        np.testing.assert_allclose(Mr @ qdd + Cr @ st.qd + gr + model.friction(st.qd), tau, atol=1e-9)


def test_block_plant_matches_the_dense_formulation(model, z0):
    """The accel kernel sums R^T M R and R^T (M R_dot q_dot + C rho_dot + g) body by body
    (issue 15); the dense 9x9 route of before gives the same q_ddot to 1e-12 (relative),
    with and without friction, over random states in the workspace."""
    rng = np.random.default_rng(151)
    for smooth in (0.0, 0.001):
        aux = model.sim_params(smooth)
        for chi in sample_poses(z0, 12, seed=152):
            chid = rng.uniform(-1, 1, 6) * np.array([0.1, 0.1, 0.1, 0.8, 0.8, 0.8])
            st = model.state_from_pose(chi, chid)
            tau = rng.uniform(-80, 80, 6)
            aux[I_GUESS:I_GUESS + 3] = st.rho[6:]
            want = ref.dense_joint_acceleration(model, st.q, st.qd, tau, aux)
            code, qdd = model.accel_kernel(st.q, st.qd, tau, aux)
            assert code == 0
            np.testing.assert_allclose(qdd, want, rtol=0, atol=1e-12 * np.abs(want).max())


def test_block_plant_trajectory_matches_the_dense_formulation(model, z0):
    """0.2 s of RK4 (tau = gravity hold + a push) through the kernel and through the dense
    route stay within 1e-12 of each other (relative to the motion)."""
    aux = model.sim_params(0.001)
    aux_d = aux.copy()
    q = model.home()
    qd = np.zeros(6)
    tau = model.joint_space_terms(q, qd)[2] + np.array([5.0, -3.0, 2.0, 4.0, -6.0, 1.0])
    qr, vr = q.copy(), qd.copy()
    acc_k = lambda x, v: model.accel_kernel(x, v, tau, aux)[1]
    acc_d = lambda x, v: ref.dense_joint_acceleration(model, x, v, tau, aux_d)
    h = 1e-3
    for _ in range(200):
        for acc, (x, v) in ((acc_k, (q, qd)), (acc_d, (qr, vr))):
            a1 = acc(x, v)
            a2 = acc(x + 0.5 * h * v, v + 0.5 * h * a1)
            v2 = v + 0.5 * h * a1
            a3 = acc(x + 0.5 * h * v2, v + 0.5 * h * a2)
            v3 = v + 0.5 * h * a2
            a4 = acc(x + h * v3, v + h * a3)
            v4 = v + h * a3
            x_new = x + h / 6 * (v + 2 * v2 + 2 * v3 + v4)
            v_new = v + h / 6 * (a1 + 2 * a2 + 2 * a3 + a4)
            x[:] = x_new
            v[:] = v_new
    assert np.abs(q - model.home()).max() > 1e-4               # it moved
    np.testing.assert_allclose(q, qr, rtol=0, atol=1e-12 * np.abs(q - model.home()).max())
    np.testing.assert_allclose(qd, vr, rtol=0, atol=1e-12 * np.abs(qd).max())


def test_rotor_inertia_is_reflected_through_the_lead_screw(model):
    p = model.params
    assert p.transmission == pytest.approx(2 * math.pi / 0.01)
    assert p.rail_mass == pytest.approx(p.carriage_mass + p.ucross_mass + p.rotor_inertia * (200 * math.pi) ** 2)
    rho = np.concatenate([model.home(), model.home_phi])
    M = model.M(rho)
    M0 = Hexapod(HexapodParams(**{**p.as_dict(), "rotor_inertia": 0.0})).M(rho)
    np.testing.assert_allclose(M - M0, np.diag([p.rotor_inertia * p.transmission ** 2] * 6 + [0] * 3), atol=1e-12)


# ---------------------------------------------------- energy (plant, tau = 0)
def energy(model, q, qd):
    return model.kinetic_energy(q, qd) + model.potential_energy(q)


def test_energy_conserved_free_motion_no_gravity(free):
    """tau = 0, no friction, no gravity: the kinetic energy stays constant over 2 s."""
    m = Hexapod(HexapodParams(**{**free.params.as_dict(), "gravity": 0.0}))
    st = m.state_from_pose(m.forward_kinematics(m.home()).chi, np.array([0.01, -0.008, 0.004, 0.03, -0.02, 0.04]))
    plant = Plant(m, st.q, st.qd, coulomb_smoothing=0.0, substeps=2)
    e0 = m.kinetic_energy(plant.q, plant.qd)
    worst = 0.0
    for k in range(2000):
        plant.step(np.zeros(6), 1e-3)
        if k % 50 == 49:
            worst = max(worst, abs(m.kinetic_energy(plant.q, plant.qd) - e0))
    assert np.max(np.abs(plant.q - st.q)) > 5e-3             # it did move
    assert worst < 1e-6 * e0


def test_energy_conserved_falling_under_gravity(free):
    """tau = 0, no friction: the platform sinks from home; KE + PE is constant to 1e-6 of
    the energy exchanged (the run stops well before the legs reach the floor)."""
    q0 = free.home()
    plant = Plant(free, q0, np.zeros(6), coulomb_smoothing=0.0, substeps=2)
    e0 = energy(free, q0, np.zeros(6))
    ke_max = 0.0
    worst = 0.0
    for k in range(800):
        plant.step(np.zeros(6), 1e-3)
        if k % 40 == 39:
            ke = free.kinetic_energy(plant.q, plant.qd)
            ke_max = max(ke_max, ke)
            worst = max(worst, abs(energy(free, plant.q, plant.qd) - e0))
    assert ke_max > 0.1                                        # a real fall (J)
    assert worst < 1e-6 * ke_max


def test_energy_conserved_with_gravity_and_springs_over_2s(free):
    """A conservative joint load tau(q) = g_r(home) - K (q - home) holds the platform up;
    KE + gravity PE + load PE is constant over 2 s (RK4, tau evaluated at every stage)."""
    m = free
    qh = m.home()
    gr = m.joint_space_terms(qh, np.zeros(6))[2]
    K = 3000.0
    tau = lambda q: gr - K * (q - qh)
    U = lambda q: 0.5 * K * (q - qh) @ (q - qh) - gr @ (q - qh)
    aux = m.sim_params(0.0)
    acc = lambda q, v: m.accel_kernel(q, v, tau(q), aux)[1]
    q = qh.copy()
    v = np.array([0.02, -0.01, 0.015, 0.0, -0.02, 0.01])
    E = lambda q, v: energy(m, q, v) + U(q)
    e0 = E(q, v)
    ke0 = m.kinetic_energy(q, v)
    h = 5e-4
    worst = 0.0
    for k in range(4000):
        a1 = acc(q, v)
        a2 = acc(q + 0.5 * h * v, v + 0.5 * h * a1)
        a3 = acc(q + 0.5 * h * (v + 0.5 * h * a1), v + 0.5 * h * a2)
        a4 = acc(q + h * (v + 0.5 * h * a2), v + h * a3)
        q = q + h / 6 * (v + 2 * (v + 0.5 * h * a1) + 2 * (v + 0.5 * h * a2) + (v + h * a3))
        v = v + h / 6 * (a1 + 2 * a2 + 2 * a3 + a4)
        if k % 200 == 199:
            worst = max(worst, abs(E(q, v) - e0))
    assert worst < 1e-6 * ke0


def test_plant_with_friction_converges_as_the_step_shrinks(model):
    """The smoothed Coulomb friction (tanh(v / 1 mm/s)) is not too stiff for 2 RK4 sub-steps."""
    qh = model.home()
    tau = model.joint_space_terms(qh, np.zeros(6))[2] + np.array([12.0, -9.0, 15.0, -11.0, 10.0, -14.0])
    finals = []
    for sub in (2, 8):
        plant = Plant(model, qh, np.zeros(6), coulomb_smoothing=1e-3, substeps=sub)
        for _ in range(500):
            plant.step(tau, 1e-3)
        finals.append(np.concatenate([plant.q, plant.qd]))
    assert np.max(np.abs(finals[0][:6] - qh)) > 1e-3                 # it moved against friction
    np.testing.assert_allclose(finals[0], finals[1], atol=1e-9)


# ------------------------------------------------- exact-model computed torque
def test_computed_torque_with_the_exact_model_tracks_the_thesis_trajectory(desc, free):
    traj = make_trajectory(desc.trajectory, 6)
    traj.validate(free)
    ctrl = ComputedTorque(free, desc.gains_for("computed_torque"))
    rec = run_closed_loop(free, ctrl, traj, duration=12.0, dt=1e-3, q0=free.home(), coulomb_smoothing=0.0,
                          substeps=2)
    assert rec.ok, rec.reason
    assert rec.control_failures == 0
    after = rec.t >= 0.5
    e = rec.chi_d - rec.chi_true
    e[:, 3:] = (e[:, 3:] + np.pi) % (2 * np.pi) - np.pi
    pos = np.linalg.norm(e[after, :3], axis=1).max()
    ori = np.linalg.norm(e[after, 3:], axis=1).max()
    assert pos < 1e-6 and ori < 1e-6
    # the motion is the thesis's: 2 cm and 3 deg amplitudes reached
    assert np.ptp(rec.chi_d[:, 0]) > 0.035 and np.ptp(rec.chi_d[:, 5]) > 0.09
    assert np.all(np.isfinite(rec.tau_applied))


def test_trajectory_starts_at_home_and_is_valid(desc, model):
    traj = make_trajectory(desc.trajectory, 6)
    chi, chid, chidd = traj.sample(0.0)
    np.testing.assert_allclose(chi, model.forward_kinematics(model.home()).chi, atol=1e-15)
    assert np.all(chid == 0) and np.all(chidd == 0)
    summary = traj.validate(model, dt=0.05)
    assert summary["min_margin"] > model.singularity_margin
    lo, hi = model.joint_limits
    assert np.all(summary["q_min"] > lo) and np.all(summary["q_max"] < hi)


# -------------------------------------------------------------- bad input
def test_unreachable_poses_fail_clearly(model, z0):
    cases = {
        "cannot reach": [0.0, 0.0, z0 + 0.1, 0, 0, 0],         # legs too short
        "not above": [0.0, 0.0, -0.05, 0, 0, 0],               # platform below the rails
        "rail travel": [0.12, 0.0, z0 - 0.12, 0, 0, 0],        # a carriage beyond 0.40 m
    }
    for text, chi in cases.items():
        ik = model.inverse_kinematics(chi)
        assert not ik.success and text in ik.reason, (text, ik.reason)
        assert ik.q is None
        st = model.state_from_pose(chi, np.zeros(6))
        assert not st.ok and "unreachable" in st.reason
        assert np.all(np.isfinite(st.buf))
    # without rail limits the third pose is reachable: the limit check is what refused it
    assert Hexapod(model.params).inverse_kinematics(cases["rail travel"]).success


def test_euler_mu_near_90_degrees(model, z0):
    """mu -> +-90 deg (the ZYX representation singularity) is far outside this robot's
    orientation workspace: it is refused as unreachable, never NaN; cos_mu is reported."""
    for mu in (math.pi / 2, -math.pi / 2 + 1e-9, 1.2):
        chi = [0, 0, z0 - 0.1, 0.1, mu, 0.0]
        st = model.state_from_pose(chi, np.zeros(6))
        assert not st.ok and st.reason
        assert np.all(np.isfinite(st.buf))
    st = model.state_from_pose([0, 0, z0 - 0.1, 0.0, 0.4, 0.0], np.zeros(6))
    assert st.ok and st.margins["cos_mu"] == pytest.approx(math.cos(0.4))
    # the singular case itself, on a configuration built with mu = 90 deg
    rho = np.concatenate([model.home(), model.home_phi])
    buf = np.empty(model.layout[-1])
    code = _fill(rho[:6].copy(), rho[6:].copy(), np.array([0, 0, z0, 0, math.pi / 2, 0]), np.empty(0),
                    np.zeros(6), model._aux, buf)
    assert code == hk.SINGULAR and "singular" in model.reason_for(code, buf)
    marg = dict(zip(model.margin_names, buf[model.layout[13]:model.layout[14]]))
    assert marg["cos_mu"] < 1e-15 and marg["inv_cond_JA"] < 1e-7     # T_psi singular -> J_A^{-1} singular
    assert np.all(np.isfinite(buf))


def test_direct_kinematics_failures_are_reported(model):
    r = model.forward_kinematics([0.05, 0.05, 0.37, 0.37, 0.2, 0.2])    # legs close, platform does not
    assert not r.success and "did not converge" in r.reason
    assert r.iterations > 0 and r.residual > 1e-6 and r.chi is None
    r = model.forward_kinematics([0.2, 0.2, 0.2, 0.2, 0.2, 0.8])         # a leg triangle cannot close
    assert not r.success and "leg triangle" in r.reason
    st = model.state_from_joints([0.05, 0.05, 0.37, 0.37, 0.2, 0.2], np.zeros(6))
    assert not st.ok and "converge" in st.reason
    code, qdd = model.accel_kernel(np.array([0.2, 0.2, 0.2, 0.2, 0.2, 0.8]), np.zeros(6), np.zeros(6),
                                   model.sim_params(0.0))
    assert code == hk.NO_ASSEMBLY and np.all(qdd == 0)
    with pytest.raises(ModelInputError, match="leg triangle"):
        model.joint_acceleration([0.2, 0.2, 0.2, 0.2, 0.2, 0.8], np.zeros(6), np.zeros(6))
    # an iteration cap that is too small is reported, not hidden
    tight = Hexapod(model.params, dk_max_iterations=1)
    r = tight.forward_kinematics([0.3, 0.3, 0.1, 0.1, 0.1, 0.1])
    assert not r.success and "converge" in r.reason


def test_near_singular_jacobian_is_reported_not_nan(model, z0):
    # legs nearly vertical at the top of the workspace: serial singularity, qbar -> 0
    # (beyond the rail limits of the description, so on the model without them)
    model = Hexapod(model.params)
    L, H = model.params.L, model.params.H_PQ
    chi = np.array([0, 0, L + H - 1e-12, 0, 0, 0])
    st = model.state_from_pose(chi, np.zeros(6))
    assert st.margins["inv_cond_JA"] < 1e-4
    assert np.all(np.isfinite(st.buf))
    from robot_models.trajectories import PointToPoint
    with pytest.raises(TrajectoryError, match="inv_cond_JA"):
        PointToPoint([0, 0, z0, 0, 0, 0], chi, 1.0).validate(model, dt=0.05)
    # exactly there it is refused
    chi[2] = L + H
    assert not model.inverse_kinematics(chi).success
    # a configuration whose J_A^{-1} is numerically singular is refused by the kernel
    rho = np.concatenate([[1e-11, 1e-11], model.home()[2:], model.home_phi])
    st = model.state_at(rho, np.zeros(6))
    assert not st.ok and "singular" in st.reason and "inv_cond_JA" in st.reason
    assert np.all(np.isfinite(st.buf))
    ctrl = ComputedTorque(model, {"kp": 900, "kv": 60})
    out = ctrl.compute(st, Reference(np.zeros(6), np.zeros(6), np.zeros(6)), 1e-3)
    assert not out.ok and np.all(out.tau == 0)


def test_nan_input_raises_naming_the_argument(model):
    q = model.home()
    bad = q.copy()
    bad[2] = np.nan
    with pytest.raises(ModelInputError, match="q"):
        model.forward_kinematics(bad)
    with pytest.raises(ModelInputError, match=r"\bq\b"):
        model.state_from_joints(bad, np.zeros(6))
    with pytest.raises(ModelInputError, match="q_dot"):
        model.state_from_joints(q, np.array([0, 0, np.inf, 0, 0, 0]))
    with pytest.raises(ModelInputError, match="chi"):
        model.inverse_kinematics([0, 0, np.nan, 0, 0, 0])
    with pytest.raises(ModelInputError, match="chi_dot"):
        model.state_from_pose([0, 0, 0.4, 0, 0, 0], [np.nan] * 6)
    with pytest.raises(ModelInputError, match="tau"):
        model.joint_acceleration(q, np.zeros(6), [0, np.nan, 0, 0, 0, 0])
    with pytest.raises(ModelInputError, match="q"):
        model.forward_kinematics([0.1] * 5)
    code, qdd = model.accel_kernel(bad, np.zeros(6), np.zeros(6), model.sim_params(0.0))
    assert code == BAD_INPUT and np.all(np.isfinite(qdd))


def test_regressor_reproduces_the_model_for_any_parameters(model):
    """Y theta = Ms a_r + Cs v_r + gs + fs at the nominal theta, and, with random positive
    inertial parameters, equals the model evaluated with them (columns in theta order)."""
    rng = np.random.default_rng(11)
    th = model.theta()
    assert th.shape == (20,) == (len(model.theta_names),)
    p = model.params
    assert p.fv_pos == p.fv_neg and p.fc_pos == p.fc_neg     # symmetric, as theta assumes
    for _ in range(6):
        chi = np.array([0.0, 0.0, 0.4253, 0.0, 0.0, 0.0]) + rng.uniform(-1, 1, 6) * [0.02, 0.02, 0.02, 0.05, 0.05, 0.05]
        st = model.state_from_pose(chi, rng.normal(scale=0.05, size=6))
        st = model.state_from_joints(st.q, st.qd)
        vr, ar = rng.normal(scale=0.2, size=(2, 6))
        Y = model.regressor(st, vr, ar)
        assert Y.shape == (6, 20) and np.all(np.isfinite(Y))
        fs = model.pose_friction(st)
        expect = st.Ms @ ar + st.Cs @ vr + st.gs + fs
        np.testing.assert_allclose(Y @ th, expect, rtol=1e-10, atol=1e-10 * np.abs(expect).max())
        other = th.copy()
        other[:8] *= rng.uniform(0.3, 3.0, 8)
        Ms, Cs, gs = model.pose_terms_with(st, other)
        want = Ms @ ar + Cs @ vr + gs + fs
        np.testing.assert_allclose(Y @ other, want, rtol=1e-10, atol=1e-10 * np.abs(want).max())


def test_adaptive_law_tracks_and_its_estimate_stays_bounded(desc):
    m = desc.model
    runs = {}
    for name in ("pd", "adaptive"):
        traj = make_trajectory(desc.trajectory, 6)
        ctrl = make_controller(name, m, desc.gains_for(name))
        runs[name] = (ctrl, run_closed_loop(m, ctrl, traj, duration=6.0, dt=1e-3))
    ctrl, rec = runs["adaptive"]
    assert rec.ok, rec.reason
    err = lambda r: float(np.sqrt(np.mean(np.sum((r.chi_d[:, :3] - r.chi[:, :3]) ** 2, axis=1))))
    # the adaptive law compensates the rail friction, which PD leaves to its gains
    assert err(rec) < 0.8 * err(runs["pd"][1])        # 0.080 vs 0.115 mm over the first 6 s
    th = ctrl.theta_hat
    assert np.all(np.isfinite(th)) and np.all(th >= 0) and np.all(th <= 3 * m.theta() + 1e-9)
    assert not np.allclose(th, m.theta())          # it did adapt


def test_description_and_config_errors(desc):
    m = desc.model
    assert m.name == "hexapod" and m.n == 6 and m.m == 9
    assert m.angular_pose_indices == (3, 4, 5) and m.effort_units == ("N",) * 6
    assert desc.chain is not None and desc.chain.actuators[0].kind == "prismatic"
    a = desc.chain.actuators[0]
    assert a.transmission * 0.530 == pytest.approx(333.01, rel=1e-4)   # 0.530 N*m <-> 333.01 N
    assert set(desc.gains) == {"pd", "pid", "pd_precompensation", "pd_plus", "pd_compensation",
                               "computed_torque", "adaptive"}
    with pytest.raises(ConfigError, match="geometry"):
        load_description("hexapod", {"geometry": {"LB": 1.0}})
    with pytest.raises(ConfigError, match="leg_mass"):
        load_description("hexapod", {"inertia": {"leg_mass": -1.0}})
    with pytest.raises(ConfigError, match="home"):
        load_description("hexapod", {"kinematics": {"home_q": [0.5] * 6}})


def test_controllers_produce_finite_effort(desc, model, z0):
    st = model.state_from_pose([0.01, 0.0, z0 - 0.02, 0.02, 0.0, -0.01], np.zeros(6))
    ref = Reference(np.array([0.0, 0.0, z0, 0, 0, 0]), np.zeros(6), np.zeros(6))
    for name, gains in desc.gains.items():
        out = make_controller(name, model, gains, desc.chain.effort_limit).compute(st, ref, 1e-3)
        assert out.ok and np.all(np.isfinite(out.tau)) and np.all(np.abs(out.tau) <= 333.01)


def test_simulate_cli_smoke(tmp_path):
    from robot_models import simulate
    rc = simulate.main(["--robot", "hexapod", "--controller", "pd_plus", "--duration", "0.3",
                        "--hardware-effects", "--out", str(tmp_path), "--no-plots"])
    assert rc == 0
    import json
    doc = json.loads((tmp_path / "metrics.json").read_text())
    m = doc["controllers"]["pd_plus"]
    assert m["ok"] and "rms_orientation_error_mrad" in m and m["effort_units"] == ["N"] * 6
