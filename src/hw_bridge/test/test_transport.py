"""The transport wrapper: any python-can interface by name, errors as TransportError,
counters, shutdown safe twice, context manager."""
import time

import can
import pytest

from hw_bridge import protocol as P
from hw_bridge.transport import OPENERS, Transport, TransportError, open_bus, parse_options, register_interface


def test_parse_options():
    assert parse_options("") == {}
    assert parse_options("receive_own_messages=true, rx_queue_size=10,x=1.5,name=abc") == {
        "receive_own_messages": True, "rx_queue_size": 10, "x": 1.5, "name": "abc"}
    with pytest.raises(ValueError, match="key=value"):
        parse_options("novalue")
    with pytest.raises(ValueError, match="invalid key"):
        parse_options("1x=2")


def test_virtual_send_receive_and_counters(channel):
    with open_bus("virtual", channel) as a, open_bus("virtual", channel) as b:
        msg = P.SYNC.frame([3])
        a.send(msg)
        got = b.recv(1.0)
        assert got.arbitration_id == P.SYNC.frame_id and bytes(got.data) == bytes([3])
        assert a.frames_sent == 1 and b.frames_received == 1
        assert a.busy_time == pytest.approx(P.classic_frame_bits(1) / 1e6)
        assert b.recv(0.0) is None
        assert a.state == "active"


def test_shutdown_is_safe_twice_and_later_use_raises(channel):
    t = open_bus("virtual", channel)
    t.shutdown()
    t.shutdown()
    assert t.closed
    with pytest.raises(TransportError):
        t.send(P.SYNC.frame([0]))
    with pytest.raises(TransportError):
        t.recv(0.0)


def test_unknown_interface_is_a_transport_error(channel):
    with pytest.raises(TransportError, match="no_such_interface"):
        open_bus("no_such_interface", channel)


class _BusOff(can.BusABC):
    """A bus whose controller went bus-off: every send fails."""

    def __init__(self, channel=None, **kwargs):
        super().__init__(channel=channel, **kwargs)
        self.channel_info = "bus-off test double"

    def send(self, msg, timeout=None):
        raise can.CanOperationError("bus off")

    def _recv_internal(self, timeout):
        return None, False

    @property
    def state(self):
        return can.BusState.ERROR


def test_send_errors_become_transport_errors_and_are_counted(channel):
    register_interface("busoff_test", lambda *a, **k: _BusOff())
    try:
        t = open_bus("busoff_test", channel)
        with pytest.raises(TransportError, match="bus off"):
            t.send(P.SYNC.frame([0]))
        assert t.send_errors == 1 and t.state == "error"
        t.shutdown()
    finally:
        OPENERS.pop("busoff_test")


def test_wraps_any_busabc():
    t = Transport(_BusOff(), name="x")
    assert t.name == "x" and not t.closed
    t.shutdown()


def _echoing(channel, **kw):
    """A virtual bus that hands its own frames back, as udp_multicast does."""
    return open_bus("virtual", channel, options={"receive_own_messages": True}, **kw)


def test_own_echoes_are_dropped_and_counted(channel):
    with _echoing(channel) as a, open_bus("virtual", channel) as b:
        assert a.echo is True and b.echo is False
        for i in range(5):
            a.send(P.SYNC.frame([i]))
        assert a.recv(0.05) is None                      # its five echoes, skipped
        assert a.own_echoes == 5 and a.frames_received == 5
        b.send(P.SYNC.frame([9]))
        got = a.recv(0.5)                                # another node's frame is returned
        assert got is not None and bytes(got.data) == b"\x09"
        assert a.counters()["own_echoes"] == 5 and a.counters()["echo"] == "echoes"
        # bus time is counted once per frame: the five sent, the one received
        assert a.busy_time == pytest.approx(6 * P.classic_frame_bits(1) / 1e6)


def test_a_foreign_copy_of_an_own_frame_is_returned_once(channel):
    """Each frame sent absorbs one received frame: an identical frame from another node
    leaves one of the two unmatched, so the reader sees one foreign frame."""
    with _echoing(channel) as a, open_bus("virtual", channel) as b:
        a.send(P.CONTROL.frame([0, 0, 0, 2, 1000]))
        b.send(P.CONTROL.frame([0, 0, 0, 2, 1000]))
        got = [a.recv(0.2), a.recv(0.05)]
        assert sum(m is not None for m in got) == 1 and a.own_echoes == 1


def test_an_identical_frame_after_the_echo_window_is_not_an_echo(channel):
    with open_bus("virtual", channel) as a, open_bus("virtual", channel) as b:
        t = Transport(a.bus, echo=True, echo_window=0.01, name="short window")
        t.send(P.SYNC.frame([7]))                        # the virtual bus does not echo it
        time.sleep(0.03)
        assert t.recv(0.0) is None                       # the queue seen empty, 30 ms later
        b.send(P.SYNC.frame([7]))
        assert t.recv(0.5) is not None and t.own_echoes == 0


def test_echoes_are_learnt_on_an_interface_of_unknown_behaviour(channel):
    """Neither 'echoing' nor 'not echoing' is known for most interfaces: after ECHO_PROBE
    frames the transport judges by how many came back."""
    from hw_bridge.transport import ECHO_PROBE

    register_interface("echo_test", lambda i, ch, br, fd, dbr, opts: can.Bus(
        interface="virtual", channel=ch, receive_own_messages=opts.pop("echo_test_own")))
    try:
        for own, verdict in ((True, "echoes"), (False, "no echo")):
            ch = f"{channel}-{own}"
            with open_bus("echo_test", ch, options={"echo_test_own": own}) as t, open_bus("virtual", ch) as other:
                assert t.echo is None and t.counters()["echo"] == "learning"
                for i in range(ECHO_PROBE):
                    t.send(P.SYNC.frame([i]))
                assert t.recv(0.01) is None
                time.sleep(0.06)                         # past the echo window of the last probe
                assert t.recv(0.0) is None
                assert t.counters()["echo"] == verdict, own
                echoes = t.own_echoes
                t.send(P.SYNC.frame([200]))
                other.send(P.SYNC.frame([200]))          # a copy from another node
                got = t.recv(0.5)
                assert got is not None and bytes(got.data) == bytes([200])
                assert t.recv(0.05) is None              # the echo (if any) was dropped, not returned
                assert t.own_echoes == echoes + own      # and counted
    finally:
        OPENERS.pop("echo_test")


def test_a_failed_send_is_not_expected_back():
    t = Transport(_BusOff(), echo=True)
    with pytest.raises(TransportError):
        t.send(P.SYNC.frame([0]))
    assert not t._pending
