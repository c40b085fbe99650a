#!/usr/bin/env python3
"""Figures of the CAN bridge (docs/PROTOCOL.md: Bus load, Performance); prints one JSON document.

    python benchmarks/bench_bridge.py [--only node,floor,qos,work,codecs,lockstep,realtime,bus_load]
        [--robots fivebar,hexapod] [--seconds 5] [--cycles 3000] [--root CHECKOUT]
        [--bridge-param NAME:=VALUE ...]

* ``node`` - the bridge node as its own process (``backend:=sim``, realtime), as in the
  stack, answered by an echo controller in this process (one effort_command per
  joint_states, as soon as it arrives): the bridge process's CPU (% of one core, and
  us per sample, emulated DAQ included) and that of each of its threads, over
  ``--seconds`` after a warm-up, with the bridge's own diagnostics (loop CPU per
  sample, period, deadlines, command age).  ``--root`` measures the node of another
  checkout of this repository (e.g. an older commit, for before/after figures).
* ``floor`` - what ROS alone costs at 1 kHz here: a thread that only sleeps to 1 ms
  deadlines; the same thread publishing a serialized 2-joint JointState to one
  subscriber; and that subscriber's process (EventsExecutor, an empty raw callback).
* ``qos`` - the cost of the reliable keep-last-1 joint_states writer against a best-effort
  one at 1 kHz: the floor's publishing loop with each writer, to a best-effort and to a
  reliable (default-QoS) subscriber process (docs/PERFORMANCE.md, "Serving every subscriber").
* ``work`` - the bridge core's work per sample without ROS nodes: the loop paced at
  1 ms as in the node (the cost of a Python call after a sleep is several times its
  cost in a tight loop on this project's machines), the command submitted from the
  same thread, for 2 and 6 axes, over the inline link of ``backend:=sim`` and over
  python-can's virtual bus with the emulator on its own thread.  ``cpu`` is the
  thread CPU of the tick (the emulator's too when inline), ``process`` the process's.
* ``codecs`` - one 6-axis cycle's frame encoding/decoding, precompiled vs cantools.
* ``lockstep`` - lockstep samples per second through core + emulated DAQ (no ROS).
* ``realtime`` - the bridge node (no controller attached) for ``--seconds``: period
  and lateness against the absolute deadlines, missed deadlines (later than dt/2),
  skipped samples, with SCHED_FIFO 50 and with normal scheduling.
* ``bus_load`` - the bus load of each frame layout (docs/PROTOCOL.md's table).
* ``guard`` - the bridge's protection (hw_bridge.protection.MechanismGuard.check, one
  call per sample) for the five-bar and the Hexapod along a moving trajectory: thread
  CPU per call in a tight loop and right after a 1 ms sleep (as in the loop), with the
  hypervisor's steal over the run (the figures mean little when it is high).

The machine's load average is reported with the figures: on a shared machine they
depend on what else runs.  ROS traffic stays on this machine
(ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST, a domain id of its own).
"""
from __future__ import annotations

import argparse
import json
import os
import platform
import subprocess
import sys
import threading
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
for pkg in ("robot_models", "ros_plumbing", "hw_bridge"):
    p = str(ROOT / "src" / pkg)
    if p not in sys.path:
        sys.path.insert(0, p)
os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
os.environ.setdefault("ROS_DOMAIN_ID", str(150 + os.getpid() % 50))

import numpy as np  # noqa: E402

from robot_models.description import load_description  # noqa: E402

from hw_bridge import protocol as P  # noqa: E402
from hw_bridge.bridge import BridgeConfig, BridgeCore  # noqa: E402
from hw_bridge.device import device_from_description  # noqa: E402
from hw_bridge.protection import MechanismGuard  # noqa: E402
from ros_plumbing.rt import cpu_jiffies, reduce_timer_slack, steal_percent  # noqa: E402
from hw_bridge.simlink import SimLink  # noqa: E402
from hw_bridge.testing import six_axis_device  # noqa: E402
from hw_bridge.transport import Transport, open_bus  # noqa: E402

CLK_TCK = os.sysconf("SC_CLK_TCK")


def pct(values) -> dict:
    v = np.asarray(values, dtype=float)
    return {"median": round(float(np.median(v)), 1), "p99": round(float(np.percentile(v, 99)), 1),
            "max": round(float(v.max()), 1)}


def _cpu_s(pid: int, tid: int | None = None) -> float:
    path = f"/proc/{pid}/stat" if tid is None else f"/proc/{pid}/task/{tid}/stat"
    with open(path, encoding="ascii") as fh:
        f = fh.read().rsplit(")", 1)[1].split()
    return (int(f[11]) + int(f[12])) / CLK_TCK


def _threads(pid: int) -> dict:
    out = {}
    for t in os.listdir(f"/proc/{pid}/task"):
        try:
            with open(f"/proc/{pid}/task/{t}/comm", encoding="ascii") as fh:
                name = fh.read().strip()
            out[int(t)] = (name, _cpu_s(pid, int(t)))
        except OSError:
            pass
    return out


def _sub_env() -> dict:
    """Environment of a helper process: this checkout's packages first (sys.path[:3] missed
    them when PYTHONPATH already listed them, and the helper died on its imports)."""
    paths = [str(ROOT / "src" / p) for p in ("robot_models", "ros_plumbing", "hw_bridge")]
    return dict(os.environ, PYTHONPATH=os.pathsep.join(paths + [os.environ.get("PYTHONPATH", "")]))


def _sleep_to(deadline_ns: int) -> None:
    r = deadline_ns - time.monotonic_ns()
    if r > 0:
        time.sleep(r / 1e9)


# ----------------------------------------------------------------------------- node
def bench_node(robot: str, seconds: float, root: Path, params: list[str]) -> dict:
    """The bridge node process + an echo controller here (see the module docstring)."""
    import rclpy
    from diagnostic_msgs.msg import DiagnosticArray
    from rclpy.node import Node
    from sensor_msgs.msg import JointState
    from std_msgs.msg import Float64MultiArray

    from ros_plumbing.messages import effort_codec, stamp_to_ns
    from ros_plumbing.node_main import make_executor, stream_qos

    desc = load_description(robot)
    ns = f"/bench_{robot}_{os.getpid()}"
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join(str(root / "src" / p) for p in ("robot_models", "ros_plumbing", "hw_bridge"))
    cmd = [sys.executable, "-m", "hw_bridge.bridge_node", "--ros-args", "-r", f"__ns:={ns}",
           "-p", f"robot:={robot}"]
    for p in params:
        cmd += ["-p", p]
    proc = subprocess.Popen(cmd, env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    rclpy.init()
    node = Node("bench_echo", namespace=ns)
    codec = effort_codec(desc.model.joint_names, desc.model.effort_units)
    pub = node.create_publisher(Float64MultiArray, "effort_command", stream_qos(False))
    home = desc.model.home()
    count = [0]

    def on_js(m):                       # a weak spring towards home, answered at once
        count[0] += 1
        q = np.frombuffer(m.position) if not isinstance(m.position, list) else np.array(m.position)
        pub.publish(codec.encode_reused(stamp_to_ns(m.header.stamp), 0.2 * (home - q)))

    node.create_subscription(JointState, "joint_states", on_js, stream_qos(False))
    diag = []
    node.create_subscription(DiagnosticArray, "/diagnostics", lambda a: diag.extend(
        {kv.key: kv.value for kv in st.values} for st in a.status if ns in st.name), 10)
    ex = make_executor()
    ex.add_node(node)
    stop = rclpy.task.Future()

    def spin():
        while not stop.done():
            ex.spin_until_future_complete(stop, timeout_sec=0.1)

    th = threading.Thread(target=spin, daemon=True)
    th.start()
    try:
        t0 = time.monotonic()
        while count[0] < 100 and time.monotonic() - t0 < 180 and proc.poll() is None:
            time.sleep(0.1)
        if count[0] < 100:
            return {"error": f"no joint_states from the bridge: {proc.stdout.read() if proc.poll() is not None else ''}"}
        time.sleep(2.0)                                   # warm-up
        d0 = dict(diag[-1]) if diag else {}
        c0, th0, w0, n0 = _cpu_s(proc.pid), _threads(proc.pid), time.monotonic(), count[0]
        time.sleep(seconds)
        c1, th1, w1, n1 = _cpu_s(proc.pid), _threads(proc.pid), time.monotonic(), count[0]
        time.sleep(0.7)                                   # the next diagnostics (2 Hz)
        d1 = dict(diag[-1]) if diag else {}
    finally:
        proc.send_signal(2)
        try:
            rc = proc.wait(30)
        except subprocess.TimeoutExpired:
            proc.kill()
            rc = proc.wait()
        stop.set_result(True)
        th.join(5)
        node.destroy_node()
        rclpy.try_shutdown()
    wall = w1 - w0
    samples = int(d1.get("samples", 0)) - int(d0.get("samples", 0))
    ticks = samples + int(d1.get("feedback_missing", 0)) - int(d0.get("feedback_missing", 0))
    threads = {}
    for tid, (name, cpu) in th1.items():
        if tid in th0 and cpu - th0[tid][1] > 0:
            threads[name] = round(threads.get(name, 0.0) + 100.0 * (cpu - th0[tid][1]) / wall, 1)
    keys = ("loop_cpu_p50_us", "loop_cpu_p99_us", "loop_period_p50_us", "loop_period_p99_us", "loop_period_max_us",
            "tick_lateness_p99_us", "command_age_p50_us", "command_age_p99_us", "command_age_max_us", "scheduling")
    counters = ("missed_deadlines", "skipped_samples", "feedback_late", "feedback_missing", "commands_applied",
                "command_sets_sent", "timeouts")
    return {"robot": robot, "params": params, "seconds": round(wall, 2), "exit_code": rc,
            "process_cpu_percent": round(100.0 * (c1 - c0) / wall, 1),
            "process_cpu_us_per_sample": round(1e6 * (c1 - c0) / max(ticks, 1), 1),
            "threads_cpu_percent": dict(sorted(threads.items(), key=lambda kv: -kv[1])),
            "echo_rate_hz": round((n1 - n0) / wall, 1), "samples": samples,
            "diagnostics": {k: d1.get(k) for k in keys},
            "counters_in_window": {k: int(d1.get(k, 0)) - int(d0.get(k, 0)) for k in counters}}


# ---------------------------------------------------------------------------- floor
_FLOOR_SUB = """
import sys, threading, rclpy
from sensor_msgs.msg import JointState
from ros_plumbing.node_main import make_executor, stream_qos
rclpy.init()
node = rclpy.create_node("bench_floor_sub")
reliable = len(sys.argv) > 3 and sys.argv[3] == "reliable"
node.create_subscription(JointState, sys.argv[1], lambda raw: None, stream_qos(reliable, 10 if reliable else 1),
                         raw=True)
ex = make_executor(); ex.add_node(node); stop = rclpy.task.Future()
threading.Timer(float(sys.argv[2]), lambda: stop.set_result(True)).start()
while not stop.done():
    ex.spin_until_future_complete(stop, timeout_sec=0.1)
"""


def bench_floor(seconds: float) -> dict:
    """1 kHz costs that do not depend on the bridge (see the module docstring)."""
    import rclpy
    from sensor_msgs.msg import JointState

    from ros_plumbing.node_main import stream_qos
    from ros_plumbing.cdr import JointStateWriter

    reduce_timer_slack()
    n = int(seconds * 1000)
    t0, c0 = time.monotonic_ns(), time.thread_time_ns()
    for k in range(1, n + 1):
        _sleep_to(t0 + k * 1_000_000)
    empty = (time.thread_time_ns() - c0) / n / 1e3
    topic = f"/bench_floor_{os.getpid()}"
    env = _sub_env()
    sub = subprocess.Popen([sys.executable, "-c", _FLOOR_SUB, topic, str(seconds + 4)], env=env)
    rclpy.init()
    node = rclpy.create_node("bench_floor_pub")
    pub = node.create_publisher(JointState, topic, stream_qos(False))
    w = JointStateWriter(["a", "b"])
    try:
        t_wait = time.monotonic()
        while pub.get_subscription_count() < 1 and time.monotonic() - t_wait < 30:
            time.sleep(0.05)
        time.sleep(1.0)
        t0, c0, s0 = time.monotonic_ns(), time.thread_time_ns(), _cpu_s(sub.pid)
        for k in range(1, n + 1):
            _sleep_to(t0 + k * 1_000_000)
            pub.publish(w.fill(k * 1_000_000, [1.0, 2.0], [3.0, 4.0], [5.0, 6.0]))
        c1, s1 = time.thread_time_ns(), _cpu_s(sub.pid)
    finally:
        node.destroy_node()
        rclpy.try_shutdown()
        sub.wait(30)
    return {"empty_1khz_loop_us_per_tick": round(empty, 1),
            "publish_loop_us_per_tick": round((c1 - c0) / n / 1e3, 1),
            "subscriber_process_us_per_message": round(1e6 * (s1 - s0) / n, 1),
            "note": "thread CPU of a loop that only sleeps to 1 ms deadlines; the same loop publishing a "
                    "serialized 2-joint JointState to one subscriber; that subscriber's process CPU "
                    "(EventsExecutor, an empty raw callback) per message"}


# ------------------------------------------------------------------------------ qos
def bench_qos(seconds: float, rounds: int = 4) -> dict:
    """The bridge's joint_states publication at 1 kHz with a best-effort writer and with the
    reliable keep-last-1 writer it uses (ros_plumbing.node_main.served_qos), to a subscriber
    process that is best effort (the stack's nodes in realtime) or reliable (rclpy's default
    QoS, depth 10: robot_state_publisher, ros2 topic echo, user scripts): the loop thread's
    CPU per tick, the publish call's duration, and the subscriber's CPU per message.  The
    three cases alternate in ``rounds`` windows each, so that they share the machine's mood."""
    import rclpy
    from sensor_msgs.msg import JointState

    from ros_plumbing.cdr import JointStateWriter
    from ros_plumbing.node_main import served_qos, stream_qos
    from ros_plumbing.rt import cpu_jiffies, steal_percent

    reduce_timer_slack()
    cases = (("best_effort", "best_effort"), ("reliable", "best_effort"), ("reliable", "reliable"))
    n = max(int(seconds * 1000 / rounds), 1)
    env = _sub_env()
    acc = {c: {"cpu_ns": 0, "calls": [], "sub_s": 0.0, "ticks": 0} for c in cases}
    rclpy.init()
    subs = {}
    try:
        node = rclpy.create_node("bench_qos_pub")
        w = JointStateWriter(["a", "b"])
        pubs = {}
        for writer, reader in cases:
            topic = f"/bench_qos_{os.getpid()}_{writer}_{reader}"
            subs[(writer, reader)] = subprocess.Popen(
                [sys.executable, "-c", _FLOOR_SUB, topic, str(3 * seconds + 60), reader], env=env)
            pubs[(writer, reader)] = node.create_publisher(
                JointState, topic, served_qos() if writer == "reliable" else stream_qos(False))
        t_wait = time.monotonic()
        while any(p.get_subscription_count() < 1 for p in pubs.values()) and time.monotonic() - t_wait < 60:
            time.sleep(0.05)
        time.sleep(1.0)
        j0 = cpu_jiffies()
        for _ in range(rounds):
            for case in cases:
                pub, a, sub = pubs[case], acc[case], subs[case]
                call = np.empty(n)
                s0 = _cpu_s(sub.pid)
                t0, c0 = time.monotonic_ns(), time.thread_time_ns()
                for k in range(1, n + 1):
                    _sleep_to(t0 + k * 1_000_000)
                    raw = w.fill(k * 1_000_000, [1.0, 2.0], [3.0, 4.0], [5.0, 6.0])
                    b = time.perf_counter_ns()
                    pub.publish(raw)
                    call[k - 1] = (time.perf_counter_ns() - b) / 1e3
                a["cpu_ns"] += time.thread_time_ns() - c0
                time.sleep(0.05)                  # the last messages reach the subscriber
                a["sub_s"] += _cpu_s(sub.pid) - s0
                a["calls"].append(call)
                a["ticks"] += n
        steal = steal_percent(j0, cpu_jiffies())
        node.destroy_node()
    finally:
        rclpy.try_shutdown()
        for sub in subs.values():
            sub.kill()
            sub.wait()
    out = {}
    for (writer, reader), a in acc.items():
        out[f"{writer}_writer_{reader}_reader"] = {
            "loop_us_per_tick": round(a["cpu_ns"] / a["ticks"] / 1e3, 1),
            "publish_call_us": pct(np.concatenate(a["calls"])),
            "subscriber_process_us_per_message": round(1e6 * a["sub_s"] / a["ticks"], 1)}
    out["vm_steal_percent"] = steal
    out["note"] = ("a thread sleeping to 1 ms deadlines and publishing a serialized 2-joint JointState, "
                   "thread CPU per tick (sleep and wake-up included) and the publish call's wall time; the "
                   f"subscriber in its own process (EventsExecutor, an empty raw callback); {rounds} alternated "
                   "windows per case")
    return out


# ----------------------------------------------------------------------------- work
def bench_work(n: int, cycles: int, link: str, publisher=None) -> dict:
    channel = f"bench-{n}-{link}-{os.getpid()}"
    if link == "inline":
        sim = SimLink(channel)
        dev_bus, bus = Transport(sim.daq_bus), Transport(sim.bridge_bus)
    else:
        dev_bus, bus = open_bus("virtual", channel), open_bus("virtual", channel)
    if n == 2:
        desc = load_description("fivebar")
        dev = device_from_description(desc, dev_bus, watchdog_timeout=30.0)
        chain, home, names = desc.chain, desc.model.home(), desc.model.joint_names
        vf = desc.velocity_filter_hz
    else:
        dev, chain, home = six_axis_device(dev_bus, watchdog_timeout=30.0)
        names = tuple(f"q{i + 1}" for i in range(n))
        vf = 40.0
    if link == "inline":
        dev.serve_inline(sim)
    else:
        dev.start()
    cfg = BridgeConfig(chain=chain, home=home, joint_names=names, velocity_filter_hz=vf, auto_enable=True,
                       feedback_timeout=0.05 if link == "virtual" else None, command_timeout=1.0)
    on_sample = None
    if publisher is not None:
        from ros_plumbing.cdr import JointStateWriter
        writer = JointStateWriter(names)

        def on_sample(s):
            publisher.publish(writer.fill(s.stamp_ns, s.position_list, s.velocity_list, s.effort_list))
    core = BridgeCore(cfg, bus, on_sample=on_sample, stamp0_ns=0)
    core.start(run_loop=False)
    effort = 0.05 * chain.effort_limit
    reduce_timer_slack()
    cpu, work = [], []
    t0 = time.monotonic_ns()
    p0 = time.process_time_ns()
    for k in range(cycles):
        _sleep_to(t0 + k * 1_000_000)
        c0 = time.thread_time_ns()
        w0 = time.monotonic_ns()
        sample, waited = core.cycle(k, w0)
        if sample is not None:
            core.submit(sample.stamp_ns, effort * np.sin(k * 1e-3 * 2 * np.pi))
        cpu.append((time.thread_time_ns() - c0) / 1e3)
        work.append((time.monotonic_ns() - w0 - waited) / 1e3)
    process = (time.process_time_ns() - p0) / cycles / 1e3
    snap = core.snapshot()
    core.shutdown()
    dev.stop()
    skip = min(200, cycles // 10)
    return {"cpu": pct(cpu[skip:]), "work": pct(work[skip:]), "process_cpu_us_per_sample": round(process, 1),
            "cycles": cycles - skip, "frames_per_sample": len(P.AxisLayout(n, False).per_sample_frames()),
            "feedback_missing": snap["counters"]["feedback_missing"], "state": snap["state"],
            "commands_applied": snap["counters"]["commands_applied"]}


def bench_guard(robot: str, cycles: int) -> dict:
    """MechanismGuard.check per sample along a smooth motion of every joint (its
    prediction and one model evaluation at the predicted stop each call)."""
    desc = load_description(robot)
    model = desc.model
    guard = MechanismGuard(model, desc.protection, desc.chain, desc.joint_limits, 1e-3)
    home = model.home()
    amp = 0.1 * (desc.joint_limits[1] - desc.joint_limits[0]) / 2 / 10     # well inside every limit

    def sample(k):
        w = 2 * np.pi * 0.5
        return (home + amp * np.sin(w * k * 1e-3)).tolist(), (amp * w * np.cos(w * k * 1e-3)).tolist()

    out = {}
    reduce_timer_slack()
    j0 = cpu_jiffies()
    for mode in ("tight", "after_1ms_sleep"):
        cpu = []
        t0 = time.monotonic_ns()
        for k in range(cycles):
            q, v = sample(k)
            if mode != "tight":
                _sleep_to(t0 + k * 1_000_000)
            c0 = time.thread_time_ns()
            why = guard.check(k, q, v)
            cpu.append((time.thread_time_ns() - c0) / 1e3)
            if why:
                raise RuntimeError(f"bench_guard: the motion tripped the protection: {why}")
        out[f"{mode}_us_per_call"] = pct(cpu[min(200, cycles // 10):])
    out["vm_steal_percent"] = steal_percent(j0, cpu_jiffies())
    out["cycles"] = cycles
    return out


def bench_codecs(repeat: int = 20000) -> dict:
    """One 6-axis classic cycle's encoding work: the command set (2 frames) and the
    feedback (3 frames), with the precompiled codecs and with cantools."""
    layout = P.AxisLayout(6, False)
    codes = [100, -200, 300, -400, 500, -600]
    fb_frames = layout.feedback_frames([1, 2, 3, 4, 5, 6], 1, [0] * 6, 0, 7)
    cmd_vals = [dict(zip(f.codec.signals, [0] * len(f.codec.signals))) for f in layout.commands]

    def fast():
        layout.command_frames(codes, 7)
        for g, m in enumerate(fb_frames):
            layout.decode_feedback(g, m.data)

    def slow():
        for f, vals in zip(layout.commands, cmd_vals):
            f.codec.message.encode(vals, strict=True)
        for f, m in zip(layout.feedback, fb_frames):
            f.codec.message.decode(m.data)

    out = {}
    for name, fn in (("precompiled", fast), ("cantools", slow)):
        fn()
        t = time.perf_counter()
        for _ in range(repeat // (1 if name == "precompiled" else 10)):
            fn()
        out[name] = round((time.perf_counter() - t) / (repeat // (1 if name == "precompiled" else 10)) * 1e6, 2)
    return {"six_axis_cycle_us": out, "note": "2 command frames built (with can.Message) + 3 feedback frames decoded"}


def bench_lockstep(n: int, samples: int, link: str = "inline") -> dict:
    """Lockstep throughput of core + emulated DAQ (no ROS): the sample callback
    answers at once with a command, so this is the CAN chain's own speed."""
    channel = f"bench-ls-{n}-{link}-{os.getpid()}"
    if link == "inline":
        sim = SimLink(channel)
        dev_bus, bus = Transport(sim.daq_bus), Transport(sim.bridge_bus)
    else:
        dev_bus, bus = open_bus("virtual", channel), open_bus("virtual", channel)
    if n == 2:
        desc = load_description("fivebar")
        dev = device_from_description(desc, dev_bus)
        chain, home, names = desc.chain, desc.model.home(), desc.model.joint_names
    else:
        dev, chain, home = six_axis_device(dev_bus)
        names = tuple(f"q{i + 1}" for i in range(n))
    if link == "inline":
        dev.serve_inline(sim)
    else:
        dev.start()
    done = threading.Event()
    count = [0]
    holder = {}

    def on_sample(s):
        count[0] += 1
        if count[0] >= samples:
            done.set()
        else:
            holder["core"].submit(s.stamp_ns, 0.01 * chain.effort_limit)

    cfg = BridgeConfig(chain=chain, home=home, joint_names=names, lockstep=True, auto_enable=True)
    core = holder["core"] = BridgeCore(cfg, bus, on_sample=on_sample)
    t0 = time.perf_counter()
    core.start()
    done.wait(120)
    elapsed = time.perf_counter() - t0
    core.shutdown()
    dev.stop()
    return {"samples": count[0], "samples_per_s": round(count[0] / elapsed, 1),
            "real_time_factor": round(count[0] * 1e-3 / elapsed, 2)}


def bench_realtime(seconds: float, priority: int) -> dict:
    import rclpy
    from rclpy.parameter import Parameter

    from ros_plumbing.node_main import make_executor
    from hw_bridge.bridge_node import BridgeNode

    rclpy.init()
    node = BridgeNode(namespace=f"/bench{priority}",
                      parameter_overrides=[Parameter("backend", value="sim"),
                                           Parameter("realtime_priority", value=priority)])
    ex = make_executor()
    ex.add_node(node)
    stop = rclpy.task.Future()

    def spin():
        while not stop.done():
            ex.spin_until_future_complete(stop, timeout_sec=0.05)

    th = threading.Thread(target=spin, daemon=True)
    th.start()
    try:
        time.sleep(1.0)
        c0 = node.core.snapshot()["counters"]
        core = node.core
        for stats in (core.period_stats, core.late_stats, core.cpu_stats, core.work_stats):
            stats.count = 0                          # statistics of the measured window only
        time.sleep(seconds)
        snap = core.snapshot()
    finally:
        stop.set_result(True)
        th.join(5)
        node.on_shutdown()
        node.destroy_node()
        rclpy.try_shutdown()
    c1 = snap["counters"]

    def us(s):
        return {"median": round(s["p50"], 1), "p99": round(s["p99"], 1), "max": round(s["max"], 1)}

    return {"scheduling": snap["scheduling"], "seconds": seconds,
            "published_hz": round((c1["samples"] - c0["samples"]) / seconds, 1),
            "period_us": us(snap["loop_period_us"]), "lateness_us": us(snap["tick_lateness_us"]),
            "loop_cpu_us": us(snap["loop_cpu_us"]), "loop_work_us": us(snap["loop_work_us"]),
            "missed_deadlines": c1["missed_deadlines"] - c0["missed_deadlines"],
            "skipped_samples": c1["skipped_samples"] - c0["skipped_samples"],
            "feedback_late": c1["feedback_late"] - c0["feedback_late"],
            "feedback_missing": c1["feedback_missing"] - c0["feedback_missing"]}


SECTIONS = ("node", "floor", "qos", "work", "codecs", "lockstep", "realtime", "bus_load", "guard")


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--only", default=",".join(SECTIONS), help="comma-separated sections: " + ", ".join(SECTIONS))
    ap.add_argument("--robots", default="fivebar,hexapod", help="robots of the node section")
    ap.add_argument("--seconds", type=float, default=5.0, help="measurement window of node, floor, realtime")
    ap.add_argument("--cycles", type=int, default=3000, help="samples per bridge-work measurement")
    ap.add_argument("--root", type=Path, default=ROOT, help="checkout whose bridge node the node section runs")
    ap.add_argument("--bridge-param", action="append", default=[], metavar="NAME:=VALUE",
                    help="extra bridge node parameter of the node section (repeatable)")
    args = ap.parse_args(argv)
    only = set(args.only.split(","))
    unknown = only - set(SECTIONS)
    if unknown:
        ap.error(f"--only: unknown sections {sorted(unknown)}")
    out = {"machine": {"cpus": os.cpu_count(), "python": platform.python_version(),
                       "load_average_start": [round(x, 2) for x in os.getloadavg()]}}
    try:
        import rclpy
        from rclpy.node import Node
        from sensor_msgs.msg import JointState

        from ros_plumbing.node_main import stream_qos
        have_ros = True
    except ImportError:
        have_ros = False
    if "node" in only:
        if have_ros:
            out["node"] = {r: bench_node(r, args.seconds, args.root.resolve(), args.bridge_param)
                           for r in args.robots.split(",")}
            out["node"]["root"] = str(args.root.resolve())
        else:
            out["node"] = "skipped: rclpy not importable"
    if "floor" in only:
        out["floor"] = bench_floor(args.seconds) if have_ros else "skipped: rclpy not importable"
    if "qos" in only:
        out["qos"] = bench_qos(args.seconds) if have_ros else "skipped: rclpy not importable"
    if "work" in only:
        work = {}
        pub = None
        if have_ros:
            rclpy.init()
            node = Node("bench_publisher")
            pub = node.create_publisher(JointState, "bench_joint_states", stream_qos(False))
        for link in ("inline", "virtual"):
            for n in (2, 6):
                work[f"{link}_{n}_axes"] = bench_work(n, args.cycles, link, pub)
        if have_ros:
            node.destroy_node()
            rclpy.try_shutdown()
        work["includes_joint_state_publish"] = have_ros
        out["bridge_work_us"] = work
    if "codecs" in only:
        out["codecs"] = bench_codecs()
    if "lockstep" in only:
        out["lockstep_core"] = {f"{link}_{n}_axes": bench_lockstep(n, 3000, link)
                                for link in ("inline", "virtual") for n in (2, 6)}
    if "realtime" in only:
        if have_ros:
            out["realtime_loop"] = {"sched_fifo_50": bench_realtime(args.seconds, 50),
                                    "normal": bench_realtime(args.seconds, 0)}
        else:
            out["realtime_loop"] = "skipped: rclpy not importable"
    if "bus_load" in only:
        out["bus_load"] = P.bus_load_table()
    if "guard" in only:
        out["guard"] = {r: bench_guard(r, args.cycles) for r in ("fivebar", "hexapod")}
    out["machine"]["load_average_end"] = [round(x, 2) for x in os.getloadavg()]
    print(json.dumps(out, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
