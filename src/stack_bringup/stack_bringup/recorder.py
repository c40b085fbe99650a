"""The bringup's recorder: every topic of the run into ``run.mcap``, and how far the run got.

A :class:`~stack_bringup.record.Record` node (the same as ``ros2 run stack_bringup record``)
in the bringup's process, writing the stack's topics into the output directory's
``run.mcap``; with ``path=None`` (``bringup --no-record``) only ``controller_state`` and
``/diagnostics``, kept in memory.  Either way the report is computed from what was
recorded (:func:`stack_bringup.report.write_report`).

Progress: samples of ``controller_state`` are indexed by their stamp,
k = (t_k - t_0) / dt with t_0 the stamp of the first one; :attr:`done` is set at the last
sample of the run (k >= N - 1, or later: samples may skip).
"""
from __future__ import annotations

import threading
import time

from .record import DEFAULT_TOPICS, Record
from .rosbag2_mcap import BagWriter, MemoryBag, read_bag


class Recorder(Record):
    def __init__(self, duration: float, mode: str, namespace: str = "", path: str | None = None,
                 run_info: dict | None = None, dt: float = 1e-3):
        self.path = path
        bag = BagWriter(path, run_info=run_info) if path else MemoryBag(run_info)
        topics = DEFAULT_TOPICS if path else ("controller_state", "/diagnostics")
        super().__init__(bag, topics, mode, None, namespace, flush_period=1.0 if path else None,
                         node_name="recorder")
        self.dt_ns = int(round(dt * 1e9))
        self.N = int(round(duration / dt)) + 1
        self.t0 = None
        self.first_arrival = self.last_arrival = 0.0
        self.received = 0
        self.done = threading.Event()
        self.listeners["controller_state"] = [self._progress]

    def _progress(self, data, log_time, stamp) -> None:
        now = time.monotonic()
        if self.t0 is None:
            self.t0 = stamp
            self.first_arrival = now
        self.last_arrival = now
        k = (stamp - self.t0) // self.dt_ns
        if k >= self.N - 1:
            self.done.set()           # the last sample of the run (or one after it: samples may skip)
        if 0 <= k < self.N:
            self.received += 1

    def drain(self, executor, seconds: float = 0.3) -> None:
        """Spin ``seconds`` more: what the nodes sent up to the last sample (each topic on its
        own reader, so in no fixed order with controller_state) is still being delivered."""
        import rclpy.task
        executor.spin_until_future_complete(rclpy.task.Future(), timeout_sec=seconds)

    def upstream_topics(self) -> list[str]:
        """The recorded topics the nodes started before the bridge publish: the bringup waits
        for them before it starts the bridge, so that their first samples are recorded too."""
        return [t for t in ("controller_state", "effort_command", "pose", "configuration", "desired")
                if t in self.counts]

    def recording(self):
        """What was recorded, for the report (the file once :meth:`close` d, or the memory)."""
        return read_bag(self.path) if self.path else self.bag.recording()
