"""Tests of the serial arms (issue 6): Serial2R (Campos-Caldera et al. 2017) with its closed phase, Teachbot (Ramírez Arias & Rubiano Fonseca 2012).

Layers: round trips and finite differences on the kinematics; structural properties
of the dynamics (SPD, skew symmetry, energy); the absolute-angle formulation of the
paper against the motor-angle model; the closed chain (D R = 0, KKT consistency,
constraint drift); and an independent reference, roboticstoolbox-python, for direct
kinematics, Jacobian and inverse dynamics (rne) of both arms.
"""
import math

import numpy as np
import pytest

from robot_models.base import ConfigError, ModelInputError
from robot_models.control import Reference, make_controller
from robot_models.description import load_description
from robot_models.integrators import rk4_stepper
from robot_models.serial_arms import (ClosedChain, GraspTask, Serial2R, Serial2RParams, Teachbot,
                                      TeachbotParams, simulate_grasp)
from robot_models.simulation import Plant, run_closed_loop
from robot_models.trajectories import make_trajectory

RNG_SEED = 20240606


@pytest.fixture(scope="module")
def s2():
    return Serial2R()


@pytest.fixture(scope="module")
def s2i():
    """Non-default parameters so that every term (inertias, lc != l/2, friction) is exercised."""
    return Serial2R(Serial2RParams(lc1=0.17, lc2=0.23, I1=0.011, I2=0.027, fv_pos=[0.2, 0.1],
                                   fv_neg=[0.2, 0.1], fc_pos=[0.3, 0.2], fc_neg=[0.3, 0.2]))


@pytest.fixture(scope="module")
def tb():
    return Teachbot()


def _rng():
    return np.random.default_rng(RNG_SEED)


def _s2_configs(n, rng, margin=0.2):
    out = []
    while len(out) < n:
        q = rng.uniform(-math.pi, math.pi, 2)
        if abs(math.sin(q[1])) > margin:
            out.append(q)
    return out


def _tb_configs(model, n, rng, margin=0.2):
    out = []
    while len(out) < n:
        q = rng.uniform(-math.pi, math.pi, 3)
        st = model.state_from_joints(q, np.zeros(3))
        if st.ok and st.min_margin > margin:
            out.append(q)
    return out


def _fd(f, x, h=1e-6):
    """Central-difference Jacobian of f at x (columns = d f / d x_k)."""
    cols = []
    for k in range(x.shape[0]):
        e = np.zeros_like(x)
        e[k] = h
        cols.append((np.asarray(f(x + e)) - np.asarray(f(x - e))) / (2 * h))
    return np.stack(cols, axis=-1)


def _wrapped_close(a, b, tol):
    d = (np.asarray(a) - np.asarray(b) + np.pi) % (2 * np.pi) - np.pi
    return np.max(np.abs(d)) < tol


# ------------------------------------------------------------- Serial2R kinematics
def test_s2_ik_fk_round_trip_both_elbows(s2):
    rng = _rng()
    for _ in range(200):
        r = rng.uniform(0.02, 0.79)
        a = rng.uniform(-math.pi, math.pi)
        chi = r * np.array([math.cos(a), math.sin(a)])
        sols = s2.inverse_kinematics_all(chi)
        assert [s.mode for s in sols] == [(1,), (-1,)]
        for s in sols:
            assert s.success, s.reason
            assert np.allclose(s2.forward_kinematics(s.q).chi, chi, atol=1e-12)
            assert s2.mode_of(s.q) == s.mode
        assert not np.allclose(sols[0].q, sols[1].q)


def test_s2_fk_ik_round_trip_from_joints(s2):
    for q in _s2_configs(200, _rng(), margin=1e-3):
        fk = s2.forward_kinematics(q)
        ik = s2.inverse_kinematics(fk.chi, mode=fk.mode)
        assert ik.success
        assert _wrapped_close(ik.q, q, 1e-9)


def test_s2_elbow_minus_one_is_elbow_up_for_targets_ahead(s2):
    ik = s2.inverse_kinematics([0.55, 0.10], mode=(-1,))
    elbow = s2.params.l1 * np.array([math.cos(ik.q[0]), math.sin(ik.q[0])])
    assert elbow[1] > 0.10 + 0.2 and ik.q[1] < 0


def test_s2_unreachable_and_shoulder_axis_are_values(s2):
    for chi in ([0.81, 0.0], [0.5, 0.7], [0.0, 0.0]):
        res = s2.inverse_kinematics(chi)
        assert not res.success and res.reason.startswith("unreachable") and res.q is None
        st = s2.state_from_pose(chi, [0.0, 0.0])
        assert not st.ok and "unreachable" in st.reason
    assert "shoulder axis" in s2.inverse_kinematics([0.0, 0.0]).reason


def test_s2_boundary_is_singular_with_named_margin(s2):
    st = s2.state_from_pose([0.8, 0.0], [0.0, 0.0])        # fully stretched: reachable, singular
    assert not st.ok and "sin_q2" in st.reason
    st = s2.state_from_joints([0.3, 0.0], [0.0, 0.0])
    assert not st.ok and st.margins["sin_q2"] == 0.0
    with pytest.raises(ModelInputError, match="sin_q2"):
        s2.inverse_velocity([0.3, 0.0], [0.1, 0.0])


def test_s2_jacobians_against_finite_differences(s2):
    rng = _rng()
    for q in _s2_configs(20, rng):
        qd = rng.normal(size=2)
        fk = lambda x: s2.forward_kinematics(x).chi   # noqa: E731
        assert np.allclose(s2.analytic_jacobian(q), _fd(fk, q), atol=1e-9)
        Jdot_fd = (s2.analytic_jacobian(q + 1e-6 * qd) - s2.analytic_jacobian(q - 1e-6 * qd)) / 2e-6
        assert np.allclose(s2.jacobian_dot(q, qd), Jdot_fd, atol=1e-8)
        Sdot_fd = (s2.S(q + 1e-6 * qd) - s2.S(q - 1e-6 * qd)) / 2e-6
        assert np.allclose(s2.S_dot(q, qd), Sdot_fd, rtol=1e-6, atol=1e-6)
        assert np.allclose(s2.S(q) @ s2.analytic_jacobian(q), np.eye(2), atol=1e-12)
        th = s2.absolute_angles(q)
        assert np.allclose(s2.jacobian_absolute(th) @ s2.P, s2.analytic_jacobian(q), atol=1e-15)


def test_s2_velocity_and_acceleration_kinematics(s2):
    rng = _rng()
    for q in _s2_configs(10, rng):
        qd, qdd = rng.normal(size=(2, 2))
        chid = s2.forward_velocity(q, qd)
        chidd = s2.forward_acceleration(q, qd, qdd)
        h = 1e-5    # chi along q(t) = q + t qd + t^2/2 qdd
        fk = lambda t: s2.forward_kinematics(q + t * qd + 0.5 * t * t * qdd).chi   # noqa: E731
        assert np.allclose(chid, (fk(h) - fk(-h)) / (2 * h), atol=1e-8)
        assert np.allclose(chidd, (fk(h) - 2 * fk(0.0) + fk(-h)) / h ** 2, atol=1e-4)
        assert np.allclose(s2.inverse_velocity(q, chid), qd, atol=1e-12)
        assert np.allclose(s2.inverse_acceleration(q, qd, chidd), qdd, atol=1e-10)
        st = s2.state_from_pose(s2.forward_kinematics(q).chi, chid, mode=s2.mode_of(q))
        assert st.ok and np.allclose(st.qd, qd, atol=1e-12) and _wrapped_close(st.q, q, 1e-10)


def test_s2_slider_crank_eqs_17_to_19(s2):
    for C in (0.1, 0.35, 0.55, 0.79):
        res = s2.slider_crank_inverse(C)                          # eqs. 18-19
        assert res.success
        assert np.allclose(s2.forward_kinematics(res.q).chi, [C, 0.0], atol=1e-12)
        assert _wrapped_close(res.q, s2.inverse_kinematics([C, 0.0]).q, 1e-9)
        th1 = s2.absolute_angles(res.q)[0]
        assert s2.slider_crank_position(th1) == pytest.approx(C, abs=1e-12)   # eq. 17
    assert not s2.slider_crank_inverse(0.81).success
    with pytest.raises(ModelInputError, match="cannot reach"):
        s2.slider_crank_position(1.4, height=-0.5)


def test_s2_dls_inverse_converges_and_reports(s2):
    target = np.array([0.5, 0.3])
    res = s2.inverse_kinematics_numeric(target, q0=s2.home())
    assert res.success and res.residual < 1e-12 and 0 < res.iterations < 30
    assert np.allclose(s2.forward_kinematics(res.q).chi, target, atol=1e-12)
    bad = s2.inverse_kinematics_numeric([1.0, 0.5], q0=s2.home(), max_iter=60)
    assert not bad.success and bad.iterations == 60 and "did not converge" in bad.reason
    assert bad.residual == pytest.approx(math.hypot(1.0, 0.5) - 0.8, rel=1e-3)   # nearest point


# ---------------------------------------------------------------- Serial2R dynamics
def test_s2_mass_matrix_spd_skew_and_energy(s2, s2i):
    rng = _rng()
    for model in (s2, s2i):
        for q in _s2_configs(10, rng, margin=0.0):
            qd = rng.normal(size=2)
            M, C = model.M(q), model.C(q, qd)
            assert np.all(np.linalg.eigvalsh(M) > 0)
            Mdot = (model.M(q + 1e-6 * qd) - model.M(q - 1e-6 * qd)) / 2e-6
            N = Mdot - 2 * C
            assert np.allclose(N, -N.T, atol=1e-8)
            assert 0.5 * qd @ M @ qd == pytest.approx(model.kinetic_energy_links(q, qd), rel=1e-12)
            assert np.allclose(model.g(q), _fd(model.potential_energy, q), atol=1e-7)


def test_s2_pose_space_terms(s2i):
    rng = _rng()
    for q in _s2_configs(10, rng):
        qd = rng.normal(size=2)
        st = s2i.state_from_joints(q, qd)
        assert st.ok
        assert np.all(np.linalg.eigvalsh(st.Ms) > 0) and np.allclose(st.Ms, st.Ms.T, atol=1e-12)
        S, Sd = st.S, st.S_dot
        M, C, g = s2i.joint_space_terms(q, qd)
        assert np.allclose(st.Ms, S.T @ M @ S, atol=1e-10)
        assert np.allclose(st.Cs, S.T @ (M @ Sd + C @ S), atol=1e-10)
        assert np.allclose(st.gs, S.T @ g, atol=1e-10)
        # Ms_dot - 2 Cs skew along the motion
        h = 1e-6
        Msd = (s2i.state_from_joints(q + h * qd, qd).Ms - s2i.state_from_joints(q - h * qd, qd).Ms) / (2 * h)
        N = Msd - 2 * st.Cs
        assert np.allclose(N, -N.T, atol=1e-6 * max(1.0, np.abs(N).max()))
        assert s2i.kinetic_energy(q, qd) == pytest.approx(s2i.kinetic_energy_links(q, qd), rel=1e-10)


def test_s2_absolute_formulation_and_torque_mapping(s2i):
    """Paper's absolute angles (eqs. 24-29 corrected) vs the motor-angle model, and
    Q = (tau1 - tau2, tau2) from virtual work."""
    rng = _rng()
    P = s2i.P
    for q in _s2_configs(10, rng, margin=0.0):
        qd, qdd = rng.normal(size=(2, 2))
        th, thd, thdd = P @ q, P @ qd, P @ qdd
        Q = s2i.generalized_forces_absolute(th, thd, thdd)
        tau = s2i.inverse_dynamics(q, qd, qdd) - s2i.friction(qd)
        assert np.allclose(s2i.motor_torques(Q), tau, atol=1e-12)
        assert np.allclose(s2i.generalized_forces(tau), Q, atol=1e-12)
        assert tau @ qd == pytest.approx(Q @ thd, rel=1e-12, abs=1e-12)      # same power
        assert np.allclose(s2i.M(q), P.T @ s2i.M_absolute(th) @ P, atol=1e-14)
        assert np.allclose(s2i.C(q, qd), P.T @ s2i.C_absolute(th, thd) @ P, atol=1e-14)
        assert np.allclose(s2i.g(q), P.T @ s2i.g_absolute(th), atol=1e-13)
        # energy of the absolute form: 1/2 thd^T M_abs thd is the link-by-link energy
        assert 0.5 * thd @ s2i.M_absolute(th) @ thd == pytest.approx(s2i.kinetic_energy_links(q, qd), rel=1e-12)
    # the printed coupling 2 l1 lc2 cos(theta1 - theta2) (no m2) is not the kinetic energy
    p = s2i.params
    th = np.array([0.3, -0.4])
    printed = 2 * p.l1 * p.lc2 * math.cos(th[0] - th[1])
    assert abs(printed - s2i.M_absolute(th)[0, 1]) > 0.1


def _integrate_energy(model, q, qd, tau_fn, steps, dt, friction_free=True):
    step = rk4_stepper(model.accel_kernel)
    aux = model.sim_params(0.0)
    if friction_free:
        aux = aux.copy()
        n = model.n
        aux[-(4 * n + 1):-1] = 0.0          # friction block of sim_params
    E0 = model.energy(q, qd)
    work = 0.0
    for k in range(steps):
        tau = tau_fn(k * dt)
        code, q2, qd2 = step(q, qd, tau, aux, dt, 1)
        assert code == 0
        work += float(tau @ (q2 - q))       # exact work of a torque held over the step
        q, qd = q2, qd2
    return E0, model.energy(q, qd), work


@pytest.mark.parametrize("which", ["s2", "s2i", "tb"])
def test_energy_free_motion_and_with_torque(which, request):
    model = request.getfixturevalue(which)
    n = model.n
    q0 = model.home() + 0.1
    qd0 = np.linspace(0.5, -0.7, n)
    # 0.5 s of motion (the 2R arm falls through a large swing) at 0.1 ms steps; the RK4
    # energy error shrinks ~32x per halving of the step, i.e. it is integration error only
    E0, E1, _ = _integrate_energy(model, q0, qd0, lambda t: np.zeros(n), 5000, 1e-4)
    scale = abs(E0) + model.kinetic_energy_links(q0, qd0) + 1.0
    assert abs(E1 - E0) < 1e-8 * scale
    amp = np.array([3.0, -2.0, 1.0][:n]) * (10.0 if model.name == "serial2r" else 0.3)
    E0, E1, W = _integrate_energy(model, q0, qd0, lambda t: amp * math.cos(3 * t), 5000, 1e-4)
    assert abs(W) > 1e-3 * scale                       # the torque did real work
    assert (E1 - E0) == pytest.approx(W, rel=1e-7)


def test_s2_regressor_and_parameters(s2i):
    rng = _rng()
    theta = s2i.theta()
    assert theta.shape == (9,) and len(s2i.theta_names) == 9
    for q in _s2_configs(5, rng):
        qd = rng.normal(size=2)
        st = s2i.state_from_joints(q, qd)
        vr, ar = rng.normal(size=(2, 2))
        Y = s2i.regressor(st, vr, ar)
        expect = st.Ms @ ar + st.Cs @ vr + st.gs + s2i.pose_friction(st)
        assert np.allclose(Y @ theta, expect, atol=1e-10)
        Ms, Cs, gs = s2i.pose_terms_with(st, theta)
        assert np.allclose(Ms, st.Ms) and np.allclose(Cs, st.Cs) and np.allclose(gs, st.gs)


# ------------------------------------------------------------------ closed phase
def _closed_chain(model):
    contact = np.array([0.55, 0.0])
    return ClosedChain(model, contact, 0.10)


def _closed_configs(cc, n, rng):
    grasp = cc.model.inverse_kinematics(cc.contact + [0.0, cc.l3])
    base = grasp.q[0]
    th = cc.model.absolute_angles(grasp.q)
    assembly = cc.assembly_of([th[0], th[1], -math.pi / 2])
    out = []
    while len(out) < n:
        res = cc.position(base + rng.uniform(-0.3, 0.3), assembly)
        if res.success and cc.margin(res.rho) > 0.2:
            out.append(res.rho)
    return out


def test_closed_chain_constraint_and_R(s2i):
    cc = _closed_chain(s2i)
    rng = _rng()
    for qp in _closed_configs(cc, 10, rng):
        assert np.allclose(cc.constraint(qp), 0.0, atol=1e-13)
        D = cc.constraint_jacobian(qp)
        assert np.allclose(D, _fd(cc.constraint, qp), atol=1e-9)
        R = cc.R(qp)
        assert np.allclose(D @ R, 0.0, atol=1e-13) and R[0] == 1.0
        assert np.allclose(R, np.linalg.solve(cc.gamma(qp), [0.0, 0.0, 1.0]), atol=1e-12)   # eq. 33
        u = rng.normal()
        Rd_fd = (cc.R(qp + 1e-6 * R * u) - cc.R(qp - 1e-6 * R * u)) / 2e-6
        assert np.allclose(cc.R_dot(qp, u), Rd_fd, atol=1e-7)
        # R is the derivative of the position analysis d q'/d alpha
        h = 1e-6
        asm = cc.assembly_of(qp)
        assert np.allclose(cc.position(qp[0], asm).rho, qp, atol=1e-12)
        dq = (cc.position(qp[0] + h, asm).rho - cc.position(qp[0] - h, asm).rho) / (2 * h)
        assert np.allclose(dq, R, atol=1e-7)


def test_closed_chain_reduced_model_matches_kkt(s2i):
    """M*, C*, g* by projection (eqs. 34-36) give the same motion as the full
    constrained equations solved with Lagrange multipliers, and distribute() sets
    the normal contact force it is asked for."""
    cc = _closed_chain(s2i)
    rng = _rng()
    for qp in _closed_configs(cc, 10, rng):
        u = rng.normal()
        tau = rng.normal(size=2) * 5
        R, Rd = cc.R(qp), cc.R_dot(qp, u)
        Ms, Cs, gs = cc.reduced_terms(qp, u)
        M, C, g = cc.full_terms(qp, R * u)
        assert Ms == pytest.approx(R @ M @ R, rel=1e-12)
        assert gs == pytest.approx(R @ g, rel=1e-12, abs=1e-12)
        assert Ms > 0
        b = cc.input_map(qp)
        ud = (b @ tau - Cs * u - gs) / Ms
        qpdd, lam = cc.kkt_accelerations(qp, R * u, tau)
        assert np.allclose(qpdd, R * ud + Rd * u, atol=1e-9)
        for F in (0.0, 25.0, None):
            tau_d, lam_d = cc.distribute(qp, u, 1.7, F)
            qpdd, lam = cc.kkt_accelerations(qp, R * u, tau_d)
            assert np.allclose(qpdd, R * 1.7 + Rd * u, atol=1e-9)
            assert np.allclose(lam, lam_d, atol=1e-8)
            if F is not None:
                assert lam[1] == pytest.approx(F, abs=1e-9)
        tn, _ = cc.distribute(qp, u, 1.7, None)
        t0, _ = cc.distribute(qp, u, 1.7, 0.0)
        assert np.linalg.norm(tn) <= np.linalg.norm(t0) + 1e-12       # minimum norm


def test_closed_chain_simulation_keeps_constraint(s2i):
    cc = _closed_chain(s2i)
    grasp = s2i.absolute_angles(s2i.inverse_kinematics(cc.contact + [0.0, cc.l3]).q)
    qp = np.array([grasp[0], grasp[1], -math.pi / 2])     # tool hanging on the object
    asm = cc.assembly_of(qp)
    u = 0.0
    E0 = cc.energy(qp, u)
    worst_margin = 1.0
    # 0.2 s of free fall (tau = 0) about the pivot; after ~0.3 s the linkage reaches a dead
    # point where theta1 reverses and alpha = theta1 is no coordinate (see ClosedChain)
    for k in range(400):
        qp, u = cc.step(qp, u, np.zeros(2), 5e-4, 1)
        worst_margin = min(worst_margin, cc.margin(qp))
    assert worst_margin > 0.1              # the run stayed clear of the four-bar's dead points
    assert abs(u) > 0.1                    # and it really moved
    # RK4 truncation only; a wrong R (D R != 0) would drift by millimetres
    assert np.linalg.norm(cc.constraint(qp)) < 1e-9
    assert cc.assembly_of(qp) == asm
    assert _wrapped_close(qp, cc.position(qp[0], asm).rho, 1e-9)   # independent position analysis
    assert cc.energy(qp, u) == pytest.approx(E0, abs=1e-8 * (abs(E0) + 1))   # constraint does no work


def test_grasp_task_switches_phases(s2):
    task = GraspTask(open_time=1.0, settle_time=0.2, closed_time=1.0, hold_time=0.2, normal_force=0.0)
    rec = simulate_grasp(s2, task)
    s = rec.summary()
    assert set(np.unique(rec.phase)) == {0, 1}
    assert s["max_constraint_residual_m"] < 1e-10
    assert s["max_error_open_m"] < 1e-4 and s["max_error_closed_rad"] < 1e-3
    assert rec.impact_dv < 1e-6
    sel = rec.phase == 1
    # massless tool, zero normal force: the contact transmits nothing, so the closed-phase
    # torques are the open-arm inverse dynamics of the same motion
    assert np.allclose(rec.lam[sel], 0.0, atol=1e-9)
    q = rec.q[sel]
    dt = task.dt
    qd = np.gradient(q, dt, axis=0)
    qdd = np.gradient(qd, dt, axis=0)
    tau_open = np.array([s2.inverse_dynamics(a, b, c) for a, b, c in zip(q, qd, qdd)])
    assert np.max(np.abs(tau_open[5:-5] - rec.tau[sel][5:-5])) < 0.05
    rec_f = simulate_grasp(s2, GraspTask(open_time=1.0, settle_time=0.2, closed_time=1.0, hold_time=0.2,
                                         normal_force=30.0))
    assert np.allclose(rec_f.lam[rec_f.phase == 1, 1], 30.0, atol=1e-9)


# -------------------------------------------------------------------- Teachbot
def test_tb_ik_all_four_branches_round_trip(tb):
    rng = _rng()
    p = tb.params
    count = 0
    while count < 100:
        chi = rng.uniform([-0.6, -0.6, -0.3], [0.6, 0.6, 0.9])
        dist = math.sqrt(chi[0] ** 2 + chi[1] ** 2 + (chi[2] - p.d1) ** 2)
        if dist > p.a2 + p.a3 + 1e-6 or dist < abs(p.a2 - p.a3) - 1e-6:
            assert not tb.inverse_kinematics(chi).success
            continue
        if not (abs(p.a2 - p.a3) + 0.01 < dist < p.a2 + p.a3 - 0.01):
            continue                        # too near the boundary for a 1e-12 round trip
        count += 1
        sols = tb.inverse_kinematics_all(chi)
        assert len(sols) == 4
        for s in sols:
            assert s.success, s.reason
            assert np.allclose(tb.forward_kinematics(s.q).chi, chi, atol=1e-12)
            assert tb.mode_of(s.q) == s.mode
        assert len({tuple(np.round(s.q, 9)) for s in sols}) == 4


def test_tb_fk_ik_round_trip_from_joints(tb):
    for q in _tb_configs(tb, 100, _rng(), margin=1e-3):
        fk = tb.forward_kinematics(q)
        ik = tb.inverse_kinematics(fk.chi, mode=fk.mode)
        assert ik.success and _wrapped_close(ik.q, q, 1e-8)


def test_tb_fk_is_the_product_of_the_dh_matrices(tb):
    for q in _tb_configs(tb, 10, _rng()):
        A = tb.dh_transforms(q)
        T = A[0] @ A[1] @ A[2]                                   # eq. 13
        assert np.allclose(T[:3, 3], tb.forward_kinematics(q).chi, atol=1e-14)
        c1, s1 = math.cos(q[0]), math.sin(q[0])                  # eqs. 9-11 as printed (SI)
        c2, s2, c3, s3 = math.cos(q[1]), math.sin(q[1]), math.cos(q[2]), math.sin(q[2])
        px = 0.30226 * c1 * c2 + 0.285 * c1 * c2 * c3 - 0.285 * c1 * s2 * s3
        py = 0.30226 * c2 * s1 + 0.285 * c2 * c3 * s1 - 0.285 * s1 * s2 * s3
        pz = 0.30226 * s2 + 0.285 * c2 * s3 + 0.285 * c3 * s2 + 0.28616
        assert np.allclose([px, py, pz], tb.forward_kinematics(q).chi, atol=1e-14)


def test_tb_half_angle_form_eq_41_with_corrected_constants(tb):
    """The paper's u = tan(theta2 / 2) route (eqs. 30-41) with c = (a^2 + b^2 + a2^2 - a3^2)
    / (2 a2) and eq. 32 as a cos + b sin = c gives the same theta2 pair as the kernel."""
    p = tb.params
    for q in _tb_configs(tb, 20, _rng()):
        chi = tb.forward_kinematics(q).chi
        t1 = math.atan2(chi[1], chi[0])
        a = chi[0] * math.cos(t1) + chi[1] * math.sin(t1)
        b = chi[2] - p.d1
        c = (a * a + b * b + p.a2 ** 2 - p.a3 ** 2) / (2 * p.a2)
        assert (a * a + b * b + 10136.0876e-6) / 0.60452 == pytest.approx(c, rel=1e-6)   # eq. 31 in m
        roots = [2 * math.atan((b + s * math.sqrt(a * a + b * b - c * c)) / (a + c)) for s in (1, -1)]
        ours = [tb.inverse_kinematics(chi, mode=(1, e)).q[1] for e in (-1, 1)]
        assert _wrapped_close(sorted(roots), sorted(ours), 1e-9)


def test_tb_unreachable_and_axis(tb):
    for chi in ([0.0, 0.0, 0.28616], [0.7, 0.0, 0.3], [0.0, 0.0, 0.9]):
        res = tb.inverse_kinematics(chi)
        assert not res.success and res.reason.startswith("unreachable") and res.q is None
        assert not tb.state_from_pose(chi, np.zeros(3)).ok
    res = tb.inverse_kinematics([0.0, 0.0, 0.6], theta1_on_axis=0.4)
    assert res.success and "base axis" in res.reason and res.q[0] == pytest.approx(0.4, abs=1e-15)
    assert np.allclose(tb.forward_kinematics(res.q).chi, [0, 0, 0.6], atol=1e-12)
    st = tb.state_from_joints(res.q, np.zeros(3))
    assert not st.ok and "reach" in st.reason


def test_tb_jacobians_against_finite_differences(tb):
    rng = _rng()
    for q in _tb_configs(tb, 15, rng):
        qd = rng.normal(size=3)
        fk = lambda x: tb.forward_kinematics(x).chi   # noqa: E731
        assert np.allclose(tb.analytic_jacobian(q), _fd(fk, q), atol=1e-9)
        Jdot_fd = (tb.analytic_jacobian(q + 1e-6 * qd) - tb.analytic_jacobian(q - 1e-6 * qd)) / 2e-6
        assert np.allclose(tb.jacobian_dot(q, qd), Jdot_fd, atol=1e-8)
        S = tb.S(q)
        assert np.allclose(S @ tb.analytic_jacobian(q), np.eye(3), atol=1e-11)
        Sdot_fd = (tb.S(q + 1e-6 * qd) - tb.S(q - 1e-6 * qd)) / 2e-6
        assert np.allclose(tb.S_dot(q, qd), Sdot_fd, rtol=1e-6, atol=1e-6)


def test_tb_dynamics_structure(tb):
    rng = _rng()
    for q in _tb_configs(tb, 10, rng):
        qd = rng.normal(size=3)
        M, C = tb.M(q), tb.C(q, qd)
        assert np.all(np.linalg.eigvalsh(M) > 0)
        Mdot = (tb.M(q + 1e-6 * qd) - tb.M(q - 1e-6 * qd)) / 2e-6
        N = Mdot - 2 * C
        assert np.allclose(N, -N.T, atol=1e-9)
        assert 0.5 * qd @ M @ qd == pytest.approx(tb.kinetic_energy_links(q, qd), rel=1e-12)
        assert np.allclose(tb.g(q), _fd(tb.potential_energy, q), atol=1e-8)
        st = tb.state_from_joints(q, qd)
        assert np.all(np.linalg.eigvalsh(st.Ms) > 0)
        h = 1e-6
        Msd = (tb.state_from_joints(q + h * qd, qd).Ms - tb.state_from_joints(q - h * qd, qd).Ms) / (2 * h)
        N = Msd - 2 * st.Cs
        assert np.allclose(N, -N.T, atol=1e-6 * max(1.0, np.abs(N).max()))


def test_tb_dls_inverse(tb):
    target = np.array([0.3, 0.25, 0.45])
    res = tb.inverse_kinematics_numeric(target, q0=tb.home())
    assert res.success and res.residual < 1e-12 and 0 < res.iterations < 30
    assert np.allclose(tb.forward_kinematics(res.q).chi, target, atol=1e-12)
    # start at the stretched (singular) arm: the damping keeps the steps bounded
    res = tb.inverse_kinematics_numeric(target, q0=[0.0, 0.3, 0.0])
    assert res.success and res.residual < 1e-12
    bad = tb.inverse_kinematics_numeric([0.8, 0.3, 0.9], q0=tb.home(), max_iter=80)
    assert not bad.success and bad.residual > 0.1 and "did not converge" in bad.reason


# --------------------------------------------------------- independent reference
def _rtb():
    import roboticstoolbox as rtb      # test dependency, pinned in requirements.txt
    return rtb


def _rtb_serial2r(model):
    rtb = _rtb()
    p = model.params
    links = [rtb.RevoluteDH(a=p.l1, m=p.m1, r=[p.lc1 - p.l1, 0, 0], I=[0, 0, p.I1]),
             rtb.RevoluteDH(a=p.l2, m=p.m2, r=[p.lc2 - p.l2, 0, 0], I=[0, 0, p.I2])]
    return rtb.DHRobot(links, gravity=[0, -p.gravity, 0], name="serial2r")


def _rtb_teachbot(model):
    rtb = _rtb()
    p = model.params
    # Table 1 DH; link 1's mass (any, CoM on the base axis) must not matter
    links = [rtb.RevoluteDH(d=p.d1, a=0.0, alpha=math.pi / 2, m=1.3, r=[0, -0.1, 0], I=[0.0, p.I1, 0.0]),
             rtb.RevoluteDH(a=p.a2, m=p.m2, r=[p.lc2 - p.a2, 0, 0], I=[p.Ixx2, p.Iyy2, p.Izz2]),
             rtb.RevoluteDH(a=p.a3, m=p.m3, r=[p.lc3 - p.a3, 0, 0], I=[p.Ixx3, p.Iyy3, p.Izz3])]
    return rtb.DHRobot(links, gravity=[0, 0, -p.gravity], name="teachbot")


@pytest.mark.parametrize("which", ["s2", "s2i"])
def test_serial2r_against_roboticstoolbox(which, request):
    model = request.getfixturevalue(which)
    robot = _rtb_serial2r(model)
    rng = _rng()
    worst = 0.0
    for q in _s2_configs(25, rng, margin=0.0):
        qd, qdd = rng.normal(size=(2, 2))
        worst = max(worst, np.abs(robot.fkine(q).t[:2] - model.forward_kinematics(q).chi).max(),
                    np.abs(robot.jacob0(q)[:2] - model.analytic_jacobian(q)).max())
        tau = model.inverse_dynamics(q, qd, qdd) - model.friction(qd)
        worst = max(worst, np.abs(robot.rne(q, qd, qdd) - tau).max())
    assert worst < 1e-9


def test_teachbot_against_roboticstoolbox(tb):
    robot = _rtb_teachbot(tb)
    rng = _rng()
    worst = 0.0
    for q in rng.uniform(-math.pi, math.pi, (25, 3)):
        qd, qdd = rng.normal(size=(2, 3))
        worst = max(worst, np.abs(robot.fkine(q).t - tb.forward_kinematics(q).chi).max(),
                    np.abs(robot.jacob0(q)[:3] - tb.analytic_jacobian(q)).max(),
                    np.abs(robot.rne(q, qd, qdd) - tb.inverse_dynamics(q, qd, qdd)).max())
    assert worst < 1e-9


# ------------------------------------------------ bad input, configuration, control
@pytest.mark.parametrize("which", ["s2", "tb"])
def test_bad_input_names_the_problem(which, request):
    model = request.getfixturevalue(which)
    n = model.n
    bad = np.full(n, 0.1)
    bad[0] = np.nan
    with pytest.raises(ModelInputError, match="q: contains NaN"):
        model.state_from_joints(bad, np.zeros(n))
    with pytest.raises(ModelInputError, match="q_dot: expected shape"):
        model.state_from_joints(model.home(), np.zeros(n + 1))
    with pytest.raises(ModelInputError, match="chi: contains NaN"):
        model.inverse_kinematics(bad)
    with pytest.raises(ModelInputError, match="chi_dot: contains NaN"):
        model.state_from_pose(model.forward_kinematics(model.home()).chi, bad)
    with pytest.raises(ModelInputError, match="tau"):
        model.joint_acceleration(model.home(), np.zeros(n), [1.0] * (n + 1))
    with pytest.raises(ModelInputError, match="working_mode"):
        model.inverse_kinematics(model.forward_kinematics(model.home()).chi, mode=(0,) * len(model.working_mode))
    with pytest.raises(ModelInputError, match="q: expected shape"):
        model.forward_kinematics(np.zeros((n, 1)))


def test_configuration_errors_name_the_key():
    with pytest.raises(ConfigError, match="unknown keys.*'l3'"):
        Serial2R.from_config({"model": {"l3": 1.0}})
    with pytest.raises(ConfigError, match="model.m1"):
        Serial2R.from_config({"model": {"m1": -1.0}})
    with pytest.raises(ConfigError, match="working_mode"):
        Serial2R.from_config({"kinematics": {"working_mode": [2]}})
    with pytest.raises(ConfigError, match="working_mode"):
        Serial2R.from_config({"kinematics": {"working_mode": -1}})
    with pytest.raises(ConfigError, match="kinematics.singularity_margin"):
        Teachbot.from_config({"kinematics": {"singularity_margin": "big"}})
    with pytest.raises(ConfigError, match="home_q"):
        Teachbot.from_config({"kinematics": {"home_q": [0.0, 1.0]}})
    with pytest.raises(ConfigError, match="kinematics.tool_length"):
        Serial2R.from_config({"kinematics": {"tool_length": 0.0}})
    with pytest.raises(ConfigError, match="model.fv_pos"):
        Teachbot.from_config({"model": {"fv_pos": [0.0, 0.0]}})
    with pytest.raises(ConfigError, match="unknown keys"):
        Teachbot.from_config({"kinematics": {"elbow": 1}})
    with pytest.raises(ConfigError, match="model.Izz3"):
        Teachbot(TeachbotParams(Izz3=0.0))


@pytest.mark.parametrize("robot", ["serial2r", "teachbot"])
def test_descriptions_load_and_trajectories_are_inside_the_workspace(robot):
    d = load_description(robot)
    model = d.model
    traj = make_trajectory(d.trajectory, model.n)
    summary = traj.validate(model)
    assert summary["min_margin"] > model.singularity_margin
    assert np.allclose(model.forward_kinematics(d.initial_q).chi, traj.sample(0.0)[0], atol=1e-9)
    assert model.mode_of(d.initial_q) == model.working_mode
    assert d.chain is not None and [a.joint for a in d.chain.actuators] == list(model.joint_names)
    laws = {"pd", "pid", "pd_precompensation", "pd_plus", "pd_compensation", "computed_torque"}
    assert laws <= set(d.gains)
    assert ("adaptive" in d.gains) == (model.regressor_kernel is not None)
    for name in d.gains:
        make_controller(name, model, d.gains_for(name))


def test_teachbot_computed_torque_tracks_in_python_loop(tb):
    d = load_description("teachbot")
    traj = make_trajectory(d.trajectory, 3)
    ctrl = make_controller("computed_torque", tb, d.gains_for("computed_torque"))
    plant = Plant(tb, d.initial_q)
    dt, worst = 1e-3, 0.0
    for k in range(1500):
        st = tb.state_from_joints(plant.q, plant.qd)
        out = ctrl.compute(st, Reference(*traj.sample(k * dt)), dt)
        assert out.ok
        worst = max(worst, float(np.linalg.norm(out.error)))
        plant.step(out.tau, dt)
    assert worst < 1e-5


def test_serial2r_closed_loop_in_the_compiled_engine():
    d = load_description("serial2r")
    traj = make_trajectory(d.trajectory, 2)
    res = {}
    for name in ("pd", "computed_torque"):
        ctrl = make_controller(name, d.model, d.gains_for(name))
        rec = run_closed_loop(d.model, ctrl, traj, duration=2.0, q0=d.initial_q)
        assert rec.ok and rec.control_failures == 0
        res[name] = np.sqrt(np.mean(np.sum((rec.chi_d - rec.chi) ** 2, axis=1)))
    # PD has no gravity compensation: it sags by about |gs| / kp; computed torque does not
    assert 1e-3 < res["pd"] < 5e-3 and res["computed_torque"] < 1e-5
