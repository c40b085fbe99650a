#!/usr/bin/env python3
"""Per-step cost of the pose-space control laws and the simulator's speed.

Prints one JSON document:

* ``state_us``: ``model.state_from_joints`` (direct kinematics + Ms, Cs, J_A ...)
* ``control_step_us[<law>]``: one full control step as the controller node does it,
  ``state_from_joints`` + ``controller.compute`` (median and p99 over the samples of
  the robot's trajectory)
* ``real_time_factor[<law>]``: simulated seconds per wall second of the compiled
  closed loop with hardware effects (JIT compilation excluded)

    python benchmarks/bench_models.py --robot fivebar [--samples 20000]
"""
from __future__ import annotations

import argparse
import json
import os
import platform
import sys
import time

import numpy as np

from robot_models.control import CONTROLLER_ORDER, Reference
from robot_models.description import load_description
from robot_models.simulate import build_run
from robot_models.simulation import run_closed_loop


def percentiles(ns: np.ndarray) -> dict:
    us = ns / 1e3
    return {"median": round(float(np.median(us)), 2), "p99": round(float(np.percentile(us, 99)), 2),
            "max": round(float(us.max()), 2)}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--robot", default="fivebar")
    ap.add_argument("--samples", type=int, default=20000)
    ap.add_argument("--sim-seconds", type=float, default=None, help="default: the trajectory's duration")
    args = ap.parse_args(argv)

    desc = load_description(args.robot)
    model = desc.model
    names = [c for c in CONTROLLER_ORDER if c in desc.gains]
    # realistic inputs: the states along a simulated run of the robot's trajectory
    ctrl, traj, kw = build_run(desc, "computed_torque", None, True, 1)
    rec = run_closed_loop(model, ctrl, traj, **kw)
    idx = np.linspace(0, rec.samples - 1, min(args.samples, rec.samples)).astype(int)
    qs = rec.q[idx]
    vel = np.gradient(rec.q, rec.t, axis=0)[idx]
    refs = [Reference(*traj.sample(rec.t[i])) for i in idx]

    out = {"robot": args.robot, "machine": {"cpus": os.cpu_count(), "python": sys.version.split()[0],
                                            "platform": platform.platform()},
           "samples": int(len(idx))}
    for _ in range(200):                      # warm-up (JIT, caches)
        model.state_from_joints(qs[0], vel[0])
    t_state = np.empty(len(idx), dtype=np.int64)
    for k in range(len(idx)):
        t0 = time.perf_counter_ns()
        model.state_from_joints(qs[k], vel[k])
        t_state[k] = time.perf_counter_ns() - t0
    out["state_us"] = percentiles(t_state)

    steps = {}
    rtf = {}
    for name in names:
        c, traj_n, kw_n = build_run(desc, name, None, True, 1)
        for _ in range(200):
            c.compute(model.state_from_joints(qs[0], vel[0]), refs[0], 1e-3)
        c.reset()
        t = np.empty(len(idx), dtype=np.int64)
        for k in range(len(idx)):
            t0 = time.perf_counter_ns()
            st = model.state_from_joints(qs[k], vel[k])
            c.compute(st, refs[k], 1e-3)
            t[k] = time.perf_counter_ns() - t0
        steps[name] = percentiles(t)
        if args.sim_seconds is not None:
            kw_n["duration"] = args.sim_seconds
        r = run_closed_loop(model, c, traj_n, **kw_n)
        rtf[name] = round(float(r.t[-1] / r.wall_time), 1)
    out["control_step_us"] = steps
    out["real_time_factor"] = rtf
    out["goals"] = {"computed_torque_median_us": 50 if args.robot != "hexapod" else 200,
                    "real_time_factor": 50}
    print(json.dumps(out, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
