"""A process end that needs no Python: a POSIX timer whose expiry calls ``_exit(code)``.

Why: at the stop of a node, rclpy's ``destroy_node`` at times never returns (1 in ~60
stops on this VM; CI 2026-12-22: the trajectory node's stack, printed by
node_main.STOP_DUMP_S, ended in ``Node.destroy_node`` -> ``destroy_when_not_in_use``,
and nothing ran for the 12 s until the test killed it).  The call is a C++ binding that
keeps the GIL while it blocks on a lock, so no Python thread can run any more: a
watchdog thread's ``Event.wait(timeout)`` times out but never gets the GIL back to act.
What still runs is C: faulthandler's own thread (it prints the stacks) and a thread of
libc's.  :class:`ExitTimer` arms ``timer_create(CLOCK_MONOTONIC, SIGEV_THREAD)`` with
libc's ``_exit`` as the notify function and ``code`` as its argument (``union sigval``
is passed by value, in the first integer register, where ``_exit`` reads its ``int``:
x86-64 and aarch64 Linux), so on expiry libc starts a thread that ends the process
with ``code`` -- no interpreter, no GIL.  :meth:`ExitTimer.cancel` (``timer_delete``)
disarms it.  Linux with glibc (timer_create in libc since 2.34, librt before).
"""
from __future__ import annotations

import ctypes
import ctypes.util
import math

_CLOCK_MONOTONIC = 1
_SIGEV_THREAD = 2


class _SigEvent(ctypes.Structure):
    """``struct sigevent`` of glibc on 64-bit Linux (64 bytes) for SIGEV_THREAD."""
    _fields_ = [("sigev_value", ctypes.c_void_p), ("sigev_signo", ctypes.c_int), ("sigev_notify", ctypes.c_int),
                ("sigev_notify_function", ctypes.c_void_p), ("sigev_notify_attributes", ctypes.c_void_p),
                ("_pad", ctypes.c_int * 8)]


class _TimeSpec(ctypes.Structure):
    _fields_ = [("tv_sec", ctypes.c_long), ("tv_nsec", ctypes.c_long)]


class _ITimerSpec(ctypes.Structure):
    _fields_ = [("it_interval", _TimeSpec), ("it_value", _TimeSpec)]


def _timer_library() -> ctypes.CDLL:
    libc = ctypes.CDLL(None, use_errno=True)
    if hasattr(libc, "timer_create"):
        return libc
    return ctypes.CDLL(ctypes.util.find_library("rt"), use_errno=True)   # glibc < 2.34


class ExitTimer:
    """In ``seconds`` the process ends with exit code ``code`` (0..255), whatever Python
    does meanwhile, unless :meth:`cancel` came first.  OSError if the timer cannot be
    armed (the caller then has no such guard and says so)."""

    def __init__(self, seconds: float, code: int = 0):
        if not (seconds > 0 and math.isfinite(seconds)) or not 0 <= int(code) <= 255:
            raise ValueError(f"ExitTimer: seconds must be > 0 and finite, code 0..255 (got {seconds!r}, {code!r})")
        assert ctypes.sizeof(_SigEvent) == 64 and ctypes.sizeof(ctypes.c_void_p) == 8, "64-bit Linux only"
        self._lib = lib = _timer_library()
        libc = ctypes.CDLL(None)
        self._event = _SigEvent(sigev_value=int(code) or None, sigev_notify=_SIGEV_THREAD,
                                sigev_notify_function=ctypes.cast(libc._exit, ctypes.c_void_p).value)
        self._timer = ctypes.c_void_p()
        if lib.timer_create(_CLOCK_MONOTONIC, ctypes.byref(self._event), ctypes.byref(self._timer)) != 0:
            raise OSError(ctypes.get_errno(), "timer_create failed")
        whole = int(seconds)
        spec = _ITimerSpec(it_value=_TimeSpec(whole, int(round((seconds - whole) * 1e9))))
        if lib.timer_settime(self._timer, 0, ctypes.byref(spec), None) != 0:
            err = ctypes.get_errno()
            lib.timer_delete(self._timer)
            raise OSError(err, "timer_settime failed")
        self.armed = True

    def cancel(self) -> None:
        """Disarm the timer (the process goes on)."""
        if self.armed:
            self._lib.timer_delete(self._timer)
            self.armed = False
