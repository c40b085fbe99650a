"""Scheduling of the 1 kHz threads (the bridge's loop, the emulator's, and the nodes'
``realtime_priority``); ROS-free, shared by pose_control and hw_bridge.

Linux only, best effort: each call reports what it achieved instead of raising,
so that a bridge without the privilege still runs (with normal scheduling and a
warning), as ros2_control's controller manager does.

* :func:`reduce_timer_slack` - 1 ns timer slack for the calling thread: a
  ``time.sleep`` then overshoots by ~10 us instead of the default 50-80 us
  (measured on this project's 2-core machines).
* :func:`name_thread` - the kernel's name of the calling thread (``top -H``,
  ``ps -L``, ``/proc/PID/task/*/comm``), so that per-thread CPU use can be read.
* :func:`set_realtime_priority` - SCHED_FIFO for the calling thread.  Needs
  CAP_SYS_NICE or an rtprio limit (``/etc/security/limits.conf``:
  ``@realtime - rtprio 99``).  Measured on a loaded 2-core machine (load 3, other
  processes CPU-bound): ticks skipped for lateness fell from 6 % to 0.4 %.
* :func:`cpu_jiffies`, :func:`steal_percent` - the CPU time the hypervisor took from
  this VM (/proc/stat "steal") over an interval: on this project's VMs it decides how
  many deadlines anything can keep (docs/PERFORMANCE.md).
* :func:`raise_other_threads` - SCHED_FIFO for every thread of the process that
  still has normal scheduling (the rclpy executor, the DDS threads).  Why: the
  loop thread needs the GIL after each wake-up; when a normal-priority thread of
  the same process holds it (a command callback) and another process preempts
  that thread, the FIFO loop waits as long as that thread is kept off the CPU -
  a priority inversion.  Measured (docs/PERFORMANCE.md): loop thread FIFO 50
  alone missed 1.1-3.7 % of deadlines in 20-30 s stack runs, with the rest of the
  bridge process at FIFO 45 0.2-1.8 %.
"""
from __future__ import annotations

import ctypes
import gc
import os

_PR_SET_NAME = 15
_PR_SET_TIMERSLACK = 29


def reduce_timer_slack() -> bool:
    try:
        libc = ctypes.CDLL(None, use_errno=True)
        return libc.prctl(_PR_SET_TIMERSLACK, 1, 0, 0, 0) == 0
    except (OSError, AttributeError):
        return False


def name_thread(name: str) -> bool:
    """Set the calling thread's kernel name (at most 15 bytes are kept)."""
    try:
        libc = ctypes.CDLL(None, use_errno=True)
        return libc.prctl(_PR_SET_NAME, ctypes.c_char_p(name.encode()[:15]), 0, 0, 0) == 0
    except (OSError, AttributeError):
        return False


def set_realtime_priority(priority: int) -> str:
    """SCHED_FIFO at ``priority`` (1..99) for the calling thread; 0 leaves it alone.

    Returns a description of the scheduling now in force, e.g. ``"SCHED_FIFO 50"``
    or ``"normal (SCHED_FIFO 50 not permitted: ...)"``."""
    if priority <= 0:
        return "normal"
    try:
        os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(int(priority)))
    except (OSError, AttributeError, ValueError) as exc:
        return f"normal (SCHED_FIFO {priority} not permitted: {exc})"
    return f"SCHED_FIFO {priority}"


def raise_other_threads(priority: int) -> str:
    """SCHED_FIFO at ``priority`` for every thread of this process that has normal
    scheduling now (threads already FIFO, such as the loop thread, keep theirs).

    Threads the raised ones create later inherit the policy (the pthread default).
    Returns what was done, e.g. ``"SCHED_FIFO 45 (7 threads)"``, ``"normal"`` for
    ``priority`` 0, or ``"normal (...not permitted...)"``."""
    if priority <= 0:
        return "normal"
    try:
        tids = sorted(int(t) for t in os.listdir("/proc/self/task"))
    except OSError as exc:
        return f"normal (cannot list this process's threads: {exc})"
    raised = 0
    for tid in tids:
        try:
            if os.sched_getscheduler(tid) != os.SCHED_OTHER:
                continue
            os.sched_setscheduler(tid, os.SCHED_FIFO, os.sched_param(int(priority)))
            raised += 1
        except ProcessLookupError:
            continue                        # the thread ended meanwhile
        except (OSError, AttributeError, ValueError) as exc:
            return (f"normal (SCHED_FIFO {priority} not permitted: {exc})" if raised == 0 else
                    f"SCHED_FIFO {priority} for {raised} threads, then failed: {exc}")
    return f"SCHED_FIFO {priority} ({raised} threads)"


def lower_all_threads() -> int:
    """Normal scheduling for every thread of this process (the end of a run: a thread that
    spins while the process shuts down must not keep the others of its FIFO priority off
    the CPU); returns how many threads were lowered."""
    lowered = 0
    try:
        tids = [int(t) for t in os.listdir("/proc/self/task")]
    except OSError:
        return 0
    for tid in tids:
        try:
            if os.sched_getscheduler(tid) != os.SCHED_OTHER:
                os.sched_setscheduler(tid, os.SCHED_OTHER, os.sched_param(0))
                lowered += 1
        except (OSError, AttributeError):
            continue
    return lowered


def cpu_jiffies() -> tuple[int, int]:
    """(steal, total) jiffies of all CPUs since boot, from /proc/stat ((0, 0) elsewhere)."""
    try:
        with open("/proc/stat", encoding="ascii") as fh:
            fields = [int(x) for x in fh.readline().split()[1:]]
    except (OSError, ValueError):
        return 0, 0
    return fields[7], sum(fields[:8])


def steal_percent(before: tuple[int, int], after: tuple[int, int]) -> float:
    """Percent of all CPU time between two :func:`cpu_jiffies` readings that was stolen."""
    return round(100.0 * (after[0] - before[0]) / max(after[1] - before[1], 1), 2)


def freeze_start_up_objects(collect: bool = False) -> bool:
    """``gc.freeze()`` (after a ``gc.collect()`` with ``collect``, which only a process
    whose loop does not run yet can afford): the objects that exist now are never
    scanned again.  ``ROS_PLUMBING_GC_FREEZE=0`` in the environment leaves the collector
    as Python has it (only to measure what the freeze buys: docs/PERFORMANCE.md).
    Returns whether it froze."""
    if os.environ.get("ROS_PLUMBING_GC_FREEZE", "1") == "0":
        return False
    if collect:
        gc.collect()
    gc.freeze()
    return True
