"""What every node of the stack shares: executor choice, QoS, clean shutdown.

``run(node_class, args)`` is the body of each node's ``main()``: it initialises rclpy,
builds the node inside ``try`` (a configuration error ends the process with exit
code 2 and a message naming the parameter), refuses from then on every parameter change the node does not apply live
(``parameters.refuse_live_changes``), spins it with the EventsExecutor (the only
executor that closes a 4-hop loop inside 1 ms here: docs/PERFORMANCE.md, "Executors") or a SingleThreadedExecutor where rclpy lacks
it, and turns SIGINT/SIGTERM into a clean stop (``stop_signals``): the node's
``on_shutdown()`` runs (the bridge sends zero output there), the node is destroyed,
rclpy shut down, and the process exits 0 (a node still stopping :data:`STOP_DUMP_S`
after the signal prints every thread's Python stack on stderr, so that a rare hang at
the stop names its call).  A node module run as a process installs
``stop_signals`` as its first statement, before its imports (which take seconds).

The end of start-up (the node built, its executor made) is marked: ``gc.freeze()``
moves every object that exists then (modules, the node, numba's dispatchers: ~140 000
in a node) out of the collector's reach, so that a full collection later scans only
what the run itself made (measured: ~37 ms before, ~0 ms after, in a process that
imported the stack); numba compilations from there on are counted as mid-run
(:mod:`ros_plumbing.stalls`: a kernel compiled on its first call stops the node for as
long as that takes). At exit the process prints one line on stderr,
``process-stats: {json}`` (:data:`PROCESS_STATS`): its start-up time, the compilations
before and after the end of start-up and the garbage collections per generation with
the longest; the bringup puts these lines in its report.
"""
from __future__ import annotations

import faulthandler
import json
import os
import signal
import sys
import threading
import time

import rclpy
import rclpy.task
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rclpy.signals import SignalHandlerOptions

try:  # present in Jazzy's rclpy
    from rclpy.experimental import EventsExecutor
except ImportError:  # pragma: no cover
    EventsExecutor = None


from . import stalls, stop_signals
from .exit_timer import ExitTimer
from .rt import freeze_start_up_objects  # noqa: F401 - the nodes import it from here

#: a node still stopping this long [s] after SIGINT/SIGTERM prints its threads' stacks on stderr
STOP_DUMP_S = 8.0
#: rclpy's destroy_node is given this long [s] at the stop (shut_down)
DESTROY_TIMEOUT_S = 5.0

#: prefix of the one line each node process prints on stderr at exit (module docstring)
PROCESS_STATS = "process-stats: "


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
    """A node's ``realtime_priority`` (ros_plumbing.parameters.priority_from) for all threads
    of this process; the outcome is kept in ``node.scheduling`` for its diagnostics.
    Only here, in the process's own main: never inside a test process."""
    prio = int(getattr(node, "realtime_priority", 0) or 0)
    if prio <= 0:
        return
    from .rt import raise_other_threads
    node.scheduling = raise_other_threads(prio)
    node.raised_threads = node.scheduling.startswith("SCHED_FIFO")
    if not node.scheduling.startswith("SCHED_FIFO") or "failed" in node.scheduling:
        node.get_logger().warning(f"realtime_priority: {node.scheduling}; running with normal scheduling")
    else:
        node.get_logger().info(f"realtime_priority: {node.scheduling}")


def make_executor():
    if EventsExecutor is not None:
        return EventsExecutor()
    return SingleThreadedExecutor()  # pragma: no cover


def end_of_start_up(node=None) -> float:
    """Freeze the objects of start-up out of the garbage collector's reach and count
    numba compilations from now on as mid-run; returns the process's age (s)."""
    freeze = freeze_start_up_objects()
    stalls.activity().mark_started(frozen=freeze)
    age = stalls.process_age_s()
    if node is not None:
        node.get_logger().info(f"started in {age:.1f} s ({stalls.activity().compiles} kernels compiled"
                               f"{'' if freeze else ', gc.freeze() left out'})")
    return age


def process_stats(name: str, start_up_s: float | None) -> str:
    """The ``process-stats:`` line (module docstring)."""
    doc = {"node": name, "start_up_s": None if start_up_s is None else round(start_up_s, 2),
           "run_s": round(stalls.process_age_s() - (start_up_s or 0.0), 1), **stalls.activity().summary()}
    return PROCESS_STATS + json.dumps(doc)


def node_being_built(exc: BaseException):
    """The rclpy node whose constructor raised ``exc`` (the innermost ``self`` of its
    traceback that is a Node), or None when it failed before ``Node.__init__`` ran."""
    from rclpy.node import Node
    found = None
    tb = exc.__traceback__
    while tb is not None:
        candidate = tb.tb_frame.f_locals.get("self")
        if isinstance(candidate, Node) and getattr(candidate, "handle", None) is not None:
            found = candidate
        tb = tb.tb_next
    return found


def _node_name(node, node_factory) -> str:
    """What a node's messages are prefixed with: its fully qualified name once it has one,
    else the factory's name (a class), never a lambda's ``<lambda>``."""
    if node is not None:
        try:
            return node.get_fully_qualified_name()
        except Exception:  # noqa: BLE001 - a destroyed handle: fall back to the factory's name
            pass
    name = getattr(node_factory, "__name__", "")
    return name if name and not name.startswith("<") else "node"


def run(node_factory, args=None) -> int:
    """Build, spin and cleanly stop one node; returns the process exit code.

    SIGINT/SIGTERM are taken over before rclpy is initialised (stop_signals: a request,
    never a KeyboardInterrupt inside a C++ callback) and rclpy installs no handler of
    its own; a signal received before or while the node is built ends the process with
    exit code 0 once it is built (nothing is spun)."""
    stalls.activity()                   # garbage collections and compilations from here on
    stop_signals.install()
    stop = rclpy.task.Future()

    def _on_signal(signum):
        if not stop.done():
            stop.set_result(signum)
            # a node that has not ended STOP_DUMP_S after the signal prints where each of its
            # threads is (rare hangs at the stop, issue 11: the stack shows the call)
            faulthandler.dump_traceback_later(STOP_DUMP_S, repeat=False, file=sys.stderr, exit=False)

    stop_signals.on_stop(_on_signal)
    if stop.done():                      # asked to stop during the imports
        stop_signals.remove(_on_signal)
        return 0
    rclpy.init(args=args, signal_handler_options=SignalHandlerOptions.NO)
    node = None
    executor = None
    hung = None                          # why destroy_node was given up (shut_down)
    exit_code = 0
    start_up_s = None
    name = _node_name(None, node_factory)
    try:
        node = node_factory()
        from .parameters import refuse_live_changes     # parameters imports this module
        refuse_live_changes(node, getattr(node, "LIVE_PARAMETERS", ()), getattr(node, "check_live_change", None),
                            getattr(node, "complete_live_change", None), getattr(node, "PARAMETERS", ()))
        _apply_realtime_priority(node)
        executor = make_executor()       # its threads inherit the scheduling of this one
        executor.add_node(node)
        # a node may end the run itself (e.g. a fixed duration) by completing this future
        node.stop_future = stop
        start_up_s = end_of_start_up(node)
        # Spin in slices: while the main thread is inside the C++ EventsExecutor, Python
        # signal handlers do not run (measured: SIGINT is never seen), so return to the
        # interpreter every 0.1 s to let the handler complete the future.
        while not stop.done():
            executor.spin_until_future_complete(stop, timeout_sec=0.1)
    except NodeConfigError as exc:
        partial = node_being_built(exc) if node is None else node
        name = _node_name(partial, node_factory)
        print(f"[{name}] configuration error: {exc}", file=sys.stderr)
        exit_code = 2
        if partial is not None and node is None:
            partial.destroy_node()
    except ExternalShutdownException:
        pass
    finally:
        try:
            if node is not None:
                name = node.get_name()
                if getattr(node, "raised_threads", False):
                    # the stop at normal scheduling: two nodes at FIFO 40 did not end within
                    # 20 s of SIGINT (2 of ~60 runs); none did at normal scheduling
                    from .rt import lower_all_threads
                    lower_all_threads()
                try:
                    if executor is not None:
                        executor.shutdown(timeout_sec=1.0)
                finally:
                    try:
                        shut_down(node, 1 if isinstance(stop.result() if stop.done() else None, str) else 0)
                    except DestroyHung as exc:
                        hung = str(exc)
        finally:
            stop_signals.remove(_on_signal)
            if hung is None:             # (rclpy's shutdown would wait for the same node)
                rclpy.try_shutdown()
        faulthandler.cancel_dump_traceback_later()
        if hung is not None:
            print(f"[{name}] {hung}", file=sys.stderr, flush=True)
        print(process_stats(name, start_up_s), file=sys.stderr, flush=True)
        # the handlers stay installed: a signal during the interpreter's exit raises nothing
    if exit_code == 0 and isinstance(stop.result() if stop.done() else None, str):
        # a node that completed the future with a message ended in error
        print(stop.result(), file=sys.stderr)
        exit_code = 1
    if hung is not None:
        sys.stdout.flush()
        os._exit(exit_code)              # the interpreter's exit would wait for the hung thread's node
    return exit_code


class DestroyHung(RuntimeError):
    """``destroy_node`` did not return within :data:`DESTROY_TIMEOUT_S` (:func:`shut_down`)."""


def shut_down(node, code: int = 0) -> None:
    """The node's ``on_shutdown()`` (the bridge zeroes its output there), then destroy it.

    rclpy's ``destroy_node`` waits until the node is no longer in use; at times (1 in ~60
    stops, CI 2026-12-22: the stack printed by STOP_DUMP_S ended in ``destroy_when_not_in_use``)
    it never returns.  So it runs in a thread of its own, and after :data:`DESTROY_TIMEOUT_S`
    :class:`DestroyHung` is raised: :func:`run` then says so and ends the process at once
    (on_shutdown has run: what the node had to do at its stop is done).  When the hung
    call keeps the GIL (CI 2026-12-22 again: the main thread's wait timed out and never
    ran on), nothing in Python can act: then faulthandler prints every thread's stack
    half a second later and an :class:`~ros_plumbing.exit_timer.ExitTimer` ends the
    process with ``code`` one second later, without the interpreter."""
    try:
        on_shutdown = getattr(node, "on_shutdown", None)
        if on_shutdown is not None:
            on_shutdown()
    finally:
        done = threading.Event()
        try:
            guard = ExitTimer(DESTROY_TIMEOUT_S + 1.0, code)
        except OSError as exc:       # pragma: no cover - timer_create refused (not seen here)
            guard = None
            print(f"[{node.get_name()}] no exit timer for the stop ({exc}): a destroy_node that hangs with the "
                  "GIL held is not ended", file=sys.stderr, flush=True)
        faulthandler.dump_traceback_later(DESTROY_TIMEOUT_S + 0.5, repeat=False, file=sys.stderr, exit=False)

        def destroy():
            try:
                node.destroy_node()
            finally:
                done.set()
        threading.Thread(target=destroy, name="destroy_node", daemon=True).start()
        if not done.wait(DESTROY_TIMEOUT_S):
            raise DestroyHung(f"destroy_node did not return within {DESTROY_TIMEOUT_S} s (rclpy waits for the "
                              "node to be no longer in use); the process ends without it")
        faulthandler.cancel_dump_traceback_later()
        if guard is not None:
            guard.cancel()


def stop_from_thread(node, result=True):
    """Complete a node's stop future from any thread (e.g. after a fixed duration)."""
    fut = getattr(node, "stop_future", None)
    if fut is not None and not fut.done():
        fut.set_result(result)
