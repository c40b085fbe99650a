"""The bridge and the emulated DAQ as their own processes, as a user starts them.

* ``python -m hw_bridge.bridge_node --ros-args -p backend:=sim``: joint_states on
  the 1 kHz schedule over 5 s (after the first message and a 1 s warm-up), every
  sample missing from the stream counted by the bridge as skipped, >= 800 Hz
  received (the rate is printed: 996-999 Hz on a quiet machine, down to 929 Hz in
  this VM's slow phases), exit code 0 on SIGINT;
* a bad parameter: exit code 2 and a message naming it;
* ``python -m hw_bridge.device_main`` (sim_device): exit 0 on SIGTERM, 2 on a bad
  interface;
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
    from rclpy.experimental import EventsExecutor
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
        ex = EventsExecutor(context=ctx)
        ex.add_node(node)
        done = rclpy.task.Future()

        def spin():
            while not done.done():
                ex.spin_until_future_complete(done, timeout_sec=0.05)

        th = threading.Thread(target=spin, daemon=True)
        th.start()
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
@pytest.mark.timeout(120)
def test_bridge_process_without_a_daq_faults_and_exits_0_on_sigterm():
    """hardware backend on a virtual channel nobody answers: the bridge reports a fault
    (it does not crash or hang) and SIGTERM still ends it with exit code 0."""
    proc = subprocess.Popen([sys.executable, "-m", "hw_bridge.bridge_node", "--ros-args", "-r", "__ns:=/proc_term",
                             "-p", "backend:=hardware", "-p", "can.interface:=virtual",
                             "-p", "can.channel:=nobody-home", "-p", "can.startup_timeout:=0.2"],
                            env=child_env(), stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    lines = []
    t0 = time.monotonic()
    while time.monotonic() - t0 < 100:
        line = proc.stdout.readline()
        if not line and proc.poll() is not None:
            break
        lines.append(line)
        if "no DEVICE_STATUS" in line:
            break
    assert any("state fault" in x and "no DEVICE_STATUS" in x for x in lines), "".join(lines)
    assert stop(proc, signal.SIGTERM) == 0, "".join(lines)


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
