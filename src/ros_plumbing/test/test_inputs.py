"""Input freshness, the bridge's state as the nodes read it, the trajectory_state layout."""
from diagnostic_msgs.msg import DiagnosticStatus, KeyValue

from ros_plumbing import diagnostics as diag
from ros_plumbing.bridge_state import BridgeState, encode
from ros_plumbing.inputs import InputWatch, check_all, summary, with_inputs
from ros_plumbing.trajectory_state import TrajectoryState, decode as decode_traj, encode as encode_traj

MS = 1_000_000


class Clock:
    def __init__(self):
        self.t = 0

    def __call__(self):
        return self.t


class Log:
    """Collects what a node would log."""

    def __init__(self):
        self.lines = []

    def error(self, text):
        self.lines.append(("error", text))

    def info(self, text):
        self.lines.append(("info", text))


def test_an_input_is_waiting_fresh_or_stale_and_each_change_is_logged_once():
    clock, log = Clock(), Log()
    w = InputWatch("pose", 0.5, log, clock=clock)
    assert w.state() == "waiting" and w.status()[0] == diag.WARN and "none received yet" in w.status()[1]
    assert not w.check() and log.lines == []          # waiting at start-up is not logged
    clock.t = 100 * MS
    w.seen()
    assert w.check() and w.fresh() and w.status() == (diag.OK, "")
    for t in range(101, 600, 7):                      # a 1 kHz stream: no log line per sample
        clock.t = t * MS
        w.seen()
        assert not w.check()
    clock.t = 598 * MS + 600 * MS
    assert w.check() and w.state() == "stale"
    assert w.status()[0] == diag.ERROR and "last received 600 ms ago" in w.status()[1]
    for _ in range(5):
        clock.t += 100 * MS
        assert not w.check()                          # said once
    w.seen()
    assert w.check() and w.fresh()
    assert log.lines == [("error", "pose: stale, nothing received for 600 ms"),
                         ("info", "pose: received again after 1100 ms")]


def test_summary_names_every_input_that_is_not_fresh_with_its_age():
    clock, log = Clock(), Log()
    a, b, c = (InputWatch(n, 0.5, log, clock=clock) for n in ("pose", "desired", "bridge_state"))
    a.seen()
    b.seen()
    clock.t = 700 * MS
    a.seen()
    assert check_all([a, b, c])                       # b went stale
    level, msg, values = summary([a, b, c])
    assert level == diag.ERROR
    assert msg == "desired: stale, last received 700 ms ago; bridge_state: none received yet (700 ms)"
    assert values == {"pose_age_ms": 0.0, "desired_age_ms": 700.0, "bridge_state_age_ms": "none"}
    assert with_inputs(diag.OK, "ok", [a])[:2] == (diag.OK, "ok")
    assert with_inputs(diag.WARN, "frozen", [a, b])[:2] == (diag.ERROR, "desired: stale, last received "
                                                                       "700 ms ago; frozen")


def test_the_bridge_applies_a_sample_only_when_enabled_for_it_and_fresh(node):
    from ros_plumbing.inputs import BridgeLink
    changes = []
    link = BridgeLink(node, 0.5, on_change=lambda a, b: changes.append((a, b)))
    assert link.engaged(5 * MS) == (False, "no bridge_state received yet")
    enabled = BridgeState("enabled", "enabled", sample=3, accept_from_ns=4 * MS, epoch=1)
    link._on_msg(encode(enabled, "b"))
    assert link.engaged(5 * MS) == (True, "")
    assert link.engaged(3 * MS) == (False, "bridge enabled after this sample")
    link._on_msg(encode(BridgeState("timeout", "timeout: no fresh command", epoch=1), "b"))
    assert link.engaged(5 * MS) == (False, "bridge timeout: timeout: no fresh command")
    link._on_msg(encode(BridgeState("timeout", "timeout: no fresh command", epoch=1), "b"))   # no change
    link._on_msg(DiagnosticStatus(values=[KeyValue(key="state", value="flying")]))         # refused
    assert [b.state for _, b in changes] == ["enabled", "timeout"] and link.rejected == 1
    link.watch.last_ns -= 10**9                        # a second without bridge_state
    assert link.engaged(5 * MS)[1].startswith("bridge_state stale")


def test_trajectory_state_round_trip_and_malformed_messages():
    for st in (TrajectoryState("holding", "until the loop is closed"),
               TrajectoryState("paused", "bridge estop: e-stop", t0_ns=1_700_000_000_123_456_789, path_time=1.25,
                               pauses=2, stood_s=0.35, epoch=3)):
        msg = encode_traj(st, "fivebar/trajectory")
        assert msg.level == DiagnosticStatus.WARN and msg.message.startswith(st.state)
        assert decode_traj(msg) == (st, "")
    assert encode_traj(TrajectoryState("running", t0_ns=0), "t").level == DiagnosticStatus.OK
    assert decode_traj(DiagnosticStatus()) == (None, "trajectory_state: malformed (no state)")
    assert "unknown state 'flying'" in decode_traj(DiagnosticStatus(values=[KeyValue(key="state", value="flying")]))[1]
    bad = DiagnosticStatus(values=[KeyValue(key="state", value="running"), KeyValue(key="t0_ns", value="x")])
    assert "malformed" in decode_traj(bad)[1]
