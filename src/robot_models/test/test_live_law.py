"""Changing the law while it runs (robot_models.control.live), on the closed-loop
simulation of the lockstep stack (robot_models.simulation.live_loop)."""
import numpy as np
import pytest

from robot_models.base import ConfigError
from robot_models.control import Reference, make_controller
from robot_models.control.live import LiveLaw
from robot_models.description import load_description
from robot_models.simulate import build_run
from robot_models.simulation import run_closed_loop
from robot_models.simulation.live_loop import run_with_changes

DESC = load_description("fivebar")
CHAIN = ("pd", "computed_torque", "adaptive", "pid")


def test_without_changes_the_loop_is_the_compiled_simulation():
    ctrl, traj, kw = build_run(DESC, "pid", 0.5, True, 0)
    ref = run_closed_loop(DESC.model, ctrl, traj, **kw)
    ctrl, traj, kw = build_run(DESC, "pid", 0.5, True, 0)
    got = run_with_changes(DESC, ctrl, traj, kw, {})
    np.testing.assert_array_equal(got["tau_applied"], ref.tau_applied)


def _state_and_reference():
    m = DESC.model
    st = m.state_from_joints(m.home() + 0.01, np.array([0.2, -0.1]))
    return st, Reference(st.chi + np.array([1e-3, -2e-3]), np.array([0.01, 0.02]), np.zeros(2))


def test_a_change_takes_effect_at_the_swap_and_not_earlier():
    st, ref = _state_and_reference()
    live = LiveLaw(make_controller("pid", DESC.model, DESC.gains_for("pid")))
    before = live.ctrl.compute(st, ref, 1e-3).tau.copy()
    z = live.ctrl.z.copy()
    assert np.any(z != 0)
    gains = dict(DESC.gains_for("pid"), kp=[1000.0, 1000.0])
    live.request(live.prepare("pid", gains), "gains.kp")
    old = live.ctrl
    assert live.ctrl is old and live.ctrl.gains["kp"] == [525, 525]      # requested, not in use
    old_again = make_controller("pid", DESC.model, DESC.gains_for("pid"))
    old_again.z[:] = z
    new_again = make_controller("pid", DESC.model, gains)
    new_again.z[:] = z
    assert live.swap()[1] == ["gains.kp"] and live.swap() is None
    tau = live.ctrl.compute(st, ref, 1e-3).tau
    # the same law, new gains: the integral goes on, the effort is the new gains' at the same state
    np.testing.assert_array_equal(tau, new_again.compute(st, ref, 1e-3).tau)
    assert not np.allclose(tau, old_again.compute(st, ref, 1e-3).tau)
    assert not np.array_equal(tau, before)


def test_a_refused_change_leaves_the_law_as_it_was():
    live = LiveLaw(make_controller("pid", DESC.model, DESC.gains_for("pid")))
    ctrl, gains = live.ctrl, dict(live.ctrl.gains)
    K = live.ctrl.K.copy()
    for name, change, match in (("pid", {"kp": [-1.0, 5.0]}, "kp: must be positive definite"),
                                ("pid", {"kp": [1.0, 2.0, 3.0]}, "kp: expected a scalar, 2 diagonal"),
                                ("pid", {"ki": [[1.0, 2.0], [0.0, 1.0]]}, "ki: must be symmetric"),
                                ("pdx", {}, "unknown controller 'pdx'")):
        with pytest.raises(ConfigError, match=match):
            live.prepare(name, dict(DESC.gains_for("pid"), **change))
    assert live.pending is None and live.swap() is None
    assert live.ctrl is ctrl and live.ctrl.gains == gains and np.array_equal(live.ctrl.K, K)


def test_switching_back_to_a_law_starts_it_from_its_initial_state():
    st, ref = _state_and_reference()
    live = LiveLaw(make_controller("adaptive", DESC.model, DESC.gains_for("adaptive")))
    for _ in range(50):
        live.ctrl.compute(st, ref, 1e-3)
    assert not np.array_equal(live.ctrl.theta, live.ctrl.theta0)
    for name in ("pid", "adaptive"):
        live.request(live.prepare(name, DESC.gains_for(name)), name)
        live.swap()
    np.testing.assert_array_equal(live.ctrl.theta, live.ctrl.theta0)
    # new gains of the same law keep the estimate; a new theta0 restarts it
    for _ in range(50):
        live.ctrl.compute(st, ref, 1e-3)
    theta = live.ctrl.theta.copy()
    live.request(live.prepare("adaptive", dict(DESC.gains_for("adaptive"), kd=[6.0, 6.0])), "kd")
    live.swap()
    np.testing.assert_array_equal(live.ctrl.theta, theta)
    theta0 = live.ctrl.theta0 * 1.1
    live.request(live.prepare("adaptive", dict(DESC.gains_for("adaptive"), theta0=theta0.tolist())), "theta0")
    live.swap()
    np.testing.assert_array_equal(live.ctrl.theta, theta0)


def _max_error_mm(e):
    return float(1e3 * np.linalg.norm(e, axis=1).max())


def test_the_switch_chain_keeps_tracking_and_jumps_by_the_difference_of_the_laws():
    """pd -> computed_torque -> adaptive -> pid at 1, 2 and 3 s of a 4 s run.

    At each switch sample the effort is the new law's at the measured state from its
    initial internal state (PID's integral zero, the estimate at theta0), so the jump from
    what the old law gives there is exactly the difference of the two laws at that state.
    Bound on the tracking: over each segment, the new law's pose error stays within 1.1 x
    the largest error the same law has over the same 4 s run alone from t = 0: a switched-to
    law starts as it starts at t = 0 (its initial state, near the path), only from a
    non-zero error of at most the previous law's (~1 mm); 10 % for that."""
    duration, at = 4.0, (1000, 2000, 3000)
    ctrl, traj, kw = build_run(DESC, CHAIN[0], duration, True, 0)
    changes = {k: (name, DESC.gains_for(name)) for k, name in zip(at, CHAIN[1:])}
    run = run_with_changes(DESC, ctrl, traj, kw, changes)
    tau = run["tau_cmd"]
    lines = []
    for k, (old_name, new_name) in zip(at, zip(CHAIN, CHAIN[1:])):
        old_tau, new_tau, st, ref = run["switches"][k]
        assert np.all(np.isfinite(tau))
        # what the switch sample sent: a fresh law's effort at that state (its initial state)
        fresh = make_controller(new_name, DESC.model, DESC.gains_for(new_name), DESC.chain.effort_limit)
        np.testing.assert_array_equal(tau[k], fresh.compute(st, ref, kw["dt"]).tau)
        np.testing.assert_array_equal(tau[k], new_tau)
        jump = float(np.abs(tau[k] - tau[k - 1]).max())
        diff = float(np.abs(new_tau - old_tau).max())
        # the jump is the difference of the two laws at that state plus the old law's own
        # change over one sample (measured next to the switch), nothing else
        own = float(np.abs(old_tau - tau[k - 1]).max())
        assert jump <= diff + own + 1e-12
        lines.append(f"{old_name} -> {new_name} at sample {k}: effort jump {jump:.4f} N*m, laws differ by "
                     f"{diff:.4f} N*m at that state, the old law's own step {own:.4f} N*m")
    seg = list(zip((0,) + at, at + (len(tau),)))
    for (a, b), name in zip(seg, CHAIN):
        c, tr, kw3 = build_run(DESC, name, duration, True, 0)
        alone = run_closed_loop(DESC.model, c, tr, **kw3)
        bound = 1.1 * _max_error_mm(alone.chi_d - alone.chi)
        got = _max_error_mm(run["error"][a:b])
        lines.append(f"{name} over samples {a}-{b - 1}: max pose error {got:.4f} mm (bound {bound:.4f} mm)")
        assert got <= bound, (name, got, bound)
    print("\n".join(lines))
