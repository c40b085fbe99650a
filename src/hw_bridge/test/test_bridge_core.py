"""The bridge core's safety behaviour, sample by sample (``cycle`` with a fake clock).

Each test checks what goes out on the bus (a sniffer on the virtual channel decodes
the command sets), the state, and the counters.  The emulated DAQ answers from its
own thread; its watchdog is set long so that a slow test machine cannot trip it
(the watchdog has its own tests in test_device.py).
"""
import can
import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings, strategies as st

from hw_bridge import protocol as P
from hw_bridge.bridge import BridgeConfig, BridgeCore, BridgeConfigError
from hw_bridge.testing import FakeClock, command_sets, drain, hexapod_like_chain
from hw_bridge.transport import OPENERS, open_bus, register_interface

MS = 1_000_000
SLOW_DAQ = {"watchdog_timeout": 30.0}


def last_set(sniffer):
    sets = command_sets(drain(sniffer, 0.05), 6)
    return sets[-1][1] if sets else None


def test_starts_disabled_without_auto_enable_and_sends_zero(rt):
    core, dev, sniffer, clock, step = rt(auto_enable=False)
    step(3)
    assert core.state_name == "disabled"
    assert core.submit(core.stamp_of(2), np.ones(6)).startswith("not applied")
    assert last_set(sniffer) == [0] * 6
    assert core.snapshot()["counters"]["commands_ignored_state"] == 1


def test_command_is_sent_on_arrival_and_held_until_the_timeout(rt):
    core, dev, sniffer, clock, step = rt(command_timeout=0.005)
    step(2)                                   # realtime auto-enable follows the first sample
    clock.advance(0.0002)
    effort = np.array([100.0, -50, 25, 0, 10, -200])
    assert core.submit(core.stamp_of(1), effort) == ""
    codes = core.chain.command_effort(effort)[0].tolist()
    assert last_set(sniffer) == codes                  # on arrival, before the next tick
    s = step(1)                                        # a set went out this period: no re-send
    assert last_set(sniffer) is None
    s = step(1)                                        # none in the last period: hold it (ZOH)
    assert last_set(sniffer) == codes
    np.testing.assert_array_equal(s.effort, core.chain.dac_to_effort(codes)[0])
    assert core.state_name == "enabled"
    step(5)                                            # now 6 ms > 5 ms since the command
    assert core.state_name == "timeout"
    assert last_set(sniffer) == [0] * 6                # zero output on that very cycle
    assert core.snapshot()["counters"]["timeouts"] == 1
    assert dev.state == P.DEV_ENABLED                  # the DAQ stays enabled, at 0 V
    # a fresh command resumes (not latched by default)
    assert core.submit(core.stamp_of(core.k), effort) == ""
    assert core.state_name == "enabled" and last_set(sniffer) == codes
    assert core.snapshot()["counters"]["resumes"] == 1


def test_the_timeout_report_tells_a_stalled_loop_from_a_late_check(rt):
    """The timeout event gives the command's age at the sample that zeroed and at the
    sample before, so a stop of the loop (the previous sample still within the timeout,
    this one long after) can be told from a check that came late (never: the previous
    sample would then have zeroed)."""
    import re
    core, dev, sniffer, clock, step = rt(command_timeout=0.005)
    step(2)
    clock.advance(0.0002)
    core.submit(core.stamp_of(1), np.ones(6))
    step(6)
    assert core.state_name == "enabled"           # samples 0 ... 5 ms after the command
    step(1)
    ages = re.search(r"the last one ([\d.]+) ms before this sample, ([\d.]+) ms at the previous sample", core.reason)
    assert core.state_name == "timeout" and ages, core.reason
    assert (float(ages[1]), float(ages[2])) == pytest.approx((6.0, 5.0), abs=0.05)
    # a loop stopped for 300 ms right after a command: it zeroes at its first sample after
    core.submit(core.stamp_of(core.k), np.ones(6))
    assert core.state_name == "enabled"
    step(1)
    clock.advance(0.3)
    step(1)
    ages = re.search(r"the last one ([\d.]+) ms before this sample, ([\d.]+) ms at the previous sample", core.reason)
    assert core.state_name == "timeout" and ages, core.reason
    assert float(ages[1]) == pytest.approx(301.0, abs=0.05) and float(ages[2]) <= 5.0
    assert last_set(sniffer) == [0] * 6


def test_timeout_latch_needs_enable(rt):
    core, dev, sniffer, clock, step = rt(command_timeout=0.003, timeout_latch=True)
    step(2)                                   # realtime auto-enable follows the first sample
    core.submit(core.stamp_of(1), np.ones(6))
    step(5)
    assert core.state_name == "timeout"
    assert "latched" in core.submit(core.stamp_of(core.k), np.ones(6))
    assert core.enable()[0]
    step(1)
    assert core.submit(core.stamp_of(core.k), np.ones(6)) == ""


def test_estop_latches_zero_output_until_enable(rt):
    core, dev, sniffer, clock, step = rt()
    step(2)                                   # realtime auto-enable follows the first sample
    core.submit(core.stamp_of(1), np.full(6, 100.0))
    drain(sniffer, 0.05)
    ok, msg = core.estop()
    assert ok and core.state_name == "estop"
    frames = drain(sniffer, 0.2)
    assert any(m.arbitration_id == P.ESTOP.frame_id for m in frames)
    assert command_sets(frames, 6)[-1][1] == [0] * 6
    step(2)
    assert dev.state == P.DEV_ESTOP
    assert core.submit(core.stamp_of(core.k), np.ones(6)).startswith("not applied")
    step(30)                                           # no timeout un-latches it
    assert core.state_name == "estop" and last_set(sniffer) == [0] * 6
    ok, msg = core.enable()
    assert ok and "was estop" in msg
    before = core.stamp_of(core.k)                     # computed from a sample before the enable
    assert "before the enable" in core.submit(before, np.ones(6))
    step(1)
    assert dev.state == P.DEV_ENABLED
    assert core.submit(core.stamp_of(core.k), np.ones(6)) == ""


def ticks_while_enable_awaits_the_daq(core, step, ms, then=None):
    """Make the loop tick ``ms`` samples (then call ``then``) after enable() sent CONTROL(1)
    and before it reads the DAQ's answer: on a running bridge the loop's own thread does
    that, by chance; here it always happens."""
    wait = core._await_daq_enabled

    def waiting(*args):
        step(ms)
        if then is not None:
            then()
        return wait(*args)
    core._await_daq_enabled = waiting


def test_a_heartbeat_while_enable_awaits_the_daq_does_not_latch_it_again(rt):
    # The ESTOP keep-alive goes with the heartbeat while the bridge is in estop; one sent after
    # CONTROL(1) and before the bridge enabled latched the DAQ again: "enable refused: the DAQ
    # stayed in state estop" (CI, a loaded machine).  150 samples hold a heartbeat (10 Hz).
    core, dev, sniffer, clock, step = rt()
    step(2)
    core.estop()
    step(150)
    assert dev.state == P.DEV_ESTOP
    drain(sniffer, 0.05)
    ticks_while_enable_awaits_the_daq(core, step, 150)
    ok, msg = core.enable()
    assert ok and "was estop" in msg, msg
    frames = drain(sniffer, 0.2)
    assert any(m.arbitration_id == P.HEARTBEAT.frame_id for m in frames)
    assert not any(m.arbitration_id == P.ESTOP.frame_id for m in frames)
    step(1)
    assert dev.state == P.DEV_ENABLED and core.state_name == "enabled"
    assert core.submit(core.stamp_of(core.k), np.ones(6)) == ""


def test_an_estop_while_enable_awaits_the_daq_wins(rt):
    core, dev, sniffer, clock, step = rt()
    step(2)
    core.estop()
    step(2)
    ticks_while_enable_awaits_the_daq(core, step, 3, then=core.estop)
    ok, msg = core.enable()
    assert not ok and msg == "enable refused: e-stop while enabling", msg
    step(2)
    assert core.state_name == "estop" and dev.state == P.DEV_ESTOP and last_set(sniffer) == [0] * 6


def test_invalid_commands_are_rejected_and_counted(rt):
    core, dev, sniffer, clock, step = rt()
    step(2)
    stamp = core.stamp_of(1)
    assert "length" in core.submit(stamp, np.ones(5))
    assert "nonfinite" in core.submit(stamp, [1, 2, np.nan, 0, 0, 0])
    assert "nonfinite" in core.submit(stamp, [1, 2, np.inf, 0, 0, 0])
    assert "future" in core.submit(core.stamp_of(5), np.ones(6))
    core.reject("length", "wrong length 3, expected 8")
    core.reject("nonfinite", "payload contains NaN or Inf")
    snap = core.snapshot()
    assert snap["rejected"]["length"] == 2 and snap["rejected"]["nonfinite"] == 3
    assert snap["rejected"]["future"] == 1 and snap["counters"]["commands_rejected"] == 6
    assert last_set(sniffer) == [0] * 6                # nothing reached the DAQ
    assert core.submit(stamp, np.ones(6)) == ""
    assert "duplicate" in core.submit(stamp, np.ones(6))
    clock.advance(0.5)
    assert "stale" in core.submit(core.stamp_of(1), np.ones(6))


def test_efforts_beyond_the_limit_are_saturated_and_counted(rt):
    core, dev, sniffer, clock, step = rt()
    step(2)
    limit = core.chain.effort_limit
    core.submit(core.stamp_of(1), np.array([1e6, -1e6, 0, 0, 0, 0]))
    expect = core.chain.command_effort(np.array([limit[0], -limit[1], 0, 0, 0, 0]))[0].tolist()
    assert last_set(sniffer) == expect
    assert core.snapshot()["counters"]["commands_saturated"] == 1


def test_efforts_pushing_beyond_a_joint_limit_are_zeroed(rt):
    home = np.full(6, 0.18)
    core, dev, sniffer, clock, step = rt(joint_limits=(home - 0.1, home - 0.05))   # home is above
    step(2)                                   # realtime auto-enable follows the first sample
    core.submit(core.stamp_of(1), np.array([10.0, -10.0, 10, -10, 10, -10]))
    sent = last_set(sniffer)
    assert all(c == 0 for c in sent[0::2]) and all(c < 0 for c in sent[1::2])        # inward allowed
    assert core.snapshot()["counters"]["limit_clamps"] == 1


def test_lost_feedback_faults_after_n_samples(rt):
    core, dev, sniffer, clock, step = rt(feedback_loss_limit=3, feedback_timeout=0.02)
    step(2)
    core.submit(core.stamp_of(1), np.ones(6))
    dev.stop(shutdown_transport=False)
    for _ in range(3):                  # a sample is given up at the end of the cycle after its own
        assert step(1) is None
    assert core.state_name == "enabled" and core.snapshot()["counters"]["feedback_missing"] == 2
    step(1)
    snap = core.snapshot()
    assert snap["state"] == "fault" and "no feedback" in snap["reason"]
    assert snap["counters"]["feedback_missing"] == 3
    frames = drain(sniffer, 0.2)
    assert any(m.arbitration_id == P.ESTOP.frame_id for m in frames)
    assert command_sets(frames, 6)[-1][1] == [0] * 6


@pytest.mark.parametrize("junk, why, daq", [
    (can.Message(arbitration_id=0x555, data=b"\x01", is_extended_id=False), "unknown frame", P.DEV_ESTOP),
    # a DAQ-side id the DAQ did not send: the DAQ takes it for a second DAQ and faults itself
    (can.Message(arbitration_id=P.CODECS["FB_A"].frame_id, data=b"\x00" * 5, is_extended_id=False), "malformed",
     P.DEV_FAULT),
    (can.Message(arbitration_id=P.SYNC.frame_id, data=b"\x00", is_extended_id=False),
     "second commander on the bus: SYNC frame 0x080 not sent by this bridge", P.DEV_ESTOP),
    (can.Message(arbitration_id=P.CODECS["FD_FB"].frame_id, data=bytes(24), is_fd=True, is_extended_id=False),
     "layout", P.DEV_FAULT),
    (can.Message(is_error_frame=True, arbitration_id=0x40), "error frame", P.DEV_ESTOP),
])
def test_bad_frames_fault_with_zero_output(rt, channel, junk, why, daq):
    core, dev, sniffer, clock, step = rt()
    step(2)                                   # realtime auto-enable follows the first sample
    core.submit(core.stamp_of(1), np.ones(6))
    with open_bus("virtual", channel) as intruder:
        intruder.send(junk)
        step(2)
    snap = core.snapshot()
    assert snap["state"] == "fault" and why in snap["reason"], snap["reason"]
    assert last_set(sniffer) == [0] * 6
    step(3)
    assert dev.state == daq                            # the bridge latched the DAQ too
    assert core.snapshot()["counters"]["faults"] == 1
    assert core.enable()[0]                            # the cause is gone: enable recovers
    step(2)
    assert core.state_name == "enabled" and dev.state == P.DEV_ENABLED


def test_unknown_ids_can_be_tolerated(rt, channel):
    core, dev, sniffer, clock, step = rt(ignore_unknown_ids=True)
    step(1)
    with open_bus("virtual", channel) as other:
        other.send(can.Message(arbitration_id=0x555, data=b"\x01", is_extended_id=False))
        step(2)
    snap = core.snapshot()
    assert snap["state"] == "enabled" and snap["counters"]["unknown_frames"] == 1


def test_device_errors_fault_the_bridge(rt):
    core, dev, sniffer, clock, step = rt()
    step(2)                                   # realtime auto-enable follows the first sample
    core.submit(core.stamp_of(1), np.ones(6))
    dev.watchdog_timeout = 1e-9                        # the DAQ's watchdog trips at its next frame
    step(3)
    snap = core.snapshot()
    assert snap["state"] == "fault" and "watchdog" in snap["reason"]
    assert snap["counters"]["device_errors"] >= 1


def test_no_daq_is_a_fault_not_a_crash(channel):
    chain = hexapod_like_chain(6)
    cfg = BridgeConfig(chain=chain, home=np.zeros(6), joint_names=tuple("abcdef"), startup_timeout=0.05,
                       auto_enable=True, feedback_timeout=0.002)
    core = BridgeCore(cfg, open_bus("virtual", channel))
    core.start(run_loop=False)
    assert core.state_name == "fault" and "no DEVICE_STATUS" in core.reason
    sample, _ = core.cycle(0, core._clock())
    assert sample is None
    core.shutdown()
    core.shutdown()


class _BusOff(can.BusABC):
    def __init__(self, **kw):
        super().__init__(channel="busoff", **kw)

    def send(self, msg, timeout=None):
        raise can.CanOperationError("bus off")

    def _recv_internal(self, timeout):
        return None, False


def test_bus_off_is_a_fault_not_a_crash():
    register_interface("busoff_core", lambda *a, **k: _BusOff())
    try:
        cfg = BridgeConfig(chain=hexapod_like_chain(6), home=np.zeros(6), joint_names=tuple("abcdef"),
                           startup_timeout=0.05, feedback_timeout=0.002)
        core = BridgeCore(cfg, open_bus("busoff_core", "x"))
        core.start(run_loop=False)
        assert core.state_name == "fault" and "send failed" in core.reason
        core.cycle(0, core._clock())
        assert core.snapshot()["counters"]["bus_errors"] >= 2
        core.shutdown()
    finally:
        OPENERS.pop("busoff_core")


def test_shutdown_sends_zero_and_disable_then_closes_the_bus(rt):
    core, dev, sniffer, clock, step = rt()
    step(2)                                   # realtime auto-enable follows the first sample
    core.submit(core.stamp_of(1), np.full(6, 50.0))
    drain(sniffer, 0.05)
    core.shutdown()
    core.shutdown()
    frames = drain(sniffer, 0.2)
    assert command_sets(frames, 6)[-1][1] == [0] * 6
    ctl = [P.CONTROL.decode_dict(m.data) for m in frames if m.arbitration_id == P.CONTROL.frame_id]
    assert ctl and ctl[-1]["enable"] == 0
    assert core.transport.closed


def test_encoder_wrap(rt):
    """Moving down from home the 24-bit counters wrap from 0 to 2^24 - 1 at once; the
    decoded position must go on smoothly.  Reference: the counter values on the wire,
    unwrapped independently (signed 24-bit differences)."""
    core, dev, sniffer, clock, step = rt(velocity_filter_hz=0.0)
    drain(sniffer, 0.05)
    samples = [step(1)]
    for k in range(1, 40):
        core.submit(core.stamp_of(k - 1), np.full(6, -200.0))
        samples.append(step(1))
    layout = P.AxisLayout(6, False)
    wire = {}
    for m in drain(sniffer, 0.2):
        g = layout.feedback_index.get(m.arbitration_id)
        if g is not None:
            sample, _, _, counts, _ = layout.decode_feedback(g, m.data)
            wire.setdefault(sample, {}).update(zip(layout.feedback[g].axes, counts))
    raw = np.array([[wire[k][a] for a in range(6)] for k in range(40)], dtype=np.int64)
    assert raw.max() > (1 << 23) and raw[0].max() == 0          # it wrapped below zero
    delta = (np.diff(raw, axis=0) + (1 << 23)) % (1 << 24) - (1 << 23)
    unwrapped = np.vstack([raw[:1], raw[:1] + np.cumsum(delta, axis=0)])
    expect = dev.home + unwrapped / dev.chain.counts_per_unit
    got = np.array([s.position for s in samples])
    np.testing.assert_allclose(got, expect, rtol=0, atol=1e-12)
    assert np.all(got[-1] < dev.home - 0.001)
    np.testing.assert_allclose(samples[-1].velocity, (got[-1] - got[-2]) / 1e-3, rtol=1e-9)


def test_calibration_offset_shifts_the_position(make_pair):
    clock = FakeClock()
    offset = np.array([1000, 0, 0, 0, 0, 2 ** 24 - 500])
    core, dev, sniffer = make_pair(robot=6, run_loop=False, clock_ns=clock, device_kw=SLOW_DAQ,
                                   auto_enable=True, feedback_timeout=1.0, encoder_offset=offset)
    s, _ = core.cycle(0, clock())
    cpu = dev.chain.counts_per_unit
    np.testing.assert_allclose(s.position, dev.home + np.array([-1000, 0, 0, 0, 0, 500]) / cpu, atol=1e-12)


def test_late_feedback_is_published_late_with_its_own_stamp(make_pair):
    """Feedback of sample k completing during cycle k+1 is published then (stamp t_k).
    Real clock here: a 1 ms window really is 1 ms, and this DAQ answers after 10 ms (3 ms
    was too close: on a loaded machine a thread descheduled for 2 ms saw the answer
    inside its window)."""
    import time
    published = []
    core, dev, sniffer = make_pair(robot=6, run_loop=False, device_kw=SLOW_DAQ, auto_enable=True,
                                   feedback_timeout=0.001, on_sample=published.append)
    answer = dev._handlers[P.SYNC.frame_id]

    def slow_sync(codec, data, now):
        time.sleep(0.010)
        answer(codec, data, now)

    dev._handlers[P.SYNC.frame_id] = slow_sync
    for k in range(5):
        core.cycle(k, time.monotonic_ns())
        time.sleep(0.06)                   # by the next cycle the answer is there
    assert [s.k for s in published] == [0, 1, 2, 3]
    assert [s.stamp_ns for s in published] == [core.stamp_of(k) for k in range(4)]
    snap = core.snapshot()["counters"]
    assert snap["feedback_late"] == 4 and snap["feedback_missing"] == 0


def test_velocity_across_missing_samples_uses_the_true_interval(rt):
    core, dev, sniffer, clock, step = rt(velocity_filter_hz=0.0)
    out = {}
    for k in range(4):
        out[k] = core.cycle(k, clock())[0]
        clock.advance(1e-3)
    clock.advance(2e-3)
    out[6] = core.cycle(6, clock())[0]                # samples 4 and 5 never happened
    dq = out[6].position - out[3].position
    np.testing.assert_allclose(out[6].velocity, dq / 3e-3, rtol=1e-12, atol=1e-12)


def test_config_errors_name_the_setting():
    chain = hexapod_like_chain(6)
    with pytest.raises(BridgeConfigError, match="command_timeout"):
        BridgeConfig(chain=chain, home=np.zeros(6), joint_names=tuple("abcdef"), command_timeout=1e-5).validate()
    with pytest.raises(BridgeConfigError, match="joint_names"):
        BridgeConfig(chain=chain, home=np.zeros(6), joint_names=("a",)).validate()
    with pytest.raises(BridgeConfigError, match="encoder_offset"):
        BridgeConfig(chain=chain, home=np.zeros(6), joint_names=tuple("abcdef"),
                     encoder_offset=np.full(6, 1 << 24)).validate()


_IDS = sorted(P.BY_ID)


@st.composite
def junk_frames(draw):
    kind = draw(st.sampled_from(["known", "random", "extended", "error"]))
    if kind == "error":
        return can.Message(is_error_frame=True, arbitration_id=draw(st.integers(0, 0x7FF)), check=False)
    if kind == "extended":
        return can.Message(arbitration_id=draw(st.integers(0, (1 << 29) - 1)), is_extended_id=True,
                           data=draw(st.binary(max_size=8)), check=False)
    fid = draw(st.sampled_from(_IDS)) if kind == "known" else draw(st.integers(0, 0x7FF))
    fd = draw(st.booleans())
    data = draw(st.binary(max_size=64 if fd else 8))
    return can.Message(arbitration_id=fid, data=data, is_extended_id=False, is_fd=fd, check=False)


@settings(max_examples=40, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(batch=st.lists(junk_frames(), min_size=1, max_size=8))
def test_random_frames_never_crash_the_bridge(make_pair, channel, batch):
    clock = FakeClock()
    core, dev, sniffer = make_pair(robot=6, run_loop=False, clock_ns=clock, device_kw=SLOW_DAQ,
                                   auto_enable=True, feedback_timeout=0.05)
    core.cycle(0, clock())
    clock.advance(1e-3)
    with open_bus("virtual", channel) as intruder:
        for m in batch:
            intruder.send(m)
        for k in (1, 2):
            core.cycle(k, clock())
            clock.advance(1e-3)
    snap = core.snapshot()
    assert snap["counters"]["internal_errors"] == 0
    if snap["state"] == "fault":
        assert command_sets(drain(sniffer, 0.05), 6)[-1][1] == [0] * 6
    core.shutdown()
    dev.stop()


def test_monotonic_offset_maps_a_stamp_to_its_deadline_on_the_loop_clock(make_pair):
    """bridge_state's monotonic_offset_ns: stamp of sample k minus the offset is the
    deadline of sample k on the loop's clock (mono0 + k dt), so the nodes of this host
    time their hops from it (stats.SampleAges)."""
    import threading
    import time

    got = []
    done = threading.Event()

    def on_sample(s):
        got.append(s)
        if len(got) >= 20:
            done.set()

    core, dev, sniffer = make_pair(robot=6, auto_enable=True, device_kw=SLOW_DAQ, on_sample=on_sample,
                                   stamp0_ns=1_797_000_000_000_000_000)
    assert done.wait(60), f"only {len(got)} samples"
    off = core.monotonic_offset_ns
    mono0 = core.stamp0_ns - off
    assert off != 0 and core.link_state()["monotonic_offset_ns"] == off
    for s in got:
        assert s.stamp_ns - off == mono0 + s.k * core.dt_ns
    # and the deadline was in the past when the sample was published, by less than the run
    assert 0 < time.monotonic_ns() - (got[-1].stamp_ns - off) < 60e9
    core.stop()


def test_lost_feedback_while_disabled_is_counted_and_refuses_enable_without_a_fault(rt):
    """Disabled, the output is zero already: feedback lost for more than the limit (a start-up
    freeze of the bridge's process, a DAQ restarting) is counted, not a fault, and enable is
    refused with the reason until feedback is back; then it enables."""
    core, dev, sniffer, clock, step = rt(feedback_loss_limit=3, feedback_timeout=0.02, auto_enable=False)
    step(2)
    answer = dev._handlers[P.SYNC.frame_id]
    dev._handlers[P.SYNC.frame_id] = lambda codec, data, now: None      # the DAQ stops answering
    step(6)
    snap = core.snapshot()
    assert snap["state"] == "disabled" and snap["counters"]["faults"] == 0
    assert snap["counters"]["feedback_missing"] >= 3
    ok, why = core.enable()
    assert not ok and "no feedback from the DAQ for the last" in why, why
    dev._handlers[P.SYNC.frame_id] = answer                             # it answers again
    step(3)
    ok, why = core.enable()
    assert ok, why
