"""The inline link of ``backend:=sim`` (hw_bridge.simlink): who receives which frame,
in which thread, and the emulated DAQ served on it behaving as on a bus of its own."""
import threading
import time

import can
import numpy as np
import pytest

from hw_bridge import protocol as P
from hw_bridge.simlink import SimLink
from hw_bridge.testing import FakeClock, command_sets, drain
from hw_bridge.transport import Transport

MS = 1_000_000


def frame(i):
    return can.Message(arbitration_id=0x100 + i, data=bytes([i]), is_extended_id=False)


def test_frames_reach_the_other_end_and_every_node():
    link = SimLink()
    bridge, daq, node = Transport(link.bridge_bus), Transport(link.daq_bus), Transport(link.open_node())
    bridge.send(frame(1))
    daq.send(frame(2))
    node.send(frame(3))
    assert [m.arbitration_id for m in drain(daq)] == [0x101, 0x103]
    assert [m.arbitration_id for m in drain(bridge)] == [0x102, 0x103]
    assert [m.arbitration_id for m in drain(node)] == [0x101, 0x102]
    assert bridge.frames_sent == 1 and bridge.frames_received == 2 and bridge.busy_time > 0
    for t in (bridge, daq, node):
        t.shutdown()


def test_the_handler_runs_in_the_sending_thread_before_send_returns():
    link = SimLink()
    bridge, daq = Transport(link.bridge_bus), Transport(link.daq_bus)
    seen = []

    def handler(msg):
        seen.append((msg.arbitration_id, threading.current_thread()))
        daq.send(frame(9))                          # the answer is queued before send returns

    link.serve(handler)
    bridge.send(frame(1))
    assert seen == [(0x101, threading.current_thread())]
    assert bridge.recv(0).arbitration_id == 0x109
    assert daq.recv(0) is None                      # served frames are not queued as well
    link.serve(None)
    bridge.send(frame(2))
    assert daq.recv(0).arbitration_id == 0x102 and len(seen) == 1


def test_recv_blocks_until_a_frame_or_the_timeout():
    link = SimLink()
    bridge, daq = Transport(link.bridge_bus), Transport(link.daq_bus)
    t0 = time.monotonic()
    assert bridge.recv(0.02) is None and time.monotonic() - t0 >= 0.015
    threading.Timer(0.02, lambda: daq.send(frame(4))).start()
    assert bridge.recv(5.0).arbitration_id == 0x104


def test_a_shut_down_daq_end_loses_the_frames_and_a_shut_down_end_cannot_send():
    link = SimLink()
    bridge, daq = Transport(link.bridge_bus), Transport(link.daq_bus)
    link.serve(lambda msg: pytest.fail("served after shutdown"))
    daq.shutdown()
    bridge.send(frame(1))                           # nobody on the other end: lost, no error
    bridge.shutdown()
    with pytest.raises(can.CanError):
        link.bridge_bus.send(frame(2))


def test_inline_daq_answers_sync_with_no_waiting(make_pair):
    """SYNC(k) returns with the feedback of k queued: the cycle needs no feedback time."""
    clock = FakeClock()
    core, dev, sniffer = make_pair(robot=6, link="inline", run_loop=False, clock_ns=clock, auto_enable=True,
                                   feedback_timeout=1e-9, device_kw={"watchdog_timeout": 30.0})
    for k in range(5):
        sample, waited = core.cycle(k, clock())
        assert sample is not None and sample.k == k
        clock.advance(1e-3)
    assert core.submit(core.stamp_of(4), np.full(6, 50.0)) == ""
    codes = command_sets(drain(sniffer), 6)[-1][1]
    np.testing.assert_array_equal(dev.codes, codes)        # latched when submit returned
    snap = core.snapshot()["counters"]
    assert snap["feedback_late"] == 0 and snap["feedback_missing"] == 0 and dev.syncs == 5


def test_inline_daq_stopped_means_lost_feedback_and_a_fault(make_pair):
    clock = FakeClock()
    core, dev, sniffer = make_pair(robot=6, link="inline", run_loop=False, clock_ns=clock, auto_enable=True,
                                   feedback_timeout=0.002, feedback_loss_limit=3,
                                   device_kw={"watchdog_timeout": 30.0})
    for k in range(2):
        core.cycle(k, clock())
        clock.advance(1e-3)
    dev.stop(shutdown_transport=False)
    for k in range(2, 6):
        assert core.cycle(k, clock())[0] is None
        clock.advance(1e-3)
    snap = core.snapshot()
    assert snap["state"] == "fault" and "no feedback" in snap["reason"]


def test_inline_daq_housekeeping_sends_status_and_trips_the_watchdog_without_frames():
    """No frame arrives: the 10 Hz status still goes out, and the watchdog trips on time
    (the plant integrated under the old output exactly up to the trip)."""
    from hw_bridge.testing import six_axis_device
    link = SimLink()
    bridge = Transport(link.bridge_bus)
    dev, chain, home = six_axis_device(Transport(link.daq_bus), watchdog_timeout=0.05, status_period=0.02)
    dev.serve_inline(link)
    try:
        bridge.send(P.CONTROL.frame([1, 0, 0, 6, 1000]))
        assert dev.state == P.DEV_ENABLED
        drain(bridge)
        t0 = time.monotonic()
        frames = []
        while time.monotonic() - t0 < 0.3:
            m = bridge.recv(0.05)
            if m is not None:
                frames.append((time.monotonic() - t0, m))
        ids = [m.arbitration_id for _, m in frames]
        assert ids.count(P.DEVICE_STATUS.frame_id) >= 5
        errors = [(t, P.DEVICE_ERROR.decode_dict(m.data)) for t, m in frames
                  if m.arbitration_id == P.DEVICE_ERROR.frame_id]
        assert errors and errors[0][1]["code"] == P.ERROR_CODES["watchdog"]
        assert 0.03 < errors[0][0] < 0.2
        assert dev.state == P.DEV_WATCHDOG and dev.watchdog_trips == 1
    finally:
        dev.stop()
        bridge.shutdown()
