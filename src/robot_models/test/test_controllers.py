"""The seven pose-space laws against their equations, written out here in numpy."""
import numpy as np
import pytest

from robot_models.base import ConfigError
from robot_models.control import CONTROLLER_ORDER, Reference, gain_matrix, make_controller
from robot_models.description import load_description

DESC = load_description("fivebar")
MODEL = DESC.model
DT = 1e-3


@pytest.fixture
def sample():
    st = MODEL.state_from_joints([0.1, 1.4], [0.3, -0.2])
    ref = Reference(np.array([0.03, 0.13]), np.array([0.01, -0.02]), np.array([0.05, 0.1]))
    e = ref.chi - st.chi
    ed = ref.chi_dot - st.chi_dot
    return st, ref, e, ed


def ctrl(name, **over):
    gains = DESC.gains_for(name)
    gains.update(over)
    return make_controller(name, MODEL, gains)


def test_pd(sample):
    st, ref, e, ed = sample
    c = ctrl("pd")
    out = c.compute(st, ref, DT)
    F = c.Kp @ e + c.Kv @ ed
    np.testing.assert_allclose(out.force, F, rtol=1e-13)
    np.testing.assert_allclose(out.tau, st.J_A.T @ F, rtol=1e-13)
    np.testing.assert_allclose(out.error, e)
    np.testing.assert_allclose(out.error_dot, ed)


def test_pid_integral_clamp_and_conditional_integration(sample):
    st, ref, e, ed = sample
    c = ctrl("pid", integral_limit=[1e-4, 1e-4])
    out = c.compute(st, ref, DT)
    np.testing.assert_allclose(out.force, c.Kp @ e + c.Kv @ ed)       # integral starts at zero
    np.testing.assert_allclose(c.integral, e * DT)
    c.compute(st, ref, DT)
    out3 = c.compute(st, ref, DT)
    np.testing.assert_allclose(out3.force, c.Kp @ e + c.Kv @ ed + c.K[2] @ (2 * e * DT))
    for _ in range(100):
        c.compute(st, ref, DT)
    np.testing.assert_allclose(np.abs(c.integral), 1e-4)              # clamped
    # saturated output: the integral is frozen
    sat = make_controller("pid", MODEL, DESC.gains_for("pid"), effort_limit=[1e-3, 1e-3])
    o = sat.compute(st, ref, DT)
    assert o.saturated.all() and np.all(np.abs(o.tau) <= 1e-3)
    np.testing.assert_allclose(sat.integral, 0.0)
    c.reset()
    np.testing.assert_allclose(c.integral, 0.0)


def test_pd_precompensation_uses_the_desired_motion(sample):
    st, ref, e, ed = sample
    c = ctrl("pd_precompensation")
    d = MODEL.state_from_pose(ref.chi, ref.chi_dot)
    F = c.Kp @ e + c.Kv @ ed + d.Ms @ ref.chi_ddot + d.Cs @ ref.chi_dot + d.gs
    out = c.compute(st, ref, DT)
    np.testing.assert_allclose(out.force, F, rtol=1e-12)
    # and it differs from PD+ (model at the measured state)
    assert not np.allclose(out.force, ctrl("pd_plus").compute(st, ref, DT).force, rtol=1e-9)


def test_pd_plus(sample):
    st, ref, e, ed = sample
    c = ctrl("pd_plus")
    F = c.Kp @ e + c.Kv @ ed + st.Ms @ ref.chi_ddot + st.Cs @ ref.chi_dot + st.gs
    np.testing.assert_allclose(c.compute(st, ref, DT).force, F, rtol=1e-12)


def test_pd_compensation(sample):
    st, ref, e, ed = sample
    c = ctrl("pd_compensation")
    Lam = np.linalg.solve(c.Kv, c.Kp)
    F = (c.Kp @ e + c.Kv @ ed + st.Ms @ (ref.chi_ddot + Lam @ ed) + st.Cs @ (ref.chi_dot + Lam @ e) + st.gs)
    np.testing.assert_allclose(c.compute(st, ref, DT).force, F, rtol=1e-12)


def test_computed_torque_uses_measured_velocity_in_the_coriolis_term(sample):
    st, ref, e, ed = sample
    c = ctrl("computed_torque")
    F = st.Ms @ (ref.chi_ddot + c.Kv @ ed + c.Kp @ e) + st.Cs @ st.chi_dot + st.gs
    np.testing.assert_allclose(c.compute(st, ref, DT).force, F, rtol=1e-12)


def test_adaptive_slotine_li(sample):
    st, ref, e, ed = sample
    c = ctrl("adaptive")
    Lam, Kd = c.Lam, c.Kd
    chid_r = ref.chi_dot + Lam @ e
    chidd_r = ref.chi_ddot + Lam @ ed
    s = ed + Lam @ e
    Y = MODEL.regressor(st, chid_r, chidd_r)
    th0 = MODEL.theta()
    out = c.compute(st, ref, DT)
    np.testing.assert_allclose(out.force, Y @ th0 + Kd @ s, rtol=1e-12)
    np.testing.assert_allclose(c.theta_hat, np.maximum(th0 + DT * c.Gamma @ Y.T @ s, 0.0), rtol=1e-12)
    c.reset()
    np.testing.assert_allclose(c.theta_hat, th0)
    # with the nominal estimate the model part equals the model's own terms + friction
    fs = st.J_A_inv.T @ np.array([th0[6] * st.qd[0] + th0[8] * np.sign(st.qd[0]),
                                  th0[7] * st.qd[1] + th0[9] * np.sign(st.qd[1])])
    np.testing.assert_allclose(Y @ th0, st.Ms @ chidd_r + st.Cs @ chid_r + fs, rtol=1e-10)


def test_adaptive_estimate_is_projected_onto_its_box(sample):
    st, ref, _, _ = sample
    c = ctrl("adaptive", theta_min=0.0, theta0=np.zeros(10), gamma=np.full(10, 1e3))
    for _ in range(20):
        c.compute(st, ref, DT)
    assert np.all(c.theta_hat >= 0.0) and np.all(np.isfinite(c.theta_hat))


def test_every_controller_output_is_finite_and_mapped_by_JA_transpose(sample):
    st, ref, _, _ = sample
    for name in CONTROLLER_ORDER:
        out = ctrl(name).compute(st, ref, DT)
        assert out.ok and np.all(np.isfinite(out.tau))
        np.testing.assert_allclose(out.tau, st.J_A.T @ out.force, rtol=1e-12)


def test_singular_and_near_singular_states_give_no_effort(sample):
    _, ref, _, _ = sample
    singular = MODEL.state_at([0.3, 1.2, 0.0, 1.0], np.zeros(2))
    near = MODEL.state_at([0.3, 1.2, 0.01, 1.0], np.zeros(2))       # |sin beta1| = 0.01
    assert not singular.ok and near.ok
    for name in CONTROLLER_ORDER:
        for st in (singular, near):
            out = ctrl(name).compute(st, ref, DT)
            assert not out.ok and np.all(out.tau == 0.0)
            assert "singular" in out.reason


def test_precompensation_refuses_an_unreachable_desired_pose(sample):
    st, _, _, _ = sample
    bad = Reference(np.array([0.0, 0.5]), np.zeros(2), np.zeros(2))
    out = ctrl("pd_precompensation").compute(st, bad, DT)
    assert not out.ok and "desired pose unusable: unreachable" in out.reason and np.all(out.tau == 0)


@pytest.mark.parametrize("value,match", [
    ([[1.0, 2.0], [0.0, 1.0]], "symmetric"),
    ([-1.0, 5.0], "positive definite"),
    ([1.0, np.nan], "NaN"),
    ([1.0, 2.0, 3.0], "shape"),
    ("abc", "not numeric"),
])
def test_bad_gains_name_the_key(value, match):
    with pytest.raises(ConfigError, match=f"controllers.pd.kp.*{match}"):
        make_controller("pd", MODEL, {"kp": value, "kv": [13, 13]})


def test_unknown_controller_and_keys():
    with pytest.raises(ConfigError, match="unknown controller 'pdd'.*computed_torque"):
        make_controller("pdd", MODEL, {})
    with pytest.raises(ConfigError, match="missing gains"):
        make_controller("pd", MODEL, {"kp": 1.0})
    with pytest.raises(ConfigError, match=r"unknown keys \['kx'\]"):
        make_controller("pd", MODEL, {"kp": 1.0, "kv": 1.0, "kx": 2})
    with pytest.raises(ConfigError, match="effort_limit"):
        make_controller("pd", MODEL, {"kp": 1.0, "kv": 1.0}, effort_limit=[1.0, -1.0])
    with pytest.raises(ConfigError, match="gamma"):
        make_controller("adaptive", MODEL, {"lambda": 70, "kd": 5, "gamma": np.ones(3)})


def test_gain_matrix_forms():
    np.testing.assert_allclose(gain_matrix(2.0, 2, "k"), 2 * np.eye(2))
    np.testing.assert_allclose(gain_matrix([1, 3], 2, "k"), np.diag([1, 3]))
    full = [[2.0, 0.5], [0.5, 1.0]]
    np.testing.assert_allclose(gain_matrix(full, 2, "k"), full)


@pytest.mark.parametrize("name", CONTROLLER_ORDER)
@pytest.mark.parametrize("part", [0, 1, 2])
def test_a_non_finite_reference_is_refused_naming_it(sample, name, part):
    """NaN/Inf in chi_d, chi_dot_d or chi_ddot_d: zero effort, the reason names the part,
    and no internal state (integral, adaptive estimate) is advanced."""
    st, ref, _, _ = sample
    c = ctrl(name)
    internal0 = {k: v.copy() for k, v in c.internal_state().items()}
    buf = ref.buf.copy()
    buf[2 * part + 1] = np.nan if part != 1 else np.inf
    out = c.compute(st, Reference.from_buffer(buf), DT)
    label = ("chi_d", "chi_dot_d", "chi_ddot_d")[part]
    if name in ("pd", "pid") and part == 2:
        # these laws do not use the desired acceleration: the step succeeds, and stays finite
        assert out.ok and np.all(np.isfinite(out.tau)), out.reason
        return
    assert not out.ok and np.all(out.tau == 0.0)
    assert f"reference {label} contains NaN or Inf" in out.reason, out.reason
    for k, v in c.internal_state().items():
        np.testing.assert_array_equal(v, internal0[k])


@pytest.mark.parametrize("dt", [0.0, -1e-3, float("nan"), float("inf")])
def test_a_bad_sample_period_is_refused_naming_it(sample, dt):
    st, ref, _, _ = sample
    out = ctrl("pid").compute(st, ref, dt)
    assert not out.ok and np.all(out.tau == 0.0) and "sample period dt" in out.reason


@pytest.mark.parametrize("name", CONTROLLER_ORDER)
def test_adapt_false_freezes_the_internal_state_and_not_the_effort(sample, name):
    """A frozen law gives the effort of its current integral / estimate and leaves them
    as they are; unfrozen it goes on from there exactly as if the frozen steps had not
    happened."""
    st, ref, _, _ = sample
    live, frozen = ctrl(name), ctrl(name)
    for c in (live, frozen):
        c.compute(st, ref, DT)                     # some internal state to freeze
    before = {k: v.copy() for k, v in frozen.internal_state().items()}
    frozen.adapt = False
    for _ in range(5):
        out = frozen.compute(st, ref, DT)
        assert out.ok
        for k, v in frozen.internal_state().items():
            np.testing.assert_array_equal(v, before[k])
    expected = live.compute(st, ref, DT)           # the same step from the same internal state
    np.testing.assert_array_equal(out.tau, expected.tau)
    frozen.adapt = True
    frozen.compute(st, ref, DT)
    for k, v in frozen.internal_state().items():
        np.testing.assert_array_equal(v, live.internal_state()[k])
    if name in ("pid", "adaptive"):
        assert any(not np.array_equal(v, before[k]) for k, v in live.internal_state().items())
