"""The emulated DAQ + amplifiers + robot, driven frame by frame with explicit times.

The 6-axis tests use the stand-in plant (independent mass-damper axes with an exact
solution), so the timing of the zero-order hold can be checked to rounding error.
"""
import can
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings, strategies as st

from hw_bridge import protocol as P
from hw_bridge.device import EmulatedDevice, device_from_description
from hw_bridge.testing import DecoupledAxesPlant, drain, hexapod_like_chain, six_axis_device
from hw_bridge.transport import open_bus


def control(n, enable=1, lockstep=0, fd=0, period_us=1000):
    return P.CONTROL.frame([enable, lockstep, fd, n, period_us])


def sync(k):
    return P.SYNC.frame([k & 0xFF])


def commands(n, codes, seq, fd=False):
    return P.AxisLayout(n, fd).command_frames(codes, seq)


@pytest.fixture
def six(channel):
    dev, chain, home = six_axis_device(open_bus("virtual", channel), peak_time=0.0, watchdog_timeout=0.05)
    sniffer = open_bus("virtual", channel)
    yield dev, chain, home, sniffer
    dev.stop()
    sniffer.shutdown()


@pytest.fixture
def five(channel, fivebar):
    dev = device_from_description(fivebar, open_bus("virtual", channel))
    sniffer = open_bus("virtual", channel)
    yield dev, sniffer
    dev.stop()
    sniffer.shutdown()


def feedback(frames, n, fd=False):
    L = P.AxisLayout(n, fd)
    out = {}
    for m in frames:
        g = L.feedback_index.get(m.arbitration_id)
        if g is not None:
            sample, state, stale, counts, ilim = L.decode_feedback(g, m.data)
            out.setdefault(sample, {}).update(
                {a: (c, i, state, stale) for a, c, i in zip(L.feedback[g].axes, counts, ilim)})
    return out


def of_type(frames, codec):
    return [codec.decode_dict(m.data) for m in frames if m.arbitration_id == codec.frame_id]


def test_sync_is_answered_with_the_counters_of_the_robot(five, fivebar):
    dev, sniffer = five
    dev.handle(control(2, enable=0), now=0.0)
    dev.handle(sync(5), now=0.001)
    frames = drain(sniffer, 0.5)
    assert of_type(frames, P.DEVICE_STATUS)[0]["axes"] == 2
    fb = feedback(frames, 2)[5]
    expect = fivebar.chain.joint_to_counts(dev.q, fivebar.model.home())
    assert [fb[a][0] for a in range(2)] == expect.tolist()
    assert fb[0][2] == P.DEV_DISABLED


def test_commands_are_ignored_while_disabled(six):
    dev, chain, home, sniffer = six
    for m in commands(6, [1000] * 6, 0):
        dev.handle(m, now=0.0)
    assert not dev.effort.any() and not dev.codes.any()


def test_a_command_set_is_latched_only_when_complete(six):
    dev, chain, home, sniffer = six
    dev.handle(control(6, lockstep=1), now=0.0)
    a1, b1 = commands(6, [1, 2, 3, 4, 5, 6], 1)
    a2, b2 = commands(6, [10, 20, 30, 40, 50, 60], 2)
    dev.handle(a1, now=0.0)
    assert not dev.codes.any()                 # half a set: nothing changes
    dev.handle(b2, now=0.0)                    # other seq: the partial set is dropped
    assert not dev.codes.any() and dev.incomplete_sets == 1
    dev.handle(a2, now=0.0)
    assert dev.codes.tolist() == [10, 20, 30, 40, 50, 60]
    np.testing.assert_array_equal(dev.effort, chain.dac_to_effort(dev.codes)[0])


def test_dac_words_are_clamped_and_the_current_limited(five, fivebar):
    dev, sniffer = five
    chain = fivebar.chain
    dev.handle(control(2), now=0.0)
    dev.handle(sync(0), now=0.0)
    for m in commands(2, [30000, -200], 0):
        dev.handle(m, now=0.0)
    assert dev.effort[0] == chain.dac_to_effort([chain.dmax, 0])[0][0]
    # full-scale 10 V at 1.5 A/V is exactly the 15 A peak: not over; a lower peak limits
    lim = chain.actuators[0].peak_current * chain.cp[0, 5]
    assert abs(dev.effort[0]) <= lim + 1e-12
    dev.handle(sync(1), now=0.0005)
    fb = feedback(drain(sniffer, 0.5), 2)[1]
    assert fb[0][3] == 0                      # a set was latched during the period: not stale


def test_realtime_zero_order_hold_starts_at_the_commands_arrival(six):
    dev, chain, home, sniffer = six
    ref = DecoupledAxesPlant(mass=np.full(6, 2.0), damping=np.full(6, 40.0), q0=home)
    t0 = 100.0
    dev.handle(control(6), now=t0)
    dev.handle(sync(0), now=t0)
    codes = [800, -400, 1200, 0, -3000, 50]
    frames = commands(6, codes, 0)
    dev.handle(frames[0], now=t0 + 0.0003)
    dev.handle(frames[1], now=t0 + 0.0003)            # the set is complete at 0.3 ms
    dev.handle(sync(1), now=t0 + 0.001)
    effort = chain.dac_to_effort(codes)[0]
    ref.step(np.zeros(6), 0.0003)
    ref.step(effort, 0.0007)
    np.testing.assert_allclose(dev.q, ref.q, rtol=0, atol=1e-13)
    np.testing.assert_allclose(dev.qd, ref.qd, rtol=0, atol=1e-11)
    fb = feedback(drain(sniffer, 0.5), 6)[1]
    assert [fb[a][0] for a in range(6)] == chain.joint_to_counts(ref.q, home).tolist()


def test_lockstep_advances_one_period_per_sync_whatever_the_wall_time(six):
    dev, chain, home, sniffer = six
    ref = DecoupledAxesPlant(mass=np.full(6, 2.0), damping=np.full(6, 40.0), q0=home)
    dev.handle(control(6, enable=0, lockstep=1), now=0.0)
    dev.handle(control(6, enable=1, lockstep=1), now=0.0)
    dev.handle(sync(0), now=1.0)
    codes = [500] * 6
    for m in commands(6, codes, 0):
        dev.handle(m, now=7.0)
    dev.handle(sync(1), now=9.0)                     # 8 s of wall time: one period of physics
    e = chain.dac_to_effort(codes)[0]
    ref.step(e, 1e-3)
    np.testing.assert_array_equal(dev.q, ref.q)
    dev.handle(sync(1), now=10.0)                    # the same sample again: no advance
    np.testing.assert_array_equal(dev.q, ref.q)
    dev.handle(sync(3), now=10.0)                    # two samples on
    ref.step(e, 1e-3)
    ref.step(e, 1e-3)
    np.testing.assert_array_equal(dev.q, ref.q)


def test_realtime_watchdog_zeroes_the_output_and_latches(six):
    dev, chain, home, sniffer = six
    ref = DecoupledAxesPlant(mass=np.full(6, 2.0), damping=np.full(6, 40.0), q0=home)
    dev.handle(control(6), now=0.0)
    codes = [1000] * 6
    for m in commands(6, codes, 0):
        dev.handle(m, now=0.001)
    dev.poll(now=0.04)
    assert dev.state == P.DEV_ENABLED
    dev.poll(now=0.2)
    assert dev.state == P.DEV_WATCHDOG and dev.watchdog_trips == 1 and not dev.effort.any()
    frames = drain(sniffer, 0.5)
    assert any(e["code"] == P.ERROR_CODES["watchdog"] for e in of_type(frames, P.DEVICE_ERROR))
    dev.handle(sync(0), now=0.3)
    # physics: 1 ms at zero, 50 ms (the watchdog time) at the command, then zero
    ref.step(np.zeros(6), 0.001)
    ref.step(chain.dac_to_effort(codes)[0], 0.05)
    for _ in range(249):
        ref.step(np.zeros(6), 0.001)
    np.testing.assert_allclose(dev.q, ref.q, rtol=0, atol=1e-9)
    for m in commands(6, codes, 1):                 # latched: commands do nothing
        dev.handle(m, now=0.31)
    assert not dev.effort.any()
    dev.handle(control(6), now=0.32)                # enable clears it, with zero codes
    assert dev.state == P.DEV_ENABLED and not dev.codes.any()


def test_lockstep_watchdog_counts_periods(six):
    dev, chain, home, sniffer = six
    dev.handle(control(6, lockstep=1), now=0.0)
    dev.handle(sync(0), now=0.0)
    for m in commands(6, [100] * 6, 0):
        dev.handle(m, now=0.0)
    for k in range(1, 51):
        dev.handle(sync(k), now=1000.0)             # wall time plays no part
    assert dev.state == P.DEV_ENABLED
    dev.handle(sync(51), now=1000.0)
    assert dev.state == P.DEV_WATCHDOG


def test_estop_latches_until_enable(six):
    dev, chain, home, sniffer = six
    dev.handle(control(6, lockstep=1), now=0.0)
    for m in commands(6, [100] * 6, 0):
        dev.handle(m, now=0.0)
    assert dev.effort.any()
    dev.handle(P.ESTOP.frame([0]), now=0.0)
    assert dev.state == P.DEV_ESTOP and not dev.effort.any()
    dev.handle(control(6, enable=0, lockstep=1), now=0.0)
    assert dev.state == P.DEV_ESTOP
    for m in commands(6, [100] * 6, 1):
        dev.handle(m, now=0.0)
    assert not dev.effort.any()
    dev.handle(control(6, lockstep=1), now=0.0)
    assert dev.state == P.DEV_ENABLED


def test_axis_count_mismatch_refuses_enable(five):
    dev, sniffer = five
    dev.handle(control(6), now=0.0)
    assert dev.state == P.DEV_DISABLED
    err = of_type(drain(sniffer, 0.5), P.DEVICE_ERROR)
    assert err and err[0]["code"] == P.ERROR_CODES["axes_mismatch"] and err[0]["detail"] == 2


def test_invalid_control_is_reported(five):
    dev, sniffer = five
    dev.handle(control(2, period_us=50), now=0.0)
    assert dev.state == P.DEV_DISABLED
    err = of_type(drain(sniffer, 0.5), P.DEVICE_ERROR)
    assert err[0]["code"] == P.ERROR_CODES["bad_control"]


def test_amplifier_folds_back_to_continuous_current(channel):
    dev, chain, home = six_axis_device(open_bus("virtual", channel), peak_time=0.2)
    try:
        dev.handle(control(6, lockstep=1), now=0.0)
        full = [chain.dmax] * 6                       # 8191/8192 of 10 V: just under the 10 A peak
        epa = chain.cp[:, 5]
        k = 0

        def run(periods, codes):
            nonlocal k
            for _ in range(periods):
                for m in commands(6, codes, k):
                    dev.handle(m, now=0.0)
                k += 1
                dev.handle(sync(k), now=0.0)

        dev.handle(sync(0), now=0.0)
        run(150, full)                                 # 0.15 s at peak: under the 0.2 s budget
        assert not dev.folded.any()
        np.testing.assert_allclose(dev.effort, chain.dac_to_effort(full)[0])
        run(60, full)                                  # past 0.2 s: folded back to 5 A
        assert dev.folded.all()
        np.testing.assert_allclose(dev.effort, 5.0 * epa)
        run(400, [0] * 6)                              # cools down (I^2 t below half the budget)
        assert not dev.folded.any()
    finally:
        dev.stop()


def test_plant_failure_faults_the_device(channel):
    chain = hexapod_like_chain(6)
    home = np.full(6, 0.18)
    plant = DecoupledAxesPlant(np.full(6, 2.0), np.full(6, 40.0), home, limits=(home - 1e-4, home + 1e-4))
    dev = EmulatedDevice(chain, plant, home, open_bus("virtual", channel))
    sniffer = open_bus("virtual", channel)
    try:
        dev.handle(control(6, lockstep=1), now=0.0)
        dev.handle(sync(0), now=0.0)
        for k in range(1, 200):
            for m in commands(6, [chain.dmax] * 6, k - 1):
                dev.handle(m, now=0.0)
            dev.handle(sync(k), now=0.0)
        assert dev.state == P.DEV_FAULT and not dev.effort.any()
        assert dev.counters()["plant_failures"] == 1 and "left its limits" in dev.last_error
        dev.handle(control(6, lockstep=1), now=1.0)
        assert dev.state == P.DEV_FAULT               # the mechanism cannot continue
        assert dev.counters()["plant_failures"] == 1
        codes = {e["code"] for e in of_type(drain(sniffer, 0.5), P.DEVICE_ERROR)}
        assert P.ERROR_CODES["plant_failure"] in codes
    finally:
        dev.stop()
        sniffer.shutdown()


def test_status_frames_are_periodic(six):
    dev, chain, home, sniffer = six
    for t in (0.0, 0.05, 0.1, 0.15, 0.2):
        dev.poll(now=t)
    st_ = of_type(drain(sniffer, 0.5), P.DEVICE_STATUS)
    assert len(st_) == 3
    assert st_[0]["emulated"] == 1 and st_[0]["axes"] == 6 and st_[0]["state"] == P.DEV_DISABLED


_KNOWN = sorted(P.BY_ID)


@st.composite
def frames(draw):
    kind = draw(st.sampled_from(["known", "random11", "random29", "error", "remote"]))
    fd = draw(st.booleans())
    if kind == "known":
        fid = draw(st.sampled_from(_KNOWN))
        codec = P.BY_ID[fid]
        length = draw(st.one_of(st.just(codec.length), st.integers(0, 64 if fd else 8)))
        return can.Message(arbitration_id=fid, data=draw(st.binary(min_size=length, max_size=length)),
                           is_extended_id=False, is_fd=draw(st.sampled_from([codec.is_fd, fd])), check=False)
    if kind == "random29":
        return can.Message(arbitration_id=draw(st.integers(0, (1 << 29) - 1)),
                           data=draw(st.binary(max_size=8)), is_extended_id=True, check=False)
    if kind == "error":
        return can.Message(is_error_frame=True, arbitration_id=draw(st.integers(0, 0x7FF)), check=False)
    if kind == "remote":
        return can.Message(arbitration_id=draw(st.sampled_from(_KNOWN)), is_remote_frame=True,
                           is_extended_id=False, dlc=draw(st.integers(0, 8)), check=False)
    return can.Message(arbitration_id=draw(st.integers(0, 0x7FF)), data=draw(st.binary(max_size=64)),
                       is_extended_id=False, is_fd=fd, check=False)


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(batch=st.lists(frames(), min_size=1, max_size=30))
def test_malformed_frames_never_break_the_device(six, batch):
    dev, chain, home, sniffer = six
    dev.handle(control(6, lockstep=1), now=0.0)
    t = 0.0
    for m in batch:
        t += 1e-4
        dev.handle(m, now=t)
    assert dev.internal_errors == 0
    # still serving: a SYNC is answered with the feedback of that sample
    drain(sniffer)
    dev.handle(sync(77), now=t)
    assert 77 in feedback(drain(sniffer, 0.5), 6, fd=dev.fd)


def test_a_deferred_latch_answers_exactly_like_an_eager_one(fivebar):
    """Served inline, a command set is latched at the next frame rather than on arrival
    (EmulatedDevice._defer_latch): the robot and every frame on the bus are the same."""
    from hw_bridge.simlink import SimLink
    from hw_bridge.transport import Transport

    outs = []
    for defer in (False, True):
        link = SimLink()
        bridge = Transport(link.bridge_bus)
        dev = device_from_description(fivebar, Transport(link.daq_bus), peak_time=0.05)
        dev._defer_latch = defer
        dev.handle(control(2), now=0.0)
        t = 0.0
        for k in range(300):
            t = k * 1e-3
            dev.handle(sync(k), now=t)
            if k % 7 != 3:                       # now and then no command in a period
                codes = [int(3000 * np.sin(k / 20)), int(-8000 * np.cos(k / 30))]   # the I^2 t fold-back too
                for m in commands(2, codes, k):
                    dev.handle(m, now=t + 3e-4 + 1e-6 * (k % 5))
        dev.handle(sync(300), now=0.3)
        outs.append(([bytes(m.data) for m in drain(bridge)], dev.q, dev.qd, dev.effort, dev.folded,
                     dev.counters()))
        dev.stop()
        bridge.shutdown()
    (fa, qa, qda, ea, fo_a, ca), (fb, qb, qdb, eb, fo_b, cb) = outs
    assert fa == fb and ca == cb
    np.testing.assert_array_equal(qa, qb)
    np.testing.assert_array_equal(qda, qdb)
    np.testing.assert_array_equal(ea, eb)
    assert fo_a.any() and (fo_a == fo_b).all()           # the fold-back did happen


@pytest.mark.parametrize("brake", [True, False])
def test_holding_brake_keeps_a_robot_under_gravity_at_rest_until_the_first_command(channel, brake):
    """The emulated serial arm (vertical plane, gravity) does not fall while the stack
    starts: held from enable until the first command set; then it moves (here under zero
    effort: it falls). Without the brake it falls from the start."""
    from robot_models.description import load_description
    desc = load_description("serial2r")
    dev = device_from_description(desc, open_bus("virtual", channel), holding_brake=brake)
    try:
        q0 = dev.q.copy()
        dev.handle(control(2, lockstep=1), now=0.0)
        for k in range(1, 41):                        # 40 ms without a command (watchdog: 50 ms)
            dev.handle(sync(k), now=k * 1e-3)
        moved = np.abs(dev.q - q0).max()
        if brake:
            assert moved == 0.0
        else:
            assert moved > 1e-3
        for m in commands(2, [0, 0], 0):               # the first command set releases it
            dev.handle(m, now=0.0405)
        q1 = dev.q.copy()
        for k in range(41, 81):
            dev.handle(sync(k), now=k * 1e-3)
        assert np.abs(dev.q - q1).max() > 1e-3         # zero effort: gravity pulls it down
    finally:
        dev.stop()


def settled(bus, quiet=0.3):
    """Every frame until the bus has been quiet for ``quiet`` s (the DAQ answers from its thread)."""
    out = []
    while (m := bus.recv(quiet)) is not None:
        out.append(m)
    return out


def test_own_echoes_are_dropped_and_a_second_daq_faults_once_naming_it(channel, caplog):
    """On an echoing bus the DAQ's own feedback and status come back: dropped, counted,
    nothing else.  A DAQ-side frame it did not send is a second DAQ: 0 V, state fault,
    one DEVICE_ERROR(second_daq) and one log line naming the frame, however many follow;
    CONTROL(enable=1) clears it (and the next such frame faults it again, once)."""
    dev, chain, home = six_axis_device(open_bus("virtual", channel, options={"receive_own_messages": True}),
                                       peak_time=0.0, watchdog_timeout=30.0, status_period=30.0)
    bridge = open_bus("virtual", channel)
    other_daq = open_bus("virtual", channel)
    dev.start()
    try:
        bridge.send(control(6))
        for k in range(20):
            for m in commands(6, [500] * 6, k):
                bridge.send(m)
            bridge.send(sync(k))
        frames = settled(bridge)
        assert len(feedback(frames, 6)) == 20 and dev.state == P.DEV_ENABLED and dev.effort.any()
        c = dev.counters()
        assert c["own_echoes"] == len(frames) and c["unknown_frames"] == 0 and c["foreign_daq_frames"] == 0
        # a second DAQ answers the same SYNC
        for k in range(50):
            other_daq.send(P.AxisLayout(6, False).feedback_frames([0] * 6, P.DEV_ENABLED, [False] * 6, 0, k)[0])
        bridge.send(sync(20))
        frames = settled(bridge)
        assert dev.state == P.DEV_FAULT and not dev.effort.any()
        errors = of_type(frames, P.DEVICE_ERROR)
        assert errors == [{"code": P.ERROR_CODES["second_daq"], "detail": 0, "frame_id": 0x180}]
        assert dev.counters()["foreign_daq_frames"] == 50
        assert dev.last_error == "second DAQ on the bus: FB_A frame 0x180 not sent by this DAQ"
        said = [r.getMessage() for r in caplog.records if "second DAQ" in r.getMessage()]
        assert len(said) == 1 and "FB_A frame 0x180" in said[0]
        bridge.send(control(6))                          # enable clears it
        settled(bridge)
        assert dev.state == P.DEV_ENABLED
        other_daq.send(P.DEVICE_STATUS.frame([0, 1, 0, 0, 6, 0, 0, 0]))
        other_daq.send(P.DEVICE_STATUS.frame([0, 1, 0, 0, 6, 0, 0, 0]))
        frames = settled(bridge)
        assert dev.state == P.DEV_FAULT and len(of_type(frames, P.DEVICE_ERROR)) == 1
    finally:
        dev.stop()
        bridge.shutdown()
        other_daq.shutdown()


def test_a_command_frame_for_axes_the_daq_lacks_is_ignored(five):
    dev, sniffer = five
    dev.handle(control(2), now=0.0)
    dev.handle(P.make_message(P.CODECS["CMD_B"], bytes(7)), now=0.001)
    assert dev.state == P.DEV_ENABLED and dev.counters()["internal_errors"] == 0
    assert dev.counters()["unknown_frames"] == 1
