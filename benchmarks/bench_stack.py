#!/usr/bin/env python3
"""Timing of the whole ROS 2 stack (separate processes, sim backend), as JSON.

* realtime run (default 60 s): bridge loop period p50/p99/max, tick lateness, missed
  deadlines, sensor -> command latency (the bridge's command age: application time
  minus the sample's stamp) p50/p99/max, CPU % per process, tracking RMS against the
  in-process simulation with one sample of delay;
* lockstep run (default 5 s): samples per second;
* each process's resident memory at the end of a run and its peak (``memory_mb``, also in
  the bringup's ``metrics.json``: ``ros.memory_mb``);
* the machine's share: ``vm_steal_percent``, the CPU time the hypervisor took from this
  VM during the realtime run (/proc/stat "steal"), and with ``--floor S`` a bare 1 kHz
  loop (the bridge's sleep to absolute deadlines, SCHED_FIFO 50 when permitted, no work)
  for S seconds before the stack: what this machine misses with nothing to do.

    python benchmarks/bench_stack.py [--robot fivebar] [--realtime 60] [--lockstep 5]
                                     [--bridge-param realtime_priority:=0] [--floor 10]
                                     [--param controller:realtime_priority:=40] [--no-record]
"""
from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile

from stack_bringup.bringup import run_stack
from ros_plumbing.rt import cpu_jiffies, steal_percent
from robot_models.description import load_description
from robot_models.simulate import simulate_one

KEYS = ("loop_period_p50_us", "loop_period_p99_us", "loop_period_max_us", "tick_lateness_p50_us",
        "tick_lateness_p99_us", "tick_lateness_max_us", "command_age_p50_us", "command_age_p99_us",
        "command_age_max_us", "missed_deadlines", "skipped_samples", "samples", "loop_cpu_p50_us",
        "loop_cpu_p99_us", "scheduling", "timeouts")


def _num(v):
    try:
        return float(v)
    except (TypeError, ValueError):
        return v


def _extra(args) -> dict[str, list[str]]:
    extra = {"bridge": list(args.bridge_param)}
    for item in args.param:
        node, sep, assignment = item.partition(":")
        if not sep or ":=" not in assignment:
            raise SystemExit(f"--param {item!r}: expected NODE:NAME:=VALUE")
        extra.setdefault(node, []).append(assignment)
    return extra


def bare_loop(seconds: float, priority: int = 50) -> dict:
    """A 1 kHz loop that does nothing, timed as the bridge's: how late each tick wakes."""
    import time
    import numpy as np
    from ros_plumbing.rt import reduce_timer_slack, set_realtime_priority
    import threading

    out = {}

    def body():
        reduce_timer_slack()
        out["scheduling"] = set_realtime_priority(priority)
        n = int(seconds * 1000)
        late = np.empty(n)
        t0 = time.monotonic_ns() + 1_000_000
        s0 = cpu_jiffies()
        for k in range(n):
            deadline = t0 + k * 1_000_000
            while (rem := deadline - time.monotonic_ns()) > 0:
                time.sleep(rem / 1e9)
            late[k] = (time.monotonic_ns() - deadline) / 1e3
        out.update({"ticks": n, "late_p50_us": round(float(np.median(late)), 1),
                    "late_p99_us": round(float(np.percentile(late, 99)), 1), "late_max_us": round(float(late.max()), 1),
                    "missed_deadlines_percent": round(100.0 * float((late > 500).mean()), 3),
                    "vm_steal_percent": steal_percent(s0, cpu_jiffies())})

    th = threading.Thread(target=body)
    th.start()
    th.join()
    return out


#: the sensor -> command path, in order: (node, diagnostics key of a sample's age there)
HOPS = (("hw_bridge", "age_joint_states_out_us"), ("forward_kinematics", "age_joint_states_in_us"),
        ("forward_kinematics", "age_pose_out_us"), ("controller", "age_pose_in_us"),
        ("controller", "age_command_out_us"))


def _summary(text) -> dict:
    """'p50=1, p99=2, ...' (ros_plumbing.diagnostics of a RollingStats summary) -> dict."""
    out = {}
    for part in str(text or "").split(","):
        k, sep, v = part.strip().partition("=")
        if sep:
            out[k] = _num(v)
    return out


def latency_budget(diagnostics: dict) -> dict:
    """Per point of the path, the age of a sample (µs since its deadline on the bridge's
    CLOCK_MONOTONIC) p50 / p99, and the bridge's command age at application; each hop's
    share is the difference of consecutive p50s."""
    points = []
    for node, key in HOPS:
        s = _summary(diagnostics.get(node, {}).get(key))
        points.append({"at": f"{node}.{key[4:-3]}", "p50_us": s.get("p50"), "p99_us": s.get("p99"),
                       "count": s.get("count")})
    b = diagnostics.get("hw_bridge", {})
    points.append({"at": "hw_bridge.command_applied", "p50_us": _num(b.get("command_age_p50_us")),
                   "p99_us": _num(b.get("command_age_p99_us")), "count": _num(b.get("commands_applied"))})
    prev = 0.0
    for p in points:
        if isinstance(p["p50_us"], float):
            p["hop_p50_us"] = round(p["p50_us"] - prev, 1)
            prev = p["p50_us"]
    return {"points": points, "trajectory_joint_states_in": _summary(diagnostics.get("trajectory", {}).get(
        "age_joint_states_in_us")), "controller_desired_in": _summary(diagnostics.get("controller", {}).get(
        "age_desired_in_us"))}


def inprocess_reference(desc, controller: str, duration: float) -> dict:
    """The in-process figures a realtime run is compared with: hardware effects and one
    sample of delay (what the stack's sensor -> command path costs at best)."""
    return simulate_one(desc, controller, duration, True, 1)[1]


def main(argv=None) -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--robot", default="fivebar")
    ap.add_argument("--controller", default="computed_torque")
    ap.add_argument("--realtime", type=float, default=60.0, help="seconds (0: skip)")
    ap.add_argument("--lockstep", type=float, default=5.0, help="seconds (0: skip)")
    ap.add_argument("--bridge-param", action="append", default=[], metavar="NAME:=VALUE",
                    help="extra bridge parameter for the realtime run, e.g. realtime_priority:=0")
    ap.add_argument("--param", action="append", default=[], metavar="NODE:NAME:=VALUE",
                    help="extra parameter of any node for the realtime run, e.g. controller:realtime_priority:=40")
    ap.add_argument("--floor", type=float, default=0.0, help="seconds of a bare 1 kHz loop first (0: skip)")
    ap.add_argument("--no-record", action="store_true", help="as the bringup's --no-record: the run is not "
                    "recorded to run.mcap (only controller_state and /diagnostics, in memory, as before 2026-12-16)")
    args = ap.parse_args(argv)
    os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    os.environ.setdefault("ROS_DOMAIN_ID", "77")
    out = {"robot": args.robot, "controller": args.controller, "cpus": os.cpu_count()}
    desc = load_description(args.robot)
    if args.floor > 0:
        out["bare_loop"] = bare_loop(args.floor)
    with tempfile.TemporaryDirectory() as tmp:
        if args.realtime > 0:
            j0 = cpu_jiffies()
            doc = run_stack(args.robot, args.controller, "realtime", args.realtime, os.path.join(tmp, "rt"),
                            extra=_extra(args), plots=False, record=not args.no_record)
            vm_steal = steal_percent(j0, cpu_jiffies())
            m = doc["controllers"][args.controller]
            bridge = doc["ros"]["diagnostics"].get("hw_bridge", {})
            rt = {k: _num(bridge.get(k)) for k in KEYS}
            if isinstance(rt.get("missed_deadlines"), float) and rt.get("samples"):
                rt["missed_deadlines_percent"] = round(100.0 * rt["missed_deadlines"] / rt["samples"], 3)
            ref = inprocess_reference(desc, args.controller, args.realtime)
            rt.update({"cpu_percent": doc["ros"]["cpu_percent"], "recorded_to_mcap": not args.no_record,
                       "cpu_percent_running": doc["ros"].get("cpu_percent_running"),
                       "memory_mb": doc["ros"].get("memory_mb"), "rms_error_mm": m["rms_error_mm"],
                       "rms_error_mm_inprocess_delay1": ref["rms_error_mm"],
                       "missing_samples": m["missing_samples"], "vm_steal_percent": vm_steal,
                       "applied_percent": doc["control"].get("applied_percent"),
                       "missing_percent": doc["control"].get("missing_percent"), "ok": doc.get("ok"),
                       "load_average": os.getloadavg()[0],
                       "executor_scheduling": bridge.get("executor_scheduling"),
                       "node_scheduling": {k: v.get("scheduling") for k, v in doc["ros"]["diagnostics"].items()
                                           if k != "hw_bridge"},
                       "error": doc.get("error")})
            rt["latency_budget"] = latency_budget(doc["ros"]["diagnostics"])
            out["realtime"] = rt
        if args.lockstep > 0:
            doc = run_stack(args.robot, args.controller, "lockstep", args.lockstep, os.path.join(tmp, "ls"),
                            plots=False, record=not args.no_record)
            out["lockstep"] = {"samples_per_second": doc["ros"]["samples_per_second"],
                               "wall_time_s": doc["ros"]["wall_time_s"],
                               "cpu_percent": doc["ros"]["cpu_percent"],
                               "memory_mb": doc["ros"].get("memory_mb"),
                               "rms_error_mm": doc["controllers"][args.controller]["rms_error_mm"],
                               "error": doc.get("error")}
    print(json.dumps(out, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
