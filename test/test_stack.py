"""The whole ROS 2 stack as separate processes: bridge (sim backend), forward
kinematics, trajectory and controller, against the in-process simulation."""
import json
import os
import signal
import subprocess
import sys
import threading
import time
from pathlib import Path

import numpy as np
import pytest

from robot_models.description import load_description
from robot_models.report import metrics
from robot_models.simulate import build_run
from robot_models.simulation import run_closed_loop

pytestmark = pytest.mark.slow
ROOT = Path(__file__).resolve().parents[1]
CONTROLLERS = ["pd", "pid", "pd_precompensation", "computed_torque", "adaptive", "pd_plus", "pd_compensation"]


def env(domain):
    e = dict(os.environ)
    e["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    e["ROS_DOMAIN_ID"] = str(domain)
    e["PYTHONUNBUFFERED"] = "1"
    return e


def bringup(tmp_path, domain, robot="fivebar", controller="computed_torque", mode="lockstep", duration=1.0,
            extra=()):
    out = tmp_path / f"{robot}-{controller}-{mode}"
    cmd = [sys.executable, "-m", "pose_control.bringup", "--robot", robot, "--controller", controller,
           "--mode", mode, "--duration", str(duration), "--out", str(out), "--no-plots"]
    for p in extra:
        cmd += ["--param", p]
    proc = subprocess.run(cmd, env=env(domain), capture_output=True, text=True, timeout=600)
    doc = json.loads((out / "metrics.json").read_text())
    assert proc.returncode == 0, (proc.stdout[-2000:], proc.stderr[-3000:], doc.get("error"), doc.get("logs"))
    return doc


def inprocess(robot, controller, duration, delay):
    desc = load_description(robot)
    ctrl, traj, kw = build_run(desc, controller, duration, True, delay)
    return metrics(run_closed_loop(desc.model, ctrl, traj, **kw), desc.model.angular_pose_indices)


@pytest.mark.parametrize("controller", CONTROLLERS)
def test_lockstep_stack_equals_the_inprocess_simulation(tmp_path, controller):
    doc = bringup(tmp_path, 80 + CONTROLLERS.index(controller), controller=controller, duration=1.0)
    m = doc["controllers"][controller]
    ref = inprocess("fivebar", controller, 1.0, 0)
    assert m["missing_samples"] == 0
    assert set(doc["ros"]["exit_codes"].values()) == {0}
    assert m["rms_error_mm"] == pytest.approx(ref["rms_error_mm"], rel=1e-9)
    assert m["max_error_mm"] == pytest.approx(ref["max_error_mm"], rel=1e-9)


def test_two_lockstep_runs_give_identical_figures(tmp_path):
    a = bringup(tmp_path / "a", 90, controller="adaptive", duration=1.0)["controllers"]["adaptive"]
    b = bringup(tmp_path / "b", 91, controller="adaptive", duration=1.0)["controllers"]["adaptive"]
    for key in ("rms_error_mm", "max_error_mm", "max_abs_torque_nm", "theta_hat_final"):
        assert a[key] == b[key]


def test_hexapod_lockstep_stack_equals_the_inprocess_simulation(tmp_path):
    doc = bringup(tmp_path, 92, robot="hexapod", controller="computed_torque", duration=0.5)
    m = doc["controllers"]["computed_torque"]
    ref = inprocess("hexapod", "computed_torque", 0.5, 0)
    assert m["missing_samples"] == 0
    assert m["rms_error_mm"] == pytest.approx(ref["rms_error_mm"], rel=1e-6)
    assert m["rms_orientation_error_mrad"] == pytest.approx(ref["rms_orientation_error_mrad"], rel=1e-6)


def test_realtime_stack_tracks_like_the_simulation(tmp_path):
    """Realtime on this machine: the tracking figure stays within 20 % of lockstep's (the
    in-process simulation is lockstep's, exactly, by the tests above). Timing figures are
    reported by benchmarks/bench_stack.py, not asserted here."""
    doc = bringup(tmp_path, 93, mode="realtime", duration=8.0)
    m = doc["controllers"]["computed_torque"]
    ref = inprocess("fivebar", "computed_torque", 8.0, 1)
    assert m["missing_samples"] < 0.05 * m["samples"]
    assert m["rms_error_mm"] == pytest.approx(ref["rms_error_mm"], rel=0.2)
    bridge = doc["ros"]["diagnostics"]["hw_bridge"]
    assert int(bridge["commands_applied"]) > 0 and bridge["state"] == "enabled"


# ----------------------------------------------------------------------- faults
class Watcher:
    """Subscribes to joint_states and effort_command of /fivebar; calls services."""

    def __init__(self, domain):
        import rclpy
        from rclpy.node import Node
        from sensor_msgs.msg import JointState
        from std_msgs.msg import Float64MultiArray
        from std_srvs.srv import Trigger

        from pose_control.messages import stamp_to_ns
        from pose_control.node_main import stream_qos

        rclpy.init(domain_id=domain)      # the stack's domain, not this process's default
        self.node = Node("watcher", namespace="/fivebar")
        self.lock = threading.Lock()
        self.efforts = []        # (stamp_ns, effort)
        self.commands = []       # receipt time ns
        qos = stream_qos(False)
        self.node.create_subscription(
            JointState, "joint_states",
            lambda m: self._add(self.efforts, (stamp_to_ns(m.header.stamp), np.array(m.effort))), qos)
        self.node.create_subscription(
            Float64MultiArray, "effort_command", lambda m: self._add(self.commands, time.time_ns()), qos)
        self.enable = self.node.create_client(Trigger, "enable")
        self.Trigger = Trigger

    def _add(self, lst, item):
        with self.lock:
            lst.append(item)

    def call_enable(self):
        fut = self.enable.call_async(self.Trigger.Request())
        return fut


def start(module, domain, *params):
    cmd = [sys.executable, "-m", module, "--ros-args", "-r", "__ns:=/fivebar", "-p", "robot:=fivebar"]
    for p in params:
        cmd += ["-p", p]
    return subprocess.Popen(cmd, env=env(domain), stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)


def stop(*procs):
    codes = []
    for p in procs:
        if p.poll() is None:
            p.send_signal(signal.SIGINT)
    for p in procs:
        try:
            codes.append(p.wait(20))
        except subprocess.TimeoutExpired:
            p.kill()
            codes.append(-9)
    return codes


def test_killed_controller_zeroes_the_output_and_a_new_one_needs_enable(tmp_path):
    """Kill -9 the controller mid-run: the bridge zeroes the output within
    command_timeout + one cycle of the last command; with timeout_latch a restarted
    controller drives again only after the enable service is called."""
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.task import Future
    import rclpy

    domain = 94
    timeout_s = 0.02
    bridge = start("hw_bridge.bridge_node", domain, "mode:=realtime", f"command_timeout:={timeout_s}",
                   "timeout_latch:=true")
    fk = start("pose_control.forward_kinematics_node", domain)
    traj = start("pose_control.trajectory_node", domain)
    ctrl = start("pose_control.controller_node", domain)
    w = Watcher(domain)
    ex = SingleThreadedExecutor()
    ex.add_node(w.node)
    result = {}
    done = Future()

    def scenario():
        try:
            deadline = time.time() + 60
            while time.time() < deadline and not any(np.any(e != 0) for _, e in list(w.efforts)[-50:]):
                time.sleep(0.1)
            assert any(np.any(e != 0) for _, e in w.efforts), "the stack never drove the robot"
            time.sleep(2.0)
            ctrl.kill()
            ctrl.wait(10)
            t_kill = time.time_ns()
            time.sleep(1.0)
            with w.lock:
                last_cmd = max(c for c in w.commands if c <= t_kill)
                zero = [s for s, e in w.efforts if s > last_cmd and np.all(e == 0)]
            result["zero_after_ns"] = min(zero) - last_cmd
            # a new controller: it publishes commands, the output stays zero until enable
            new = start("pose_control.controller_node", domain)
            result["new"] = new
            t0 = time.time()
            while time.time() - t0 < 60 and not [c for c in w.commands if c > t_kill + 1e9]:
                time.sleep(0.1)
            time.sleep(1.0)
            with w.lock:
                after = [e for s, e in w.efforts if s > time.time_ns() - int(0.8e9)]
            result["latched_zero"] = bool(after) and all(np.all(e == 0) for e in after)
            fut = w.call_enable()
            t1 = time.time()
            while not fut.done() and time.time() - t1 < 10:
                time.sleep(0.05)
            result["enable"] = fut.result().success if fut.done() else None
            t_en = time.time_ns()
            time.sleep(1.0)
            with w.lock:
                result["driving_again"] = any(np.any(e != 0) for s, e in w.efforts if s > t_en)
        except BaseException as exc:
            result["error"] = exc
        finally:
            done.set_result(True)

    th = threading.Thread(target=scenario, daemon=True)
    th.start()
    while not done.done():
        ex.spin_until_future_complete(done, timeout_sec=0.1)
    w.node.destroy_node()
    rclpy.try_shutdown()
    codes = stop(traj, fk, *( [result["new"]] if "new" in result else []), bridge)
    if "error" in result:
        raise result["error"]
    print(f"output zero {result['zero_after_ns'] / 1e6:.2f} ms after the last command (timeout {timeout_s * 1e3} ms)")
    assert result["zero_after_ns"] <= (timeout_s + 0.001) * 1e9 + 2e6, result   # + 2 ms of receipt jitter
    assert result["latched_zero"] and result["enable"] and result["driving_again"], result
    assert codes == [0] * len(codes)


def test_out_of_workspace_trajectory_stops_the_node_and_no_command_is_sent(tmp_path):
    import rclpy
    from rclpy.executors import SingleThreadedExecutor

    domain = 95
    bridge = start("hw_bridge.bridge_node", domain, "mode:=realtime")
    traj = start("pose_control.trajectory_node", domain, "trajectory.radius:=0.12",
                 "trajectory.center:=[0.12, 0.127]")
    out, _ = traj.communicate(timeout=120)
    assert traj.returncode == 2
    assert "configuration error: trajectory:" in out
    assert "unreachable" in out or "singularity" in out or "limits" in out
    fk = start("pose_control.forward_kinematics_node", domain)
    ctrl = start("pose_control.controller_node", domain)
    w = Watcher(domain)
    ex = SingleThreadedExecutor()
    ex.add_node(w.node)
    t0 = time.time()
    while time.time() - t0 < 8.0:
        ex.spin_once(timeout_sec=0.05)
    w.node.destroy_node()
    rclpy.try_shutdown()
    codes = stop(ctrl, fk, bridge)
    assert codes == [0, 0, 0]
    assert len(w.efforts) > 1000                  # the bridge ran the whole time ...
    assert w.commands == []                       # ... and no command was ever sent
    assert all(np.all(e == 0) for _, e in w.efforts)
