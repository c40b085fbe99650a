"""A loop's long gaps and what its process was doing meanwhile (ROS-free).

A 1 kHz Python loop can be stopped by its own process as well as by the machine:
a garbage collection holds the GIL for every thread (a full collection of a process
that imported the stack took ~37 ms here before ``gc.freeze()``), a numba compilation
runs for 0.3-12 s, a C call of another thread may keep the GIL; or the process is not
scheduled at all (other processes, the hypervisor: /proc/stat "steal").

* :class:`ProcessActivity` (one per process: :func:`activity`) records every garbage
  collection (``gc.callbacks``: generation, start, end) and every numba compilation
  (``numba.core.event``: the function, start, end; and the time numba's compiler lock
  was held, which cache loads take too), in small rings, with per-generation counts.
  :meth:`ProcessActivity.mark_started` splits the compilations into start-up and
  after start-up: after it, none should happen (a kernel compiled on its first call
  mid-run stops the process for as long as the compilation takes).
* :class:`StallTracker` - the loop calls :meth:`StallTracker.tick` at the start of
  each period.  Every gap between two ticks goes into a histogram; a gap of at least
  ``threshold_ms`` is kept (the ``keep`` longest) with what overlapped it: the
  collections and compilations, what the process's other threads and the loop
  thread itself were executing (sampled by a watcher thread while the loop was late),
  the CPU time the loop thread and the whole process got during the gap, and the
  CPU time the hypervisor took from the machine.  From these :func:`verdict` names
  the likely cause.  :meth:`StallTracker.summary` is a plain dict for /diagnostics.

Cost on the loop's path: one ``process_time_ns`` call and a few comparisons per tick;
the watcher wakes every ``watch_period_ms`` (10 ms) and reads frames only while the
loop is late.
"""
from __future__ import annotations

import collections
import gc
import os
import sys
import threading
import time

#: upper edges (ms) of the gap histogram; the last bucket is everything above the last edge
EDGES_MS = (2.0, 5.0, 10.0, 20.0, 50.0, 100.0, 300.0)

_NS = 1_000_000
_IMPORTED_NS = time.monotonic_ns()


def process_age_s() -> float:
    """Seconds since this process started (/proc/self/stat), or since this module was imported."""
    try:
        with open("/proc/self/stat", encoding="ascii") as fh:
            start_ticks = int(fh.read().rsplit(")", 1)[1].split()[19])
        with open("/proc/uptime", encoding="ascii") as fh:
            uptime = float(fh.read().split()[0])
        return max(0.0, uptime - start_ticks / os.sysconf("SC_CLK_TCK"))
    except (OSError, ValueError, IndexError):
        return (time.monotonic_ns() - _IMPORTED_NS) / 1e9


def _steal_jiffies() -> tuple[int, int]:
    try:
        with open("/proc/stat", encoding="ascii") as fh:
            f = [int(x) for x in fh.readline().split()[1:]]
        return f[7], sum(f[:8])
    except (OSError, ValueError, IndexError):
        return 0, 0


class ProcessActivity:
    """Garbage collections and numba compilations of this process, timed (see module docstring)."""

    def __init__(self, ring: int = 1024):
        self.gc_events: collections.deque = collections.deque(maxlen=ring)   # (t0, t1, generation)
        # per generation, since mark_started (before it: start_up_gc_*)
        self.gc_count = [0, 0, 0]
        self.gc_ms = [0.0, 0.0, 0.0]
        self.gc_max_ms = [0.0, 0.0, 0.0]
        self.start_up_gc = None         # (counts, ms, max ms) of start-up, set by mark_started
        # whether the start-up objects were frozen (gc.freeze) when mark_started was called;
        # not how many: gc.get_freeze_count() walks them all with the GIL held (20-117 ms
        # for a node's ~80 000-180 000 on this VM: it stalled the bridge's loop at 2 Hz)
        self.frozen = False
        self.compile_events: collections.deque = collections.deque(maxlen=64)  # (t0, t1, name)
        self.lock_events: collections.deque = collections.deque(maxlen=256)    # (t0, t1) compiler lock
        self.compiles = 0
        self.compile_s = 0.0
        self.compiles_after_start = 0
        self.compiled_after_start: collections.deque = collections.deque(maxlen=10)   # names
        self.started_ns: int | None = None
        self._gc_t0 = 0
        self._compiling: list = []          # stack of (t0, name) of nested compilations
        self._lock_t0 = 0
        self._lock_depth = 0
        self.gc_installed = False
        self.numba_installed = False

    # ------------------------------------------------------------ hooks
    def install(self) -> "ProcessActivity":
        """Hook into the garbage collector and (if it is imported) numba; idempotent."""
        if not self.gc_installed:
            gc.callbacks.append(self._on_gc)
            self.gc_installed = True
        self.install_numba()
        return self

    def install_numba(self) -> bool:
        """Listen to numba's compilation events once numba is imported (nothing otherwise)."""
        if self.numba_installed or "numba" not in sys.modules:
            return self.numba_installed
        try:
            from numba.core import event as ev
        except ImportError:  # pragma: no cover - an old numba
            return False
        outer = self

        class _Compile(ev.Listener):
            def on_start(self, event):
                outer._compiling.append((time.monotonic_ns(), _dispatcher_name(event)))

            def on_end(self, event):
                t0, name = outer._compiling.pop()
                if not outer._compiling:              # count only the outermost compilation
                    outer._compiled(t0, time.monotonic_ns(), name)

        class _Lock(ev.Listener):
            def on_start(self, event):
                if outer._lock_depth == 0:
                    outer._lock_t0 = time.monotonic_ns()
                outer._lock_depth += 1

            def on_end(self, event):
                outer._lock_depth -= 1
                if outer._lock_depth == 0:
                    t1 = time.monotonic_ns()
                    if t1 - outer._lock_t0 >= _NS:
                        outer.lock_events.append((outer._lock_t0, t1))

        ev.register("numba:compile", _Compile())
        ev.register("numba:compiler_lock", _Lock())
        self.numba_installed = True
        return True

    def uninstall_gc(self) -> None:
        if self.gc_installed:
            try:
                gc.callbacks.remove(self._on_gc)
            except ValueError:
                pass
            self.gc_installed = False

    def _on_gc(self, phase, info):
        if phase == "start":
            self._gc_t0 = time.monotonic_ns()
            return
        t1 = time.monotonic_ns()
        g = info.get("generation", 0)
        ms = (t1 - self._gc_t0) / _NS
        self.gc_count[g] += 1
        self.gc_ms[g] += ms
        if ms > self.gc_max_ms[g]:
            self.gc_max_ms[g] = ms
        if ms >= 0.1:
            self.gc_events.append((self._gc_t0, t1, g))

    def _compiled(self, t0: int, t1: int, name: str) -> None:
        self.compiles += 1
        self.compile_s += (t1 - t0) / 1e9
        self.compile_events.append((t0, t1, name))
        if self.started_ns is not None and t0 >= self.started_ns:
            self.compiles_after_start += 1
            self.compiled_after_start.append(f"{name} ({(t1 - t0) / 1e9:.2f} s)")

    # ------------------------------------------------------------ queries
    def mark_started(self, now_ns: int | None = None, frozen: bool = False) -> None:
        """The end of start-up: compilations from here on are counted as mid-run
        (``frozen``: the caller froze the start-up objects, gc.freeze)."""
        self.install_numba()
        self.started_ns = time.monotonic_ns() if now_ns is None else now_ns
        self.frozen = frozen
        if self.start_up_gc is None:
            self.start_up_gc = (self.gc_count, [round(x, 1) for x in self.gc_ms], [round(x, 2) for x in self.gc_max_ms])
            self.gc_count, self.gc_ms, self.gc_max_ms = [0, 0, 0], [0.0, 0.0, 0.0], [0.0, 0.0, 0.0]

    def overlapping(self, t0: int, t1: int) -> dict:
        """What ran in this process between monotonic ``t0`` and ``t1`` (ns)."""
        gcs = [(a, b, g) for a, b, g in list(self.gc_events) if a < t1 and b > t0]
        comps = [(a, b, n) for a, b, n in list(self.compile_events) if a < t1 and b > t0]
        for a, n in list(self._compiling[:1]):           # a compilation still running
            if a < t1:
                comps.append((a, t1, n))
        locks = [(a, b) for a, b in list(self.lock_events) if a < t1 and b > t0]
        out = {}
        if gcs:
            out["gc"] = {"collections": len(gcs), "ms": round(sum(min(b, t1) - max(a, t0) for a, b, _ in gcs) / _NS, 2),
                         "max_generation": max(g for _, _, g in gcs),
                         "longest_ms": round(max(b - a for a, b, _ in gcs) / _NS, 2)}
        if comps:
            out["compiled"] = [f"{n} ({(b - a) / 1e6:.0f} ms)" for a, b, n in comps]
        if locks:
            out["numba_lock_ms"] = round(sum(min(b, t1) - max(a, t0) for a, b in locks) / _NS, 2)
        return out

    def summary(self) -> dict:
        """Collections per generation (count, total and longest ms) since :meth:`mark_started`
        (``start_up_gc``: before it), whether the start-up objects were frozen, the compilations."""
        out = {"gc_collections": list(self.gc_count), "gc_ms": [round(x, 1) for x in self.gc_ms],
               "gc_max_ms": [round(x, 2) for x in self.gc_max_ms], "gc_frozen": self.frozen}
        if self.start_up_gc is not None:
            out["start_up_gc"] = {"collections": list(self.start_up_gc[0]), "ms": self.start_up_gc[1],
                                  "max_ms": self.start_up_gc[2]}
        return {**out, "jit_compilations": self.compiles, "jit_compile_s": round(self.compile_s, 2),
                "jit_compiled": sorted({n for _, _, n in list(self.compile_events)})[:20],
                "jit_compilations_after_start": self.compiles_after_start,
                "jit_compiled_after_start": list(self.compiled_after_start)}


def _dispatcher_name(event) -> str:
    try:
        f = event.data["dispatcher"].py_func
        return f"{f.__module__}.{f.__qualname__}"
    except Exception:  # noqa: BLE001 - a name is only for the report
        return "?"


_ACTIVITY: ProcessActivity | None = None
_ACTIVITY_LOCK = threading.Lock()


def activity() -> ProcessActivity:
    """The process's :class:`ProcessActivity`, installed on first use."""
    global _ACTIVITY
    with _ACTIVITY_LOCK:
        if _ACTIVITY is None:
            _ACTIVITY = ProcessActivity().install()
        else:
            _ACTIVITY.install_numba()
        return _ACTIVITY


def verdict(stall: dict) -> str:
    """The likeliest cause of a recorded stall, in words (see :meth:`StallTracker.tick`)."""
    gap = stall["gap_ms"]
    what = stall.get("overlap", {})
    parts = []
    if "compiled" in what:
        parts.append("numba compilation: " + ", ".join(what["compiled"]))
    elif what.get("numba_lock_ms", 0) >= 0.25 * gap:
        parts.append(f"numba (cache load) {what['numba_lock_ms']} ms")
    g = what.get("gc")
    if g and g["ms"] >= 0.25 * gap:
        parts.append(f"garbage collection {g['ms']} ms (generation {g['max_generation']})")
    if parts:
        return "; ".join(parts)
    if stall.get("loop_cpu_ms", 0) >= 0.5 * gap:
        return f"the loop itself ran {stall['loop_cpu_ms']} ms" + (
            f" in {stall['loop_stack']}" if stall.get("loop_stack") else "")
    others = "; ".join(stall.get("threads", [])[:2])
    if stall.get("loop_stack"):
        # sampled while late but hardly running: waiting for a lock, the GIL, a wake-up
        return f"the loop waited in {stall['loop_stack']}" + (f" while {others}" if others else "")
    if others:
        return "other threads ran: " + others
    if stall.get("process_cpu_ms", 0) >= 0.5 * gap:
        after = stall.get("threads_after") or []
        return f"the process ran {stall['process_cpu_ms']} ms elsewhere (GIL held in C code)" + (
            f"; then: {after[0]}" if after else "")
    if stall.get("steal_percent", 0) >= 10:
        return f"the hypervisor took {stall['steal_percent']} % of the CPU"
    return "the process was not running (preempted or blocked)"


class StallTracker:
    """Histogram of a loop's periods and its longest gaps with their causes (module docstring).

    ``tick(now_ns, loop_cpu_ns)`` at the start of every period, from the loop thread;
    ``loop_cpu_ns`` is ``time.thread_time_ns()`` there (measured here if omitted)."""

    def __init__(self, threshold_ms: float = 20.0, keep: int = 8, edges_ms=EDGES_MS,
                 watch_period_ms: float = 10.0, watch: bool = True, proc: ProcessActivity | None = None):
        self.threshold_ns = int(threshold_ms * _NS)
        self.keep = int(keep)
        self.edges_ns = tuple(int(e * _NS) for e in edges_ms)
        self.edges_ms = tuple(edges_ms)
        self.hist = [0] * (len(self.edges_ns) + 1)
        self.periods = 0
        self.count = 0                  # gaps >= threshold
        self.longest: list[dict] = []   # the ``keep`` longest, longest first
        self.proc = proc if proc is not None else activity()
        self._t_created = time.monotonic_ns()
        self._prev = None
        self._prev_cpu = 0
        self._prev_pcpu = 0
        self._watch = bool(watch)
        self._watch_ns = int(watch_period_ms * _NS)
        self._samples: collections.deque = collections.deque(maxlen=64)   # (t, "thread: stack")
        self._steal_marks: collections.deque = collections.deque(maxlen=8)  # (t, steal, total)
        self._loop_thread = None
        self._watcher = None
        self._closed = threading.Event()

    # ------------------------------------------------------------ loop side
    def tick(self, now_ns: int | None = None, loop_cpu_ns: int | None = None) -> int:
        """Start of a period; returns the gap since the previous tick (ns, 0 for the first)."""
        now = time.monotonic_ns() if now_ns is None else now_ns
        cpu = time.thread_time_ns() if loop_cpu_ns is None else loop_cpu_ns
        pcpu = time.process_time_ns()
        prev = self._prev
        prev_cpu, prev_pcpu = self._prev_cpu, self._prev_pcpu
        self._prev, self._prev_cpu, self._prev_pcpu = now, cpu, pcpu
        if prev is None:
            if self._watch and self._watcher is None:
                self._start_watcher()
            return 0
        gap = now - prev
        self.periods += 1
        if gap < self.edges_ns[0]:
            self.hist[0] += 1
            return gap
        i = 1
        for e in self.edges_ns[1:]:
            if gap < e:
                break
            i += 1
        self.hist[i] += 1
        if gap >= self.threshold_ns:
            self._record(prev, now, cpu - prev_cpu, pcpu - prev_pcpu)
        return gap

    def _record(self, t0: int, t1: int, cpu_ns: int, pcpu_ns: int) -> None:
        self.count += 1
        gap_ms = (t1 - t0) / _NS
        if len(self.longest) >= self.keep and gap_ms <= self.longest[-1]["gap_ms"]:
            return
        stall = {"gap_ms": round(gap_ms, 2), "at_s": round((t0 - self._t_created) / 1e9, 3),
                 "loop_cpu_ms": round(cpu_ns / _NS, 2), "process_cpu_ms": round(pcpu_ns / _NS, 2)}
        overlap = self.proc.overlapping(t0, t1)
        if overlap:
            stall["overlap"] = overlap
        loop_name = self._loop_thread.name if self._loop_thread is not None else ""
        seen, loop_stack = [], ""
        for t, name, stack in list(self._samples):
            if t0 <= t <= t1:
                if name == loop_name:
                    loop_stack = loop_stack or stack
                elif f"{name}: {stack}" not in seen:
                    seen.append(f"{name}: {stack}")
        if seen:
            stall["threads"] = seen[:4]
        if loop_stack:
            stall["loop_stack"] = loop_stack
        # where the other threads are now: a thread that kept the GIL in a C call (which
        # no sample can see) is usually still at the line that made it
        stall["threads_after"] = self._frames(skip=(threading.get_ident(),))[:4]
        marks = [m for m in list(self._steal_marks) if m[0] <= t0]
        if marks:
            _, s0, j0 = marks[-1]
            s1, j1 = _steal_jiffies()
            if j1 > j0:
                stall["steal_percent"] = round(100.0 * (s1 - s0) / (j1 - j0), 1)
        stall["cause"] = verdict(stall)
        self.longest.append(stall)
        self.longest.sort(key=lambda s: -s["gap_ms"])
        del self.longest[self.keep:]

    # ------------------------------------------------------------ watcher
    def _start_watcher(self) -> None:
        self._loop_thread = threading.current_thread()
        self._watcher = threading.Thread(target=self._watch_loop, name="stall_watch", daemon=True)
        self._watcher.start()

    def _watch_loop(self) -> None:
        # started by the loop thread, so it inherits the loop's OS name and SCHED_FIFO
        # priority: name it, and run it just below the loop (it must not compete with it)
        from .rt import name_thread, set_realtime_priority
        name_thread("stall_watch")
        if os.sched_getscheduler(0) == os.SCHED_FIFO:
            set_realtime_priority(max(os.sched_getparam(0).sched_priority - 5, 1))
        me = threading.get_ident()
        loop = self._loop_thread
        period = self._watch_ns / 1e9
        late_ns = max(self._watch_ns // 2, _NS)
        next_mark = 0
        while not self._closed.wait(period):
            if not loop.is_alive():
                return
            now = time.monotonic_ns()
            if now >= next_mark:
                s, j = _steal_jiffies()
                self._steal_marks.append((now, s, j))
                next_mark = now + 500 * _NS
            prev = self._prev
            if prev is None or now - prev < late_ns:
                continue
            for name, stack in self._frame_list(skip=(me,)):
                self._samples.append((now, name, stack))

    @staticmethod
    def _frame_list(skip=()) -> list[tuple[str, str]]:
        """(thread name, innermost frames) of every thread of the process except ``skip``."""
        names = {t.ident: t.name for t in threading.enumerate()}
        return [(names.get(tid, str(tid)), _stack(frame)) for tid, frame in sys._current_frames().items()
                if tid not in skip]

    def _frames(self, skip=()) -> list[str]:
        me = self._watcher.ident if self._watcher is not None else None
        return [f"{n}: {s}" for n, s in self._frame_list(skip=tuple(skip) + (me,))
                if s and not s.startswith("threading.wait") and "stalls._watch_loop" not in s]

    def close(self) -> None:
        self._closed.set()

    # ------------------------------------------------------------ report
    def summary(self) -> dict:
        labels = [f"<{self.edges_ms[0]:g}"] + [f"{a:g}-{b:g}" for a, b in zip(self.edges_ms, self.edges_ms[1:])] \
            + [f">={self.edges_ms[-1]:g}"]
        return {"periods": self.periods, "threshold_ms": self.threshold_ns / _NS, "stalls": self.count,
                "histogram_ms": dict(zip(labels, self.hist)),
                "longest": [dict(s) for s in self.longest], "process": self.proc.summary()}


def _stack(frame, depth: int = 3) -> str:
    """The innermost ``depth`` Python frames as ``module.function`` (innermost last)."""
    out = []
    while frame is not None and len(out) < depth:
        code = frame.f_code
        mod = frame.f_globals.get("__name__", "?")
        out.append(f"{mod.rsplit('.', 1)[-1]}.{code.co_name}:{frame.f_lineno}")
        frame = frame.f_back
    return " < ".join(out)


def flat(summary: dict, prefix: str = "stall") -> list[tuple[str, str]]:
    """(key, value) strings of a :meth:`StallTracker.summary` for a DiagnosticStatus."""
    out = [(f"{prefix}s_over_{summary['threshold_ms']:g}ms", str(summary["stalls"])),
           (f"{prefix}_histogram_ms", ", ".join(f"{k}:{v}" for k, v in summary["histogram_ms"].items()))]
    for i, s in enumerate(summary["longest"][:5]):
        out.append((f"{prefix}_{i + 1}", f"{s['gap_ms']:.1f} ms at {s['at_s']:.1f} s: {s['cause']}"))
    p = summary["process"]
    out += [("gc_collections", "/".join(str(x) for x in p["gc_collections"])),
            ("gc_max_ms", "/".join(f"{x:g}" for x in p["gc_max_ms"])),
            ("gc_frozen", str(p["gc_frozen"])),
            ("jit_compilations_after_start", str(p["jit_compilations_after_start"]))]
    if p["jit_compiled_after_start"]:
        out.append(("jit_compiled_after_start", "; ".join(p["jit_compiled_after_start"])))
    return out
