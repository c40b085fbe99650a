"""The bridge's own protection of the mechanism, whatever the controller commands (ROS-free).

:class:`MechanismGuard` is called by :class:`hw_bridge.bridge.BridgeCore` once per
sample with the measured joint position and velocity.  It answers ``""`` or the
reason why the mechanism must be braked now, naming the limit:

* **velocity**: a joint's (filtered) velocity beyond ``protection.velocity_limit``;
* **position**: the *predicted stop* of a joint beyond its joint limit less
  ``protection.position_margin`` (or the joint already beyond it);
* **singularity / assembly**: the model's singularity measures (the margins the
  forward-kinematics node reports: ``robot_models`` ``state_kernel``) below
  ``protection.singularity_guard`` at the predicted stop, or no assembly there.

The predicted stop is where the mechanism would come to rest if the bridge started to
brake now.  The kinetic energy ``T = 1/2 chi_dot^T Ms chi_dot`` (the model's inertia,
so it grows near a singularity, where a joint's effective inertia does) is increased by
what the actuators can add during the reaction time (``REACTION_SAMPLES`` periods:
the sample that trips, the command in flight, the lag of the velocity estimate); the
brake then takes it out along the direction of motion ``u``, with the effort the bridge
commands and the amplifiers give (``min(effort_limit, peak current)``, per joint ``F_i``;
an amplifier's I^2 t fold-back, after seconds at high current, is not modelled) less
gravity's push along ``u``.  For the damping brake
``tau = -D q_dot + g_q`` (saturated at ``F``; ``g_q`` the model's gravity, which the
brake also holds with ``protection.hold``), the one-dimensional motion
``m_u s_dot = -min(D_u s, F_u)`` stops after::

    s <= v_s:  m_u s / D_u                                     v_s = F_u / D_u
    s >  v_s:  m_u (s^2 - v_s^2) / (2 F_u) + m_u v_s / D_u

with ``m_u = 2 T / |q_dot|^2``, ``F_u = sum F_i |u_i| + u . g_q``, ``D_u = sum D_i u_i^2``.
For the ``zero`` brake the mechanism is assumed to coast at its speed for
``brake_time`` (friction ignored).  The predicted stop is ``q + q_dot h`` with ``h``
the reaction time plus that distance over the speed.  The velocity in the prediction
is the difference of the last two samples (1 ms of lag instead of the velocity
filter's few ms).

One model evaluation per sample, at the predicted stop; the inertia and gravity of
the prediction come from the previous sample's evaluation (one period old, at a point
ahead of the mechanism).  Cost per call: docs/PERFORMANCE.md ("The bridge's
protection").  :meth:`brake_effort` is the damping brake's effort for a velocity.
"""
from __future__ import annotations

import math
import time

import numpy as np

from robot_models._jit import njit
from robot_models.layout import GS, JA, MARG, MS
from ros_plumbing.stats import RollingStats

#: periods between a measurement and the brake being in effect, in the prediction
REACTION_SAMPLES = 3
#: samples in a row below protection.rest_velocity on every joint: at rest, the brake ends
REST_SAMPLES = 20
#: the velocity of the prediction is the difference over the last gap samples when the
#: gap is at most this, else the bridge's filtered velocity
MAX_DIFFERENCE_GAP = 5

# what _step found (the index says which joint)
OK, VELOCITY, BEYOND, WOULD_STOP, INSIDE_MARGIN, NO_BRAKE = range(6)


def _fmt(x: float) -> str:
    return f"{x:.3g}"


@njit(cache=True)
def _step(q, v, q_prev, gap, dt, buf, off, have_state, force, damping, gq, vlim, lo, hi, lo_m, hi_m,
          t_react, coast, stop):
    """The numbers of one check (see the module docstring), compiled: one call per sample.

    ``gap``: samples since ``q_prev`` (0: none usable, the filtered ``v`` is used).
    Writes the predicted stop into ``stop``; returns (finding, joint index, braking
    distance along the motion, speed, largest |v_i| / vlim_i).  ``coast`` > 0: the zero
    brake (the mechanism coasts that long); ``lo``/``hi`` empty: no position check."""
    n = q.shape[0]
    finding = OK
    index = -1
    ratio = 0.0
    for i in range(n):
        r = abs(v[i]) / vlim[i]
        if r > ratio:
            ratio = r
        if r > 1.0 and finding == OK:
            finding = VELOCITY
            index = i
    # the velocity of the prediction: the difference over the last samples (1 ms of lag)
    vd = np.empty(n)
    for i in range(n):
        vd[i] = (q[i] - q_prev[i]) / (gap * dt) if gap > 0 else v[i]
    s2 = 0.0
    for i in range(n):
        s2 += vd[i] * vd[i]
    dist = 0.0
    speed = math.sqrt(s2)
    h = 0.0
    if s2 > 0.0 and have_state:
        # kinetic energy with the inertia of the last evaluation: T = 1/2 (J_A vd)^T Ms (J_A vd)
        chid = np.zeros(n)
        for r in range(n):
            for c in range(n):
                chid[r] += buf[off[JA] + n * r + c] * vd[c]
        t0 = 0.0
        for r in range(n):
            acc = 0.0
            for c in range(n):
                acc += buf[off[MS] + n * r + c] * chid[c]
            t0 += 0.5 * chid[r] * acc
        if t0 > 0.0:
            p_in = 0.0
            f_u = 0.0
            d_u = 0.0
            for i in range(n):
                u = vd[i] / speed
                p_in += force[i] * abs(vd[i])
                f_u += force[i] * abs(u) + gq[i] * u        # gravity's term along u
                d_u += damping[i] * u * u
            m_u = 2.0 * t0 / s2
            s_r = speed * math.sqrt((t0 + p_in * t_react) / t0)
            if coast > 0.0:
                dist = s_r * coast
            elif f_u <= 0.0:
                dist = math.inf
            else:
                vs = f_u / d_u
                if s_r <= vs:
                    dist = m_u * s_r / d_u
                else:
                    dist = m_u * (s_r * s_r - vs * vs) / (2.0 * f_u) + m_u * vs / d_u
            if math.isinf(dist):
                if finding == OK:
                    finding = NO_BRAKE
            else:
                h = t_react + dist / speed
                dist += speed * t_react
    for i in range(n):
        stop[i] = q[i] + vd[i] * h if h > 0.0 else q[i]
    if finding == OK and lo.shape[0] == n:
        for i in range(n):
            if q[i] < lo[i] or q[i] > hi[i]:
                return BEYOND, i, dist, speed, ratio
            if stop[i] < lo_m[i] or stop[i] > hi_m[i]:
                return (WOULD_STOP if h > 0.0 else INSIDE_MARGIN), i, dist, speed, ratio
    return finding, index, dist, speed, ratio


@njit(cache=True)
def _evaluated(buf, off, gq):
    """After a successful model evaluation: gravity in joint space g_q = J_A^T gs (into
    ``gq``), and (index, value) of the smallest singularity measure ((-1, 1) if none)."""
    n = gq.shape[0]
    for c in range(n):
        acc = 0.0
        for r in range(n):
            acc += buf[off[JA] + n * r + c] * buf[off[GS] + r]
        gq[c] = acc
    j = -1
    m = 1.0
    for i in range(off[MARG + 1] - off[MARG]):
        x = buf[off[MARG] + i]
        if j < 0 or x < m:
            j = i
            m = x
    return j, m


class MechanismGuard:
    """The checks of the module docstring for one robot.

    ``model``: the robot model (its ``state_kernel``, layout and joint names);
    ``spec``: the description's :class:`robot_models.description.Protection`;
    ``chain``: the bridge's signal chain (effort limits, peak current);
    ``joint_limits``: (lower, upper) arrays or None (then no position check).
    """

    def __init__(self, model, spec, chain, joint_limits, dt: float):
        n = model.n
        if chain.n != n:
            raise ValueError(f"protection: the chain has {chain.n} axes, the model {n}")
        self.n = n
        self.robot = model.name
        self.names = tuple(model.joint_names)
        self.units = tuple(model.joint_units)
        # the joints' common unit (rad or m) for speeds and distances along the motion
        self._unit = self.units[0] if len(set(self.units)) == 1 else "joint units"
        self.margin_names = tuple(model.margin_names)
        self.spec = spec
        self.dt = float(dt)
        self._kernel = model.state_kernel
        self._reason_for = model.reason_for
        # the kernel's parameters, copied: the warm start of an iterative direct
        # kinematics (Hexapod) lives in them and must follow this guard's points only
        self._aux = np.array(model.kernel_params(), dtype=float)
        self._off = np.asarray(model.layout, dtype=np.int64)
        self._buf = np.zeros(int(self._off[-1]))     # the last successful evaluation
        self._scratch = np.zeros(int(self._off[-1]))
        self._have_state = False
        self.vlim = np.array(spec.velocity_limit, dtype=float)
        self._force = np.minimum(np.asarray(chain.effort_limit, dtype=float), chain.peak_effort)
        self.effort_limit = [float(x) for x in chain.effort_limit]
        self.damping = None if spec.brake_damping is None else [float(x) for x in spec.brake_damping]
        self._damping = np.zeros(n) if spec.brake_damping is None else np.array(spec.brake_damping, dtype=float)
        self._coast = spec.brake_time if spec.brake_damping is None else 0.0
        self.rest = [float(x) for x in spec.rest_velocity]
        if joint_limits is None:
            self.limits = None
            self._lo = self._hi = self._lo_m = self._hi_m = np.zeros(0)
        else:
            self.limits = tuple(np.array(a, dtype=float) for a in joint_limits)
            self._lo, self._hi = self.limits
            self._lo_m = self._lo + np.asarray(spec.position_margin, dtype=float)
            self._hi_m = self._hi - np.asarray(spec.position_margin, dtype=float)
            if np.any(self._lo_m >= self._hi_m):
                raise ValueError("protection.position_margin: leaves no room between the joint limits")
        self.guard = spec.singularity_guard
        self.t_react = REACTION_SAMPLES * self.dt
        self._gq = np.zeros(n)                   # joint-space gravity J_A^T gs at the last evaluation
        self._q = np.zeros(n)
        self._v = np.zeros(n)
        self._q_prev = np.zeros(n)
        self._k_prev = None
        self._stop = np.zeros(n)
        self._zero = np.zeros(n)
        # compile / load the kernels now, not at the first sample
        self._kernel(model.home(), self._zero, self._aux.copy(), self._scratch)
        _evaluated(self._scratch, self._off, np.zeros(n))
        _step(self._q, self._v, self._q_prev, 0, self.dt, self._buf, self._off, False, self._force, self._damping,
              self._gq, self.vlim, self._lo, self._hi, self._lo_m, self._hi_m, self.t_react, self._coast, self._stop)
        # figures for diagnostics, since the start
        self.cost_us = RollingStats(4096)
        self._min_margin = math.inf
        self._max_speed_ratio = 0.0
        self._max_stop_distance = 0.0
        self.checks = 0

    # ------------------------------------------------------------------ checks
    def check(self, k: int, q, v) -> str:
        """'' or why the mechanism must be braked now (naming the limit); ``q``, ``v``
        the measured position and filtered velocity of sample ``k`` (sequences, n)."""
        t0 = time.perf_counter_ns()
        try:
            return self._check(k, q, v)
        finally:
            self.checks += 1
            self.cost_us.add((time.perf_counter_ns() - t0) / 1e3)

    def _check(self, k, q, v) -> str:
        qa, stop = self._q, self._stop
        qa[:] = q
        self._v[:] = v
        gap = 0 if self._k_prev is None else k - self._k_prev
        if gap > MAX_DIFFERENCE_GAP:
            gap = 0
        finding, i, dist, speed, ratio = _step(
            qa, self._v, self._q_prev, gap, self.dt, self._buf, self._off, self._have_state, self._force,
            self._damping, self._gq, self.vlim, self._lo, self._hi, self._lo_m, self._hi_m, self.t_react,
            self._coast, stop)
        self._q_prev[:] = qa
        self._k_prev = k
        if ratio > self._max_speed_ratio:
            self._max_speed_ratio = ratio
        if dist > self._max_stop_distance:
            self._max_stop_distance = dist
        why = self._say(finding, i, q, v, dist, speed) if finding else ""
        # the model at the predicted stop (the measured point when at rest)
        code = self._kernel(stop, self._zero, self._aux, self._scratch)
        if code == 0:
            self._buf, self._scratch = self._scratch, self._buf
            self._have_state = True
            j, m = _evaluated(self._buf, self._off, self._gq)
            if j >= 0:
                if m < self._min_margin:
                    self._min_margin = m
                if self.guard is not None and m < self.guard and not why:
                    where = "" if dist == 0.0 else f" at the predicted stop (at {_fmt(speed)} {self._unit}/s)"
                    why = (f"{self.robot} singularity measure {self.margin_names[j]} {_fmt(m)} below its guard "
                           f"{self.guard:g}{where}")
        elif not why:
            self._min_margin = 0.0
            where = "measured configuration" if dist == 0.0 else "predicted stop"
            why = f"{self.robot} {where} q = [{', '.join(_fmt(x) for x in stop)}]: {self._reason_for(code)}"
        return why

    def _say(self, finding, i, q, v, dist, speed) -> str:
        """The text of a finding of _step, naming the limit."""
        if finding == VELOCITY:
            return f"joint {self.names[i]} velocity {_fmt(v[i])} {self.units[i]}/s beyond its limit {self.vlim[i]:g}"
        if finding == NO_BRAKE:
            return (f"{self.robot}: the brake cannot stop the motion at {_fmt(speed)} {self._unit}/s against "
                    "gravity here")
        name, unit, margin = self.names[i], self.units[i], self.spec.position_margin[i]
        if finding == BEYOND:
            lim = self._lo[i] if q[i] < self._lo[i] else self._hi[i]
            return f"joint {name} at {_fmt(q[i])} {unit} beyond its limit {lim:g}"
        x = self._stop[i]
        lim = self._lo[i] if x < self._lo_m[i] else self._hi[i]
        if finding == INSIDE_MARGIN:
            return f"joint {name} at {_fmt(q[i])} {unit}, inside the margin {margin:g} of its limit {lim:g}"
        return (f"joint {name} would stop at {_fmt(x)} {unit} (at {_fmt(speed)} {self._unit}/s, braking distance "
                f"{_fmt(dist)} {self._unit}), inside the margin {margin:g} of its limit {lim:g}")

    # ------------------------------------------------------------------- brake
    def brake_effort(self, v) -> list:
        """The damping brake for velocity ``v``: -D v plus the model's gravity (at the last
        evaluated point: the predicted stop, which is the measured q at rest), saturated at
        the effort limit."""
        out = []
        for d, x, g, lim in zip(self.damping, v, self._gq.tolist(), self.effort_limit):
            e = g - d * x
            out.append(lim if e > lim else -lim if e < -lim else e)
        return out

    def at_rest(self, v) -> bool:
        return all(abs(x) < r for x, r in zip(v, self.rest))

    def summary(self) -> dict:
        """Figures since the start: the smallest singularity measure at the predicted stops,
        the largest |velocity| / limit, the largest braking distance predicted (joint
        units, along the motion), and the cost of a check (us, the last 4096)."""
        return {"checks": self.checks, "min_margin": self._min_margin if self.margin_names else None,
                "max_speed_ratio": self._max_speed_ratio, "max_stop_distance": self._max_stop_distance,
                "cost_us": self.cost_us.summary()}
