"""The whole ROS 2 stack as separate processes: bridge (sim backend), forward
kinematics, trajectory and controller, against the in-process simulation."""
import json
import os
import signal
import subprocess
import sys
import tempfile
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
            extra=(), args=()):
    out = tmp_path / f"{robot}-{controller}-{mode}"
    cmd = [sys.executable, "-m", "stack_bringup.bringup", "--robot", robot, "--controller", controller,
           "--mode", mode, "--duration", str(duration), "--out", str(out), "--no-plots", *args]
    for p in extra:
        cmd += ["--param", p]
    proc = subprocess.run(cmd, env=env(domain), capture_output=True, text=True, timeout=600)
    doc = json.loads((out / "metrics.json").read_text())
    assert proc.returncode == 0, (proc.stdout[-2000:], proc.stderr[-3000:], doc.get("error"), doc.get("logs"))
    assert doc["ok"] is True and doc["error"] is None and doc["control"]["ok"] is True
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
    assert doc["control"]["applied_percent"] == 100.0          # lockstep: every sample's command applied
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


#: above this share of the CPU taken by the hypervisor during a realtime run, the run says
#: nothing about the software (a bare loop then misses 5-11 % of 1 ms deadlines here)
STEAL_LIMIT_PERCENT = 3.0


def test_realtime_stack_tracks_like_the_simulation(tmp_path):
    """Realtime on this machine: the tracking figure stays within 20 % of lockstep's (the
    in-process simulation is lockstep's, exactly, by the tests above). Timing figures are
    reported by benchmarks/bench_stack.py, not asserted here."""
    from ros_plumbing.rt import cpu_jiffies, steal_percent

    j0 = cpu_jiffies()
    # the bringup fails a run below 99 % of the periods with a fresh command applied; this
    # test is about the tracking on a shared machine whose load other sessions set, so it
    # asks only for what it asserts below (half the samples) and prints the figure
    doc = bringup(tmp_path, 93, mode="realtime", duration=8.0,
                  args=("--min-applied-percent", "50", "--max-missing-percent", "50"))
    steal = steal_percent(j0, cpu_jiffies())
    m = doc["controllers"]["computed_torque"]
    bridge = doc["ros"]["diagnostics"]["hw_bridge"]
    print(f"realtime: {m['missing_samples']} of {m['samples']} samples not recorded, a fresh command applied in "
          f"{doc['control']['applied_percent']} % of the periods, RMS {m['rms_error_mm']:.4f} "
          f"mm, bridge {bridge.get('state')}, missed deadlines {bridge.get('missed_deadlines')}, "
          f"hypervisor steal {steal} %")
    if steal >= STEAL_LIMIT_PERCENT:
        # the hypervisor took so much of this VM's CPU that a bare 1 kHz loop with no work
        # misses 5-11 % of its deadlines (docs/PERFORMANCE.md): nothing realtime can be judged
        pytest.skip(f"hypervisor steal {steal} % during the run (>= {STEAL_LIMIT_PERCENT} %): realtime "
                    f"figures cannot be judged on this machine now")
    ref = inprocess("fivebar", "computed_torque", 8.0, 1)
    # samples the recorder did not see (a loaded machine drops some) are left out of the RMS;
    # how many is a benchmark figure, here only enough must remain for a meaningful RMS
    assert m["missing_samples"] < 0.5 * m["samples"]
    assert m["rms_error_mm"] == pytest.approx(ref["rms_error_mm"], rel=0.2)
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

        from ros_plumbing.cdr import JointStateReader, parse_float64_multiarray
        from ros_plumbing.node_main import stream_qos

        rclpy.init(domain_id=domain)      # the stack's domain, not this process's default
        self.node = Node("watcher", namespace="/fivebar")
        self.lock = threading.Lock()
        self.efforts = []        # (stamp_ns, effort)
        self.commands = []       # the sample stamp each command is for (ns)
        qos = stream_qos(False)
        # raw subscriptions read in place: this process must keep up with 2 kHz of messages
        # on a machine that also runs the four nodes
        js = JointStateReader(load_description("fivebar").model.joint_names)

        def on_js(raw):
            stamp, _, _, effort = js.read(raw)
            self._add(self.efforts, (stamp, effort.copy()))

        def on_cmd(raw):
            data = parse_float64_multiarray(raw)[1]
            self._add(self.commands, int(data[0]) * 1_000_000_000 + int(data[1]))

        self.node.create_subscription(JointState, "joint_states", on_js, qos, raw=True)
        self.node.create_subscription(Float64MultiArray, "effort_command", on_cmd, qos, raw=True)
        self.enable = self.node.create_client(Trigger, "enable")
        self.Trigger = Trigger

    def _add(self, lst, item):
        with self.lock:
            lst.append(item)

    def wait_for_stamp(self, stamp_ns, timeout=20.0):
        """Wait until joint_states up to ``stamp_ns`` were processed (this test process's
        executor may lag behind the 1 kHz stream on a loaded machine)."""
        t0 = time.time()
        while time.time() - t0 < timeout:
            with self.lock:
                if self.efforts and self.efforts[-1][0] >= stamp_ns:
                    return
            time.sleep(0.05)
        raise AssertionError(f"joint_states did not reach stamp {stamp_ns} within {timeout} s")

    def settled_commands(self, quiet=0.5, timeout=20.0):
        """The last command stamp once no command arrived for ``quiet`` s (the executor
        may still be working through a backlog when the sender is gone)."""
        t0 = time.time()
        count = -1
        while time.time() - t0 < timeout:
            with self.lock:
                if len(self.commands) == count:
                    return max(self.commands)
                count = len(self.commands)
            time.sleep(quiet)
        raise AssertionError(f"commands still arriving after {timeout} s")

    def efforts_after(self, stamp_ns):
        with self.lock:
            return sorted((s, e) for s, e in self.efforts if s > stamp_ns)

    def call_enable(self):
        fut = self.enable.call_async(self.Trigger.Request())
        return fut


def enable_until_driving(w, calls: int = 3, wait_s: float = 2.0):
    """Call enable until the bridge applies a command (a non-zero effort in joint_states
    after the call), at most ``calls`` times; (calls made, driving, last response).

    With timeout_latch the bridge latches a timeout when no command is applied within
    command_timeout (20 ms) of the enable. This VM's hypervisor stops it for longer than
    that at times (100 ms measured: the DAQ watchdog then trips too), and an operator
    would enable again; so does this.  What the tests assert holds either way: nothing
    is applied before an enable."""
    response = None
    for i in range(1, calls + 1):
        response = wait_for(w.call_enable(), 10)
        t_en = time.time_ns()
        w.wait_for_stamp(t_en + int(wait_s * 1e9))
        if any(np.any(e != 0) for _, e in w.efforts_after(t_en)):
            return i, True, response
    return calls, False, response


def wait_for(fut, timeout):
    """The Trigger response's success flag (None if no answer within ``timeout`` s)."""
    t0 = time.time()
    while not fut.done() and time.time() - t0 < timeout:
        time.sleep(0.05)
    return fut.result().success if fut.done() else None


_STARTED: list[subprocess.Popen] = []


@pytest.fixture(autouse=True)
def _no_process_outlives_its_test():
    """A failing test must not leave nodes publishing into the next test's domain."""
    yield
    while _STARTED:
        p = _STARTED.pop()
        if p.poll() is None:
            p.kill()
            p.wait()


def start(module, domain, *params, pipe=False):
    """The node as a process; its output goes to a file (an undrained pipe would block it)
    unless ``pipe`` (the caller then reads it with communicate())."""
    cmd = [sys.executable, "-m", module, "--ros-args", "-r", "__ns:=/fivebar", "-p", "robot:=fivebar"]
    for p in params:
        cmd += ["-p", p]
    out = subprocess.PIPE if pipe else tempfile.TemporaryFile()
    proc = subprocess.Popen(cmd, env=env(domain), stdout=out, stderr=subprocess.STDOUT, text=pipe)
    proc.log = None if pipe else out
    _STARTED.append(proc)
    return proc


def output(proc, limit=3000) -> str:
    if proc.log is None:
        return ""
    proc.log.seek(0)
    return proc.log.read().decode(errors="replace")[-limit:]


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
            print(f"{p.args[2]} did not stop on SIGINT within 20 s; its output:\n{output(p)}")
    return codes


def test_killed_controller_zeroes_the_output_and_a_new_one_needs_enable(tmp_path):
    """Kill -9 the controller mid-run: the bridge zeroes the output within
    command_timeout + one cycle of the last command; with timeout_latch a restarted
    controller drives again only after the enable service is called."""
    from rclpy.task import Future
    import rclpy

    from ros_plumbing.node_main import make_executor

    domain = 94
    timeout_s = 0.02
    bridge = start("hw_bridge.bridge_node", domain, "mode:=realtime", f"command_timeout:={timeout_s}",
                   "timeout_latch:=true")
    fk = start("pose_control.forward_kinematics_node", domain)
    traj = start("pose_control.trajectory_node", domain)
    ctrl = start("pose_control.controller_node", domain)
    w = Watcher(domain)
    ex = make_executor()
    ex.add_node(w.node)
    result = {}
    done = Future()

    def scenario():
        try:
            # with timeout_latch the bridge latches its start-up timeout (no command yet within
            # command_timeout of enable): the operator enables once the controller is sending
            deadline = time.time() + 60
            while time.time() < deadline and not w.commands:
                time.sleep(0.1)
            assert w.commands, "the controller never sent a command"
            result["first_enables"], ok, _ = enable_until_driving(w)
            assert ok, "the stack never drove the robot"
            time.sleep(2.0)
            ctrl.kill()
            ctrl.wait(10)
            last_cmd = w.settled_commands()      # the killed controller's last command
            # measured on the bridge's own clock (joint_states stamps): from the sample that
            # applied the last command (its effort, then held) to the first zero-output sample
            w.wait_for_stamp(last_cmd + int(0.2e9))
            js = w.efforts_after(last_cmd - int(0.01e9))
            t_zero = next(s for s, e in js if s > last_cmd and np.all(e == 0))
            held = [e for s, e in js if s < t_zero][-1]
            t_applied = next(s for s, e in js if s >= last_cmd and np.array_equal(e, held))
            result["zero_after_ns"] = t_zero - t_applied
            # a new controller: it publishes commands, the output stays zero until enable
            new = start("pose_control.controller_node", domain)
            result["new"] = new
            t0 = time.time()
            while time.time() - t0 < 60 and max(w.commands) <= last_cmd:
                time.sleep(0.1)
            first_new = min(c for c in w.commands if c > last_cmd)
            w.wait_for_stamp(first_new + int(1e9))
            after = [e for s, e in w.efforts_after(first_new)]
            result["latched_zero"] = bool(after) and all(np.all(e == 0) for e in after)
            result["enables"], result["driving_again"], result["enable"] = enable_until_driving(w)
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
        for name, p in (("bridge", bridge), ("controller", ctrl), ("new controller", result.get("new"))):
            if p is not None:
                print(f"--- {name}:\n{output(p)}")
        raise result["error"]
    print(f"output zero {result['zero_after_ns'] / 1e6:.2f} ms after the last command was applied "
          f"(timeout {timeout_s * 1e3} ms); enable calls until driving: {result.get('first_enables')} at the "
          f"start, {result.get('enables')} after the restart")
    # timeout + one cycle; + one more where two successive commands quantise to the same DAC
    # codes (the application sample found from the held effort is then one cycle early)
    assert result["zero_after_ns"] <= (timeout_s + 0.002) * 1e9 + 1e5, result
    assert result["latched_zero"] and result["enable"] and result["driving_again"], result
    assert codes == [0] * len(codes)


def test_out_of_workspace_trajectory_stops_the_node_and_no_command_is_sent(tmp_path):
    import rclpy

    from ros_plumbing.node_main import make_executor

    domain = 95
    bridge = start("hw_bridge.bridge_node", domain, "mode:=realtime")
    traj = start("pose_control.trajectory_node", domain, "trajectory.radius:=0.12",
                 "trajectory.center:=[0.12, 0.127]", pipe=True)
    out, _ = traj.communicate(timeout=120)
    assert traj.returncode == 2
    assert "configuration error: trajectory:" in out
    assert "unreachable" in out or "singularity" in out or "limits" in out
    fk = start("pose_control.forward_kinematics_node", domain)
    ctrl = start("pose_control.controller_node", domain)
    w = Watcher(domain)
    ex = make_executor()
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
