import math

import numpy as np
import pytest

from robot_models.base import ConfigError
from robot_models.fivebar import FiveBar
from robot_models.trajectories import PointToPoint, RampedHarmonic, TrajectoryError, circle, make_trajectory
from robot_models.description import load_description

MODEL = load_description("fivebar").model
THESIS = circle((0.0, 0.127), (0.04, 0.127), 0.04, 1.0, 10.0, 19.0)


def test_thesis_experiment_formula_of_section_4_7():
    for t in np.linspace(0, 19, 77):
        s = 1 - math.exp(-10 * t ** 3)
        x = 0.04 * s - 0.04 * s * math.cos(t)
        y = 0.127 - 0.04 * s * math.sin(t)
        np.testing.assert_allclose(THESIS.sample(t)[0], [x, y], atol=1e-15)


def test_smooth_start_at_rest_at_home():
    chi, chid, chidd = THESIS.sample(0.0)
    np.testing.assert_allclose(chi, [0.0, 0.127])
    np.testing.assert_allclose(chid, 0.0)
    np.testing.assert_allclose(chidd, 0.0)


@pytest.mark.parametrize("traj", [
    THESIS,
    RampedHarmonic([0, 0, 0.42, 0, 0, 0], [0.02, 0, 0, 0.05, 0, 0], [0, 0.02, 0.02, 0, 0.05, 0.05],
                   [0, 0, -0.02, 0, 0, 0], 0.2 * math.pi, 0.01, 30.0),
    PointToPoint([0.0, 0.127], [0.03, 0.15], 2.0, 3.0),
])
def test_derivatives_against_finite_differences(traj):
    h = 1e-6
    for t in np.linspace(0.05, traj.duration - 0.05, 23):
        c_p, cd_p, _ = traj.sample(t + h)
        c_m, cd_m, _ = traj.sample(t - h)
        _, cd, cdd = traj.sample(t)
        np.testing.assert_allclose(cd, (c_p - c_m) / (2 * h), atol=1e-8)
        np.testing.assert_allclose(cdd, (cd_p - cd_m) / (2 * h), atol=1e-6)


def test_point_to_point_rest_to_rest_and_hold():
    p = PointToPoint([0.0, 0.127], [0.03, 0.15], 2.0, 3.0)
    for t in (0.0, 2.0, 2.5, 3.0):
        _, cd, cdd = p.sample(t)
        np.testing.assert_allclose(cd, 0.0, atol=1e-15)
        np.testing.assert_allclose(cdd, 0.0, atol=1e-12)
    np.testing.assert_allclose(p.sample(2.5)[0], [0.03, 0.15])


def test_validate_accepts_the_thesis_trajectory_for_the_fivebar():
    report = THESIS.validate(MODEL)
    assert report["min_margin"] > MODEL.singularity_margin
    assert np.all(report["q_min"] >= MODEL.joint_limits[0])


def test_validate_refuses_unreachable_and_near_singular_motion():
    too_big = circle((0.0, 0.127), (0.0, 0.227), 0.1, 1.0, 10.0, 10.0)
    with pytest.raises(TrajectoryError, match=r"t = .* s.*(unreachable|singularity|outside its limits)"):
        too_big.validate(MODEL)
    # a point to point move towards the stretched-leg singularity (|sin beta| -> 0)
    near = PointToPoint([0.0, 0.127], [0.0, 0.219], 1.0)     # |sin beta| = 0.16 < 0.2 at the goal
    with pytest.raises(TrajectoryError, match="too near a singularity"):
        near.validate(MODEL)
    unlimited = FiveBar()                          # no joint limits, no margin violation
    tight = load_description("fivebar", {"kinematics": {"joint_limits": {"lower": [-0.1, 0.4],
                                                                           "upper": [1.6, 3.0]}}}).model
    with pytest.raises(TrajectoryError, match="joint q1 = .* outside its limits"):
        THESIS.validate(tight)
    THESIS.validate(unlimited)


def test_bad_trajectory_specs():
    with pytest.raises(ConfigError, match="not on the circle"):
        circle((0.0, 0.1), (0.04, 0.127), 0.04, 1.0, 10.0, 19.0)
    with pytest.raises(ConfigError, match="kind"):
        make_trajectory({"kind": "spiral"}, 2)
    with pytest.raises(ConfigError, match="duration"):
        make_trajectory({"kind": "point_to_point", "start": [0, 0.1], "goal": [0, 0.12], "move_time": 2,
                         "duration": 1}, 2)
    with pytest.raises(ConfigError, match="2 coordinates"):
        make_trajectory({"kind": "point_to_point", "start": [0, 0.1], "goal": [0, 0.12], "move_time": 2}, 6)
    with pytest.raises(ConfigError, match=r"trajectory\.foo not a field of this kind; circle takes start, "):
        make_trajectory({"kind": "circle", "start": [0, 0.1], "center": [0, 0.12], "radius": 0.02, "omega": 1,
                         "kappa": 10, "duration": 1, "foo": 2}, 2)


def test_missing_fields_are_a_configuration_error_naming_them():
    # a kind chosen without its fields: named, with what the kind takes (not Python's TypeError)
    with pytest.raises(ConfigError) as err:
        make_trajectory({"kind": "point_to_point", "goal": [0.0, 0.12]}, 2)
    assert str(err.value) == ("trajectory (point_to_point): missing trajectory.start, trajectory.move_time; "
                              "point_to_point takes start, goal, move_time (optional: duration)")
    with pytest.raises(ConfigError, match=r"missing trajectory\.chi0, trajectory\.A, "):
        make_trajectory({"kind": "ramped_harmonic", "omega": 1.0}, 2)


def test_after_the_end_the_last_pose_holds_at_rest():
    chi_end = THESIS.sample(19.0)[0]
    chi, chid, chidd = THESIS.sample(25.0)
    np.testing.assert_allclose(chi, chi_end)
    np.testing.assert_allclose(chid, 0.0)
    np.testing.assert_allclose(chidd, 0.0)
    assert np.linalg.norm(THESIS.sample(18.9)[1]) > 0.01


def test_with_duration_continues_the_motion():
    from robot_models.trajectories import with_duration
    longer = with_duration(THESIS, 60.0)
    for t in (3.0, 18.0, 40.0):
        if t <= 19.0:
            np.testing.assert_allclose(longer.sample(t)[0], THESIS.sample(t)[0])
    s = 1 - math.exp(-10 * 40.0 ** 3)
    np.testing.assert_allclose(longer.sample(40.0)[0], [0.04 * s * (1 - math.cos(40.0)), 0.127 - 0.04 * s * math.sin(40.0)])
