"""Stand-ins for the bridge's tests and benchmarks.

* :class:`DecoupledAxesPlant` - n independent axes whose motion under a constant effort
  is known in closed form, so the bridge's and the emulator's arithmetic can be
  checked exactly, on any number of axes (:func:`six_axis_device`: the 6-axis frame
  layout, two command and three feedback frames, without the Hexapod's model);
* :class:`FakeClock`, :func:`drain`, :func:`command_sets` - a clock under the test's
  control and helpers that read what went over the bus;
* :func:`run_lockstep` - a lockstep core with the command computed in its sample callback.
* :func:`flood_frames`, :func:`bridge_could_send` - frames nobody but a second
  commander or a broken node sends (the bridge's identifiers with content the bridge
  never sends, unknown identifiers, malformed frames), and the test that tells them
  from the bridge's own on a sniffer.

The production device always takes the robot's model from
``robot_models.description.load_description``.
"""
from __future__ import annotations

import functools
import math
import threading
import random

import can
import numpy as np

from robot_models.simulation.signal_chain import ActuatorSpec, DaqSpec, SignalChain
from robot_models.simulation import PlantError

from . import protocol as P


def hexapod_like_chain(n: int = 6) -> SignalChain:
    """n prismatic axes with lead screws, roughly Hexapod-sized (not the real data).

    5 mm lead (transmission 2 pi / 0.005 rad/m), 2048-line encoders (x4), 0.05 N*m/A
    motors, 1 A/V amplifiers (10 A peak, 5 A continuous), 250 N software limit."""
    specs = [ActuatorSpec(joint=f"q{i + 1}", kind="prismatic", encoder_counts_per_rev=8192,
                          encoder_sign=1 if i % 2 == 0 else -1, transmission=2 * math.pi / 0.005,
                          torque_constant=0.05, amplifier_gain=1.0, peak_current=10.0,
                          continuous_current=5.0, effort_limit=250.0) for i in range(n)]
    return SignalChain(specs, DaqSpec())


class DecoupledAxesPlant:
    """n independent axes ``m q'' + b q' = effort``, advanced exactly under constant effort.

    Same interface as :class:`robot_models.simulation.Plant` (``q``, ``qd``,
    ``step(effort, dt)``); ``limits`` (lower, upper) make ``step`` raise
    :class:`PlantError` when an axis leaves them (a mechanism hitting its stops).
    """

    def __init__(self, mass, damping, q0, limits=None):
        self.mass = np.asarray(mass, dtype=float)
        self.damping = np.asarray(damping, dtype=float)
        if np.any(self.mass <= 0) or np.any(self.damping <= 0):
            raise ValueError("mass and damping must be > 0")
        self.q = np.array(q0, dtype=float)
        self.qd = np.zeros_like(self.q)
        self.limits = limits

    def step(self, effort, dt: float) -> None:
        f = np.asarray(effort, dtype=float)
        a = self.damping / self.mass
        e = np.exp(-a * dt)
        v_inf = f / self.damping
        q = self.q + v_inf * dt + (self.qd - v_inf) * (1.0 - e) / a
        qd = v_inf + (self.qd - v_inf) * e
        if self.limits is not None and (np.any(q < self.limits[0]) or np.any(q > self.limits[1])):
            raise PlantError(f"stand-in plant left its limits at q = {q.tolist()}")
        self.q, self.qd = q, qd


class FakeClock:
    """Monotonic nanoseconds under the test's control (for BridgeCore.cycle)."""

    def __init__(self, t0: int = 10_000_000_000):
        self.ns = t0

    def __call__(self) -> int:
        return self.ns

    def advance(self, seconds: float) -> int:
        self.ns += int(round(seconds * 1e9))
        return self.ns


def drain(transport, timeout=0.0):
    """All frames a sniffer transport has received so far."""
    out = []
    while True:
        m = transport.recv(timeout)
        if m is None:
            return out
        out.append(m)
        timeout = 0.0


def command_sets(frames, n, fd=False):
    """Decode the command sets (DAC codes per axis) in a list of frames, in order."""
    layout = P.AxisLayout(n, fd)
    sets, pending = [], {}
    for m in frames:
        g = layout.command_index.get(m.arbitration_id)
        if g is None:
            continue
        seq, codes = layout.decode_command(g, m.data)
        pending[g] = codes
        if len(pending) == len(layout.commands):
            full = [0] * n
            for gi, vals in pending.items():
                for a, c in zip(layout.commands[gi].axes, vals):
                    full[a] = c
            sets.append((seq, full))
            pending = {}
    return sets


def six_axis_device(transport, **kwargs):
    """An emulated DAQ driving the 6-axis stand-in: (device, chain, home)."""
    from .device import EmulatedDevice

    chain = hexapod_like_chain(6)
    home = np.full(6, 0.18)
    plant = DecoupledAxesPlant(mass=np.full(6, 2.0), damping=np.full(6, 40.0), q0=home)
    return EmulatedDevice(chain, plant, home, transport, **kwargs), chain, home




def run_lockstep(core_factory, steps, effort_of, timeout=120.0, **kw):
    """Run a lockstep core (``core_factory(**kw)`` -> (core, device, sniffer), e.g. the
    tests' ``make_pair``) for ``steps`` samples; ``effort_of(k, sample)`` is the command
    of each sample, submitted from the sample callback.  Returns (core, device, sniffer,
    samples) with the loop stopped."""
    samples = []
    done = threading.Event()
    holder = {}

    def on_sample(s):
        samples.append(s)
        if len(samples) >= steps:
            done.set()
            return
        holder["core"].submit(s.stamp_ns, effort_of(s.k, s))

    core, dev, sniffer = core_factory(lockstep=True, auto_enable=True, on_sample=on_sample, start=False, **kw)
    holder["core"] = core
    core.start()
    if not done.wait(timeout):
        raise AssertionError(f"only {len(samples)} samples")
    core.stop()
    return core, dev, sniffer, samples


def flood_frames(count: int, seed: int = 0, fd: bool = False) -> list:
    """``count`` frames that no well-behaved node sends, in a fixed pseudo-random mix:

    * the bridge's identifiers with content :func:`bridge_could_send` rejects: ESTOP
      from source 255, CONTROL for 0 axes at 0 us, HEARTBEAT in state 255, command
      frames with DAC words of -32768 (the bridge sends 14-bit codes);
    * unknown identifiers, standard and extended, 0-8 random bytes;
    * malformed frames: known identifiers (the bridge's and the DAQ's) with a wrong
      length, as remote frames, with the wrong FD flag (``fd``: the sender's bus
      carries FD frames), and error frames.

    None is a well-formed DAQ frame (which the bridge would take as the DAQ's)."""
    rng = random.Random(seed)
    known = sorted(P.BY_ID)
    bridge_cmd = [c for c in P.CODECS.values() if c.sender == P.BRIDGE and any(x.startswith("dac_") for x in c.signals)
                  and (fd or not c.is_fd)]
    unknown_ids = [i for i in range(0x800) if i not in P.BY_ID]

    def std(frame_id, data, **kw):
        return can.Message(arbitration_id=frame_id, data=data, is_extended_id=False, **kw)

    def impossible():
        which = rng.randrange(4)
        if which == 0:
            return std(P.ESTOP.frame_id, bytes([255]))
        if which == 1:
            return std(P.CONTROL.frame_id, P.CONTROL.encode([0, 0, 0, 0, 0]))
        if which == 2:
            return std(P.HEARTBEAT.frame_id, P.HEARTBEAT.encode([255, rng.randrange(256)]))
        c = rng.choice(bridge_cmd)
        values = [-32768 if name.startswith("dac_") else rng.randrange(256) for name in c.signals]
        return P.make_message(c, c.encode(values))

    def unknown():
        data = bytes(rng.randrange(256) for _ in range(rng.randrange(9)))
        if rng.random() < 0.5:
            return std(rng.choice(unknown_ids), data)
        return can.Message(arbitration_id=rng.randrange(1 << 29), data=data, is_extended_id=True)

    def malformed():
        frame_id = rng.choice(known)
        codec = P.BY_ID[frame_id]
        which = rng.randrange(8)
        if which == 0:
            return can.Message(arbitration_id=frame_id, is_error_frame=True)
        if which == 1:
            return std(frame_id, b"", is_remote_frame=True, dlc=codec.length if codec.length <= 8 else 0)
        if which == 2 and fd and not codec.is_fd:
            return std(frame_id, bytes(12), is_fd=True)
        length = codec.length
        while length == codec.length:
            length = rng.randrange(9)
        return std(frame_id, bytes(rng.randrange(256) for _ in range(length)))

    kinds = (impossible, unknown, malformed)
    return [kinds[i % 3]() for i in range(count)]


def bridge_could_send(msg, n: int, fd: bool = False, dac_bits: int = 14) -> bool:
    """Could the bridge of an ``n``-axis robot have sent ``msg``?  (Its frames, well
    formed, with content it sends: none of :func:`flood_frames` passes.)"""
    if msg.is_extended_id or msg.is_remote_frame or msg.is_error_frame:
        return False
    codec = P.BY_ID.get(msg.arbitration_id)
    if codec is None or codec.sender != P.BRIDGE or not codec.accepts(msg):
        return False
    if codec is P.SYNC:
        return True
    v = codec.decode_dict(msg.data)
    if codec is P.ESTOP:
        return v["source"] in P.ESTOP_SOURCES.values()
    if codec is P.CONTROL:
        return v["axes"] == n and 100 <= v["period_us"] <= 60000
    if codec is P.HEARTBEAT:
        return v["state"] in P.BRIDGE_STATE_NAMES
    layout = _layout(n, fd)
    group = layout.command_index.get(codec.frame_id)
    if group is None:
        return False
    lim = 1 << (dac_bits - 1)
    return all(-lim <= c < lim for c in layout.decode_command(group, msg.data)[1])


@functools.lru_cache(maxsize=None)
def _layout(n: int, fd: bool) -> P.AxisLayout:
    return P.AxisLayout(n, fd)
