"""Parameter declaration, robot loading, statistics and diagnostics shared by the nodes."""
from __future__ import annotations

import math
import time
from collections import deque

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor
from rclpy.node import Node
from rclpy.parameter import Parameter

from robot_models.base import ConfigError
from robot_models.description import RobotDescription, load_description

from .node_main import NodeConfigError

MODES = ("realtime", "lockstep")


def declare(node: Node, name: str, default, description: str, *, lo=None, hi=None,
            choices: tuple | None = None, allow_nan: bool = False):
    """Declare a scalar parameter with a description (a range for numbers, or a set of
    choices for strings) and return its validated value; errors name the parameter."""
    desc = ParameterDescriptor(description=description + (f" One of {list(choices)}." if choices else ""))
    if isinstance(default, float) and lo is not None:
        desc.floating_point_range = [FloatingPointRange(from_value=float(lo), to_value=float(hi), step=0.0)]
    elif isinstance(default, int) and not isinstance(default, bool) and lo is not None:
        desc.integer_range = [IntegerRange(from_value=int(lo), to_value=int(hi), step=1)]
    try:
        value = node.declare_parameter(name, default, desc).value
    except Exception as exc:      # rclpy raises on out-of-range or wrongly typed overrides
        raise NodeConfigError(f"parameter {name}: {exc}") from None
    if choices is not None and value not in choices:
        raise NodeConfigError(f"parameter {name}: {value!r} is not one of {list(choices)}")
    if isinstance(value, float) and not math.isfinite(value) and not (allow_nan and math.isnan(value)):
        raise NodeConfigError(f"parameter {name}: must be finite, got {value!r}")
    return value


def declare_array(node: Node, name: str, description: str, default=None) -> list[float]:
    """A double-array parameter; empty means "use the robot description's value"."""
    desc = ParameterDescriptor(description=description + " Empty: the robot description's value.")
    try:
        value = node.declare_parameter(name, Parameter.Type.DOUBLE_ARRAY if not default else list(default),
                                       desc).value
    except Exception as exc:
        raise NodeConfigError(f"parameter {name}: {exc}") from None
    value = list(value or [])
    if not all(isinstance(v, (int, float)) and math.isfinite(v) for v in value):
        raise NodeConfigError(f"parameter {name}: must be finite numbers, got {value!r}")
    return value


def declare_robot(node: Node, default_robot: str) -> RobotDescription:
    """The ``robot`` and ``robot_description`` parameters, loaded and validated."""
    name = declare(node, "robot", default_robot, "Robot name (robot_models/robots/<name>.yaml).")
    path = declare(node, "robot_description", "", "Path of a robot description YAML that replaces the "
                   "built-in one (same schema). Empty: use the built-in description of 'robot'.")
    try:
        desc = load_description(path or name)
    except ConfigError as exc:
        raise NodeConfigError(f"parameter {'robot_description' if path else 'robot'}: {exc}") from None
    if path and desc.name != name:
        raise NodeConfigError(f"parameter robot_description: describes {desc.name!r}, robot is {name!r}")
    return desc


def declare_realtime_priority(node: Node) -> int:
    """The ``realtime_priority`` parameter of a pose_control node (node_main.run applies it)."""
    return declare(node, "realtime_priority", 0, "SCHED_FIFO priority of every thread of this node's process "
                   "(executor and DDS threads), applied once the node is built; below the bridge's "
                   "executor_priority (45) so that the bridge preempts it. Needs CAP_SYS_NICE or an rtprio "
                   "limit, else a warning and normal scheduling. 0: normal scheduling. For the nodes on the "
                   "sensor -> command path (forward_kinematics, controller) in realtime runs on a small PC: "
                   "docs/PERFORMANCE.md.", lo=0, hi=99)


def declare_mode(node: Node) -> tuple[str, bool]:
    """``mode`` and ``qos_reliable`` (default: reliable in lockstep, best effort in realtime)."""
    mode = declare(node, "mode", "realtime", "Timing mode of the stack (docs/INTERFACES.md).", choices=MODES)
    desc = ParameterDescriptor(description="Reliable QoS for the 1 kHz streams (unset: reliable in lockstep, "
                               "best effort in realtime). Every node of the stack must agree.")
    try:
        rel = node.declare_parameter("qos_reliable", Parameter.Type.BOOL, desc).value
    except Exception as exc:
        raise NodeConfigError(f"parameter qos_reliable: {exc}") from None
    return mode, (mode == "lockstep") if rel is None else bool(rel)


class Stats:
    """Rolling window of a timing figure (µs), with percentiles for diagnostics."""

    def __init__(self, window: int = 2000):
        self.values = deque(maxlen=window)
        self.count = 0

    def add(self, v: float):
        self.values.append(v)
        self.count += 1

    def summary(self) -> dict[str, float]:
        if not self.values:
            return {}
        a = np.fromiter(self.values, dtype=float)
        return {"p50": float(np.median(a)), "p99": float(np.percentile(a, 99)), "max": float(a.max())}


class Throttle:
    """At most one log per ``period`` seconds per key; counts what it suppressed."""

    def __init__(self, period: float = 2.0):
        self.period = period
        self.last: dict[str, float] = {}
        self.suppressed: dict[str, int] = {}

    def __call__(self, key: str) -> bool:
        now = time.monotonic()
        if now - self.last.get(key, -1e9) >= self.period:
            self.last[key] = now
            return True
        self.suppressed[key] = self.suppressed.get(key, 0) + 1
        return False


def status(name: str, hardware_id: str, level, message: str, values: dict) -> DiagnosticStatus:
    """A DiagnosticStatus; ``level`` is one of OK, WARN, ERROR, STALE below."""
    st = DiagnosticStatus(level=level, name=name, message=message, hardware_id=hardware_id)
    st.values = [KeyValue(key=str(k), value=_fmt(v)) for k, v in values.items()]
    return st


def _fmt(v) -> str:
    if isinstance(v, float):
        return f"{v:.6g}"
    if isinstance(v, dict):
        return ", ".join(f"{k}={_fmt(x)}" for k, x in v.items())
    return str(v)


def diagnostics_msg(node: Node, statuses: list[DiagnosticStatus]) -> DiagnosticArray:
    msg = DiagnosticArray()
    msg.header.stamp = node.get_clock().now().to_msg()
    msg.status = statuses
    return msg


OK = DiagnosticStatus.OK
WARN = DiagnosticStatus.WARN
ERROR = DiagnosticStatus.ERROR
STALE = DiagnosticStatus.STALE
