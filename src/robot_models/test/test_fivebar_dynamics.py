"""Five-bar dynamics: M, C, the projections and the plant, checked against
independent physics (link-by-link kinetic energy, Lagrange's equations by finite
differences, energy conservation and the power balance)."""
import numpy as np
import pytest

from robot_models.fivebar import FiveBar, FiveBarParams
from robot_models.simulation import Plant

M = FiveBar()
FRICTIONLESS = FiveBar(FiveBarParams(fv_pos=[0, 0], fv_neg=[0, 0], fc_pos=[0, 0], fc_neg=[0, 0]))


def configs(n=20, seed=3):
    rng = np.random.default_rng(seed)
    out = []
    while len(out) < n:
        chi = rng.uniform([-0.1, 0.05], [0.12, 0.2])
        st = M.state_from_pose(chi, rng.normal(size=2) * 0.2)
        if st.ok and st.min_margin > 0.2:
            out.append(st)
    return out


def test_M_symmetric_positive_definite_and_Ms_is_the_projection():
    for st in configs():
        Mm = M.M(st.rho)
        np.testing.assert_allclose(Mm, Mm.T, atol=0)
        assert np.linalg.eigvalsh(Mm).min() > 0
        np.testing.assert_allclose(st.Ms, st.Ms.T, atol=1e-15)
        assert np.linalg.eigvalsh(st.Ms).min() > 0
        np.testing.assert_allclose(st.Ms, st.S.T @ Mm @ st.S, rtol=1e-12)
        Cs = st.S.T @ (Mm @ st.S_dot + M.C(st.rho, st.rho_dot) @ st.S)
        np.testing.assert_allclose(st.Cs, Cs, rtol=1e-12, atol=1e-15)


def kinetic_energy_links(model, rho, rho_dot) -> float:
    """Kinetic energy summed link by link from CoM velocities (4.23-4.26).

    Independent of M(rho), so 1/2 rho_d^T M rho_d can be checked against it.
    """
    p = model.params
    q1, q2, b1, b2 = rho
    qd1, qd2, bd1, bd2 = rho_dot

    def link(m, inertia, base_vel, lc, ang, angd):
        v = base_vel + lc * angd * np.array([-np.sin(ang), np.cos(ang)])
        return 0.5 * m * v @ v + 0.5 * inertia * angd ** 2

    zero = np.zeros(2)
    vb1 = p.l1 * qd1 * np.array([-np.sin(q1), np.cos(q1)])
    vb2 = p.l3 * qd2 * np.array([-np.sin(q2), np.cos(q2)])
    return float(link(p.m1, p.I1, zero, p.lc1, q1, qd1) + link(p.m2, p.I2, vb1, p.lc2, q1 + b1, qd1 + bd1)
                 + link(p.m3, p.I3, zero, p.lc3, q2, qd2) + link(p.m4, p.I4, vb2, p.lc4, q2 + b2, qd2 + bd2))


def test_kinetic_energy_matches_link_by_link_computation():
    for st in configs():
        ke_links = kinetic_energy_links(M, st.rho, st.rho_dot)
        assert ke_links > 0
        np.testing.assert_allclose(0.5 * st.rho_dot @ M.M(st.rho) @ st.rho_dot, ke_links, rtol=1e-12)
        np.testing.assert_allclose(0.5 * st.chi_dot @ st.Ms @ st.chi_dot, ke_links, rtol=1e-12)


def test_C_satisfies_lagranges_equations():
    """C(rho, rho_d) rho_d = M_dot rho_d - 1/2 d/drho (rho_d^T M rho_d) for the unconstrained model."""
    h = 1e-6
    for st in configs(10):
        rho, v = st.rho, st.rho_dot
        Mdot = sum((M.M(rho + h * e) - M.M(rho - h * e)) / (2 * h) * v[k] for k, e in enumerate(np.eye(4)))
        grad = np.array([(v @ M.M(rho + h * e) @ v - v @ M.M(rho - h * e) @ v) / (2 * h) for e in np.eye(4)])
        np.testing.assert_allclose(M.C(rho, v) @ v, Mdot @ v - 0.5 * grad, atol=1e-10)
        # and the non-minimal skew property
        W = Mdot - 2 * M.C(rho, v)
        np.testing.assert_allclose(W + W.T, 0.0, atol=1e-10)


def test_Ms_dot_minus_2Cs_is_skew_symmetric():
    h = 1e-6
    for st in configs():
        chi, chid = st.chi, st.chi_dot
        Ms_p = M.state_from_pose(chi + h * chid, chid).Ms
        Ms_m = M.state_from_pose(chi - h * chid, chid).Ms
        W = (Ms_p - Ms_m) / (2 * h) - 2 * st.Cs
        # finite-difference error is ~1e-8 of |Cs|; a wrong term would be of the order of |Cs|
        np.testing.assert_allclose(W + W.T, 0.0, atol=1e-6 * np.abs(st.Cs).max())


def test_joint_space_model_is_consistent_with_pose_space_model():
    for st in configs(10):
        Mr, Cr, gr = M.joint_space_terms(st.q, st.qd)
        np.testing.assert_allclose(Mr, st.J_A.T @ st.Ms @ st.J_A, rtol=1e-12)
        assert np.linalg.eigvalsh(Mr).min() > 0
        np.testing.assert_allclose(gr, 0.0)


def test_plant_forward_dynamics_inverts_the_joint_space_model():
    """The simulator's R-based kernel (4.45) against the S-based projections (4.63)."""
    rng = np.random.default_rng(5)
    for st in configs(10):
        tau = rng.normal(size=2) * 0.2
        qdd = M.joint_acceleration(st.q, st.qd, tau)        # exact friction (smooth = 0)
        Mr, Cr, _ = M.joint_space_terms(st.q, st.qd)
        np.testing.assert_allclose(Mr @ qdd + Cr @ st.qd + M.friction(st.qd), tau, atol=1e-12)


def test_free_motion_conserves_kinetic_energy():
    q0 = np.array([0.05, 1.5])
    # this initial velocity keeps the free mechanism away from the type-2 boundary for 5 s
    plant = Plant(FRICTIONLESS, q0, qd0=[0.1, 0.1], coulomb_smoothing=0.0, substeps=10)
    e0 = FRICTIONLESS.kinetic_energy(plant.q, plant.qd)
    worst = 0.0
    for _ in range(5000):                   # 5 s at 1 ms, RK4 at 0.1 ms
        plant.step([0.0, 0.0], 1e-3)
        worst = max(worst, abs(FRICTIONLESS.kinetic_energy(plant.q, plant.qd) - e0) / e0)
    assert worst < 1e-6
    assert np.linalg.norm(plant.q - q0) > 0.1          # it really moved


def test_power_balance_with_torque_and_friction():
    """d(kinetic energy)/dt = tau . q_dot - friction power (smooth Coulomb in the plant)."""
    smooth = 0.005
    plant = Plant(M, [0.0, 1.6], qd0=[0.2, 0.1], coulomb_smoothing=smooth, substeps=4)
    dt = 1e-4      # short enough for the trapezoid to follow tanh through a velocity reversal
    tau = np.array([0.02, -0.015])
    for _ in range(2000):
        q0, qd0 = plant.q.copy(), plant.qd.copy()
        k0 = M.kinetic_energy(q0, qd0)
        plant.step(tau, dt)
        k1 = M.kinetic_energy(plant.q, plant.qd)
        # power at the midpoint, estimated by the average of both ends (trapezoid)
        p0 = tau @ qd0 - M.friction(qd0, smooth) @ qd0
        p1 = tau @ plant.qd - M.friction(plant.qd, smooth) @ plant.qd
        np.testing.assert_allclose((k1 - k0) / dt, 0.5 * (p0 + p1), rtol=2e-3, atol=2e-6)
    assert plant.qd[1] < 0          # joint 2 reversed: the check covered a sign change of q_dot


def test_friction_law_table_4_2():
    f = M.friction([0.5, -0.5])
    p = M.params
    np.testing.assert_allclose(f, [p.fv_pos[0] * 0.5 + p.fc_pos[0], -p.fv_neg[1] * 0.5 - p.fc_neg[1]])
    np.testing.assert_allclose(M.friction([0.0, 0.0]), 0.0)          # sign(0) = 0
    fs = M.friction([1e-4, -1e-4], smooth=0.005)                       # tanh approximation
    assert 0 < fs[0] < p.fc_pos[0] and -p.fc_neg[1] < fs[1] < 0
    with pytest.raises(ValueError, match="q_dot"):
        M.friction([np.nan, 0.0])


def test_linear_parametrization_regressor():
    """Y theta = Ms chi_dd_r + Cs chi_d_r + fs, with the symmetric friction of theta."""
    sym = FiveBar(FiveBarParams(fv_neg=[0.010100, 0.004518], fc_neg=[0.028130, 0.030300]))
    rng = np.random.default_rng(11)
    for st0 in configs(10):
        st = sym.state_from_pose(st0.chi, st0.chi_dot)
        chid_r = rng.normal(size=2) * 0.1
        chidd_r = rng.normal(size=2)
        Y = sym.regressor(st, chid_r, chidd_r)
        fs = st.J_A_inv.T @ sym.friction(st.qd)
        np.testing.assert_allclose(Y @ sym.theta(), st.Ms @ chidd_r + st.Cs @ chid_r + fs, rtol=1e-10,
                                   atol=1e-13)
        Ms, Cs, gs = sym.pose_terms_with(st, sym.theta())
        np.testing.assert_allclose(Ms, st.Ms, rtol=1e-12)
        np.testing.assert_allclose(Cs, st.Cs, rtol=1e-12, atol=1e-16)


def test_theta_matches_table_4_1():
    p = M.params
    d1, d2, z1, z2, x1, x2 = M.theta()[:6]
    assert d1 == pytest.approx(p.m1 * p.lc1**2 + p.m2 * p.lc2**2 + p.m2 * p.l1**2 + p.I1 + p.I2)
    assert x2 == pytest.approx(p.m4 * p.l3 * p.lc4)
    assert M.theta()[6:].tolist() == [0.0101, 0.004518, 0.02813, 0.0303]
