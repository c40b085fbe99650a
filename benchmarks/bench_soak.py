#!/usr/bin/env python3
"""Soak run of the whole stack: N minutes in realtime, and was the robot kept? As JSON.

    python benchmarks/bench_soak.py --minutes 10 [--robot fivebar] [--controller adaptive]
                                    [--stress 2] [--rss-period 5] [--param NODE:NAME:=VALUE]
                                    [--out soak.json] [--keep DIR]

Runs the bringup (``stack_bringup.bringup.run_stack``: the bridge with the emulated
hardware, forward kinematics, trajectory, controller, each its own process) in realtime
for ``--minutes`` on the robot's trajectory (repeated for as long as the run lasts), with
``--stress K`` CPU-bound processes beside it (a busy PC), and reports

* ``verdict``: ``kept`` (the bringup's checks passed: no fault, a fresh command applied in
  >= 99 % of the periods, the record complete), ``stopped safely`` (the bridge faulted or
  was e-stopped and zeroed the output - why), ``plant failure`` (the emulated robot left
  the configurations its model can continue from: control was lost), ``held`` (the bringup's
  checks failed - the loop opened and the trajectory paused and rejoined, fewer fresh
  commands than 99 %, or the record incomplete - but by the bridge's counters no fault,
  e-stop, protection trip or DAQ watchdog trip: the robot was held, the run was not the
  experiment) or ``not kept`` (the bringup's reason), on stderr in one plain sentence too;
* the samples missing from the record and their runs (how many, how long: a pause costs
  one long run, a process that cannot keep up many short ones);
* the bridge's counters and ``bridge_state`` at the end, missed deadlines, timeouts,
  skipped samples, the loop-gap histogram and the longest gaps with their causes
  (ros_plumbing.stalls), each process's start-up, compilations and collections;
* each process's resident memory, sampled every ``--rss-period`` s from /proc (first,
  last, max and the growth per minute after the first minute or fifth of the run,
  whichever is later: a leak shows there);
* ``vm_steal_percent``: the CPU the hypervisor took during the run, and the load average.

Exit code 0 when the robot was kept, 1 otherwise (the JSON is printed either way), 2 for
bad arguments.  The machine's own pauses and other users' load set part of every figure:
compare runs by ``vm_steal_percent`` and ``load_average``.
"""
from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import threading
import time

from bench_stack import latency_budget        # this directory (python puts it on sys.path)
from ros_plumbing.rt import cpu_jiffies, steal_percent
from stack_bringup.bringup import NODES, run_stack

PAGE_KB = os.sysconf("SC_PAGE_SIZE") // 1024
BRIDGE_KEYS = ("samples", "commands_received", "commands_applied", "commands_rejected", "rejected_stale",
               "commands_ignored_state", "missed_deadlines", "skipped_samples", "timeouts", "resumes",
               "feedback_missing", "faults", "device_watchdog_trips", "protection_trips", "interlock_faults",
               "loop_period_p99_us", "loop_period_max_us",
               "command_age_p50_us", "command_age_p99_us", "stalls_over_20ms", "stall_histogram_ms",
               "stall_1", "stall_2", "stall_3", "stall_4", "stall_5", "gc_collections", "gc_max_ms",
               "jit_compilations_after_start", "scheduling", "executor_scheduling")


def _rss_mb(pid: int) -> float | None:
    try:
        with open(f"/proc/{pid}/statm", encoding="ascii") as fh:
            return int(fh.read().split()[1]) * PAGE_KB / 1024.0
    except (OSError, ValueError, IndexError):
        return None


def _node_children() -> dict[int, str]:
    """This process's children that run a node of the stack: pid -> node name."""
    me = os.getpid()
    try:
        kids = open(f"/proc/{me}/task/{me}/children", encoding="ascii").read().split()
    except OSError:
        return {}
    out = {}
    for pid in kids:
        try:
            cmd = open(f"/proc/{pid}/cmdline", encoding="utf-8", errors="replace").read().split("\0")
        except OSError:
            continue
        for name, module in NODES.items():
            if module in cmd:
                out[int(pid)] = name
    return out


class RssSampler(threading.Thread):
    """Every ``period`` s: the resident memory of the stack's processes and of this one."""

    def __init__(self, period: float):
        super().__init__(daemon=True, name="rss_sampler")
        self.period = period
        self.samples: dict[str, list[tuple[float, float]]] = {}
        self._halt = threading.Event()
        self.t0 = time.monotonic()

    def run(self):
        while True:
            t = round(time.monotonic() - self.t0, 1)
            for pid, name in list(_node_children().items()) + [(os.getpid(), "recorder")]:
                rss = _rss_mb(pid)
                if rss is not None:
                    self.samples.setdefault(name, []).append((t, round(rss, 1)))
            if self._halt.wait(self.period):
                return

    def stop(self):
        self._halt.set()
        self.join(5)

    def summary(self, until_s: float) -> dict:
        """First, last, max and the growth per minute from the first minute or fifth of the
        run (whichever is later: start-up is over) to ``until_s`` (the stop: the report
        that follows allocates)."""
        out = {}
        for name, s in self.samples.items():
            rss = [v for _, v in s]
            skip = max(60.0, 0.2 * (until_s - s[0][0]))
            later = [(t, v) for t, v in s if s[0][0] + skip <= t <= until_s]
            growth = None
            if len(later) >= 2 and later[-1][0] > later[0][0]:
                growth = round((later[-1][1] - later[0][1]) / ((later[-1][0] - later[0][0]) / 60.0), 2)
            out[name] = {"first_mb": rss[0], "last_mb": rss[-1], "max_mb": max(rss), "samples": len(rss),
                         "growth_mb_per_min": growth}
        return out


def stress(k: int) -> list[subprocess.Popen]:
    return [subprocess.Popen([sys.executable, "-c", "while True: pass"]) for _ in range(k)]


def verdict(doc: dict) -> tuple[str, str]:
    """(kept | stopped safely | plant failure | not kept, why) from the bringup's report."""
    if doc["ok"]:
        c = doc["control"]
        return "kept", (f"no fault; a fresh command applied in {c['applied_percent']} % of "
                        f"{c['samples']} periods; {c['missing_samples']} samples missing")
    state = (doc["control"].get("bridge_state") or {})
    if "plant_failure" in (state.get("reason") or "") or "plant_failure" in (doc["error"] or ""):
        return "plant failure", doc["error"]
    if state.get("state") in ("fault", "estop"):
        return "stopped safely", f"the bridge zeroed the output: {state['state']}: {state['reason']}"
    bridge = doc["ros"]["diagnostics"].get("hw_bridge", {})
    untouched = all(bridge.get(k, "0") == "0" for k in ("faults", "device_watchdog_trips", "protection_trips",
                                                         "interlock_faults"))
    dead = {k: v for k, v in doc["ros"].get("exit_codes", {}).items() if v != 0}
    if untouched and not dead and state.get("state") in ("enabled", "timeout") and bridge:
        # by the bridge's own counters nothing took the robot from the loop but its timeouts
        # (each: zero output, the trajectory paused and rejoined): the run was not the
        # experiment (the bringup says why), the robot was held throughout
        return "held", doc["error"]
    return "not kept", doc["error"]


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--minutes", type=float, default=10.0)
    ap.add_argument("--robot", default="fivebar")
    ap.add_argument("--controller", default="computed_torque")
    ap.add_argument("--stress", type=int, default=0, help="CPU-bound processes beside the stack")
    ap.add_argument("--rss-period", type=float, default=5.0, help="seconds between memory samples")
    ap.add_argument("--param", action="append", default=[], metavar="NODE:NAME:=VALUE")
    ap.add_argument("--out", default=None, help="also write the JSON here")
    ap.add_argument("--keep", default=None, help="keep the bringup's report and node logs in this directory")
    args = ap.parse_args(argv)
    if args.minutes <= 0 or args.stress < 0 or args.rss_period <= 0:
        ap.error("--minutes and --rss-period must be > 0, --stress >= 0")
    extra: dict[str, list[str]] = {}
    for item in args.param:
        node, sep, assignment = item.partition(":")
        if node not in NODES or ":=" not in assignment:
            ap.error(f"--param {item!r}: expected NODE:NAME:=VALUE with NODE in {list(NODES)}")
        extra.setdefault(node, []).append(assignment)
    os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    os.environ.setdefault("ROS_DOMAIN_ID", "78")
    out = {"robot": args.robot, "controller": args.controller, "minutes": args.minutes, "stress": args.stress,
           "cpus": os.cpu_count(), "load_average_before": [round(x, 2) for x in os.getloadavg()]}
    hogs = stress(args.stress)
    sampler = RssSampler(args.rss_period)
    j0 = cpu_jiffies()
    try:
        sampler.start()
        with tempfile.TemporaryDirectory() as tmp:
            doc = run_stack(args.robot, args.controller, "realtime", 60.0 * args.minutes,
                            args.keep or os.path.join(tmp, "run"), extra=extra, plots=False)
    finally:
        sampler.stop()
        for p in hogs:
            p.kill()
            p.wait()
    m = doc["controllers"][args.controller]
    bridge = doc["ros"]["diagnostics"].get("hw_bridge", {})
    kept, why = verdict(doc)
    out.update({
        "verdict": kept, "why": why, "bringup": {"ok": doc["ok"], "error": doc["error"], "exit_code": doc["exit_code"]},
        "vm_steal_percent": steal_percent(j0, cpu_jiffies()),
        "load_average_after": [round(x, 2) for x in os.getloadavg()],
        "wall_time_s": doc["ros"]["wall_time_s"],
        "bridge_state": doc["control"].get("bridge_state"),
        "state_changes": len(doc["control"].get("state_history", [])),
        "applied_percent": doc["control"].get("applied_percent"),
        "missing_samples": doc["control"].get("missing_samples"),
        "missing_runs": doc["control"].get("missing_runs"),
        "recorder_behind_max_s": doc["control"].get("recorder_behind_max_s"),
        "bridge": {k: bridge[k] for k in BRIDGE_KEYS if k in bridge},
        "rms_error_mm": m["rms_error_mm"], "max_error_mm": m["max_error_mm"],
        "rss": sampler.summary(doc["ros"]["wall_time_s"]), "processes": doc["ros"]["processes"],
        "cpu_percent_running": doc["ros"]["cpu_percent_running"],
        "latency_budget": latency_budget(doc["ros"]["diagnostics"]),
    })
    text = json.dumps(out, indent=2)
    print(text)
    if args.out:
        with open(args.out, "w", encoding="utf-8") as fh:
            fh.write(text + "\n")
    print(f"bench_soak: {args.robot}/{args.controller}, {args.minutes:g} min, {args.stress} stress processes: "
          f"robot {kept.upper()} - {why} (steal {out['vm_steal_percent']} %)", file=sys.stderr)
    return 0 if kept == "kept" else 1


if __name__ == "__main__":
    sys.exit(main())
