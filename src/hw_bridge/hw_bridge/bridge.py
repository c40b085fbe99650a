"""The bridge between the control stack and the DAQ, without ROS (docs/PROTOCOL.md).

:class:`BridgeCore` owns the sample clock and the CAN side of the bridge:

* the state machine ``disabled / enabled / timeout / estop / fault`` and what each
  state sends (only ``enabled`` sends non-zero DAC words);
* command checking: wrong length and NaN/Inf are rejected, stamps are checked
  (stale, from the future, duplicates; lockstep: exactly ``t_k``), efforts beyond
  ``effort_limit`` are saturated, efforts pushing a joint further beyond its limit
  are zeroed - each counted;
* the mechanism's protection, whatever the controller commands: every sample the
  ``guard`` (:class:`hw_bridge.protection.MechanismGuard`) checks the measured q,
  q_dot against the velocity, position and singularity limits of the description; a
  violation while enabled is a fault naming the limit, with the damping brake applied
  from fresh measurements until the mechanism is at rest (or zero output at once);
* ``enable`` succeeds only when the bridge will apply commands: no interlock (the
  node's: a second ``effort_command`` publisher), no protection limit violated, and
  the DAQ answered the enable with state ``enabled``;
* the feedback path: encoder counts (minus the calibration offset, across the 2^24
  wrap) -> joint position -> filtered-difference velocity, with the arithmetic of
  :mod:`robot_models.simulation.signal_chain`;
* the loop, on its own thread: ``realtime`` against absolute deadlines, or
  ``lockstep`` paced by the arrival of the command of each sample;
* statistics for diagnostics (loop period and work percentiles, command age,
  every counter).

Per sample ``k`` it sends SYNC(k), waits for the feedback frames of ``k``, decodes
them and hands a :class:`Sample` (stamp ``t_k = stamp0 + k dt``) to ``on_sample``
(the ROS node publishes it).  Commands go out on arrival (:meth:`submit`, from any
thread); before each SYNC the bridge re-sends the held command (or zeros) if no
command set went out during the period, so the DAQ's watchdog sees one command set
per period.  Nothing here raises on bad input from the bus or the network: it is
counted, and bus problems put the bridge in ``fault``.

Whatever arrives on the bus, the bridge's own transmissions stay on its schedule
(docs/PROTOCOL.md, "Echoes, other transmitters, and what a frame can make the bridge
send"): a fault sends one ESTOP and one zero set on the transition and then only
repeats ESTOP with the heartbeat; the loop takes at most :data:`RX_BUDGET` frames per
tick; the handshake with the DAQ runs in the loop thread, never in the caller's.  The
transport drops the bridge's own echoes, so a frame with one of the bridge's own
identifiers that does reach it was sent by someone else: a second commander.
"""
from __future__ import annotations

import logging
import math
import threading
import time
from array import array
from dataclasses import dataclass

import numpy as np

from robot_models.simulation.signal_chain import SignalChain, filter_alpha
from ros_plumbing.rt import name_thread, reduce_timer_slack, set_realtime_priority
from ros_plumbing.stalls import StallTracker
from ros_plumbing.stats import RollingStats

from . import protocol as P
from .protection import REST_SAMPLES
from .protocol import AxisLayout, ProtocolError
from .scalar_chain import ScalarChain, ScalarDecoder, ScalarVelocity
from .transport import Transport, TransportError

LOG = logging.getLogger("hw_bridge.bridge")

DISABLED = P.BRIDGE_STATES["disabled"]
ENABLED = P.BRIDGE_STATES["enabled"]
TIMEOUT = P.BRIDGE_STATES["timeout"]
ESTOP = P.BRIDGE_STATES["estop"]
FAULT = P.BRIDGE_STATES["fault"]
STATE_NAMES = P.BRIDGE_STATE_NAMES

#: samples after an enable before a DAQ state other than ``enabled`` is a fault
ENABLE_GRACE_SAMPLES = 3
#: a gap of more missing samples than this resets the velocity filter
MAX_INTERPOLATED_GAP = 50

REJECT_REASONS = ("length", "nonfinite", "layout", "stamp", "stale", "future", "duplicate", "not_running")


APPLYING_WINDOW = 5    # samples: the loop is "closed" while one of the last 5 commands was applied
#: the protection's verdict must be this many samples old at most for an enable
GUARD_FRESH_SAMPLES = 10
#: braking without feedback for this many samples ends the brake (zero output)
BRAKE_FEEDBACK_GAP = 10
#: frames the loop takes from the bus per tick at most (the handshake: per 10 ms); a
#: 1 Mbit/s bus carries at most ~18 frames per ms, so only a flood beyond any real bus
#: (or a backlog after a stall) reaches it, and the rest waits for the next tick
RX_BUDGET = 64
#: causes of one fault that are logged (the first is the reason); further ones are counted only
MAX_FAULT_CAUSES = 8


class BridgeConfigError(ValueError):
    """An invalid bridge setting; the message names it."""


@dataclass
class BridgeConfig:
    """Everything the core needs; the node fills it from its parameters.

    ``chain`` is the bridge's *calibrated* chain (counts per rev, gains, limits as
    configured); ``home`` the joint position where the counters read
    ``encoder_offset`` (counts).  Times in s.
    """

    chain: SignalChain
    home: np.ndarray
    joint_names: tuple
    dt: float = 1e-3
    lockstep: bool = False
    fd: bool = False
    velocity_filter_hz: float = 0.0
    joint_limits: tuple | None = None
    encoder_offset: np.ndarray | None = None
    command_timeout: float = 0.02
    lockstep_timeout: float = 1.0
    timeout_latch: bool = False
    feedback_loss_limit: int = 10
    ignore_unknown_ids: bool = False
    auto_enable: bool = False
    startup_timeout: float = 1.0
    heartbeat_period: float = 0.1
    feedback_timeout: float | None = None      # realtime: after the deadline; default 0.95 dt
    realtime_priority: int = 0             # SCHED_FIFO priority of the loop thread, 0 = normal
    stats_window: int = 4096
    guard: object | None = None            # hw_bridge.protection.MechanismGuard (None: no protection)
    enable_timeout: float = 0.5            # wait this long for the DAQ to answer an enable

    def validate(self) -> None:
        n = self.chain.n
        if len(self.joint_names) != n:
            raise BridgeConfigError(f"joint_names: {len(self.joint_names)} names for {n} axes")
        self.home = np.asarray(self.home, dtype=float)
        if self.home.shape != (n,) or not np.all(np.isfinite(self.home)):
            raise BridgeConfigError(f"calibration.home: expected {n} finite values")
        off = np.zeros(n, dtype=np.int64) if self.encoder_offset is None else np.asarray(self.encoder_offset)
        if off.shape != (n,) or np.any(off < 0) or np.any(off >= self.chain.mod):
            raise BridgeConfigError(f"calibration.encoder_offset: expected {n} counts in [0, 2^{self.chain.daq.encoder_bits})")
        self.encoder_offset = off.astype(np.int64)
        for name, lo, hi in (("dt", 1e-4, 0.06), ("command_timeout", 1e-4, 60.0),
                             ("lockstep_timeout", 1e-3, 3600.0), ("startup_timeout", 0.0, 60.0),
                             ("enable_timeout", 1e-3, 60.0)):
            v = getattr(self, name)
            if not (isinstance(v, (int, float)) and math.isfinite(v) and lo <= v <= hi):
                raise BridgeConfigError(f"{name}: must be in [{lo}, {hi}], got {v!r}")
        if self.command_timeout < self.dt:
            raise BridgeConfigError(f"command_timeout: {self.command_timeout} s is shorter than one period ({self.dt} s)")
        if not (isinstance(self.feedback_loss_limit, int) and self.feedback_loss_limit >= 1):
            raise BridgeConfigError("feedback_loss_limit: must be an integer >= 1")
        if self.joint_limits is not None:
            lo, hi = (np.asarray(a, dtype=float) for a in self.joint_limits)
            if lo.shape != (n,) or hi.shape != (n,) or np.any(lo >= hi):
                raise BridgeConfigError(f"joint_limits: expected {n} lower < upper pairs")
            self.joint_limits = (lo, hi)
        if self.chain.daq.dac_bits > P.dac_word_bits():
            raise BridgeConfigError(f"daq.dac_bits = {self.chain.daq.dac_bits}: the protocol's DAC words "
                                    f"have {P.dac_word_bits()} bits")
        if self.chain.daq.encoder_bits != P.counter_bits():
            raise BridgeConfigError(f"daq.encoder_bits = {self.chain.daq.encoder_bits}: the protocol "
                                    f"carries {P.counter_bits()}-bit counters")
        try:
            AxisLayout(n, self.fd)
        except ProtocolError as exc:
            raise BridgeConfigError(f"can.fd: {exc}") from None


class Sample:
    """One published sample: ``stamp_ns = t_k``; arrays (n,), SI units.

    ``effort``: what the amplifiers applied over the previous period (the bridge's
    model of them from the DAC words it sent; 0 when the DAQ was not enabled).
    The values are kept as Python lists (``position_list`` ...), which is what the
    bridge computes and publishes; the array properties are made on first use."""

    __slots__ = ("k", "stamp_ns", "device_state", "position_list", "velocity_list", "effort_list",
                 "limited_list", "_arrays")

    def __init__(self, k: int, stamp_ns: int, position, velocity, effort, device_state: int,
                 current_limited=()):
        self.k = k
        self.stamp_ns = stamp_ns
        self.device_state = device_state
        # sequences the caller does not modify afterwards (the bridge passes fresh lists)
        self.position_list = position
        self.velocity_list = velocity
        self.effort_list = effort
        self.limited_list = current_limited
        self._arrays = {}

    def _array(self, name, values, dtype=float) -> np.ndarray:
        a = self._arrays.get(name)
        if a is None:
            a = self._arrays[name] = np.array(values, dtype=dtype)
        return a

    @property
    def position(self) -> np.ndarray:
        return self._array("position", self.position_list)

    @property
    def velocity(self) -> np.ndarray:
        return self._array("velocity", self.velocity_list)

    @property
    def effort(self) -> np.ndarray:
        return self._array("effort", self.effort_list)

    @property
    def current_limited(self) -> np.ndarray:
        return self._array("current_limited", self.limited_list, bool)

    def __repr__(self) -> str:
        return (f"Sample(k={self.k}, stamp_ns={self.stamp_ns}, position={self.position_list}, "
                f"velocity={self.velocity_list}, effort={self.effort_list}, device_state={self.device_state})")


class BridgeCore:
    """The CAN side of the bridge (see the module docstring).

    ``on_sample(sample)`` is called from the loop thread for every sample whose
    feedback arrived.  ``clock_ns`` is monotonic nanoseconds; ``stamp0_ns`` is
    ``t_start`` (the ROS time at start in realtime, 0 in lockstep).
    """

    def __init__(self, config: BridgeConfig, transport: Transport, on_sample=None,
                 clock_ns=time.monotonic_ns, stamp0_ns: int = 0, on_event=None):
        config.validate()
        self.cfg = config
        self.transport = transport
        self.chain = config.chain
        self.n = config.chain.n
        self.layout = AxisLayout(self.n, config.fd)
        self.on_sample = on_sample
        self.on_event = on_event          # on_event(level, text): state changes, for logging
        self._clock = clock_ns
        self.stamp0_ns = int(stamp0_ns)
        self.dt_ns = int(round(config.dt * 1e9))
        self.period_us = int(round(config.dt * 1e6))
        self._timeout_ns = int(round(config.command_timeout * 1e9))
        fb = config.feedback_timeout if config.feedback_timeout is not None else 0.95 * config.dt
        self._fb_timeout_ns = int(round(fb * 1e9))
        self._lock = threading.RLock()
        self._cmd_event = threading.Event()
        self._stop = threading.Event()
        self._thread: threading.Thread | None = None
        self._started = False             # start() was called
        self._running = False             # the handshake is over: commands and enable accepted
        self._shut = False
        # state
        self.state = DISABLED
        self.reason = "not started"
        self._k = -1                      # sample being served (last SYNC sent)
        self._applied_before_k = 0        # commands_applied when sample _k's period began
        self._k_last_published = None
        self._accept_from_k = 0
        self._enable_k = 0
        self._enable_mono = clock_ns()
        self._mono0: int | None = None
        self._held_effort: list | None = None      # the latest fresh command (joint-limit clamped)
        self._held_seq = 0
        self._last_cmd_stamp: int | None = None
        self._last_cmd_mono: int | None = None
        self._prev_prepare_mono: int | None = None   # the previous sample's _prepare time (timeout report)
        # DAC codes as lists, never modified once made: a new set is a new list
        self._zero_codes = [0] * self.n
        self._out_codes = self._zero_codes
        self._applied_codes = self._zero_codes     # output during the coming SYNC
        self._last_set: tuple | None = None        # (codes, seq, frames) of the last set sent
        self._hold_cache: tuple | None = None      # (held effort, beyond, codes, clamped) of a keep-alive
        self._sent_since_tick = False
        self._cmd_for_k = False
        self._first_command_seen = False
        self._published_mono = 0
        self._beyond = [0] * self.n                # +1/-1: beyond the upper/lower joint limit
        self._beyond_any = False
        self._last_q = None
        self._last_hb = -math.inf
        self._hb_counter = 0
        self._consecutive_missing = 0
        self._epoch = 0                            # counts the enables (link_state)
        self._guard = config.guard
        self._violation = ""                       # the guard's verdict on sample _violation_k
        self._violation_k: int | None = None
        self._brake: dict | None = None            # while braking after a protection trip
        self._interlocks: dict[str, str] = {}      # name -> reason: no enable while any is set
        self._inflight: dict[int, tuple[list, list]] = {}   # sample -> (frames, codes applied)
        # feedback and command paths: robot_models.simulation.signal_chain's arithmetic on Python
        # numbers (hw_bridge.scalar_chain: cheaper than numpy calls at a few axes)
        self.sc = ScalarChain(self.chain)
        self.decoder = ScalarDecoder(self.sc, config.home)
        self.velocity = ScalarVelocity(self.n, config.dt, filter_alpha(config.velocity_filter_hz, config.dt))
        self._offset = [int(x) for x in config.encoder_offset]
        self._offset_any = any(self._offset)
        self._limits = None if config.joint_limits is None else \
            ([float(x) for x in config.joint_limits[0]], [float(x) for x in config.joint_limits[1]])
        self._effort_cache = (None, None)          # (codes, modelled effort) of the last sample
        self._sync_frames = [P.SYNC.frame([i]) for i in range(256)]
        self._fb_index = self.layout.feedback_index
        self._fb_decode = self.layout._decode_feedback
        self._fb_len = tuple(f.codec.length for f in self.layout.feedback)
        self._fb_fd = bool(config.fd)
        # DAQ as reported
        self.device_state: int | None = None
        self.device_status: dict = {}
        self.device_seen = threading.Event()
        self.last_device_error = ""
        # other transmitters of the bridge's identifiers (own echoes never get here)
        self.foreign_frames = 0
        self.last_foreign = ""
        self._fault_causes: dict[str, str] = {}     # kind -> reason, of the present fault
        self._fault_calls = 0                       # every _fault, a transition or one more cause
        self._enabling = False                      # enable() sent CONTROL(1) and awaits the answer
        # statistics
        w = config.stats_window
        self.period_stats = RollingStats(w)
        self.work_stats = RollingStats(w)
        self.cpu_stats = RollingStats(w)
        self.late_stats = RollingStats(w)         # realtime: tick start - its absolute deadline
        self.age_stats = RollingStats(w)
        self.stalls = StallTracker()              # realtime: gaps >= 20 ms and their causes
        self.c = {k: 0 for k in (
            "samples", "feedback_missing", "feedback_late", "stale_feedback", "missed_deadlines", "skipped_samples",
            "commands_received", "commands_applied", "commands_rejected", "commands_saturated",
            "commands_ignored_state", "lockstep_ignored", "lockstep_timeouts", "timeouts", "resumes",
            "limit_clamps", "estops", "faults", "malformed_frames", "unknown_frames", "bus_errors",
            "device_errors", "current_limited_samples", "command_sets_sent", "internal_errors",
            "protection_trips", "brake_samples", "interlock_faults", "enables_refused",
            "rx_budget_exhausted")}
        self.rejected = {k: 0 for k in REJECT_REASONS}
        self._t_started = None
        self._auto_enable_pending = False
        self._auto_enable_hold = ""          # why the auto-enable waits ('' = it does not)
        self.scheduling = "not started"

    # ================================================================ public API
    def start(self, run_loop: bool = True) -> None:
        """Start the loop thread (once), which first does the handshake with the DAQ.

        Returns at once: the handshake (CONTROL(enable=0), then up to ``startup_timeout``
        for the DAQ's DEVICE_STATUS) runs in the loop thread, so the caller (the node's
        main thread, which then runs the executor) never waits on the bus.  Until it is
        over the bridge is ``disabled`` ("starting") and refuses commands and enable.
        ``run_loop=False`` (tests): the handshake in the caller's thread and no loop
        thread; drive realtime samples with :meth:`cycle`."""
        with self._lock:
            if self._started or self._shut:
                return
            self._started = True
            self._set_state(DISABLED, "starting")
        if not run_loop:
            self._handshake()
            return
        self._thread = threading.Thread(target=self._guarded, args=(self._main,), name="hw_bridge_loop", daemon=True)
        self._thread.start()

    def _handshake(self) -> None:
        """CONTROL(enable=0) and the DAQ's DEVICE_STATUS in answer (bounded: ``startup_timeout``,
        :data:`RX_BUDGET` frames per 10 ms, and :meth:`stop`)."""
        with self._lock:
            self._send(P.CONTROL.frame([0, int(self.cfg.lockstep), int(self.cfg.fd), self.n, self.period_us]))
        deadline = self._clock() + int(self.cfg.startup_timeout * 1e9)
        while (not self.device_seen.is_set() and self._clock() < deadline and self.state != FAULT
               and not self._stop.is_set()):
            t0 = self._clock()
            if self._drain(timeout=0.01) >= RX_BUDGET:
                self._stop.wait(max(0.0, 0.01 - (self._clock() - t0) / 1e9))
        if self._stop.is_set():
            return
        with self._lock:
            self._running = not self._shut
            if self.state != FAULT:
                if not self.device_seen.is_set():
                    self._fault(f"no DEVICE_STATUS from the DAQ within {self.cfg.startup_timeout} s "
                                f"on {self.transport.name}")
                elif self.state == DISABLED:
                    self.reason = "disabled: call the enable service"
                    # enabled by the loop thread at its first tick, so that the DAQ's
                    # watchdog starts when command sets are already flowing
                    self._auto_enable_pending = bool(self.cfg.auto_enable)
            self._t_started = time.monotonic()
            self._mono0 = self._clock()

    def _main(self) -> None:
        """The loop thread: scheduling, the handshake, then the loop of the mode."""
        self._setup_thread()
        self._handshake()
        if not self._stop.is_set():
            (self._run_lockstep if self.cfg.lockstep else self._run_realtime)()

    def stop(self) -> None:
        """Stop the loop thread (the bus stays open)."""
        self._stop.set()
        self._cmd_event.set()
        t = self._thread
        if t is not None and t is not threading.current_thread():
            t.join(timeout=3.0)
        self._thread = None

    def shutdown(self) -> None:
        """Stop the loop, send zero output and a disable, shut the bus down; safe twice."""
        with self._lock:
            if self._shut:
                return
            self._shut = True
        self.stop()
        with self._lock:
            self._held_effort = None
            self._send_set(self._zero_codes, self._held_seq, fault_on_error=False)
            self._send(self._control(0), fault_on_error=False)
            self.state = DISABLED
            self.reason = "shut down"
            self._running = False
        self.transport.shutdown()

    def submit(self, stamp_ns: int, effort) -> str:
        """A command computed from the sample stamped ``stamp_ns``; '' when applied,
        else why not (the caller logs it, throttled).  Thread-safe; sends on arrival."""
        now = self._clock()
        with self._lock:
            self.c["commands_received"] += 1
            if not self._running or self._mono0 is None:
                return self._reject("not_running", "bridge not running")
            if type(effort) is tuple and len(effort) == self.n and all(type(x) is float for x in effort):
                e = list(effort)                # the node's parser: a tuple of floats
            else:
                a = np.asarray(effort, dtype=float)
                if a.shape != (self.n,):
                    return self._reject("length", f"expected {self.n} efforts, got shape {a.shape}")
                e = a.tolist()
            isfinite = math.isfinite
            for x in e:
                if not isfinite(x):
                    return self._reject("nonfinite", "effort contains NaN or Inf")
            stamp_ns = int(stamp_ns)
            j = self._sample_index(stamp_ns)
            if self.cfg.lockstep:
                if self._cmd_for_k or stamp_ns != self._stamp(self._k):
                    self.c["lockstep_ignored"] += 1
                    return (f"lockstep: ignored command stamped {stamp_ns} ns, waiting for sample "
                            f"{self._k} ({self._stamp(self._k)} ns)")
                self._cmd_for_k = True
                self._first_command_seen = True
                self.age_stats.add((now - self._published_mono) / 1e3)
            else:
                now_stamp = self.stamp0_ns + (now - self._mono0)
                age = now_stamp - stamp_ns
                if j > self._k:
                    return self._reject("future", f"stamp {stamp_ns} ns is later than the last sample")
                if age > self._timeout_ns:
                    return self._reject("stale", f"command is {age / 1e6:.1f} ms old "
                                                 f"(command_timeout {self.cfg.command_timeout} s)")
                if self._last_cmd_stamp is not None and stamp_ns <= self._last_cmd_stamp:
                    return self._reject("duplicate", "stamp not newer than the previous command")
            if self.state not in (ENABLED, TIMEOUT) or j < self._accept_from_k:
                self.c["commands_ignored_state"] += 1
                if self.cfg.lockstep:
                    self._cmd_event.set()
                return f"not applied: bridge is {STATE_NAMES[self.state]}" + (
                    "" if self.state != ENABLED else " (command stamped before the enable)")
            if self.state == TIMEOUT:
                if self.cfg.timeout_latch:
                    self.c["commands_ignored_state"] += 1
                    if self.cfg.lockstep:
                        self._cmd_event.set()
                    return "timeout is latched (timeout_latch): call the enable service"
                self._set_state(ENABLED, "enabled: commands resumed after a timeout")
                self.c["resumes"] += 1
            e = self._clamp_limits(e)
            codes, flags = self.sc.command(e)
            if flags:
                self.c["commands_saturated"] += 1
            # held as clamped to the joint limits; the effort limit is applied again by
            # the keep-alive's quantisation, which saturates exactly as here
            self._held_effort = e
            self._hold_cache = (e, self._beyond, codes, False)
            self._held_seq = j & 0xFF
            self._last_cmd_stamp = stamp_ns
            self._last_cmd_mono = now
            if not self.cfg.lockstep:
                self.age_stats.add((self.stamp0_ns + (now - self._mono0) - stamp_ns) / 1e3)
            ok = self._send_set(codes, self._held_seq)
            if ok:
                self.c["commands_applied"] += 1
            if self.cfg.lockstep:
                self._cmd_event.set()
            return "" if ok else "CAN send failed"

    def reject(self, kind: str, reason: str) -> None:
        """Count a command the node could not decode under ``kind`` (length, layout,
        stamp, nonfinite: ros_plumbing.messages.Rejection)."""
        with self._lock:
            self.c["commands_received"] += 1
            self._reject(kind, reason)

    def enable(self) -> tuple[bool, str]:
        """Leave disabled/timeout/estop/fault; commands stamped before this call are ignored.

        (True, ...) only when the bridge will apply commands: nothing blocks it
        (:meth:`_enable_blocked`) and the DAQ answered CONTROL(enable) with state
        ``enabled`` within ``enable_timeout``; else (False, why) and the state is kept."""
        with self._lock:
            if not self._running:
                return False, ("bridge starting: waiting for the DAQ's DEVICE_STATUS"
                               if self._started and not self._shut else "bridge not running")
            if self.state == ENABLED:
                return True, "already enabled"
            why = self._enable_blocked()
            if why:
                return self._refuse(why)
            was = STATE_NAMES[self.state]
            status0, errors0 = self.device_status, self.c["device_errors"]
            faults0, estops0 = self._fault_calls, self.c["estops"]
            # while the DAQ's answer is awaited the loop keeps ticking: its ESTOP keep-alive
            # (state still estop/fault here) would latch the DAQ again right after the enable
            self._enabling = True
            if not self._send(self._control(1)):
                self._enabling = False
                return self._refuse(self.reason)
        try:
            why = self._await_daq_enabled(status0, errors0)
        finally:
            with self._lock:
                self._enabling = False
        with self._lock:
            if not why and self._fault_calls != faults0:       # (the bridge is in fault now)
                why = f"a fault while enabling: {list(self._fault_causes.values())[-1]}"
            if not why and self.c["estops"] != estops0:
                why = "e-stop while enabling"
            why = why or self._enable_blocked()
            if why:
                self._send(self._control(0), fault_on_error=False)
                return self._refuse(why)
            if self.state != ENABLED:
                self._enable_locked(send=False)
            return True, f"enabled (was {was})"

    def set_interlock(self, name: str, reason: str) -> None:
        """An outside condition that forbids enabling while ``reason`` is not empty, and
        faults the bridge (zero output) if it is enabled when set (the node's: more than
        one publisher on ``effort_command``); ``reason`` '' clears it."""
        with self._lock:
            if not reason:
                self._interlocks.pop(name, None)
                return
            previous = self._interlocks.get(name)
            self._interlocks[name] = reason
            kind = f"interlock {name}"
            if self.state == FAULT:
                # already faulted (the DAQ's watchdog, say): the interlock is one more cause,
                # listed in fault_causes and the diagnostics; an update says what is known now
                if self.reason == previous:
                    self.reason = reason
                if kind in self._fault_causes:
                    self._fault_causes[kind] = reason
                else:
                    self._fault(reason, kind)
            elif self.state in (ENABLED, TIMEOUT):
                self.c["interlock_faults"] += 1
                self._fault(reason, kind)

    def hold_auto_enable(self, why: str) -> None:
        """Keep the start-up auto-enable waiting while ``why`` is not empty (the node holds
        it until the DDS matching of its publications is over: a process publishing while
        a reader of another process matches stalled for 0.33 s, over the DAQ's 100 ms
        watchdog, docs/PERFORMANCE.md); an explicit :meth:`enable` is not held."""
        with self._lock:
            self._auto_enable_hold = why

    def estop(self) -> tuple[bool, str]:
        """Latch zero output until :meth:`enable`."""
        with self._lock:
            self.c["estops"] += 1
            self._held_effort = None
            self._send(P.ESTOP.frame([P.ESTOP_SOURCES["operator"]]), fault_on_error=False)
            self._zero_output()
            if self.state != ESTOP:
                self._set_state(ESTOP, "estop: zero output latched until enable", level=logging.WARNING)
            return True, "e-stop latched: zero output until enable"

    def _enable_blocked(self, need_sample: bool = True) -> str:
        """Why the bridge must not enable now ('' when nothing forbids it)."""
        if self._interlocks:
            return "; ".join(self._interlocks.values())
        b = self._braking()
        if b is not None and not b["holding"]:
            return f"braking after \"{b['why']}\": wait until the mechanism is at rest"
        if self.transport.state == "error":
            return "the CAN interface reports its error state"
        if not self.device_seen.is_set():
            return f"the DAQ has not answered on {self.transport.name} since start-up"
        if self._consecutive_missing >= self.cfg.feedback_loss_limit:
            return f"no feedback from the DAQ for the last {self._consecutive_missing} samples"
        if self._guard is not None:
            if self._violation_k is None or self._k - self._violation_k > GUARD_FRESH_SAMPLES:
                if need_sample or self._violation_k is not None:
                    return "no recent feedback from the DAQ to check the protection limits against"
            elif self._violation:
                return f"protection: {self._violation}"
        return ""

    def _refuse(self, why: str) -> tuple[bool, str]:
        self.c["enables_refused"] += 1
        return False, f"enable refused: {why}"

    def _await_daq_enabled(self, status0, errors0) -> str:
        """After CONTROL(enable=1): '' once a DEVICE_STATUS newer than ``status0`` says
        ``enabled``, else why not (a DEVICE_ERROR, another state, no answer).  Waits on
        real time; reads the bus itself when no loop thread does (tests, run_loop=False)."""
        timeout = self.cfg.enable_timeout
        deadline = time.monotonic() + timeout
        reader = self._thread is not None and self._thread.is_alive()
        while True:
            with self._lock:
                answered = self.device_status is not status0
                if answered and self.device_state == P.DEV_ENABLED:
                    return ""
                if self.c["device_errors"] != errors0:
                    return f"the DAQ answered with an error: {self.last_device_error}"
            if time.monotonic() >= deadline:
                break
            if reader:
                time.sleep(0.002)
            else:
                self._drain(0.005)
        state = P.DEVICE_STATE_NAMES.get(self.device_state, "unknown")
        if answered:
            return f"the DAQ stayed in state {state}" + (
                f" (last error: {self.last_device_error})" if self.last_device_error else "")
        return f"no answer from the DAQ on {self.transport.name} within {timeout} s"

    def _control(self, enable: int):
        return P.CONTROL.frame([enable, int(self.cfg.lockstep), int(self.cfg.fd), self.n, self.period_us])

    def link_state(self) -> dict:
        """What the other nodes need to know (ros_plumbing.bridge_state): the state, the
        sample, the stamp from which commands are accepted, the last applied command's
        stamp, whether the loop is closed (a command of one of the last
        ``APPLYING_WINDOW`` samples was applied while enabled) and the enable epoch.
        ``commands_applied`` counts the commands applied before sample k's period began,
        so that two states give the commands applied in the periods between their samples
        exactly (the live counter, read in the middle of a period, may or may not hold
        that period's command yet: lockstep runs read 100.1 % or 99.9 %)."""
        with self._lock:
            k = self._k
            applied = self._last_cmd_stamp
            applying = (self.state == ENABLED and applied is not None
                        and applied >= self._stamp(k - APPLYING_WINDOW))
            return {"state": STATE_NAMES[self.state], "reason": self.reason, "sample": k,
                    "accept_from_ns": self._stamp(self._accept_from_k), "applied_ns": -1 if applied is None else applied,
                    "applying": applying, "commands_applied": self._applied_before_k, "epoch": self._epoch,
                    "monotonic_offset_ns": self.monotonic_offset_ns}

    @property
    def monotonic_offset_ns(self) -> int:
        """A sample's stamp minus its deadline on the loop's clock (CLOCK_MONOTONIC in the
        node), so that another process of this host can tell a sample's age on that clock
        (the per-hop latency budget); 0 in lockstep (stamps are k dt) and before the loop ran."""
        if self.cfg.lockstep or self._mono0 is None:
            return 0
        return self.stamp0_ns - self._mono0

    @property
    def state_name(self) -> str:
        return STATE_NAMES[self.state]

    @property
    def k(self) -> int:
        return self._k

    def stamp_of(self, k: int) -> int:
        return self._stamp(k)

    def snapshot(self) -> dict:
        """Counters (a consistent copy) and statistics for diagnostics.  The percentiles are
        computed outside the lock: under it they held the loop for 10-22 ms at 2 Hz on a
        busy machine (each a command timeout)."""
        stats = {"loop_period_us": self.period_stats.summary(), "loop_work_us": self.work_stats.summary(),
                 "loop_cpu_us": self.cpu_stats.summary(), "tick_lateness_us": self.late_stats.summary(),
                 "command_age_us": self.age_stats.summary(), "stalls": self.stalls.summary()}
        with self._lock:
            elapsed = max(1e-9, time.monotonic() - self.transport.opened_at)
            out = {"state": self.state_name, "reason": self.reason, "sample": self._k,
                   "counters": dict(self.c), "rejected": dict(self.rejected), **stats,
                   "last_command_age_ms": (None if self._last_cmd_mono is None
                                           else (self._clock() - self._last_cmd_mono) / 1e6),
                   "can": dict(self.transport.counters(), bus_load=self.transport.busy_time / elapsed,
                               bus_state=self.transport.state, interface=self.transport.name,
                               layout="fd" if self.cfg.fd else "classic",
                               foreign_commander=self.foreign_frames, foreign_last=self.last_foreign),
                   "fault_causes": list(self._fault_causes.values()) if self.state == FAULT else [],
                   "device": dict(self.device_status,
                                  state=P.DEVICE_STATE_NAMES.get(self.device_state, "unknown"),
                                  last_error=self.last_device_error),
                   "mode": "lockstep" if self.cfg.lockstep else "realtime", "scheduling": self.scheduling,
                   "protection": None if self._guard is None else dict(
                       self._guard.summary(), violation=self._violation,
                       brake="" if self._brake is None else "holding" if self._brake["holding"] else "braking"),
                   "interlocks": dict(self._interlocks)}
        return out

    # ================================================================ internals
    def _stamp(self, k: int) -> int:
        return self.stamp0_ns + k * self.dt_ns

    def _sample_index(self, stamp_ns: int) -> int:
        return (stamp_ns - self.stamp0_ns + self.dt_ns // 2) // self.dt_ns

    def _event(self, level, text):
        if self.on_event is None:
            LOG.log(level, text)
            return
        if True:
            try:
                self.on_event(level, text)
            except Exception:  # noqa: BLE001 - logging must not break the loop
                pass

    def _set_state(self, state, reason, level=logging.INFO):
        changed = state != self.state
        self.state = state
        self.reason = reason
        if changed:
            self._event(level, f"state {STATE_NAMES[state]}: {reason}")

    def _reject(self, kind: str, text: str) -> str:
        self.c["commands_rejected"] += 1
        self.rejected[kind] = self.rejected.get(kind, 0) + 1
        return f"rejected ({kind}): {text}"

    def _clamp_limits(self, e: list) -> list:
        """Zero the efforts that push a joint further beyond its limit (counted)."""
        if not self._beyond_any:
            return e
        out = [0.0 if (b > 0 and x > 0) or (b < 0 and x < 0) else x for b, x in zip(self._beyond, e)]
        if out == e:
            return e
        self.c["limit_clamps"] += 1
        return out

    def _send(self, msg, fault_on_error: bool = True) -> bool:
        try:
            self.transport.send(msg)
            return True
        except TransportError as exc:
            self.c["bus_errors"] += 1
            if fault_on_error:
                self._fault(f"CAN send failed: {exc}")
            return False

    def _send_set(self, codes: list, seq, fault_on_error: bool = True) -> bool:
        """Send one command set; ``codes`` (a list of n ints) must not be modified later."""
        last = self._last_set
        if last is not None and last[1] == seq and last[0] == codes:
            frames = last[2]            # the same set again (keep-alive): the same frames
        else:
            frames = self.layout.command_frames(codes, seq)
            self._last_set = (codes, seq, frames)
        for m in frames:
            if not self._send(m, fault_on_error):
                return False
        self._out_codes = codes
        self._sent_since_tick = True
        self.c["command_sets_sent"] += 1
        return True

    def _zero_output(self):
        self._send_set(self._zero_codes, self._held_seq, fault_on_error=False)

    def _enable_locked(self, before_sync: bool = False, send: bool = True) -> bool:
        """Enable now.  Commands computed from samples measured before the enable are
        ignored: from sample k + 1 when the last SYNC sent was k, or from k itself when
        called before SYNC(k) (``before_sync``, the loop's auto-enable).  ``send``
        False: the CONTROL frame went out already (:meth:`enable`)."""
        if send and not self._send(self._control(1)):
            return False
        self._held_effort = None
        self._last_cmd_stamp = None
        self._last_cmd_mono = None
        self._enable_mono = self._clock()
        self._enable_k = max(self._k, 0)
        self._epoch += 1
        self._accept_from_k = max(self._k, 0) if before_sync else self._k + 1
        self._consecutive_missing = 0
        self._set_state(ENABLED, "enabled")
        return True

    def _fault(self, reason: str, kind: str | None = None) -> None:
        """Enter ``fault``: on the transition (counted in ``faults``) one ESTOP and one zero
        set, and ``reason`` is logged and kept.  While faulted, a further cause sends
        nothing; it is logged once per ``kind`` (at most :data:`MAX_FAULT_CAUSES` kinds)
        and listed in ``fault_causes``.  So a stream of bad frames never makes the bridge
        send more than its schedule (the loop keeps sending zero sets, and ESTOP with the
        heartbeat)."""
        self._held_effort = None
        self._fault_calls += 1
        kind = kind or reason
        if self.state != FAULT:
            self.c["faults"] += 1
            self._fault_causes = {kind: reason}
            self._set_state(FAULT, reason, level=logging.ERROR)
            self._send(P.ESTOP.frame([P.ESTOP_SOURCES["bridge_fault"]]), fault_on_error=False)
            self._zero_output()
        elif kind not in self._fault_causes and len(self._fault_causes) < MAX_FAULT_CAUSES:
            self._fault_causes[kind] = reason
            self._event(logging.ERROR, f"fault, and also: {reason}")

    def _hold_codes(self) -> list:
        """The keep-alive set: the held command if fresh (through the joint-limit clamp of
        now and the quantisation), else zeros.  Recomputed only when the command or the
        joints' limit state changed since the last time.  While braking: the brake of the
        last sample (zeros when it is older than two samples; the brake ends when no
        feedback came for BRAKE_FEEDBACK_GAP samples)."""
        b = self._braking()
        if b is not None:
            if b["k"] >= self._k - 2:
                return b["codes"]
            if self._k - b["k"] > BRAKE_FEEDBACK_GAP:
                self._end_brake(f"no feedback for {self._k - b['k']} samples while braking")
            return self._zero_codes
        if self.state == ENABLED and self._held_effort is not None:
            held, beyond, codes, clamped = self._hold_cache
            if held is not self._held_effort or beyond is not self._beyond:
                e = self._clamp_limits(self._held_effort)
                clamped = e is not self._held_effort
                codes, _ = self.sc.command(e)
                self._hold_cache = (self._held_effort, self._beyond, codes, clamped)
            elif clamped:
                self.c["limit_clamps"] += 1
            return codes
        return self._zero_codes

    # ------------------------------------------------------------ frames in
    def _drain(self, timeout: float = 0.0, budget: int = RX_BUDGET) -> int:
        """Process the frames already received (waiting up to ``timeout`` for the first),
        at most ``budget`` of them; returns how many."""
        n = 0
        while n < budget:
            try:
                msg = self.transport.recv(timeout)
            except TransportError as exc:
                with self._lock:
                    self._fault(f"CAN receive failed: {exc}", kind="recv")
                return n
            if msg is None:
                return n
            n += 1
            self._frame(msg, None)
            timeout = 0.0
        self.c["rx_budget_exhausted"] += 1
        return n

    def _frame(self, msg, k):
        """Handle one received frame; returns (group, decoded) for a feedback frame
        (``k`` None: feedback is not expected now and counted stale)."""
        with self._lock:
            # the frame of every sample first: a well-formed feedback frame of this layout
            group = self._fb_index.get(msg.arbitration_id)
            if (group is not None and k is not None and not msg.is_extended_id and not msg.is_error_frame
                    and not msg.is_remote_frame and msg.is_fd == self._fb_fd and len(msg.data) == self._fb_len[group]):
                return group, self._fb_decode[group](msg.data)
            if msg.is_error_frame:
                self.c["bus_errors"] += 1
                self._fault(f"CAN error frame received (id 0x{msg.arbitration_id:x})", kind="error_frame")
                return None
            codec = None if msg.is_extended_id else P.BY_ID.get(msg.arbitration_id)
            if codec is not None and codec.sender == P.BRIDGE:
                # the transport drops our own echoes: someone else sends the bridge's frames
                self.foreign_frames += 1
                self.last_foreign = (f"{codec.name} frame 0x{codec.frame_id:03x} ({len(msg.data)} bytes"
                                     f"{', remote' if msg.is_remote_frame else ''})")
                self._fault(f"second commander on the bus: {codec.name} frame 0x{codec.frame_id:03x} "
                            "not sent by this bridge", kind="foreign_commander")
                return None
            if codec is None:
                self.c["unknown_frames"] += 1
                if not self.cfg.ignore_unknown_ids:
                    self._fault(f"unknown frame id 0x{msg.arbitration_id:x} on the bus "
                                "(can.ignore_unknown_ids to tolerate)", kind="unknown_id")
                return None
            if not codec.accepts(msg):
                self.c["malformed_frames"] += 1
                self._fault(f"malformed {codec.name} frame: {len(msg.data)} bytes, fd={msg.is_fd}, "
                            f"remote={msg.is_remote_frame} (expected {codec.length} bytes, fd={codec.is_fd})",
                            kind="malformed")
                return None
            group = self.layout.feedback_index.get(codec.frame_id)
            if group is not None:
                if k is None:
                    self.c["stale_feedback"] += 1
                    return None
                return group, self.layout.decode_feedback(group, msg.data)
            if codec is P.DEVICE_STATUS:
                self._on_status(codec.decode_dict(msg.data))
            elif codec is P.DEVICE_ERROR:
                self._on_device_error(codec.decode_dict(msg.data))
            else:
                # a DAQ frame of the other layout (FD vs classic): configuration mismatch
                self.c["malformed_frames"] += 1
                self._fault(f"{codec.name} received but the bridge uses the "
                            f"{'FD' if self.cfg.fd else 'classic'} layout (can.fd)", kind="layout")
            return None

    def _on_status(self, v: dict):
        self.device_status = {"emulated": bool(v["emulated"]), "lockstep": bool(v["lockstep"]),
                              "fd_layout": bool(v["fd_layout"]), "axes": v["axes"],
                              "watchdog_trips": v["watchdog_trips"], "rx_errors": v["rx_errors"],
                              "ilim_mask": v["ilim_mask"]}
        self.device_state = v["state"]
        self.device_seen.set()
        if v["axes"] != self.n:
            self._fault(f"the DAQ has {v['axes']} axes, the robot {self.n}")
        elif self.cfg.lockstep and not v["emulated"]:
            self._fault("lockstep needs the emulated DAQ (sim backend or sim_device); this DAQ is real")

    def _on_device_error(self, v: dict):
        self.c["device_errors"] += 1
        name = P.ERROR_NAMES.get(v["code"], f"code {v['code']}")
        self.last_device_error = f"{name} (detail {v['detail']}, frame 0x{v['frame_id']:x})"
        if self.state in (ENABLED, TIMEOUT) or name in ("plant_failure", "axes_mismatch", "second_daq"):
            self._fault(f"DAQ error: {self.last_device_error}")

    # ------------------------------------------------------------ one sample
    def _prepare(self, k: int, now: int) -> None:
        """Before SYNC(k): timeout check, keep-alive command set, heartbeat (under the lock)."""
        self._k = k
        self._applied_before_k = self.c["commands_applied"]
        # auto-enable: lockstep before SYNC(0) (the DAQ's watchdog counts periods there);
        # realtime once a sample has been published, so that first-call costs (the first
        # publish, ...) are paid while the DAQ is still disabled and its watchdog idle
        if self._auto_enable_pending and self._auto_enable_hold and self.state == DISABLED:
            self.reason = f"disabled: auto_enable waits: {self._auto_enable_hold}"
        elif self._auto_enable_pending and (self.cfg.lockstep or self._k_last_published is not None):
            self._auto_enable_pending = False
            if self.state == DISABLED:
                why = self._enable_blocked(need_sample=False)
                if why:
                    self.c["enables_refused"] += 1
                    self.reason = f"auto_enable refused: {why}; call the enable service"
                    self._event(logging.WARNING, self.reason)
                else:
                    self._enable_locked(before_sync=True)
        prev_now, self._prev_prepare_mono = self._prev_prepare_mono, now
        if self.state == ENABLED and not self.cfg.lockstep:
            ref = self._last_cmd_mono if self._last_cmd_mono is not None else self._enable_mono
            if now - ref > self._timeout_ns:
                self.c["timeouts"] += 1
                self._held_effort = None
                # both ages, so that a reader can tell a late loop (the previous sample was
                # already past the timeout: never, it would have zeroed there) from a stalled
                # one (the previous sample was within it, and this one came long after)
                before = (f", {(prev_now - ref) / 1e6:.1f} ms at the previous sample"
                          if prev_now is not None and prev_now >= ref else "")
                self._set_state(TIMEOUT, f"timeout: no fresh command for {self.cfg.command_timeout} s "
                                         f"(the last one {(now - ref) / 1e6:.1f} ms before this sample{before}), "
                                         "zero output", level=logging.WARNING)
        if not self._sent_since_tick:
            self._send_set(self._hold_codes(), self._held_seq)
        self._sent_since_tick = False
        self._applied_codes = self._out_codes
        t = now / 1e9
        if t - self._last_hb >= self.cfg.heartbeat_period:
            self._last_hb = t
            self._hb_counter = (self._hb_counter + 1) & 0xFF
            self._send(P.HEARTBEAT.frame([self.state, self._hb_counter]))
            if self.state in (FAULT, ESTOP) and self._brake is None and not self._enabling:
                # the ESTOP keep-alive: a DAQ that missed the ESTOP, or was restarted, is
                # latched again within one heartbeat period (not while the protection
                # brakes or holds the mechanism: that drives the amplifiers until it ends;
                # not while enable() awaits the DAQ's answer to CONTROL(1): it would undo it)
                self._send(P.ESTOP.frame([P.ESTOP_SOURCES["bridge_fault" if self.state == FAULT else "operator"]]),
                           fault_on_error=False)
            if self.transport.state == "error":
                self._fault("CAN bus off (interface reports error state)")

    def _acquire(self, k: int, deadline_ns: int, carry: bool = True) -> tuple[list, int]:
        """Send SYNC(k) and collect feedback until ``deadline_ns``.

        Returns the samples completed meanwhile, in order, and the ns spent waiting
        for the DAQ.  With ``carry`` (realtime) the feedback of sample k may still
        complete during the next cycle: it is then published late, with its own
        stamp t_k (counted ``feedback_late``), rather than dropped; a sample is given
        up (``feedback_missing``) at the end of the cycle after its own.  Frames that
        have already arrived are taken even when the deadline has passed (a late
        tick): only the waiting is bounded."""
        groups = len(self.layout.feedback)
        inflight = self._inflight
        with self._lock:
            sent = self._send(self._sync_frames[k & 0xFF])
            if len(inflight) > 1 or (inflight and k - 1 not in inflight):
                for j in [j for j in inflight if j < k - 1]:
                    self._give_up(j)
            if sent:
                inflight[k] = ([None] * groups, self._applied_codes)
        done: list = []
        waited = 0
        clock = self._clock
        recv = self.transport.recv
        budget = RX_BUDGET
        # wait for the feedback of k until the deadline; then (or once it is complete) take
        # only what is already queued, so that each tick ends with the queue read empty;
        # at most RX_BUDGET frames in all
        while True:
            if budget <= 0:
                self.c["rx_budget_exhausted"] += 1
                break
            budget -= 1
            t0 = clock()
            remaining = deadline_ns - t0 if k in inflight else 0
            try:
                msg = recv(remaining / 1e9 if remaining > 0 else 0.0)
            except TransportError as exc:
                with self._lock:
                    self._fault(f"CAN receive failed: {exc}", kind="recv")
                break
            finally:
                waited += clock() - t0
            if msg is None:
                break
            with self._lock:
                r = self._frame(msg, k)
                if r is None:
                    continue
                group, dec = r
                sample = dec[0]
                if k in inflight and sample == (k & 0xFF):
                    j = k
                elif k - 1 in inflight and sample == ((k - 1) & 0xFF):
                    j = k - 1
                else:
                    self.c["stale_feedback"] += 1
                    continue
                got, codes = inflight[j]
                got[group] = dec
                if None not in got:
                    del inflight[j]
                    self._consecutive_missing = 0
                    if j < k:
                        self.c["feedback_late"] += 1
                    done.append(self._decode_sample(j, got, codes))
        with self._lock:
            if k - 1 in inflight:
                self._give_up(k - 1)
            if not carry and k in inflight:
                self._give_up(k)
        return done, waited

    def _give_up(self, j: int) -> None:
        del self._inflight[j]
        self.c["feedback_missing"] += 1
        self._consecutive_missing += 1
        # a fault only while the output may be driven: disabled or e-stopped the output is zero
        # already, and enable is refused until feedback is back (_enable_blocked); a start-up
        # freeze of the process (DDS matching, 0.33 s) no longer ends a run before its enable
        if (self._consecutive_missing >= self.cfg.feedback_loss_limit and self.state in (ENABLED, TIMEOUT)):
            self._fault(f"no feedback from the DAQ for {self._consecutive_missing} samples")

    def _decode_sample(self, k: int, got, applied_codes: list) -> Sample:
        n = self.n
        counts = [0] * n
        ilim = [False] * n
        any_ilim = False
        dev_state = got[0][1]
        for f, (sample, state, stale, cnts, lims) in zip(self.layout.feedback, got):
            for a, c, lim in zip(f.axes, cnts, lims):
                counts[a] = c
                if lim:
                    ilim[a] = any_ilim = True
            if state != P.DEV_ENABLED:
                dev_state = state        # frames of one sample disagree: believe the non-enabled one
        if self._offset_any:
            mod = self.sc.mod
            counts = [(c - o) % mod for c, o in zip(counts, self._offset)]
        q = self.decoder.update(counts)
        gap = 1 if self._k_last_published is None else k - self._k_last_published
        if self._last_q is None or gap <= 1:
            v = self.velocity.update(q)
        elif gap <= MAX_INTERPOLATED_GAP:
            # missing samples: feed the filter the straight line across the gap, so the
            # difference is taken over the true interval and the filter keeps its time constant
            q0 = self._last_q
            for i in range(1, gap + 1):
                v = self.velocity.update([a + (b - a) * (i / gap) for a, b in zip(q0, q)])
        else:
            self.velocity.reset()
            v = self.velocity.update(q)
        self._last_q = q
        self._k_last_published = k
        if dev_state == P.DEV_ENABLED:
            codes, effort = self._effort_cache
            if codes is not applied_codes:
                effort = self.sc.apply(applied_codes)[0]
                self._effort_cache = (applied_codes, effort)
        else:
            effort = [0.0] * n
        if any_ilim:
            self.c["current_limited_samples"] += 1
        self.device_state = dev_state
        if self._limits is not None:
            lo, hi = self._limits
            beyond = [1 if x > h else -1 if x < l else 0 for x, l, h in zip(q, lo, hi)]
            if beyond != self._beyond:
                self._beyond = beyond
                self._beyond_any = any(beyond)
        if (self.state in (ENABLED, TIMEOUT) and dev_state != P.DEV_ENABLED
                and k > self._enable_k + ENABLE_GRACE_SAMPLES):
            self._fault(f"the DAQ reports state {P.DEVICE_STATE_NAMES.get(dev_state, dev_state)} "
                        "while the bridge is enabled")
        if self._guard is not None:
            self._protect(k, q, v)
        self.c["samples"] += 1
        return Sample(k, self._stamp(k), q, v, effort, dev_state, ilim)

    # ------------------------------------------------------------ protection
    def _protect(self, k: int, q: list, v: list) -> None:
        """The guard's check of sample k (under the lock): a violation while enabled (or
        timed out) trips the protection; while braking, the brake of this sample."""
        why = self._guard.check(k, q, v)
        self._violation, self._violation_k = why, k
        if self._braking() is not None:
            self._brake_step(k, v)
        elif why and self.state in (ENABLED, TIMEOUT):
            self.c["protection_trips"] += 1
            if self._guard.damping is None:          # protection.brake: zero
                self._fault(f"protection: {why}; zero output")
                return
            self.c["faults"] += 1
            self._held_effort = None
            self._set_state(FAULT, f"protection: {why}; braking", level=logging.ERROR)
            self._brake = {"k0": k, "k": k, "codes": self._zero_codes, "rest": 0, "why": why,
                           "faults": self.c["faults"], "holding": False}
            self._brake_step(k, v)

    def _brake_step(self, k: int, v: list) -> None:
        """The damping brake from the velocity of sample k, until at rest or brake_time;
        then zero output, or with ``protection.hold`` the brake stays on (holding)."""
        b = self._brake
        g = self._guard
        b["rest"] = b["rest"] + 1 if g.at_rest(v) else 0
        elapsed = (k - b["k0"]) * self.cfg.dt
        if not b["holding"] and (b["rest"] >= REST_SAMPLES or elapsed >= g.spec.brake_time):
            outcome = (f"braked to rest in {elapsed:.3f} s" if b["rest"] >= REST_SAMPLES else
                       f"not at rest after braking for brake_time {g.spec.brake_time} s")
            if not g.spec.hold:
                self._end_brake(outcome)
                return
            b["holding"] = True
            self._set_state(FAULT, f"protection: {b['why']}; {outcome}, holding (protection.hold) until "
                                   "enable or estop", level=logging.ERROR)
        codes, _ = self.sc.command(g.brake_effort(v))
        b["k"], b["codes"] = k, codes
        self.c["brake_samples"] += 1
        self._send_set(codes, self._held_seq)

    def _braking(self) -> dict | None:
        """The brake in progress, if nothing took over since the trip (an e-stop, an
        enable, another fault: the brake is then dropped)."""
        b = self._brake
        if b is not None and (self.state != FAULT or self.c["faults"] != b["faults"]):
            self._brake = b = None
        return b

    def _brake_active(self) -> bool:
        """Braking to rest (not yet holding): the lockstep loop does not wait for commands."""
        b = self._brake
        return b is not None and not b["holding"]

    def _end_brake(self, outcome: str) -> None:
        """Zero output and the DAQ's e-stop latched: the trip's fault, with how the brake ended."""
        b, self._brake = self._brake, None
        reason = f"protection: {b['why']}; {outcome}, zero output"
        # still the trip's fault (counted at the trip): one ESTOP and one zero set, as on
        # entering a fault, and the reason says how the brake ended
        self._set_state(FAULT, reason, level=logging.ERROR)
        self._event(logging.ERROR, f"state fault: {reason}")
        self._send(P.ESTOP.frame([P.ESTOP_SOURCES["bridge_fault"]]), fault_on_error=False)
        self._zero_output()

    def _publish(self, sample: Sample) -> None:
        self._published_mono = self._clock()
        if self.on_sample is not None:
            self.on_sample(sample)

    # ------------------------------------------------------------ the loops
    def _guarded(self, target):
        try:
            target()
        except Exception as exc:  # noqa: BLE001 - report, zero the output, never die silently
            LOG.exception("bridge loop died")
            with self._lock:
                self.c["internal_errors"] += 1
                self._fault(f"internal error in the loop: {exc!r}")

    def _setup_thread(self):
        name_thread("hw_bridge_loop")
        reduce_timer_slack()
        self.scheduling = set_realtime_priority(int(self.cfg.realtime_priority))
        if self.scheduling.startswith("normal ("):
            self._event(logging.WARNING, f"realtime_priority: {self.scheduling}; the loop runs with normal "
                                         "scheduling (expect more missed deadlines on a busy machine)")

    def _sleep_until(self, deadline_ns: int) -> None:
        while not self._stop.is_set():
            rem = deadline_ns - self._clock()
            if rem <= 0:
                return
            time.sleep(min(rem, 50_000_000) / 1e9)

    def _run_realtime(self):
        dt = self.dt_ns
        mono0 = self._mono0
        k = 0
        prev_start = None
        while not self._stop.is_set():
            deadline = mono0 + k * dt
            self._sleep_until(deadline)
            if self._stop.is_set():
                break
            start = self._clock()
            cpu0 = time.thread_time_ns()
            self.stalls.tick(None, cpu0)
            late = start - deadline
            self.late_stats.add(late / 1e3)
            if late > dt // 2:
                self.c["missed_deadlines"] += 1
            if late >= dt:                      # no bunched catch-up ticks: skip to now
                k_now = (start - mono0) // dt
                self.c["skipped_samples"] += k_now - k
                k = k_now
                deadline = mono0 + k * dt
            if prev_start is not None:
                self.period_stats.add((start - prev_start) / 1e3)
            prev_start = start
            try:
                _, waited = self.cycle(k, start, deadline)
            except Exception as exc:  # noqa: BLE001
                LOG.exception("bridge tick failed")
                with self._lock:
                    self.c["internal_errors"] += 1
                    self._fault(f"internal error: {exc!r}")
                waited = 0
            self.work_stats.add((self._clock() - start - waited) / 1e3)
            self.cpu_stats.add((time.thread_time_ns() - cpu0) / 1e3)
            k += 1

    def cycle(self, k: int, now: int, deadline: int | None = None) -> tuple[Sample | None, int]:
        """One realtime sample k at monotonic time ``now`` (ns): timeout check and
        keep-alive command set, SYNC(k), the feedback (until ``deadline`` + the
        feedback timeout), ``on_sample``.  Returns (sample or None, ns spent waiting
        for the DAQ).  The loop thread calls this; tests may call it directly."""
        with self._lock:
            self._prepare(k, now)
        done, waited = self._acquire(k, (now if deadline is None else deadline) + self._fb_timeout_ns)
        for sample in done:
            self._publish(sample)
        return (done[-1] if done and done[-1].k == k else None), waited

    def _wait_command(self, timeout: float) -> bool:
        """Lockstep: wait up to ``timeout`` for the command of the sample; the frames that
        arrive meanwhile (the DAQ's answer to an enable, its errors) are read every 5 ms."""
        deadline = time.monotonic() + timeout
        while True:
            rem = deadline - time.monotonic()
            if self._cmd_event.wait(min(max(rem, 0.0), 0.005)):
                return True
            if rem <= 0.005 or self._stop.is_set():
                return False
            self._drain(0.0)

    def _run_lockstep(self):
        timeout_ns = int(self.cfg.lockstep_timeout * 1e9)
        k = 0
        sample = None
        prev_start = None
        while not self._stop.is_set():
            start = self._clock()
            cpu0 = time.thread_time_ns()
            if prev_start is not None:
                self.period_stats.add((start - prev_start) / 1e3)
            prev_start = start
            with self._lock:
                self._prepare(k, start)
                self._cmd_for_k = False
                self._cmd_event.clear()
            done, waited = self._acquire(k, start + timeout_ns, carry=False)
            sample = done[-1] if done else None
            if sample is not None:
                self._publish(sample)
            work = self._clock() - start - waited      # the bridge's own time for this sample
            self.cpu_stats.add((time.thread_time_ns() - cpu0) / 1e3)
            # wait for the command of sample k; until the first command ever arrives,
            # hold sample 0 and re-publish it (the run starts when the controller is up)
            while not self._stop.is_set() and not self._brake_active():   # braking: nothing to wait for
                if self._wait_command(self.cfg.lockstep_timeout):
                    break
                with self._lock:
                    if self._cmd_for_k:
                        break
                    if not self._first_command_seen and sample is not None and k == 0:
                        self._publish(sample)
                        continue
                    self.c["lockstep_timeouts"] += 1
                    self._held_effort = None
                    if self.state == ENABLED:
                        self.c["timeouts"] += 1
                        self._set_state(TIMEOUT, f"timeout: no command for sample {k} within "
                                                 f"lockstep_timeout {self.cfg.lockstep_timeout} s, zero output",
                                        level=logging.WARNING)
                    self._zero_output()
                    self._sent_since_tick = True
                    break
            with self._lock:
                if not self._sent_since_tick:       # a command arrived but was not applied
                    self._zero_output()
            self.work_stats.add(work / 1e3)
            k += 1
