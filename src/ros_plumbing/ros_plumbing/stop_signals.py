"""SIGINT / SIGTERM as a stop request, never as an exception (ROS-free, imports nothing heavy).

Python's default SIGINT handler raises KeyboardInterrupt wherever the main thread is.
Inside a callback that rclpy's C++ executor called (pybind11) that exception cannot
be handled: the process aborts ("terminate called after throwing an instance of
'pybind11::error_already_set'", exit code -6), and during the imports of a node
(numpy, numba, rclpy: seconds) it kills the process with a traceback (-2).  A Ctrl-C
of ``ros2 launch`` signals the whole process group, so every node sees it at whatever
point it is.

:func:`install` replaces both handlers by one that only records the request and calls
the registered callbacks (``node_main.run`` completes its stop future there).  A node
process installs it as its first statement (before its heavy imports) and keeps it to
the end: a second signal during the shutdown is recorded too and raises nothing.
"""
from __future__ import annotations

import signal

SIGNALS = (signal.SIGINT, signal.SIGTERM)
_requested: list[int] = []
_callbacks: list = []


def _handler(signum, frame) -> None:
    _requested.append(signum)
    for cb in tuple(_callbacks):
        try:
            cb(signum)
        except Exception:  # noqa: BLE001 - nothing may escape from a signal handler
            pass


def install() -> None:
    """Take over SIGINT and SIGTERM (main thread only; idempotent)."""
    for s in SIGNALS:
        if signal.getsignal(s) is not _handler:
            signal.signal(s, _handler)


def installed() -> bool:
    return all(signal.getsignal(s) is _handler for s in SIGNALS)


def requested() -> int | None:
    """The first stop signal received since :func:`install`, or None."""
    return _requested[0] if _requested else None


def on_stop(callback) -> None:
    """Call ``callback(signum)`` on a stop signal (at once if one was already received)."""
    _callbacks.append(callback)
    if _requested:
        callback(_requested[0])


def remove(callback) -> None:
    if callback in _callbacks:
        _callbacks.remove(callback)
