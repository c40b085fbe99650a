#!/usr/bin/env python3
"""The stack on two "hosts" (network namespaces joined by a veth pair), as JSON.

The robot's namespace runs the emulated DAQ and the bridge (hardware backend over
python-can's ``udp_multicast`` on its loopback); the desktop's runs forward kinematics,
trajectory and controller (``stack_bringup.bringup --backend remote --enable``, computed
torque, realtime); DDS crosses the link over UDP with SUBNET discovery
(``test/netns_hardware_run.py two_hosts``).  Per run: whether the loop closed, the
bringup's verdict, RMS, the applied share, the per-hop budget (p50 / p99 µs after each
sample's deadline, one CLOCK_MONOTONIC: both namespaces share the kernel), the bridge's
timeouts / resumes / faults, the link cuts; beside them the hypervisor's steal.  Runs
alternate with the same stack on one host (``--compare``) when asked.  Needs root (network
namespaces); nothing leaves the namespaces.

    sudo python benchmarks/bench_two_hosts.py [--runs 3] [--duration 10] [--cuts 0.1,1] [--compare]
"""
from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile

from ros_plumbing.rt import cpu_jiffies, steal_percent

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, HERE)
from bench_stack import latency_budget  # noqa: E402

RUN = os.path.join(HERE, "..", "test", "netns_hardware_run.py")
UNSHARE = ["unshare", "--net", "--pid", "--mount", "--fork", "--kill-child", "--mount-proc"]


def one(kind: str, duration: float, cuts: str, out: str) -> dict:
    args = ["two_hosts", "--duration", str(duration), "--out", out] + (["--cuts", cuts] if cuts else []) \
        if kind == "two_hosts" else ["stack", "--duration", str(duration), "--out", out]
    env = dict(os.environ, ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST")
    j0 = cpu_jiffies()
    r = subprocess.run(UNSHARE + [sys.executable, RUN, *args], env=env, capture_output=True, text=True,
                       timeout=600)
    steal = steal_percent(j0, cpu_jiffies())
    lines = [x for x in r.stdout.splitlines() if x.startswith("RESULT ")]
    if r.returncode != 0 or not lines:
        return {"kind": kind, "error": f"exit {r.returncode}: {r.stderr[-800:]}", "vm_steal_percent": steal}
    res = json.loads(lines[-1][len("RESULT "):])[kind]
    m = res.get("metrics") if isinstance(res.get("metrics"), dict) else {}
    doc = {"kind": kind, "vm_steal_percent": steal, "loop_closed": res.get("loop_closed", m != {}),
           "ok": m.get("ok"), "error": m.get("error"), "rms_error_mm": m.get("rms_error_mm"),
           "applied_percent": m.get("applied_percent"), "cuts": res.get("cuts"),
           "bridge": res.get("bridge_counters") or m.get("bridge")}
    try:
        with open(os.path.join(out, "metrics.json")) as fh:
            doc["latency_budget"] = latency_budget(json.load(fh)["ros"]["diagnostics"])
    except (OSError, ValueError, KeyError) as exc:
        doc["latency_budget"] = f"no metrics.json: {exc}"
    return doc


def main(argv=None) -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--runs", type=int, default=3)
    ap.add_argument("--duration", type=float, default=10.0, help="seconds of experiment per run")
    ap.add_argument("--cuts", default="", help="link cuts in each two-host run, seconds, e.g. 0.1,1")
    ap.add_argument("--compare", action="store_true", help="alternate with the stack on one host")
    args = ap.parse_args(argv)
    if os.geteuid() != 0:
        print("error: network namespaces need root", file=sys.stderr)
        return 2
    runs = []
    with tempfile.TemporaryDirectory() as tmp:
        for i in range(args.runs):
            for kind in (("two_hosts", "stack") if args.compare else ("two_hosts",)):
                runs.append(one(kind, args.duration, args.cuts, os.path.join(tmp, f"{kind}-{i}")))
                print(json.dumps(runs[-1]), file=sys.stderr, flush=True)
    print(json.dumps({"benchmark": "two_hosts", "duration_s": args.duration, "cuts": args.cuts, "runs": runs},
                     indent=1))
    return 0


if __name__ == "__main__":
    sys.exit(main())
