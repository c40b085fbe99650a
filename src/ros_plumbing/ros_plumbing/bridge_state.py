"""The bridge's state as the other nodes see it: the ``bridge_state`` topic.

The bridge publishes a ``diagnostic_msgs/DiagnosticStatus`` on ``bridge_state`` (in the
robot's namespace) on every change of state and at a few Hz, reliable and transient
local (depth 1), so a node that starts late gets the current state at once:

* ``level``   OK: enabled and applying the controller's commands; WARN: enabled but not
              (yet) applying, disabled, timeout or e-stop; ERROR: fault
* ``name``    the bridge's node name, ``message`` ``"<state>: <reason>"``
* ``values``  ``state`` (disabled | enabled | timeout | estop | fault), ``reason``,
              ``sample`` (the sample k being served), ``accept_from_ns`` (commands
              stamped before this are ignored: the enable), ``applied_ns`` (stamp of
              the last command applied, -1 none), ``applying`` (true | false: the
              command of one of the last few samples was applied),
              ``commands_applied`` (before sample k's period began: two states give
              the commands applied in the periods between them), ``epoch`` (counts the enables: a new epoch means the
              loop was opened and closed again), ``monotonic_offset_ns`` (a sample's
              stamp minus its deadline on the bridge host's CLOCK_MONOTONIC: the nodes of
              that host time their hops with it; 0 in lockstep)

:func:`encode` and :func:`decode` are the one definition of that layout; ROS-free
apart from the message type.  ``ros2 topic echo /fivebar/bridge_state`` shows it as is.
"""
from __future__ import annotations

from dataclasses import dataclass

from diagnostic_msgs.msg import DiagnosticStatus, KeyValue

TOPIC = "bridge_state"
STATES = ("disabled", "enabled", "timeout", "estop", "fault")


@dataclass(frozen=True)
class BridgeState:
    """What a node needs to know about the bridge (see the module docstring)."""
    state: str
    reason: str = ""
    sample: int = -1
    accept_from_ns: int = 0
    applied_ns: int = -1
    applying: bool = False
    commands_applied: int = 0
    epoch: int = 0
    monotonic_offset_ns: int = 0

    @property
    def closed(self) -> bool:
        """The loop is closed: the bridge is enabled and applies the controller's commands."""
        return self.state == "enabled" and self.applying

    @property
    def accepting(self) -> bool:
        """The bridge would apply a fresh command (enabled, or timed out and resuming)."""
        return self.state in ("enabled", "timeout")


def encode(s: BridgeState, name: str, hardware_id: str = "") -> DiagnosticStatus:
    level = (DiagnosticStatus.ERROR if s.state == "fault" else
             DiagnosticStatus.OK if s.closed else DiagnosticStatus.WARN)
    msg = DiagnosticStatus(level=level, name=name, message=f"{s.state}: {s.reason}", hardware_id=hardware_id)
    msg.values = [KeyValue(key="state", value=s.state), KeyValue(key="reason", value=s.reason),
                  KeyValue(key="sample", value=str(s.sample)),
                  KeyValue(key="accept_from_ns", value=str(s.accept_from_ns)),
                  KeyValue(key="applied_ns", value=str(s.applied_ns)),
                  KeyValue(key="applying", value="true" if s.applying else "false"),
                  KeyValue(key="commands_applied", value=str(s.commands_applied)),
                  KeyValue(key="epoch", value=str(s.epoch)),
                  KeyValue(key="monotonic_offset_ns", value=str(s.monotonic_offset_ns))]
    return msg


def decode(msg: DiagnosticStatus) -> tuple[BridgeState | None, str]:
    """(state, "") or (None, why) for a message that is not a bridge state."""
    v = {kv.key: kv.value for kv in msg.values}
    try:
        state = v["state"]
        if state not in STATES:
            return None, f"bridge_state: unknown state {state!r}"
        return BridgeState(state=state, reason=v.get("reason", ""), sample=int(v.get("sample", -1)),
                           accept_from_ns=int(v.get("accept_from_ns", 0)),
                           applied_ns=int(v.get("applied_ns", -1)), applying=v.get("applying") == "true",
                           commands_applied=int(v.get("commands_applied", 0)),
                           epoch=int(v.get("epoch", 0)),
                           monotonic_offset_ns=int(v.get("monotonic_offset_ns", 0))), ""
    except (KeyError, ValueError) as exc:
        return None, f"bridge_state: malformed ({exc})"


def qos():
    """Reliable, transient local, depth 1: a late subscriber gets the current state."""
    from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
    return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1, reliability=ReliabilityPolicy.RELIABLE,
                      durability=DurabilityPolicy.TRANSIENT_LOCAL)
