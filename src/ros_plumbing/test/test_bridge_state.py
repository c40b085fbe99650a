"""The bridge_state layout: what the bridge encodes, the other nodes decode, exactly."""
from diagnostic_msgs.msg import DiagnosticStatus, KeyValue

from ros_plumbing.bridge_state import BridgeState, decode, encode


def test_round_trip_and_levels():
    for s, level in [(BridgeState("enabled", "ok", 12, 5, 11, True, 7, 2), DiagnosticStatus.OK),
                     (BridgeState("enabled", "ok", 12, 5, 11, True, 7, 2, 1_797_000_000_123_456_789),
                      DiagnosticStatus.OK),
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


def test_sample_ages_use_the_bridge_clock_offset_and_nothing_without_it():
    import time

    from ros_plumbing.stats import SampleAges

    ages = SampleAges("pose_in", "command_out")
    ages.mark("pose_in", 5)                     # no offset (lockstep, no bridge_state): nothing
    assert ages.summary() == {}
    # a sample whose deadline on CLOCK_MONOTONIC was 2 ms ago, stamped on another clock
    offset = 1_797_000_000_000_000_000 - time.monotonic_ns()
    ages.offset_ns = offset
    stamp = time.monotonic_ns() - 2_000_000 + offset
    ages.mark("pose_in", stamp)
    got = ages.summary()
    assert set(got) == {"age_pose_in_us"} and got["age_pose_in_us"]["count"] == 1
    assert 2000.0 <= got["age_pose_in_us"]["p50"] < 2000.0 + 1e6     # 2 ms plus this test's own delay
