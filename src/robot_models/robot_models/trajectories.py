"""Desired pose trajectories with analytic first and second derivatives.

* :class:`RampedHarmonic` - ``chi_d(t) = chi0 + s(t) (A cos wt + B sin wt + C)`` with the
  thesis's smooth start ``s(t) = 1 - exp(-kappa t^3)`` (s, s', s'' vanish at t = 0, so the
  motion starts at rest at chi0).  The five-bar experiment of 4.7 and the Hexapod
  experiment of 5.4.2 (eqs. 5.86-5.87) are both of this form.
* :func:`circle` - a RampedHarmonic that starts at a point of a circle and settles on it.
* :class:`PointToPoint` - rest-to-rest quintic between two poses, then hold.

Each trajectory can check itself against a robot model (:meth:`Trajectory.validate`):
every sample must be reachable in the model's working mode, stay inside the joint
limits, and keep the singularity measures above the model's margin.  A violation
raises :class:`TrajectoryError` naming the time, the pose and the reason.
"""
from __future__ import annotations

import inspect
import math

import numpy as np

from ._jit import njit
from .base import ConfigError, RobotModel

RAMPED_HARMONIC, POINT_TO_POINT = 0, 1


@njit(cache=True)
def sample_kernel(kind, params, n, t, out):
    """Fill out = [chi_d, chi_dot_d, chi_ddot_d] (3n) at time t.

    RAMPED_HARMONIC params = [omega, kappa, duration, chi0(n), A(n), B(n), C(n)];
    POINT_TO_POINT params = [move_time, duration, start(n), goal(n)].
    """
    if kind == RAMPED_HARMONIC:
        w, k, dur = params[0], params[1], params[2]
        hold = t > dur                   # after the end: hold the last pose, at rest
        t = min(max(t, 0.0), dur)
        ex = math.exp(-k * t * t * t)
        s = 1.0 - ex
        s1 = 3.0 * k * t * t * ex
        s2 = (6.0 * k * t - 9.0 * k * k * t ** 4) * ex
        c = math.cos(w * t)
        sn = math.sin(w * t)
        for i in range(n):
            a = params[3 + n + i]
            b = params[3 + 2 * n + i]
            h = a * c + b * sn + params[3 + 3 * n + i]
            h1 = w * (-a * sn + b * c)
            h2 = -w * w * (a * c + b * sn)
            out[i] = params[3 + i] + s * h
            out[n + i] = 0.0 if hold else s1 * h + s * h1
            out[2 * n + i] = 0.0 if hold else s2 * h + 2.0 * s1 * h1 + s * h2
    else:
        T = params[0]
        u = min(max(t, 0.0), T) / T
        p0 = 10 * u ** 3 - 15 * u ** 4 + 6 * u ** 5
        p1 = (30 * u ** 2 - 60 * u ** 3 + 30 * u ** 4) / T
        p2 = (60 * u - 180 * u ** 2 + 120 * u ** 3) / T ** 2
        for i in range(n):
            d = params[2 + n + i] - params[2 + i]
            out[i] = params[2 + i] + p0 * d
            out[n + i] = p1 * d
            out[2 * n + i] = p2 * d


class TrajectoryError(ValueError):
    """The trajectory leaves the workspace or comes too near a singularity; ``t`` and
    ``chi`` (from :meth:`Trajectory.validate`): the time and pose of the first sample
    that fails, None when the error is not about a sample."""

    def __init__(self, message: str, t: float | None = None, chi=None):
        super().__init__(message)
        self.t = t
        self.chi = None if chi is None else np.array(chi, dtype=float)


def _vec(v, n, where):
    arr = np.asarray(v, dtype=float)
    if arr.ndim == 0:
        arr = np.full(n, float(arr))
    if arr.shape != (n,) or not np.all(np.isfinite(arr)):
        raise ConfigError(f"{where}: expected {n} finite numbers, got {v!r}")
    return arr


class Trajectory:
    """chi_d(t) for t in [0, duration]; after ``duration`` the last pose holds, at rest
    (zero velocity and acceleration)."""

    n: int
    duration: float
    kind: int = -1
    params: np.ndarray

    def sample_flat(self, t: float, out: np.ndarray | None = None) -> np.ndarray:
        """[chi_d, chi_dot_d, chi_ddot_d] (3n) at time t (s), clamped to [0, duration]."""
        if out is None:
            out = np.empty(3 * self.n)
        sample_kernel(self.kind, self.params, self.n, float(t), out)
        return out

    def sample(self, t: float) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(chi_d, chi_dot_d, chi_ddot_d) at time t (s)."""
        f = self.sample_flat(t)
        n = self.n
        return f[:n], f[n:2 * n], f[2 * n:]

    def validate(self, model: RobotModel, dt: float = 0.005, margin: float | None = None) -> dict:
        """Check the whole trajectory against ``model``; return a summary or raise."""
        if model.n != self.n:
            raise TrajectoryError(f"trajectory has {self.n} coordinates, robot {model.name} has {model.n}")
        margin = model.singularity_margin if margin is None else float(margin)
        limits = getattr(model, "joint_limits", None)
        worst = math.inf
        worst_t = 0.0
        q_min = np.full(model.n, np.inf)
        q_max = np.full(model.n, -np.inf)
        steps = int(math.ceil(self.duration / dt - 1e-9))     # the last sample is the end
        for k in range(steps + 1):
            t = min(k * dt, self.duration)
            chi, chid, _ = self.sample(t)
            st = model.state_from_pose(chi, chid)

            def fail(why):       # the sample's description only for a failure (formatting is slow)
                raise TrajectoryError(f"t = {t:.3f} s, pose {np.array2string(chi, precision=5)}: {why}", t, chi)
            if not st.ok:
                fail(st.reason)
            m = min(st.margins.values())
            if m < worst:
                worst, worst_t = m, t
            if m < margin:
                name = min(st.margins, key=st.margins.get)
                fail(f"too near a singularity, {name} = {m:.3f} < margin {margin:.3f}")
            if limits is not None:
                lo, hi = limits
                bad = np.nonzero((st.q < lo) | (st.q > hi))[0]
                if bad.size:
                    j = int(bad[0])
                    fail(f"joint {model.joint_names[j]} = {st.q[j]:.4f} outside its limits "
                         f"[{lo[j]:.4f}, {hi[j]:.4f}]")
            q_min = np.minimum(q_min, st.q)
            q_max = np.maximum(q_max, st.q)
        return {"min_margin": worst, "min_margin_time": worst_t, "q_min": q_min, "q_max": q_max}


class RampedHarmonic(Trajectory):
    """chi0 + s(t) (A cos(w t) + B sin(w t) + C), s(t) = 1 - exp(-kappa t^3)."""

    def __init__(self, chi0, A, B, C, omega: float, kappa: float, duration: float):
        self.chi0 = np.asarray(chi0, dtype=float)
        self.n = self.chi0.shape[0]
        self.A = _vec(A, self.n, "trajectory.A")
        self.B = _vec(B, self.n, "trajectory.B")
        self.C = _vec(C, self.n, "trajectory.C")
        self.chi0 = _vec(chi0, self.n, "trajectory.chi0")
        for name, v in (("omega", omega), ("kappa", kappa), ("duration", duration)):
            if not (isinstance(v, (int, float)) and math.isfinite(v)):
                raise ConfigError(f"trajectory.{name}: must be a finite number, got {v!r}")
        if kappa <= 0:
            raise ConfigError("trajectory.kappa: must be > 0")
        if duration <= 0:
            raise ConfigError("trajectory.duration: must be > 0")
        self.omega = float(omega)
        self.kappa = float(kappa)
        self.duration = float(duration)
        self.kind = RAMPED_HARMONIC
        self.params = np.concatenate([[self.omega, self.kappa, self.duration], self.chi0, self.A,
                                      self.B, self.C])


def circle(start, center, radius: float, omega: float, kappa: float, duration: float) -> RampedHarmonic:
    """Planar circle (first two pose coordinates) entered smoothly from ``start``.

    ``start`` must lie on the circle; the motion is counter-clockwise for omega > 0.
    The thesis experiment (4.7) is ``circle((0, 0.127), (0.04, 0.127), 0.04, 1, 10, 19)``:
    x = 0.04 s(t) (1 - cos t), y = 0.127 - 0.04 s(t) sin t.
    """
    start = np.asarray(start, dtype=float)
    center = np.asarray(center, dtype=float)
    if start.shape != center.shape or start.ndim != 1 or start.shape[0] < 2:
        raise ConfigError("trajectory.start/center: need two vectors of the same length >= 2")
    if not (radius > 0 and math.isfinite(radius)):
        raise ConfigError(f"trajectory.radius: must be > 0, got {radius!r}")
    d = start[:2] - center[:2]
    if abs(math.hypot(d[0], d[1]) - radius) > 1e-9 + 1e-6 * radius:
        raise ConfigError(f"trajectory.start: {start[:2].tolist()} is not on the circle of radius "
                          f"{radius} about {center[:2].tolist()}")
    phi0 = math.atan2(d[1], d[0])
    n = start.shape[0]
    A = np.zeros(n)
    B = np.zeros(n)
    C = np.zeros(n)
    A[:2] = radius * np.array([math.cos(phi0), math.sin(phi0)])
    B[:2] = radius * np.array([-math.sin(phi0), math.cos(phi0)])
    C[:2] = center[:2] - start[:2]
    return RampedHarmonic(start, A, B, C, omega, kappa, duration)


class PointToPoint(Trajectory):
    """Rest-to-rest quintic from ``start`` to ``goal`` in ``move_time``, then hold."""

    def __init__(self, start, goal, move_time: float, duration: float | None = None):
        self.start = np.asarray(start, dtype=float)
        self.n = self.start.shape[0]
        self.start = _vec(start, self.n, "trajectory.start")
        self.goal = _vec(goal, self.n, "trajectory.goal")
        if not (move_time > 0 and math.isfinite(move_time)):
            raise ConfigError("trajectory.move_time: must be > 0")
        self.move_time = float(move_time)
        self.duration = float(duration if duration is not None else move_time)
        if self.duration < self.move_time:
            raise ConfigError("trajectory.duration: must be >= move_time")
        self.kind = POINT_TO_POINT
        self.params = np.concatenate([[self.move_time, self.duration], self.start, self.goal])


def with_duration(traj: Trajectory, duration: float) -> Trajectory:
    """The same motion run for ``duration`` s (a periodic motion simply goes on)."""
    if not (duration > 0 and math.isfinite(duration)):
        raise ConfigError(f"trajectory duration: must be > 0, got {duration!r}")
    if isinstance(traj, RampedHarmonic):
        return RampedHarmonic(traj.chi0, traj.A, traj.B, traj.C, traj.omega, traj.kappa, duration)
    if isinstance(traj, PointToPoint):
        return PointToPoint(traj.start, traj.goal, traj.move_time, max(duration, traj.move_time))
    raise ConfigError(f"trajectory: cannot change the duration of {type(traj).__name__}")


def _check_fields(kind: str, builder, spec: dict) -> None:
    """The fields of ``spec`` against what ``builder`` takes: a missing or an unknown one
    is a ConfigError naming it (``trajectory.<field>``) and the fields of the kind."""
    sig = inspect.signature(builder).parameters.values()
    required = [p.name for p in sig if p.default is inspect.Parameter.empty]
    optional = [p.name for p in sig if p.default is not inspect.Parameter.empty]
    fields = f"{kind} takes {', '.join(required)}" + (f" (optional: {', '.join(optional)})" if optional else "")
    missing = [f"trajectory.{k}" for k in required if k not in spec]
    unknown = [f"trajectory.{k}" for k in spec if k not in required + optional]
    if missing:
        raise ConfigError(f"trajectory ({kind}): missing {', '.join(missing)}; {fields}")
    if unknown:
        raise ConfigError(f"trajectory ({kind}): {', '.join(unknown)} not a field of this kind; {fields}")


def make_trajectory(spec: dict, n: int) -> Trajectory:
    """Trajectory from a description mapping; ``kind`` selects the class.

    kinds: ``circle`` (start, center, radius, omega, kappa, duration),
    ``ramped_harmonic`` (chi0, A, B, C, omega, kappa, duration),
    ``point_to_point`` (start, goal, move_time, duration).
    """
    spec = dict(spec)
    kind = spec.pop("kind", None)
    builders = {"circle": circle, "ramped_harmonic": RampedHarmonic, "point_to_point": PointToPoint}
    if kind not in builders:
        raise ConfigError(f"trajectory.kind: unknown kind {kind!r}; choose one of {sorted(builders)}")
    _check_fields(kind, builders[kind], spec)
    traj = builders[kind](**spec)
    if traj.n != n:
        raise ConfigError(f"trajectory: {traj.n} coordinates, the robot has {n}")
    return traj
