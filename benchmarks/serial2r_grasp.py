"""Serial2R grasp task: do the motor torques rise in the closed phase (seed 000's claim)?

    PYTHONPATH=src/robot_models python benchmarks/serial2r_grasp.py --out results/serial2r_grasp

Runs :func:`robot_models.serial_arms.simulate_grasp` (open phase: move to the object;
closed phase: the tool pivots about the held object) with several choices of the
internal force that the redundantly actuated closed chain leaves free, and sweeps the
holding force at the grasp configuration.  Prints one JSON document (peak / RMS motor
torques per phase and their ratios) and writes ``grasp_torques.png`` and
``holding_force_sweep.png`` to ``--out``.
"""
from __future__ import annotations

import argparse
import json
import math
import os
import sys

import numpy as np

from robot_models.serial_arms import GraspTask, Serial2R, plot_grasp, simulate_grasp


def holding_force_sweep(model: Serial2R, task: GraspTask, forces) -> dict:
    """Static motor torques at the grasp configuration (tool vertical on the object)
    versus the normal force F the tool presses with, and the open-phase holding torques."""
    wrist = np.asarray(task.contact) + np.array([0.0, model.tool_length])
    q = model.inverse_kinematics(wrist).q
    th = model.absolute_angles(q)
    cc = model.closed_chain(task.contact)
    qp = np.array([th[0], th[1], -math.pi / 2])
    tau_open = model.g(q)
    taus = np.array([cc.distribute(qp, 0.0, 0.0, float(F))[0] for F in forces])
    tmin, lam = cc.distribute(qp, 0.0, 0.0, None)
    return {"forces_n": [float(f) for f in forces], "tau_nm": taus.tolist(), "tau_open_nm": tau_open.tolist(),
            "tau_min_norm_nm": tmin.tolist(), "min_norm_normal_force_n": float(lam[1])}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--out", required=True)
    ap.add_argument("--forces", default="0,20,60", help="holding forces to simulate, N (comma separated)")
    args = ap.parse_args(argv)
    os.makedirs(args.out, exist_ok=True)
    model = Serial2R()
    runs = {}
    summaries = {}
    cases = [("min-norm torques (F free)", None)] + [(f"F = {float(f):g} N", float(f))
                                                      for f in args.forces.split(",")]
    for label, F in cases:
        rec = simulate_grasp(model, GraspTask(normal_force=F))
        runs[label] = rec
        summaries[label] = rec.summary()
    plot_grasp(runs, os.path.join(args.out, "grasp_torques.png"))

    base = GraspTask()
    forces = np.linspace(0.0, 250.0, 251)
    sweep = holding_force_sweep(model, base, forces)
    taus = np.array(sweep["tau_nm"])
    open_peak = np.array(summaries[cases[1][0]]["open"]["peak_abs_nm"])
    ratio = np.max(np.abs(taus) / open_peak, axis=1)
    above = np.nonzero(ratio > 1.5)[0]
    sweep["force_for_1p5x_open_peak_n"] = float(forces[above[0]]) if above.size else None
    below = np.argmin(np.linalg.norm(taus, axis=1))
    sweep["force_of_smallest_torques_n"] = float(forces[below])

    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    fig, ax = plt.subplots(figsize=(8, 4))
    for j, name in enumerate(("τ1 shoulder", "τ2 elbow")):
        ax.plot(forces, taus[:, j], label=f"{name}, closed (tool presses with F)")
        ax.axhline(sweep["tau_open_nm"][j], ls="--", lw=0.8, color=f"C{j}", label=f"{name}, open (holding)")
    ax.set_xlabel("normal force F the tool presses on the surface [N]")
    ax.set_ylabel("static motor torque [N·m]")
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=8)
    ax.set_title("Serial2R at the grasp pose: torques vs holding force")
    fig.tight_layout()
    fig.savefig(os.path.join(args.out, "holding_force_sweep.png"), dpi=110)
    plt.close(fig)

    doc = {"task": {k: getattr(base, k) for k in ("contact", "open_time", "settle_time", "closed_time",
                                                  "hold_time", "tool_angle_goal", "omega", "dt")},
           "tool_length_m": model.tool_length, "runs": summaries,
           "sweep": {k: v for k, v in sweep.items() if k not in ("tau_nm", "forces_n")},
           "files": ["grasp_torques.png", "holding_force_sweep.png"]}
    json.dump(doc, sys.stdout, indent=2)
    sys.stdout.write("\n")
    with open(os.path.join(args.out, "grasp.json"), "w", encoding="utf-8") as fh:
        json.dump(doc, fh, indent=2)
        fh.write("\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
