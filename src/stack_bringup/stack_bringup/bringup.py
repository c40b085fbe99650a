"""Start the whole stack as separate processes, record a run, stop it, write the report.

    python -m stack_bringup.bringup --robot fivebar --controller computed_torque \\
        --mode lockstep --duration 19 --out results/fivebar-computed_torque

starts ``hw_bridge`` (``--backend sim``: the emulated DAQ, amplifiers and robot; or
``--backend hardware`` with ``--param bridge:can.interface:=socketcan`` ...), the
``forward_kinematics``, ``trajectory`` and ``controller`` nodes, each its own process
in the robot's namespace; records ``controller_state``, ``bridge_state``,
``trajectory_state`` and ``/diagnostics`` from the sample at which the trajectory
started (after the start-up handshake) to its last sample; stops the nodes with SIGINT (the
bridge last, so the output is zeroed by its watchdog and then by its own shutdown);
and writes ``metrics.json`` (the shape of ``robot_models.simulate``'s, plus ``ok``,
``error``, a ``control`` section - was the robot under control, and what the run lost -
and a ``ros`` section with the bridge's figures, each process's exit code, CPU use and
``process-stats`` line), ``summary.md`` and the plots.

The run **fails** (exit code 1, ``"ok": false``, the reason in ``error``) when

* a node process exits before the end (named, with its exit code and log tail);
* the bridge faults or is e-stopped (``bridge_state``), or stays in ``timeout`` (no
  command applied) for ``TIMEOUT_LIMIT_S``: the bringup stops the stack at once
  (within ~1-2 s) and writes the report with what it has;
* no new sample is recorded for ``STALL_LIMIT_S`` once the experiment started, or no
  ``bridge_state`` arrives for ``BRIDGE_STATE_LIMIT_S`` (the bridge or the link to it lost;
  in realtime the limit grows by how late this process takes ``controller_state``, up to
  ``MAX_BEHIND_S``: the state is late in the same queue);
* another stack's emulated bridge publishes in the same ROS domain (its figures would
  mix with this run's);
* the bridge applied a fresh command in fewer than ``--min-applied-percent`` (99) of
  the sample periods of the experiment (from the loop closing to the last sample;
  bridge_state's sample and commands-applied counters), or more than
  ``--max-missing-percent`` (1) of the experiment's samples are missing from the record;
* ``--timeout`` passes first (default 120 s + 1.5 x the duration, 8 x in lockstep).

SIGINT/SIGTERM to the bringup stops the stack the same way, writes the report
(``error``: "interrupted (SIGINT)") and exits 130 (143 for SIGTERM).  A bridge that
starts disabled (the hardware backend, or ``auto_enable:=false``) waits for its
``enable`` service: the bringup says so after ``DISABLED_NOTICE_S`` and keeps waiting
(up to ``--timeout``); ``--enable`` calls the service itself once the bridge is up and
the controller publishes ``effort_command`` (the DAQ's watchdog is armed from the enable on).
The experiment starts at the enable: commands computed before it were not applied
and are not part of the record.  Exit code 2: a bad argument.

``--backend remote`` starts no bridge: the bridge runs on another machine (the robot's
PC, ``ros2 run hw_bridge bridge_node --ros-args -r __ns:=/fivebar -p backend:=hardware
...`` there, README "The stack on two machines"); the bringup starts forward kinematics,
trajectory and controller here, waits up to ``REMOTE_BRIDGE_WAIT_S`` for that bridge's
``bridge_state``, and judges and reports the run from it as from its own.  The remote
bridge keeps running after the run (in ``timeout``, zero output, once the controller
stopped).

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
import warnings

import numpy as np
import rclpy
import rclpy.task

from robot_models.base import ConfigError
from robot_models.control import CONTROLLER_ORDER, check_controller_name
from robot_models.description import load_description
from robot_models.reports import metrics, write_metrics, write_plots, write_summary

from ros_plumbing.node_main import PROCESS_STATS, make_executor
from .record import Record
from .recorder import Recorder, missing_runs
from .report import analyse
from .rosbag2_mcap import BagError, BagWriter, read_bag

NODES = {
    # name: python module of the node's main()
    "controller": "pose_control.controller_node",
    "forward_kinematics": "pose_control.forward_kinematics_node",
    "trajectory": "pose_control.trajectory_node",
    "bridge": "hw_bridge.bridge_node",
}
START_ORDER = ("controller", "forward_kinematics", "trajectory", "bridge")
STOP_ORDER = ("trajectory", "controller", "forward_kinematics", "bridge")

#: the run fails below this share of the experiment's sample periods with a fresh command applied
MIN_APPLIED_PERCENT = 99.0
#: ... or above this share of the experiment's samples missing from the record
MAX_MISSING_PERCENT = 1.0
#: seconds without a new recorded sample, once the experiment started: the stack stalled
STALL_LIMIT_S = 10.0
#: seconds without a bridge_state (sent every 20 ms) that end the run: the bridge, or the
#: link to it (``--backend remote``), is lost
BRIDGE_STATE_LIMIT_S = 3.0
#: ... extended by how far behind the stack this process takes the messages, up to this
MAX_BEHIND_S = 20.0
#: a gap of the bringup's own 10 Hz check longer than this: the process itself did not run
SELF_STALL_S = 0.5
#: seconds in the bridge's ``timeout`` state (no command applied) that end the run
TIMEOUT_LIMIT_S = 2.0
#: the default --timeout is this + 1.5 x the duration (8 x in lockstep): the four nodes'
#: start-up took up to 60 s on this 2-core VM when other sessions loaded it (load 15)
START_UP_ALLOWANCE_S = 120.0
#: seconds the bringup waits for the bridge_state of a bridge it did not start (--backend remote)
REMOTE_BRIDGE_WAIT_S = 60.0
#: the --backend values: the bridge's own two, and a bridge on another machine
BACKENDS = ("sim", "hardware", "remote")
#: seconds a disabled bridge waits before the bringup says that it waits for ``enable``
DISABLED_NOTICE_S = 2.0
#: exit codes of an interrupted run
INTERRUPTED_EXIT = {signal.SIGINT: 130, signal.SIGTERM: 143}
#: the bridge's /diagnostics values copied into the report's ``control`` section
BRIDGE_FIGURES = ("samples", "commands_applied", "timeouts", "resumes", "skipped_samples", "missed_deadlines",
                  "feedback_missing", "faults", "estops", "commands_rejected", "commands_ignored_state",
                  "lockstep_timeouts", "device_watchdog_trips", "device_state", "stalls_over_20ms",
                  "stall_histogram_ms", "stall_1", "stall_2", "stall_3")


def _cpu_seconds(pid: int) -> float | None:
    try:
        with open(f"/proc/{pid}/stat", encoding="ascii") as fh:
            fields = fh.read().rsplit(")", 1)[1].split()
        return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")
    except (OSError, IndexError, ValueError):
        return None


def _memory_mb(pid: int | str = "self") -> dict | None:
    """Resident memory of a process now and at its peak (VmRSS, VmHWM), MB; None if gone."""
    out = {}
    try:
        with open(f"/proc/{pid}/status", encoding="ascii") as fh:
            for line in fh:
                key, _, value = line.partition(":")
                if key in ("VmRSS", "VmHWM"):
                    out["rss_mb" if key == "VmRSS" else "peak_mb"] = round(int(value.split()[0]) / 1024, 1)
    except (OSError, ValueError, IndexError):
        return None
    return out or None


#: --enable: a refusal for one of these (transient) reasons is tried again, every 0.5 s, up
#: to ENABLE_TRIES calls in all (a stall of the bridge leaves its protection without a fresh
#: sample for a moment: "no recent feedback"); any other refusal fails the run at once
ENABLE_RETRY_WHEN = ("no recent feedback from the DAQ",)
ENABLE_TRIES = 6
#: --enable: this long after the readers of joint_states and the controller's publisher
#: are in the ROS graph (s)
ENABLE_SETTLE_S = 1.0
#: what the nodes started before the bridge publish and the recording takes: the bridge
#: starts once this process sees a publisher of each (volatile streams give a late
#: subscriber nothing of what was sent before it matched)
BEFORE_BRIDGE_TOPICS = ("controller_state", "effort_command", "pose", "configuration", "desired")


def wait_for_publisher(node, topics, stack: "Stack", timeout: float, settle: float = 0.3,
                       stop=lambda: False) -> str:
    """Wait until ``node`` sees a publisher of each of ``topics`` (a name or names,
    relative to its namespace), then ``settle`` s more for the other side of the match;
    "" or why not (``stop()``: give up)."""
    t0 = time.monotonic()
    for topic in ((topics,) if isinstance(topics, str) else topics):
        name = node.resolve_topic_name(topic)
        while node.count_publishers(name) == 0:
            dead = stack.dead()
            if dead:
                return stack.exited(dead[0])
            if stop():
                return "stopped"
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
        self.memory: dict[str, dict] = {}     # each process's resident memory at the end of the run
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

    def exited(self, name: str) -> str:
        code = self.procs[name].returncode
        how = f"killed by {signal.Signals(-code).name}" if code < 0 else f"exit code {code}"
        return f"the {name} process exited during the run ({how})"

    def stop(self, timeout: float = 20.0) -> dict[str, int]:
        """SIGINT to the three nodes at once, then to the bridge (whose shutdown zeroes the
        output); a process still running after ``timeout`` s is killed (code -9)."""
        codes = {}
        now = time.monotonic()
        if self._window0 is not None:
            self.cpu_window["recorder"] = 100.0 * (time.process_time() - self._own0) / max(now - self._window0[0], 1e-9)
        self.memory = {name: m for name, p in self.procs.items() if (m := _memory_mb(p.pid)) is not None}
        self.memory["recorder"] = _memory_mb()        # this process: the recording and the report
        for name, p in self.procs.items():
            c = _cpu_seconds(p.pid)
            if c is not None:
                self.cpu[name] = 100.0 * c / max(now - self.t_start[name], 1e-9)
                if self._window0 is not None and self._window0[1].get(name) is not None:
                    t0, c0 = self._window0[0], self._window0[1][name]
                    self.cpu_window[name] = 100.0 * (c - c0) / max(now - t0, 1e-9)
        for group in (STOP_ORDER[:-1], STOP_ORDER[-1:]):
            procs = {n: self.procs[n] for n in group if n in self.procs}
            for p in procs.values():
                if p.poll() is None:
                    p.send_signal(signal.SIGINT)
            deadline = time.monotonic() + timeout
            for name, p in procs.items():
                try:
                    codes[name] = p.wait(max(0.1, deadline - time.monotonic()))
                except subprocess.TimeoutExpired:
                    p.kill()
                    p.wait()
                    codes[name] = -9
        return codes

    def tail(self, name: str, lines: int = 15) -> str:
        try:
            with open(self.logs[name], encoding="utf-8", errors="replace") as fh:
                kept = [line for line in fh if not line.startswith(PROCESS_STATS)]
            return "".join(kept[-lines:])
        except OSError:
            return ""

    def process_stats(self) -> dict[str, dict]:
        """Each node's ``process-stats`` line (ros_plumbing.node_main), parsed."""
        out = {}
        for name, path in self.logs.items():
            try:
                with open(path, encoding="utf-8", errors="replace") as fh:
                    for line in fh:
                        if line.startswith(PROCESS_STATS):
                            out[name] = json.loads(line[len(PROCESS_STATS):])
            except (OSError, ValueError):
                continue
        return out


class Outcome:
    """How the run ends: the first failure wins (thread-safe)."""

    def __init__(self):
        self._lock = threading.Lock()
        self.status, self.why = "running", ""
        self.t_failed: float | None = None
        self.signal: int | None = None

    def fail(self, why: str, status: str = "failed") -> None:
        with self._lock:
            if self.status in ("running", "ok"):
                self.status, self.why, self.t_failed = status, why, time.monotonic()

    def finish(self) -> None:
        with self._lock:
            if self.status == "running":
                self.status = "ok"


def _say(text: str) -> None:
    print(f"bringup: {text}", file=sys.stderr, flush=True)


def _no_remote_bridge(namespace: str) -> str:
    return (f"--backend remote: no bridge_state from a bridge in {namespace} within {REMOTE_BRIDGE_WAIT_S:.0f} s "
            f"(is it running on the robot's machine, in ROS_DOMAIN_ID {os.environ.get('ROS_DOMAIN_ID', '0')}, with "
            "ROS_AUTOMATIC_DISCOVERY_RANGE=SUBNET on both machines?)")


def run_stack(robot: str, controller: str, mode: str, duration: float, out: str, backend: str = "sim",
              extra: dict[str, list[str]] | None = None, timeout: float | None = None,
              plots: bool = True, enable: bool = False, min_applied_percent: float = MIN_APPLIED_PERCENT,
              record: bool = True,
              max_missing_percent: float = MAX_MISSING_PERCENT) -> dict:
    """Run the stack once; returns the metrics document (also written to ``out``)."""
    desc = load_description(robot)
    check_controller_name(controller)
    params = {k: list(v) for k, v in (extra or {}).items()}
    remote = backend == "remote"
    if remote and params.get("bridge"):
        raise ConfigError(f"--param bridge:{params['bridge'][0]}: with --backend remote the bridge runs on another "
                          "machine; set its parameters where it is started")
    if backend not in BACKENDS:
        raise ConfigError(f"--backend {backend!r}: expected one of {list(BACKENDS)}")
    os.makedirs(out, exist_ok=True)
    env = dict(os.environ)
    env.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    env.setdefault("PYTHONUNBUFFERED", "1")
    os.environ.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", env["ROS_AUTOMATIC_DISCOVERY_RANGE"])
    params.setdefault("controller", []).insert(0, f"controller:={controller}")
    params.setdefault("bridge", []).insert(0, f"backend:={backend}")
    # the realtime auto-enable waits for the readers of joint_states (trajectory, forward
    # kinematics, and the recording): their DDS matching stalls the bridge for 0.33 s
    readers = 2 + (1 if record else 0)
    params["bridge"].insert(1, f"auto_enable_readers:={readers}")
    params.setdefault("trajectory", []).insert(0, f"trajectory.duration:={float(duration)}")
    stack = Stack(robot, mode, params, env, out)
    enable_cmd = f"ros2 service call /{robot}/enable std_srvs/srv/Trigger"

    # the bringup's own arguments (--param NODE:NAME:=VALUE ...) are not for rcl
    rclpy.init(args=["stack_bringup"])
    recorder = Recorder(desc.model, duration, reliable=(mode == "lockstep"), namespace=f"/{robot}",
                        subscribe_state=not record)
    recorder.remote_bridge = remote
    executor = make_executor()
    executor.add_node(recorder)
    # every topic of the run into run.mcap beside the report (a rosbag2 MCAP file:
    # ``ros2 bag info``, Foxglove, PlotJuggler; ``python -m stack_bringup.report run.mcap``)
    bag = None
    if record:
        bag = Record(BagWriter(os.path.join(out, "run.mcap"), run_info={
            "robot": robot, "controller": controller, "mode": mode, "backend": backend, "duration": duration,
            "source": "stack_bringup.bringup (ROS 2 stack)"}), mode=mode, namespace=f"/{robot}",
            flush_period=1.0, node_name="record")
        # the recorder takes controller_state from the recording's subscription (reliable,
        # queued): on a 2-core host this process is short of CPU (docs/PERFORMANCE.md, "The
        # bringup's own process"), and a second take of every sample cost it more
        bag.listeners.setdefault("controller_state", []).append(lambda data, _log, _pub: recorder.on_state(data))
        executor.add_node(bag)
    timeout = timeout if timeout is not None else START_UP_ALLOWANCE_S + duration * (8.0 if mode == "lockstep" else 1.5)
    outcome = Outcome()
    finished = rclpy.task.Future()
    t0 = time.monotonic()
    notes = {"enable": "auto"}

    def on_signal(signum, frame):
        outcome.signal = outcome.signal or signum
        outcome.fail(f"interrupted ({signal.Signals(signum).name})", status="interrupted")
        if not finished.done():
            finished.set_result(True)

    previous = {s: signal.signal(s, on_signal) for s in INTERRUPTED_EXIT}

    def call_enable() -> None:
        notes["enable"] = "called by the bringup (--enable)"
        _say(f"calling /{robot}/enable (--enable)")
        from std_srvs.srv import Trigger
        refused = []
        for _ in range(ENABLE_TRIES):
            fut = recorder.enable_client.call_async(Trigger.Request())
            t_call = time.monotonic()
            while not fut.done() and time.monotonic() - t_call < 10.0 and not finished.done():
                time.sleep(0.05)
            if not fut.done():
                # the bridge's state is the authority: an answer lost on the way (seen once
                # with the bridge enabled, rclpy's EventsExecutor) is not a failed enable
                st = recorder.state
                if st is not None and st.state == "enabled" and st.epoch > 0:
                    notes["enable"] += f": no answer within 10 s, bridge_state says {st.state}: {st.reason}"
                    return
                outcome.fail(f"the enable service of /{robot} did not answer within 10 s")
                return
            msg = fut.result().message
            if fut.result().success:
                notes["enable"] += (f": {msg}" + (f" (after {len(refused)} refusal(s): {refused[-1]})"
                                                  if refused else ""))
                return
            refused.append(msg)
            # only a refusal that a moment cures is tried again, as an operator would
            if not any(why in msg for why in ENABLE_RETRY_WHEN) or finished.done():
                break
            time.sleep(0.5)
        outcome.fail(f"enable failed: {refused[-1]}" + (f" ({len(refused)} tries)" if len(refused) > 1 else ""))

    def monitor():
        """Ends the run (in a worker thread: the executor must spin in the main thread)."""
        marked = noticed = enabled = False
        ready_since = None
        tick = time.monotonic()
        while not finished.done():
            if recorder.done.wait(0.1):
                break
            now = time.monotonic()
            if now - tick > SELF_STALL_S:
                # this process did not run (stopped, or starved of CPU): counted for the report
                notes["own_stalls"] = notes.get("own_stalls", 0) + 1
                notes["own_stall_max_s"] = round(max(notes.get("own_stall_max_s", 0.0), now - tick), 3)
            tick = now
            if not marked and recorder.received:
                stack.mark_window()            # the stack runs: the first sample is recorded
                marked = True
            dead = stack.dead()
            if dead:
                outcome.fail(stack.exited(dead[0]))
                break
            if recorder.foreign:
                outcome.fail(f"another stack publishes in this ROS domain (ROS_DOMAIN_ID="
                             f"{os.environ.get('ROS_DOMAIN_ID', '0')}): bridge_state of "
                             f"{sorted(recorder.foreign)[0]}; give this run a domain of its own")
                break
            s = recorder.state
            if remote and s is None and now - t0 > REMOTE_BRIDGE_WAIT_S:
                outcome.fail(_no_remote_bridge(recorder.get_namespace()))
                break
            # the bridge publishes its state 10 to 50 times a second: silence means that it, or
            # the link to it, is lost - unless this process is behind (it takes the stack's
            # messages in order, controller_state arriving seconds late): then the silence is
            # its own, the bridge_state in its queue too
            behind = min(recorder.behind_s(now), MAX_BEHIND_S) if mode == "realtime" else 0.0
            if s is not None and now - recorder.state_arrival > BRIDGE_STATE_LIMIT_S + behind:
                if behind >= MAX_BEHIND_S:
                    outcome.fail(f"no bridge_state for {now - recorder.state_arrival:.1f} s while this process takes "
                                 f"the stack's messages {recorder.behind_s(now):.0f} s late: it is too short of CPU "
                                 f"to judge the run (the last bridge_state: {s.state}: {s.reason})")
                else:
                    outcome.fail(f"no bridge_state from the bridge for {now - recorder.state_arrival:.1f} s (the "
                                 f"last: {s.state}: {s.reason}): the bridge or the network link to it is lost")
                break
            if s is not None and s.state in ("fault", "estop"):
                outcome.fail(f"bridge {s.state}: {s.reason}")
                break
            if s is not None and s.state == "timeout" and recorder.t0 is not None \
                    and now - recorder.state_since > TIMEOUT_LIMIT_S:
                outcome.fail(f"the bridge applied no command for {now - recorder.state_since:.1f} s ({s.reason})")
                break
            if s is not None and s.state == "disabled" and recorder.accept_from_ns is None:
                # enable once the controller publishes effort_command: an enabled DAQ's watchdog
                # is armed, and twice the bridge stalled beyond it (334 ms) as the controller's
                # publisher was discovered (test/netns_hardware_run.py stack; docs/PROTOCOL.md)
                # ... and once the readers of joint_states are in the graph, 1 s more: their
                # matching with the bridge froze it for 0.33 s (docs/PERFORMANCE.md)
                ready = (recorder.enable_client.service_is_ready()
                         and recorder.count_publishers(recorder.resolve_topic_name("effort_command")) > 0
                         and recorder.count_subscribers(recorder.resolve_topic_name("joint_states")) >= readers)
                ready_since = (ready_since or now) if ready else None
                if enable and not enabled and ready and now - ready_since >= ENABLE_SETTLE_S:
                    enabled = True
                    call_enable()
                elif not enable and not noticed and now - recorder.state_since > DISABLED_NOTICE_S \
                        and "auto_enable waits" not in s.reason:
                    noticed = True
                    notes["enable"] = "waited for the enable service"
                    _say(f"the bridge is disabled ({s.reason}) and waits for `{enable_cmd}` (or run the "
                         f"bringup with --enable); waiting up to {max(0.0, timeout - (now - t0)):.0f} s more")
            if recorder.t0 is not None and now - recorder.last_arrival > STALL_LIMIT_S:
                outcome.fail(f"no controller_state for {now - recorder.last_arrival:.0f} s after "
                             f"{recorder.received} samples (bridge {s.state + ': ' + s.reason if s else 'state unknown'})")
                break
            if now - t0 > timeout:
                if s is not None and s.state == "disabled" and recorder.accept_from_ns is None:
                    why = f"the bridge stayed disabled (it waits for `{enable_cmd}`; --enable calls it)"
                elif s is None:
                    why = "no bridge_state from the bridge"
                else:
                    why = f"bridge {s.state}: {s.reason}"
                outcome.fail(f"timed out after {timeout:.0f} s with {recorder.received} samples: {why}")
                break
        if not finished.done():
            finished.set_result(True)

    try:
        try:
            for name in START_ORDER[:-1]:
                stack.start(name)
            # the bridge last, once the recorder is matched with the other nodes' streams: a
            # volatile stream gives a late subscriber nothing of what was sent before, and a
            # record that starts late would silently be a different run
            why = wait_for_publisher(recorder, BEFORE_BRIDGE_TOPICS, stack, timeout=180.0, stop=finished.done)
            if why:
                if why != "stopped":
                    outcome.fail(why)
            else:
                if not remote:
                    stack.start(START_ORDER[-1])
                    recorder.bridge_pid = stack.procs[START_ORDER[-1]].pid
                threading.Thread(target=monitor, daemon=True).start()
                while not finished.done():
                    executor.spin_until_future_complete(finished, timeout_sec=0.1)
            outcome.finish()
        finally:
            wall = time.monotonic() - t0
            t_stop = time.monotonic()
            codes = stack.stop()
            stop_s = time.monotonic() - t_stop
            if bag is not None:
                executor.spin_until_future_complete(rclpy.task.Future(), timeout_sec=0.3)  # in flight
                bag.close({"status": outcome.status, "why": outcome.why})
                notes["recording"] = bag.summary()
                notes["recording_path"] = bag.bag.path if bag.bag.closed else None
            executor.shutdown(timeout_sec=1.0)
            recorder.destroy_node()
            if bag is not None:
                bag.destroy_node()
            rclpy.try_shutdown()
        return _report(robot, controller, mode, backend, desc, out, stack, recorder, outcome, codes, wall, stop_s,
                       notes, plots, min_applied_percent, max_missing_percent)
    finally:
        # restored only once the report is written: a second signal meanwhile changes nothing
        for s, h in previous.items():
            signal.signal(s, h)


def _experiment_record(desc, recorder, path):
    """(RunRecord, missing samples, source, missing runs) of the experiment: from the closed
    ``run.mcap`` when there is one (so the report is the one ``python -m stack_bringup.report
    run.mcap`` computes again from the file), else from what the bringup received live
    (``--no-record``, or a recording that could not be closed)."""
    live, live_missing = recorder.record(desc.chain)
    live_source = {"file": None, "live_missing_samples": live_missing}
    if path is not None:
        try:
            a = analyse(read_bag(path))
        except (BagError, OSError, ValueError) as exc:
            _say(f"the report is computed from the samples received live: {path} cannot be read ({exc})")
            live_source["unreadable"] = f"{os.path.basename(path)}: {exc}"
        else:
            rec = a["record"]
            have = ~np.isnan(rec.tau_cmd[:, 0])
            last = int(np.max(np.nonzero(have)[0], initial=-1))
            return rec, a["missing"], {"file": os.path.basename(path), "live_missing_samples": live_missing}, \
                missing_runs(have[:last + 1])
    return live, live_missing, live_source, recorder.gaps()


def _report(robot, controller, mode, backend, desc, out, stack, recorder, outcome, codes, wall, stop_s, notes,
            plots, min_applied_percent, max_missing_percent) -> dict:
    diag = {}
    for name, values in recorder.diagnostics.items():
        key = name.lstrip("/")
        if key.startswith(f"{robot}/"):
            diag[key[len(robot) + 1:].split(":")[0]] = values
    bridge = diag.get("hw_bridge", {})
    problems = [outcome.why] if outcome.status != "ok" else []
    bad = {k: v for k, v in codes.items() if v != 0}
    if bad and outcome.status == "ok":
        problems.append(f"non-zero exit codes {bad}")
    rec, missing, source, gaps = _experiment_record(desc, recorder, notes.pop("recording_path", None))
    applied = recorder.applied()
    end = recorder.state_at_end
    control = {"bridge_state": None if recorder.state is None else dict(recorder.state.__dict__),
               "bridge_state_at_end": None if end is None else dict(end.__dict__),
               "state_history": recorder.state_history[:40], "enable": notes["enable"],
               "min_applied_percent": min_applied_percent, "max_missing_percent": max_missing_percent,
               "experiment_samples": recorder.N, "missing_samples": missing,
               "missing_percent": round(100.0 * missing / recorder.N, 3), "missing_runs": gaps,
               "record_source": source,
               # realtime: how far behind the stack this process took controller_state, at most
               "recorder_behind_max_s": round(recorder.lag_max_ns * 1e-9, 3) if mode == "realtime" else None,
               # times this process itself did not run for over SELF_STALL_S, and the longest
               "own_stalls": notes.get("own_stalls", 0), "own_stall_max_s": notes.get("own_stall_max_s", 0.0),
               "before_enable": recorder.before_enable,
               **(applied or {"samples": 0, "commands_applied": 0, "applied_percent": None}),
               "bridge": {k: bridge[k] for k in BRIDGE_FIGURES if k in bridge}}
    if outcome.status == "ok":
        # figures of a run that ended as planned: was the robot kept under control throughout?
        if applied is None:
            s = recorder.state
            problems.append("the bridge never applied a command" + (f" (bridge {s.state}: {s.reason})" if s else ""))
        elif applied["applied_percent"] is not None and applied["applied_percent"] < min_applied_percent:
            problems.append(f"the bridge applied a fresh command in only {applied['applied_percent']:.2f} % of the "
                            f"{applied['samples']} sample periods of the experiment (minimum {min_applied_percent:g} "
                            f"%): {bridge.get('timeouts', '?')} timeouts, {bridge.get('skipped_samples', '?')} "
                            f"samples skipped")
        if control["missing_percent"] > max_missing_percent:
            problems.append(f"{missing} of {recorder.N} samples ({control['missing_percent']:.2f} %) missing from "
                            f"the record (tolerance {max_missing_percent:g} %)" + (
                                f"; this process fell up to {control['recorder_behind_max_s']:.1f} s behind the "
                                f"stack (short of CPU: the record's loss, not necessarily the robot's)"
                                if (control["recorder_behind_max_s"] or 0) > 1.0 else ""))
        if any(bridge.get(k, "0") != "0" for k in ("protection_trips", "interlock_faults")):
            # the robot was not under the controller's control for part of the run
            problems.append(f"the bridge took the robot from the controller: {bridge.get('_message', '')}")
        traj = recorder.trajectory
        if traj is not None and traj.pauses:
            # the bridge stopped applying the commands during the run: not the experiment asked for
            problems.append(f"the loop opened {traj.pauses} time(s): the trajectory paused and rejoined the "
                            f"path ({traj.stood_s:.3f} s of path clock stood still)")
        if bridge.get("faults", "0") != "0" or bridge.get("device_watchdog_trips", "0") != "0":
            problems.append(f"the bridge counted {bridge.get('faults')} faults and the DAQ "
                            f"{bridge.get('device_watchdog_trips')} watchdog trips ({bridge.get('_message', '')})")
    ok = not problems
    control["ok"] = ok
    rec.controller = controller
    if controller != "adaptive":
        rec.internal.pop("theta_hat", None)
    rec.ok = ok
    rec.reason = "; ".join(problems)
    with warnings.catch_warnings():
        warnings.simplefilter("ignore", RuntimeWarning)     # an empty record has no RMS
        m = metrics(rec, desc.model.angular_pose_indices, desc.model.effort_units)
    m["missing_samples"] = missing
    ros = {"mode": mode, "backend": backend, "wall_time_s": round(wall, 3), "stop_s": round(stop_s, 2),
           "samples_per_second": round(recorder.received / max(recorder.last_arrival - recorder.first_arrival,
                                                                1e-9), 1),
           "exit_codes": codes, "cpu_percent": {k: round(v, 1) for k, v in stack.cpu.items()},
           "cpu_percent_running": {k: round(v, 1) for k, v in stack.cpu_window.items()},
           "memory_mb": stack.memory,
           "processes": stack.process_stats(), "diagnostics": diag,
           "trajectory": None if recorder.trajectory is None else {
               "t0_ns": recorder.trajectory.t0_ns, "pauses": recorder.trajectory.pauses,
               "stood_s": recorder.trajectory.stood_s, "state": recorder.trajectory.state}}
    if "recording" in notes:
        ros["recording"] = notes.pop("recording")
    if outcome.t_failed is not None:
        ros["failure_to_stopped_s"] = round(time.monotonic() - outcome.t_failed, 2)
    exit_code = 0 if ok else INTERRUPTED_EXIT.get(outcome.signal, 1) if outcome.status == "interrupted" else 1
    doc_extra = {"source": "stack_bringup.bringup (ROS 2 stack)", "ok": ok,
                 "error": "; ".join(problems) if problems else None, "exit_code": exit_code,
                 "control": control, "ros": ros}
    if not ok:
        doc_extra["logs"] = {n: stack.tail(n) for n in stack.procs}
    write_metrics(out, robot, {controller: m}, doc_extra)
    applied_note = ("no command applied" if applied is None or applied["applied_percent"] is None else
                    f"a fresh command applied in {applied['applied_percent']:.2f} % of {applied['samples']} periods")
    write_summary(out, robot, {controller: m}, f"{robot}: ROS 2 stack, {controller}, {mode} mode, {backend} backend",
                  notes=f"{'OK' if ok else 'FAILED: ' + doc_extra['error']}. {recorder.N - missing} of "
                        f"{recorder.N} samples in the record ({source['file'] or 'received live'}), "
                        f"{missing} missing; {applied_note}. Process logs: "
                        f"{', '.join(os.path.basename(v) for v in stack.logs.values())}.")
    if plots and recorder.received:
        write_plots(out, {controller: rec}, desc.model.pose_names, desc.model.effort_units,
                    desc.model.angular_pose_indices)
    return {"robot": robot, "controllers": {controller: m}, **doc_extra}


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
    ap.add_argument("--backend", default="sim", choices=BACKENDS,
                    help="the bridge's backend; remote: start no bridge, use the one running on another machine")
    ap.add_argument("--duration", type=float, default=None, help="seconds (default: the trajectory's)")
    ap.add_argument("--out", default=None, help="output directory (default results/<robot>-<controller>)")
    ap.add_argument("--param", action="append", metavar="NODE:NAME:=VALUE",
                    help="extra node parameter, e.g. bridge:can.channel:=can0 (repeatable)")
    ap.add_argument("--enable", action="store_true",
                    help="call the bridge's enable service once it is up and the controller publishes (the "
                         "hardware backend starts disabled)")
    ap.add_argument("--timeout", type=float, default=None, help="seconds for the whole run, waiting for an "
                    "enable included (default 120 + 1.5 x the duration, 8 x in lockstep)")
    ap.add_argument("--min-applied-percent", type=float, default=MIN_APPLIED_PERCENT,
                    help="fail below this share of sample periods with a fresh command applied")
    ap.add_argument("--max-missing-percent", type=float, default=MAX_MISSING_PERCENT,
                    help="fail above this share of samples missing from the record")
    ap.add_argument("--no-plots", action="store_true")
    ap.add_argument("--no-record", action="store_true", help="do not write run.mcap (every topic of the run)")
    args = ap.parse_args(argv)
    try:
        desc = load_description(args.robot)
        check_controller_name(args.controller)
    except ConfigError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    duration = args.duration if args.duration is not None else float(desc.trajectory.get("duration", 10.0))
    out = args.out or os.path.join("results", f"{args.robot}-{args.controller}")
    try:
        doc = run_stack(args.robot, args.controller, args.mode, duration, out, args.backend,
                        _param_list(args.param), args.timeout, not args.no_plots, enable=args.enable,
                        record=not args.no_record, min_applied_percent=args.min_applied_percent,
                        max_missing_percent=args.max_missing_percent)
    except ConfigError as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    m = doc["controllers"][args.controller]
    print(json.dumps({"out": out, "ok": doc["ok"], "rms_error_mm": m["rms_error_mm"],
                      "max_error_mm": m["max_error_mm"], "missing_samples": m["missing_samples"],
                      "applied_percent": doc["control"]["applied_percent"], "error": doc["error"]}))
    return doc["exit_code"]


if __name__ == "__main__":
    sys.exit(main())
