"""The parameters every node of the stack shares, and the refusal of live changes.

Each node declares its parameters from one schema (:mod:`ros_plumbing.schema`, its
module's ``PARAMETERS``); the shared ones are the :class:`~ros_plumbing.schema.Param`
objects here (:data:`ROBOT`, :data:`ROBOT_DESCRIPTION`, :data:`MODE`,
:data:`QOS_RELIABLE`, :data:`REALTIME_PRIORITY`, :data:`INPUT_TIMEOUT`; a node that
means something else by one changes its fields with ``Param.but``), with the values
derived from them (:func:`robot_from`, :func:`reliable_from`, :func:`priority_from`).
Every error is a :class:`~ros_plumbing.node_main.NodeConfigError` that names the
parameter, so a bad value stops the node at start-up with exit code 2 (node_main.run).

A parameter is read at start-up only unless its node applies it live:
:func:`refuse_live_changes` (installed by node_main.run once the node is built) answers
every later change of another parameter, e.g. ``ros2 param set``, unsuccessful with
:func:`start_up_only_reason`, so that no change "succeeds" without effect.  The
parameters its schema marks live (or it names in ``LIVE_PARAMETERS``) stay settable,
each judged by its start-up check (choices, finiteness, validator), then as a whole by the
node's ``check_live_change`` and completed by its ``complete_live_change`` (both
optional: :func:`refuse_live_changes`); the controller's gains and law are
(pose_control.controller_node).  Those that can never change in a running node (robot, mode,
QoS, scheduling; every bridge parameter) are also declared read-only.
"""
from __future__ import annotations

from rcl_interfaces.msg import SetParametersResult
from rclpy.node import Node
from rclpy.parameter import Parameter

from robot_models.base import ConfigError
from robot_models.description import RobotDescription, load_description

from .node_main import NodeConfigError
from .schema import Param, declare_parameters, live_names

MODES = ("realtime", "lockstep")


def description_array(name: str, description: str, default=None, **fields) -> Param:
    """A double-array parameter whose empty value means the robot description's."""
    return Param(name, default or Parameter.Type.DOUBLE_ARRAY, description, empty="the robot description's value",
                 **fields)


#: SCHED_FIFO priority of the pose_control nodes in realtime runs: below the bridge's loop
#: (50) and its executor (45), above every normal process (docs/PERFORMANCE.md, "The
#: pipeline nodes at FIFO 40")
PIPELINE_PRIORITY = 40

# ----------------------------------------------- the parameters every node shares
ROBOT = Param("robot", "fivebar", "Robot name (robot_models/robots/<name>.yaml).", read_only=True)
ROBOT_DESCRIPTION = Param("robot_description", "", "Path of a robot description YAML that replaces the built-in "
                          "one (same schema). Empty: use the built-in description of 'robot'.", read_only=True)
MODE = Param("mode", "realtime", "Timing mode of the stack (docs/INTERFACES.md).", choices=MODES, read_only=True)
QOS_RELIABLE = Param("qos_reliable", Parameter.Type.BOOL, "Reliable QoS for the 1 kHz streams (unset: reliable "
                     "in lockstep, best effort in realtime). Every node of the stack must agree.", read_only=True)
REALTIME_PRIORITY = Param(
    "realtime_priority", Parameter.Type.INTEGER,
    "SCHED_FIFO priority of every thread of this node's process (executor and DDS "
    "threads), applied once the node is built; below the bridge's executor_priority (45) "
    "so that the bridge preempts it. Needs CAP_SYS_NICE or an rtprio limit, else a "
    f"warning and normal scheduling. 0: normal scheduling. Default: {PIPELINE_PRIORITY} in "
    "realtime (without it, on a 2-core PC, the sensor -> command path lost 10-15 % of "
    "the samples to the other processes: docs/PERFORMANCE.md), 0 in lockstep (no "
    "deadlines).", lo=0, hi=99, read_only=True)
INPUT_TIMEOUT = Param("input_timeout", 0.5, "An input (topic) not received for this long [s] is stale: "
                      "reported as ERROR in /diagnostics with its age and once in the log; a stale "
                      "bridge_state opens the loop for the trajectory (pause) and the controller (freeze). "
                      "The bridge publishes bridge_state at 10 Hz.", lo=0.05, hi=60.0)
#: the first parameters of every pose_control node (robot_from, reliable_from, priority_from)
PIPELINE = (ROBOT, ROBOT_DESCRIPTION, MODE, QOS_RELIABLE, REALTIME_PRIORITY)


def robot_from(values: dict) -> RobotDescription:
    """The robot description that ``robot`` and ``robot_description`` name, loaded and validated."""
    name, path = values["robot"], values["robot_description"]
    try:
        desc = load_description(path or name)
    except ConfigError as exc:
        raise NodeConfigError(f"parameter {'robot_description' if path else 'robot'}: {exc}") from None
    if path and desc.name != name:
        raise NodeConfigError(f"parameter robot_description: describes {desc.name!r}, robot is {name!r}")
    return desc


def reliable_from(values: dict) -> bool:
    """``qos_reliable``, unset: reliable in lockstep, best effort in realtime."""
    rel = values["qos_reliable"]
    return (values["mode"] == "lockstep") if rel is None else bool(rel)


def priority_from(values: dict) -> int:
    """``realtime_priority`` (node_main.run applies it), unset: :data:`PIPELINE_PRIORITY`
    in realtime and 0 (normal) in lockstep."""
    value = values["realtime_priority"]
    return int(PIPELINE_PRIORITY if value is None and values["mode"] == "realtime" else value or 0)


def declare_pipeline(node: Node, default_robot: str, schema: tuple[Param, ...],
                     defaults: dict | None = None) -> tuple[dict, bool]:
    """Declare ``schema`` (beginning with :data:`PIPELINE`) on a pose_control node with its
    default robot; set the node's ``desc`` (the robot description loaded), ``mode`` and
    ``realtime_priority`` (node_main.run applies it); return the values by name and
    whether the 1 kHz streams are reliable."""
    values = declare_parameters(node, schema, {"robot": default_robot, **(defaults or {})})
    node.desc = robot_from(values)
    node.mode, node.realtime_priority = values["mode"], priority_from(values)
    return values, reliable_from(values)


def start_up_only_reason(name: str) -> str:
    """The reason a running node gives for refusing a change of parameter ``name``."""
    return f"parameter {name} is read at start-up only: restart the node to change it"


def refuse_live_changes(node: Node, live=(), check=None, complete=None, schema: tuple[Param, ...] = ()) -> None:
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
    start-up-only parameter, which is refused as it is.

    ``schema`` (the node's ``PARAMETERS``, ros_plumbing.schema): its live parameters are
    live too, and a change of one is first judged by the check that judged its value at
    start-up (``Param.problem``: its choices, finiteness and validator)."""
    live = frozenset(live) | frozenset(live_names(schema))
    params = {p.name: p for p in schema}

    def start_up_only(changes) -> str:
        return next((start_up_only_reason(p.name) for p in changes if p.name not in live), "")

    def invalid(changes) -> str:
        return next((why for p in changes if p.name in params
                     for why in (params[p.name].problem(params[p.name].normalized(p.value)),) if why), "")

    def check_all(changes) -> SetParametersResult:
        why = start_up_only(changes) or invalid(changes) or (check(changes) if check is not None else "")
        return SetParametersResult(successful=not why, reason=why)

    if complete is not None:
        node.add_pre_set_parameters_callback(lambda changes: changes if start_up_only(changes)
                                             else complete(changes))
    node.add_on_set_parameters_callback(check_all)
