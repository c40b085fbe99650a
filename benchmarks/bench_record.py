#!/usr/bin/env python3
"""Cost of recording the stack's topics to MCAP (``stack_bringup.record``), as JSON.

    python benchmarks/bench_record.py [--topics 0,1,5] [--seconds 10] [--compression zstd]

A publisher process sends ``k`` of the stack's 1 kHz streams, in their five-bar layouts
(joint_states, pose, desired, effort_command, controller_state, in that order, as the
bridge and the nodes serialize them, with their QoS in realtime), paced to 1 ms deadlines; the
recorder runs as its own process (``python -m stack_bringup.record``, exactly the
``ros2 run stack_bringup record`` executable) and records them.  For each ``k``, over
``--seconds`` after a warm-up:

* ``recorder_cpu_percent`` - the recorder process's CPU (% of one core); with ``k = 0`` it
  subscribes to topics nobody publishes: the idle cost;
* ``cpu_percent_per_1khz_topic`` - (CPU at k - CPU at 0) / k;
* ``us_per_message`` - the recorder's CPU per message received;
* ``received_percent`` - messages in the file / messages sent in the window;
* ``mb_per_minute`` - the file's growth per minute of recording (the closed file's size
  over the recorded time span, summary included);
* ``vm_steal_percent`` - what the hypervisor took from this VM meanwhile
  (``ros_plumbing.rt.steal_percent``): figures taken at high steal say little.

ROS traffic stays on this machine (ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST, its own domain).
"""
from __future__ import annotations

import argparse
import json
import os
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PKGS = ("robot_models", "ros_plumbing", "pose_control", "hw_bridge", "stack_bringup")
for _p in PKGS:
    if str(ROOT / "src" / _p) not in sys.path:
        sys.path.insert(0, str(ROOT / "src" / _p))
os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
os.environ.setdefault("ROS_DOMAIN_ID", str(150 + os.getpid() % 50))

from ros_plumbing.rt import cpu_jiffies, steal_percent  # noqa: E402

STREAMS = ("joint_states", "pose", "desired", "effort_command", "controller_state")

_PUBLISHER = r"""
import sys, time
import numpy as np
import rclpy
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray
from robot_models.description import load_description
from ros_plumbing.cdr import JointStateWriter
from ros_plumbing.messages import controller_state_codec, desired_codec, effort_codec, pose_codec
from ros_plumbing.node_main import served_qos, stream_qos

ns, k, seconds = sys.argv[1], int(sys.argv[2]), float(sys.argv[3])
m = load_description("fivebar").model
rclpy.init()
node = rclpy.create_node("bench_record_source", namespace=ns)
js = JointStateWriter(m.joint_names)
codecs = {"pose": pose_codec(m), "desired": desired_codec(m.pose_names, m.pose_units),
          "effort_command": effort_codec(m.joint_names, m.effort_units),
          "controller_state": controller_state_codec(m, [])}
pubs = []
for name in sys.argv[4:4 + k]:
    if name == "joint_states":
        pub = node.create_publisher(JointState, name, served_qos())
        pubs.append((pub, lambda s: js.fill(s, [0.1, 1.5], [0.01, -0.02], [0.03, 0.04])))
    else:
        c = codecs[name]
        # the nodes' QoS in realtime: controller_state is the controller's reliable monitoring stream
        qos = stream_qos(True, 200) if name == "controller_state" else stream_qos(False)
        pub = node.create_publisher(Float64MultiArray, name, qos)
        payload = np.linspace(-1.0, 1.0, c.size)
        pubs.append((pub, lambda s, c=c, p=payload: c.serialized(s, p)))
t_wait = time.monotonic()
while any(pub.get_subscription_count() < 1 for pub, _ in pubs) and time.monotonic() - t_wait < 60:
    time.sleep(0.05)                   # the recorder matched: every message sent can arrive
time.sleep(0.5)
print("ready", flush=True)
t0 = time.monotonic_ns()
n = int(seconds * 1000)
for i in range(n):
    deadline = t0 + i * 1_000_000
    rem = deadline - time.monotonic_ns()
    if rem > 0:
        time.sleep(rem / 1e9)
    stamp = 1_000_000_000 + i * 1_000_000
    for pub, make in pubs:
        pub.publish(make(stamp))
print("sent", n, flush=True)
node.destroy_node()
rclpy.try_shutdown()
"""


def _cpu_s(pid: int) -> float:
    with open(f"/proc/{pid}/stat", encoding="ascii") as fh:
        f = fh.read().rsplit(")", 1)[1].split()
    return (int(f[11]) + int(f[12])) / os.sysconf("SC_CLK_TCK")


def _env() -> dict:
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join([str(ROOT / "src" / p) for p in PKGS] + [env.get("PYTHONPATH", "")])
    return env


def measure(k: int, seconds: float, warmup: float, compression: str, workdir: str) -> dict:
    from mcap.reader import make_reader

    ns = f"/bench_record_{os.getpid()}_{k}"
    out = os.path.join(workdir, f"k{k}.mcap")
    topics = list(STREAMS[:k]) if k else ["pose"]           # k = 0: a stream nobody publishes here
    rec = subprocess.Popen([sys.executable, "-m", "stack_bringup.record", "--ros-args", "-r", f"__ns:={ns}",
                            "-p", f"topics:={json.dumps(topics)}", "-p", f"output:={out}",
                            "-p", f"compression:={compression}", "-p", "mode:=realtime"],
                           env=_env(), stdout=subprocess.DEVNULL, stderr=subprocess.PIPE, text=True)
    src = None
    try:
        time.sleep(3.0)                      # the recorder's imports and subscriptions
        total = warmup + seconds + 1.0
        if k:
            src = subprocess.Popen([sys.executable, "-c", _PUBLISHER, ns, str(k), str(total), *STREAMS[:k]],
                                   env=_env(), stdout=subprocess.PIPE, text=True)
            src.stdout.readline()            # "ready"
        time.sleep(warmup)
        j0, c0, w0 = cpu_jiffies(), _cpu_s(rec.pid), time.monotonic()
        time.sleep(seconds)
        j1, c1, w1 = cpu_jiffies(), _cpu_s(rec.pid), time.monotonic()
        if src is not None:
            src.wait(total + 60)
    finally:
        if src is not None and src.poll() is None:
            src.kill()
        rec.send_signal(signal.SIGINT)
        try:
            code = rec.wait(60)
        except subprocess.TimeoutExpired:
            rec.kill()
            code = -9
    with open(out, "rb") as fh:
        stats = make_reader(fh).get_summary().statistics
    cpu = 100.0 * (c1 - c0) / (w1 - w0)
    span = (stats.message_end_time - stats.message_start_time) * 1e-9
    sent = k * int(total * 1000)
    doc = {"topics": k, "exit_code": code, "recorder_cpu_percent": round(cpu, 1),
           "messages_in_file": stats.message_count,
           "received_percent": round(100.0 * stats.message_count / sent, 2) if sent else None,
           "vm_steal_percent": steal_percent(j0, j1)}
    if k:
        doc["us_per_message"] = round(1e6 * (c1 - c0) / (k * 1000 * (w1 - w0)), 1)
        doc["mb_per_minute"] = round(os.path.getsize(out) / 1e6 / max(span, 1e-9) * 60.0, 2)
    if code != 0:
        doc["stderr"] = rec.stderr.read()[-2000:]
    return doc


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--topics", default="0,1,5", help="numbers of 1 kHz streams to record, comma-separated")
    ap.add_argument("--seconds", type=float, default=10.0, help="measurement window per case")
    ap.add_argument("--warmup", type=float, default=2.0)
    ap.add_argument("--compression", default="zstd", choices=("zstd", "lz4", "none"))
    args = ap.parse_args(argv)
    counts = sorted({int(x) for x in args.topics.split(",")})
    if any(not 0 <= k <= len(STREAMS) for k in counts):
        ap.error(f"--topics: each between 0 and {len(STREAMS)}")
    runs = {}
    with tempfile.TemporaryDirectory() as tmp:
        for k in counts:
            runs[k] = measure(k, args.seconds, args.warmup, args.compression, tmp)
    idle = runs.get(0, {}).get("recorder_cpu_percent")
    for k, r in runs.items():
        if k and idle is not None:
            r["cpu_percent_per_1khz_topic"] = round((r["recorder_cpu_percent"] - idle) / k, 1)
    print(json.dumps({"robot": "fivebar", "compression": args.compression, "seconds": args.seconds,
                      "load_average": [round(x, 2) for x in os.getloadavg()],
                      "runs": [runs[k] for k in counts]}, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
