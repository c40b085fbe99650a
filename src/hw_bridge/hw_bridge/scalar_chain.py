"""The per-sample arithmetic of :mod:`robot_models.simulation.signal_chain` on Python numbers.

Why (docs/PROTOCOL.md, "Performance of the realtime mode"): the bridge and the emulated DAQ handle a handful of axes
per sample, right after a 1 ms sleep, when every call into numpy or a compiled
kernel costs 10-30 us of CPU (a few us in a tight loop): the dispatch code and the
data are out of the caches.  The same few operations on Python floats and lists cost
5-9 us.  So the bridge's hot path uses these transcriptions of the kernels, and the
kernels stay the one definition:

* each function here is the kernel of the same name in ``robot_models.simulation.signal_chain``,
  line for line, with the same IEEE operations in the same order (``round`` is
  ``np.rint``'s round-half-even; integer ``%`` and ``//`` are Python's floor
  semantics in both);
* ``test_scalar_chain.py`` checks them against the kernels bit for bit on random
  inputs, and the lockstep tests check the whole CAN chain against
  ``robot_models.simulation.engine`` with zero tolerance.
"""
from __future__ import annotations

import math

from robot_models.simulation.signal_chain import (AMP_GAIN, COUNTS_PER_UNIT, CURRENT_LIMITED, DAC_SATURATED,
                                                  EFFORT_PER_AMP, EFFORT_PER_VOLT, EFFORT_SATURATED, LIMIT,
                                                  PEAK_CURRENT, SignalChain)


class ScalarChain:
    """A :class:`~robot_models.simulation.signal_chain.SignalChain`'s constants as Python lists."""

    def __init__(self, chain: SignalChain):
        cp = chain.cp
        self.n = chain.n
        self.limit = [float(x) for x in cp[:, LIMIT]]
        self.effort_per_volt = [float(x) for x in cp[:, EFFORT_PER_VOLT]]
        self.counts_per_unit = [float(x) for x in cp[:, COUNTS_PER_UNIT]]
        self.amp_gain = [float(x) for x in cp[:, AMP_GAIN]]
        self.peak_current = [float(x) for x in cp[:, PEAK_CURRENT]]
        self.effort_per_amp = [float(x) for x in cp[:, EFFORT_PER_AMP]]
        self.vpc = float(chain.vpc)
        self.dmin = int(chain.dmin)
        self.dmax = int(chain.dmax)
        self.mod = int(chain.mod)
        self.axes = range(self.n)

    def command(self, tau) -> tuple[list[int], int]:
        """``command_kernel``: efforts -> (DAC codes, OR of the EFFORT_SATURATED /
        DAC_SATURATED flags of all axes)."""
        vpc, dmin, dmax = self.vpc, self.dmin, self.dmax
        codes = [0] * self.n
        anyf = 0
        for i in self.axes:
            e = tau[i]
            lim = self.limit[i]
            if e > lim:
                e = lim
                anyf |= EFFORT_SATURATED
            elif e < -lim:
                e = -lim
                anyf |= EFFORT_SATURATED
            c = round(e / self.effort_per_volt[i] / vpc)
            if c > dmax:
                c = dmax
                anyf |= DAC_SATURATED
            elif c < dmin:
                c = dmin
                anyf |= DAC_SATURATED
            codes[i] = c
        return codes, anyf

    def apply(self, codes) -> tuple[list[float], list[bool]]:
        """``apply_kernel``: DAC codes -> (joint efforts, CURRENT_LIMITED per axis)."""
        vpc, dmin, dmax = self.vpc, self.dmin, self.dmax
        effort = [0.0] * self.n
        limited = [False] * self.n
        for i in self.axes:
            c = min(max(int(codes[i]), dmin), dmax)
            cur = self.amp_gain[i] * (c * vpc)
            pk = self.peak_current[i]
            if cur > pk:
                cur = pk
                limited[i] = True
            elif cur < -pk:
                cur = -pk
                limited[i] = True
            effort[i] = self.effort_per_amp[i] * cur
        return effort, limited

    def counts(self, q, home) -> list[int]:
        """``counts_kernel``: joint positions -> counter values in [0, mod)."""
        mod = self.mod
        return [math.floor((q[i] - home[i]) * self.counts_per_unit[i]) % mod for i in self.axes]


class ScalarDecoder:
    """``decode_kernel`` with its state (``EncoderDecoder``)."""

    def __init__(self, chain: ScalarChain, home):
        self.chain = chain
        self.home = [float(x) for x in home]
        self.reset()

    def reset(self) -> None:
        self._first = True
        self._prev = [0] * self.chain.n
        self._accum = [0] * self.chain.n

    def update(self, counts) -> list[float]:
        mod = self.chain.mod
        half = mod >> 1
        cpu = self.chain.counts_per_unit
        prev, accum, home = self._prev, self._accum, self.home
        q = [0.0] * self.chain.n
        first = self._first
        for i in self.chain.axes:
            c = counts[i]
            if first:
                accum[i] = ((c + half) % mod) - half
            else:
                accum[i] += ((c - prev[i] + half) % mod) - half
            prev[i] = c
            q[i] = home[i] + accum[i] / cpu[i]
        self._first = False
        return q


class ScalarVelocity:
    """``velocity_kernel`` with its state (``VelocityEstimator``): backward difference
    and first-order low-pass; the first update after a reset returns zeros."""

    def __init__(self, n: int, dt: float, alpha: float):
        self.n = n
        self.dt = float(dt)
        self.alpha = float(alpha)
        self.axes = range(n)
        self.reset()

    def reset(self) -> None:
        self._first = True
        self._q = [0.0] * self.n
        self._v = [0.0] * self.n

    def update(self, q) -> list[float]:
        v, qp = self._v, self._q
        if self._first:
            qp[:] = q
            self._first = False
            return list(v)
        alpha, dt = self.alpha, self.dt
        for i in self.axes:
            raw = (q[i] - qp[i]) / dt
            qp[i] = q[i]
            v[i] = alpha * v[i] + (1.0 - alpha) * raw
        return list(v)


__all__ = ["ScalarChain", "ScalarDecoder", "ScalarVelocity", "CURRENT_LIMITED"]
