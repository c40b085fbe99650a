"""The bridge_state layout: what the bridge encodes, the other nodes decode, exactly."""
from diagnostic_msgs.msg import DiagnosticStatus, KeyValue

from ros_plumbing.bridge_state import BridgeState, decode, encode


def test_round_trip_and_levels():
    for s, level in [(BridgeState("enabled", "ok", 12, 5, 11, True, 7, 2), DiagnosticStatus.OK),
                     (BridgeState("enabled", "waiting for the first command", 3, 5, -1, False, 0, 1),
                      DiagnosticStatus.WARN),
                     (BridgeState("timeout", "no command for 20 ms", 40, 5, 11, False, 7, 2), DiagnosticStatus.WARN),
                     (BridgeState("fault", "DAQ error: plant_failure", 40, 5, 11, False, 7, 2),
                      DiagnosticStatus.ERROR)]:
        msg = encode(s, "/fivebar/hw_bridge")
        assert msg.level == level
        assert msg.message.startswith(s.state + ": ")
        back, why = decode(msg)
        assert why == "" and back == s


def test_closed_only_when_enabled_and_applying():
    assert BridgeState("enabled", applying=True).closed
    assert not BridgeState("enabled", applying=False).closed
    assert not BridgeState("timeout", applying=True).closed
    assert BridgeState("timeout").accepting and not BridgeState("estop").accepting


def test_malformed_messages_are_refused_with_a_reason():
    back, why = decode(DiagnosticStatus(values=[KeyValue(key="state", value="running")]))
    assert back is None and "unknown state 'running'" in why
    back, why = decode(DiagnosticStatus(values=[KeyValue(key="reason", value="x")]))
    assert back is None and "malformed" in why
    back, why = decode(DiagnosticStatus(values=[KeyValue(key="state", value="enabled"),
                                                KeyValue(key="sample", value="abc")]))
    assert back is None and "malformed" in why
