"""Record the stack's topics into an MCAP file that ROS tools read:

    ros2 run stack_bringup record --ros-args -r __ns:=/fivebar [-p mode:=lockstep] [-p output:=run.mcap]

The file is a rosbag2 bag in the MCAP storage format (:mod:`stack_bringup.rosbag2_mcap`):
``ros2 bag info|play run.mcap``, Foxglove and PlotJuggler open it.  Every subscription is
``raw``: the CDR bytes go to the file as they arrived, with no message objects, so that a
1 kHz stream costs little (docs/PERFORMANCE.md).  Each message's ``log_time`` is its receive
time (the middleware's, system clock), its ``publish_time`` the sample stamp it carries
(``header.stamp`` of a JointState or DiagnosticArray, ``data[0:2]`` of a stamped
Float64MultiArray: docs/INTERFACES.md), or the receive time for messages without one.
The receive time is the system clock when the callback runs (as rosbag2 takes it), so a
busy recorder stamps late; the sample stamps in ``publish_time`` are exact.

Parameters:

* ``topics`` - the topics, relative to the namespace (default: every topic of the stack,
  :data:`DEFAULT_TOPICS`).  Types and QoS of the stack's topics are known; any other topic
  is subscribed once it appears in the graph, with the QoS its publishers offer (as rosbag2
  does).
* ``mode`` / ``qos_reliable`` - as every node: the 1 kHz streams best effort in realtime,
  reliable in lockstep, so that the subscriptions match the publishers.
* ``output`` - the file (default ``record_<date>_<time>.mcap`` in the working directory);
  ``chunk_size`` (bytes) and ``flush_period`` (s) bound what a crash can lose: the chunk in
  progress, at most ``chunk_size`` bytes or ``flush_period`` seconds of messages;
  ``compression`` (zstd | lz4 | none).
* ``custom_data`` - ``key=value`` strings stored with the file (rosbag2's custom data).

SIGINT / SIGTERM close the file (summary, indexes, rosbag2 metadata); exit code 0.
"""
from __future__ import annotations

import importlib
import os
import threading
import time

from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

from ros_plumbing import bridge_state
from ros_plumbing import diagnostics as diag
from ros_plumbing import parameters as params
from ros_plumbing.cdr import float64_multiarray_stamp_ns, header_stamp_ns
from ros_plumbing.node_main import LOCKSTEP_HISTORY, NodeConfigError, run, served_qos, stream_qos
from ros_plumbing.schema import Param, declare_parameters

from .rosbag2_mcap import BagError, BagWriter

JOINT_STATE = "sensor_msgs/msg/JointState"
ARRAY = "std_msgs/msg/Float64MultiArray"
#: every topic of the stack, relative to the robot's namespace
DEFAULT_TOPICS = ("joint_states", "desired", "pose", "configuration", "effort_command", "controller_state",
                  "bridge_state", "trajectory_state", "/diagnostics")
#: the stack's topics: type, and which QoS the subscription takes (see _qos)
KNOWN = {
    "joint_states": (JOINT_STATE, "served"), "configuration": (JOINT_STATE, "stream"),
    "desired": (ARRAY, "stream4"), "pose": (ARRAY, "stream"), "effort_command": (ARRAY, "stream"),
    "controller_state": (ARRAY, "reliable"), "bridge_state": ("diagnostic_msgs/msg/DiagnosticStatus", "latched"),
    "trajectory_state": ("diagnostic_msgs/msg/DiagnosticStatus", "latched"),
    "/diagnostics": ("diagnostic_msgs/msg/DiagnosticArray", "reliable"),
    "markers": ("visualization_msgs/msg/MarkerArray", "reliable"),
}
#: how far the subscriptions' queues absorb a slow moment of this process (messages)
QUEUE_DEPTH = 3000


def _topics_problem(topics) -> str:
    return "" if topics and all(isinstance(t, str) and t for t in topics) else f"expected topic names, got {topics!r}"


def _custom_data_problem(items) -> str:
    bad = [item for item in items if not str(item).partition("=")[0] or "=" not in str(item)]
    return f"{bad[0]!r} is not key=value" if bad else ""


#: the recorder's parameters (ros_plumbing.schema), start-up only
PARAMETERS = (
    params.MODE, params.QOS_RELIABLE,
    Param("topics", list(DEFAULT_TOPICS), "Topics to record, relative to the namespace (default: all of the "
          "stack's).", validator=_topics_problem),
    Param("output", "", "The MCAP file to write (empty: record_<date>_<time>.mcap in the working directory)."),
    Param("chunk_size", 512 * 1024, "Chunk size [bytes]: a chunk is written when it holds this much; a crash "
          "loses at most the chunk in progress.", lo=4096, hi=64 * 1024 * 1024),
    Param("flush_period", 1.0, "Write the chunk in progress at least this often [s] (0: only when full).",
          lo=0.0, hi=3600.0),
    Param("compression", "zstd", "Chunk compression.", choices=("zstd", "lz4", "none")),
    Param("custom_data", Parameter.Type.STRING_ARRAY, "key=value strings stored with the recording (rosbag2's "
          "custom data).", validator=_custom_data_problem))
_STAMP_READERS = {JOINT_STATE: header_stamp_ns, "diagnostic_msgs/msg/DiagnosticArray": header_stamp_ns,
                  ARRAY: float64_multiarray_stamp_ns}


def message_class(type_name: str):
    """The Python class of ``pkg/msg/Type``."""
    pkg, kind, name = type_name.split("/")
    return getattr(importlib.import_module(f"{pkg}.{kind}"), name)


def adapted_qos(publishers) -> QoSProfile:
    """A subscription every publisher of a topic matches (rosbag2's rule): reliable only if all
    offer reliable, transient local only if all do."""
    profiles = [p.qos_profile for p in publishers]
    reliable = bool(profiles) and all(q.reliability == ReliabilityPolicy.RELIABLE for q in profiles)
    latched = bool(profiles) and all(q.durability == DurabilityPolicy.TRANSIENT_LOCAL for q in profiles)
    return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=QUEUE_DEPTH,
                      reliability=ReliabilityPolicy.RELIABLE if reliable else ReliabilityPolicy.BEST_EFFORT,
                      durability=DurabilityPolicy.TRANSIENT_LOCAL if latched else DurabilityPolicy.VOLATILE)


class Record(Node):
    PARAMETERS = PARAMETERS
    """Subscribes to ``topics`` and writes every message to ``bag`` (a BagWriter or MemoryBag).

    Built by :func:`main` from its parameters, or by the bringup with arguments (then
    ``bag`` is given and the parameters are not read).  ``listeners[topic]`` are called
    with (data, log_time, publish_time) after each message of that topic is written."""

    def __init__(self, bag=None, topics=None, mode: str = "realtime", reliable: bool | None = None,
                 namespace: str = "", flush_period: float | None = None, node_name: str = "record"):
        super().__init__(node_name, namespace=namespace)
        if bag is None:
            bag, topics, mode, reliable, flush_period = self._from_parameters()
        self.bag = bag
        self.lockstep = mode == "lockstep"
        self.reliable = self.lockstep if reliable is None else bool(reliable)
        self.lock = threading.Lock()
        self.counts: dict[str, int] = {}
        self.listeners: dict[str, list] = {}
        self._wanted = list(dict.fromkeys(topics or DEFAULT_TOPICS))
        self._types: dict[str, str] = {}
        self._subs = {}
        self.closed = False
        for topic in self._wanted:
            if topic in KNOWN:
                self._subscribe(topic, KNOWN[topic][0], self._qos(KNOWN[topic][1]))
        self._discovery = None
        if any(t not in KNOWN for t in self._wanted):
            self._discovery = self.create_timer(0.5, self._discover)
            self._discover()
        if flush_period:
            self.create_timer(float(flush_period), self.flush)

    # ----------------------------------------------------------- parameters
    def _from_parameters(self):
        v = declare_parameters(self, PARAMETERS)
        mode, reliable, topics, output = v["mode"], params.reliable_from(v), v["topics"], v["output"]
        info = dict(str(item).partition("=")[::2] for item in v["custom_data"] or [])
        if not output:
            output = time.strftime("record_%Y_%m_%d-%H_%M_%S.mcap")
        try:
            bag = BagWriter(output, chunk_size=v["chunk_size"], compression=v["compression"], run_info=info)
        except (OSError, BagError) as exc:
            raise NodeConfigError(f"parameter output: {exc}") from None
        self.get_logger().info(f"recording {len(topics)} topics to {os.path.abspath(output)}")
        self.diag_pub = self.create_publisher(diag.DiagnosticArray, "/diagnostics", 10)
        self.create_timer(1.0, self._publish_diagnostics)
        return bag, topics, mode, reliable, v["flush_period"]

    def _qos(self, kind: str) -> QoSProfile:
        if kind == "served" and self.lockstep:
            # the bridge keeps the last LOCKSTEP_HISTORY joint_states for a transient-local
            # subscriber: the samples sent before this recorder matched are recorded too
            return served_qos(max(LOCKSTEP_HISTORY, QUEUE_DEPTH))
        if kind.startswith("stream") or kind == "served":
            q = stream_qos(self.reliable)
        elif kind == "latched":
            q = bridge_state.qos()
        else:
            q = stream_qos(True)
        q.depth = QUEUE_DEPTH
        return q

    # -------------------------------------------------------- subscriptions
    def _subscribe(self, topic: str, type_name: str, qos: QoSProfile) -> None:
        self._types[topic] = type_name
        self.counts[topic] = 0
        name = self.resolve_topic_name(topic)
        stamp_of = _STAMP_READERS.get(type_name)
        bag, lock, counts, listeners = self.bag, self.lock, self.counts, self.listeners
        # the channel is registered with the first message, when the publishers' QoS can be read
        channel = []

        # one argument: rclpy's EventsExecutor fails with a callback that takes the message
        # info too ("SystemError: null argument to internal routine", rclpy 7.1.6), so the
        # receive time is the system clock at the callback, as rosbag2 takes it
        def on_message(data):
            log_time = time.time_ns()
            stamp = stamp_of(data) if stamp_of is not None else None
            publish_time = log_time if stamp is None else stamp
            with lock:
                if bag.closed:
                    return
                if not channel:
                    channel.append(bag.add_topic(name, type_name, self._offered(name)))
                bag.write(name, log_time, publish_time, data)
                counts[topic] += 1
            for fn in listeners.get(topic, ()):
                fn(data, log_time, publish_time)

        self._subs[topic] = self.create_subscription(message_class(type_name), topic, on_message, qos, raw=True)

    def _offered(self, name: str) -> list:
        try:
            return [p.qos_profile for p in self.get_publishers_info_by_topic(name)]
        except Exception:  # noqa: BLE001 - the graph is a best-effort source of this metadata
            return []

    def _discover(self) -> None:
        missing = [t for t in self._wanted if t not in self._subs]
        if not missing:
            self._discovery.cancel()
            return
        graph = dict(self.get_topic_names_and_types())
        for topic in missing:
            types = graph.get(self.resolve_topic_name(topic))
            if not types:
                continue
            pubs = self.get_publishers_info_by_topic(self.resolve_topic_name(topic))
            if not pubs:
                continue
            try:
                message_class(types[0])
            except (ImportError, AttributeError, ValueError):
                self.get_logger().warning(f"{topic}: type {types[0]} is not installed here, not recorded")
                self._wanted.remove(topic)
                continue
            self._subscribe(topic, types[0], adapted_qos(pubs))
            self.get_logger().info(f"recording {topic} ({types[0]})")

    # ---------------------------------------------------------------- files
    def flush(self) -> None:
        with self.lock:
            if not self.bag.closed:
                self.bag.flush()

    def close(self, outcome: dict | None = None) -> None:
        """Write what is pending, an optional outcome record, the summary; close the file.
        Topics subscribed without any message get their channel too (``ros2 bag info`` lists
        them with 0 messages)."""
        from .rosbag2_mcap import OUTCOME_METADATA
        with self.lock:
            if self.bag.closed:
                return
            for topic, type_name in self._types.items():
                name = self.resolve_topic_name(topic)
                if name not in self.bag.topics:
                    self.bag.add_topic(name, type_name, self._offered(name))
            if outcome:
                self.bag.add_metadata(OUTCOME_METADATA, outcome)
            self.bag.close()
            self.closed = True

    def summary(self) -> dict:
        """What was recorded (the report's ``ros.recording``, as stack_bringup.report gives
        it from the file): the file, whether it was closed, messages per topic."""
        with self.lock:
            return {"file": os.path.basename(getattr(self.bag, "path", "") or "(memory)"), "complete": self.bag.closed,
                    "messages": {self.resolve_topic_name(t): c for t, c in self.counts.items()}}

    def on_shutdown(self) -> None:
        self.close()

    def _publish_diagnostics(self) -> None:
        with self.lock:
            values = {f"messages_{t.lstrip('/')}": c for t, c in self.counts.items()}
            values["file"] = getattr(self.bag, "path", "(memory)")
        st = diag.status(f"{self.get_namespace().strip('/')}/record", "recorder", diag.OK, "recording", values)
        self.diag_pub.publish(diag.diagnostics_msg(self, [st]))


def main(args=None) -> int:
    return run(lambda: Record(), args)


if __name__ == "__main__":
    import sys
    sys.exit(main())
