"""Start the whole stack as separate processes, record a run, stop it, write the report.

    python -m stack_bringup.bringup --robot fivebar --controller computed_torque \\
        --mode lockstep --duration 19 --out results/fivebar-computed_torque

starts ``hw_bridge`` (``--backend sim``: the emulated DAQ, amplifiers and robot; or
``--backend hardware`` with ``--bridge-param can.interface:=socketcan`` ...), the
``forward_kinematics``, ``trajectory`` and ``controller`` nodes, each its own process
in the robot's namespace; records every topic of the stack into ``run.mcap`` in the
output directory (a rosbag2 MCAP file: ``ros2 bag info``, Foxglove, PlotJuggler;
``--no-record``: only what the report needs, in memory) until the trajectory's last
sample; stops the nodes with SIGINT (the
bridge last, so the output is zeroed by its watchdog and then by its own shutdown);
checks that every process exited 0; and writes, from the recording
(:mod:`stack_bringup.report`, the same as ``python -m stack_bringup.report run.mcap``),
``metrics.json`` (the shape of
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
from robot_models.controllers import CONTROLLER_ORDER, check_controller_name
from robot_models.description import load_description
from ros_plumbing.node_main import make_executor
from .recorder import Recorder
from .report import write_report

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
              plots: bool = True, record: bool = True) -> dict:
    """Run the stack once, recorded into ``out``/run.mcap (``record``: else only what the
    report needs, in memory); returns the metrics document of the report (also written to
    ``out``), computed from the recording."""
    load_description(robot)              # a bad robot name fails here, before any process starts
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
    run_info = {"robot": robot, "controller": controller, "mode": mode, "backend": backend, "duration": duration,
                "source": "stack_bringup.bringup (ROS 2 stack)"}
    recorder = Recorder(duration, mode, namespace=f"/{robot}",
                        path=os.path.join(out, "run.mcap") if record else None, run_info=run_info)
    executor = make_executor()
    executor.add_node(recorder)
    timeout = timeout if timeout is not None else 60.0 + (duration * (8.0 if mode == "lockstep" else 1.5))
    outcome = {"status": "ok", "why": ""}
    finished = rclpy.task.Future()
    t0 = time.monotonic()

    def monitor():
        """Ends the run (in a worker thread: the executor must spin in the main thread)."""
        marked = False
        t_run = time.monotonic()               # the bridge has started: the run's time starts now
        while not recorder.done.wait(0.2):
            if not marked and recorder.received:
                stack.mark_window()            # the stack runs: the first sample is recorded
                marked = True
            dead = stack.dead()
            if dead:
                outcome.update(status="failed", why=f"{dead[0]} exited early with code "
                                                    f"{stack.procs[dead[0]].returncode}")
                break
            if time.monotonic() - t_run > timeout:
                outcome.update(status="failed", why=f"timed out after {timeout:.0f} s with "
                                                    f"{recorder.received} samples")
                break
        finished.set_result(True)

    try:
        for name in START_ORDER[:-1]:
            stack.start(name)
        # the bridge last, once the recorder is matched with the other nodes' streams: a
        # volatile stream gives a late subscriber nothing of what was sent before, and a
        # record that starts late would silently be a different run
        for topic in recorder.upstream_topics():
            # the nodes check their configuration before they publish (the trajectory its whole
            # path): minutes on a loaded 2-core machine; a node that dies is seen at once
            why = wait_for_publisher(recorder, topic, stack, timeout=180.0)
            if why:
                break
        if why:
            outcome.update(status="failed", why=why)
            finished.set_result(True)
        else:
            stack.start(START_ORDER[-1])
            threading.Thread(target=monitor, daemon=True).start()
        while not finished.done():
            executor.spin_until_future_complete(finished, timeout_sec=0.1)
        recorder.drain(executor)
    finally:
        wall = time.monotonic() - t0
        codes = stack.stop()
        executor.shutdown(timeout_sec=1.0)
        status, why = outcome["status"], outcome["why"]
        bad = {k: v for k, v in codes.items() if v != 0}
        if bad and status == "ok":
            status, why = "failed", f"non-zero exit codes {bad}"
        result = {"status": status, "why": why, "wall_time_s": round(wall, 3), "exit_codes": json.dumps(codes),
                  "cpu_percent": json.dumps({k: round(v, 1) for k, v in stack.cpu.items()}),
                  "cpu_percent_running": json.dumps({k: round(v, 1) for k, v in stack.cpu_window.items()}),
                  "log_files": ", ".join(os.path.basename(v) for v in stack.logs.values())}
        if status != "ok":
            result["logs"] = json.dumps({n: stack.tail(n) for n in stack.procs})
        recorder.close(result)
        recorder.destroy_node()
        rclpy.try_shutdown()
    return write_report(recorder.recording(), out, plots=plots)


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
    ap.add_argument("--no-record", action="store_true", help="do not write run.mcap (the report is computed "
                    "from controller_state and /diagnostics kept in memory)")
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
                    _param_list(args.param), args.timeout, not args.no_plots, not args.no_record)
    m = doc["controllers"][args.controller]
    print(json.dumps({"out": out, "rms_error_mm": m["rms_error_mm"], "max_error_mm": m["max_error_mm"],
                      "missing_samples": m["missing_samples"], "error": doc.get("error")}))
    return 0 if "error" not in doc else 1


if __name__ == "__main__":
    sys.exit(main())
