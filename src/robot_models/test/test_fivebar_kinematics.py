"""Five-bar kinematics: every mode, round trips, Jacobians against finite differences."""
import math

import numpy as np
import pytest

from robot_models.base import ModelInputError
from robot_models.fivebar import FiveBar, FiveBarParams

M = FiveBar()
L = 0.127


def workspace_grid(step=0.02):
    xs = np.arange(-0.2, 0.2001, step)
    ys = np.arange(-0.2, 0.2501, step)
    return [(x, y) for x in xs for y in ys]


def test_home_figures_of_the_thesis():
    fk = M.forward_kinematics([0.0, math.pi / 2])
    assert fk.success
    np.testing.assert_allclose(fk.chi, [0.0, L], atol=1e-15)
    np.testing.assert_allclose(fk.rho[2:], [math.pi / 2, math.pi / 2], atol=1e-12)
    ik = M.inverse_kinematics([0.0, L])          # default working mode (-1, -1)
    assert ik.success and ik.mode == (-1, -1)
    np.testing.assert_allclose(ik.q, [0.0, math.pi / 2], atol=1e-12)


@pytest.mark.parametrize("mode", [(1, 1), (1, -1), (-1, 1), (-1, -1)])
def test_fk_of_ik_round_trip_every_working_mode(mode):
    reached = 0
    for chi in workspace_grid():
        ik = M.inverse_kinematics(chi, mode=mode)
        if not ik.success:
            continue
        st = M.state_at(ik.rho, np.zeros(2))
        if st.min_margin < 1e-6:          # exactly singular points have no defined mode
            continue
        reached += 1
        # the configuration really is in the requested working mode: eps_i = -sign(sin beta_i)
        eps, sigma = M.modes_of(ik.rho)
        assert eps == mode
        np.testing.assert_allclose(M.constraint(ik.rho), 0.0, atol=1e-12)
        fk = M.forward_kinematics(ik.q, mode=sigma)
        assert fk.success
        np.testing.assert_allclose(fk.chi, chi, atol=1e-11)
        np.testing.assert_allclose(np.cos(fk.rho - ik.rho), 1.0, atol=1e-11)
    assert reached > 150


@pytest.mark.parametrize("sigma", [1, -1])
def test_ik_of_fk_round_trip_both_assembly_modes(sigma):
    checked = 0
    for q1 in np.linspace(-1.5, 2.5, 17):
        for q2 in np.linspace(0.6, 4.6, 17):
            fk = M.forward_kinematics([q1, q2], mode=sigma)
            if not fk.success or M.state_at(fk.rho, np.zeros(2)).min_margin < 1e-6:
                continue
            eps, s = M.modes_of(fk.rho)
            assert s == sigma
            ik = M.inverse_kinematics(fk.chi, mode=eps)
            assert ik.success
            np.testing.assert_allclose(np.cos(ik.q - [q1, q2]), 1.0, atol=1e-12)
            checked += 1
    assert checked > 100


def test_two_assembly_modes_are_mirror_images_about_b1b2():
    q = np.radians([45.0, 135.0])          # the thesis's figure 4.6
    up, down = M.forward_kinematics_all(q)
    assert up.success and down.success
    assert up.chi[1] > down.chi[1]
    g = M.params
    b1 = np.array([g.l1 * np.cos(q[0]) - g.l0, g.l1 * np.sin(q[0])])
    b2 = np.array([g.l3 * np.cos(q[1]) + g.l0, g.l3 * np.sin(q[1])])
    for r in (up, down):
        assert abs(np.linalg.norm(r.chi - b1) - g.l2) < 1e-12
        assert abs(np.linalg.norm(r.chi - b2) - g.l4) < 1e-12


def test_four_working_modes_at_the_thesis_point():
    sols = M.inverse_kinematics_all([0.0, L])      # figure 4.4
    assert all(s.success for s in sols)
    assert len({tuple(np.round(s.q, 9)) for s in sols}) == 4


def test_passive_angles_match_eqs_4_12_4_13():
    for chi in [(0.01, 0.12), (-0.05, 0.15), (0.06, 0.1)]:
        ik = M.inverse_kinematics(chi)
        np.testing.assert_allclose(M.passive_angles(ik.q, chi), ik.rho[2:], atol=1e-12)


def test_unreachable_and_unassemblable_are_values_not_nan():
    far = M.inverse_kinematics([0.0, 0.6])
    assert not far.success and "unreachable" in far.reason and far.q is None
    st = M.state_from_pose([0.0, 0.6], [0.0, 0.0])
    assert not st.ok and "unreachable" in st.reason
    # elbows too far apart for the distal links to meet
    fk = M.forward_kinematics([math.pi, 0.0])
    assert not fk.success and "no assembly" in fk.reason
    st = M.state_from_joints([math.pi, 0.0], [0.0, 0.0])
    assert not st.ok and "no assembly" in st.reason


def test_bad_input_names_the_argument():
    with pytest.raises(ModelInputError, match="q"):
        M.forward_kinematics([np.nan, 1.0])
    with pytest.raises(ModelInputError, match=r"chi: expected shape \(2,\)"):
        M.inverse_kinematics([0.0, 0.1, 0.2])
    with pytest.raises(ModelInputError, match="working_mode"):
        M.inverse_kinematics([0.0, 0.1], mode=(1, 0))
    with pytest.raises(ModelInputError, match="assembly_mode"):
        M.forward_kinematics([0.0, 1.0], mode=2)
    with pytest.raises(ModelInputError, match="q_dot"):
        M.state_from_joints([0.0, 1.5], [np.inf, 0.0])
    with pytest.raises(ModelInputError, match="chi_dot"):
        M.state_from_pose([0.0, 0.12], [0.0, np.nan])


def test_singular_configurations_are_reported_with_the_measure():
    # leg 1 stretched out, beta1 = 0 (type-1 singularity)
    st = M.state_at([0.3, 1.2, 0.0, 1.0], np.zeros(2))
    assert not st.ok and "sin_beta1" in st.reason and st.margins["sin_beta1"] == 0.0
    assert np.all(st.Ms == 0.0) and np.all(np.isfinite(st.buf))
    # distal links collinear (type-2): theta1 = theta2
    st = M.state_at([0.2, 1.0, 1.0, 0.2], np.zeros(2))
    assert not st.ok and "sin_theta21" in st.reason


def random_configs(n=25, seed=1):
    rng = np.random.default_rng(seed)
    out = []
    while len(out) < n:
        chi = rng.uniform([-0.12, 0.03], [0.12, 0.22])
        ik = M.inverse_kinematics(chi)
        if ik.success and M.state_at(ik.rho, np.zeros(2)).min_margin > 0.15:
            out.append(ik)
    return out


def test_analytic_jacobian_against_finite_differences():
    h = 1e-6
    for ik in random_configs():
        st = M.state_from_joints(ik.q, np.zeros(2))
        sigma = M.modes_of(ik.rho)[1]
        J = np.column_stack([(M.forward_kinematics(ik.q + h * e, sigma).chi
                              - M.forward_kinematics(ik.q - h * e, sigma).chi) / (2 * h) for e in np.eye(2)])
        np.testing.assert_allclose(st.J_A, J, rtol=1e-7, atol=1e-9)
        np.testing.assert_allclose(st.J_A @ st.J_A_inv, np.eye(2), atol=1e-12)


def test_constraint_jacobian_against_finite_differences():
    h = 1e-6
    for ik in random_configs(10):
        D = M.constraint_jacobian(ik.rho)
        Dn = np.column_stack([(M.constraint(ik.rho + h * e) - M.constraint(ik.rho - h * e)) / (2 * h)
                              for e in np.eye(4)])
        np.testing.assert_allclose(D, Dn, atol=1e-9)


def test_projections_lie_in_the_null_space_of_D():
    for ik in random_configs(10):
        D = M.constraint_jacobian(ik.rho)
        np.testing.assert_allclose(D @ M.S(ik.rho), 0.0, atol=1e-12)
        np.testing.assert_allclose(D @ M.R(ik.rho), 0.0, atol=1e-12)
        np.testing.assert_allclose(M.R(ik.rho)[:2], np.eye(2), atol=1e-12)


def rho_of_chi(chi, mode=(-1, -1)):
    return M.inverse_kinematics(chi, mode=mode).rho


def test_S_and_R_against_finite_differences_of_the_kinematics():
    h = 1e-6
    for ik in random_configs(10):
        S = M.S(ik.rho)
        Sn = np.column_stack([(rho_of_chi(ik.chi + h * e) - rho_of_chi(ik.chi - h * e)) / (2 * h)
                              for e in np.eye(2)])
        np.testing.assert_allclose(S, Sn, rtol=1e-6, atol=1e-7)
        R = M.R(ik.rho)
        sigma = M.modes_of(ik.rho)[1]
        Rn = np.column_stack([(M.forward_kinematics(ik.q + h * e, sigma).rho
                               - M.forward_kinematics(ik.q - h * e, sigma).rho) / (2 * h) for e in np.eye(2)])
        np.testing.assert_allclose(R, Rn, rtol=1e-6, atol=1e-7)


def test_S_dot_and_R_dot_against_finite_differences_along_a_motion():
    h = 1e-6
    rng = np.random.default_rng(7)
    for ik in random_configs(10):
        chid = rng.normal(size=2) * 0.1
        Sd = M.S_dot(ik.rho, chid)
        Sdn = (M.S(rho_of_chi(ik.chi + h * chid)) - M.S(rho_of_chi(ik.chi - h * chid))) / (2 * h)
        np.testing.assert_allclose(Sd, Sdn, rtol=1e-5, atol=1e-6)
        qd = rng.normal(size=2)
        sigma = M.modes_of(ik.rho)[1]
        Rd = M.R_dot(ik.rho, qd)
        Rdn = (M.R(M.forward_kinematics(ik.q + h * qd, sigma).rho)
               - M.R(M.forward_kinematics(ik.q - h * qd, sigma).rho)) / (2 * h)
        np.testing.assert_allclose(Rd, Rdn, rtol=1e-5, atol=1e-6)


def test_general_link_lengths():
    p = FiveBarParams(l0=0.1, l1=0.15, l2=0.2, l3=0.12, l4=0.18)
    m = FiveBar(p)
    for chi in [(0.0, 0.2), (0.05, 0.25), (-0.05, 0.18)]:
        ik = m.inverse_kinematics(chi)
        assert ik.success
        sigma = m.modes_of(ik.rho)[1]
        np.testing.assert_allclose(m.forward_kinematics(ik.q, sigma).chi, chi, atol=1e-12)
        h = 1e-6
        st = m.state_from_pose(chi, np.zeros(2))
        J = np.column_stack([(m.forward_kinematics(ik.q + h * e, sigma).chi
                              - m.forward_kinematics(ik.q - h * e, sigma).chi) / (2 * h) for e in np.eye(2)])
        np.testing.assert_allclose(st.J_A, J, rtol=1e-6, atol=1e-9)
