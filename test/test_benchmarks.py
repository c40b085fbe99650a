"""Every benchmark script still runs and prints its JSON (tiny settings; no timing is
asserted: the figures are for people, docs/PERFORMANCE.md)."""
import json
import os
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]

CASES = {
    "models": (["bench_models.py", "--samples", "200", "--sim-seconds", "0.5"], "fivebar"),
    "hexapod": (["bench_hexapod.py", "--samples", "200", "--sim-duration", "0.2"], "hexapod"),
    "bridge": (["bench_bridge.py", "--only", "codecs,work,lockstep,bus_load,guard", "--cycles", "100"], None),
    "stack": (["bench_stack.py", "--realtime", "0", "--lockstep", "0.3", "--floor", "0.2"], "fivebar"),
    "serial2r_grasp": (["serial2r_grasp.py", "--out", "grasp", "--forces", "0"], None),
    "bus_sharing": (["bench_bus_sharing.py", "--seconds", "0.5"], None),
    # a few seconds of the soak run, with one CPU-bound process beside it
    "soak": (["bench_soak.py", "--minutes", "0.1", "--stress", "1", "--rss-period", "1"], "fivebar"),
    "record": (["bench_record.py", "--topics", "0,2", "--seconds", "1", "--warmup", "0.5"], "fivebar"),
    "bridge_qos": (["bench_bridge.py", "--only", "qos", "--seconds", "0.5"], None),
}
#: benchmarks whose exit code says something about the run (bench_soak: 1 = robot not kept)
VERDICT = {"soak"}


@pytest.mark.parametrize("case", sorted(CASES))
def test_benchmark_runs_and_prints_json(case, tmp_path):
    args, robot = CASES[case]
    env = dict(os.environ, ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST", ROS_DOMAIN_ID=str(70 + sorted(CASES).index(case)))
    proc = subprocess.run([sys.executable, str(ROOT / "benchmarks" / args[0]), *args[1:]], cwd=tmp_path, env=env,
                          capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0 or (case in VERDICT and proc.returncode == 1), proc.stderr[-3000:]
    doc = json.loads(proc.stdout[proc.stdout.index("{"):])
    assert doc
    if robot is not None:
        assert doc.get("robot") == robot
    if case == "record":
        idle, two = doc["runs"]
        assert two["topics"] == 2 and two["messages_in_file"] > 0 and two["exit_code"] == 0
        assert "cpu_percent_per_1khz_topic" in two and "vm_steal_percent" in two
    if case == "bridge_qos":
        assert {"best_effort_writer_best_effort_reader", "reliable_writer_best_effort_reader",
                "reliable_writer_reliable_reader"} <= set(doc["qos"])
    if case == "stack":
        assert doc["bare_loop"]["ticks"] == 200 and 0.0 <= doc["bare_loop"]["vm_steal_percent"] <= 100.0
    if case == "soak":
        # the exit code and the verdict agree, and the verdict agrees with the bringup's report
        assert (proc.returncode == 0) == (doc["verdict"] == "kept") == doc["bringup"]["ok"], doc["why"]
        assert doc["verdict"] in ("kept", "held", "stopped safely", "plant failure", "not kept") and doc["why"]
        if doc["verdict"] == "held":
            # held: the bringup failed the run, the bridge's counters show no fault of any kind
            b = doc["bridge"]
            assert not doc["bringup"]["ok"] and b and all(b.get(k, "0") == "0" for k in (
                "faults", "device_watchdog_trips")), doc
        assert f"robot {doc['verdict'].upper()}" in proc.stderr
        assert {"bridge", "controller", "forward_kinematics", "trajectory", "recorder"} <= set(doc["rss"])
        assert all(r["samples"] >= 1 and r["max_mb"] > 0 for r in doc["rss"].values())
        if doc["bridge"]:
            assert int(doc["bridge"]["samples"]) > 0 and "stall_histogram_ms" in doc["bridge"]
        else:
            # no /diagnostics of the bridge in the record (a 6 s run beside a CPU hog, on a slow
            # day, ended before the first reached it): such a run cannot be judged kept
            assert doc["verdict"] != "kept", doc
        assert 0.0 <= doc["vm_steal_percent"] <= 100.0 and doc["bridge_state"]["state"]
        assert set(doc["processes"]) == {"bridge", "controller", "forward_kinematics", "trajectory"}


def test_bench_startup_runs_and_prints_json(colcon_install, tmp_path):
    """bench_startup.py on the session's colcon install (its own build is what the colcon
    tests run): one node started twice from it."""
    proc = subprocess.run([sys.executable, str(ROOT / "benchmarks" / "bench_startup.py"), "--install",
                           str(colcon_install), "--nodes", "trajectory"], cwd=tmp_path, capture_output=True,
                          text=True, timeout=600)
    assert proc.returncode == 0, proc.stderr[-3000:] + proc.stdout[-3000:]
    doc = json.loads(proc.stdout[proc.stdout.index("{"):])
    node = doc["nodes"]["trajectory"]
    assert doc["robot"] == "fivebar" and node["cold_s"] > 0 and node["warm_s"] > 0, doc
    assert doc["numba_cache_files_after_build"] > 0


def test_bench_stack_reference_is_the_simulate_cli_figure_for_the_hexapod(tmp_path):
    """bench_stack compares a realtime run with the in-process simulation (hardware effects,
    one sample of delay): for the Hexapod that figure must treat its angles as angles, as
    ``python -m robot_models.simulate`` does (it once used no angular indices)."""
    sys.path.insert(0, str(ROOT / "benchmarks"))
    try:
        from bench_stack import inprocess_reference
    finally:
        sys.path.pop(0)
    from robot_models.description import load_description

    duration = 0.3
    ref = inprocess_reference(load_description("hexapod"), "computed_torque", duration)
    out = tmp_path / "sim"
    proc = subprocess.run([sys.executable, "-m", "robot_models.simulate", "--robot", "hexapod", "--controller",
                           "computed_torque", "--duration", str(duration), "--hardware-effects", "--delay", "1",
                           "--out", str(out), "--no-plots"], capture_output=True, text=True, timeout=600)
    assert proc.returncode == 0, proc.stderr[-2000:]
    cli = json.loads((out / "metrics.json").read_text())["controllers"]["computed_torque"]
    for key in ("rms_error_mm", "max_error_mm", "rms_orientation_error_mrad", "max_orientation_error_mrad"):
        assert ref[key] == cli[key], key
    assert ref["rms_orientation_error_mrad"] > 0
