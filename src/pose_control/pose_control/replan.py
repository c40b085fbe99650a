"""The move from where the robot is back onto the path after a pause (ROS-free).

:class:`Rejoin` is a quintic per coordinate from ``(p0, v0, a0)`` at 0 to
``(p1, v1, a1)`` at ``T``: position, velocity and acceleration are continuous at both
ends, so a reference that switches from holding the measured pose to the rejoin and
from the rejoin back to the path has no jump in any of the three.
:meth:`Rejoin.plan` picks ``T``: at least ``min_time``, lengthened until the largest
speed of the move is within ``max_speed`` (or 1.25 times the faster of the robot's speed
at the start and the path's at the end, where those are faster).
"""
from __future__ import annotations

import math

import numpy as np


class Rejoin:
    def __init__(self, p0, v0, a0, p1, v1, a1, T: float):
        if not (T > 0 and math.isfinite(T)):
            raise ValueError(f"rejoin duration must be > 0, got {T!r}")
        p0, v0, a0, p1, v1, a1 = (np.asarray(x, dtype=float) for x in (p0, v0, a0, p1, v1, a1))
        self.n = p0.shape[0]
        self.T = float(T)
        d = p1 - p0
        c = np.zeros((6, self.n))
        c[0], c[1], c[2] = p0, v0, a0 / 2.0
        c[3] = (20 * d - (8 * v1 + 12 * v0) * T - (3 * a0 - a1) * T ** 2) / (2 * T ** 3)
        c[4] = (-30 * d + (14 * v1 + 16 * v0) * T + (3 * a0 - 2 * a1) * T ** 2) / (2 * T ** 4)
        c[5] = (12 * d - 6 * (v1 + v0) * T + (a1 - a0) * T ** 2) / (2 * T ** 5)
        self.c = c
        self.end = np.concatenate((p1, v1, a1))

    def sample_flat(self, t: float, out: np.ndarray | None = None) -> np.ndarray:
        """[p, v, a] (3n) at time t (s) into the move; after T the end state."""
        n = self.n
        if out is None:
            out = np.empty(3 * n)
        if t >= self.T:
            out[:] = self.end
            return out
        t = max(t, 0.0)
        c = self.c
        out[:n] = c[0] + t * (c[1] + t * (c[2] + t * (c[3] + t * (c[4] + t * c[5]))))
        out[n:2 * n] = c[1] + t * (2 * c[2] + t * (3 * c[3] + t * (4 * c[4] + t * 5 * c[5])))
        out[2 * n:] = 2 * c[2] + t * (6 * c[3] + t * (12 * c[4] + t * 20 * c[5]))
        return out

    def peak_speed(self, points: int = 200) -> float:
        """Largest |velocity| of any coordinate over the move (sampled)."""
        n = self.n
        return max(float(np.abs(self.sample_flat(self.T * i / points)[n:2 * n]).max())
                   for i in range(points + 1))

    @classmethod
    def plan(cls, start: np.ndarray, end: np.ndarray, min_time: float, max_speed: float,
             max_time: float = 60.0) -> "Rejoin":
        """From ``start`` to ``end`` ([p, v, a] each, 3n); see the module docstring."""
        n = start.shape[0] // 3
        # the move cannot be slower than its ends: a robot measured moving faster than
        # max_speed (the coast of a timeout) got T = max_time, whose quintic carried it on
        # at that speed for seconds, to a singularity (a 10-minute soak, 2026-12-16)
        limit = max(max_speed, 1.25 * float(np.abs(end[n:2 * n]).max()),
                    1.25 * float(np.abs(start[n:2 * n]).max()))
        T = float(min_time)
        while True:
            move = cls(start[:n], start[n:2 * n], start[2 * n:], end[:n], end[n:2 * n], end[2 * n:], T)
            if T >= max_time or move.peak_speed() <= limit:
                return move
            T = min(T * 1.5, max_time)
