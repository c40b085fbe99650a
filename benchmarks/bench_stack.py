#!/usr/bin/env python3
"""Timing of the whole ROS 2 stack (separate processes, sim backend), as JSON.

* realtime run (default 60 s): bridge loop period p50/p99/max, tick lateness, missed
  deadlines, sensor -> command latency (the bridge's command age: application time
  minus the sample's stamp) p50/p99/max, CPU % per process, tracking RMS against the
  in-process simulation with one sample of delay;
* lockstep run (default 5 s): samples per second.

    python benchmarks/bench_stack.py [--robot fivebar] [--realtime 60] [--lockstep 5]
                                     [--bridge-param realtime_priority:=50]
"""
from __future__ import annotations

import argparse
import json
import os
import sys
import tempfile

from pose_control.bringup import run_stack
from robot_models.description import load_description
from robot_models.report import metrics
from robot_models.simulate import build_run
from robot_models.simulation import run_closed_loop

KEYS = ("loop_period_p50_us", "loop_period_p99_us", "loop_period_max_us", "tick_lateness_p50_us",
        "tick_lateness_p99_us", "tick_lateness_max_us", "command_age_p50_us", "command_age_p99_us",
        "command_age_max_us", "missed_deadlines", "skipped_samples", "samples", "loop_cpu_p50_us",
        "loop_cpu_p99_us", "scheduling", "timeouts")


def _num(v):
    try:
        return float(v)
    except (TypeError, ValueError):
        return v


def main(argv=None) -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--robot", default="fivebar")
    ap.add_argument("--controller", default="computed_torque")
    ap.add_argument("--realtime", type=float, default=60.0, help="seconds (0: skip)")
    ap.add_argument("--lockstep", type=float, default=5.0, help="seconds (0: skip)")
    ap.add_argument("--bridge-param", action="append", default=[], metavar="NAME:=VALUE",
                    help="extra bridge parameter for the realtime run, e.g. realtime_priority:=50")
    args = ap.parse_args(argv)
    os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    os.environ.setdefault("ROS_DOMAIN_ID", "77")
    out = {"robot": args.robot, "controller": args.controller, "cpus": os.cpu_count()}
    desc = load_description(args.robot)
    with tempfile.TemporaryDirectory() as tmp:
        if args.realtime > 0:
            doc = run_stack(args.robot, args.controller, "realtime", args.realtime, os.path.join(tmp, "rt"),
                            extra={"bridge": args.bridge_param}, plots=False)
            m = doc["controllers"][args.controller]
            bridge = doc["ros"]["diagnostics"].get("hw_bridge", {})
            rt = {k: _num(bridge.get(k)) for k in KEYS}
            if isinstance(rt.get("missed_deadlines"), float) and rt.get("samples"):
                rt["missed_deadlines_percent"] = round(100.0 * rt["missed_deadlines"] / rt["samples"], 3)
            ctrl, traj, kw = build_run(desc, args.controller, args.realtime, True, 1)
            ref = metrics(run_closed_loop(desc.model, ctrl, traj, **kw))
            rt.update({"cpu_percent": doc["ros"]["cpu_percent"], "rms_error_mm": m["rms_error_mm"],
                       "rms_error_mm_inprocess_delay1": ref["rms_error_mm"],
                       "missing_samples": m["missing_samples"], "error": doc.get("error")})
            out["realtime"] = rt
        if args.lockstep > 0:
            doc = run_stack(args.robot, args.controller, "lockstep", args.lockstep, os.path.join(tmp, "ls"),
                            plots=False)
            out["lockstep"] = {"samples_per_second": doc["ros"]["samples_per_second"],
                               "wall_time_s": doc["ros"]["wall_time_s"],
                               "cpu_percent": doc["ros"]["cpu_percent"],
                               "rms_error_mm": doc["controllers"][args.controller]["rms_error_mm"],
                               "error": doc.get("error")}
    print(json.dumps(out, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
