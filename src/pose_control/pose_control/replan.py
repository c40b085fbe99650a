"""The move from where the robot is back onto the path after a pause (ROS-free).

:class:`Rejoin` is a quintic per coordinate from ``(p0, v0, a0)`` at 0 to
``(p1, v1, a1)`` at ``T``: position, velocity and acceleration are continuous at both
ends, so a reference that switches from holding the measured pose to the rejoin and
from the rejoin back to the path has no jump in any of the three.
:meth:`Rejoin.plan` picks ``T``: at least ``min_time``, lengthened until the largest
speed of the move is within ``max_speed`` (or 1.25 times the faster of the robot's speed
at the start and the path's at the end, where those are faster).

The same quintic, ending at rest, is the motion to a goal given at run time and the
stop of the hold service (:func:`plan_goal`, :func:`plan_stop`): it starts from the
reference in force (its position, velocity and acceleration), and it takes the shortest
whole number of samples that keeps the speed and acceleration of every coordinate
within ``motion_limits`` of the robot description (the peaks are found exactly, from
the roots of the quintic's derivatives).  A :class:`Rejoin` is a
:class:`~robot_models.trajectories.Trajectory`: its ``validate`` is the start-up check
of the path (workspace, joint limits, singularity margin), sample by sample.
"""
from __future__ import annotations

import math

import numpy as np

from robot_models.trajectories import Trajectory


def _horner(coeffs, u: float) -> float:
    """sum coeffs[k] u^k."""
    acc = 0.0
    for c in reversed(coeffs):
        acc = acc * u + c
    return acc


def _roots_in_unit(coeffs) -> list[float]:
    """The real roots in (0, 1) of sum coeffs[k] u^k (degree <= 3), the terms too small
    to matter over [0, 1] dropped (a rounding residue of a leading coefficient would put
    the roots elsewhere)."""
    big = max(abs(c) for c in coeffs)
    coeffs = list(coeffs)
    while coeffs and abs(coeffs[-1]) <= 1e-12 * big:
        coeffs.pop()
    if len(coeffs) < 2:
        return []
    if len(coeffs) == 2:
        roots = [-coeffs[0] / coeffs[1]]
    elif len(coeffs) == 3:
        c0, c1, c2 = coeffs
        disc = c1 * c1 - 4 * c2 * c0
        if disc < 0:
            return []
        q = -0.5 * (c1 + math.copysign(math.sqrt(disc), c1))        # no cancellation
        roots = [q / c2] + ([c0 / q] if q != 0 else [])
    else:
        roots = [r.real for r in np.roots(coeffs[::-1]) if abs(r.imag) <= 1e-9 * max(1.0, abs(r))]
    return [r for r in roots if 0.0 < r < 1.0]


class PlanError(ValueError):
    """No motion within the limits (the reason names the coordinate and the figures)."""


class Rejoin(Trajectory):
    def __init__(self, p0, v0, a0, p1, v1, a1, T: float):
        if not (T > 0 and math.isfinite(T)):
            raise ValueError(f"rejoin duration must be > 0, got {T!r}")
        p0, v0, a0, p1, v1, a1 = (np.asarray(x, dtype=float) for x in (p0, v0, a0, p1, v1, a1))
        self.n = p0.shape[0]
        self.T = self.duration = float(T)
        d = p1 - p0
        c = np.zeros((6, self.n))
        c[0], c[1], c[2] = p0, v0, a0 / 2.0
        c[3] = (20 * d - (8 * v1 + 12 * v0) * T - (3 * a0 - a1) * T ** 2) / (2 * T ** 3)
        c[4] = (-30 * d + (14 * v1 + 16 * v0) * T + (3 * a0 - 2 * a1) * T ** 2) / (2 * T ** 4)
        c[5] = (12 * d - 6 * (v1 + v0) * T + (a1 - a0) * T ** 2) / (2 * T ** 5)
        self.c = c
        self.end = np.concatenate((p1, v1, a1))
        k = np.arange(6.0)
        self._rows = np.zeros((3 * self.n, 6))         # p, v, a as rows of coefficients of t^0..t^5
        self._rows[:self.n] = c.T
        self._rows[self.n:2 * self.n, :5] = (c[1:] * k[1:, None]).T
        self._rows[2 * self.n:, :4] = (c[2:] * (k[2:] * (k[2:] - 1))[:, None]).T
        self._powers = np.ones(6)

    def sample_flat(self, t: float, out: np.ndarray | None = None) -> np.ndarray:
        """[p, v, a] (3n) at time t (s) into the move; after T the end state."""
        n = self.n
        if out is None:
            out = np.empty(3 * n)
        if t >= self.T:
            out[:] = self.end
            return out
        t = max(t, 0.0)
        tt = self._powers
        tt[1], tt[2], tt[3], tt[4], tt[5] = t, t * t, t ** 3, t ** 4, t ** 5
        np.dot(self._rows, tt, out=out)      # [p; v; a] rows times (1, t, ..., t^5): one call
        return out

    def peaks(self) -> tuple[np.ndarray, np.ndarray]:
        """(largest |velocity|, largest |acceleration|) of each coordinate over [0, T],
        exactly: at the ends or where the next derivative vanishes (in u = t / T)."""
        T = self.T
        vel, acc = np.empty(self.n), np.empty(self.n)
        for i in range(self.n):
            sk = [float(self.c[k, i]) * T ** k for k in range(6)]          # p(u) = sum sk u^k
            pv = [k * sk[k] / T for k in range(1, 6)]
            pa = [k * (k - 1) * sk[k] / T ** 2 for k in range(2, 6)]
            pj = [k * (k - 1) * (k - 2) * sk[k] for k in range(3, 6)]       # d a / du, scaled
            vel[i] = max(abs(_horner(pv, u)) for u in [0.0, 1.0] + _roots_in_unit(pa))
            acc[i] = max(abs(_horner(pa, u)) for u in [0.0, 1.0] + _roots_in_unit(pj))
        return vel, acc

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


class MotionLimits:
    """Speed and acceleration limits per coordinate (robot_models MotionLimits), the
    coordinates' names and units for the reasons, and the sample period ``dt``: every
    planned move lasts a whole number of samples."""

    def __init__(self, velocity, acceleration, names, units, dt: float, max_time: float = 60.0):
        self.velocity = np.asarray(velocity, dtype=float)
        self.acceleration = np.asarray(acceleration, dtype=float)
        self.names, self.units = tuple(names), tuple(units)
        self.dt, self.max_time = float(dt), float(max_time)

    def violation(self, move: Rejoin) -> str:
        """"" if ``move`` keeps every limit, else the first one it breaks, with the figures."""
        vel, acc = move.peaks()
        tol = 1.0 + 1e-9
        for what, peak, lim, per in (("speed", vel, self.velocity, "/s"), ("acceleration", acc, self.acceleration,
                                                                           "/s^2")):
            bad = np.nonzero(peak > lim * tol)[0]
            if bad.size:
                i = int(bad[0])
                return (f"{self.names[i]} {what} {peak[i]:.4g} {self.units[i]}{per} > limit {lim[i]:.4g} "
                        f"{self.units[i]}{per}")
        return ""

    def shortest(self, start: np.ndarray, end_at) -> Rejoin:
        """The quintic from ``start`` ([p, v, a], 3n) to rest at ``end_at(T)`` (n) of the fewest
        samples within the limits; PlanError if the start already breaks them, or none
        within ``max_time``."""
        n = start.shape[0] // 3
        for what, x, lim, per in (("speed", start[n:2 * n], self.velocity, "/s"),
                                  ("acceleration", start[2 * n:], self.acceleration, "/s^2")):
            bad = np.nonzero(np.abs(x) > lim)[0]
            if bad.size:
                i = int(bad[0])
                raise PlanError(f"the reference's {self.names[i]} {what} {x[i]:.4g} {self.units[i]}{per} is "
                                f"already above its limit {lim[i]:.4g} {self.units[i]}{per}")

        def move(k):
            return to_rest(start, end_at(k * self.dt), k * self.dt)

        last = int(math.ceil(self.max_time / self.dt - 1e-9))
        lo, hi = 0, 1                      # lo: too short (0: none tried), hi: the candidate
        while self.violation(move(hi)):
            if hi >= last:
                raise PlanError(f"no move within the limits in {self.max_time:g} s "
                                f"({self.violation(move(hi))})")
            lo, hi = hi, min(last, int(math.ceil(hi * 1.5)))
        while hi - lo > 1:                 # hi keeps the limits, lo does not: the fewest samples
            mid = (lo + hi) // 2
            if self.violation(move(mid)):
                lo = mid
            else:
                hi = mid
        return move(hi)

def to_rest(start: np.ndarray, end: np.ndarray, T: float) -> Rejoin:
    """The quintic from ``start`` ([p, v, a], 3n) to ``end`` (n) at rest in ``T``."""
    n = end.shape[0]
    return Rejoin(start[:n], start[n:2 * n], start[2 * n:], end, np.zeros(n), np.zeros(n), T)


def plan_goal(start: np.ndarray, goal: np.ndarray, limits: MotionLimits, move_time: float | None = None) -> Rejoin:
    """From the reference ``start`` ([p, v, a], 3n) to ``goal`` (n) at rest.  Without
    ``move_time`` the shortest move within ``limits``; with it, that long (rounded up to
    a whole sample), or PlanError naming the limit it breaks and the shortest time."""
    goal = np.asarray(goal, dtype=float)
    if move_time is None:
        return limits.shortest(start, lambda T: goal)
    T = math.ceil(move_time / limits.dt - 1e-9) * limits.dt
    if not (T > 0 and T <= limits.max_time):
        raise PlanError(f"move time {move_time:g} s: must be > 0 and at most {limits.max_time:g} s")
    move = to_rest(start, goal, T)
    why = limits.violation(move)
    if why:
        try:
            best = f"the shortest within the limits is {limits.shortest(start, lambda T: goal).T:.3f} s"
        except PlanError as exc:
            best = str(exc)
        raise PlanError(f"move time {move_time:g} s too short: {why}; {best}")
    return move


def plan_stop(start: np.ndarray, limits: MotionLimits) -> Rejoin:
    """The quickest stop within ``limits`` from the reference ``start`` ([p, v, a], 3n): a
    quintic of T to rest at p + v T / 2 + a T^2 / 12 (from a constant speed v it slows
    down monotonically, v (1 - 3 u^2 + 2 u^3), u = t / T)."""
    n = start.shape[0] // 3
    p, v, a = start[:n], start[n:2 * n], start[2 * n:]
    return limits.shortest(start, lambda T: p + v * (T / 2.0) + a * (T * T / 12.0))
