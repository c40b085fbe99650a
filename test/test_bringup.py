"""The bringup tells the truth: a run in which the robot was not under control, a node
died, or the bringup was interrupted exits non-zero with the reason in the report -
each through real processes (the bringup and its four nodes)."""
import json
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import pytest

pytestmark = pytest.mark.slow


def domain(offset: int) -> int:
    """A ROS domain of this test process's own: other sessions on this machine run the same
    tests (a fixed number would mix their stacks with these)."""
    return 1 + (os.getpid() * 8 + offset) % 230


class Bringup:
    """The bringup as a process; its stderr is read as it comes (with arrival times)."""

    def __init__(self, tmp_path, domain, *args, duration=30.0, mode="lockstep"):
        self.out = tmp_path / "run"
        cmd = [sys.executable, "-m", "stack_bringup.bringup", "--robot", "fivebar", "--mode", mode,
               "--duration", str(duration), "--out", str(self.out), "--no-plots", *args]
        self.t0 = time.monotonic()
        # discovery stays on this machine (conftest.py), in the test's own domain
        self.proc = subprocess.Popen(cmd, env=dict(os.environ, ROS_DOMAIN_ID=str(domain)), stdout=subprocess.PIPE,
                                     stderr=subprocess.PIPE, text=True)
        self.err: list[tuple[float, str]] = []
        self._reader = threading.Thread(target=self._read, daemon=True)
        self._reader.start()

    def _read(self):
        for line in self.proc.stderr:
            self.err.append((time.monotonic() - self.t0, line))

    def stderr(self) -> str:
        return "".join(line for _, line in self.err)

    def child(self, module: str, timeout=120.0) -> int:
        """The pid of the bringup's child process running ``module``."""
        t_end = time.monotonic() + timeout
        while time.monotonic() < t_end:
            try:
                kids = Path(f"/proc/{self.proc.pid}/task/{self.proc.pid}/children").read_text().split()
            except OSError:
                kids = []
            for pid in kids:
                try:
                    if module in Path(f"/proc/{pid}/cmdline").read_text():
                        return int(pid)
                except OSError:
                    continue
            time.sleep(0.1)
        raise AssertionError(f"no child process runs {module}")

    def wait_for_line(self, text: str, timeout: float) -> float:
        """Seconds after the start at which ``text`` appeared on stderr."""
        t_end = time.monotonic() + timeout
        while time.monotonic() < t_end:
            for t, line in list(self.err):
                if text in line:
                    return t
            if self.proc.poll() is not None:
                break
            time.sleep(0.1)
        raise AssertionError(f"{text!r} not on stderr within {timeout} s:\n{self.stderr()[-3000:]}")

    def finish(self, timeout=300.0):
        out, _ = self.proc.communicate(timeout=timeout)
        self._reader.join(5)
        self.wall = time.monotonic() - self.t0
        self.doc = json.loads((self.out / "metrics.json").read_text())
        self.summary = json.loads(out.strip().splitlines()[-1])
        return self.proc.returncode


def wait_until_recording(b: Bringup):
    """Until the bridge process runs and the record has started (the nodes are spinning)."""
    b.child("hw_bridge.bridge_node")
    time.sleep(4.0)


def test_a_bridge_that_faults_at_start_ends_the_run_at_once_with_the_fault_named(tmp_path):
    """Hardware backend, nobody on the bus: the bridge faults one second after it starts.
    The bringup stops the stack at once (not after its 60 s duration), exits 1, names
    the fault; its own rcl never sees the --param arguments (no remap-rule warning)."""
    b = Bringup(tmp_path, domain(0), "--backend", "hardware", "--param", "bridge:can.interface:=virtual",
                "--param", "bridge:can.channel:=nobody-here", duration=60.0, mode="realtime")
    code = b.finish()
    doc = b.doc
    print(f"failed after {b.wall:.1f} s (stopping took {doc['ros']['stop_s']} s): {doc['error']}")
    assert code == 1 and doc["ok"] is False and b.summary["ok"] is False
    assert doc["error"].startswith("bridge fault: no DEVICE_STATUS from the DAQ"), doc["error"]
    assert doc["control"]["bridge_state"]["state"] == "fault"
    assert b.wall < 60.0                          # the duration: it did not wait for it
    assert doc["ros"]["failure_to_stopped_s"] >= 0 and set(doc["ros"]["exit_codes"].values()) == {0}
    assert "Found remap rule" not in b.stderr() and "Traceback" not in b.stderr()


def test_a_node_killed_mid_run_fails_the_run_naming_it(tmp_path):
    b = Bringup(tmp_path, domain(1))
    wait_until_recording(b)
    os.kill(b.child("pose_control.controller_node"), signal.SIGKILL)
    code = b.finish()
    assert code == 1 and b.doc["ok"] is False
    assert b.doc["error"].startswith("the controller process exited during the run (killed by SIGKILL)"), \
        b.doc["error"]
    assert b.doc["ros"]["exit_codes"]["controller"] == -9


@pytest.mark.parametrize("sig, code", [(signal.SIGINT, 130), (signal.SIGTERM, 143)])
def test_a_signal_to_the_bringup_stops_the_stack_writes_the_report_and_fails(tmp_path, sig, code):
    b = Bringup(tmp_path, domain(2 + (sig == signal.SIGTERM)))
    wait_until_recording(b)
    b.proc.send_signal(sig)
    assert b.finish(timeout=60) == code
    doc = b.doc
    assert doc["ok"] is False and doc["error"] == f"interrupted ({signal.Signals(sig).name})"
    assert set(doc["ros"]["exit_codes"]) == {"trajectory", "controller", "forward_kinematics", "bridge"}
    assert set(doc["ros"]["exit_codes"].values()) == {0}          # each node stopped cleanly
    assert doc["controllers"]["computed_torque"]["samples"] > 0
    assert "Traceback" not in b.stderr(), b.stderr()[-3000:]


def test_a_disabled_bridge_is_reported_and_waited_for_until_the_timeout(tmp_path):
    """auto_enable:=false (as the hardware backend starts): within seconds the bringup
    says what the bridge waits for, waits, and at --timeout fails saying why."""
    b = Bringup(tmp_path, domain(4), "--param", "bridge:auto_enable:=false", "--timeout", "25", duration=1.0)
    t_said = b.wait_for_line("waits for `ros2 service call /fivebar/enable std_srvs/srv/Trigger`", 60)
    assert b.finish() == 1
    print(f"said it after {t_said:.1f} s; the run ended after {b.wall:.1f} s: {b.doc['error']}")
    assert "timed out after 25 s" in b.doc["error"] and "the bridge stayed disabled" in b.doc["error"], \
        b.doc["error"]
    assert b.doc["control"]["commands_applied"] == 0


def test_enable_calls_the_bridges_enable_service_and_the_run_succeeds(tmp_path):
    b = Bringup(tmp_path, domain(5), "--param", "bridge:auto_enable:=false", "--enable", duration=1.0)
    assert b.finish() == 0, (b.doc.get("error"), b.stderr()[-3000:])
    c = b.doc["control"]
    assert b.doc["ok"] is True and b.doc["error"] is None
    assert c["enable"].startswith("called by the bringup (--enable): enabled (was disabled)"), c["enable"]
    assert c["applied_percent"] >= 99.0 and c["missing_samples"] == 0
    # at the experiment's last sample (the latest state may be the stop's timeout)
    assert c["bridge_state_at_end"]["state"] == "enabled" and c["bridge_state_at_end"]["epoch"] == 1


def test_another_stack_in_the_same_domain_fails_the_run(tmp_path):
    """A second emulated bridge's bridge_state in the run's ROS domain (as when another
    session runs the same test in the same domain): the figures would mix, so the run fails
    and says so, instead of reporting the other stack's state as its own."""
    import rclpy
    from rclpy.node import Node

    from ros_plumbing import bridge_state

    d = domain(6)
    ctx = rclpy.Context()
    rclpy.init(context=ctx, domain_id=d)
    try:
        node = Node("other_bridge", namespace="/fivebar", context=ctx)
        pub = node.create_publisher(bridge_state.DiagnosticStatus, bridge_state.TOPIC, bridge_state.qos())
        pub.publish(bridge_state.encode(bridge_state.BridgeState("enabled", "enabled"), "/fivebar/hw_bridge",
                                        "sim (in-process link hw_bridge-sim-1-0)"))
        b = Bringup(tmp_path, d, duration=5.0)
        code = b.finish()
        node.destroy_node()
    finally:
        ctx.try_shutdown()
    assert code == 1
    assert b.doc["error"].startswith(f"another stack publishes in this ROS domain (ROS_DOMAIN_ID={d})"), \
        b.doc["error"]


def test_a_remote_bridge_that_stops_answering_fails_the_run_naming_the_lost_link(tmp_path):
    """``--backend remote`` (the bridge on the robot's machine): the bringup starts the three
    other nodes, runs the experiment against a bridge it did not start, and when that bridge
    stops answering (here: frozen with SIGSTOP, as a cut network link looks from the desktop)
    fails the run within a few seconds naming it, instead of waiting for its timeout."""
    dom = domain(7)
    bridge = subprocess.Popen([sys.executable, "-m", "hw_bridge.bridge_node", "--ros-args", "-r", "__ns:=/fivebar",
                               "-p", "robot:=fivebar", "-p", "mode:=lockstep", "-p", "backend:=sim"],
                              env=dict(os.environ, ROS_DOMAIN_ID=str(dom)), stdout=subprocess.DEVNULL,
                              stderr=subprocess.DEVNULL)
    try:
        b = Bringup(tmp_path, dom, "--backend", "remote", duration=60.0)
        # the experiment runs against the remote bridge: its samples reach the recording
        record = tmp_path / "run" / "run.mcap"
        t_start = time.monotonic()
        while time.monotonic() - t_start < 180 and not (record.exists() and record.stat().st_size > 200_000):
            assert b.proc.poll() is None, b.stderr()[-3000:]
            time.sleep(0.1)
        time.sleep(1.0)
        os.kill(bridge.pid, signal.SIGSTOP)
        t_stop = time.monotonic()
        code = b.finish()
        took = time.monotonic() - t_stop
    finally:
        os.kill(bridge.pid, signal.SIGCONT)
        bridge.send_signal(signal.SIGINT)
        bridge_code = bridge.wait(30)
    doc = b.doc
    print(f"the bringup ended {took:.1f} s after the bridge froze: {doc['error']}")
    assert code == 1 and doc["ok"] is False
    assert "no bridge_state from the bridge for" in doc["error"] and "network link to it is lost" in doc["error"], \
        doc["error"]
    assert doc["controllers"]["computed_torque"]["samples"] > 0 and doc["control"]["applied_percent"] == 100.0
    assert set(doc["ros"]["exit_codes"]) == {"trajectory", "controller", "forward_kinematics"}   # no bridge started
    assert set(doc["ros"]["exit_codes"].values()) == {0} and bridge_code == 0


def test_remote_backend_refuses_bridge_parameters():
    r = subprocess.run([sys.executable, "-m", "stack_bringup.bringup", "--backend", "remote", "--param",
                        "bridge:can.channel:=can0", "--out", "/nonexistent/never-written"],
                       capture_output=True, text=True, timeout=120)
    assert r.returncode == 2 and "with --backend remote the bridge runs on another machine" in r.stderr, r.stderr
