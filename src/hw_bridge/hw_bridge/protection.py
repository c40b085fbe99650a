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
``tau = -D q_dot`` (saturated at ``F``), the one-dimensional motion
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

from robot_models.layout import CHID, GS, JA, MARG, MS
from ros_plumbing.stats import RollingStats

#: periods between a measurement and the brake being in effect, in the prediction
REACTION_SAMPLES = 3
#: samples in a row below protection.rest_velocity on every joint: at rest, the brake ends
REST_SAMPLES = 20


def _fmt(x: float) -> str:
    return f"{x:.3g}"


class MechanismGuard:
    """The checks of the module docstring for one robot.

    ``model``: the robot model (its ``state_kernel``, layout and joint names);
    ``spec``: the description's :class:`robot_models.description.Protection`;
    ``chain``: the bridge's signal chain (effort limits, continuous current);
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
        off = model.layout_tuple
        self._off = off
        self._buf = np.empty(off[-1])        # the last successful evaluation
        self._scratch = np.empty(off[-1])
        self._have_state = False
        self._zero = [0.0] * n
        self._gq = self._zero                 # joint-space gravity J_A^T gs at the last evaluated point
        self.vlim = [float(x) for x in spec.velocity_limit]
        self.force = [min(float(lim), float(pk)) for lim, pk in zip(chain.effort_limit, chain.peak_effort)]
        self.effort_limit = [float(x) for x in chain.effort_limit]
        self.damping = None if spec.brake_damping is None else [float(x) for x in spec.brake_damping]
        self.rest = [float(x) for x in spec.rest_velocity]
        if joint_limits is None:
            self.lo = self.hi = None
        else:
            m = [float(x) for x in spec.position_margin]
            self.lo = [float(a) + b for a, b in zip(joint_limits[0], m)]
            self.hi = [float(a) - b for a, b in zip(joint_limits[1], m)]
            self.limits = ([float(a) for a in joint_limits[0]], [float(a) for a in joint_limits[1]])
            if any(a >= b for a, b in zip(self.lo, self.hi)):
                raise ValueError("protection.position_margin: leaves no room between the joint limits")
        self.guard = spec.singularity_guard
        self.t_react = REACTION_SAMPLES * self.dt
        self._prev = None                    # (k, q) of the previous sample
        # compile / load the kernel now, not at the first sample (on a copy: no warm start kept)
        self._kernel(model.home(), np.zeros(n), self._aux.copy(), self._scratch)
        # figures for diagnostics, since the start
        self.cost_us = RollingStats(4096)
        self._min_margin = math.inf
        self._max_speed_ratio = 0.0
        self._max_stop_distance = 0.0
        self.checks = 0
        self.last_stop = None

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
        n = self.n
        why = ""
        for i in range(n):
            r = abs(v[i]) / self.vlim[i]
            if r > self._max_speed_ratio:
                self._max_speed_ratio = r
            if r > 1.0 and not why:
                why = (f"joint {self.names[i]} velocity {_fmt(v[i])} {self.units[i]}/s beyond its limit "
                       f"{self.vlim[i]:g}")
        vd = self._difference_velocity(k, q, v)
        stop, dist, speed = self._predict(q, vd)
        if stop is None:                     # gravity pushes harder along the motion than the brake
            stop = list(q)
            if not why:
                why = (f"{self.robot}: the brake cannot stop the motion at {_fmt(speed)} {self._unit}/s "
                       "against gravity here")
        self.last_stop = stop
        if dist > self._max_stop_distance:
            self._max_stop_distance = dist
        if self.lo is not None and not why:
            why = self._position(q, stop, dist, speed)
        # the model at the predicted stop (the measured point when at rest)
        qs = np.array(stop, dtype=float)
        code = self._kernel(qs, np.zeros(n), self._aux, self._scratch)
        if code == 0:
            self._buf, self._scratch = self._scratch, self._buf
            self._have_state = True
            off = self._off
            gs = self._buf[off[GS]:off[GS + 1]]
            self._gq = (self._buf[off[JA]:off[JA + 1]].reshape(n, n).T @ gs).tolist() if gs.any() else self._zero
            if self.margin_names:
                marg = self._buf[self._off[MARG]:self._off[MARG + 1]]
                j = int(np.argmin(marg))
                m = float(marg[j])
                if m < self._min_margin:
                    self._min_margin = m
                if self.guard is not None and m < self.guard and not why:
                    where = "" if stop == list(q) else f" at the predicted stop (at {_fmt(speed)} {self._unit}/s)"
                    why = (f"{self.robot} singularity measure {self.margin_names[j]} {_fmt(m)} below its guard "
                           f"{self.guard:g}{where}")
        elif not why:
            self._min_margin = 0.0
            where = "measured configuration" if stop == list(q) else "predicted stop"
            why = (f"{self.robot} {where} q = [{', '.join(_fmt(x) for x in stop)}]: "
                   f"{self._reason_for(code)}")
        return why

    def _difference_velocity(self, k, q, v):
        prev = self._prev
        self._prev = (k, list(q))
        if prev is None or not 0 < k - prev[0] <= 5:
            return list(v)
        h = (k - prev[0]) * self.dt
        return [(a - b) / h for a, b in zip(q, prev[1])]

    def _predict(self, q, vd):
        """(predicted stop, braking distance along the motion, speed)."""
        s2 = sum(x * x for x in vd)
        if s2 == 0.0 or not self._have_state:
            return list(q), 0.0, 0.0
        s = math.sqrt(s2)
        off = self._off
        n = self.n
        buf = self._buf
        JA_ = buf[off[JA]:off[JA + 1]].reshape(n, n)
        Ms = buf[off[MS]:off[MS + 1]].reshape(n, n)
        va = np.array(vd)
        chid = JA_ @ va
        T0 = 0.5 * float(chid @ Ms @ chid)
        F = self.force
        p_in = sum(f * abs(x) for f, x in zip(F, vd))
        u = (va / s).tolist()
        # along u: the brake's efforts, and gravity's term u . g_q (negative: it pulls along the motion)
        f_u = sum(f * abs(x) for f, x in zip(F, u)) + sum(g * x for g, x in zip(self._gq, u))
        if T0 <= 0.0:
            return list(q), 0.0, s
        m_u = 2.0 * T0 / s2
        s_r = s * math.sqrt((T0 + p_in * self.t_react) / T0)
        if self.damping is None:
            dist = s_r * self.spec.brake_time
        elif f_u <= 0.0:
            dist = math.inf
        else:
            d_u = sum(d * x * x for d, x in zip(self.damping, u))
            vs = f_u / d_u
            if s_r <= vs:
                dist = m_u * s_r / d_u
            else:
                dist = m_u * (s_r * s_r - vs * vs) / (2.0 * f_u) + m_u * vs / d_u
        if not math.isfinite(dist):
            return None, math.inf, s
        h = self.t_react + dist / s
        return [x + y * h for x, y in zip(q, vd)], dist + s * self.t_react, s

    def _position(self, q, stop, dist, speed) -> str:
        for i in range(self.n):
            x = q[i]
            lo, hi = self.limits[0][i], self.limits[1][i]
            if x < lo or x > hi:
                return (f"joint {self.names[i]} at {_fmt(x)} {self.units[i]} beyond its limit "
                        f"{lo if x < lo else hi:g}")
            xs = stop[i]
            if xs < self.lo[i] or xs > self.hi[i]:
                lim = lo if xs < self.lo[i] else hi
                if dist == 0.0:
                    return (f"joint {self.names[i]} at {_fmt(x)} {self.units[i]}, inside the margin "
                            f"{self.spec.position_margin[i]:g} of its limit {lim:g}")
                return (f"joint {self.names[i]} would stop at {_fmt(xs)} {self.units[i]} (at {_fmt(speed)} "
                        f"{self._unit}/s, braking distance {_fmt(dist)} {self._unit}), inside the margin "
                        f"{self.spec.position_margin[i]:g} of its limit {lim:g}")
        return ""

    # ------------------------------------------------------------------- brake
    def brake_effort(self, v) -> list:
        """The damping brake for velocity ``v``: -D v plus the model's gravity (at the last
        evaluated point: the predicted stop, which is the measured q at rest), saturated at
        the effort limit."""
        out = []
        for d, x, g, lim in zip(self.damping, v, self._gq, self.effort_limit):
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
