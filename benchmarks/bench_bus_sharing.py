"""The bridge node alone on python-can's ``udp_multicast`` bus, which hands every
sender its own frames back: what it sends, what CPU it takes, how it stops.

    python benchmarks/bench_bus_sharing.py [--seconds 10] [--root CHECKOUT]

Re-runs itself as the first process of new network, PID and mount namespaces
(``unshare``; root), so the bus and DDS stay on a loopback of their own and nothing
outlives it.  Inside: a sniffer on the bus, then ``python -m hw_bridge.bridge_node
... backend:=hardware can.interface:=udp_multicast`` from ``--root`` (default: this
checkout; another checkout measures its bridge: before/after).  Over ``--seconds``
after the bridge's first frame: frames seen by the sniffer (per id: ESTOP, SYNC),
the bridge process's CPU; then SIGINT (SIGTERM 3 s later, SIGKILL 3 s after that)
and what ended it.  Prints JSON, with the hypervisor's steal over the run (the
figures say little about the software above a few percent).
"""
from __future__ import annotations

import argparse
import collections
import json
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
GROUP = "239.74.163.5"
UNSHARE = ["unshare", "--net", "--pid", "--mount", "--fork", "--kill-child", "--mount-proc"]


def inside(root: Path, seconds: float) -> dict:
    import can

    for cmd in (["ip", "link", "set", "lo", "up"], ["ip", "route", "add", "224.0.0.0/4", "dev", "lo"],
                ["mount", "-t", "tmpfs", "tmpfs", "/dev/shm"]):
        subprocess.run(cmd, check=True)
    env = dict(os.environ, PYTHONPATH=os.pathsep.join(
        str(root / "src" / p) for p in ("robot_models", "ros_plumbing", "pose_control", "hw_bridge")))
    bus = can.Bus(interface="udp_multicast", channel=GROUP, fd=False)
    counts: collections.Counter = collections.Counter()
    first: list[float] = []
    stop = threading.Event()

    def sniff():
        while not stop.is_set():
            m = bus.recv(0.05)
            if m is not None:
                counts[m.arbitration_id] += 1
                if not first:
                    first.append(time.monotonic())

    threading.Thread(target=sniff, daemon=True).start()
    proc = subprocess.Popen([sys.executable, "-m", "hw_bridge.bridge_node", "--ros-args", "-r", "__ns:=/bench",
                             "-p", "backend:=hardware", "-p", "can.interface:=udp_multicast",
                             "-p", f"can.channel:={GROUP}"], env=env,
                            stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)

    def cpu() -> float:
        with open(f"/proc/{proc.pid}/stat") as fh:
            f = fh.read().rsplit(")", 1)[1].split()
        return (int(f[11]) + int(f[12])) / os.sysconf("SC_CLK_TCK")

    t_wait = time.monotonic()
    while not first and proc.poll() is None and time.monotonic() - t_wait < 120:
        time.sleep(0.01)
    out = {"root": str(root), "seconds": seconds}
    if first:
        t0, c0 = time.monotonic(), cpu()
        time.sleep(seconds)
        t1, c1 = time.monotonic(), cpu()
        seen = dict(counts)
        out.update(cpu_percent=round(100 * (c1 - c0) / (t1 - t0), 1), frames_seen=sum(seen.values()),
                   frames_per_s=round(sum(seen.values()) / (t1 - t0)), estop_frames=seen.get(0x010, 0),
                   sync_frames=seen.get(0x080, 0))
    for sig in (signal.SIGINT, signal.SIGTERM, signal.SIGKILL):
        ts = time.monotonic()
        proc.send_signal(sig)
        try:
            rc = proc.wait(3.0)
        except subprocess.TimeoutExpired:
            out[sig.name] = "still running after 3 s"
            continue
        out[sig.name] = f"exit {rc} after {time.monotonic() - ts:.2f} s"
        break
    stop.set()
    return out


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--seconds", type=float, default=10.0)
    ap.add_argument("--root", type=Path, default=ROOT, help="checkout whose bridge node runs")
    ap.add_argument("--inside", action="store_true", help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.inside:
        print(json.dumps(inside(args.root.resolve(), args.seconds)), flush=True)
        return 0
    sys.path.insert(0, str(ROOT / "src" / "ros_plumbing"))
    from ros_plumbing.rt import cpu_jiffies, steal_percent

    j0 = cpu_jiffies()
    r = subprocess.run(UNSHARE + [sys.executable, __file__, "--inside", "--seconds", str(args.seconds),
                                  "--root", str(args.root)], capture_output=True, text=True, timeout=600)
    doc = {"bridge_alone_udp_multicast": json.loads(r.stdout) if r.returncode == 0 and r.stdout.strip() else
           {"skipped": f"cannot run in a namespace here (exit {r.returncode}): {r.stderr.strip()[-500:]}"},
           "vm_steal_percent": steal_percent(j0, cpu_jiffies())}
    print(json.dumps(doc, indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
