import re

import numpy as np
import pytest

from robot_models.base import ConfigError
from robot_models.description import MODELS, available_robots, load_description, model_class


def test_fivebar_description_loads_with_the_thesis_values():
    d = load_description("fivebar")
    assert "fivebar" in available_robots()
    assert d.model.params.m2 == 0.08535 and d.model.params.l0 == 0.127
    assert d.gains_for("computed_torque") == {"kp": [2530, 2530], "kv": [73, 73]}
    assert d.chain.n == 2 and d.velocity_filter_hz == 40.0
    np.testing.assert_allclose(d.initial_q, [0.0, np.pi / 2])


def test_overrides_and_errors_name_the_key(tmp_path):
    d = load_description("fivebar", {"controllers": {"pd": {"kp": [600, 600]}}})
    assert d.gains_for("pd")["kp"] == [600, 600] and d.gains_for("pd")["kv"] == [13, 13]
    with pytest.raises(ConfigError, match="fivebar model.l1"):
        load_description("fivebar", {"model": {"l1": -0.1}})
    with pytest.raises(ConfigError, match=r"unknown keys \['mass'\]"):
        load_description("fivebar", {"model": {"mass": 1.0}})
    with pytest.raises(ConfigError, match="unknown top-level keys"):
        load_description("fivebar", {"wheels": 4})
    with pytest.raises(ConfigError, match="simulation.substeps"):
        load_description("fivebar", {"simulation": {"substeps": 0}})
    with pytest.raises(ConfigError, match="joint_limits"):
        load_description("fivebar", {"kinematics": {"joint_limits": {"lower": [1, 1], "upper": [0, 2]}}})
    with pytest.raises(ConfigError, match="controllers.pdq"):
        load_description("fivebar").gains_for("pdq")
    with pytest.raises(ConfigError, match="not found"):
        load_description(str(tmp_path / "missing.yaml"))
    f = tmp_path / "mine.yaml"
    f.write_text("robot: fivebar\nmodel: {l0: 0.1}\n")
    assert load_description(str(f)).model.params.l0 == 0.1


def test_an_unknown_robot_is_a_config_error_listing_the_known_ones(tmp_path):
    f = tmp_path / "wheeled.yaml"
    f.write_text("robot: wheeled\n")
    with pytest.raises(ConfigError, match=r"robot: 'wheeled' has no model implementation "
                                          r"\(known robots: \['fivebar', 'hexapod', 'serial2r', 'teachbot'\]\)"):
        load_description(str(f))


def test_every_registered_model_class_is_importable_and_every_robot_yaml_is_registered():
    assert set(MODELS) == set(available_robots())
    for name in MODELS:
        assert model_class(name).name == name


@pytest.mark.parametrize("robot, overrides, field", [
    ("fivebar", {"model": {"l1": True}}, "fivebar model.l1"),
    ("hexapod", {"inertia": {"leg_mass": True}}, "hexapod geometry/inertia/model.leg_mass"),
    ("serial2r", {"model": {"m1": True}}, "serial2r model.m1"),
    ("teachbot", {"model": {"m2": True}}, "teachbot model.m2"),
])
def test_a_bool_is_refused_for_a_numeric_parameter_naming_the_field(robot, overrides, field):
    with pytest.raises(ConfigError, match=rf"^{re.escape(field)}: must be a finite number [>=]+ 0, got True$"):
        load_description(robot, overrides)


@pytest.mark.parametrize("robot, overrides, field", [
    ("fivebar", {"model": {"fv_pos": [0.01, False]}}, "fivebar model.fv_pos[1]"),
    ("serial2r", {"model": {"fc_neg": [True, 0.0]}}, "serial2r model.fc_neg[0]"),
])
def test_a_bool_is_refused_in_a_friction_list_naming_the_entry(robot, overrides, field):
    with pytest.raises(ConfigError, match=rf"^{re.escape(field)}: must be a finite number >= 0, got (True|False)$"):
        load_description(robot, overrides)



def test_motion_limits_are_loaded_per_pose_coordinate_and_checked():
    from robot_models.description import MotionLimits
    for robot, n in (("fivebar", 2), ("hexapod", 6)):
        lim = load_description(robot).motion_limits
        assert isinstance(lim, MotionLimits)
        assert lim.velocity.shape == lim.acceleration.shape == (n,)
        assert np.all(lim.velocity > 0) and np.all(lim.acceleration > 0)
    assert load_description("serial2r").motion_limits is None
    with pytest.raises(ConfigError, match=r"^motion_limits.acceleration: must be > 0 for every pose coordinate"):
        load_description("fivebar", {"motion_limits": {"acceleration": [0.5, 0.0]}})
    with pytest.raises(ConfigError, match=r"^motion_limits.velocity: expected 2 finite numbers"):
        load_description("fivebar", {"motion_limits": {"velocity": [0.1]}})
    with pytest.raises(ConfigError, match=r"^motion_limits: must be a mapping with velocity and acceleration"):
        load_description("fivebar", {"motion_limits": {"speed": [0.1, 0.1]}})
