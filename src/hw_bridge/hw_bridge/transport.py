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
  error frames, and the bus time of the frames seen (worst-case stuffing, for the
  measured bus load);
* ``shutdown()`` is safe to call twice; the transport is a context manager, like
  python-can's ``BusABC``.

The ``virtual`` interface is in-process only (its channels live in a module-level dict): the ``sim`` backend
and the tests put the bridge and the emulated DAQ on one virtual channel.
"""
from __future__ import annotations

import threading
import time
from typing import Callable

import can
from can.bus import BusState

from .protocol import wire_time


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
                     name=name or f"{interface}:{channel}")


class Transport:
    """A python-can bus with a send lock, error translation and counters."""

    def __init__(self, bus: can.BusABC, fd: bool = False, bitrate: float = 1_000_000,
                 data_bitrate: float = 2_000_000, name: str = ""):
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
        self.busy_time = 0.0          # s of bus time of the frames sent and received
        self._wire: dict = {}         # (fd, length, extended) -> bus time of such a frame
        self.opened_at = time.monotonic()
        self.last_error = ""

    # ----------------------------------------------------------------- traffic
    def send(self, msg: can.Message, timeout: float | None = 0.01) -> None:
        if self._closed:
            self.send_errors += 1
            raise TransportError(f"{self.name}: transport is shut down")
        with self._send_lock:
            try:
                self.bus.send(msg, timeout)
            except (can.CanError, OSError, ValueError) as exc:
                self.send_errors += 1
                self.last_error = f"send: {exc}"
                raise TransportError(f"{self.name}: send failed: {exc}") from exc
            self.frames_sent += 1
            self.busy_time += self._wire_time(msg)

    def recv(self, timeout: float | None) -> can.Message | None:
        """Next message or None on timeout.  Error frames are returned (and counted)."""
        if self._closed:
            raise TransportError(f"{self.name}: transport is shut down")
        try:
            msg = self.bus.recv(timeout)
        except (can.CanError, OSError, ValueError) as exc:
            self.recv_errors += 1
            self.last_error = f"recv: {exc}"
            raise TransportError(f"{self.name}: receive failed: {exc}") from exc
        if msg is not None:
            self.frames_received += 1
            if msg.is_error_frame:
                self.error_frames += 1
            else:
                self.busy_time += self._wire_time(msg)
        return msg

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
                "error_frames": self.error_frames}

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
