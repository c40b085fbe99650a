"""ros_plumbing.rt.raise_other_threads, in a child process (it changes the whole process).

The child starts a thread that makes itself SCHED_FIFO 20 and one that stays normal,
raises the rest to FIFO 10, starts one more thread, and reports every thread's policy
and priority as the kernel has them (/proc/self/task/*/stat)."""
import json
import os
import subprocess
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[3]

CHILD = r"""
import json, os, threading
from ros_plumbing.rt import raise_other_threads, set_realtime_priority

def sched():
    out = {}
    for tid in os.listdir("/proc/self/task"):
        text = open(f"/proc/self/task/{tid}/stat").read()
        f = text[text.rindex(")") + 2:].split()
        out[text[text.index("(") + 1:text.rindex(")")]] = [int(f[38]), int(f[37])]
    return out

ready, go = threading.Barrier(3), threading.Event()
def worker(name, prio, early=True):
    import ctypes
    ctypes.CDLL(None).prctl(15, name.encode(), 0, 0, 0)
    result[name] = set_realtime_priority(prio)
    if early:
        ready.wait()
    go.wait()
result = {}
threads = [threading.Thread(target=worker, args=("fifo20", 20)), threading.Thread(target=worker, args=("plain", 0))]
for t in threads: t.start()
ready.wait()
result["raise"] = raise_other_threads(int(os.environ["RAISE_TO"]))
late = threading.Thread(target=worker, args=("late", 0, False)); late.start()
import time; time.sleep(0.2)
result["sched"] = sched()
go.set()
for t in threads + [late]: t.join()
print(json.dumps(result))
"""


def run_child(raise_to):
    env = dict(os.environ, RAISE_TO=str(raise_to),
               PYTHONPATH=os.pathsep.join([str(ROOT / "src" / "ros_plumbing")] + [os.environ.get("PYTHONPATH", "")]))
    out = subprocess.run([sys.executable, "-c", CHILD], env=env, capture_output=True, text=True, timeout=30)
    assert out.returncode == 0, out.stderr
    return json.loads(out.stdout.strip().splitlines()[-1])


def test_raise_other_threads_raises_normal_threads_and_keeps_fifo_ones():
    r = run_child(10)
    s = r["sched"]
    if "not permitted" in r["fifo20"]:
        # no privilege: nothing changes, and both calls say so
        assert "not permitted" in r["raise"], r
        assert all(policy == 0 for policy, _ in s.values()), s
        return
    assert r["fifo20"] == "SCHED_FIFO 20"
    assert s["fifo20"] == [1, 20]                   # already FIFO: kept
    assert s["plain"] == [1, 10]                    # normal -> FIFO 10
    assert s["late"] == [1, 10]                     # created afterwards by a raised thread: inherits
    main = [v for k, v in s.items() if k not in ("fifo20", "plain", "late")]
    assert main and all(v == [1, 10] for v in main), s
    assert r["raise"] == f"SCHED_FIFO 10 ({len(s) - 2} threads)", r     # all but fifo20 and late


def test_raise_other_threads_zero_leaves_everything_normal():
    r = run_child(0)
    assert r["raise"] == "normal"
    assert r["sched"]["plain"] == [0, 0] and r["sched"]["late"] == [0, 0]


def test_steal_percent_and_cpu_jiffies():
    sys.path.insert(0, str(ROOT / "src" / "ros_plumbing"))
    from ros_plumbing.rt import cpu_jiffies, steal_percent
    assert steal_percent((10, 1000), (15, 1100)) == 5.0
    assert steal_percent((0, 0), (0, 0)) == 0.0            # no time passed: no division by zero
    a = cpu_jiffies()
    b = cpu_jiffies()
    assert b[0] >= a[0] and b[1] >= a[1] and 0.0 <= steal_percent(a, b) <= 100.0


def test_lower_all_threads_returns_a_fifo_process_to_normal_scheduling():
    """The end of a node's run: every thread back to SCHED_OTHER (checked in a child
    process, which raises itself first where permitted)."""
    import subprocess
    import sys
    code = ("import os, threading, time\n"
            "from ros_plumbing.rt import raise_other_threads, lower_all_threads\n"
            "ev = threading.Event(); t = threading.Thread(target=ev.wait); t.start()\n"
            "r = raise_other_threads(10)\n"
            "n = lower_all_threads()\n"
            "left = [x for x in os.listdir('/proc/self/task') if os.sched_getscheduler(int(x)) != os.SCHED_OTHER]\n"
            "ev.set(); t.join()\n"
            "print(r, n, len(left))\n")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60).stdout.split()
    raised_ok = out[0] == "SCHED_FIFO"
    assert int(out[-1]) == 0, out                    # nothing left at FIFO
    if raised_ok:
        assert int(out[-2]) >= 2, out                # the main thread and the waiting one were lowered
