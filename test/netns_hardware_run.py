"""The hardware backend across processes, inside a network namespace of its own.

Run by test/test_hardware_netns.py as

    unshare --net --pid --mount --fork --kill-child --mount-proc python test/netns_hardware_run.py

so that this script is the first process of new network, PID and mount namespaces:
the multicast CAN bus (python-can's ``udp_multicast``) and DDS stay on the namespace's
loopback, FastDDS's shared memory on a private /dev/shm, and every process started
here ends with this one (the kernel kills a PID namespace's processes when its first
process exits).  It starts ``hw_bridge.device_main`` and ``hw_bridge.bridge_node`` as
a user would, closes the loop with a small joint-space PD controller of its own, puts
a sniffer and a flood on the bus, and prints what it saw as one JSON line
(``RESULT {...}``); the test judges.  Log lines go to stderr.

Scenarios, in order (each on its own multicast group):

* ``alone``: the bridge with nobody else on the bus;
* ``loop``: the emulated DAQ and the bridge, ``enable``, the PD loop; a flood of
  100 000 frames; ``enable`` again; the DAQ killed, restarted, ``enable`` again;
  SIGINT to both.

``python test/netns_hardware_run.py stack [--duration S] [--out DIR]`` is a run of its own
(its own namespaces, one multicast group): the whole stack as a user starts it against
hardware, ``hw_bridge.device_main`` and ``stack_bringup.bringup --backend hardware
--enable`` (bridge, forward kinematics, trajectory and controller, computed torque,
realtime) over ``udp_multicast``; it reports the bringup's exit code and metrics, the
DAQ's own counters and log lines, the in-process simulation's figure to compare with,
and the processes left in the namespace.

``python test/netns_hardware_run.py two_hosts [--cuts 0.1,1] [--for-good] [--duration S]
[--out DIR]`` is the stack on two "hosts": this process's network namespace is the robot's
PC (the emulated DAQ and the bridge, the CAN bus on its loopback), a second one (``ip
netns add``, inside this run's private mount namespace) is the desktop (forward
kinematics, trajectory and controller, started by ``stack_bringup.bringup --backend
remote --enable``), joined by a veth pair; DDS crosses it with
``ROS_AUTOMATIC_DISCOVERY_RANGE=SUBNET`` and UDP only (no shared memory between the
"hosts").  Once the loop is closed, the link is cut (``ip link set robot0 down``) for each
of ``--cuts`` seconds, or for good; the bridge's states are watched from the robot's side.

``python test/netns_hardware_run.py flood GROUP COUNT`` is the flood's own process.
"""
from __future__ import annotations

import argparse
import ast
import json
import math
import os
import signal
import subprocess
import sys
import threading
import time

GROUP_ALONE = "239.74.163.3"
GROUP_LOOP = "239.74.163.2"
GROUP_TWO_HOSTS = "239.74.163.4"
#: the two hosts' link: the robot's end (in this namespace) and the desktop's (in DESK)
LINK, DESK = ("robot0", "10.231.0.1/24"), ("desk0", "10.231.0.2/24")
DESK_NS = "desk"
NS = "/fivebar"
FLOOD = 100_000
KP, KD, AMPLITUDE, FREQ = 5.0, 0.3, 0.05, 0.5      # the PD: N*m/rad, N*m*s/rad, rad, Hz


def log(*args):
    print(f"[netns {time.monotonic():.3f}]", *args, file=sys.stderr, flush=True)


def setup_namespace():
    for cmd in (["ip", "link", "set", "lo", "up"], ["ip", "route", "add", "224.0.0.0/4", "dev", "lo"],
                ["mount", "-t", "tmpfs", "tmpfs", "/dev/shm"]):
        subprocess.run(cmd, check=True)


class Child:
    """A process of this run, its output collected (with arrival times) by a thread."""

    def __init__(self, name, argv):
        self.name = name
        self.lines: list[tuple[float, str]] = []
        self.proc = subprocess.Popen(argv, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                                     env=dict(os.environ, PYTHONUNBUFFERED="1"))
        self.reader = threading.Thread(target=self._read, daemon=True)
        self.reader.start()

    def _read(self):
        for line in self.proc.stdout:
            self.lines.append((time.monotonic(), line.rstrip()))
            log(f"{self.name}:", line.rstrip())

    def wait_line(self, text, timeout):
        t0 = time.monotonic()
        while time.monotonic() - t0 < timeout:
            if any(text in line for _, line in self.lines):
                return True
            if self.proc.poll() is not None:
                time.sleep(0.2)
                return any(text in line for _, line in self.lines)
            time.sleep(0.02)
        return False

    def cpu_seconds(self):
        """User + system CPU time of the process so far."""
        try:
            with open(f"/proc/{self.proc.pid}/stat") as fh:
                fields = fh.read().rsplit(")", 1)[1].split()
        except OSError:
            return math.nan
        return (int(fields[11]) + int(fields[12])) / os.sysconf("SC_CLK_TCK")

    def count(self, text):
        return sum(text in line for _, line in self.lines)

    def stop(self, sig=signal.SIGINT, timeout=10.0):
        """(exit code, seconds from the signal to the exit); None if it had to be killed."""
        if self.proc.poll() is not None:
            return self.proc.returncode, 0.0
        t0 = time.monotonic()
        self.proc.send_signal(sig)
        try:
            rc = self.proc.wait(timeout)
        except subprocess.TimeoutExpired:
            self.proc.kill()
            self.proc.wait(5)
            return None, time.monotonic() - t0
        return rc, time.monotonic() - t0


def device(group):
    return Child("sim_device", [sys.executable, "-m", "hw_bridge.device_main", "--robot", "fivebar",
                                "--interface", "udp_multicast", "--channel", group])


def bridge(group, *params, ns=NS):
    argv = [sys.executable, "-m", "hw_bridge.bridge_node", "--ros-args", "-r", f"__ns:={ns}",
            "-p", "backend:=hardware", "-p", "can.interface:=udp_multicast", "-p", f"can.channel:={group}"]
    for p in params:
        argv += ["-p", p]
    return Child("bridge", argv)


class Sniffer:
    """Counts, on the bus, the frames the bridge could have sent (hw_bridge.testing)."""

    def __init__(self, group):
        from hw_bridge.testing import bridge_could_send
        from hw_bridge.transport import open_bus
        from hw_bridge import protocol as P

        self.P, self.could = P, bridge_could_send
        self.bus = open_bus("udp_multicast", group)
        self.frames: list[tuple[float, int, bytes]] = []     # (time, id, data) of the bridge's frames
        self.received = 0
        self.stop_flag = threading.Event()
        self.thread = threading.Thread(target=self._run, daemon=True)
        self.thread.start()

    def _run(self):
        while not self.stop_flag.is_set():
            try:
                m = self.bus.recv(0.05)
            except Exception:  # noqa: BLE001 - an undecodable datagram: not the bridge's
                continue
            if m is None:
                continue
            self.received += 1
            if self.could(m, 2):
                self.frames.append((time.monotonic(), m.arbitration_id, bytes(m.data)))

    def between(self, t0, t1):
        return [f for f in self.frames if t0 <= f[0] <= t1]

    def estops(self, t0=-math.inf, t1=math.inf):
        return [f for f in self.between(t0, t1) if f[1] == self.P.ESTOP.frame_id]

    def close(self):
        self.stop_flag.set()
        self.thread.join(2)
        self.bus.shutdown()


class Spun:
    """A node of this process (``self.node``, ``self.rclpy``) spun by an EventsExecutor on a
    thread of its own until :meth:`close`."""

    def _start_spinning(self):
        from rclpy.experimental import EventsExecutor
        self.ex = EventsExecutor()
        self.ex.add_node(self.node)
        self.done = self.rclpy.task.Future()
        self.thread = threading.Thread(target=self._spin, daemon=True)
        self.thread.start()

    def _spin(self):
        while not self.done.done():
            self.ex.spin_until_future_complete(self.done, timeout_sec=0.05)

    def close(self):
        self.done.set_result(True)
        self.thread.join(5)
        self.node.destroy_node()
        self.rclpy.try_shutdown()


class Probe(Spun):
    """The ROS side: diagnostics, bridge_state, joint_states, a PD controller, services."""

    def __init__(self):
        import rclpy
        from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
        from sensor_msgs.msg import JointState
        from std_msgs.msg import Float64MultiArray

        from ros_plumbing import bridge_state
        from ros_plumbing.messages import effort_codec, stamp_to_ns
        from ros_plumbing.node_main import stream_qos

        self.rclpy = rclpy
        self.stamp_to_ns = stamp_to_ns
        rclpy.init()
        self.node = rclpy.create_node("netns_probe", namespace=NS)
        self.codec = effort_codec(["q1", "q2"], ["N*m", "N*m"])
        self.diag: list[tuple[float, int, str, dict]] = []   # (arrival, header stamp ns, message, values)
        self.others: list[tuple[float, int, str, dict]] = []  # the same, of bridges in other namespaces
        self.states: list[tuple[float, object]] = []         # (arrival, BridgeState)
        self.samples: list[tuple[float, int, list, list]] = []  # (arrival, stamp ns, position, effort)
        self.errors: list[float] = []                         # PD: reference - position, per joint and sample
        self.q0 = None
        self.control = False
        self.pub = self.node.create_publisher(Float64MultiArray, "effort_command", stream_qos(False))
        self.node.create_subscription(JointState, "joint_states", self._on_js, stream_qos(False))
        self.node.create_subscription(DiagnosticArray, "/diagnostics", self._on_diag, 50)
        self.node.create_subscription(DiagnosticStatus, bridge_state.TOPIC,
                                      lambda m: self.states.append((time.monotonic(), bridge_state.decode(m)[0])),
                                      bridge_state.qos())
        from std_srvs.srv import Trigger
        self.Trigger = Trigger
        self.enable_cli = self.node.create_client(Trigger, "enable")
        self._start_spinning()

    def _on_diag(self, msg):
        for st in msg.status:
            if "CAN bridge" in st.name:
                stamp = msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec
                (self.diag if st.name.startswith(f"{NS}/") else self.others).append(
                    (time.monotonic(), stamp, st.message, {kv.key: kv.value for kv in st.values}))

    def _on_js(self, msg):
        stamp = self.stamp_to_ns(msg.header.stamp)
        q, qd = list(msg.position), list(msg.velocity)
        self.samples.append((time.monotonic(), stamp, q, list(msg.effort)))
        if self.q0 is None:
            self.q0 = q
        if not self.control:
            return
        t = stamp * 1e-9
        ref = [a + AMPLITUDE * math.sin(2 * math.pi * FREQ * t) for a in self.q0]
        self.errors.extend(r - x for r, x in zip(ref, q))
        effort = [KP * (r - x) - KD * v for r, x, v in zip(ref, q, qd)]
        self.pub.publish(self.codec.encode(stamp, effort))

    def last_diag(self):
        return self.diag[-1] if self.diag else (0.0, 0, "", {})

    def wait(self, cond, timeout):
        t0 = time.monotonic()
        while time.monotonic() - t0 < timeout:
            if cond():
                return True
            time.sleep(0.02)
        return False

    def enable(self, timeout=10.0):
        if not self.enable_cli.wait_for_service(timeout_sec=timeout):
            return False, "no enable service"
        fut = self.enable_cli.call_async(self.Trigger.Request())
        if not self.wait(fut.done, timeout):
            return False, "no answer"
        r = fut.result()
        return bool(r.success), r.message



def counters(values, *keys):
    return {k: values.get(k) for k in keys}


def scenario_alone(probe):
    """The bridge with nobody else on its bus."""
    sniffer = Sniffer(GROUP_ALONE)
    br = bridge(GROUP_ALONE, ns="/alone")
    out = {}
    try:
        out["fault_said"] = br.wait_line("no DEVICE_STATUS", 120)
        t_fault, cpu0 = time.monotonic(), br.cpu_seconds()
        time.sleep(3.0)
        out["cpu_percent"] = 100 * (br.cpu_seconds() - cpu0) / (time.monotonic() - t_fault)
        diag = [d for d in probe.others if d[0] > t_fault]
        out["diag_after_fault"] = len(diag)
        out["diag_message"] = diag[-1][2] if diag else ""
        out["diag"] = counters(diag[-1][3], "state", "faults", "fault_causes", "can_frames_sent",
                               "can_own_echoes", "can_foreign_commander", "unknown_frames") if diag else {}
    finally:
        out["sigint"] = br.stop()
        sniffer.close()
    frames = sniffer.frames
    out["fault_lines"] = br.count("state fault")
    out["sniffed"] = len(frames)
    out["sniffed_estops"] = len(sniffer.estops())
    out["sniffed_span_s"] = frames[-1][0] - frames[0][0] if frames else 0.0
    out["output_tail"] = [line for _, line in br.lines[-8:]]
    return out


def flood_process(group, count):
    """The flood's own process: ``count`` flood frames as fast as they can be sent."""
    from hw_bridge.testing import flood_frames
    from hw_bridge.transport import open_bus

    from ros_plumbing.rt import set_realtime_priority

    frames = flood_frames(count, seed=7)
    # above normal processes (this machine is shared) and below the bridge's threads: as fast
    # as a sender can be, short of starving the bridge by fiat
    print(set_realtime_priority(40), file=sys.stderr)
    with open_bus("udp_multicast", group) as bus:
        t0 = time.monotonic()
        for m in frames:
            bus.send(m)
        t1 = time.monotonic()
        print(json.dumps({"sent": count, "seconds": t1 - t0, "t0": t0, "t1": t1}), flush=True)


def scenario_loop(probe, dev):
    out = {}
    sniffer = Sniffer(GROUP_LOOP)
    br = None
    try:
        out["device_serving"] = dev.wait_line("serving fivebar", 120)
        br = bridge(GROUP_LOOP)
        out["bridge_up"] = probe.wait(lambda: probe.diag and probe.samples, 120)
        time.sleep(0.5)
        d = probe.last_diag()
        out["before_enable"] = {"message": d[2], **counters(d[3], "state", "commands_applied", "faults")}
        # ---- enable, the PD loop
        probe.control = True
        out["enable_1"] = probe.enable()
        cpu0, c0 = br.cpu_seconds(), time.monotonic()
        time.sleep(3.0)
        cpu = 100 * (br.cpu_seconds() - cpu0) / (time.monotonic() - c0)
        d = probe.last_diag()
        out["loop"] = {"bridge_cpu_percent": cpu, "message": d[2], **counters(
            d[3], "state", "commands_applied", "commands_received", "faults", "unknown_frames", "malformed_frames",
            "can_frames_sent", "can_frames_received", "can_own_echoes", "can_foreign_commander", "can_bus_load_percent",
            "can_bus_state", "feedback_missing", "samples", "scheduling", "device_state")}
        n = len(probe.errors)
        tail = probe.errors[n // 2:]                   # the second half: after the start transient
        out["loop"]["tracking_rms_rad"] = math.sqrt(sum(e * e for e in tail) / max(len(tail), 1))
        out["loop"]["applied_effort_max"] = max((max(abs(x) for x in s[3]) for s in probe.samples[-1000:]), default=0)
        out["loop"]["samples_received"] = len(probe.samples)
        # ---- the flood
        time.sleep(0.3)
        d0 = probe.last_diag()
        cpu0, c0 = br.cpu_seconds(), time.monotonic()
        flood = subprocess.run([sys.executable, __file__, "flood", GROUP_LOOP, str(FLOOD)], capture_output=True,
                               text=True, timeout=300)
        sent = json.loads(flood.stdout.strip().splitlines()[-1]) if flood.returncode == 0 else {}
        time.sleep(1.0)                                # the bridge reads what is still queued
        # the window: from the flood's first frame to 1 s after its last (one monotonic clock)
        t0, t2 = sent.get("t0", math.nan), sent.get("t1", math.nan) + 1.0
        d1 = probe.last_diag()
        cpu = 100 * (br.cpu_seconds() - cpu0) / (time.monotonic() - c0)
        stamps = [d[1] for d in probe.diag if t0 <= d[0] <= t2]
        gaps = [(b - a) / 1e9 for a, b in zip(stamps, stamps[1:])]
        out["flood"] = {
            "process": sent or flood.stderr[-2000:],
            "window_s": t2 - t0, "message": d1[2], "bridge_cpu_percent": cpu,
            "diag_during": len(stamps), "diag_max_gap_s": max(gaps, default=None),
            "sniffed_bridge_frames": len(sniffer.between(t0, t2)), "sniffed_estops": len(sniffer.estops(t0, t2)),
            "sniffer_received": sniffer.received,
            "frames_sent": int(d1[3]["can_frames_sent"]) - int(d0[3]["can_frames_sent"]),
            "diag_window_s": (d1[1] - d0[1]) / 1e9,
            "faults": int(d1[3]["faults"]) - int(d0[3]["faults"]),
            **counters(d1[3], "state", "fault_causes", "can_foreign_commander", "can_foreign_last", "unknown_frames",
                       "malformed_frames", "rx_budget_exhausted", "can_own_echoes", "can_recv_errors"),
            "bridge_state_faults": [s.reason for t, s in probe.states if t0 <= t <= t2 and s and s.state == "fault"][:1],
        }
        out["flood"]["fault_lines"] = br.count("state fault")
        # ---- enable again: the commander has gone
        applied0 = int(probe.last_diag()[3]["commands_applied"])
        out["enable_2"] = probe.enable()
        time.sleep(1.5)
        d = probe.last_diag()
        out["after_flood"] = {"message": d[2], "applied": int(d[3]["commands_applied"]) - applied0,
                              **counters(d[3], "state")}
        # ---- the DAQ dies
        missing0 = int(probe.last_diag()[3]["feedback_missing"])
        t_kill = time.monotonic()
        dev.proc.kill()
        dev.proc.wait(5)
        faulted = probe.wait(lambda: any(t > t_kill and s and s.state == "fault" for t, s in probe.states), 10)
        t_fault, fault = next(((t, s) for t, s in probe.states if t > t_kill and s and s.state == "fault"),
                              (math.nan, None))
        out["kill"] = {"faulted": faulted, "reason": fault.reason if fault else "", "seconds": t_fault - t_kill,
                       "feedback_missing_before": missing0}
        # ---- the DAQ back: enable resumes
        dev2 = device(GROUP_LOOP)
        out["restart_serving"] = dev2.wait_line("serving fivebar", 120)
        # the bridge refuses an enable until its protection has checked a fresh sample of the
        # new DAQ (a few ms after it serves): wait for its joint_states, as an operator would
        t_serving = time.monotonic()
        out["restart_feedback"] = probe.wait(lambda: sum(1 for s in probe.samples[-50:] if s[0] > t_serving) >= 20,
                                             10)
        out["restart_feedback_s"] = time.monotonic() - t_serving
        applied0 = int(probe.last_diag()[3]["commands_applied"])
        out["enable_3"] = probe.enable()
        time.sleep(2.0)
        d = probe.last_diag()
        out["after_restart"] = {"message": d[2], "applied": int(d[3]["commands_applied"]) - applied0,
                                **counters(d[3], "state", "faults", "can_own_echoes", "can_frames_sent")}
        probe.control = False
        out["bridge_sigint"] = br.stop()
        out["device_sigint"] = dev2.stop()
        out["device_counters"] = [line for _, line in dev2.lines if "stopped:" in line][-1:]
        out["first_device_counters"] = [line for _, line in dev.lines if "stopped:" in line][-1:]
    finally:
        if br is not None and br.proc.poll() is None:
            br.proc.kill()
        sniffer.close()
    return out


def device_counters(dev):
    """The DAQ's own figures from its last ``stopped:`` line (hw_bridge.device_main), {} if none."""
    lines = [line for _, line in dev.lines if "stopped: " in line]
    try:
        return ast.literal_eval(lines[-1].split("stopped: ", 1)[1]) if lines else {}
    except (ValueError, SyntaxError):
        return {"unparsed": lines[-1]}


def namespace_processes():
    """The processes of this PID namespace other than this one (pid, state, command line)."""
    out = []
    for pid in os.listdir("/proc"):
        if not pid.isdigit() or int(pid) == os.getpid():
            continue
        try:
            with open(f"/proc/{pid}/cmdline", "rb") as fh:
                cmd = fh.read().replace(b"\0", b" ").decode(errors="replace").strip()
            with open(f"/proc/{pid}/stat") as fh:
                state = fh.read().rsplit(")", 1)[1].split()[0]
        except OSError:
            continue
        out.append(f"{pid} {state}: {cmd}")
    return out


#: what the bringup's report and the bridge's diagnostics say about a stack run, copied to the result
STACK_BRIDGE = ("state", "faults", "fault_causes", "can_foreign_commander", "unknown_frames", "malformed_frames",
                "feedback_missing", "feedback_late", "timeouts", "missed_deadlines", "skipped_samples",
                "device_state", "device_watchdog_trips", "protection_trips", "can_own_echoes", "scheduling")
#: the stack run's record may lack this share of the samples (the bringup's --max-missing-percent)
MAX_MISSING_PERCENT = 90
#: log lines of the DAQ that name a check it failed
DAQ_TROUBLE = ("plant stopped", "left its limits", "second DAQ", "watchdog:", "internal error", "ERROR", "WARNING")


def scenario_stack(duration, out):
    """The whole stack against the emulated DAQ over udp_multicast, as a user starts it."""
    result = {"group": GROUP_LOOP, "duration": duration, "out": out}
    dev = device(GROUP_LOOP)
    bu = None
    try:
        result["device_serving"] = dev.wait_line("serving fivebar", 120)
        if not result["device_serving"]:
            return result
        argv = [sys.executable, "-m", "stack_bringup.bringup", "--robot", "fivebar", "--controller",
                "computed_torque", "--mode", "realtime", "--backend", "hardware",
                "--param", "bridge:can.interface:=udp_multicast", "--param", f"bridge:can.channel:={GROUP_LOOP}",
                "--enable", "--duration", str(duration), "--out", out, "--no-plots",
                # judged by the test from the figures (printed), not by the bringup's 99 % / 1 %:
                # realtime on this shared VM loses samples, and the bringup's recorder most of all:
                # the one process at normal priority (the bridge and the DAQ run at SCHED_FIFO 50,
                # the other nodes at 40), it got 9-11 % of a CPU and recorded 100-220 of the 1000
                # samples per second
                "--min-applied-percent", "50", "--max-missing-percent", str(MAX_MISSING_PERCENT)]
        result["command"] = " ".join(argv[1:])
        t0, cpu0 = time.monotonic(), dev.cpu_seconds()
        bu = Child("bringup", argv)
        try:
            result["bringup_exit"] = bu.proc.wait(300)
        except subprocess.TimeoutExpired:
            result["bringup_exit"] = bu.stop(signal.SIGINT, 30)[0]
        result["bringup_s"] = round(time.monotonic() - t0, 1)
        # the DAQ's share of a CPU while the bringup ran (start-up included: it serves SYNC from
        # the bridge's start on)
        result["device_cpu_percent"] = round(100 * (dev.cpu_seconds() - cpu0) / (time.monotonic() - t0), 1)
        result["device_alive_at_end"] = dev.proc.poll() is None
        result["device_sigint"] = dev.stop()
    finally:
        for child in (bu, dev):
            if child is not None and child.proc.poll() is None:
                child.proc.kill()
    time.sleep(0.3)                                 # the readers take the last lines
    result["device_counters"] = device_counters(dev)
    result["device_trouble"] = [line for _, line in dev.lines if any(t in line for t in DAQ_TROUBLE)][:12]
    result["bringup_tail"] = [line for _, line in bu.lines[-6:]] if bu is not None else []
    result["leftovers"] = namespace_processes()
    try:
        with open(os.path.join(out, "metrics.json")) as fh:
            doc = json.load(fh)
    except (OSError, ValueError) as exc:
        result["metrics"] = f"no metrics.json: {exc}"
        return result
    m = doc["controllers"]["computed_torque"]
    ctl, ros = doc["control"], doc["ros"]
    bridge = ros["diagnostics"].get("hw_bridge", {})
    result["metrics"] = {
        "ok": doc["ok"], "error": doc["error"], "exit_code": doc["exit_code"],
        "rms_error_mm": m["rms_error_mm"], "max_error_mm": m["max_error_mm"], "samples": m["samples"],
        "missing_samples": m["missing_samples"], "applied_percent": ctl["applied_percent"],
        "missing_percent": ctl["missing_percent"], "enable": ctl["enable"],
        "exit_codes": ros["exit_codes"], "trajectory": ros["trajectory"],
        "cpu_percent_running": ros["cpu_percent_running"], "samples_per_second": ros["samples_per_second"],
        "missing_runs": ctl.get("missing_runs"),
        "bridge": {k: bridge.get(k) for k in STACK_BRIDGE},
        "logs": {n: t[-1500:] for n, t in doc.get("logs", {}).items()}}
    # the figure to compare with, computed once every process has ended (this VM has 2 cores)
    from robot_models.description import load_description
    from robot_models.simulate import simulate_one
    ref = simulate_one(load_description("fivebar"), "computed_torque", duration, True, 1)[1]
    result["inprocess"] = {"rms_error_mm": ref["rms_error_mm"], "max_error_mm": ref["max_error_mm"]}
    return result


def sh(*cmd, ns=None):
    """A command, in the desktop's namespace with ``ns``; raises naming it when it fails."""
    argv = (["ip", "netns", "exec", ns] if ns else []) + list(cmd)
    r = subprocess.run(argv, capture_output=True, text=True)
    if r.returncode != 0:
        raise RuntimeError(f"{' '.join(argv)}: {r.stderr.strip() or r.returncode}")


def setup_two_hosts():
    """Namespaces and the veth link (module docstring); DDS over UDP, discovery on the subnet."""
    for cmd in (["mount", "-t", "tmpfs", "tmpfs", "/dev/shm"], ["mount", "-t", "tmpfs", "tmpfs", "/run"],
                ["ip", "link", "set", "lo", "up"], ["ip", "route", "add", f"{GROUP_TWO_HOSTS}/32", "dev", "lo"],
                ["ip", "netns", "add", DESK_NS],
                ["ip", "link", "add", LINK[0], "type", "veth", "peer", "name", DESK[0]],
                ["ip", "link", "set", DESK[0], "netns", DESK_NS],
                ["ip", "addr", "add", LINK[1], "dev", LINK[0]], ["ip", "link", "set", LINK[0], "up"],
                ["ip", "route", "add", "224.0.0.0/4", "dev", LINK[0]]):
        sh(*cmd)
    for cmd in (["ip", "link", "set", "lo", "up"], ["ip", "addr", "add", DESK[1], "dev", DESK[0]],
                ["ip", "link", "set", DESK[0], "up"], ["ip", "route", "add", "224.0.0.0/4", "dev", DESK[0]]):
        sh(*cmd, ns=DESK_NS)
    os.environ.update(ROS_AUTOMATIC_DISCOVERY_RANGE="SUBNET", FASTDDS_BUILTIN_TRANSPORTS="UDPv4")


def link(up: bool):
    sh("ip", "link", "set", LINK[0], "up" if up else "down")
    if up:          # an interface set down loses its routes; the multicast one is this script's
        sh("ip", "route", "replace", "224.0.0.0/4", "dev", LINK[0])


class StateWatch(Spun):
    """The robot's side of DDS: the bridge's state and diagnostics, nothing else (no reader
    of joint_states, no publisher of effort_command: the run's controller is the desktop's)."""

    def __init__(self):
        import rclpy
        from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus

        from ros_plumbing import bridge_state

        self.rclpy = rclpy
        rclpy.init()
        self.node = rclpy.create_node("robot_side_watch", namespace=NS)
        self.states: list[tuple[float, object]] = []
        self.values: dict = {}
        self.node.create_subscription(DiagnosticStatus, bridge_state.TOPIC,
                                      lambda m: self.states.append((time.monotonic(), bridge_state.decode(m)[0])),
                                      bridge_state.qos())
        self.node.create_subscription(DiagnosticArray, "/diagnostics", self._on_diag, 50)
        self._start_spinning()

    def _on_diag(self, msg):
        for st in msg.status:
            if st.name.startswith(f"{NS}/") and "CAN bridge" in st.name:
                self.values = {kv.key: kv.value for kv in st.values}

    def state(self):
        return self.states[-1][1] if self.states else None

    def applied_at(self, t):
        """The bridge's commands_applied in its last state received before monotonic time t."""
        before = [s for ts, s in self.states if ts <= t and s is not None]
        return before[-1].commands_applied if before else None

    def changes(self, t_ref):
        """(seconds after t_ref, state, reason) of every change of state."""
        out, last = [], None
        for t, s in self.states:
            if s is not None and s.state != last:
                out.append((round(t - t_ref, 3), s.state, s.reason))
                last = s.state
        return out



#: the bridge's counters a two-host run reports
TWO_HOSTS_BRIDGE = ("state", "timeouts", "resumes", "faults", "fault_causes", "commands_applied", "samples",
                    "device_state", "device_watchdog_trips", "feedback_missing", "can_foreign_commander",
                    "stalls_over_20ms", "stall_1", "stall_2", "stall_3")


#: the desktop's nodes (bringup --backend remote).  They run at normal scheduling here
#: (``--desk-priority 0``): the two "hosts" share this VM's 2 cores, and with them at FIFO
#: 40 as well (their realtime default) the FIFO processes of both (DDS over UDP costs more
#: CPU than shared memory) passed the kernel's realtime budget (sched_rt_runtime_us, 95 %):
#: "RT throttling activated", every FIFO thread stopped for ~50 ms, the DAQ's feedback was
#: lost and the bridge faulted at its enable in 5 of 6 runs.  On two machines each has its own.
DESK_NODES = ("trajectory", "forward_kinematics", "controller")


def scenario_two_hosts(duration, cuts, for_good, out, record=True, desk_priority=0, loss_limit=10,
                       bridge_params=()):
    """The stack on two hosts (module docstring); the link cut ``cuts`` times (seconds each),
    1.5 s apart, from 1 s after the loop closed; or for good."""
    result = {"group": GROUP_TWO_HOSTS, "duration": duration, "cuts_s": cuts, "for_good": for_good, "out": out}
    watch = StateWatch()
    dev = br = bu = None
    try:
        dev = device(GROUP_TWO_HOSTS)
        result["device_serving"] = dev.wait_line("serving fivebar", 120)
        br = bridge(GROUP_TWO_HOSTS, "mode:=realtime", f"feedback_loss_limit:={loss_limit}", *bridge_params)
        argv = ["ip", "netns", "exec", DESK_NS, sys.executable, "-m", "stack_bringup.bringup", "--robot", "fivebar",
                "--controller", "computed_torque", "--mode", "realtime", "--backend", "remote", "--enable",
                "--duration", str(duration), "--out", out, "--no-plots",
                # judged by the test, from the figures: realtime on this shared 2-core VM loses samples
                "--min-applied-percent", "50", "--max-missing-percent", str(MAX_MISSING_PERCENT)] \
            + ([] if record else ["--no-record"]) + [a for node in DESK_NODES for a in (
                "--param", f"{node}:realtime_priority:={desk_priority}")]
        result["command"] = " ".join(argv[4:])
        bu = Child("bringup", argv)
        t0 = time.monotonic()
        closed = None
        while time.monotonic() - t0 < 240 and bu.proc.poll() is None:
            # the loop closed: the desktop's commands were applied (bridge_state, sent every 20 ms)
            if any(st is not None and st.commands_applied > 0 for _, st in watch.states[-50:]):
                closed = time.monotonic()
                break
            time.sleep(0.02)
        result["loop_closed"] = closed is not None
        t_ref = closed if closed is not None else time.monotonic()
        result["cuts"] = []
        if closed is not None:
            time.sleep(1.0)
            for i, seconds in enumerate(["for good"] if for_good else cuts):
                if i:
                    time.sleep(1.5)
                t_cut = time.monotonic()
                link(False)
                t_down = time.monotonic()
                if seconds == "for good":
                    result["cuts"].append({"at_s": round(t_down - t_ref, 3), "seconds": "for good",
                                           "ip_s": round(t_down - t_cut, 3), "t_down": t_down})
                    break
                time.sleep(seconds)
                t_up = time.monotonic()
                link(True)
                result["cuts"].append({"at_s": round(t_down - t_ref, 3), "seconds": round(t_up - t_down, 3),
                                       "ip_s": round(t_down - t_cut + time.monotonic() - t_up, 3),
                                       "t_down": t_down, "t_up": time.monotonic()})
        try:
            result["bringup_exit"] = bu.proc.wait(120 + 2 * duration)
        except subprocess.TimeoutExpired:
            result["bringup_exit"] = bu.stop(signal.SIGINT, 30)[0]
        time.sleep(1.0)                     # the robot's side: what the bridge does now
        s = watch.state()
        result["bridge_after"] = None if s is None else {"state": s.state, "reason": s.reason,
                                                         "accepting": s.accepting, "sample": s.sample}
        result["bridge_counters"] = {k: watch.values.get(k) for k in TWO_HOSTS_BRIDGE}
        result["bridge_states"] = watch.changes(t_ref)[:400]
        # commands applied around each cut: from its start (+0.3 s: what was in flight), while
        # the link was down, after it came back (to the next cut, or the end of the run)
        t_end = time.monotonic()
        for i, cut in enumerate(result["cuts"]):
            t_next = result["cuts"][i + 1]["t_down"] if i + 1 < len(result["cuts"]) else t_end
            t_back = cut.get("t_up", t_end)
            cut["applied_down"] = [watch.applied_at(cut["t_down"] + 0.3), watch.applied_at(t_back)]
            cut["applied_after"] = [watch.applied_at(t_back), watch.applied_at(t_next)]
            cut["state_after"] = [(round(t - t_ref, 3), st.state) for t, st in watch.states
                                  if st is not None and t > cut["t_down"]][:1]
            cut.pop("t_down")
            cut.pop("t_up", None)
        result["bridge_sigint"] = br.stop()
        result["device_sigint"] = dev.stop()
    finally:
        for child in (bu, br, dev):
            if child is not None and child.proc.poll() is None:
                child.proc.kill()
        watch.close()
    time.sleep(0.3)
    result["device_counters"] = device_counters(dev)
    result["device_trouble"] = [line for _, line in dev.lines if any(t in line for t in DAQ_TROUBLE)][:12]
    result["bringup_tail"] = [line for _, line in bu.lines[-6:]] if bu is not None else []
    result["leftovers"] = namespace_processes()
    try:
        with open(os.path.join(out, "metrics.json")) as fh:
            doc = json.load(fh)
    except (OSError, ValueError) as exc:
        result["metrics"] = f"no metrics.json: {exc}"
        return result
    m = doc["controllers"]["computed_torque"]
    ros = doc["ros"]
    result["metrics"] = {
        "ok": doc["ok"], "error": doc["error"], "exit_code": doc["exit_code"], "rms_error_mm": m["rms_error_mm"],
        "max_error_mm": m["max_error_mm"], "missing_samples": m["missing_samples"],
        "applied_percent": doc["control"]["applied_percent"], "trajectory": ros["trajectory"],
        "exit_codes": ros["exit_codes"],
        # each node's sample ages (the per-hop budget: one CLOCK_MONOTONIC, one kernel)
        "ages": {node: {k: v for k, v in values.items() if k.startswith("age_") or k.startswith("command_age")}
                 for node, values in ros["diagnostics"].items()}}
    return result


def main():
    if len(sys.argv) > 1 and sys.argv[1] == "two_hosts":
        ap = argparse.ArgumentParser(prog="netns_hardware_run.py two_hosts")
        ap.add_argument("--duration", type=float, default=8.0, help="seconds of experiment")
        ap.add_argument("--cuts", default="", help="comma-separated seconds of each link cut, e.g. 0.1,1")
        ap.add_argument("--for-good", action="store_true", help="cut the link once, for good")
        ap.add_argument("--out", default="/tmp/netns_two_hosts", help="the bringup's output directory")
        ap.add_argument("--no-record", action="store_true", help="the bringup without run.mcap")
        ap.add_argument("--desk-priority", type=int, default=0, help="realtime_priority of the desktop's nodes")
        ap.add_argument("--loss-limit", type=int, default=10, help="the bridge's feedback_loss_limit")
        ap.add_argument("--bridge-param", action="append", default=[], help="NAME:=VALUE for the bridge")
        args = ap.parse_args(sys.argv[2:])
        setup_two_hosts()
        cuts = [float(x) for x in args.cuts.split(",") if x.strip()]
        print("RESULT " + json.dumps({"two_hosts": scenario_two_hosts(args.duration, cuts, args.for_good, args.out,
                                                                       record=not args.no_record,
                                                                       desk_priority=args.desk_priority,
                                                                       loss_limit=args.loss_limit,
                                                                       bridge_params=args.bridge_param)}),
              flush=True)
        return 0
    if len(sys.argv) > 1 and sys.argv[1] == "flood":
        flood_process(sys.argv[2], int(sys.argv[3]))
        return 0
    if len(sys.argv) > 1 and sys.argv[1] == "stack":
        ap = argparse.ArgumentParser(prog="netns_hardware_run.py stack")
        ap.add_argument("--duration", type=float, default=5.0, help="seconds of experiment")
        ap.add_argument("--out", default="/tmp/netns_stack", help="the bringup's output directory")
        args = ap.parse_args(sys.argv[2:])
        setup_namespace()
        print("RESULT " + json.dumps({"stack": scenario_stack(args.duration, args.out)}), flush=True)
        return 0
    setup_namespace()
    result = {}
    probe = Probe()
    # the bridge alone first, the DAQ only after it: python-can's udp_multicast buses of one
    # host share a port, and Linux hands a socket bound to it the datagrams of every group
    # any socket joined (IP_MULTICAST_ALL), so a DAQ serving another group would answer it
    dev = None
    try:
        result["alone"] = scenario_alone(probe)
        dev = device(GROUP_LOOP)
        result["loop"] = scenario_loop(probe, dev)
    finally:
        if dev is not None and dev.proc.poll() is None:
            dev.proc.kill()
        probe.close()
    print("RESULT " + json.dumps(result), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
