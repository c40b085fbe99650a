"""Compile every numba kernel the nodes of a robot use, once, at install time.

A node that starts with an empty numba cache compiles its kernels first: 11-15 s per
node on the 2-core VM after a fresh ``colcon build``, 23-29 s when the four start at
once (docs/PERFORMANCE.md, "Start-up").  ``stack_bringup``'s ``setup.py`` runs this
after installing, so that the caches next to the installed modules (numba writes them
to ``__pycache__/*.nbi|*.nbc`` beside the source it compiled) already hold every
kernel and a node's first start only loads them::

    python -m stack_bringup.warm [--robot fivebar --robot hexapod]

For each robot (default: those with a bringup package, :data:`ROBOTS`; one process per
robot, two at a time) it builds each node of the stack in-process exactly as its own
process does at start-up - trajectory, forward kinematics, the controller with every
law, the bridge with the emulated hardware (lockstep, so no deadline and no realtime
priority) - and destroys it; the nodes' own warm-ups (a control step at home, the
plant's first step, ...) compile what their first sample would.  No node spins; DDS
stays on this machine (``ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST``) in the domain
:data:`DOMAIN`, under the namespace ``/<robot>_warm``.  Prints one line per robot:
the kernels compiled and where the cache is.  Exit code 1 when a node could not be
built (the install is usable; its nodes then compile at their first start).
"""
from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time

#: the robots that have a bringup package (fivebar_control, hexapod_control)
ROBOTS = ("fivebar", "hexapod")
#: the ROS domain of the warm-up's nodes (none of them spins or talks to anything)
DOMAIN = 231


def warm_robot(robot: str) -> dict:
    """Build and destroy every node of ``robot`` in this process; what was compiled."""
    import rclpy

    import robot_models
    from hw_bridge.bridge_node import BridgeNode
    from pose_control.controller_node import ControllerNode
    from pose_control.forward_kinematics_node import ForwardKinematicsNode
    from pose_control.trajectory_node import TrajectoryNode
    from robot_models.control import CONTROLLER_ORDER
    from ros_plumbing.node_main import shut_down
    from ros_plumbing.stalls import activity

    proc = activity()
    t0 = time.monotonic()
    built = []

    def build(name, factory, params=()):
        args = ["stack_bringup.warm", "--ros-args", "-r", f"__ns:=/{robot}_warm",
                "--log-level", "warn"]
        for p in params:
            args += ["-p", p]
        rclpy.init(args=args)
        try:
            shut_down(factory())
            built.append(name)
        finally:
            rclpy.try_shutdown()

    build("trajectory", lambda: TrajectoryNode(robot))
    build("forward_kinematics", lambda: ForwardKinematicsNode(robot))
    for law in CONTROLLER_ORDER:
        build(f"controller:{law}", lambda: ControllerNode(robot), [f"controller:={law}"])
    build("bridge", lambda: BridgeNode(default_robot=robot), ["mode:=lockstep", "backend:=sim"])
    return {"robot": robot, "nodes": len(built), "kernels_compiled": proc.compiles,
            "compile_s": round(proc.compile_s, 1),
            "compiled": sorted({name.rsplit(".", 1)[-1] for _, _, name in proc.compile_events}), "wall_s": round(time.monotonic() - t0, 1),
            "cache_beside": os.path.dirname(robot_models.__file__)}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="stack_bringup.warm", description=__doc__.split("\n\n")[0])
    ap.add_argument("--robot", action="append", help=f"robot to warm (repeatable; default {list(ROBOTS)})")
    ap.add_argument("--jobs", type=int, default=2, help="robots warmed at once (one process each)")
    ap.add_argument("--in-process", action="store_true", help=argparse.SUPPRESS)
    args = ap.parse_args(argv)
    robots = args.robot or list(ROBOTS)
    if args.in_process:
        for robot in robots:
            print(json.dumps(warm_robot(robot)), flush=True)
        return 0
    env = dict(os.environ, ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST", ROS_DOMAIN_ID=str(DOMAIN))
    env.pop("NUMBA_CACHE_DIR", None)            # the cache beside the installed modules
    pending, running, failed = list(robots), [], 0
    while pending or running:
        while pending and len(running) < max(1, args.jobs):
            robot = pending.pop(0)
            running.append((robot, subprocess.Popen(
                [sys.executable, "-m", "stack_bringup.warm", "--in-process", "--robot", robot], env=env,
                stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)))
        robot, p = running.pop(0)
        out, _ = p.communicate()
        lines = [line for line in out.splitlines() if line.startswith("{")]
        if p.returncode == 0 and lines:
            print(f"stack_bringup.warm: {lines[-1]}", flush=True)
        else:
            failed += 1
            print(f"stack_bringup.warm: {robot} failed (exit code {p.returncode}); its nodes will compile "
                  f"their kernels at their first start:\n{out[-3000:]}", flush=True)
    return 1 if failed else 0


if __name__ == "__main__":
    sys.exit(main())
