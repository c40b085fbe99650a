import math

import numpy as np
import pytest
from hypothesis import given, settings
from hypothesis import strategies as st

from robot_models.base import ConfigError
from robot_models.description import load_description
from robot_models.simulation.signal_chain import (CURRENT_LIMITED, DAC_SATURATED, EFFORT_SATURATED, ActuatorSpec,
                                                  DaqSpec, EncoderDecoder, SignalChain, VelocityEstimator)

DESC = load_description("fivebar")
CHAIN = DESC.chain
HOME = DESC.model.home()


def test_command_then_device_reproduces_the_effort_to_one_dac_code():
    step = CHAIN.effort_resolution()
    for tau in ([0.0, 0.0], [0.1234, -0.4321], [0.999, -0.999], [1e-5, -1e-5]):
        codes, flags = CHAIN.command_effort(tau)
        assert not flags.any()
        applied, lim = CHAIN.dac_to_effort(codes)
        assert np.all(np.abs(applied - tau) <= 0.5 * step + 1e-15) and not lim.any()


def test_limits_are_flagged_not_silent():
    codes, flags = CHAIN.command_effort([5.0, -5.0])
    assert np.all(flags & EFFORT_SATURATED)
    applied, _ = CHAIN.dac_to_effort(codes)
    np.testing.assert_allclose(np.abs(applied), CHAIN.effort_limit, atol=CHAIN.effort_resolution().max())
    # a chain whose effort limit exceeds what the DAC range can express
    big = SignalChain([ActuatorSpec("q1", effort_limit=100.0)], DaqSpec())
    codes, flags = big.command_effort([50.0])
    assert flags[0] & DAC_SATURATED and codes[0] == DaqSpec().dac_max
    # an amplifier whose gain would exceed its peak current at full scale
    hot = SignalChain([ActuatorSpec("q1", amplifier_gain=3.0, peak_current=15.0, effort_limit=10.0)], DaqSpec())
    applied, lim = hot.dac_to_effort([DaqSpec().dac_max])
    assert lim[0] & CURRENT_LIMITED and applied[0] == pytest.approx(0.1 * 15.0)


@settings(max_examples=200, deadline=None)
@given(st.floats(-3.0, 3.0), st.integers(0, (1 << 24) - 1))
def test_encoder_decoding_is_continuous_across_the_counter_wrap(dq, start):
    """Start the counter anywhere (also next to 2^24) and move: the decoded angle follows."""
    chain = CHAIN
    cpu = chain.counts_per_unit[0]
    home = np.zeros(2)
    q0 = home + start / cpu          # joint position whose counter reading is `start`
    dec = EncoderDecoder(chain, home)
    dec.update(chain.joint_to_counts(q0 - (start // (1 << 24)), home))
    q_prev = None
    for frac in np.linspace(0, 1, 41):
        q = np.array([q0[0] + frac * dq, q0[1]])
        qm = dec.update(chain.joint_to_counts(q, home))
        # tracks the true motion to one count of resolution (relative to the first reading)
        if q_prev is not None:
            assert abs((qm[0] - q_prev[0]) - (q[0] - qp[0])) <= 2.0 / cpu
        q_prev, qp = qm, q


def test_counters_wrap_modulo_2_to_the_24():
    res = 1.0 / CHAIN.counts_per_unit[0]
    counts = CHAIN.joint_to_counts(HOME + np.array([-res * 0.5, 0.0]), HOME)
    assert counts[0] == (1 << 24) - 1              # one count below zero reads 2^24 - 1
    dec = EncoderDecoder(CHAIN, HOME)
    q = dec.update(CHAIN.joint_to_counts(HOME, HOME))
    np.testing.assert_allclose(q, HOME)
    # going 3 full counter periods forward in small steps keeps counting
    span = (1 << 24) * res * 3.0
    for x in np.linspace(0, span, 4001)[1:]:
        q = dec.update(CHAIN.joint_to_counts(HOME + np.array([x, 0.0]), HOME))
    assert abs(q[0] - (HOME[0] + span)) <= res


def test_velocity_estimator_converges_on_a_ramp():
    v = VelocityEstimator(2, 1e-3, 40.0)
    for k in range(500):
        out = v.update(np.array([0.3, -0.1]) * k * 1e-3)
    np.testing.assert_allclose(out, [0.3, -0.1], rtol=1e-6)
    raw = VelocityEstimator(1, 1e-3, 0.0)
    raw.update([0.0])
    assert raw.update([0.002])[0] == pytest.approx(2.0)


def test_actuator_validation_names_the_key():
    with pytest.raises(ConfigError, match=r"actuators\[1\].torque_constant"):
        load_description("fivebar", {"actuators": [DESC.raw["actuators"][0],
                                                    dict(DESC.raw["actuators"][1], torque_constant=-1)]})
    with pytest.raises(ConfigError, match=r"actuators\[0\].joint: expected 'q1'"):
        load_description("fivebar", {"actuators": [dict(DESC.raw["actuators"][0], joint="q2"),
                                                    DESC.raw["actuators"][1]]})
    with pytest.raises(ConfigError, match="daq.dac_bits"):
        load_description("fivebar", {"daq": {"dac_bits": 40}})
    with pytest.raises(ConfigError, match="unknown keys"):
        ActuatorSpec.from_dict({"joint": "q1", "gear": 2}, "actuators[0]")
    assert math.isclose(ActuatorSpec("q", kind="prismatic", transmission=2 * math.pi / 0.01,
                                     torque_constant=0.1, peak_current=5.3).peak_effort, 333.0088, rel_tol=1e-6)
