"""Per-step cost of the Hexapod model in the 1 kHz path, and the simulator's speed.

    PYTHONPATH=src/robot_models python benchmarks/bench_hexapod.py [--samples 5000]

prints one JSON document:

* ``direct_kinematics_us``: Newton-Raphson phi(q) warm-started from the previous
  sample (the compiled kernel called from Python), along the thesis trajectory;
* ``forward_kinematics_api_us``: the same through ``Hexapod.forward_kinematics``
  (KinematicsResult and the pose, warm start passed as ``guess``);
* ``state_from_joints_us``: everything a controller needs (DK, S, S_dot, J_A, Ms, Cs, gs);
* ``computed_torque_step_us``: ``state_from_joints`` + ``ComputedTorque.compute``, what the
  controller node does per sample (goal: <= 200 us median); ``adaptive_step_us`` the same
  for the adaptive law (state + 6x20 regressor + estimate update);
* ``simulation``: the compiled closed loop (computed torque on the thesis trajectory,
  RK4 plant with friction) as a real-time factor, the JIT compile excluded by a short
  warm-up run first.

Each ``*_us`` entry has the median and the 99th percentile in microseconds.  The
samples are the joint positions and velocities of the desired motion, so the warm
start sees the step sizes of a real run.  Wall-clock figures depend on the machine and
its load (reported as ``loadavg``); they are never asserted in the unit tests.
"""
from __future__ import annotations

import argparse
import json
import os
import platform
import time

import numpy as np

from robot_models.control import ComputedTorque, Reference, make_controller
from robot_models.description import load_description
from robot_models.hexapod.kinematics import _dk_solve
from robot_models.simulation import run_closed_loop
from robot_models.trajectories import make_trajectory


def stats(ns: list[int]) -> dict:
    us = np.asarray(ns, dtype=float) / 1e3
    return {"median": round(float(np.median(us)), 2), "p99": round(float(np.percentile(us, 99)), 2),
            "samples": int(us.size)}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--samples", type=int, default=5000, help="1 kHz samples of the trajectory timed")
    ap.add_argument("--sim-duration", type=float, default=30.0, help="simulated seconds for the real-time factor")
    args = ap.parse_args(argv)

    desc = load_description("hexapod")
    model = desc.model
    traj = make_trajectory(desc.trajectory, model.n)
    dt = 1e-3
    t0 = 8.0                                   # into the motion, where every axis moves
    samples = []
    for k in range(args.samples):
        chi, chid, chidd = traj.sample(t0 + k * dt)
        st = model.state_from_pose(chi, chid)
        if not st.ok:
            raise SystemExit(f"trajectory sample {k}: {st.reason}")
        samples.append((st.q.copy(), st.qd.copy(), Reference(chi.copy(), chid.copy(), chidd.copy())))

    # --- direct kinematics kernel, warm-started from the previous sample
    aux = model.kernel_params()
    guess = model.home_phi
    phi = np.empty(3)
    _dk_solve(samples[0][0], aux, guess, phi)          # compile / warm
    guess = phi.copy()
    ns, iters = [], []
    for q, _, _ in samples:
        a = time.perf_counter_ns()
        code, it, _ = _dk_solve(q, aux, guess, phi)
        ns.append(time.perf_counter_ns() - a)
        if code != 0:
            raise SystemExit(f"direct kinematics failed: {model.reason_for(code)}")
        guess[:] = phi
        iters.append(it)
    dk = stats(ns)
    dk["iterations_median"] = float(np.median(iters))
    dk["iterations_max"] = int(np.max(iters))

    # --- the Python API
    res = model.forward_kinematics(samples[0][0])
    ns = []
    for q, _, _ in samples:
        a = time.perf_counter_ns()
        res = model.forward_kinematics(q, guess=res.rho[6:])
        ns.append(time.perf_counter_ns() - a)
    fk_api = stats(ns)

    # --- state from joints (warm start kept in the model)
    model.reset_warm_start()
    model.state_from_joints(*samples[0][:2])
    ns = []
    for q, qd, _ in samples:
        a = time.perf_counter_ns()
        st = model.state_from_joints(q, qd)
        ns.append(time.perf_counter_ns() - a)
    sfj = stats(ns)

    # --- one control step: state + law (computed torque; adaptive with its 20-column regressor)
    steps = {}
    for name in ("computed_torque", "adaptive"):
        ctrl = make_controller(name, model, desc.gains_for(name), desc.chain.effort_limit)
        ctrl.compute(model.state_from_joints(*samples[0][:2]), samples[0][2], dt)
        ns = []
        for q, qd, ref in samples:
            a = time.perf_counter_ns()
            out = ctrl.compute(model.state_from_joints(q, qd), ref, dt)
            ns.append(time.perf_counter_ns() - a)
            if not out.ok:
                raise SystemExit(f"{name} control step failed: {out.reason}")
        steps[name] = stats(ns)
    ct = steps["computed_torque"]

    # --- the compiled closed loop: warm-up (JIT), then the timed run
    sim_ctrl = ComputedTorque(model, desc.gains_for("computed_torque"))
    kw = dict(dt=dt, q0=desc.initial_q, coulomb_smoothing=float(desc.simulation.get("coulomb_smoothing", 0.001)),
              substeps=int(desc.simulation.get("substeps", 2)))
    a = time.perf_counter()
    run_closed_loop(model, sim_ctrl, traj, duration=0.05, **kw)
    compile_s = time.perf_counter() - a
    rec = run_closed_loop(model, sim_ctrl, traj, duration=args.sim_duration, **kw)
    if not rec.ok:
        raise SystemExit(f"simulation failed: {rec.reason}")
    sim = {"controller": "computed_torque", "simulated_s": args.sim_duration, "wall_s": round(rec.wall_time, 3),
           "real_time_factor": round(args.sim_duration / rec.wall_time, 2),
           "us_per_simulated_ms": round(1e3 * rec.wall_time / args.sim_duration, 1),   # wall us per 1 ms step
           "substeps": kw["substeps"], "first_call_with_jit_s": round(compile_s, 2)}

    doc = {"robot": "hexapod", "python": platform.python_version(), "cpus": os.cpu_count(),
           "loadavg": [round(v, 2) for v in os.getloadavg()],
           "direct_kinematics_us": dk, "forward_kinematics_api_us": fk_api,
           "state_from_joints_us": sfj, "computed_torque_step_us": ct,
           "adaptive_step_us": steps["adaptive"],
           "computed_torque_goal_us": 200, "simulation": sim}
    print(json.dumps(doc, indent=2))
    return 0


if __name__ == "__main__":
    raise SystemExit(main())
