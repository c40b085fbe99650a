"""The lab's signal chain between a controller's effort and the robot.

Command path (the bridge computes the DAC code, the DAQ/amplifier/motor do the rest)::

    effort [N*m | N] --effort_limit--> motor torque = effort / transmission
      --> current = torque / Kt --> volts = current / amplifier_gain
      --> DAC code = round(volts / LSB), saturated to the DAC range   (bridge side)
    DAC code --> volts (+-dac_volts) --> current = gain * volts, limited to +-peak_current
      --> motor torque = Kt * current --> joint effort = transmission * torque    (device side)

Feedback path::

    joint position q --> motor angle = transmission * q --> encoder counts
      (counts_per_rev per motor revolution, sign, modulo 2^encoder_bits)        (device side)
    counts --> unwrapped count delta --> q = home + delta / scale              (bridge side)
    q --> velocity by backward difference + first-order low-pass              (bridge side)

``transmission`` is motor rad per joint unit: the gear ratio for a revolute joint,
2*pi/lead (rad per m) for a lead screw.  Power is conserved, so joint effort =
transmission * motor torque.  Nothing here is ROS: the in-process simulator, the
emulated DAQ of ``hw_bridge`` and the bridge itself all use these classes, so the
simulated chain and the CAN chain are the same arithmetic.
"""
from __future__ import annotations

import math
from dataclasses import dataclass, fields

import numpy as np

from .._jit import njit
from ..base import ConfigError


@dataclass(frozen=True)
class ActuatorSpec:
    """One axis: encoder, transmission, motor and amplifier (SI units)."""

    joint: str
    kind: str = "revolute"              # 'revolute' or 'prismatic'
    encoder_counts_per_rev: int = 8192  # after quadrature x4, per motor revolution
    encoder_sign: int = 1
    transmission: float = 1.0           # motor rad per joint rad (or per joint m)
    torque_constant: float = 0.1        # N*m/A
    amplifier_gain: float = 1.5         # A/V
    peak_current: float = 15.0          # A
    continuous_current: float = 7.5     # A
    effort_limit: float = 1.0           # N*m or N (software limit, bridge)

    @classmethod
    def from_dict(cls, d: dict, where: str) -> "ActuatorSpec":
        names = {f.name for f in fields(cls)}
        unknown = set(d) - names
        if unknown:
            raise ConfigError(f"{where}: unknown keys {sorted(unknown)}")
        if "joint" not in d:
            raise ConfigError(f"{where}.joint: missing")
        spec = cls(**d)
        spec.validate(where)
        return spec

    def validate(self, where: str = "actuator") -> None:
        if self.kind not in ("revolute", "prismatic"):
            raise ConfigError(f"{where}.kind: must be 'revolute' or 'prismatic', got {self.kind!r}")
        if int(self.encoder_counts_per_rev) <= 0:
            raise ConfigError(f"{where}.encoder_counts_per_rev: must be > 0")
        if self.encoder_sign not in (-1, 1):
            raise ConfigError(f"{where}.encoder_sign: must be +1 or -1")
        for name in ("transmission", "torque_constant", "amplifier_gain", "peak_current",
                     "continuous_current", "effort_limit"):
            v = getattr(self, name)
            if not isinstance(v, (int, float)) or not math.isfinite(v) or v <= 0:
                raise ConfigError(f"{where}.{name}: must be a finite number > 0, got {v!r}")
        if self.continuous_current > self.peak_current:
            raise ConfigError(f"{where}.continuous_current: exceeds peak_current")

    @property
    def counts_per_unit(self) -> float:
        """Encoder counts per joint rad (revolute) or per joint m (prismatic)."""
        return self.encoder_counts_per_rev * self.transmission / (2.0 * math.pi)

    @property
    def effort_per_volt(self) -> float:
        """Joint effort produced per amplifier input volt (unsaturated)."""
        return self.transmission * self.torque_constant * self.amplifier_gain

    @property
    def peak_effort(self) -> float:
        """Joint effort at the amplifier's peak current."""
        return self.transmission * self.torque_constant * self.peak_current


@dataclass(frozen=True)
class DaqSpec:
    dac_bits: int = 14
    dac_volts: float = 10.0
    encoder_bits: int = 24

    @classmethod
    def from_dict(cls, d: dict | None) -> "DaqSpec":
        d = dict(d or {})
        names = {f.name for f in fields(cls)}
        unknown = set(d) - names
        if unknown:
            raise ConfigError(f"daq: unknown keys {sorted(unknown)}")
        spec = cls(**d)
        if not (2 <= int(spec.dac_bits) <= 16):
            raise ConfigError(f"daq.dac_bits: must be in [2, 16], got {spec.dac_bits!r}")
        if not (8 <= int(spec.encoder_bits) <= 32):
            raise ConfigError(f"daq.encoder_bits: must be in [8, 32], got {spec.encoder_bits!r}")
        if not (math.isfinite(spec.dac_volts) and spec.dac_volts > 0):
            raise ConfigError("daq.dac_volts: must be > 0")
        return spec

    @property
    def dac_min(self) -> int:
        return -(1 << (self.dac_bits - 1))

    @property
    def dac_max(self) -> int:
        return (1 << (self.dac_bits - 1)) - 1

    @property
    def volts_per_code(self) -> float:
        return self.dac_volts / (1 << (self.dac_bits - 1))

    @property
    def encoder_modulus(self) -> int:
        return 1 << self.encoder_bits


# per-axis columns of the packed chain parameters (SignalChain.cp)
LIMIT, EFFORT_PER_VOLT, COUNTS_PER_UNIT, AMP_GAIN, PEAK_CURRENT, EFFORT_PER_AMP = range(6)
EFFORT_SATURATED, DAC_SATURATED, CURRENT_LIMITED = 1, 2, 4


@njit(cache=True)
def command_kernel(tau, cp, vpc, dmin, dmax, codes, flags):
    """Bridge side: effort -> limited effort -> DAC code.  flags[i] gets the bits
    EFFORT_SATURATED / DAC_SATURATED; returns the OR of all flags."""
    anyf = 0
    for i in range(tau.shape[0]):
        f = 0
        e = tau[i]
        lim = cp[i, LIMIT]
        if e > lim:
            e = lim
            f |= EFFORT_SATURATED
        elif e < -lim:
            e = -lim
            f |= EFFORT_SATURATED
        c = np.rint(e / cp[i, EFFORT_PER_VOLT] / vpc)
        if c > dmax:
            c = dmax
            f |= DAC_SATURATED
        elif c < dmin:
            c = dmin
            f |= DAC_SATURATED
        codes[i] = np.int64(c)
        flags[i] = f
        anyf |= f
    return anyf


@njit(cache=True)
def apply_kernel(codes, cp, vpc, dmin, dmax, effort, flags):
    """Device side: DAC code -> volts -> amplifier current (limited) -> joint effort."""
    anyf = 0
    for i in range(codes.shape[0]):
        c = min(max(codes[i], dmin), dmax)
        cur = cp[i, AMP_GAIN] * (c * vpc)
        f = 0
        pk = cp[i, PEAK_CURRENT]
        if cur > pk:
            cur = pk
            f = CURRENT_LIMITED
        elif cur < -pk:
            cur = -pk
            f = CURRENT_LIMITED
        effort[i] = cp[i, EFFORT_PER_AMP] * cur
        flags[i] = f
        anyf |= f
    return anyf


@njit(cache=True)
def counts_kernel(q, home, cp, mod, counts):
    """Device side: joint position -> encoder counter value in [0, mod)."""
    for i in range(q.shape[0]):
        c = np.int64(math.floor((q[i] - home[i]) * cp[i, COUNTS_PER_UNIT]))
        counts[i] = c % mod


@njit(cache=True)
def decode_kernel(counts, prev, accum, home, cp, mod, first, q):
    """Bridge side: wrapped counter readings -> continuous joint position.

    ``prev`` and ``accum`` are the decoder state, updated in place."""
    half = mod >> 1
    for i in range(counts.shape[0]):
        c = counts[i]
        if first:
            accum[i] = ((c + half) % mod) - half
        else:
            accum[i] += ((c - prev[i] + half) % mod) - half
        prev[i] = c
        q[i] = home[i] + accum[i] / cp[i, COUNTS_PER_UNIT]


@njit(cache=True)
def velocity_kernel(q, q_prev, v, alpha, dt):
    """Backward difference + first-order low-pass, in place on q_prev and v."""
    for i in range(q.shape[0]):
        raw = (q[i] - q_prev[i]) / dt
        q_prev[i] = q[i]
        v[i] = alpha * v[i] + (1.0 - alpha) * raw


class SignalChain:
    """Conversions for all axes of one robot (arrays of length n).

    The arithmetic lives in the compiled kernels above, which the compiled
    simulation engine calls too; ``cp`` holds the packed per-axis constants.
    """

    def __init__(self, actuators: list[ActuatorSpec], daq: DaqSpec):
        if not actuators:
            raise ConfigError("actuators: at least one axis required")
        self.actuators = list(actuators)
        self.daq = daq
        self.n = len(actuators)
        cp = np.zeros((self.n, 6))
        for i, a in enumerate(actuators):
            cp[i, LIMIT] = a.effort_limit
            cp[i, EFFORT_PER_VOLT] = a.effort_per_volt
            cp[i, COUNTS_PER_UNIT] = a.counts_per_unit * a.encoder_sign
            cp[i, AMP_GAIN] = a.amplifier_gain
            cp[i, PEAK_CURRENT] = a.peak_current
            cp[i, EFFORT_PER_AMP] = a.transmission * a.torque_constant
        self.cp = cp
        self.effort_limit = cp[:, LIMIT].copy()
        self.counts_per_unit = cp[:, COUNTS_PER_UNIT].copy()
        self.peak_effort = np.array([a.peak_effort for a in actuators])
        self.vpc = daq.volts_per_code
        self.dmin = daq.dac_min
        self.dmax = daq.dac_max
        self.mod = daq.encoder_modulus

    # ------------------------------------------------------------- command path
    def command_effort(self, effort) -> tuple[np.ndarray, np.ndarray]:
        """Bridge side: (DAC codes int64, per-axis flags EFFORT_SATURATED|DAC_SATURATED)."""
        codes = np.zeros(self.n, dtype=np.int64)
        flags = np.zeros(self.n, dtype=np.int64)
        command_kernel(np.asarray(effort, dtype=float), self.cp, self.vpc, self.dmin, self.dmax,
                       codes, flags)
        return codes, flags

    def dac_to_effort(self, codes) -> tuple[np.ndarray, np.ndarray]:
        """Device side: (joint effort, per-axis CURRENT_LIMITED flags) for DAC codes."""
        effort = np.zeros(self.n)
        flags = np.zeros(self.n, dtype=np.int64)
        apply_kernel(np.asarray(codes, dtype=np.int64), self.cp, self.vpc, self.dmin, self.dmax,
                     effort, flags)
        return effort, flags

    def effort_resolution(self) -> np.ndarray:
        """Joint effort of one DAC code (the command quantum)."""
        return self.cp[:, EFFORT_PER_VOLT] * self.vpc

    # ------------------------------------------------------------ feedback path
    def joint_to_counts(self, q, home) -> np.ndarray:
        """Encoder counter values (0 .. 2^bits - 1); the counters read 0 at ``home``."""
        counts = np.zeros(self.n, dtype=np.int64)
        counts_kernel(np.asarray(q, dtype=float), np.asarray(home, dtype=float), self.cp, self.mod,
                      counts)
        return counts

    def counts_delta(self, counts, previous) -> np.ndarray:
        """Signed count change between two readings, across the modulo-2^bits wrap."""
        half = self.mod >> 1
        return np.mod(np.asarray(counts, dtype=np.int64) - previous + half, self.mod) - half


class EncoderDecoder:
    """Turns wrapped counter readings into continuous joint positions (bridge side)."""

    def __init__(self, chain: SignalChain, home):
        self.chain = chain
        self.home = np.asarray(home, dtype=float).copy()
        self.reset()

    def reset(self):
        self._first = True
        self._prev = np.zeros(self.chain.n, dtype=np.int64)
        self._accum = np.zeros(self.chain.n, dtype=np.int64)

    def update(self, counts) -> np.ndarray:
        q = np.zeros(self.chain.n)
        decode_kernel(np.asarray(counts, dtype=np.int64), self._prev, self._accum, self.home,
                      self.chain.cp, self.chain.mod, self._first, q)
        self._first = False
        return q

    @property
    def count_resolution(self) -> np.ndarray:
        return 1.0 / np.abs(self.chain.counts_per_unit)


class VelocityEstimator:
    """Backward difference followed by a first-order low-pass (cut-off ``cutoff_hz``).

    ``cutoff_hz`` <= 0 disables the filter (plain backward difference).  The first
    update after a reset returns zero velocity.
    """

    def __init__(self, n: int, dt: float, cutoff_hz: float):
        if not (dt > 0 and math.isfinite(dt)):
            raise ConfigError(f"velocity estimator: dt must be > 0, got {dt!r}")
        self.dt = float(dt)
        self.alpha = filter_alpha(cutoff_hz, dt)
        self.n = n
        self.reset()

    def reset(self):
        self._first = True
        self._q = np.zeros(self.n)
        self._v = np.zeros(self.n)

    def update(self, q) -> np.ndarray:
        q = np.asarray(q, dtype=float)
        if self._first:
            self._q[:] = q
            self._first = False
            return self._v.copy()
        velocity_kernel(q, self._q, self._v, self.alpha, self.dt)
        return self._v.copy()


def filter_alpha(cutoff_hz: float, dt: float) -> float:
    """Pole of the discrete first-order low-pass, exp(-2 pi fc dt); 0 = no filtering."""
    return math.exp(-2.0 * math.pi * cutoff_hz * dt) if cutoff_hz > 0 else 0.0
