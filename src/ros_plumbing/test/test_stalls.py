"""ros_plumbing.stalls: the gap histogram, and that a gap is attributed to what caused it
(a garbage collection, a numba compilation, another thread, the loop's own work).

The causes are real (a collection of a million objects, a compilation, a thread running
Python code); the only timing relied on is that ``time.sleep(s)`` lasts at least ``s``."""
import gc
import threading
import time

import pytest

from ros_plumbing.stalls import EDGES_MS, ProcessActivity, StallTracker, activity, flat

MS = 1_000_000


def test_histogram_and_the_longest_gaps_from_given_times():
    tr = StallTracker(threshold_ms=20.0, keep=2, watch=False, proc=ProcessActivity())
    t = 0
    for gap_ms in (0, 1, 3, 7, 15, 30, 70, 150, 400, 25):
        t += gap_ms * MS
        tr.tick(t, 0)
    s = tr.summary()
    assert s["periods"] == 9
    assert list(s["histogram_ms"].values()) == [1, 1, 1, 1, 2, 1, 1, 1]
    assert list(s["histogram_ms"])[0] == f"<{EDGES_MS[0]:g}" and list(s["histogram_ms"])[-1] == ">=300"
    assert s["stalls"] == 5                                  # 30, 70, 150, 400, 25 ms
    assert [x["gap_ms"] for x in s["longest"]] == [400.0, 150.0]
    assert all(x["cause"] for x in s["longest"])


def test_a_full_collection_between_two_ticks_is_named():
    junk = [[i] for i in range(1_000_000)]          # a million tracked objects: a slow full collection
    proc = ProcessActivity().install()
    try:
        tr = StallTracker(threshold_ms=0.0, watch=False, proc=proc)
        tr.tick()
        gc.collect()
        tr.tick()
    finally:
        proc.uninstall_gc()
        del junk
    stall = tr.summary()["longest"][0]
    assert stall["overlap"]["gc"]["max_generation"] == 2
    assert "garbage collection" in stall["cause"], stall
    assert proc.summary()["gc_collections"][2] >= 1


def test_a_numba_compilation_between_two_ticks_is_named_and_counted_after_start():
    numba = pytest.importorskip("numba")
    proc = ProcessActivity().install()
    proc.mark_started()
    try:
        @numba.njit(cache=False)
        def freshly_defined_kernel(x):
            return x * 2.0 + 1.0

        tr = StallTracker(threshold_ms=0.0, watch=False, proc=proc)
        tr.tick()
        freshly_defined_kernel(1.0)
        tr.tick()
    finally:
        proc.uninstall_gc()
    stall = tr.summary()["longest"][0]
    assert "freshly_defined_kernel" in stall["cause"], stall
    assert proc.compiles_after_start == 1
    assert "freshly_defined_kernel" in proc.summary()["jit_compiled_after_start"][0]


def _run_loop(tracker, between):
    """tick, ``between()``, tick - in a thread of its own, as the bridge's loop runs."""
    def body():
        tracker.tick()
        between()
        tracker.tick()
    th = threading.Thread(target=body, name="test_loop")
    th.start()
    return th


def test_another_thread_running_while_the_loop_waits_is_named():
    tr = StallTracker(threshold_ms=20.0, watch_period_ms=5.0, proc=ProcessActivity())
    stop = threading.Event()

    def hog_the_interpreter():
        x = 0
        while not stop.is_set():
            x += 1

    hog = threading.Thread(target=hog_the_interpreter, name="hog")
    hog.start()
    try:
        _run_loop(tr, lambda: time.sleep(0.3)).join()
    finally:
        stop.set()
        hog.join()
        tr.close()
    stall = tr.summary()["longest"][0]
    assert stall["gap_ms"] >= 300
    assert any("hog_the_interpreter" in t for t in stall["threads"]), stall


def test_the_loops_own_work_is_named_with_its_stack():
    tr = StallTracker(threshold_ms=20.0, watch_period_ms=5.0, proc=ProcessActivity())

    def busy_in_the_loop():
        t_end = time.monotonic() + 0.3
        while time.monotonic() < t_end:
            pass

    try:
        _run_loop(tr, busy_in_the_loop).join()
    finally:
        tr.close()
    stall = tr.summary()["longest"][0]
    assert "busy_in_the_loop" in stall["loop_stack"], stall
    assert stall["loop_cpu_ms"] > 0


def test_flat_gives_strings_for_diagnostics():
    tr = StallTracker(threshold_ms=20.0, watch=False, proc=ProcessActivity())
    tr.tick(0, 0)
    tr.tick(50 * MS, 0)
    kv = dict(flat(tr.summary()))
    assert kv["stalls_over_20ms"] == "1"
    assert kv["stall_1"].startswith("50.0 ms at ")
    assert kv["stall_histogram_ms"].startswith("<2:0, 2-5:0")
    assert all(isinstance(v, str) for v in kv.values())


def test_the_process_activity_is_one_per_process():
    assert activity() is activity()
    assert activity().gc_installed
