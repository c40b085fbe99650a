"""What the bridge and the emulated DAQ do with the frames of others, and with their own.

* On a bus that hands a node its own frames back (``udp_multicast``, socketcan or
  ``virtual`` with ``receive_own_messages``, some USB adapters), each drops and counts
  its own echoes, and nothing faults.
* A frame with one of the bridge's identifiers that the bridge did not send is a
  second commander: one fault naming it, one ESTOP, one log line; then ESTOP only
  with the heartbeat (10 Hz).  The same for a DAQ-side frame the DAQ did not send.
* 100 000 frames of the bridge's identifiers, unknown identifiers and malformed
  frames, sent as fast as they can be, against the bridge's real loop thread: what
  the bridge transmits stays on its schedule (counted on a sniffer), its loop and
  its diagnostics keep going, and it stops when told.

The in-process buses never drop a frame, so the sniffer sees every frame the bridge
sends.  The same through processes and udp_multicast:
test/test_hardware_netns.py.
"""
import logging
import threading
import time

import numpy as np
import pytest

from hw_bridge import protocol as P
from hw_bridge.bridge import RX_BUDGET, BridgeConfig, BridgeCore
from hw_bridge.simlink import SimLink
from hw_bridge.testing import bridge_could_send, drain, flood_frames, hexapod_like_chain, six_axis_device
from hw_bridge.transport import Transport, open_bus


def bridge_frames(frames, n=6):
    return [m for m in frames if bridge_could_send(m, n)]


def estops(frames):
    return [P.ESTOP.decode(m.data)[0] for m in bridge_frames(frames) if m.arbitration_id == P.ESTOP.frame_id]


def test_own_echoes_are_dropped_and_counted_and_nothing_faults(rt):
    core, dev, sniffer, clock, step = rt(echo=True)
    assert core.transport.echo is True and dev.transport.echo is True
    step(3)
    for _ in range(100):
        core.submit(core.stamp_of(core.k), np.full(6, 10.0))
        step(1)
    snap = core.snapshot()
    c, can = snap["counters"], snap["can"]
    assert snap["state"] == "enabled" and c["faults"] == 0, snap["reason"]
    assert c["unknown_frames"] == 0 and c["malformed_frames"] == 0 and can["foreign_commander"] == 0
    assert c["commands_applied"] == 100 and c["samples"] >= 100
    # every frame the bridge sent came back and was dropped (the last few may still be queued)
    assert can["frames_sent"] - 10 <= can["own_echoes"] <= can["frames_sent"]
    d = dev.counters()
    assert d["own_echoes"] > 100 and d["foreign_daq_frames"] == 0 and d["unknown_frames"] == 0
    assert dev.state == P.DEV_ENABLED


def test_a_second_commander_faults_once_naming_it_and_estop_is_kept_alive(rt, channel, caplog):
    caplog.set_level(logging.INFO, logger="hw_bridge.bridge")
    core, dev, sniffer, clock, step = rt(echo=True)
    step(3)
    core.submit(core.stamp_of(core.k), np.full(6, 10.0))
    step(2)
    drain(sniffer, 0.05)
    # another commander on the bus sends exactly what this bridge sends
    with open_bus("virtual", channel) as other:
        for k in range(300):
            other.send(P.CONTROL.frame([1, 0, 0, 6, 1000]))
            other.send(P.SYNC.frame([k & 0xFF]))
        # the DAQ (its own thread) answers the 300 SYNCs meanwhile, and on a loaded machine its
        # answers interleave with the 600 frames in the bridge's queue: more ticks (RX_BUDGET
        # frames each) than 20 may be needed to read them all; 80 stay short of a heartbeat
        for _ in range(80):
            step(1)
            if core.snapshot()["can"]["foreign_commander"] >= 600:
                break
        snap = core.snapshot()
        assert snap["state"] == "fault", snap["reason"]
        assert snap["reason"] == "second commander on the bus: CONTROL frame 0x020 not sent by this bridge"
        assert snap["counters"]["faults"] == 1 and snap["can"]["foreign_commander"] == 600
        assert snap["can"]["foreign_last"].startswith("SYNC frame 0x080")
        assert snap["fault_causes"] == [snap["reason"]]
        frames = drain(sniffer, 0.1)
        assert estops(frames) == [P.ESTOP_SOURCES["bridge_fault"]]         # one ESTOP, not 600
        said = [r.getMessage() for r in caplog.records if "second commander" in r.getMessage()]
        assert said == [f"state fault: {snap['reason']}"]
        # while faulted: the schedule only (SYNC and a zero set per sample), ESTOP with the heartbeat
        for k in range(100):
            other.send(P.HEARTBEAT.frame([7, k]))          # (a state the bridge never sends)
        step(1000)                                  # 1 s of the bridge's clock
    frames = bridge_frames(drain(sniffer, 0.2))
    assert len(estops(frames)) == 10
    per_sample = 1 + len(core.layout.commands)
    assert len(frames) <= 1000 * per_sample + 2 * 10
    assert core.snapshot()["counters"]["faults"] == 1
    assert len([r for r in caplog.records if "second commander" in r.getMessage()]) == 1
    # the commander has gone: enable recovers
    assert core.enable()[0]
    step(2)
    assert core.submit(core.stamp_of(core.k), np.full(6, 10.0)) == ""
    step(2)
    assert core.state_name == "enabled"


def test_start_returns_at_once_and_stops_during_the_handshake(channel):
    """Nobody answers and the start-up timeout is long: start() does not wait for the
    DAQ (the handshake runs in the loop thread), and shutdown() ends it."""
    cfg = BridgeConfig(chain=hexapod_like_chain(6), home=np.zeros(6), joint_names=tuple("abcdef"),
                       startup_timeout=30.0)
    core = BridgeCore(cfg, open_bus("virtual", channel))
    core.start()
    assert core.state_name == "disabled" and core.reason == "starting"
    assert core.enable() == (False, "bridge starting: waiting for the DAQ's DEVICE_STATUS")
    assert core.submit(0, np.zeros(6)).startswith("rejected (not_running)")
    thread = core._thread
    core.shutdown()
    assert not thread.is_alive() and core.snapshot()["counters"]["faults"] == 0


@pytest.mark.timeout(240)
def test_a_flood_of_100k_frames_does_not_make_the_bridge_send_more():
    """The bridge's real loop thread (realtime, 1 kHz) with the emulated DAQ on its own
    thread, both on an echoing in-process bus (hw_bridge.simlink with ``echo``: no copy
    of each frame, unlike python-can's ``virtual``, whose copies alone take ~6 s for
    this flood here), the loop closed by a command per sample; then 100 000 flood
    frames as fast as the test can send them."""
    link = SimLink(fd=True, echo=True)
    dev, chain, home = six_axis_device(Transport(link.daq_bus), watchdog_timeout=30.0)
    sniffer, flooder = Transport(link.open_node()), Transport(link.open_node())
    cfg = BridgeConfig(chain=chain, home=home, joint_names=tuple(f"q{i + 1}" for i in range(6)), auto_enable=True,
                       feedback_loss_limit=100_000)        # a busy test machine may starve the DAQ thread
    holder = {}

    def on_sample(s):
        holder["core"].submit(s.stamp_ns, [5.0] * 6)

    core = holder["core"] = BridgeCore(cfg, Transport(link.bridge_bus), on_sample=on_sample)
    assert core.transport.echo is True and dev.transport.echo is True
    dev.start()
    flood = flood_frames(100_000, seed=1, fd=True)
    first = P.BY_ID[flood[0].arbitration_id]
    try:
        core.start()
        t0 = time.monotonic()
        while core.snapshot()["counters"]["commands_applied"] < 300 and time.monotonic() - t0 < 60:
            time.sleep(0.05)
        before = core.snapshot()
        assert before["state"] == "enabled" and before["counters"]["faults"] == 0, before["reason"]
        assert before["can"]["own_echoes"] > 300 and before["can"]["foreign_commander"] == 0
        assert dev.counters()["own_echoes"] > 300 and dev.counters()["foreign_daq_frames"] == 0
        drain(sniffer)
        k0 = core.k
        # diagnostics keep coming: a reader takes snapshots throughout the flood
        snaps, flooding = [], threading.Event()
        flooding.set()

        def watch():
            while flooding.is_set():
                snaps.append(core.snapshot()["sample"])
                time.sleep(0.02)

        watcher = threading.Thread(target=watch, daemon=True)
        watcher.start()
        for m in flood:
            flooder.send(m)
        # until the bridge and the DAQ have read their backlog (the link never drops a frame)
        while link.bridge_bus._inbox.qsize() > 50 or link.daq_bus._inbox.qsize() > 50:
            time.sleep(0.1)
        time.sleep(0.2)
        flooding.clear()
        watcher.join(5)
        k1 = core.k
        after = core.snapshot()
        frames = drain(sniffer)
    finally:
        thread = core._thread
        core.shutdown()
        dev.stop()
        sniffer.shutdown()
        flooder.shutdown()
    c = after["counters"]
    sent = bridge_frames(frames)
    print(f"\nflood: {len(flood)} frames; meanwhile the bridge's loop ran {k1 - k0} samples and read "
          f"{after['can']['frames_received'] - before['can']['frames_received']} frames, "
          f"{c['rx_budget_exhausted']} ticks taking RX_BUDGET={RX_BUDGET}; the sniffer saw {len(sent)} frames "
          f"of the bridge, {len(estops(sent))} of them ESTOP; faults {c['faults']}: {after['fault_causes']}; "
          f"{len(snaps)} snapshots during the flood")
    assert not thread.is_alive()                                     # it stopped when told
    # one fault, named after the first flood frame (the bridge's identifier, another's content)
    assert after["state"] == "fault" and c["faults"] == 1
    assert after["reason"] == (f"second commander on the bus: {first.name} frame 0x{first.frame_id:03x} "
                               "not sent by this bridge")
    assert c["unknown_frames"] > 0 and c["malformed_frames"] > 0 and after["can"]["foreign_commander"] > 0
    assert len(after["fault_causes"]) >= 4                           # unknown, malformed, error frames too
    # the loop kept its schedule and was never stuck, and the diagnostics kept coming
    assert k1 - k0 > 100 and len(snaps) > 10 and snaps == sorted(snaps) and snaps[-1] > snaps[0]
    # what the bridge sent: per sample a SYNC, at most one command set from the loop and one
    # from the command callback; ESTOP once on the fault, then with the heartbeat (10 Hz)
    per_sample = 1 + 2 * len(core.layout.commands)
    assert len(sent) <= (k1 - k0 + 2) * per_sample + 2 * ((k1 - k0) // 100 + 2)
    assert 1 <= len(estops(sent)) <= 1 + (k1 - k0) // 100 + 1
