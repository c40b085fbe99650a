"""hw_bridge.scalar_chain is robot_models.simulation.signal_chain's kernels on Python numbers: the
same results, bit for bit, on random inputs (the lockstep tests then check the whole
chain against robot_models.simulation.engine)."""
import math

import numpy as np
from hypothesis import given, settings, strategies as st

from robot_models.description import load_description
from robot_models.simulation.signal_chain import CURRENT_LIMITED, EncoderDecoder, VelocityEstimator, filter_alpha

from hw_bridge.scalar_chain import ScalarChain, ScalarDecoder, ScalarVelocity
from hw_bridge.testing import hexapod_like_chain

CHAINS = {"fivebar": load_description("fivebar").chain, "six": hexapod_like_chain(6)}
finite = st.floats(min_value=-1e6, max_value=1e6, allow_nan=False, width=64)


def same(a, b):
    """Equal as doubles, including the sign of zero."""
    a, b = np.asarray(a, dtype=float), np.asarray(b, dtype=float)
    return a.shape == b.shape and all(x == y and math.copysign(1, x) == math.copysign(1, y) for x, y in zip(a, b))


@settings(max_examples=200, deadline=None)
@given(name=st.sampled_from(sorted(CHAINS)), data=st.data())
def test_command_and_apply_match_the_kernels(name, data):
    chain = CHAINS[name]
    sc = ScalarChain(chain)
    lim = chain.effort_limit
    scale = data.draw(st.sampled_from([1e-3, 0.5, 1.0, 3.0]))
    tau = np.array([data.draw(finite) for _ in range(chain.n)]) * scale / 1e6 * lim * 2
    tau[::2] = np.where(np.abs(tau[::2]) < 1e-12, 0.5 * lim[::2], tau[::2])
    codes_ref, flags_ref = chain.command_effort(tau)
    codes, anyf = sc.command(tau.tolist())
    assert codes == codes_ref.tolist() and all(type(c) is int for c in codes)
    assert anyf == int(np.bitwise_or.reduce(flags_ref))
    raw = [data.draw(st.integers(-40000, 40000)) for _ in range(chain.n)]
    for c in (codes, raw):
        e_ref, f_ref = chain.dac_to_effort(np.array(c, dtype=np.int64))
        e, limited = sc.apply(c)
        assert same(e, e_ref) and limited == ((f_ref & CURRENT_LIMITED) != 0).tolist()


@settings(max_examples=200, deadline=None)
@given(name=st.sampled_from(sorted(CHAINS)), data=st.data())
def test_counts_match_the_kernel(name, data):
    chain = CHAINS[name]
    sc = ScalarChain(chain)
    home = np.array([data.draw(st.floats(-3, 3)) for _ in range(chain.n)])
    q = home + np.array([data.draw(st.floats(-50, 50)) for _ in range(chain.n)]) / np.abs(chain.counts_per_unit) * 1e4
    assert sc.counts(q.tolist(), home.tolist()) == chain.joint_to_counts(q, home).tolist()


@settings(max_examples=60, deadline=None)
@given(name=st.sampled_from(sorted(CHAINS)), data=st.data(), cutoff=st.sampled_from([0.0, 40.0, 200.0]))
def test_decoder_and_velocity_match_the_kernels_over_a_run(name, data, cutoff):
    chain = CHAINS[name]
    home = np.linspace(0.1, 0.6, chain.n)
    ref_dec, ref_vel = EncoderDecoder(chain, home), VelocityEstimator(chain.n, 1e-3, cutoff)
    dec = ScalarDecoder(ScalarChain(chain), home)
    vel = ScalarVelocity(chain.n, 1e-3, filter_alpha(cutoff, 1e-3))
    counts = np.array([data.draw(st.integers(0, chain.mod - 1)) for _ in range(chain.n)])
    for _ in range(data.draw(st.integers(1, 30))):
        step = np.array([data.draw(st.integers(-5000, 5000)) for _ in range(chain.n)])
        counts = (counts + step) % chain.mod                     # wraps across 2^24 too
        q_ref = ref_dec.update(counts)
        q = dec.update(counts.tolist())
        assert same(q, q_ref)
        assert same(vel.update(q), ref_vel.update(q_ref))
    ref_vel.reset()
    vel.reset()
    assert same(vel.update(q), ref_vel.update(q_ref)) and not any(vel.update(q))
