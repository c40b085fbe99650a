"""Records a run of the stack: controller_state, trajectory_state and /diagnostics.

Samples are indexed by their stamp, k = (t_k - t_0) / dt with t_0 the stamp at which
the trajectory started its path (``trajectory_state.t0_ns``: after the start-up
handshake, docs/INTERFACES.md), so the samples of the hold before it are not part of
the record and a lost or repeated message cannot shift it; the number of samples
missing is counted.  ``trajectory`` keeps the latest trajectory_state (its pauses).
"""
from __future__ import annotations

import threading
import time

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray
from rclpy.node import Node
from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
from std_msgs.msg import Float64MultiArray

from diagnostic_msgs.msg import DiagnosticStatus

from ros_plumbing import bridge_state, trajectory_state
from ros_plumbing.cdr import parse_float64_multiarray
from ros_plumbing.messages import STAMP_WORDS


class Recorder(Node):
    def __init__(self, model, duration: float, reliable: bool, dt: float = 1e-3, namespace: str = ""):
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
        self.done = threading.Event()
        self.diagnostics: dict[str, dict] = {}
        self.diag_levels: dict[str, int] = {}
        self.trajectory: trajectory_state.TrajectoryState | None = None
        self._early: dict[int, np.ndarray] = {}     # controller_state received before t0 was known
        self.create_subscription(DiagnosticStatus, trajectory_state.TOPIC, self.on_trajectory_state,
                                 bridge_state.qos())
        self.create_subscription(Float64MultiArray, "controller_state", self.on_state,
                                 QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=5000,
                                            reliability=ReliabilityPolicy.RELIABLE), raw=True)
        self.create_subscription(DiagnosticArray, "/diagnostics", self.on_diagnostics, 100)

    def on_state(self, raw):
        parsed = parse_float64_multiarray(raw)
        if parsed is None:
            from rclpy.serialization import deserialize_message
            data = np.asarray(deserialize_message(raw, Float64MultiArray).data, dtype=float)
        else:
            data = parsed[1]
        stamp = int(data[0]) * 1_000_000_000 + int(data[1])
        if self.t0 is None:
            self._early[stamp] = np.asarray(data)
            if len(self._early) > 100000:          # a long hold: keep its last 100 s
                del self._early[next(iter(self._early))]
            return
        self._row(stamp, data)

    def on_trajectory_state(self, msg):
        st, _ = trajectory_state.decode(msg)
        if st is None:
            return
        self.trajectory = st
        if self.t0 is None and st.started:
            self.t0 = st.t0_ns
            for stamp in sorted(self._early):
                if stamp >= self.t0:
                    self._row(stamp, self._early[stamp])
            self._early.clear()

    def _row(self, stamp, data):
        if not self.received:
            self.first_arrival = time.monotonic()
        self.last_arrival = time.monotonic()
        k = (stamp - self.t0) // self.dt_ns
        if k >= self.N - 1:
            self.done.set()           # the last sample of the run (or one after it: samples may skip)
        if not 0 <= k < self.N:
            return
        n = self.model.n
        row = np.asarray(data[STAMP_WORDS:STAMP_WORDS + 5 * n])
        if not np.isnan(self.cstate[k, 0]):
            self.duplicates += 1
        self.cstate[k] = row
        if len(data) > STAMP_WORDS + 5 * n and k % 10 == 0:
            self.internal.append(np.asarray(data[STAMP_WORDS + 5 * n:]))
        self.received += 1

    @property
    def last_sample(self) -> int:
        return int(np.max(np.nonzero(~np.isnan(self.cstate[:, 0]))[0], initial=-1))

    def on_diagnostics(self, msg):
        for st in msg.status:
            self.diagnostics[st.name] = {kv.key: kv.value for kv in st.values}
            self.diagnostics[st.name]["_message"] = st.message
            self.diag_levels[st.name] = st.level[0] if isinstance(st.level, bytes) else int(st.level)

    def record(self, chain=None):
        """(RunRecord, missing samples) of what was received.

        The applied effort is the commanded one through the signal chain's limit, DAC
        and amplifier arithmetic (what the bridge reports in joint_states.effort too);
        samples without a command count as zero."""
        from robot_models.simulation import RunRecord
        n = self.model.n
        c = self.cstate
        missing = int(np.isnan(c[:, 0]).sum())
        tau_cmd = np.nan_to_num(c[:, 2 * n:3 * n])
        tau_applied = tau_cmd.copy()
        if chain is not None:
            for k in range(self.N):
                tau_applied[k] = chain.dac_to_effort(chain.command_effort(tau_cmd[k])[0])[0]
        rec = RunRecord(robot=self.model.name, controller="", hardware_effects=True, dt=self.dt_ns * 1e-9,
                        t=np.arange(self.N) * self.dt_ns * 1e-9, chi=c[:, 3 * n:4 * n], chi_true=c[:, 3 * n:4 * n],
                        chi_d=c[:, 4 * n:5 * n], tau_cmd=c[:, 2 * n:3 * n], tau_applied=tau_applied,
                        q=np.full((self.N, n), np.nan))
        if self.internal:
            rec.internal["theta_hat"] = np.array(self.internal)
        return rec, missing
