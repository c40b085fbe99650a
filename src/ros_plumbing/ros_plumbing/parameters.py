"""Parameter declaration shared by every node of the stack (one implementation).

:func:`declare` declares a parameter with its description, range or choices and
read-only flag, and returns its validated value; every error is a
:class:`~ros_plumbing.node_main.NodeConfigError` that names the parameter, so a bad
value stops the node at start-up with exit code 2 (node_main.run).

A parameter is read at start-up only unless its node applies it live:
:func:`refuse_live_changes` (installed by node_main.run once the node is built) answers
every later change of another parameter, e.g. ``ros2 param set``, unsuccessful with
:func:`start_up_only_reason`, so that no change "succeeds" without effect.  The
parameters a node names in its ``LIVE_PARAMETERS`` stay settable, judged as a whole by the
node's ``check_live_change`` and completed by its ``complete_live_change`` (both
optional: :func:`refuse_live_changes`); the controller's gains and law are
(pose_control.controller_node).  Those that can never change in a running node (robot, mode,
QoS, scheduling; every bridge parameter) are also declared read-only.
"""
from __future__ import annotations

import math

from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor, SetParametersResult
from rclpy.node import Node
from rclpy.parameter import Parameter

from robot_models.base import ConfigError
from robot_models.description import RobotDescription, load_description

from .node_main import NodeConfigError

MODES = ("realtime", "lockstep")


def declare(node: Node, name: str, default, description: str, *, lo=None, hi=None,
            choices: tuple | None = None, allow_nan: bool = False, read_only: bool = False):
    """Declare a scalar parameter and return its validated value.

    ``default`` is a value, or a ``Parameter.Type`` for a parameter without a default
    (its value is then ``None`` unless it was set).  Numbers get a range (``lo``,
    ``hi``) that rclpy enforces, strings a set of ``choices``; floats must be finite
    (NaN allowed with ``allow_nan``).  Errors name the parameter."""
    desc = ParameterDescriptor(description=description + (f" One of {list(choices)}." if choices else ""),
                               read_only=read_only)
    if choices:
        desc.additional_constraints = "one of: " + ", ".join(choices)
    if lo is not None:
        if isinstance(default, float) or default == Parameter.Type.DOUBLE:
            desc.floating_point_range = [FloatingPointRange(from_value=float(lo), to_value=float(hi), step=0.0)]
        elif (isinstance(default, int) and not isinstance(default, bool)) or default == Parameter.Type.INTEGER:
            desc.integer_range = [IntegerRange(from_value=int(lo), to_value=int(hi), step=1)]
    try:
        value = node.declare_parameter(name, default, desc).value
    except Exception as exc:      # rclpy raises on out-of-range or wrongly typed overrides
        raise NodeConfigError(f"parameter {name}: {exc}") from None
    if choices is not None and value is not None and value not in choices:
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
    name = declare(node, "robot", default_robot, "Robot name (robot_models/robots/<name>.yaml).", read_only=True)
    path = declare(node, "robot_description", "", "Path of a robot description YAML that replaces the "
                   "built-in one (same schema). Empty: use the built-in description of 'robot'.", read_only=True)
    try:
        desc = load_description(path or name)
    except ConfigError as exc:
        raise NodeConfigError(f"parameter {'robot_description' if path else 'robot'}: {exc}") from None
    if path and desc.name != name:
        raise NodeConfigError(f"parameter robot_description: describes {desc.name!r}, robot is {name!r}")
    return desc


#: SCHED_FIFO priority of the pose_control nodes in realtime runs: below the bridge's loop
#: (50) and its executor (45), above every normal process (docs/PERFORMANCE.md, "The
#: pipeline nodes at FIFO 40")
PIPELINE_PRIORITY = 40


def declare_realtime_priority(node: Node, mode: str) -> int:
    """The ``realtime_priority`` parameter of a pose_control node (node_main.run applies
    it): unset, :data:`PIPELINE_PRIORITY` in realtime and 0 (normal) in lockstep."""
    value = declare(node, "realtime_priority", Parameter.Type.INTEGER,
                    "SCHED_FIFO priority of every thread of this node's process (executor and DDS "
                    "threads), applied once the node is built; below the bridge's executor_priority (45) "
                    "so that the bridge preempts it. Needs CAP_SYS_NICE or an rtprio limit, else a "
                    f"warning and normal scheduling. 0: normal scheduling. Default: {PIPELINE_PRIORITY} in "
                    "realtime (without it, on a 2-core PC, the sensor -> command path lost 10-15 % of "
                    "the samples to the other processes: docs/PERFORMANCE.md), 0 in lockstep (no "
                    "deadlines).", lo=0, hi=99, read_only=True)
    if value is None:
        value = PIPELINE_PRIORITY if mode == "realtime" else 0
    return int(value)


def declare_mode(node: Node) -> tuple[str, bool]:
    """``mode`` and ``qos_reliable`` (default: reliable in lockstep, best effort in realtime)."""
    mode = declare(node, "mode", "realtime", "Timing mode of the stack (docs/INTERFACES.md).", choices=MODES,
                   read_only=True)
    desc = ParameterDescriptor(description="Reliable QoS for the 1 kHz streams (unset: reliable in lockstep, "
                               "best effort in realtime). Every node of the stack must agree.", read_only=True)
    try:
        rel = node.declare_parameter("qos_reliable", Parameter.Type.BOOL, desc).value
    except Exception as exc:
        raise NodeConfigError(f"parameter qos_reliable: {exc}") from None
    return mode, (mode == "lockstep") if rel is None else bool(rel)


def declare_input_timeout(node: Node) -> float:
    """``input_timeout``: an input not received for this long is stale (ros_plumbing.inputs)."""
    return declare(node, "input_timeout", 0.5, "An input (topic) not received for this long [s] is stale: "
                   "reported as ERROR in /diagnostics with its age and once in the log; a stale "
                   "bridge_state opens the loop for the trajectory (pause) and the controller (freeze). "
                   "The bridge publishes bridge_state at 10 Hz.", lo=0.05, hi=60.0)


def start_up_only_reason(name: str) -> str:
    """The reason a running node gives for refusing a change of parameter ``name``."""
    return f"parameter {name} is read at start-up only: restart the node to change it"


def refuse_live_changes(node: Node, live=(), check=None, complete=None) -> None:
    """From now on, refuse every change of a parameter of ``node`` not in ``live``
    (``ros2 param set`` answers "Setting parameter failed: <reason>"), with
    :func:`start_up_only_reason`.  Install it after the node declared its parameters:
    rclpy runs the callback on declarations too.

    A change of live parameters only (one parameter, or several in one
    ``set_parameters_atomically``) is then judged as a whole by ``check(changes) -> str``
    when given: '' accepts it (the node has taken it over: it must apply it), anything
    else is the reason it is refused, and no parameter of it is set.  ``complete(changes)
    -> changes``, when given, first completes a change of live parameters with the others
    it implies (rclpy's pre-set callback; e.g. a new law brings its own gains), so that the
    parameters keep showing the values in use; it is not called for a change that names a
    start-up-only parameter, which is refused as it is."""
    live = frozenset(live)

    def start_up_only(changes) -> str:
        return next((start_up_only_reason(p.name) for p in changes if p.name not in live), "")

    def check_all(changes) -> SetParametersResult:
        why = start_up_only(changes) or (check(changes) if check is not None else "")
        return SetParametersResult(successful=not why, reason=why)

    if complete is not None:
        node.add_pre_set_parameters_callback(lambda changes: changes if start_up_only(changes)
                                             else complete(changes))
    node.add_on_set_parameters_callback(check_all)
