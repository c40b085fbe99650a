"""CAN transports: any python-can interface behind one small, thread-safe wrapper.

``open_bus(interface, channel, bitrate, fd, data_bitrate, options)`` opens a bus
the way the interface wants it (a registry of per-interface openers; every
interface python-can knows works through the default opener) and returns a
:class:`Transport`:

* ``send`` is serialised by a lock (the bridge sends from its loop thread and from
  the subscription callback); ``recv`` is meant for one reader thread;
* python-can errors become :class:`TransportError` (a ``can.CanError``), so callers
  handle one exception type and never crash on a bus problem;
* counters for diagnostics: frames sent / received, send and receive errors,
  error frames, own echoes, and the bus time of the frames seen (worst-case
  stuffing, for the measured bus load);
* **own echoes are dropped**: some interfaces hand a bus its own frames back
  (``udp_multicast`` always, whatever ``receive_own_messages`` says; socketcan and
  ``virtual`` with ``receive_own_messages``; some USB adapters).  On a bus that
  echoes, ``recv`` never returns a frame that is the echo of one this transport
  sent: each sent frame is remembered (id, flags and data) and the first identical
  frame received within ``echo_window`` of it is taken for its echo, counted in
  ``own_echoes`` and skipped.  The window is measured from the last moment the
  receive queue was seen empty, not from when the frame is read, so an echo read
  late because the reader was busy is still recognised.  Each sent frame absorbs at
  most one received frame, so a foreign frame identical to one of ours leaves our
  own echo unmatched: the caller sees a foreign frame either way.  Whether a bus
  echoes (``echo``) is known for ``udp_multicast`` (yes), and for ``virtual`` and
  socketcan (as ``receive_own_messages``); for any other interface it is learnt
  from the first :data:`ECHO_PROBE` frames sent (echoing if at least half of them
  came back), and on a bus that does not echo nothing is taken for an echo.
  (``msg.is_rx`` cannot tell: socketcan clears it for every frame sent on this host,
  the emulator's too, and ``udp_multicast`` does not carry it.)  So what the caller
  receives is not its own, and a frame with an identifier only the caller sends
  means a second transmitter on the bus;
* ``shutdown()`` is safe to call twice; the transport is a context manager, like
  python-can's ``BusABC``.

The ``virtual`` interface is in-process only (its channels live in a module-level dict): the ``sim`` backend
and the tests put the bridge and the emulated DAQ on one virtual channel.
"""
from __future__ import annotations

import collections
import threading
import time
from typing import Callable

import can
from can.bus import BusState

from .protocol import wire_time


#: s: a received frame identical to one sent at most this long before the receive queue
#: was last seen empty is that frame's echo (loopback and USB adapters echo within ~1 ms)
ECHO_WINDOW = 0.05
#: frames remembered for echo matching at most (the oldest are forgotten first): 4 s of
#: the Hexapod's traffic, more than any backlog the reader leaves (RX_BUDGET frames a tick)
ECHO_MEMORY = 16384
#: frames sent before a bus of unknown echo behaviour is judged by how many came back
ECHO_PROBE = 32


def echoes(interface: str, options: dict) -> bool | None:
    """Does ``interface`` hand a bus its own frames back?  None: unknown (learnt)."""
    if interface == "udp_multicast":
        return True                      # always; receive_own_messages=True is refused
    if "receive_own_messages" in options:
        return bool(options["receive_own_messages"])
    if interface in ("virtual", "socketcan"):
        return False
    return None


class TransportError(can.CanError):
    """A send or receive failed (bus off, interface gone, closed transport...)."""


def parse_options(text: str) -> dict:
    """``"key=value,key=value"`` -> dict of extra python-can bus arguments.

    Values become int, float or bool where they read as one (``true``/``false``),
    else stay strings.  Raises ValueError naming the bad item."""
    out: dict = {}
    text = (text or "").strip()
    if not text:
        return out
    for item in text.split(","):
        item = item.strip()
        if not item:
            continue
        if "=" not in item:
            raise ValueError(f"expected key=value, got {item!r}")
        key, value = (s.strip() for s in item.split("=", 1))
        if not key.isidentifier():
            raise ValueError(f"invalid key {key!r}")
        low = value.lower()
        if low in ("true", "false"):
            out[key] = low == "true"
            continue
        for conv in (int, float):
            try:
                out[key] = conv(value)
                break
            except ValueError:
                pass
        else:
            out[key] = value
    return out


def _open_default(interface: str, channel: str, bitrate: int, fd: bool, data_bitrate: int,
                  options: dict) -> can.BusABC:
    kwargs = dict(interface=interface, channel=channel, bitrate=bitrate, fd=fd, **options)
    if fd:
        kwargs.setdefault("data_bitrate", data_bitrate)
    return can.Bus(**kwargs)


def _open_virtual(interface, channel, bitrate, fd, data_bitrate, options) -> can.BusABC:
    from can.bus import CanProtocol
    kwargs = dict(receive_own_messages=False, protocol=CanProtocol.CAN_FD if fd else CanProtocol.CAN_20)
    kwargs.update(options)
    return can.Bus(interface="virtual", channel=channel, **kwargs)


def _open_socketcan(interface, channel, bitrate, fd, data_bitrate, options) -> can.BusABC:
    # SocketCAN's bit rate is set with `ip link`; python-can ignores it there.
    return can.Bus(interface="socketcan", channel=channel, fd=fd, **options)


#: interface name -> opener(interface, channel, bitrate, fd, data_bitrate, options)
OPENERS: dict[str, Callable[..., can.BusABC]] = {
    "virtual": _open_virtual,
    "socketcan": _open_socketcan,
}


def register_interface(name: str, opener: Callable[..., can.BusABC]) -> None:
    """Add or replace the opener of an interface name (e.g. a test double)."""
    OPENERS[name] = opener


def open_bus(interface: str, channel: str, bitrate: int = 1_000_000, fd: bool = False,
             data_bitrate: int = 2_000_000, options: dict | None = None, name: str = "") -> "Transport":
    """Open ``interface``/``channel`` (any python-can interface) as a :class:`Transport`.

    Raises :class:`TransportError` when the interface cannot be opened (unknown
    interface, missing driver, no such channel)."""
    opener = OPENERS.get(interface, _open_default)
    try:
        bus = opener(interface, channel, int(bitrate), bool(fd), int(data_bitrate), dict(options or {}))
    except (can.CanError, OSError, ValueError, TypeError, ImportError, NotImplementedError) as exc:
        raise TransportError(f"cannot open CAN interface {interface!r} channel {channel!r}: {exc}") from exc
    return Transport(bus, fd=fd, bitrate=bitrate, data_bitrate=data_bitrate,
                     name=name or f"{interface}:{channel}", echo=echoes(interface, dict(options or {})))


class Transport:
    """A python-can bus with a send lock, error translation and counters."""

    def __init__(self, bus: can.BusABC, fd: bool = False, bitrate: float = 1_000_000,
                 data_bitrate: float = 2_000_000, name: str = "", echo: bool | None = None,
                 echo_window: float = ECHO_WINDOW):
        self.bus = bus
        self.fd = bool(fd)
        self.bitrate = float(bitrate)
        self.data_bitrate = float(data_bitrate)
        self.name = name or str(getattr(bus, "channel_info", "can"))
        self._send_lock = threading.Lock()
        self._closed = False
        self.frames_sent = 0
        self.frames_received = 0
        self.send_errors = 0
        self.recv_errors = 0
        self.error_frames = 0
        self.own_echoes = 0
        self.busy_time = 0.0          # s of bus time of the frames sent and received (echoes not again)
        self._wire: dict = {}         # (fd, length, extended) -> bus time of such a frame
        self.opened_at = time.monotonic()
        self.last_error = ""
        # echo matching: frame key -> send times (ns) not yet matched, oldest first, and
        # all (time, key) in send order for forgetting them; under its own lock because
        # the senders and the reader are different threads
        # does the bus echo its own frames: True, False, None = not known yet (learnt); a
        # bus class may say (``echoes_own_frames``, e.g. hw_bridge.simlink's: no)
        self.echo = echo if echo is not None else getattr(bus, "echoes_own_frames", None)
        self._probe_matched = 0
        self._probe_until_ns = None
        self._echo_window_ns = int(echo_window * 1e9)
        self._echo_lock = threading.Lock()
        self._pending: dict = {}
        self._pending_order: collections.deque = collections.deque()
        self._rx_idle_ns = time.monotonic_ns()    # the receive queue was last seen empty then

    # ----------------------------------------------------------------- traffic
    def send(self, msg: can.Message, timeout: float | None = 0.01) -> None:
        if self._closed:
            self.send_errors += 1
            raise TransportError(f"{self.name}: transport is shut down")
        with self._send_lock:
            # remembered before it goes out: its echo may be received before send() returns
            key = self._remember(msg)
            try:
                self.bus.send(msg, timeout)
            except (can.CanError, OSError, ValueError) as exc:
                self._forget(key)
                self.send_errors += 1
                self.last_error = f"send: {exc}"
                raise TransportError(f"{self.name}: send failed: {exc}") from exc
            self.frames_sent += 1
            self.busy_time += self._wire_time(msg)

    def recv(self, timeout: float | None) -> can.Message | None:
        """Next message that is not an echo of our own, or None on timeout.  Error frames
        are returned (and counted); own echoes are counted and skipped (at most one per
        frame sent, so skipping them is bounded work)."""
        if self._closed:
            raise TransportError(f"{self.name}: transport is shut down")
        deadline = None if timeout is None else time.monotonic() + max(timeout, 0.0)
        while True:
            try:
                msg = self.bus.recv(timeout)
            except (can.CanError, OSError, ValueError) as exc:
                self.recv_errors += 1
                self.last_error = f"recv: {exc}"
                raise TransportError(f"{self.name}: receive failed: {exc}") from exc
            if msg is None:
                self._rx_idle_ns = time.monotonic_ns()
                if self.echo is None and self._probe_until_ns is not None and self._rx_idle_ns > self._probe_until_ns:
                    self._judge_echo()
                return None
            self.frames_received += 1
            if msg.is_error_frame:
                self.error_frames += 1
                return msg
            if not (self._pending and self._is_echo(msg)):
                self.busy_time += self._wire_time(msg)
                return msg
            self.own_echoes += 1
            if deadline is not None:
                timeout = max(0.0, deadline - time.monotonic())

    # ------------------------------------------------------------- own echoes
    @staticmethod
    def _key(msg: can.Message) -> tuple:
        return (msg.arbitration_id, msg.is_extended_id, msg.is_remote_frame, msg.is_fd, bytes(msg.data))

    def _remember(self, msg: can.Message) -> tuple | None:
        if self.echo is False:
            return None
        key = self._key(msg)
        t = time.monotonic_ns()
        if self.echo is None and self.frames_sent + 1 == ECHO_PROBE:
            self._probe_until_ns = t + self._echo_window_ns
        with self._echo_lock:
            self._expire()
            times = self._pending.get(key)
            if times is None:
                times = self._pending[key] = collections.deque()
            times.append(t)
            self._pending_order.append((t, key))
        return key

    def _forget(self, key: tuple | None) -> None:
        """The frame last remembered under ``key`` did not go out."""
        if key is None:
            return
        with self._echo_lock:
            times = self._pending.get(key)
            if times:
                times.pop()
                if not times:
                    del self._pending[key]

    def _expire(self) -> None:
        """Forget frames whose echo can no longer come (under the echo lock)."""
        order = self._pending_order
        horizon = self._rx_idle_ns - self._echo_window_ns
        while order and (order[0][0] < horizon or len(order) > ECHO_MEMORY):
            t, key = order.popleft()
            times = self._pending.get(key)
            if times and times[0] <= t:         # not matched yet (a matched one left already)
                times.popleft()
                if not times:
                    del self._pending[key]

    def _is_echo(self, msg: can.Message) -> bool:
        key = self._key(msg)
        with self._echo_lock:
            self._expire()
            times = self._pending.get(key)
            if not times:
                return False
            times.popleft()
            if not times:
                del self._pending[key]
            if self.echo is None:
                self._probe_matched += 1
            return True

    def _judge_echo(self) -> None:
        """Unknown interface: echoing if half of what was sent so far came back."""
        with self._echo_lock:
            self.echo = self._probe_matched * 2 >= max(self.frames_sent, 1)
            if not self.echo:
                self._pending.clear()
                self._pending_order.clear()

    @property
    def echo_mode(self) -> str:
        return {True: "echoes", False: "no echo", None: "learning"}[self.echo]

    def _wire_time(self, msg: can.Message) -> float:
        key = (msg.is_fd, len(msg.data), msg.is_extended_id)
        t = self._wire.get(key)
        if t is None:
            t = wire_time(msg, self.bitrate, self.data_bitrate)
            if len(self._wire) < 256:
                self._wire[key] = t
        return t

    @property
    def state(self) -> str:
        """'active', 'passive', 'error' (bus off) or 'unknown'."""
        try:
            st = self.bus.state
        except Exception:  # noqa: BLE001 - some interfaces raise anything here
            return "unknown"
        return {BusState.ACTIVE: "active", BusState.PASSIVE: "passive", BusState.ERROR: "error"}.get(st, "unknown")

    @property
    def closed(self) -> bool:
        return self._closed

    def counters(self) -> dict:
        return {"frames_sent": self.frames_sent, "frames_received": self.frames_received,
                "send_errors": self.send_errors, "recv_errors": self.recv_errors,
                "error_frames": self.error_frames, "own_echoes": self.own_echoes, "echo": self.echo_mode}

    # ---------------------------------------------------------------- lifetime
    def shutdown(self) -> None:
        """Close the bus; safe to call more than once and from any thread."""
        with self._send_lock:
            if self._closed:
                return
            self._closed = True
        try:
            self.bus.shutdown()
        except (can.CanError, OSError):
            pass

    def __enter__(self) -> "Transport":
        return self

    def __exit__(self, *exc) -> None:
        self.shutdown()

    def __repr__(self) -> str:
        return f"Transport({self.name!r}, fd={self.fd}, closed={self._closed})"
