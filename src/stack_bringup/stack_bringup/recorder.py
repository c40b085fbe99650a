"""Records a run of the stack: controller_state, the bridge's state and /diagnostics.

The experiment starts when the trajectory starts its path (``trajectory_state.t0_ns``,
after the start-up handshake: the loop is closed, docs/INTERFACES.md): controller_state
samples stamped before it (the hold before the start, or computed while the bridge
applied nothing) are not part of the record (they are counted, ``before_enable``).
Samples are indexed by their stamp, k = (t_k - t_0) / dt, so a lost or repeated message
cannot shift the record; the number of samples missing is counted.  ``trajectory``
keeps the latest trajectory_state (its pauses).

From ``bridge_state`` the recorder keeps every change of state (with its time), the
first state in which the loop was closed (``closed``: the bridge's sample counter and
commands-applied counter at that instant) and the latest state, so that the bringup
can tell how many of the experiment's samples had a fresh command applied
(:meth:`Recorder.applied`), and whether the bridge faulted or was stopped.  The
bridge_state of an emulated bridge that is not this run's (another stack in the same
ROS domain, told apart by the pid in its ``hardware_id``) is not taken: it is kept in
``foreign``, and the bringup fails the run.
"""
from __future__ import annotations

import collections
import threading
import time

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
from rclpy.node import Node
from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
from std_msgs.msg import Float64MultiArray
from std_srvs.srv import Trigger

from ros_plumbing import bridge_state, trajectory_state
from ros_plumbing.cdr import parse_float64_multiarray
from ros_plumbing.messages import STAMP_WORDS

from .report import record_of


class Recorder(Node):
    def __init__(self, model, duration: float, reliable: bool, dt: float = 1e-3, namespace: str = "",
                 subscribe_state: bool = True):
        super().__init__("recorder", namespace=namespace)
        self.model = model
        self.dt_ns = int(round(dt * 1e9))
        self.N = int(round(duration / dt)) + 1
        n = model.n
        self.cstate = np.full((self.N, 5 * n), np.nan)
        self.internal: list[np.ndarray] = []
        self.t0 = None
        self.first_arrival = self.last_arrival = 0.0
        self.received = 0
        self.duplicates = 0
        self.malformed = 0                   # controller_state without a finite stamp
        self.before_enable = 0               # controller_state stamped before the bridge accepted commands
        self._pending: collections.deque = collections.deque(maxlen=20000)   # until the first enable is known
        self.accept_from_ns: int | None = None
        self.done = threading.Event()
        self.diagnostics: dict[str, dict] = {}
        self.diag_levels: dict[str, int] = {}
        # the bridge's state (bridge_state)
        self.state: bridge_state.BridgeState | None = None
        self.state_since = 0.0               # monotonic time of the last change of (state, reason)
        self.state_arrival = 0.0             # ... of the last bridge_state received (the bridge sends 50/s)
        self.state_history: list[dict] = []  # every change of (state, reason), with the time since t_created
        self.closed: bridge_state.BridgeState | None = None   # first state with the loop closed
        self.at_done: bridge_state.BridgeState | None = None  # the state when the last sample was recorded
        self.at_last: bridge_state.BridgeState | None = None  # ... when the latest sample of the run was
        self.t_created = time.monotonic()
        # the pid of this run's bridge process (set by the bringup when it starts it): an
        # emulated bridge names its in-process link after its pid (hardware_id), so the
        # bridge_state of another stack in the same ROS domain can be told apart
        self.bridge_pid: int | None = None
        self.remote_bridge = False           # bringup --backend remote: the bridge of this namespace is the run's
        self.foreign: set[str] = set()
        # how far behind the stack this process takes controller_state (realtime: the stamp is
        # the sample's time on the system clock): the arrival minus the stamp, less the
        # smallest such offset seen (the path's own latency)
        self.lag_floor_ns: int | None = None
        self.lag_ns = 0
        self.lag_max_ns = 0
        self.state_msg_arrival = 0.0         # monotonic time of the last controller_state taken
        if subscribe_state:
            # else the caller hands it each controller_state (the bringup: from its recording's
            # subscription, one take of each sample in this process instead of two)
            self.create_subscription(Float64MultiArray, "controller_state", self.on_state,
                                     QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=5000,
                                                reliability=ReliabilityPolicy.RELIABLE), raw=True)
        self.create_subscription(DiagnosticArray, "/diagnostics", self.on_diagnostics, 100)
        self.create_subscription(DiagnosticStatus, bridge_state.TOPIC, self.on_bridge_state, bridge_state.qos())
        self.trajectory: trajectory_state.TrajectoryState | None = None
        self.create_subscription(DiagnosticStatus, trajectory_state.TOPIC, self.on_trajectory_state,
                                 bridge_state.qos())
        self.enable_client = self.create_client(Trigger, "enable")

    # ------------------------------------------------------------ controller_state
    def on_state(self, raw):
        parsed = parse_float64_multiarray(raw)
        if parsed is None:
            from rclpy.serialization import deserialize_message
            data = np.asarray(deserialize_message(raw, Float64MultiArray).data, dtype=float)
        else:
            data = parsed[1]
        if len(data) < 2 or not (np.isfinite(data[0]) and np.isfinite(data[1])):
            # no stamp to place it by (a foreign or broken publisher): counted, not recorded
            self.malformed += 1
            return
        stamp = int(data[0]) * 1_000_000_000 + int(data[1])
        offset = time.time_ns() - stamp
        if self.lag_floor_ns is None or offset < self.lag_floor_ns:
            self.lag_floor_ns = offset
        self.lag_ns = offset - self.lag_floor_ns
        self.lag_max_ns = max(self.lag_max_ns, self.lag_ns)
        self.state_msg_arrival = time.monotonic()
        if self.t0 is None:
            self._pending.append((stamp, np.array(data)))
            return
        self._add(stamp, data)

    def on_trajectory_state(self, msg):
        st, _ = trajectory_state.decode(msg)
        if st is None:
            return
        self.trajectory = st
        if self.t0 is None and st.started:
            # the experiment's first sample: what came before it was the hold
            self.t0 = st.t0_ns
            # the bringup's stall check counts from here until the first recorded sample
            self.last_arrival = max(self.last_arrival, time.monotonic())
            pending, self._pending = list(self._pending), collections.deque()
            for stamp, data in sorted(pending, key=lambda p: p[0]):
                self._add(stamp, data)

    def _add(self, stamp: int, data) -> None:
        if stamp < self.t0:
            self.before_enable += 1
            return
        if not self.received:
            self.first_arrival = time.monotonic()
        self.last_arrival = time.monotonic()
        k = (stamp - self.t0) // self.dt_ns
        if k >= self.N - 1 and not self.done.is_set():
            self.at_done = self.state
            self.done.set()           # the last sample of the run (or one after it: samples may skip)
        if not 0 <= k < self.N:
            return
        self.at_last = self.state
        n = self.model.n
        row = np.asarray(data[STAMP_WORDS:STAMP_WORDS + 5 * n])
        if not np.isnan(self.cstate[k, 0]):
            self.duplicates += 1
        self.cstate[k] = row
        if len(data) > STAMP_WORDS + 5 * n and k % 10 == 0:
            # a copy: ``data`` may be a view of the received message's bytes, which a view
            # would keep alive (~5 MB per minute of run, the whole message for 10 numbers)
            self.internal.append(np.array(data[STAMP_WORDS + 5 * n:]))
        self.received += 1

    def behind_s(self, now: float) -> float:
        """How far behind the stack this process was at its latest controller_state, if that
        arrived within the last second (it is taking messages, late), else 0.  Realtime
        only: a lockstep stamp is the simulation's time."""
        return self.lag_ns * 1e-9 if now - self.state_msg_arrival < 1.0 else 0.0

    @property
    def last_sample(self) -> int:
        return int(np.max(np.nonzero(~np.isnan(self.cstate[:, 0]))[0], initial=-1))

    # ------------------------------------------------------------ bridge_state
    def on_bridge_state(self, msg):
        hw = msg.hardware_id
        if not self.remote_bridge and "hw_bridge-sim-" in hw and (
                self.bridge_pid is None or f"hw_bridge-sim-{self.bridge_pid}-" not in hw):
            self.foreign.add(hw)
            return
        s, why = bridge_state.decode(msg)
        if s is None:
            self.get_logger().warning(why)
            return
        prev = self.state
        self.state = s
        self.state_arrival = time.monotonic()
        if prev is None or (prev.state, prev.reason) != (s.state, s.reason):
            self.state_since = time.monotonic()
            self.state_history.append({"t_s": round(self.state_since - self.t_created, 3), "state": s.state,
                                       "reason": s.reason, "sample": s.sample})
        if self.closed is None and s.closed:
            self.closed = s
        if self.accept_from_ns is None and s.accepting:
            self.accept_from_ns = s.accept_from_ns      # the first enable (for the report)

    @property
    def state_at_end(self):
        """The bridge's state when the experiment's last sample (or the latest of them) was recorded."""
        return self.at_done or self.at_last

    def applied(self) -> dict | None:
        """Commands the bridge applied over the experiment: from the first state with the
        loop closed to the state when the last sample was recorded (or the latest one).
        None when the loop never closed."""
        end = self.state_at_end or self.state
        if self.closed is None or end is None:
            return None
        samples = end.sample - self.closed.sample
        applied = end.commands_applied - self.closed.commands_applied
        return {"samples": samples, "commands_applied": applied,
                "applied_percent": round(100.0 * applied / samples, 3) if samples > 0 else None}

    # ------------------------------------------------------------ /diagnostics
    def on_diagnostics(self, msg):
        for st in msg.status:
            self.diagnostics[st.name] = {kv.key: kv.value for kv in st.values}
            self.diagnostics[st.name]["_message"] = st.message
            self.diag_levels[st.name] = st.level[0] if isinstance(st.level, bytes) else int(st.level)

    def gaps(self) -> dict:
        """:func:`missing_runs` of the record up to the last sample received."""
        return missing_runs(~np.isnan(self.cstate[: self.last_sample + 1, 0]))

    def record(self, chain=None):
        """(RunRecord, missing samples) of what was received (:func:`.report.record_of`)."""
        return record_of(self.model, self.cstate, self.internal, chain, self.dt_ns)


def missing_runs(have) -> dict:
    """The runs of consecutive samples missing from a record (``have``: one bool per
    sample): how many, the longest, the samples in them and how many runs of each length.
    A pause of the machine costs one run as long as the pause; a process that cannot keep
    up costs many runs of one or two samples."""
    labels, edges = ("1", "2-5", "6-20", "21-100", ">100"), (1, 2, 6, 21, 101)
    hist = dict.fromkeys(labels, 0)
    miss = np.concatenate(([0], (~np.asarray(have, dtype=bool)).astype(np.int8), [0]))
    d = np.diff(miss)
    runs = (np.flatnonzero(d == -1) - np.flatnonzero(d == 1)).tolist()
    for r in runs:
        hist[labels[int(np.searchsorted(edges, r, side="right")) - 1]] += 1
    return {"runs": len(runs), "longest": max(runs, default=0), "samples": int(sum(runs)), "histogram": hist}
