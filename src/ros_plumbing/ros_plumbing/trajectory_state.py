"""The trajectory's state as the other nodes (and the recorder) see it: ``trajectory_state``.

The trajectory node publishes a ``diagnostic_msgs/DiagnosticStatus`` on
``trajectory_state`` (in the robot's namespace) on every change of state and with its
diagnostics (2 Hz), reliable and transient local (depth 1) like ``bridge_state``:

* ``level``   OK while the path runs or has finished, WARN otherwise
* ``message`` ``"<state>: <reason>"``
* ``values``  ``state``: waiting (the robot is not at the start pose, or no sample yet)
              | holding (the start pose is held until the loop is closed: the start
              handshake, docs/INTERFACES.md) | running | paused (the bridge does not apply
              the commands: the path clock stands, the reference follows the measured
              pose) | rejoining (the move from the measured pose back onto the path) |
              finished | goal (the motion to a goal given at run time) | at_goal (the
              goal pose held at rest);
              ``reason``; ``t0_ns`` (stamp of the sample at which the path started, -1
              before); ``path_time`` (s, of the last reference published);
              ``pauses`` (since the start); ``stood_s`` (sample time the path clock stood
              still after the start: pauses and rejoins); ``epoch`` (the bridge's enable
              epoch the path last ran in)

:func:`encode` / :func:`decode` are the one definition of that layout.
"""
from __future__ import annotations

from dataclasses import dataclass, fields

from diagnostic_msgs.msg import DiagnosticStatus, KeyValue

TOPIC = "trajectory_state"
STATES = ("waiting", "holding", "running", "paused", "rejoining", "finished", "goal", "at_goal")
#: the states in which the trajectory node drives the robot, the loop closed (level OK)
ENGAGED = ("running", "finished", "goal", "at_goal")


@dataclass(frozen=True)
class TrajectoryState:
    state: str
    reason: str = ""
    t0_ns: int = -1
    path_time: float = 0.0
    pauses: int = 0
    stood_s: float = 0.0
    epoch: int = 0

    @property
    def started(self) -> bool:
        return self.t0_ns >= 0


def encode(s: TrajectoryState, name: str) -> DiagnosticStatus:
    level = DiagnosticStatus.OK if s.state in ENGAGED else DiagnosticStatus.WARN
    msg = DiagnosticStatus(level=level, name=name, message=f"{s.state}: {s.reason}")
    msg.values = [KeyValue(key=f.name, value=repr(getattr(s, f.name)) if f.type == "float" else
                           str(getattr(s, f.name))) for f in fields(s)]
    return msg


def decode(msg: DiagnosticStatus) -> tuple[TrajectoryState | None, str]:
    """(state, "") or (None, why) for a message that is not a trajectory state."""
    v = {kv.key: kv.value for kv in msg.values}
    if "state" not in v:
        return None, "trajectory_state: malformed (no state)"
    if v["state"] not in STATES:
        return None, f"trajectory_state: unknown state {v['state']!r}"
    conv = {"int": int, "float": float, "str": str}
    try:
        return TrajectoryState(**{f.name: conv[f.type](v[f.name]) for f in fields(TrajectoryState)
                                  if f.name in v}), ""
    except (KeyError, ValueError) as exc:
        return None, f"trajectory_state: malformed ({exc})"
