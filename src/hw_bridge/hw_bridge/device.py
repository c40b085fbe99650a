"""The emulated hardware of the ``sim`` backend: a DAQ node with servo amplifiers,
motors and the robot, answering on a CAN bus the way the lab's hardware does.

* DAQ (Sensoray-626-like): bipolar DACs (14 bits, +-10 V; codes clamped to the
  range) and 24-bit quadrature counters (x4) that wrap, reading 0 at home.
* Servo amplifiers in current mode: gain [A/V], peak current limit, and an I^2 t
  fold-back to the continuous current after ``peak_time`` s at peak current.
* Motors and transmission, robot dynamics with friction: ``robot_models``
  (:class:`robot_models.simulation.Plant`); the DAC -> effort and joint -> counts
  arithmetic is :class:`robot_models.simulation.signal_chain.SignalChain`'s device side, the
  same code the in-process simulation runs.
* Its own watchdog: no complete command set for ``watchdog_timeout`` -> outputs 0 V,
  state ``watchdog`` (latched until a CONTROL frame enables again), an error frame.
* One DAQ per bus: its own frames echoed back by the interface are dropped by the
  transport (counted, ``own_echoes``); a DAQ-side frame it did not send means a
  second DAQ on the bus -> outputs 0 V, state ``fault`` (until a CONTROL frame
  enables again), one ``DEVICE_ERROR(second_daq)`` and one log line naming the frame.

Timing (docs/PROTOCOL.md): the counters are latched when SYNC arrives and
answered with the feedback frames.  ``realtime``: the robot advances by the wall
time elapsed, and a newly latched command takes effect at its arrival (the plant
is integrated up to that instant first: a true zero-order hold).  ``lockstep``
(CONTROL.lockstep = 1): the robot advances by exactly one period per SYNC with the
command latched before it, which is :mod:`robot_models.simulation.engine`'s order with no
delay; wall time plays no part.

Values the thesis and the data sheets do not give live in the robot's YAML (``robot_models/robots``),
marked as assumptions; ``peak_time`` is this module's one addition (AMC BE15A8
class amplifiers allow peak current for about 2 s: an ASSUMPTION).
"""
from __future__ import annotations

import logging
import math
import threading
import time

import numpy as np

from robot_models.simulation.signal_chain import EFFORT_PER_AMP, SignalChain
from robot_models.simulation import Plant, PlantError
from ros_plumbing.rt import name_thread, reduce_timer_slack, set_realtime_priority

from . import protocol as P
from .protocol import AxisLayout, ProtocolError
from .scalar_chain import ScalarChain
from .transport import Transport, TransportError

LOG = logging.getLogger("hw_bridge.device")

#: default watchdog of the emulator (s): 100 periods, generous against a busy PC
#: stalling a Python bridge (measured: 5 ms stalls are common on a loaded 2-core
#: machine), still short against a robot running away.  A lab's real DAQ sets its own.
DEFAULT_WATCHDOG = 0.1
#: seconds of peak current before the I^2 t fold-back (ASSUMPTION, BE15A8 class)
DEFAULT_PEAK_TIME = 2.0


class EmulatedDevice:
    """DAQ + amplifiers + motors + robot on one CAN transport.

    ``chain``: the robot's true signal chain (device side is used); ``plant``: an
    object with ``q``, ``qd`` (n,) and ``step(effort, dt)`` raising ``PlantError``
    (normally :class:`robot_models.simulation.Plant`); ``home`` (n,): joint
    position where the counters read 0.  ``peak_time`` <= 0 disables the fold-back.
    ``clock`` returns seconds (monotonic); tests may drive :meth:`handle` and
    :meth:`poll` directly with their own times.
    """

    def __init__(self, chain: SignalChain, plant, home, transport: Transport, *,
                 watchdog_timeout: float = DEFAULT_WATCHDOG, peak_time: float = DEFAULT_PEAK_TIME,
                 status_period: float = 0.1, fd: bool = False, period: float = 1e-3,
                 clock=time.monotonic, name: str = "sim_device", holding_brake: bool = True):
        if not (math.isfinite(watchdog_timeout) and watchdog_timeout > 0):
            raise ValueError(f"watchdog_timeout must be > 0, got {watchdog_timeout!r}")
        if P.counter_bits() != chain.daq.encoder_bits:
            raise ProtocolError(f"daq.encoder_bits = {chain.daq.encoder_bits}: the protocol carries "
                                f"{P.counter_bits()}-bit counters")
        self.chain = chain
        self.plant = plant
        # Emulated holding brakes (an ASSUMPTION of the emulation, parameter sim.holding_brake):
        # the robot is held at rest from start-up (and from each enable) until the first command
        # set, so a robot under gravity (Hexapod, serial arms) does not fall while the stack
        # starts; once released it moves as commanded, and a watchdog trip or e-stop does not
        # re-engage them (zero effort: it coasts or falls, as the hardware would).
        self.holding_brake = bool(holding_brake)
        self._braked = self.holding_brake
        self.n = chain.n
        self.home = np.asarray(home, dtype=float).copy()
        self._home = self.home.tolist()
        # the chain's device side on Python numbers (hw_bridge.scalar_chain)
        self.sc = ScalarChain(chain)
        self.transport = transport
        self.name = name
        self._clock = clock
        self.layouts = {False: AxisLayout(self.n, False)}
        if P.max_axes(True) >= self.n:
            self.layouts[True] = AxisLayout(self.n, True)
        self.watchdog_timeout = float(watchdog_timeout)
        self.status_period = float(status_period)
        self._lock = threading.RLock()
        # amplifier fold-back (per axis): I^2 t budget above the continuous current
        acts = chain.actuators
        self._i_peak = np.array([a.peak_current for a in acts])
        self._i_cont = np.array([a.continuous_current for a in acts])
        self._epa = chain.cp[:, EFFORT_PER_AMP].copy()
        self._cont_effort = self._i_cont * self._epa
        self._cont_effort_list = self._cont_effort.tolist()
        self.peak_time = float(peak_time)
        self._budget = (self._i_peak ** 2 - self._i_cont ** 2) * max(self.peak_time, 0.0)
        self._i2t = np.zeros(self.n)
        self._i2t_idle = True
        self._over_cont = False        # some |effort| above the continuous current's
        self._folded = np.zeros(self.n, dtype=bool)
        self._any_folded = False
        # mode and output state
        self.state = P.DEV_DISABLED
        self.lockstep = False
        self.fd = bool(fd) and True in self.layouts
        self.period = float(period)
        # the output state as Python lists (a few axes: cheaper than numpy per frame);
        # _effort is also kept as the array the plant integrates
        self._codes = [0] * self.n
        self._effort_list = [0.0] * self.n
        self._effort = np.zeros(self.n)
        self._no_ilim = (False,) * self.n
        self._ilim_now = self._no_ilim
        self._ilim_since_sync = [False] * self.n
        self._ilim_since_status = [False] * self.n
        # served inline (serve_inline), a complete command set is latched at the next
        # frame or query instead of in the sender's thread (see _on_command)
        self._defer_latch = False
        self._deferred: tuple | None = None
        self._plant_dead = False
        self._pending_seq = -1
        self._pending_fd = False
        self._pending: dict[int, list[int]] = {}
        self._latched_since_sync = False
        self._last_sample: int | None = None
        now = clock()
        self._t_plant = now
        self._last_cmd_time = now
        self._periods_since_cmd = 0
        self._last_status = -math.inf
        self._last_error_time = -math.inf
        self.bridge_state = None
        self.last_heartbeat = None
        # counters
        self.syncs = 0
        self.command_sets = 0
        self.incomplete_sets = 0
        self.watchdog_trips = 0
        self.estops = 0
        self.malformed_frames = 0
        self.unknown_frames = 0
        self.foreign_daq_frames = 0
        self._foreign_fault = False       # faulted for a second DAQ since the last enable
        self.bus_errors = 0
        self.send_errors = 0
        self.internal_errors = 0
        self.errors_sent = 0
        self.plant_failures = 0           # the model could not continue (0 or 1: the plant stays dead)
        self.last_error = ""
        self._handlers = {P.SYNC.frame_id: self._on_sync, P.CONTROL.frame_id: self._on_control,
                          P.ESTOP.frame_id: self._on_estop, P.HEARTBEAT.frame_id: self._on_heartbeat}
        for fd_layout, layout in self.layouts.items():
            for f in layout.commands:
                self._handlers[f.codec.frame_id] = self._on_command
        self._thread: threading.Thread | None = None
        self._link = None
        self._stop = threading.Event()
        self.scheduling = "not started"

    # --------------------------------------------------------------- properties
    @property
    def q(self) -> np.ndarray:
        with self._lock:
            self._flush()
            return np.array(self.plant.q, dtype=float)

    @property
    def qd(self) -> np.ndarray:
        with self._lock:
            self._flush()
            return np.array(self.plant.qd, dtype=float)

    @property
    def effort(self) -> np.ndarray:
        """Joint effort the amplifiers produce now (n,)."""
        with self._lock:
            self._flush()
            return self._effort.copy()

    @property
    def codes(self) -> np.ndarray:
        with self._lock:
            self._flush()
            return np.array(self._codes, dtype=np.int64)

    @property
    def state_name(self) -> str:
        return P.DEVICE_STATE_NAMES.get(self.state, str(self.state))

    def counters(self) -> dict:
        with self._lock:
            self._flush()
        out = {k: getattr(self, k) for k in (
            "syncs", "command_sets", "incomplete_sets", "watchdog_trips", "estops", "malformed_frames",
            "unknown_frames", "foreign_daq_frames", "bus_errors", "send_errors", "internal_errors", "errors_sent",
            "plant_failures")}
        out["own_echoes"] = self.transport.own_echoes
        return out

    # ---------------------------------------------------------------- frames in
    def handle(self, msg, now: float | None = None) -> None:
        """Process one received frame (any frame: malformed ones are counted)."""
        now = self._clock() if now is None else now
        with self._lock:
            try:
                if self._deferred is not None:
                    self._flush()
                if now - self._last_cmd_time > self.watchdog_timeout:
                    self._check_watchdog(now)
                self._handle(msg, now)
                if now - self._last_status >= self.status_period:
                    self._send_status(now)
            except Exception as exc:  # noqa: BLE001 - the emulator must never die on input
                self.internal_errors += 1
                self.last_error = f"internal error: {exc!r}"
                LOG.exception("%s: internal error handling %s", self.name, msg)
                self._fault(now)

    def poll(self, now: float | None = None) -> None:
        """Time-driven work: the watchdog and the periodic status frame."""
        now = self._clock() if now is None else now
        with self._lock:
            try:
                self._flush()
                self._check_watchdog(now)
                self._status_if_due(now)
            except Exception as exc:  # noqa: BLE001
                self.internal_errors += 1
                self.last_error = f"internal error: {exc!r}"
                LOG.exception("%s: internal error in poll", self.name)
                self._fault(now)

    def _handle(self, msg, now):
        if msg.is_error_frame:
            self.bus_errors += 1
            return
        codec = None if msg.is_extended_id else P.BY_ID.get(msg.arbitration_id)
        if codec is not None and codec.sender == P.DAQ:
            self._second_daq(codec, msg, now)
            return
        if codec is None or codec.sender != P.BRIDGE:
            self.unknown_frames += 1
            return
        handler = self._handlers.get(codec.frame_id)
        if handler is None:
            # a command frame for axes this DAQ does not have (the CONTROL axis check
            # reports the mismatch): nothing to do with it
            self.unknown_frames += 1
            return
        if not codec.accepts(msg):
            self.malformed_frames += 1
            self._error(now, "malformed_frame", detail=min(len(msg.data), 255), frame_id=msg.arbitration_id)
            return
        handler(codec, msg.data, now)

    def _second_daq(self, codec, msg, now):
        """A DAQ-side frame this DAQ did not send (its own echoes never get here)."""
        self.foreign_daq_frames += 1
        if self._foreign_fault:
            return                      # once per enable: nothing more is sent
        self._foreign_fault = True
        self.last_error = (f"second DAQ on the bus: {codec.name} frame 0x{codec.frame_id:03x} "
                           "not sent by this DAQ")
        LOG.error("%s: %s; outputs 0 V", self.name, self.last_error)
        if not self.lockstep:
            self._advance_to(now)
        self._fault(now)
        self._error(now, "second_daq", detail=0, frame_id=codec.frame_id, force=True)

    def _on_sync(self, codec, data, now):
        sample = codec.decode(data)[0]
        if self.lockstep:
            if self._last_sample is not None:
                for _ in range((sample - self._last_sample) & 0xFF):
                    self._lockstep_period(now)
            self._t_plant = now
        else:
            self._advance_to(now)
        self._last_sample = sample
        counts = self.sc.counts(self.plant.q.tolist(), self._home)
        layout = self.layouts[self.fd]
        frames = layout.feedback_frames(counts, self.state, self._ilim_since_sync,
                                        not self._latched_since_sync, sample)
        for f in frames:
            self._send(f)
        self._ilim_since_sync = list(self._ilim_now)
        self._latched_since_sync = False
        self.syncs += 1

    def _on_command(self, codec, data, now):
        layout = self.layouts[codec.is_fd]
        group = layout.command_index.get(codec.frame_id)
        if group is None:
            # a frame for axes this DAQ does not have: the CONTROL axis check reports it
            return
        seq, codes = layout.decode_command(group, data)
        if self.state != P.DEV_ENABLED:
            return
        if seq != self._pending_seq or codec.is_fd != self._pending_fd:
            if self._pending:
                self.incomplete_sets += 1
            self._pending = {}
            self._pending_seq = seq
            self._pending_fd = codec.is_fd
        self._pending[group] = codes
        if len(self._pending) < len(layout.commands):
            return
        new = list(self._codes)
        for g, vals in self._pending.items():
            for a, c in zip(layout.commands[g].axes, vals):
                new[a] = c
        self._pending = {}
        self._pending_seq = -1
        if self._defer_latch and not self.lockstep:
            # Served inline, this runs in the thread that sent the set (the bridge's
            # command callback).  The latch is the same whenever it is computed: the
            # robot integrated under the old output up to ``now``, then the new one.
            # So it is left to the next frame or query (_flush), usually the next SYNC
            # in the bridge's loop thread, where the integrator's code is already hot.
            self._deferred = (now, new)
            return
        self._latch(now, new)

    def _latch(self, now, codes: list) -> None:
        """Latch a complete command set that arrived at ``now``."""
        if not self.lockstep:
            self._advance_to(now)
            if self.state != P.DEV_ENABLED:     # the plant may have failed meanwhile
                return
        self._codes = codes
        self._braked = False              # the first command set after enable releases the brakes
        self._update_output()
        self._last_cmd_time = now
        self._periods_since_cmd = 0
        self._latched_since_sync = True
        self.command_sets += 1

    def _flush(self) -> None:
        """Latch a deferred command set (under the lock, before anything else)."""
        d = self._deferred
        if d is not None:
            self._deferred = None
            self._latch(*d)

    def _on_control(self, codec, data, now):
        v = codec.decode_dict(data)
        if not self.lockstep:
            self._advance_to(now)
        period_us = v["period_us"]
        if not 100 <= period_us <= 60000 or (v["fd_layout"] and True not in self.layouts):
            self._error(now, "bad_control", detail=0, frame_id=codec.frame_id)
            self._send_status(now)
            return
        self.lockstep = bool(v["lockstep"])
        self.fd = bool(v["fd_layout"])
        self.period = period_us / 1e6
        self._t_plant = now
        if v["axes"] != self.n:
            self._error(now, "axes_mismatch", detail=self.n, frame_id=codec.frame_id)
            if self.state in (P.DEV_ENABLED, P.DEV_WATCHDOG):
                self.state = P.DEV_DISABLED
        elif v["enable"]:
            if self._plant_dead:
                self._error(now, "plant_failure", detail=0, frame_id=0)
            else:
                if self.state != P.DEV_ENABLED:
                    self._braked = self.holding_brake
                self.state = P.DEV_ENABLED
                self._foreign_fault = False
                self._codes = [0] * self.n
                self._pending = {}
                self._pending_seq = -1
                self._last_cmd_time = now
                self._periods_since_cmd = 0
        else:
            if self.state in (P.DEV_ENABLED, P.DEV_WATCHDOG):
                self.state = P.DEV_DISABLED
            self._codes = [0] * self.n
            self._last_sample = None        # a new run: the next SYNC does not advance
        self._update_output()
        self._send_status(now)

    def _on_estop(self, codec, data, now):
        if not self.lockstep:
            self._advance_to(now)
        if self.state != P.DEV_FAULT:
            self.state = P.DEV_ESTOP
        self._codes = [0] * self.n
        self._update_output()
        self.estops += 1
        self._send_status(now)

    def _on_heartbeat(self, codec, data, now):
        v = codec.decode(data)
        self.bridge_state = v[0]
        self.last_heartbeat = now

    # ------------------------------------------------------------------- plant
    def _lockstep_period(self, now):
        self._step(self.period)
        if self.state == P.DEV_ENABLED:
            self._periods_since_cmd += 1
            if self._periods_since_cmd > max(1, round(self.watchdog_timeout / self.period)):
                self._trip(now)

    def _advance_to(self, t):
        """Realtime: integrate the robot from its time to ``t`` under the present output."""
        h_total = t - self._t_plant
        if h_total <= 0:
            return
        chunks = max(1, math.ceil(h_total / self.period - 1e-9))
        h = h_total / chunks
        for _ in range(chunks):
            self._step(h)
        self._t_plant = t

    def _step(self, h):
        if self._plant_dead:
            return
        if self._braked:
            self.plant.qd = np.zeros(self.n)        # held at rest
            return
        try:
            self.plant.step(self._effort, h)
        except PlantError as exc:
            self._plant_dead = True
            self.plant_failures += 1
            self.last_error = str(exc)
            LOG.error("%s: %s", self.name, exc)
            self._fault(self._clock())
            self._error(self._clock(), "plant_failure", detail=0, frame_id=0)
            return
        if self._i2t_idle and not self._over_cont:
            return                      # every current within the continuous limit and no heat stored
        if self._budget.any() and self.state == P.DEV_ENABLED:
            current = self._effort / self._epa
            self._i2t = np.maximum(0.0, self._i2t + (current * current - self._i_cont ** 2) * h)
            self._i2t_idle = not self._i2t.any()
            folded = np.where(self._folded, self._i2t > 0.5 * self._budget, self._i2t >= self._budget)
            if np.any(folded != self._folded):
                self._folded = folded
                self._any_folded = bool(folded.any())
                self._update_output()

    def _update_output(self):
        if self.state == P.DEV_ENABLED:
            effort, ilim = self.sc.apply(self._codes)
            if self._any_folded:
                for i, cap in enumerate(self._cont_effort_list):
                    if self._folded[i] and abs(effort[i]) > cap:
                        effort[i] = min(max(effort[i], -cap), cap)
                        ilim[i] = True
            ilim = tuple(ilim) if True in ilim else self._no_ilim
        else:
            effort = [0.0] * self.n
            ilim = self._no_ilim
        self._effort_list = effort
        self._effort = np.array(effort)
        self._over_cont = any(abs(e) > c for e, c in zip(effort, self._cont_effort_list))
        self._ilim_now = ilim
        if ilim is not self._no_ilim:
            for i, lim in enumerate(ilim):
                if lim:
                    self._ilim_since_sync[i] = True
                    self._ilim_since_status[i] = True

    @property
    def folded(self) -> np.ndarray:
        """Axes whose amplifier is in I^2 t fold-back (limited to continuous current)."""
        with self._lock:
            self._flush()
            return self._folded.copy()

    # ---------------------------------------------------------- safety, status
    def _check_watchdog(self, now):
        if self.lockstep or self.state != P.DEV_ENABLED:
            return
        if now - self._last_cmd_time > self.watchdog_timeout:
            self._advance_to(self._last_cmd_time + self.watchdog_timeout)
            self._trip(now)

    def _trip(self, now):
        self.state = P.DEV_WATCHDOG
        self._codes = [0] * self.n
        self._update_output()
        self.watchdog_trips += 1
        LOG.warning("%s: watchdog: no command for %.3f s, outputs 0 V", self.name, self.watchdog_timeout)
        self._error(now, "watchdog", detail=0, frame_id=0)

    def _fault(self, now):
        self.state = P.DEV_FAULT
        self._codes = [0] * self.n
        self._update_output()

    def _error(self, now, code: str, detail: int, frame_id: int, force: bool = False):
        if now - self._last_error_time < 1e-3 and not force:
            return                      # at most one error frame per millisecond
        self._last_error_time = now
        self.errors_sent += 1
        self._send(P.DEVICE_ERROR.frame([P.ERROR_CODES[code], detail & 0xFF, frame_id & 0xFFFF]))

    def _status_if_due(self, now):
        if now - self._last_status >= self.status_period:
            self._send_status(now)

    def _send_status(self, now):
        self._flush()
        self._last_status = now
        mask = 0
        for i, lim in enumerate(self._ilim_since_status[:8]):
            if lim:
                mask |= 1 << i
        self._ilim_since_status = list(self._ilim_now)
        rx_errors = (self.malformed_frames + self.unknown_frames + self.foreign_daq_frames) & 0xFFFF
        self._send(P.DEVICE_STATUS.frame([self.state, 1, int(self.lockstep), int(self.fd), self.n,
                                          self.watchdog_trips & 0xFFFF, rx_errors, mask]))

    def _send(self, msg):
        try:
            self.transport.send(msg)
        except TransportError as exc:
            self.send_errors += 1
            self.last_error = str(exc)

    # ------------------------------------------------------------------ thread
    def run(self, stop: threading.Event, poll_interval: float = 0.001, priority: int = 0) -> None:
        """Serve the bus until ``stop`` is set or the transport is shut down.

        ``priority`` > 0: SCHED_FIFO for the serving thread (the emulated hardware
        must answer a SYNC within the period, like the real DAQ does)."""
        if threading.current_thread() is not threading.main_thread():
            name_thread("sim_device")
        reduce_timer_slack()
        self.scheduling = set_realtime_priority(priority)
        if self.scheduling.startswith("normal ("):
            LOG.warning("%s: %s; serving with normal scheduling (expect late answers on a busy machine)",
                        self.name, self.scheduling)
        while not stop.is_set():
            try:
                msg = self.transport.recv(poll_interval)
            except TransportError:
                if self.transport.closed:
                    break
                self.bus_errors += 1
                time.sleep(poll_interval)
                continue
            now = self._clock()
            if msg is not None:
                self.handle(msg, now)
            else:
                self.poll(now)

    def start(self, priority: int = 0) -> "EmulatedDevice":
        """Serve the bus from a thread of its own (``priority``: see :meth:`run`)."""
        if self._thread is None:
            self._stop.clear()
            self._thread = threading.Thread(target=self.run, args=(self._stop, 0.001, priority), name=self.name,
                                            daemon=True)
            self._thread.start()
        return self

    def serve_inline(self, link) -> "EmulatedDevice":
        """Answer the frames of a :class:`hw_bridge.simlink.SimLink` in the threads that
        send them (no serving thread; ``transport`` must be the link's DAQ end).

        Frame-driven work then costs no thread hand-off.  The time-driven work (the
        watchdog, the 10 Hz DEVICE_STATUS) runs at every frame as before and, for the
        times no frame arrives, from a housekeeping thread that wakes only when
        something falls due.  A watchdog trip noticed late is exact all the same: the
        plant is integrated under the old output up to the trip time
        (:meth:`_check_watchdog`), and with zero output from there."""
        if self._thread is None:
            self._stop.clear()
            self._link = link
            self._defer_latch = True
            link.serve(self.handle)
            self._thread = threading.Thread(target=self._housekeeping, args=(self._stop,),
                                            name=f"{self.name} housekeeping", daemon=True)
            self._thread.start()
        return self

    def _next_due(self, now: float) -> float:
        """Seconds until the next time-driven event (status frame, watchdog trip)."""
        with self._lock:
            self._flush()
            due = self._last_status + self.status_period
            if self.state == P.DEV_ENABLED and not self.lockstep:
                due = min(due, self._last_cmd_time + self.watchdog_timeout)
        return due - now

    def _housekeeping(self, stop: threading.Event) -> None:
        name_thread("sim_device_hk")
        while True:
            # at least 1 ms: a running bridge keeps moving the due times (each frame
            # does the same checks), so this thread mostly wakes to find nothing due
            try:
                delay = self._next_due(self._clock())
            except Exception:  # noqa: BLE001 - counted; poll() below reports it too
                self.internal_errors += 1
                LOG.exception("%s: internal error in housekeeping", self.name)
                delay = self.status_period
            if stop.wait(min(max(delay, 1e-3), self.status_period)):
                break
            self.poll()

    def stop(self, shutdown_transport: bool = True) -> None:
        """Stop the thread (if started) and shut the transport down; safe twice.
        Served inline, the link stops calling this DAQ (its frames are then lost)."""
        self._stop.set()
        link = getattr(self, "_link", None)
        if link is not None:
            link.serve(None)
            self._link = None
        if self._thread is not None:
            self._thread.join(timeout=2.0)
            self._thread = None
        if shutdown_transport:
            self.transport.shutdown()


def device_from_description(desc, transport: Transport, *, initial_q=None, **kwargs) -> EmulatedDevice:
    """The emulated hardware of a robot description (``robot_models.description``):
    its true signal chain, its plant (friction, ``simulation.substeps`` and
    ``coulomb_smoothing``), counters reading 0 at ``model.home()``."""
    if desc.chain is None:
        raise ValueError(f"robot {desc.name!r}: the description has no actuators/daq section")
    sim = desc.simulation
    q0 = desc.initial_q if initial_q is None else np.asarray(initial_q, dtype=float)
    smooth = float(sim.get("coulomb_smoothing", 0.005))
    substeps = int(sim.get("substeps", 2))
    plant = Plant(desc.model, q0, coulomb_smoothing=smooth, substeps=substeps)
    # compile the plant's integrator now, not inside the first frame handler
    Plant(desc.model, q0, coulomb_smoothing=smooth, substeps=substeps).step(np.zeros(desc.model.n), 1e-4)
    return EmulatedDevice(desc.chain, plant, desc.model.home(), transport, name=f"sim_device[{desc.name}]",
                          **kwargs)
