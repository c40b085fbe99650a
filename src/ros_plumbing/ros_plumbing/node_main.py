"""What every node of the stack shares: executor choice, QoS, clean shutdown.

``run(node_class, args)`` is the body of each node's ``main()``: it initialises rclpy,
builds the node inside ``try`` (a configuration error ends the process with exit
code 2 and a message naming the parameter), spins it with the EventsExecutor (the only
executor that closes a 4-hop loop inside 1 ms here: docs/PERFORMANCE.md, "Executors") or a SingleThreadedExecutor where rclpy lacks
it, and turns SIGINT/SIGTERM into a clean stop: the node's ``on_shutdown()`` runs
(the bridge sends zero output there), the node is destroyed, rclpy shut down, and
the process exits 0.
"""
from __future__ import annotations

import signal
import sys

import rclpy
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

try:  # present in Jazzy's rclpy
    from rclpy.experimental import EventsExecutor
except ImportError:  # pragma: no cover
    EventsExecutor = None


class NodeConfigError(ValueError):
    """A parameter has an invalid value; the message names the parameter."""


def stream_qos(reliable: bool, depth: int = 1) -> QoSProfile:
    """QoS of the 1 kHz streams: keep-last depth 1, reliable or best effort (INTERFACES.md).

    ``desired`` uses depth 4: the trajectory publishes a sample's reference one period
    ahead, so two references can be queued at once."""
    return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=depth,
                      reliability=ReliabilityPolicy.RELIABLE if reliable else ReliabilityPolicy.BEST_EFFORT)


#: lockstep: this many of the newest joint_states a late-joining transient-local subscriber
#: (a recorder that matched the bridge after the stack did) still receives
LOCKSTEP_HISTORY = 2000


def served_qos(history: int = 0) -> QoSProfile:
    """QoS of a published stream that subscribers outside the stack read too (``joint_states``,
    ``configuration``): reliable keep-last 1.  A reliable writer serves best-effort readers
    (the stack's own subscriptions in realtime) and reliable ones (robot_state_publisher,
    ``ros2 topic echo --qos-reliability reliable``, default-QoS scripts) alike, where a
    best-effort writer serves only the former; with keep-last 1 a slow reader costs the
    writer no queue (INTERFACES.md; the cost at 1 kHz: PERFORMANCE.md).

    ``history`` > 0: transient local, keep-last ``history``, so that a subscriber asking for
    transient local gets the last ``history`` samples when it matches (the bridge's
    joint_states in lockstep: a recorder that matched the bridge after the stack's nodes
    still records the run from its first sample); volatile subscribers are served as before."""
    if history <= 0:
        return stream_qos(True, 1)
    return QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=int(history), reliability=ReliabilityPolicy.RELIABLE,
                      durability=DurabilityPolicy.TRANSIENT_LOCAL)


def _apply_realtime_priority(node) -> None:
    """A node's ``realtime_priority`` (common.declare_realtime_priority) for all threads
    of this process; the outcome is kept in ``node.scheduling`` for its diagnostics.
    Only here, in the process's own main: never inside a test process."""
    prio = int(getattr(node, "realtime_priority", 0) or 0)
    if prio <= 0:
        return
    from .rt import raise_other_threads
    node.scheduling = raise_other_threads(prio)
    if not node.scheduling.startswith("SCHED_FIFO") or "failed" in node.scheduling:
        node.get_logger().warning(f"realtime_priority: {node.scheduling}; running with normal scheduling")
    else:
        node.get_logger().info(f"realtime_priority: {node.scheduling}")


def make_executor():
    if EventsExecutor is not None:
        return EventsExecutor()
    return SingleThreadedExecutor()  # pragma: no cover


def run(node_factory, args=None) -> int:
    """Build, spin and cleanly stop one node; returns the process exit code."""
    rclpy.init(args=args)
    node = None
    stop = rclpy.task.Future()
    exit_code = 0

    def _on_signal(signum, frame):
        if not stop.done():
            stop.set_result(signum)

    previous = {s: signal.signal(s, _on_signal) for s in (signal.SIGINT, signal.SIGTERM)}
    try:
        node = node_factory()
        _apply_realtime_priority(node)
        executor = make_executor()       # its threads inherit the scheduling of this one
        executor.add_node(node)
        # a node may end the run itself (e.g. a fixed duration) by completing this future
        node.stop_future = stop
        # Spin in slices: while the main thread is inside the C++ EventsExecutor, Python
        # signal handlers do not run (measured: SIGINT is never seen), so return to the
        # interpreter every 0.1 s to let _on_signal complete the future.
        while not stop.done():
            executor.spin_until_future_complete(stop, timeout_sec=0.1)
    except NodeConfigError as exc:
        print(f"[{getattr(node_factory, '__name__', 'node')}] configuration error: {exc}", file=sys.stderr)
        exit_code = 2
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        if node is not None:
            try:
                on_shutdown = getattr(node, "on_shutdown", None)
                if on_shutdown is not None:
                    on_shutdown()
            finally:
                node.destroy_node()
        for s, h in previous.items():
            signal.signal(s, h)
        rclpy.try_shutdown()
    if exit_code == 0 and isinstance(stop.result() if stop.done() else None, str):
        # a node that completed the future with a message ended in error
        print(stop.result(), file=sys.stderr)
        exit_code = 1
    return exit_code


def stop_from_thread(node, result=True):
    """Complete a node's stop future from any thread (e.g. after a fixed duration)."""
    fut = getattr(node, "stop_future", None)
    if fut is not None and not fut.done():
        fut.set_result(result)
