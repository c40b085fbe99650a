"""Rolling timing statistics (ROS-free): the one implementation every node uses.

``RollingStats.add`` is a store into an ``array('d')`` ring (cheap enough for a 1 kHz
loop to call a few times per sample); the percentiles are computed only when
:meth:`RollingStats.summary` is called, e.g. for /diagnostics.
"""
from __future__ import annotations

import time
from array import array

import numpy as np


class RollingStats:
    """Recent values (a ring of ``size``) for percentiles, plus the all-time maximum."""

    def __init__(self, size: int = 2000):
        self.size = int(size)
        self.buf = array("d", bytes(8 * self.size))
        self.count = 0
        self.max_all = 0.0

    def add(self, x: float) -> None:
        self.buf[self.count % self.size] = x
        self.count += 1
        if x > self.max_all:
            self.max_all = x

    def values(self) -> np.ndarray:
        """The values in the ring (at most ``size``, not in arrival order once it wrapped)."""
        return np.frombuffer(self.buf, dtype=float)[:min(self.count, self.size)].copy()

    def summary(self) -> dict:
        """p50, p99 and max of the ring, the all-time max and the count (zeros when empty)."""
        v = self.values()
        if v.size == 0:
            return {"p50": 0.0, "p99": 0.0, "max": 0.0, "max_all": 0.0, "count": 0}
        p50, p99 = np.percentile(v, [50, 99])
        return {"p50": float(p50), "p99": float(p99),
                "max": float(v.max()), "max_all": float(self.max_all), "count": int(self.count)}


class SampleAges:
    """A node's share of the sensor -> command latency: the age of a sample (now on
    CLOCK_MONOTONIC minus the sample's deadline there) at named points, e.g. when
    ``joint_states`` arrived and when ``pose`` left.  The deadline is the stamp minus the
    bridge's ``monotonic_offset_ns`` (ros_plumbing.bridge_state), so it holds for the
    processes on the bridge's host only; with no offset (lockstep, no bridge_state yet)
    nothing is recorded.  Summaries go to /diagnostics as ``age_<point>_us``."""

    def __init__(self, *points: str, size: int = 2000):
        self.stats = {p: RollingStats(size) for p in points}
        self.offset_ns = 0

    def mark(self, point: str, stamp_ns: int) -> None:
        if self.offset_ns:
            self.stats[point].add((time.monotonic_ns() + self.offset_ns - stamp_ns) / 1e3)

    def summary(self) -> dict:
        return {f"age_{p}_us": st.summary() for p, st in self.stats.items() if st.count}
