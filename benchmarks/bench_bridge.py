#!/usr/bin/env python3
"""Figures of the CAN bridge (docs/PROTOCOL.md); prints one JSON document.

    python benchmarks/bench_bridge.py [--seconds 5] [--cycles 3000]

* ``bridge_work_us`` - the bridge's own work per sample, for 2 axes (five-bar) and 6
  axes (the 6-axis stand-in): keep-alive check, SYNC, decoding the feedback
  (counts -> position -> filtered velocity), the sample callback (with rclpy: building
  and publishing the JointState) and one effort command checked, quantised and
  sent.  ``cpu`` is the loop thread's CPU time (robust to preemption on a busy
  machine), ``work`` the wall time minus the time spent waiting for the DAQ.  The
  emulated DAQ answers from its own thread on the same virtual bus, as in
  ``backend:=sim``.
* ``realtime_loop`` - the bridge node (``backend:=sim``, realtime, no controller
  attached) for ``--seconds`` after a 1 s warm-up: period and lateness against the
  absolute deadlines, missed deadlines (later than dt/2) and skipped samples (a
  whole period late), with SCHED_FIFO 50 (the default) and with normal scheduling.
* ``codecs`` - one 6-axis cycle's frame encoding/decoding, precompiled vs cantools.
* ``lockstep_core`` - lockstep samples per second through core + emulated DAQ (no ROS).
* ``bus_load`` - the bus load of each frame layout (docs/PROTOCOL.md's table).

The machine's load average is reported with the figures: on a shared machine they
depend on what else runs.  ROS traffic stays on this machine
(ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST, a domain id of its own).
"""
from __future__ import annotations

import argparse
import json
import os
import platform
import sys
import threading
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
for pkg in ("robot_models", "pose_control", "hw_bridge"):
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
from hw_bridge.testing import six_axis_device  # noqa: E402
from hw_bridge.transport import open_bus  # noqa: E402


def pct(values) -> dict:
    v = np.asarray(values, dtype=float)
    return {"median": round(float(np.median(v)), 1), "p99": round(float(np.percentile(v, 99)), 1),
            "max": round(float(v.max()), 1)}


def bench_work(n: int, cycles: int, publisher=None) -> dict:
    channel = f"bench-{n}-{os.getpid()}-{id(publisher)}"
    dev_bus = open_bus("virtual", channel)
    if n == 2:
        desc = load_description("fivebar")
        dev = device_from_description(desc, dev_bus, watchdog_timeout=30.0)
        chain, home, names = desc.chain, desc.model.home(), desc.model.joint_names
        vf = desc.velocity_filter_hz
    else:
        dev, chain, home = six_axis_device(dev_bus, watchdog_timeout=30.0)
        names = tuple(f"q{i + 1}" for i in range(n))
        vf = 40.0
    dev.start()
    cfg = BridgeConfig(chain=chain, home=home, joint_names=names, velocity_filter_hz=vf, auto_enable=True,
                       feedback_timeout=0.05, command_timeout=1.0)
    on_sample = None
    if publisher is not None:
        from pose_control.messages import joint_state

        def on_sample(s):
            publisher.publish(joint_state(s.stamp_ns, names, s.position, s.velocity, s.effort))
    core = BridgeCore(cfg, open_bus("virtual", channel), on_sample=on_sample, stamp0_ns=0)
    core.start(run_loop=False)
    effort = 0.05 * chain.effort_limit
    cpu, work = [], []
    for k in range(cycles):
        c0 = time.thread_time_ns()
        w0 = time.monotonic_ns()
        sample, waited = core.cycle(k, w0)
        if sample is not None:
            core.submit(sample.stamp_ns, effort * np.sin(k * 1e-3 * 2 * np.pi))
        cpu.append((time.thread_time_ns() - c0) / 1e3)
        work.append((time.monotonic_ns() - w0 - waited) / 1e3)
    snap = core.snapshot()
    core.shutdown()
    dev.stop()
    skip = min(200, cycles // 10)
    return {"cpu": pct(cpu[skip:]), "work": pct(work[skip:]), "cycles": cycles - skip,
            "frames_per_sample": len(P.AxisLayout(n, False).per_sample_frames()),
            "feedback_missing": snap["counters"]["feedback_missing"], "state": snap["state"],
            "commands_applied": snap["counters"]["commands_applied"]}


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


def bench_lockstep(n: int, samples: int) -> dict:
    """Lockstep throughput of core + emulated DAQ (no ROS): the sample callback
    answers at once with a command, so this is the CAN chain's own speed."""
    channel = f"bench-ls-{n}-{os.getpid()}"
    if n == 2:
        desc = load_description("fivebar")
        dev = device_from_description(desc, open_bus("virtual", channel))
        chain, home, names = desc.chain, desc.model.home(), desc.model.joint_names
    else:
        dev, chain, home = six_axis_device(open_bus("virtual", channel))
        names = tuple(f"q{i + 1}" for i in range(n))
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
    core = holder["core"] = BridgeCore(cfg, open_bus("virtual", channel), on_sample=on_sample)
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

    from pose_control.node_main import make_executor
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


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--seconds", type=float, default=5.0, help="realtime loop measurement window")
    ap.add_argument("--cycles", type=int, default=3000, help="samples per bridge-work measurement")
    args = ap.parse_args(argv)
    out = {"machine": {"cpus": os.cpu_count(), "python": platform.python_version(),
                       "load_average_start": [round(x, 2) for x in os.getloadavg()]}}
    try:
        import rclpy
        from rclpy.node import Node
        from sensor_msgs.msg import JointState

        from pose_control.node_main import stream_qos
        have_ros = True
    except ImportError:
        have_ros = False
    work = {}
    if have_ros:
        rclpy.init()
        node = Node("bench_publisher")
        pub = node.create_publisher(JointState, "bench_joint_states", stream_qos(False))
    for n in (2, 6):
        work[f"{n}_axes"] = bench_work(n, args.cycles, pub if have_ros else None)
    if have_ros:
        node.destroy_node()
        rclpy.try_shutdown()
    work["includes_joint_state_publish"] = have_ros
    out["bridge_work_us"] = work
    out["codecs"] = bench_codecs()
    out["lockstep_core"] = {f"{n}_axes": bench_lockstep(n, 3000) for n in (2, 6)}
    if have_ros:
        out["realtime_loop"] = {"sched_fifo_50": bench_realtime(args.seconds, 50),
                                "normal": bench_realtime(args.seconds, 0)}
    else:
        out["realtime_loop"] = "skipped: rclpy not importable"
    out["bus_load"] = P.bus_load_table()
    out["machine"]["load_average_end"] = [round(x, 2) for x in os.getloadavg()]
    print(json.dumps(out, indent=2))
    return 0


if __name__ == "__main__":
    sys.exit(main())
