"""The transport wrapper: any python-can interface by name, errors as TransportError,
counters, shutdown safe twice, context manager."""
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
