"""The move from the measured state back onto the path after a pause."""
import numpy as np
import pytest

from pose_control.replan import Rejoin


def test_the_quintic_meets_both_ends_in_position_velocity_and_acceleration():
    p0, v0, a0 = np.array([0.01, -0.2]), np.array([0.03, 0.0]), np.array([0.0, 0.5])
    p1, v1, a1 = np.array([0.02, -0.19]), np.array([-0.04, 0.01]), np.array([0.04, -0.02])
    r = Rejoin(p0, v0, a0, p1, v1, a1, 0.7)
    np.testing.assert_allclose(r.sample_flat(0.0), np.concatenate((p0, v0, a0)), atol=1e-15)
    np.testing.assert_allclose(r.sample_flat(0.7 - 1e-12), np.concatenate((p1, v1, a1)), atol=1e-9)
    np.testing.assert_array_equal(r.sample_flat(0.9), np.concatenate((p1, v1, a1)))     # after: the end
    # velocity and acceleration are the derivatives of position
    h = 1e-6
    for t in (0.1, 0.35, 0.6):
        f0, f1 = r.sample_flat(t - h), r.sample_flat(t + h)
        np.testing.assert_allclose((f1[:2] - f0[:2]) / (2 * h), r.sample_flat(t)[2:4], rtol=1e-6, atol=1e-9)
        np.testing.assert_allclose((f1[2:4] - f0[2:4]) / (2 * h), r.sample_flat(t)[4:], rtol=1e-6, atol=1e-7)


def test_plan_lengthens_the_move_to_keep_its_speed():
    start = np.array([0.0, 0.0, 0.0, 0.0, 0.0, 0.0])
    end = np.array([0.1, 0.0, 0.0, 0.0, 0.0, 0.0])             # 100 mm away, at rest
    r = Rejoin.plan(start, end, 0.5, 0.05)
    assert r.peak_speed() <= 0.05 and r.T > 0.5
    assert Rejoin.plan(start, np.array([1e-4, 0, 0, 0, 0, 0.0]), 0.5, 0.05).T == 0.5   # near: the shortest
    fast = np.array([0.0, 0.0, 0.2, 0.0, 0.0, 0.0])            # the path itself is faster than the limit
    assert Rejoin.plan(start, fast, 0.5, 0.05).peak_speed() <= 1.25 * 0.2


def test_a_bad_duration_is_refused():
    with pytest.raises(ValueError, match="rejoin duration must be > 0"):
        Rejoin(np.zeros(1), np.zeros(1), np.zeros(1), np.ones(1), np.zeros(1), np.zeros(1), 0.0)


def test_a_robot_already_moving_fast_is_brought_back_in_the_shortest_time_not_carried_away():
    """Measured at 0.5 /s (a coast after a timeout) against max_speed 0.05: the move cannot
    be slower than its start, so it takes the shortest time, and the robot never strays
    further than its start speed carries it in that time (with T = 60 s the quintic carried
    it on for seconds: a soak ended at a singularity)."""
    start = np.array([0.0, 0.0, 0.5, -0.3, 0.0, 0.0])          # p (2), v (2), a (2)
    end = np.array([1e-3, 0.0, 0.0, 0.0, 0.0, 0.0])
    r = Rejoin.plan(start, end, 0.5, 0.05)
    assert r.T < 5.0, r.T
    ts = np.linspace(0.0, r.T, 400)
    pos = np.array([r.sample_flat(t)[:2] for t in ts])
    assert np.abs(pos).max() <= 1e-3 + 0.5 * r.T
    assert r.peak_speed() <= 1.25 * 0.5 + 1e-9


# ------------------------------------------------ goals and the hold stop (plan_goal, plan_stop)
from pose_control.replan import MotionLimits, PlanError, plan_goal, plan_stop  # noqa: E402

LIM = MotionLimits([0.1, 0.1], [0.5, 0.5], ("x", "y"), ("m", "m"), 0.001)
MOVING = np.array([0.01, 0.13, 0.04, -0.02, 0.03, 0.04])    # a reference in motion: p, v, a


def dense(move, points=4001):
    return np.array([move.sample_flat(move.T * i / (points - 1)) for i in range(points)])


def test_a_goal_move_continues_the_moving_reference_and_ends_at_rest_on_the_goal():
    goal = np.array([0.05, 0.10])
    m = plan_goal(MOVING, goal, LIM)
    np.testing.assert_allclose(m.sample_flat(0.0), MOVING, atol=1e-15)       # p, v, a continuous at the start
    # one sample later it has moved as the reference's own Taylor expansion says (no kink)
    h = LIM.dt
    p, v, a = MOVING[:2], MOVING[2:4], MOVING[4:]
    np.testing.assert_allclose(m.sample_flat(h)[:2], p + v * h + a * h * h / 2, atol=1e-8)
    np.testing.assert_allclose(m.sample_flat(m.T - 1e-9), np.concatenate((goal, [0, 0, 0, 0])), atol=1e-6)
    np.testing.assert_array_equal(m.sample_flat(m.T + 1.0), np.concatenate((goal, [0, 0, 0, 0])))
    assert round(m.T / LIM.dt) * LIM.dt == pytest.approx(m.T, abs=1e-12)     # a whole number of samples


def test_the_shortest_goal_move_keeps_the_limits_and_one_sample_less_does_not():
    for start, goal in ((np.zeros(6), np.array([0.03, 0.0])), (MOVING, np.array([-0.02, 0.2]))):
        m = plan_goal(start, goal, LIM)
        f = dense(m)
        assert np.abs(f[:, 2:4]).max() <= 0.1 * (1 + 1e-9) and np.abs(f[:, 4:]).max() <= 0.5 * (1 + 1e-9)
        vel, acc = m.peaks()                       # the exact peaks are the sampled ones, or above
        assert np.all(vel >= np.abs(f[:, 2:4]).max(axis=0) - 1e-12)
        assert np.all(vel <= np.abs(f[:, 2:4]).max(axis=0) + 1e-6)
        assert np.all(acc <= np.abs(f[:, 4:]).max(axis=0) + 1e-6)
        with pytest.raises(PlanError, match="too short"):
            plan_goal(start, goal, LIM, m.T - LIM.dt)
    # rest to rest: the analytic figures of the quintic, 15/8 d / T and 10 / sqrt(3) d / T^2
    m = plan_goal(np.zeros(6), np.array([0.03, 0.0]), LIM)
    assert m.T == pytest.approx(max(15 / 8 * 0.03 / 0.1, np.sqrt(10 / np.sqrt(3) * 0.03 / 0.5)), abs=LIM.dt)


def test_a_too_short_move_time_is_refused_with_the_limit_and_the_shortest_time_not_stretched():
    with pytest.raises(PlanError, match=r"^move time 0.3 s too short: x speed 0.1875 m/s > limit 0.1 m/s; "
                                        r"the shortest within the limits is 0.589 s$"):
        plan_goal(np.zeros(6), np.array([0.03, 0.0]), LIM, 0.3)
    assert plan_goal(np.zeros(6), np.array([0.03, 0.0]), LIM, 2.0).T == pytest.approx(2.0)
    with pytest.raises(PlanError, match="must be > 0"):
        plan_goal(np.zeros(6), np.array([0.03, 0.0]), LIM, 0.0)


def test_a_reference_already_faster_than_the_limit_cannot_be_planned_from():
    fast = np.array([0.0, 0.13, 0.0, 0.3, 0.0, 0.0])
    with pytest.raises(PlanError, match=r"the reference's y speed 0.3 m/s is already above its limit 0.1 m/s"):
        plan_goal(fast, np.array([0.0, 0.1]), LIM)


def test_the_stop_brakes_monotonically_within_the_limits_and_ends_at_rest():
    m = plan_stop(MOVING, LIM)
    f = dense(m)
    np.testing.assert_allclose(f[0], MOVING, atol=1e-15)
    np.testing.assert_allclose(f[-1, 2:], 0.0, atol=1e-9)
    assert np.abs(f[:, 2:4]).max() <= 0.1 * (1 + 1e-9) and np.abs(f[:, 4:]).max() <= 0.5 * (1 + 1e-9)
    # x moves at 0.04 m/s forwards: it only slows down, it never turns back
    assert np.all(np.diff(f[:, 0]) >= -1e-15)
    # at rest already: the stop is where it is, at once
    rest = np.array([0.01, 0.13, 0, 0, 0, 0.0])
    s = plan_stop(rest, LIM)
    assert s.T == LIM.dt and np.array_equal(s.end[:2], rest[:2])


def test_a_goal_move_is_validated_by_the_start_up_check_of_the_path():
    from robot_models.description import load_description
    from robot_models.trajectories import TrajectoryError
    model = load_description("fivebar").model
    start = np.array([0.0, 0.127, 0, 0, 0, 0])
    assert plan_goal(start, np.array([0.03, 0.12]), LIM).validate(model)["min_margin"] > 0.2
    far = plan_goal(start, np.array([0.0, 0.5]), LIM)
    # on the way out, it comes too near the stretched-out singularity before it is unreachable
    with pytest.raises(TrajectoryError, match=r"^t = \d+\.\d{3} s, pose .*: too near a singularity, sin_beta2") as err:
        far.validate(model)
    assert 0 < err.value.t < far.T and 0.127 < err.value.chi[1] < 0.5
