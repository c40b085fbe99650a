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
