"""Lockstep through the whole CAN chain is the in-process simulation, number for number.

Bridge core + emulated DAQ, the command computed in the sample callback; every test
runs over python-can's virtual bus (the DAQ on its own thread) and over the inline
link of ``backend:=sim`` (hw_bridge.simlink: the DAQ answering in the sender's thread).  Reference: the same kernels in :mod:`robot_models.simulation.engine`'s order
(counts of the plant at sample k -> decode -> velocity filter -> command -> DAC
codes -> device effort -> plant advances dt).  Same arithmetic in the same order,
so the tolerance is zero: the numbers must be identical.
"""
import functools

import numpy as np
import pytest

from robot_models.control import Reference, make_controller
from robot_models.simulation import Plant, run_closed_loop
from robot_models.simulation.signal_chain import EncoderDecoder, VelocityEstimator
from robot_models.trajectories import make_trajectory

from hw_bridge import protocol as P
from hw_bridge.testing import DecoupledAxesPlant, drain, run_lockstep

DT = 1e-3


@pytest.fixture(params=["virtual", "inline"])
def pair(request, make_pair):
    return functools.partial(make_pair, link=request.param)


def open_loop_reference(chain, plant, home, vf, steps, tau_of):
    dec = EncoderDecoder(chain, home)
    vel = VelocityEstimator(chain.n, DT, vf)
    out = []
    applied = np.zeros(chain.n)
    for k in range(steps):
        qm = dec.update(chain.joint_to_counts(plant.q, home))
        vm = vel.update(qm)
        out.append((qm, vm, applied.copy(), plant.q.copy()))
        codes, _ = chain.command_effort(tau_of(k))
        applied, _ = chain.dac_to_effort(codes)
        plant.step(applied, DT)
    return out


def fivebar_profile(k):
    t = k * DT
    return np.array([0.12 * np.sin(2 * np.pi * 2 * t) + 0.04, -0.09 * np.cos(2 * np.pi * 3 * t)])


def test_open_loop_profile_moves_the_fivebar_as_the_plant_predicts(pair, fivebar):
    steps = 400
    core, dev, sniffer, samples = run_lockstep(pair, steps, lambda k, s: fivebar_profile(k))
    sim = fivebar.simulation
    plant = Plant(fivebar.model, fivebar.initial_q, coulomb_smoothing=sim["coulomb_smoothing"],
                  substeps=sim["substeps"])
    ref = open_loop_reference(fivebar.chain, plant, fivebar.model.home(), fivebar.velocity_filter_hz,
                              steps, fivebar_profile)
    assert [s.k for s in samples] == list(range(steps))
    assert [s.stamp_ns for s in samples] == [k * 1_000_000 for k in range(steps)]
    for s, (qm, vm, applied, q_true) in zip(samples, ref):
        np.testing.assert_array_equal(s.position, qm)     # zero tolerance: same arithmetic, same order
        np.testing.assert_array_equal(s.velocity, vm)
        np.testing.assert_array_equal(s.effort, applied)
    # the profile really moves the joints (hundreds of counts), it is not a trivial match
    moved = np.abs(np.array([s.position for s in samples]) - samples[0].position).max(axis=0)
    assert np.all(moved * fivebar.chain.counts_per_unit > 100)

    # Against the ideal plant (no DAC, no encoder): the error splits into
    #  (1) measured - true position: the counters floor, so it lies in (-1, 0] count;
    #  (2) true - ideal position: the drift caused by rounding the effort to a DAC code
    #      (at most half a code, 9.2e-5 N*m, against a 0.1 N*m profile).  Were that error
    #      of constant sign it could add up to ~5 counts in 0.4 s on a 2e-3 kg m^2 link;
    #      it changes sign with the profile, and measures 0.08 counts: we allow 0.25.
    ideal = Plant(fivebar.model, fivebar.initial_q, coulomb_smoothing=sim["coulomb_smoothing"],
                  substeps=sim["substeps"])
    count = 1.0 / fivebar.chain.counts_per_unit
    for s, (qm, vm, applied, q_true) in zip(samples, ref):
        floor_err = (s.position - q_true) / count
        assert np.all(floor_err <= 1e-9) and np.all(floor_err > -1.0), (s.k, floor_err)
        drift = (q_true - ideal.q) / count
        assert np.all(np.abs(drift) < 0.25), (s.k, drift)
        assert np.all(np.abs(applied - np.clip(fivebar_profile(s.k - 1), -1, 1)) <= 0.5 * 1.5 * 10 / 8192 + 1e-15) \
            if s.k > 0 else not applied.any()
        ideal.step(fivebar_profile(s.k), DT)


def test_lockstep_with_a_controller_reproduces_the_engine_exactly(pair, fivebar):
    """The ROS-free core in lockstep + a PD controller in the sample callback gives the
    same command at every sample as robot_models.simulation.engine with the chain and delay 0."""
    model = fivebar.model
    sim = fivebar.simulation
    traj = make_trajectory(fivebar.trajectory, model.n)
    controller = make_controller("pd", model, fivebar.gains_for("pd"), effort_limit=fivebar.chain.effort_limit)
    steps = 400
    rec = run_closed_loop(model, controller, traj, duration=(steps - 1) * DT, dt=DT, q0=fivebar.initial_q,
                          chain=fivebar.chain, velocity_filter_hz=fivebar.velocity_filter_hz, delay_samples=0,
                          coulomb_smoothing=sim["coulomb_smoothing"], substeps=sim["substeps"])
    assert rec.ok and rec.samples == steps
    controller.reset()
    commanded = []

    def control(k, s):
        state = model.state_from_joints(s.position, s.velocity)
        out = controller.compute(state, Reference.from_buffer(traj.sample_flat(k * DT)), DT)
        commanded.append(out.tau.copy())
        return out.tau

    core, dev, sniffer, samples = run_lockstep(pair, steps + 1, control, joint_limits=None)
    tau = np.array(commanded[:steps])
    np.testing.assert_array_equal(tau, rec.tau_cmd)
    chi = np.array([model.state_from_joints(s.position, s.velocity).chi for s in samples[:steps]])
    np.testing.assert_array_equal(chi, rec.chi)
    # the plant behind the bus is where the engine's plant is after `steps` periods
    assert np.abs(rec.tau_cmd).max() > 0.05          # the controller did work
    assert core.snapshot()["counters"]["lockstep_timeouts"] == 0


def six_profile(k):
    t = k * DT
    return 120.0 * np.sin(2 * np.pi * np.array([1, 2, 3, 4, 5, 6]) * t + np.arange(6))


@pytest.mark.parametrize("fd", [False, True])
def test_six_axes_lockstep_classic_and_fd(pair, fd):
    steps = 300
    core, dev, sniffer, samples = run_lockstep(pair, steps, lambda k, s: six_profile(k), robot=6, fd=fd)
    chain, home = dev.chain, dev.home
    plant = DecoupledAxesPlant(np.full(6, 2.0), np.full(6, 40.0), home)
    ref = open_loop_reference(chain, plant, home, 0.0, steps, six_profile)
    for s, (qm, vm, applied, q_true) in zip(samples, ref):
        np.testing.assert_array_equal(s.position, qm)
        np.testing.assert_array_equal(s.velocity, vm)
        np.testing.assert_array_equal(s.effort, applied)
    frames = drain(sniffer, 0.2)
    ids = {m.arbitration_id for m in frames}
    layout = P.AxisLayout(6, fd)
    assert {f.codec.frame_id for f in layout.commands} <= ids
    assert {f.codec.frame_id for f in layout.feedback} <= ids
    other = P.AxisLayout(6, not fd)
    assert not ({f.codec.frame_id for f in other.commands + other.feedback} & ids)


def test_lockstep_holds_sample_zero_until_the_first_command(pair):
    published = []
    core, dev, sniffer = pair(robot=6, lockstep=True, auto_enable=True, lockstep_timeout=0.02,
                                   on_sample=published.append)
    import time
    for _ in range(500):
        if len(published) >= 3:
            break
        time.sleep(0.01)
    assert len(published) >= 3 and {s.k for s in published} == {0}
    assert dev.syncs == 1                          # the plant has not moved on
    core.submit(0, np.zeros(6))
    for _ in range(200):
        if any(s.k >= 1 for s in published):
            break
        time.sleep(0.01)
    assert any(s.k == 1 for s in published)


def test_lockstep_ignores_commands_for_other_samples_and_times_out(pair):
    published = []
    core, dev, sniffer = pair(robot=6, lockstep=True, auto_enable=True, lockstep_timeout=0.05,
                                   on_sample=published.append)
    import time
    for _ in range(300):
        if published:
            break
        time.sleep(0.01)
    assert core.submit(5_000_000, np.ones(6)).startswith("lockstep: ignored")
    assert core.submit(0, np.ones(6)) == ""
    assert core.submit(0, np.ones(6)).startswith("lockstep: ignored")     # only once per sample
    for _ in range(300):
        if core.snapshot()["counters"]["lockstep_timeouts"] >= 2:
            break
        time.sleep(0.01)
    snap = core.snapshot()
    assert snap["counters"]["lockstep_ignored"] == 2
    assert snap["counters"]["lockstep_timeouts"] >= 2 and snap["state"] == "timeout"
    assert core.submit(core.stamp_of(core.k), np.zeros(6)) == ""           # resumes with a fresh one
    assert core.state_name == "enabled"



def test_link_state_counts_the_commands_of_the_periods_before_its_sample(pair):
    """bridge_state's ``commands_applied`` may be read at any point of a period; it counts
    the commands applied before the period of its ``sample`` began, so that the difference
    of two states is the commands applied over the periods between them: 100 % in lockstep
    whether a state was read before or after the period's command (the bringup's figure)."""
    import threading

    steps = 60
    states = []
    done = threading.Event()
    holder = {}

    def on_sample(s):
        core = holder["core"]
        if s.k >= steps:
            done.set()
            return
        before = core.link_state()
        core.submit(s.stamp_ns, np.full(2, 0.01))
        states.append((s.k, before, core.link_state()))

    core, dev, sniffer = pair(lockstep=True, auto_enable=True, on_sample=on_sample, start=False)
    holder["core"] = core
    core.start()
    assert done.wait(120), f"only {len(states)} samples"
    core.stop()
    assert core.snapshot()["counters"]["commands_applied"] >= steps      # the commands were applied
    for k, before, after in states:
        assert before["sample"] == after["sample"] == k
        # enabled before SYNC(0): the commands of samples 0..k-1 were applied before period k
        assert before["commands_applied"] == after["commands_applied"] == k, (k, before, after)


def test_monotonic_offset_is_zero_in_lockstep(pair):
    """Lockstep stamps are k dt, not times: no offset, so no node times a hop from them."""
    core, *_ = run_lockstep(pair, 5, lambda k, s: np.zeros(2))
    assert core.monotonic_offset_ns == 0 and core.link_state()["monotonic_offset_ns"] == 0
