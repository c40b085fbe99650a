"""The bridge and the emulated DAQ as their own processes, as a user starts them.

* ``python -m hw_bridge.bridge_node --ros-args -p backend:=sim``: joint_states on
  the 1 kHz schedule over 5 s (after the first message and a 1 s warm-up), every
  sample missing from the stream counted by the bridge as skipped, >= 800 Hz
  received (the rate is printed: 996-999 Hz on a quiet machine, down to 929 Hz in
  this VM's slow phases), exit code 0 on SIGINT;
* a bad parameter: exit code 2 and a message naming it;
* ``python -m hw_bridge.device_main`` (sim_device): exit 0 on SIGTERM, 2 on a bad
  interface;
* the hardware backend with no DAQ on the bus: a fault, enable refused, exit 0 on SIGTERM;
* the protection: 1e9 commands from another process fault the bridge naming the limit,
  the five-bar is braked to rest and the emulated DAQ never reports plant_failure;
* one controller: a second controller process faults the bridge and blocks enable,
  naming both, until it is gone;
* a pose_control node with ``realtime_priority``: every thread of its process FIFO at
  that priority (when permitted), exit 0 on SIGINT; an out-of-range value exits 2.

Each test bounds its own duration; the children inherit this process's
ROS_DOMAIN_ID and ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST (root conftest.py).
"""
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest

from ros_plumbing.rt import cpu_jiffies, steal_percent

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ("robot_models", "ros_plumbing", "pose_control", "hw_bridge")
EXTRA = os.environ.get("BRIDGE_EXTRA_ARGS", "").split()
STEAL_LIMIT_PERCENT = 3.0      # as test_stack.py: above it, timing says nothing about the software


def child_env():
    env = dict(os.environ)
    paths = [str(ROOT / "src" / p) for p in PACKAGES]
    if env.get("PYTHONPATH"):
        paths.append(env["PYTHONPATH"])
    env["PYTHONPATH"] = os.pathsep.join(paths)
    env["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    env["ROS_DOMAIN_ID"] = os.environ["ROS_DOMAIN_ID"]
    env["PYTHONUNBUFFERED"] = "1"
    return env


def thread_scheduling(pid):
    """(name, policy, rt priority) of every thread of ``pid`` (/proc/PID/task/*/stat)."""
    out = []
    for tid in os.listdir(f"/proc/{pid}/task"):
        try:
            with open(f"/proc/{pid}/task/{tid}/stat", encoding="ascii", errors="replace") as fh:
                text = fh.read()
        except OSError:
            continue                                     # the thread ended meanwhile
        name = text[text.index("(") + 1:text.rindex(")")]
        fields = text[text.rindex(")") + 2:].split()     # fields[0] is field 3 (state)
        out.append((name, int(fields[38]), int(fields[37])))
    return out



def spin_in_thread(node, ctx):
    """Spin ``node`` in a daemon thread until the returned future is done: (future, thread)."""
    import rclpy
    from rclpy.experimental import EventsExecutor

    ex = EventsExecutor(context=ctx)
    ex.add_node(node)
    done = rclpy.task.Future()

    def spin():
        while not done.done():
            ex.spin_until_future_complete(done, timeout_sec=0.05)

    th = threading.Thread(target=spin, daemon=True)
    th.start()
    return done, th

def stop(proc, sig=signal.SIGINT, timeout=30.0):
    if proc.poll() is None:
        proc.send_signal(sig)
    try:
        return proc.wait(timeout)
    except subprocess.TimeoutExpired:
        proc.kill()
        proc.wait(5)
        return None


@pytest.mark.slow
@pytest.mark.ros
@pytest.mark.timeout(240)
def test_bridge_process_publishes_at_1khz_and_exits_0_on_sigint():
    rclpy = pytest.importorskip("rclpy")
    from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
    from diagnostic_msgs.msg import DiagnosticArray
    from sensor_msgs.msg import JointState

    proc = subprocess.Popen([sys.executable, "-m", "hw_bridge.bridge_node", "--ros-args",
                             "-r", "__ns:=/proc_test", "-p", "backend:=sim"] + EXTRA,
                            env=child_env(), stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    out_lines = []
    reader = threading.Thread(target=lambda: out_lines.extend(proc.stdout), daemon=True)
    reader.start()
    ctx = rclpy.Context()
    rclpy.init(context=ctx)
    stamps = []
    try:
        node = rclpy.create_node("rate_probe", context=ctx)
        # a deep reader queue: the probe must count what arrives, not drop what it is slow to take
        qos = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1000, reliability=ReliabilityPolicy.BEST_EFFORT)
        node.create_subscription(JointState, "/proc_test/joint_states",
                                 lambda m: stamps.append(m.header.stamp.sec * 1_000_000_000 + m.header.stamp.nanosec),
                                 qos)
        diag = []
        node.create_subscription(DiagnosticArray, "/diagnostics",
                                 lambda m: diag.extend({kv.key: kv.value for kv in st.values}
                                                       for st in m.status if "proc_test" in st.name), 10)
        done, th = spin_in_thread(node, ctx)
        t0 = time.monotonic()
        while not stamps and time.monotonic() - t0 < 150 and proc.poll() is None:
            time.sleep(0.05)
        assert stamps, f"no joint_states within 150 s; bridge output:\n{''.join(out_lines)}"
        time.sleep(1.0)                                   # warm-up
        keys = ("samples", "skipped_samples", "missed_deadlines", "feedback_late", "feedback_missing",
                "loop_period_p99_us", "loop_period_max_us", "loop_cpu_p50_us", "loop_cpu_p99_us")
        # A 5 s window.  The loop keeps absolute 1 ms deadlines; a tick that wakes a whole
        # period late skips to "now" and counts the samples it skipped.  On this shared
        # 2-core VM that happens in slow phases of seconds (929-993 Hz measured with nothing
        # else running), so the received rate is printed and bounded loosely, and what is
        # asserted is the invariant behind it: the stamps follow the 1 kHz schedule, and
        # every sample missing from the stream is one the bridge counted as skipped.
        threads = thread_scheduling(proc.pid)
        n0, t1 = len(stamps), time.monotonic()
        d0 = dict(diag[-1]) if diag else {}
        j0 = cpu_jiffies()
        time.sleep(5.0)
        n1, t2 = len(stamps), time.monotonic()
        steal = steal_percent(j0, cpu_jiffies())
        time.sleep(0.6)                                   # the next diagnostics (2 Hz)
        d1 = dict(diag[-1]) if diag else {}
        window = stamps[n0:n1]
        rate = (n1 - n0) / (t2 - t1)
        distinct = len(set(window))
        span_ms = (window[-1] - window[0]) / 1e6
        slots = round(span_ms) + 1
        skipped = int(float(d1.get("skipped_samples", 0))) - int(float(d0.get("skipped_samples", 0)))
        bridge_says = ", ".join(f"{k} {d0.get(k)} -> {d1.get(k)}" for k in keys)
        print(f"\njoint_states: {n1 - n0} messages in {t2 - t1:.3f} s = {rate:.1f} Hz "
              f"({distinct} distinct stamps spanning {span_ms:.0f} ms, {slots - distinct} samples "
              f"missing, {skipped} skipped by the bridge); hypervisor steal {steal} %; bridge: {bridge_says}")
        rc = stop(proc, signal.SIGINT)
        done.set_result(True)
        th.join(5)
    finally:
        if proc.poll() is None:
            proc.kill()
        rclpy.try_shutdown(context=ctx)
    reader.join(5)
    print("".join(out_lines[-5:]))
    assert rc == 0, "".join(out_lines)
    assert distinct == n1 - n0                             # every message a different sample
    assert all((b - a) % 1_000_000 == 0 for a, b in zip(window, window[1:]))   # on the 1 ms grid
    assert abs(span_ms - 5000.0) < 50.0, span_ms             # the schedule keeps real time
    # every missing sample was counted (skipped), up to 0.2 % lost in transport
    assert slots - distinct <= skipped + 10, (slots - distinct, skipped, bridge_says)
    # the received rate is a machine figure: bounded only while the hypervisor leaves the VM
    # alone (at 7-14 % steal a bare 1 kHz loop with no work misses 5-11 % of its ticks here)
    if steal < STEAL_LIMIT_PERCENT:
        assert rate >= 800.0, f"{rate:.1f} Hz; bridge: {bridge_says}; output:\n{''.join(out_lines[-20:])}"
    # realtime sim defaults: the loop thread SCHED_FIFO 50, every other thread of the
    # process (executor, DDS) FIFO 45 below it; without the privilege all normal, and said
    print(f"threads: {sorted(threads)}; diagnostics: scheduling {d1.get('scheduling')!r}, "
          f"executor_scheduling {d1.get('executor_scheduling')!r}")
    loop = [t for t in threads if t[0] == "hw_bridge_loop"]
    others = [t for t in threads if t[0] != "hw_bridge_loop"]
    assert len(loop) == 1 and len(others) >= 3, threads
    if "not permitted" in d1.get("scheduling", ""):
        assert "not permitted" in d1.get("executor_scheduling", ""), d1
        assert all(policy == 0 for _, policy, _ in threads), threads
    else:
        assert d1.get("scheduling") == "SCHED_FIFO 50", d1
        assert d1.get("executor_scheduling", "").startswith("SCHED_FIFO 45 ("), d1
        assert loop[0][1:] == (1, 50), loop                       # SCHED_FIFO = 1
        assert all(t[1:] == (1, 45) for t in others), others


@pytest.mark.ros
@pytest.mark.timeout(120)
def test_bridge_process_exits_2_naming_a_bad_parameter():
    r = subprocess.run([sys.executable, "-m", "hw_bridge.bridge_node", "--ros-args", "-p", "backend:=simulated"],
                       env=child_env(), capture_output=True, text=True, timeout=110)
    assert r.returncode == 2
    assert "backend" in r.stderr and "simulated" in r.stderr


@pytest.mark.timeout(120)
def test_sim_device_process_exits_0_on_sigterm_and_2_on_a_bad_interface():
    r = subprocess.run([sys.executable, "-m", "hw_bridge.device_main", "--interface", "no_such_interface"],
                       env=child_env(), capture_output=True, text=True, timeout=110)
    assert r.returncode == 2 and "no_such_interface" in r.stderr
    # `virtual` is in-process only: alone on its channel, but the executable runs as in a lab
    proc = subprocess.Popen([sys.executable, "-m", "hw_bridge.device_main", "--interface", "virtual",
                             "--channel", "proc-test"], env=child_env(), stdout=subprocess.PIPE,
                            stderr=subprocess.STDOUT, text=True)
    t0 = time.monotonic()
    line = ""
    while "serving" not in line and time.monotonic() - t0 < 100:
        line = proc.stdout.readline()
        if not line and proc.poll() is not None:
            break
    assert "serving fivebar (2 axes)" in line
    assert stop(proc, signal.SIGTERM) == 0


@pytest.mark.ros
@pytest.mark.timeout(180)
def test_bridge_process_without_a_daq_faults_refuses_enable_and_exits_0_on_sigterm():
    """hardware backend on a virtual channel nobody answers: the bridge reports a fault
    (it does not crash or hang), the enable service answers success=False saying the DAQ
    never answered, and SIGTERM still ends it with exit code 0."""
    ns = "/proc_term"
    proc = start_node("hw_bridge.bridge_node", ns, "-p", "backend:=hardware", "-p", "can.interface:=virtual",
                      "-p", "can.channel:=nobody-home", "-p", "can.startup_timeout:=0.2")
    probe = None
    try:
        t0 = time.monotonic()
        while time.monotonic() - t0 < 100 and proc.poll() is None and not any(
                "no DEVICE_STATUS" in line for line in proc.lines):
            time.sleep(0.05)
        probe = Probe(ns)
        answer = probe.call(f"{ns}/enable")
    finally:
        if probe is not None:
            probe.close()
        rc = stop(proc, signal.SIGTERM)
    out = output_of(proc)
    assert any("state fault" in x and "no DEVICE_STATUS" in x for x in out.splitlines()), out
    assert not answer[0] and "the DAQ has not answered on virtual:nobody-home" in answer[1], answer
    assert rc == 0, out


@pytest.mark.ros
@pytest.mark.timeout(180)
def test_node_realtime_priority_applies_to_every_thread_of_its_process():
    env = child_env()
    proc = subprocess.Popen([sys.executable, "-m", "pose_control.forward_kinematics_node", "--ros-args",
                             "-r", "__ns:=/rt_test", "-p", "realtime_priority:=40"],
                            env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    out_lines = []
    reader = threading.Thread(target=lambda: out_lines.extend(proc.stdout), daemon=True)
    reader.start()
    try:
        t0 = time.monotonic()
        while time.monotonic() - t0 < 120 and proc.poll() is None and \
                not any("realtime_priority:" in line for line in out_lines):
            time.sleep(0.1)
        time.sleep(0.5)                                   # the executor's threads exist by now
        threads = thread_scheduling(proc.pid)
    finally:
        rc = stop(proc, signal.SIGINT)
    reader.join(5)
    said = [line for line in out_lines if "realtime_priority:" in line]
    print(f"threads: {sorted(threads)}; said: {said}")
    assert rc == 0, "".join(out_lines)
    assert said, "".join(out_lines)
    assert len(threads) >= 3
    if "not permitted" in said[0]:
        assert all(policy == 0 for _, policy, _ in threads), threads
    else:
        assert "SCHED_FIFO 40" in said[0], said
        assert all(t[1:] == (1, 40) for t in threads), threads


@pytest.mark.ros
@pytest.mark.timeout(120)
def test_node_realtime_priority_out_of_range_exits_2():
    out = subprocess.run([sys.executable, "-m", "pose_control.controller_node", "--ros-args",
                          "-p", "realtime_priority:=100"], env=child_env(), capture_output=True, text=True,
                         timeout=100)
    assert out.returncode == 2, out.stdout + out.stderr
    assert "realtime_priority" in out.stdout + out.stderr


# --------------------------------------------------------------- protection, one controller
class Probe:
    """A node of this test process (its own rclpy context, spun on a thread) watching the
    bridge of namespace ``ns``: its bridge_state and its /diagnostics status; it subscribes
    effort_command as a recorder or ``ros2 topic echo`` would, calls the bridge's services
    and, with ``command``, answers every joint_states with that effort command."""

    def __init__(self, ns, command=None):
        import rclpy
        from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
        from rclpy.experimental import EventsExecutor
        from sensor_msgs.msg import JointState
        from std_msgs.msg import Float64MultiArray

        from robot_models.description import load_description
        from ros_plumbing import bridge_state
        from ros_plumbing.messages import effort_codec, stamp_to_ns
        from ros_plumbing.node_main import stream_qos

        self.rclpy = rclpy
        self.ctx = rclpy.Context()
        rclpy.init(context=self.ctx)
        self.node = rclpy.create_node("probe", namespace=ns, context=self.ctx)
        self.states, self.diag, self.echoed = [], [], []
        self.node.create_subscription(DiagnosticStatus, "bridge_state",
                                      lambda m: self.states.append(bridge_state.decode(m)[0]), bridge_state.qos())
        self.node.create_subscription(
            DiagnosticArray, "/diagnostics",
            lambda m: self.diag.extend((st.level, st.message, {kv.key: kv.value for kv in st.values})
                                       for st in m.status if st.name.startswith(f"{ns}/") and "CAN bridge" in st.name),
            10)
        self.node.create_subscription(Float64MultiArray, "effort_command", lambda m: self.echoed.append(m),
                                      stream_qos(False))
        if command is not None:
            model = load_description("fivebar").model
            codec = effort_codec(model.joint_names, model.effort_units)
            pub = self.node.create_publisher(Float64MultiArray, "effort_command", stream_qos(False))
            self.node.create_subscription(
                JointState, "joint_states",
                lambda m: pub.publish(codec.encode_reused(stamp_to_ns(m.header.stamp), command)), stream_qos(False))
        self.ex = EventsExecutor(context=self.ctx)
        self.ex.add_node(self.node)
        self.done = rclpy.task.Future()
        self.thread = threading.Thread(target=self._spin, daemon=True)
        self.thread.start()

    def _spin(self):
        while not self.done.done():
            self.ex.spin_until_future_complete(self.done, timeout_sec=0.05)

    def wait(self, cond, timeout, what):
        t0 = time.monotonic()
        while time.monotonic() - t0 < timeout:
            if cond():
                return
            time.sleep(0.05)
        raise AssertionError(f"{what} not within {timeout} s; bridge_state {self.states[-1:]}, "
                             f"diagnostics {self.diag[-1:]}")

    def state(self):
        return self.states[-1] if self.states else None

    def values(self):
        return self.diag[-1][2] if self.diag else {}

    def call(self, service, timeout=20.0):
        from std_srvs.srv import Trigger
        cli = self.node.create_client(Trigger, service)
        assert cli.wait_for_service(timeout_sec=timeout), f"no service {service}"
        fut = cli.call_async(Trigger.Request())
        self.wait(fut.done, timeout, f"an answer from {service}")
        return fut.result().success, fut.result().message

    def close(self):
        if not self.done.done():
            self.done.set_result(True)
        self.thread.join(5)
        self.rclpy.try_shutdown(context=self.ctx)


def start_node(module, ns, *args):
    """A node as its own process (output to a pipe read on a thread: ``proc.lines``)."""
    proc = subprocess.Popen([sys.executable, "-m", module, "--ros-args", "-r", f"__ns:={ns}", *args],
                            env=child_env(), stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    proc.lines = []
    proc.reader = threading.Thread(target=lambda: proc.lines.extend(proc.stdout), daemon=True)
    proc.reader.start()
    return proc


def output_of(proc):
    proc.reader.join(5)
    return "".join(proc.lines)


@pytest.mark.slow
@pytest.mark.ros
@pytest.mark.timeout(300)
def test_bridge_process_brakes_and_faults_on_1e9_commands_and_the_robot_survives():
    """The user's case through processes: a publisher answers every joint_states with a
    1e9 effort command (a valid layout and stamp).  The bridge (sim backend, realtime)
    faults naming the limit, brakes the five-bar to rest, then zero output with the DAQ's
    e-stop; the emulated DAQ never reports plant_failure; SIGINT ends the bridge with 0."""
    ns = "/prot_test"
    bridge = start_node("hw_bridge.bridge_node", ns, "-p", "backend:=sim")
    probe = None
    try:
        probe = Probe(ns, command=np.array([1e9, 1e9]))
        probe.wait(lambda: probe.state() is not None and probe.state().state == "fault", 150, "a fault")
        tripped = probe.state().reason
        probe.wait(lambda: "zero output" in probe.state().reason, 30, "the end of the brake")
        probe.wait(lambda: probe.values().get("protection_brake") == "off"
                   and probe.values().get("device_state") == "estop", 10, "diagnostics after the brake")
        final, values = probe.state().reason, probe.values()
    finally:
        if probe is not None:
            probe.close()
        rc = stop(bridge, signal.SIGINT)
    out = output_of(bridge)
    print(f"\nbridge tripped: {tripped}\nthen: {final}\ncounters: trips {values.get('protection_trips')}, "
          f"brake samples {values.get('brake_samples')}, saturated {values.get('commands_saturated')}, "
          f"ignored {values.get('commands_ignored_state')}")
    assert tripped.startswith("protection: joint q"), tripped
    assert "velocity" in tripped or "would stop at" in tripped or "singularity measure" in tripped, tripped
    assert "braked to rest" in final, final
    assert values["protection_trips"] == "1" and int(values["brake_samples"]) > 0
    assert values["device_last_error"] == "" and "plant" not in out, out[-3000:]
    assert rc == 0, out[-3000:]


@pytest.mark.slow
@pytest.mark.ros
@pytest.mark.timeout(300)
def test_a_second_controller_process_faults_the_bridge_and_blocks_enable():
    """Two pose_control controller processes on one bridge: while the second exists the
    bridge is in fault (zero output), ERROR in /diagnostics and its log naming both, and
    enable is refused naming them; this test's own effort_command subscriber (as the
    recorder or ``ros2 topic echo``) never counts as a publisher.  With the second one
    stopped, enable succeeds."""
    from diagnostic_msgs.msg import DiagnosticStatus
    ns = "/two_ctl"
    bridge = start_node("hw_bridge.bridge_node", ns, "-p", "backend:=sim")
    first = start_node("pose_control.controller_node", ns, "-p", "robot:=fivebar")
    second = None
    probe = None
    try:
        probe = Probe(ns)
        # enabled (auto_enable), in timeout without commands (this controller has no pose
        # to act on); a VM stall of 100 ms may trip the DAQ's watchdog: an operator enables again
        probe.wait(lambda: probe.values().get("effort_command_publishers") == f"1: {ns}/controller"
                   and probe.state() is not None and probe.state().state != "disabled", 150,
                   "the bridge started with one controller")
        if not probe.state().accepting:
            assert probe.call(f"{ns}/enable")[0], probe.state()
        second = start_node("pose_control.controller_node", ns, "-p", "robot:=fivebar", "-r", "__node:=controller_b")
        # the second's matching may freeze the bridge past the DAQ's watchdog first (a fault
        # already: the interlock is then one more of its causes, the reason stays the first)
        causes = lambda: probe.values().get("fault_causes", "")                          # noqa: E731
        probe.wait(lambda: probe.state().state == "fault" and "publishers" in causes(), 150,
                   "a fault on the second publisher")
        fault = probe.state().reason
        # the graph may name the second node a moment after its publisher matched
        probe.wait(lambda: f"{ns}/controller_b" in causes(), 10, "the second node named")
        reason, cause_text = probe.state().reason, causes()
        probe.wait(lambda: probe.diag[-1][0] == DiagnosticStatus.ERROR and "controller_b" in probe.diag[-1][1], 10,
                   "ERROR in /diagnostics")
        diag_message = probe.diag[-1][1]
        refused = probe.call(f"{ns}/enable")
        assert stop(second, signal.SIGINT) == 0, output_of(second)[-2000:]
        probe.wait(lambda: probe.values().get("effort_command_publishers") == f"1: {ns}/controller", 30,
                   "one publisher again")
        enabled = probe.call(f"{ns}/enable")
        probe.wait(lambda: probe.state().accepting, 10, "enabled again")
    finally:
        if probe is not None:
            probe.close()
        codes = [stop(p, signal.SIGINT) for p in (second, first, bridge) if p is not None]
    out = output_of(bridge)
    print(f"\nfault: {fault}\nthen: {reason}\nenable: {refused}; after the second stopped: {enabled}")
    for text in (cause_text, diag_message, refused[1]):
        assert f"{ns}/controller, {ns}/controller_b" in text, text
    assert reason.startswith("2 publishers on /two_ctl/effort_command") or "publishers" not in fault, reason
    assert not refused[0] and refused[1].startswith("enable refused: 2 publishers")
    assert enabled[0], enabled
    assert any("ERROR" in line and f"{ns}/controller_b" in line for line in out.splitlines()), out[-3000:]
    assert codes == [0] * len(codes), out[-3000:]


@pytest.mark.ros
@pytest.mark.timeout(180)
def test_realtime_auto_enable_waits_for_the_readers_of_joint_states():
    """With ``auto_enable_readers:=1`` the sim bridge stays disabled, saying why, until a
    publisher of effort_command and a reader of joint_states matched (the DDS matching of a reader froze the bridge process
    for 0.33 s, and must happen while the DAQ is disabled); then it enables by itself."""
    rclpy = pytest.importorskip("rclpy")
    from diagnostic_msgs.msg import DiagnosticStatus
    from sensor_msgs.msg import JointState

    from ros_plumbing import bridge_state

    proc = subprocess.Popen([sys.executable, "-m", "hw_bridge.bridge_node", "--ros-args", "-r", "__ns:=/hold_test",
                             "-p", "backend:=sim", "-p", "auto_enable_readers:=1"] + EXTRA,
                            env=child_env(), stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    out_lines = []
    threading.Thread(target=lambda: out_lines.extend(proc.stdout), daemon=True).start()
    ctx = rclpy.Context()
    rclpy.init(context=ctx)
    states = []
    try:
        node = rclpy.create_node("hold_probe", context=ctx)
        node.create_subscription(DiagnosticStatus, "/hold_test/bridge_state",
                                 lambda m: states.append((time.monotonic(), bridge_state.decode(m)[0])),
                                 bridge_state.qos())
        done, th = spin_in_thread(node, ctx)
        t0 = time.monotonic()
        while not any(s and "auto_enable waits" in s.reason for _, s in states) and time.monotonic() - t0 < 150:
            time.sleep(0.05)
        assert any(s and "auto_enable waits" in s.reason for _, s in states), "".join(out_lines[-20:])
        time.sleep(2.0)                            # no reader: it keeps waiting
        assert states[-1][1].state == "disabled" and "effort_command" in states[-1][1].reason
        from std_msgs.msg import Float64MultiArray
        node.create_publisher(Float64MultiArray, "/hold_test/effort_command", 10)   # a controller
        time.sleep(2.0)                            # a controller but no reader: it keeps waiting
        assert states[-1][1].state == "disabled" and "readers of joint_states" in states[-1][1].reason
        t_reader = time.monotonic()
        node.create_subscription(JointState, "/hold_test/joint_states", lambda m: None, 10)
        while states[-1][1].state != "enabled" and time.monotonic() - t_reader < 30:
            time.sleep(0.05)
        enabled_at = next((t for t, s in states if s and s.state == "enabled"), None)
        assert enabled_at is not None and enabled_at > t_reader, "".join(out_lines[-20:])
        print(f"enabled {enabled_at - t_reader:.2f} s after the reader appeared")
        rc = stop(proc, signal.SIGINT)
        done.set_result(True)
        th.join(5)
    finally:
        if proc.poll() is None:
            proc.kill()
        rclpy.try_shutdown(context=ctx)
    assert rc == 0
    assert any("auto_enable: 1 reader(s) of joint_states matched, settled" in line for line in out_lines)
