"""Start the whole stack as separate processes, record a run, stop it, write the report.

    python -m stack_bringup.bringup --robot fivebar --controller computed_torque \\
        --mode lockstep --duration 19 --out results/fivebar-computed_torque

starts ``hw_bridge`` (``--backend sim``: the emulated DAQ, amplifiers and robot; or
``--backend hardware`` with ``--bridge-param can.interface:=socketcan`` ...), the
``forward_kinematics``, ``trajectory`` and ``controller`` nodes, each its own process
in the robot's namespace; records ``controller_state`` and ``/diagnostics`` from the
sample at which the trajectory started (after the start-up handshake) to its last
sample (``metrics`` says ``ok: false`` if the loop opened meanwhile); stops the nodes with SIGINT (the
bridge last, so the output is zeroed by its watchdog and then by its own shutdown);
checks that every process exited 0; and writes ``metrics.json`` (the shape of
``robot_models.simulate``'s, plus a ``ros`` section with the bridge's timing figures
and the CPU use of each process: ``cpu_percent`` over each process's life, start-up
included, and ``cpu_percent_running`` from the first recorded sample to the stop,
the recorder's - this process's - too), ``summary.md`` and the plots.

This is what ``ros2 launch fivebar_control sim.launch.py`` does for users with a full
ROS 2 install (``launch`` and ``launch_ros`` are not installable from PyPI).
"""
from __future__ import annotations

import argparse
import json
import os
import signal
import subprocess
import sys
import threading
import time

import rclpy
import rclpy.task

from robot_models.base import ConfigError
from robot_models.control import CONTROLLER_ORDER, check_controller_name
from robot_models.description import load_description
from robot_models.reports import metrics, write_metrics, write_plots, write_summary

from ros_plumbing.node_main import make_executor
from .recorder import Recorder

NODES = {
    # name: python module of the node's main()
    "controller": "pose_control.controller_node",
    "forward_kinematics": "pose_control.forward_kinematics_node",
    "trajectory": "pose_control.trajectory_node",
    "bridge": "hw_bridge.bridge_node",
}
START_ORDER = ("controller", "forward_kinematics", "trajectory", "bridge")
STOP_ORDER = ("trajectory", "controller", "forward_kinematics", "bridge")


def _cpu_seconds(pid: int) -> float | None:
    try:
        with open(f"/proc/{pid}/stat", encoding="ascii") as fh:
            fields = fh.read().rsplit(")", 1)[1].split()
        return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")
    except (OSError, IndexError, ValueError):
        return None


def wait_for_publisher(node, topic: str, stack: "Stack", timeout: float, settle: float = 0.3) -> str:
    """Wait until ``node`` sees a publisher of ``topic`` (relative to its namespace), then
    ``settle`` s more for the other side of the match; "" or why not."""
    t0 = time.monotonic()
    name = node.resolve_topic_name(topic)
    while node.count_publishers(name) == 0:
        dead = stack.dead()
        if dead:
            return f"{dead[0]} exited early with code {stack.procs[dead[0]].returncode}"
        if time.monotonic() - t0 > timeout:
            return f"no publisher of {name} within {timeout:.0f} s"
        time.sleep(0.05)
    time.sleep(settle)
    return ""


class Stack:
    """The four node processes of one run."""

    def __init__(self, robot: str, mode: str, params: dict[str, list[str]], env: dict, log_dir: str):
        self.robot = robot
        self.procs: dict[str, subprocess.Popen] = {}
        self.logs: dict[str, str] = {}
        self.cpu: dict[str, float] = {}
        self.cpu_window: dict[str, float] = {}
        self._window0: tuple[float, dict[str, float]] | None = None
        self.t_start: dict[str, float] = {}
        self.params = params
        self.mode = mode
        self.env = env
        self.log_dir = log_dir

    def start(self, name: str):
        cmd = [sys.executable, "-m", NODES[name], "--ros-args", "-r", f"__ns:=/{self.robot}",
               "-p", f"robot:={self.robot}", "-p", f"mode:={self.mode}"]
        for p in self.params.get(name, []):
            cmd += ["-p", p]
        log = os.path.join(self.log_dir, f"{name}.log")
        self.logs[name] = log
        fh = open(log, "w", encoding="utf-8")
        self.procs[name] = subprocess.Popen(cmd, stdout=fh, stderr=subprocess.STDOUT, env=self.env)
        self.t_start[name] = time.monotonic()

    def mark_window(self) -> None:
        """Start of the measured window: CPU from here to :meth:`stop` is ``cpu_window``
        (``cpu`` also counts each process's start-up: imports, compilation)."""
        self._window0 = (time.monotonic(), {n: _cpu_seconds(p.pid) for n, p in self.procs.items()})
        self._own0 = time.process_time()          # this process: the recorder

    def dead(self) -> list[str]:
        return [n for n, p in self.procs.items() if p.poll() is not None]

    def stop(self, timeout: float = 15.0) -> dict[str, int]:
        codes = {}
        if self._window0 is not None:
            self.cpu_window["recorder"] = 100.0 * (time.process_time() - self._own0) / max(
                time.monotonic() - self._window0[0], 1e-9)
        for name in STOP_ORDER:
            p = self.procs.get(name)
            if p is None:
                continue
            c = _cpu_seconds(p.pid)
            if c is not None:
                self.cpu[name] = 100.0 * c / max(time.monotonic() - self.t_start[name], 1e-9)
                if self._window0 is not None and self._window0[1].get(name) is not None:
                    t0, c0 = self._window0[0], self._window0[1][name]
                    self.cpu_window[name] = 100.0 * (c - c0) / max(time.monotonic() - t0, 1e-9)
            if p.poll() is None:
                p.send_signal(signal.SIGINT)
            try:
                codes[name] = p.wait(timeout)
            except subprocess.TimeoutExpired:
                p.kill()
                codes[name] = p.wait()
                codes[name] = -9
        return codes

    def tail(self, name: str, lines: int = 15) -> str:
        try:
            with open(self.logs[name], encoding="utf-8", errors="replace") as fh:
                return "".join(fh.readlines()[-lines:])
        except OSError:
            return ""


def run_stack(robot: str, controller: str, mode: str, duration: float, out: str, backend: str = "sim",
              extra: dict[str, list[str]] | None = None, timeout: float | None = None,
              plots: bool = True) -> dict:
    """Run the stack once; returns the metrics document (also written to ``out``)."""
    desc = load_description(robot)
    check_controller_name(controller)
    os.makedirs(out, exist_ok=True)
    env = dict(os.environ)
    env.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    env.setdefault("PYTHONUNBUFFERED", "1")
    os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", env["ROS_AUTOMATIC_DISCOVERY_RANGE"])
    params = {k: list(v) for k, v in (extra or {}).items()}
    params.setdefault("controller", []).insert(0, f"controller:={controller}")
    params.setdefault("bridge", []).insert(0, f"backend:={backend}")
    params.setdefault("trajectory", []).insert(0, f"trajectory.duration:={float(duration)}")
    stack = Stack(robot, mode, params, env, out)

    rclpy.init(args=None)
    recorder = Recorder(desc.model, duration, reliable=(mode == "lockstep"), namespace=f"/{robot}")
    executor = make_executor()
    executor.add_node(recorder)
    timeout = timeout if timeout is not None else 60.0 + (duration * (8.0 if mode == "lockstep" else 1.5))
    outcome = {"status": "ok", "why": ""}
    finished = rclpy.task.Future()
    t0 = time.monotonic()

    def monitor():
        """Ends the run (in a worker thread: the executor must spin in the main thread)."""
        marked = False
        while not recorder.done.wait(0.2):
            if not marked and recorder.received:
                stack.mark_window()            # the stack runs: the first sample is recorded
                marked = True
            dead = stack.dead()
            if dead:
                outcome.update(status="failed", why=f"{dead[0]} exited early with code "
                                                    f"{stack.procs[dead[0]].returncode}")
                break
            if time.monotonic() - t0 > timeout:
                outcome.update(status="failed", why=f"timed out after {timeout:.0f} s with "
                                                    f"{recorder.received} samples")
                break
        finished.set_result(True)

    try:
        for name in START_ORDER[:-1]:
            stack.start(name)
        # the bridge last, once the recorder is matched with the controller's state stream:
        # a volatile stream gives a late subscriber nothing of what was sent before, and a
        # record that starts late would silently be a different run
        why = wait_for_publisher(recorder, "controller_state", stack, timeout=60.0)
        if why:
            outcome.update(status="failed", why=why)
            finished.set_result(True)
        else:
            stack.start(START_ORDER[-1])
            threading.Thread(target=monitor, daemon=True).start()
        while not finished.done():
            executor.spin_until_future_complete(finished, timeout_sec=0.1)
    finally:
        wall = time.monotonic() - t0
        codes = stack.stop()
        executor.shutdown(timeout_sec=1.0)
        recorder.destroy_node()
        rclpy.try_shutdown()
    status, why = outcome["status"], outcome["why"]
    bad = {k: v for k, v in codes.items() if v != 0}
    if bad and status == "ok":
        status, why = "failed", f"non-zero exit codes {bad}"
    diag = {}
    for name, values in recorder.diagnostics.items():
        key = name.lstrip("/")
        if key.startswith(f"{robot}/"):
            diag[key[len(robot) + 1:].split(":")[0]] = values
    bridge = diag.get("hw_bridge", {})
    if status == "ok" and any(bridge.get(k, "0") != "0" for k in ("protection_trips", "interlock_faults")):
        # the robot was not under the controller's control for part of the run
        status, why = "failed", f"the bridge took the robot from the controller: {bridge.get('_message', '')}"
    rec, missing = recorder.record(desc.chain)
    rec.controller = controller
    if controller != "adaptive":
        rec.internal.pop("theta_hat", None)
    rec.ok = status == "ok"
    rec.reason = why
    traj = recorder.trajectory
    if rec.ok and traj is not None and traj.pauses:
        # the bridge stopped applying the commands during the run: not the experiment asked for
        rec.ok = False
        rec.reason = (f"the loop opened {traj.pauses} time(s): the trajectory paused and rejoined the path "
                      f"({traj.stood_s:.3f} s of path clock stood still)")
    m = metrics(rec, desc.model.angular_pose_indices, desc.model.effort_units)
    m["missing_samples"] = missing
    ros = {"mode": mode, "backend": backend, "wall_time_s": round(wall, 3),
           "samples_per_second": round(recorder.received / max(recorder.last_arrival - recorder.first_arrival,
                                                                1e-9), 1),
           "exit_codes": codes, "cpu_percent": {k: round(v, 1) for k, v in stack.cpu.items()},
           "cpu_percent_running": {k: round(v, 1) for k, v in stack.cpu_window.items()},
           "diagnostics": diag,
           "trajectory": None if traj is None else {"t0_ns": traj.t0_ns, "pauses": traj.pauses,
                                                     "stood_s": traj.stood_s, "state": traj.state}}
    doc_extra = {"source": "stack_bringup.bringup (ROS 2 stack)", "ros": ros}
    if status != "ok":
        doc_extra["error"] = why
        doc_extra["logs"] = {n: stack.tail(n) for n in stack.procs}
    write_metrics(out, robot, {controller: m}, doc_extra)
    write_summary(out, robot, {controller: m}, f"{robot}: ROS 2 stack, {controller}, {mode} mode, {backend} backend",
                  notes=f"{recorder.received} samples recorded, {missing} missing. Process logs: "
                        f"{', '.join(os.path.basename(v) for v in stack.logs.values())}.")
    if plots and recorder.received:
        write_plots(out, {controller: rec}, desc.model.pose_names, desc.model.effort_units,
                    desc.model.angular_pose_indices)
    doc = {"robot": robot, "controllers": {controller: m}, **doc_extra}
    return doc


def _param_list(values):
    out = {}
    for item in values or []:
        node, _, param = item.partition(":")
        if node not in NODES or ":=" not in param:
            raise SystemExit(f"--param {item!r}: expected NODE:NAME:=VALUE with NODE in {list(NODES)}")
        out.setdefault(node, []).append(param)
    return out


def main(argv=None, default_robot: str = "fivebar") -> int:
    ap = argparse.ArgumentParser(prog="bringup", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--robot", default=default_robot)
    ap.add_argument("--controller", default="computed_torque", help=f"one of {list(CONTROLLER_ORDER)}")
    ap.add_argument("--mode", default="lockstep", choices=("lockstep", "realtime"))
    ap.add_argument("--backend", default="sim", choices=("sim", "hardware"))
    ap.add_argument("--duration", type=float, default=None, help="seconds (default: the trajectory's)")
    ap.add_argument("--out", default=None, help="output directory (default results/<robot>-<controller>)")
    ap.add_argument("--param", action="append", metavar="NODE:NAME:=VALUE",
                    help="extra node parameter, e.g. bridge:can.channel:=can0 (repeatable)")
    ap.add_argument("--timeout", type=float, default=None)
    ap.add_argument("--no-plots", action="store_true")
    args = ap.parse_args(argv)
    try:
        desc = load_description(args.robot)
        check_controller_name(args.controller)
    except ConfigError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    duration = args.duration if args.duration is not None else float(desc.trajectory.get("duration", 10.0))
    out = args.out or os.path.join("results", f"{args.robot}-{args.controller}")
    doc = run_stack(args.robot, args.controller, args.mode, duration, out, args.backend,
                    _param_list(args.param), args.timeout, not args.no_plots)
    m = doc["controllers"][args.controller]
    print(json.dumps({"out": out, "rms_error_mm": m["rms_error_mm"], "max_error_mm": m["max_error_mm"],
                      "missing_samples": m["missing_samples"], "error": doc.get("error")}))
    return 0 if "error" not in doc else 1


if __name__ == "__main__":
    sys.exit(main())
