"""In-process closed-loop simulation of the thesis experiments.

    python -m robot_models.simulate --robot fivebar --controller all --duration 19 \\
        --hardware-effects --out results/fivebar

writes ``metrics.json``, ``summary.md`` and PNG plots to ``--out``.  ``--controller``
takes a name or ``all`` (the five controllers of Table 4.3 plus PD+ and PD with
compensation).  Without ``--hardware-effects`` the controller sees the exact state
and its effort is applied unchanged.
"""
from __future__ import annotations

import argparse
import json
import sys

from .base import ConfigError
from .control.controllers import CONTROLLER_ORDER, check_controller_name, make_controller
from .description import available_robots, load_description
from .reports.plots import write_plots
from .reports.summary import metrics, write_metrics, write_summary
from .simulation.closed_loop import run_closed_loop
from .trajectories import TrajectoryError, make_trajectory, with_duration


def build_run(desc, controller_name: str, duration: float | None, hardware_effects: bool,
              delay_samples: int | None, dt: float = 1e-3):
    """Everything one run needs: (controller, trajectory, kwargs for run_closed_loop)."""
    check_controller_name(controller_name)
    model = desc.model
    traj = make_trajectory(desc.trajectory, model.n)
    if duration is None:
        duration = traj.duration
    else:
        # the run's length is the trajectory's, as the ROS bringup sets trajectory.duration
        duration = float(duration)
        traj = with_duration(traj, duration)
    traj.validate(model)
    effort_limit = desc.chain.effort_limit if (hardware_effects and desc.chain is not None) else None
    ctrl = make_controller(controller_name, model, desc.gains_for(controller_name), effort_limit)
    if delay_samples is None:
        delay_samples = 1 if hardware_effects else 0
    kwargs = dict(duration=duration, dt=dt, q0=desc.initial_q,
                  chain=desc.chain if hardware_effects else None,
                  velocity_filter_hz=desc.velocity_filter_hz, delay_samples=delay_samples,
                  coulomb_smoothing=float(desc.simulation.get("coulomb_smoothing", 0.005)),
                  substeps=int(desc.simulation.get("substeps", 2)))
    return ctrl, traj, kwargs


def simulate_one(desc, controller_name: str, duration: float | None, hardware_effects: bool,
                 delay_samples: int | None):
    """One in-process run and its figures: (RunRecord, metrics). The one place that pairs a
    run with the robot's angular pose coordinates and effort units (the CLI, the stack's
    benchmark and tests compare against it)."""
    ctrl, traj, kw = build_run(desc, controller_name, duration, hardware_effects, delay_samples)
    rec = run_closed_loop(desc.model, ctrl, traj, **kw)
    return rec, metrics(rec, desc.model.angular_pose_indices, desc.model.effort_units)


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="python -m robot_models.simulate", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--robot", default="fivebar", help=f"robot name {available_robots()} or YAML path")
    ap.add_argument("--controller", default="all", help=f"one of {list(CONTROLLER_ORDER)} or 'all'")
    ap.add_argument("--duration", type=float, default=None, help="seconds (default: the trajectory's)")
    ap.add_argument("--out", required=True, help="output directory")
    ap.add_argument("--hardware-effects", action="store_true",
                    help="quantisation, limits, filtered velocity, one sample of delay")
    ap.add_argument("--delay", type=int, default=None, help="computation delay in samples "
                    "(default 1 with hardware effects, else 0)")
    ap.add_argument("--no-plots", action="store_true")
    args = ap.parse_args(argv)

    try:
        desc = load_description(args.robot)
        names = list(CONTROLLER_ORDER) if args.controller == "all" else [args.controller]
        names = [c for c in names if args.controller != "all" or c in desc.gains]
        records, per = {}, {}
        for name in names:
            records[name], per[name] = simulate_one(desc, name, args.duration, args.hardware_effects, args.delay)
            print(f"{name:20s} RMS {per[name]['rms_error_mm']:.4f} mm  max {per[name]['max_error_mm']:.4f} mm"
                  f"  real-time x{per[name].get('real_time_factor', 0):.0f}", file=sys.stderr)
        kw = build_run(desc, names[-1], args.duration, args.hardware_effects, args.delay)[2]   # for the notes
    except (ConfigError, TrajectoryError, ValueError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    extra = {"source": "robot_models.simulate (in-process)", "delay_samples": kw["delay_samples"]}
    write_metrics(args.out, desc.name, per, extra)
    effects = "with" if args.hardware_effects else "without"
    write_summary(args.out, desc.name, per,
                  f"{desc.name}: in-process simulation {effects} hardware effects",
                  notes=_notes(desc, args.hardware_effects, kw))
    if not args.no_plots:
        write_plots(args.out, records, desc.model.pose_names, desc.model.effort_units,
                    desc.model.angular_pose_indices)
    print(json.dumps({"out": args.out, "controllers": list(per)}))
    return 0


def _notes(desc, hardware_effects, kw) -> str:
    lines = [f"Plant: minimal joint-space model with friction, RK4 with {kw['substeps']} sub-steps per "
             f"1 ms period, Coulomb sign(v) smoothed as tanh(v/{kw['coulomb_smoothing']} {desc.model.joint_units[0]}/s)."]
    if hardware_effects and desc.chain is not None:
        a = desc.chain.actuators[0]
        lines.append(f"Hardware effects: {desc.chain.daq.dac_bits}-bit DAC ±{desc.chain.daq.dac_volts} V, "
                     f"encoder {a.encoder_counts_per_rev} counts/rev, velocity low-pass "
                     f"{desc.velocity_filter_hz} Hz, effort limit {desc.chain.effort_limit.tolist()}, "
                     f"{kw['delay_samples']} sample(s) of delay (values marked ASSUMPTION in the robot YAML).")
    return "\n".join(lines)


if __name__ == "__main__":
    sys.exit(main())
