#!/usr/bin/env python3
"""Start-up time of each node from a fresh ``colcon build`` (cold numba cache), as JSON.

Builds the workspace into a temporary directory (``--install DIR`` reuses one), then for
each node starts its ``ros2 run`` executable from that install, alone in its own ROS
domain, and measures the time from the process start until it is ready: the bridge's
first ``joint_states`` sample, the other nodes' first ``/diagnostics`` message (each
publishes one at most 0.5 s after it starts spinning):

* ``cold_s``: the install's numba cache as the build left it (``--wipe-cache`` empties
  it before each node first: what a node pays when it is the first to start after a
  build that compiled nothing);
* ``warm_s``: the same node started again right after (the cache its first start left).

``NUMBA_CACHE_DIR`` is removed from the nodes' environment, so the cache is the one in
the install tree, as on a user's machine.  The machine is shared: the figures move with
its load (``load_average`` and ``vm_steal_percent`` are printed beside them).

    python benchmarks/bench_startup.py [--robot fivebar] [--nodes bridge,controller]
                                       [--wipe-cache] [--install DIR] [--keep DIR]
"""
from __future__ import annotations

import argparse
import glob
import json
import os
import shutil
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ["robot_models", "ros_plumbing", "pose_control", "hw_bridge", "stack_bringup", "fivebar_control",
            "hexapod_control"]
NODES = ["bridge", "forward_kinematics", "trajectory", "controller"]


def colcon_build(base: Path, warm: str | None = None) -> tuple[Path, float, str]:
    """``colcon build`` of the workspace into ``base`` (build, install, log): (install
    tree, seconds, why it failed or ""). ``warm``: STACK_BRINGUP_WARM for the build
    (None: the default, every robot; "0": no kernel warm-up)."""
    colcon = shutil.which("colcon") or str(Path(sys.executable).parent / "colcon")
    if not os.path.exists(colcon):
        return base / "install", 0.0, "colcon is not installed (requirements.txt installs colcon-common-extensions)"
    env = dict(os.environ)
    env["PATH"] = f"{Path(sys.executable).parent}:{env['PATH']}"
    env.pop("NUMBA_CACHE_DIR", None)
    if warm is not None:
        env["STACK_BRINGUP_WARM"] = warm
    t0 = time.monotonic()
    proc = subprocess.run([colcon, "--log-base", str(base / "log"), "build", "--base-paths", str(ROOT / "src"),
                           "--build-base", str(base / "build"), "--install-base", str(base / "install")],
                          cwd=base, capture_output=True, text=True, env=env, timeout=1200)
    why = "" if proc.returncode == 0 else f"colcon build failed:\n{proc.stdout[-3000:]}{proc.stderr[-3000:]}"
    return base / "install", time.monotonic() - t0, why


def install_env(install: Path, domain: int) -> dict:
    env = dict(os.environ)
    env.pop("PYTHONPATH", None)
    env.pop("NUMBA_CACHE_DIR", None)
    env["PYTHONPATH"] = ":".join(glob.glob(str(install / "*" / "lib" / "python3*" / "site-packages")))
    env["AMENT_PREFIX_PATH"] = ":".join(str(install / p) for p in PACKAGES)
    env["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    env["ROS_DOMAIN_ID"] = str(domain)
    env["PYTHONUNBUFFERED"] = "1"
    return env


def numba_cache_files(install: Path) -> list[Path]:
    return [p for ext in ("nbi", "nbc") for p in install.rglob(f"*.{ext}")]


class DiagnosticsWatch:
    """The arrival times of the first /diagnostics message and the first joint_states in one domain."""

    def __init__(self, domain: int, robot: str):
        import rclpy
        import rclpy.executors
        from diagnostic_msgs.msg import DiagnosticArray
        from rclpy.node import Node
        from rclpy.qos import QoSProfile, ReliabilityPolicy
        from sensor_msgs.msg import JointState

        self.ctx = rclpy.Context()
        rclpy.init(context=self.ctx, domain_id=domain)
        self.node = Node("startup_watch", context=self.ctx)
        self.first = None
        self.first_sample = None
        self.node.create_subscription(DiagnosticArray, "/diagnostics", self._on, 10)
        self.node.create_subscription(JointState, f"/{robot}/joint_states", self._on_sample,
                                      QoSProfile(depth=1, reliability=ReliabilityPolicy.BEST_EFFORT), raw=True)
        self.ex = rclpy.executors.SingleThreadedExecutor(context=self.ctx)
        self.ex.add_node(self.node)
        self._stop = False
        self.th = threading.Thread(target=self._spin, daemon=True)
        self.th.start()

    def _on(self, msg):
        if self.first is None:
            self.first = time.monotonic()

    def _on_sample(self, raw):
        if self.first_sample is None:
            self.first_sample = time.monotonic()

    def _spin(self):
        while not self._stop:
            self.ex.spin_once(timeout_sec=0.05)

    def close(self):
        self._stop = True
        self.th.join(2.0)
        self.node.destroy_node()
        self.ctx.try_shutdown()


def start_once(install: Path, robot: str, exe: str, domain: int, timeout: float) -> dict:
    path = install / f"{robot}_control" / "lib" / f"{robot}_control" / exe
    watch = DiagnosticsWatch(domain, robot)
    t0 = time.monotonic()
    proc = subprocess.Popen([str(path), "--ros-args", "-r", f"__ns:=/{robot}"], env=install_env(install, domain),
                            stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    try:
        # the bridge is ready when it publishes samples, the other nodes when they spin
        first = (lambda: watch.first_sample) if exe == "bridge" else (lambda: watch.first)
        while first() is None and proc.poll() is None and time.monotonic() - t0 < timeout:
            time.sleep(0.02)
        ready = None if first() is None else round(first() - t0, 2)
    finally:
        watch.close()
        proc.send_signal(2)
        try:
            out, _ = proc.communicate(timeout=20)
        except subprocess.TimeoutExpired:
            proc.kill()
            out, _ = proc.communicate()
    res = {"ready_s": ready, "exit_code": proc.returncode}
    if ready is None:
        res["output"] = out[-1500:]
    return res


def main(argv=None) -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--robot", default="fivebar")
    ap.add_argument("--nodes", default=",".join(NODES))
    ap.add_argument("--install", default=None, help="an existing install tree (default: build one)")
    ap.add_argument("--keep", default=None, help="build into this directory and keep it")
    ap.add_argument("--wipe-cache", action="store_true", help="empty the install's numba cache before each node")
    ap.add_argument("--timeout", type=float, default=120.0)
    args = ap.parse_args(argv)
    sys.path[:0] = [str(ROOT / "src" / p) for p in PACKAGES if str(ROOT / "src" / p) not in sys.path]
    from ros_plumbing.rt import cpu_jiffies, steal_percent

    out = {"robot": args.robot, "cpus": os.cpu_count(), "load_average": list(os.getloadavg())}
    tmp = None
    if args.install:
        install = Path(args.install)
    else:
        base = Path(args.keep) if args.keep else Path(tmp := tempfile.mkdtemp(prefix="bench_startup_"))
        base.mkdir(parents=True, exist_ok=True)
        install, build_s, why = colcon_build(base)
        if why:
            raise SystemExit(why)
        out["build_s"] = round(build_s, 1)
    out["numba_cache_files_after_build"] = len(numba_cache_files(install))
    j0 = cpu_jiffies()
    nodes = {}
    domain = 160 + os.getpid() % 40
    for exe in args.nodes.split(","):
        if args.wipe_cache:
            for p in numba_cache_files(install):
                p.unlink()
        cold = start_once(install, args.robot, exe, domain, args.timeout)
        warm = start_once(install, args.robot, exe, domain, args.timeout)
        nodes[exe] = {"cold_s": cold["ready_s"], "warm_s": warm["ready_s"],
                      **({"cold_output": cold["output"]} if "output" in cold else {})}
    out["nodes"] = nodes
    out["vm_steal_percent"] = steal_percent(j0, cpu_jiffies())
    out["load_average_after"] = list(os.getloadavg())
    if tmp:
        shutil.rmtree(tmp, ignore_errors=True)
    print(json.dumps(out, indent=2))
    return 0 if all(v["cold_s"] is not None for v in nodes.values()) else 1


if __name__ == "__main__":
    sys.exit(main())
