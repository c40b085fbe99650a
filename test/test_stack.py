"""The whole ROS 2 stack as separate processes: bridge (sim backend), forward
kinematics, trajectory and controller, against the in-process simulation."""
import json
import math
import os
import re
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
from robot_models.simulate import build_run, simulate_one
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
            extra=(), args=(), returncode=0):
    out = tmp_path / f"{robot}-{controller}-{mode}"
    cmd = [sys.executable, "-m", "stack_bringup.bringup", "--robot", robot, "--controller", controller,
           "--mode", mode, "--duration", str(duration), "--out", str(out), "--no-plots", *args]
    for p in extra:
        cmd += ["--param", p]
    proc = subprocess.run(cmd, env=env(domain), capture_output=True, text=True, timeout=600)
    doc = json.loads((out / "metrics.json").read_text())
    if returncode is None:           # the caller judges (realtime: the loop may not hold on this VM now)
        assert proc.returncode in (0, 1), (proc.stdout[-2000:], proc.stderr[-3000:])
        return doc
    assert proc.returncode == returncode, (proc.stdout[-2000:], proc.stderr[-3000:], doc.get("error"),
                                           doc.get("logs"))
    if returncode == 0:
        assert doc["ok"] is True and doc["error"] is None and doc["control"]["ok"] is True
    return doc


def test_a_run_where_the_bridge_took_the_robot_from_the_controller_is_no_ok_run(tmp_path):
    """The bridge's protection trips mid-run (a velocity limit below the trajectory's
    joint speeds): the bringup's report and exit code say the run failed, and why."""
    doc = bringup(tmp_path, 79, extra=["bridge:protection.velocity_limit:=[0.05, 0.05]"], returncode=1)
    # the bringup stops the run at the bridge's fault (bridge_state) and names it; had the
    # run ended first, the report's check of the counters would say "the bridge took ..."
    assert doc["ok"] is False and doc["exit_code"] == 1
    assert "fault: protection: joint q" in doc["error"] and "beyond its limit 0.05" in doc["error"], doc["error"]
    # the bridge says so in its own log too (its 2 Hz /diagnostics may all be from before the trip)
    assert "state fault: protection: joint q" in doc["logs"]["bridge"], doc["logs"]["bridge"]
    assert doc["ros"]["diagnostics"].get("hw_bridge", {}).get("protection_trips", "0") in ("0", "1")


def inprocess(robot, controller, duration, delay):
    return simulate_one(load_description(robot), controller, duration, True, delay)[1]


@pytest.mark.parametrize("controller", CONTROLLERS)
def test_lockstep_stack_equals_the_inprocess_simulation(tmp_path, controller):
    doc = bringup(tmp_path, 80 + CONTROLLERS.index(controller), controller=controller, duration=1.0)
    m = doc["controllers"][controller]
    ref = inprocess("fivebar", controller, 1.0, 0)
    assert m["missing_samples"] == 0
    assert set(doc["ros"]["exit_codes"].values()) == {0}
    assert doc["control"]["applied_percent"] == 100.0          # lockstep: every sample's command applied
    # each process's resident memory at the end and its peak (issue 15's figure), read from /proc
    mem = doc["ros"]["memory_mb"]
    assert set(mem) == {"controller", "forward_kinematics", "trajectory", "bridge", "recorder"}, mem
    assert all(50 < v["rss_mb"] <= v["peak_mb"] < 4096 for v in mem.values()), mem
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


#: what the bringup says when the realtime loop did not hold (a starved process on this
#: shared 2-core VM, which runs 1.5-2x slower on some days): stopped or judged not kept, and why
STARVED = ("no feedback from the DAQ for", "the loop opened", "applied a fresh command in only",
           "the bridge applied no command for", "DAQ error: watchdog")


def _starved(error) -> bool:
    return bool(error) and any(why in error for why in STARVED)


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
                  args=("--min-applied-percent", "50", "--max-missing-percent", "50"), returncode=None)
    steal = steal_percent(j0, cpu_jiffies())
    if not doc["ok"] and _starved(doc["error"]):
        # the realtime loop did not hold on this machine now (a process starved: the bridge timed
        # out or lost the DAQ's feedback): the run must have stopped or been judged safely and said so
        assert doc["exit_code"] == 1 and set(doc["ros"]["exit_codes"].values()) == {0}, doc["ros"]["exit_codes"]
        pytest.skip(f"the realtime loop did not hold on this machine now: {doc['error'][:300]} (steal {steal} %)")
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
    # the state when the experiment's last sample was recorded (the last /diagnostics may
    # come from the stop, after the controller ended: "timeout")
    assert int(bridge["commands_applied"]) > 0 and doc["control"]["bridge_state_at_end"]["state"] == "enabled"
    # the per-hop budget (a sample's age on the bridge's CLOCK_MONOTONIC where each node
    # takes and gives it): present for every point of the path, in the path's order
    sys.path.insert(0, str(Path(__file__).resolve().parents[1] / "benchmarks"))
    try:
        from bench_stack import latency_budget
    finally:
        sys.path.pop(0)
    points = latency_budget(doc["ros"]["diagnostics"])["points"]
    print("latency budget:", [(p["at"], p["p50_us"], p["p99_us"]) for p in points])
    p50 = [p["p50_us"] for p in points]
    assert all(isinstance(x, float) and x > 0 for x in p50), points
    assert p50 == sorted(p50), points          # each point later than the one before it
    assert p50[-1] < 20_000                    # a command older than command_timeout is never applied
    if doc["ros"]["trajectory"]["pauses"]:
        # the bridge timed out meanwhile (a stalled process): the path paused and rejoined, so
        # the record is not the experiment's; the report says so, and the path never left the robot
        assert not m["ok"] and "the loop opened" in m["note"]
        assert m["max_error_mm"] < 3.0
        return
    assert m["ok"]
    assert m["rms_error_mm"] == pytest.approx(ref["rms_error_mm"], rel=0.2)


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


def start(module, domain, *params, pipe=False, group=None):
    """The node as a process; its output goes to a file (an undrained pipe would block it)
    unless ``pipe`` (the caller then reads it with communicate()).  ``group``: the
    process group to join (0: a new one, with the process's pid as its id)."""
    cmd = [sys.executable, "-m", module, "--ros-args", "-r", "__ns:=/fivebar", "-p", "robot:=fivebar"]
    for p in params:
        cmd += ["-p", p]
    out = subprocess.PIPE if pipe else tempfile.TemporaryFile()
    proc = subprocess.Popen(cmd, env=env(domain), stdout=out, stderr=subprocess.STDOUT, text=pipe,
                            **({} if group is None else {"process_group": group}))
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
            print(f"{p.args[2]} did not stop on SIGINT within 20 s; its output:\n{output(p, 20000)}")
    return codes


def test_killed_controller_zeroes_the_output_and_a_new_one_needs_enable(tmp_path):
    """Kill -9 the controller mid-run: the bridge zeroes the output within
    command_timeout + one cycle of the last command; with timeout_latch a restarted
    controller drives again only after the enable service is called.  The killed
    controller's publisher stays in the DDS graph until its lease runs out (20 s with
    FastDDS's default), so with the new one the bridge sees two publishers on
    effort_command: enable is refused, naming them, until the dead one is gone."""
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
            if not ok:
                result["not_driving"] = "at the start"
                return
            time.sleep(2.0)
            ctrl.kill()
            ctrl.wait(10)
            last_cmd = w.settled_commands()      # the killed controller's last command
            # measured on the bridge's own clock (joint_states stamps): from the sample that
            # applied the last command (its effort, then held) to the first zero-output sample
            w.wait_for_stamp(last_cmd + int(0.2e9))
            js = w.efforts_after(last_cmd - int(0.01e9))
            t_zero = next(s for s, e in js if s > last_cmd and np.all(e == 0))
            held = [e for s, e in js if s < t_zero]
            applied = [s for s, e in js if held and s >= last_cmd and np.array_equal(e, held[-1])]
            if applied:
                result["zero_after_ns"] = t_zero - applied[0]
            else:
                # the watcher (normal priority, this process) missed the samples between the
                # last command and the zero: judge from the last command's own sample instead
                # (applied at it or one later), one cycle more
                result["zero_after_ns"] = t_zero - last_cmd - int(1e6)
                result["watcher_missed"] = True
            # a new controller: it publishes commands, the output stays zero until enable
            new = start("pose_control.controller_node", domain)
            result["new"] = new
            t0 = time.time()
            while time.time() - t0 < 60 and max(w.commands) <= last_cmd:
                time.sleep(0.1)
            if max(w.commands) <= last_cmd:
                # no command of the new controller reached the watcher in 60 s (CI, 2026-12-22:
                # the bridge still had it as "a node not yet named in the ROS graph" 17 s after
                # its start: discovery under load). What the robot saw meanwhile is still judged
                result["no_new_commands"] = t_zero
                return
            first_new = min(c for c in w.commands if c > last_cmd)
            w.wait_for_stamp(first_new + int(1e9))
            after = [e for s, e in w.efforts_after(first_new)]
            result["latched_zero"] = bool(after) and all(np.all(e == 0) for e in after)
            refusals, t_kill = [], time.time()
            while time.time() - t_kill < 60:
                fut = w.call_enable()
                wait_for(fut, 10)
                if fut.done() and fut.result().success:
                    break
                refusals.append(fut.result().message if fut.done() else "no answer")
                time.sleep(1.0)
            result["refusals"] = refusals
            result["enables"], result["driving_again"], result["enable"] = enable_until_driving(w)
            if not result["driving_again"]:
                result["not_driving"] = "after the restart"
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
    if "not_driving" in result:
        # every enable ended in the bridge's command timeout (20 ms without a fresh command) or
        # the DAQ's watchdog: on this VM, on a slow day, the realtime loop does not hold; the
        # bridge then zeroes the output and says so, which is what must hold here
        log = output(bridge, 200_000)
        enables = log.count("enable: enabled")
        stops = log.count("timeout: no fresh command") + log.count("DAQ error: watchdog")
        if enables and stops >= enables and codes == [0] * len(codes):
            pytest.skip(f"the realtime loop did not hold on this machine now ({result['not_driving']}: "
                        f"{enables} enable(s), each ended by the bridge's timeout or the DAQ's watchdog, "
                        "zero output): not judged")
        print(f"--- bridge:\n{log[-3000:]}")
        raise AssertionError(f"the stack never drove the robot {result['not_driving']}, and the bridge's log "
                             f"does not say why ({enables} enables, {stops} timeouts)")
    if "no_new_commands" in result:
        after = [e for _, e in w.efforts_after(result["no_new_commands"])]
        assert after and all(np.all(e == 0) for e in after), "the output did not stay zero after the kill"
        log = output(bridge, 200_000)
        assert "1 publisher: a node not yet named in the ROS graph" in log, \
            f"the restarted controller was discovered, yet none of its commands reached the watcher:\n{log[-3000:]}"
        pytest.skip(f"no command of the restarted controller reached the watcher within 60 s (DDS discovery "
                    f"on this machine now); the output stayed zero for the {len(after)} samples after the kill")
    print(f"the watcher saw the output zero {result['zero_after_ns'] / 1e6:.2f} ms after the last command it saw applied "
          f"(timeout {timeout_s * 1e3} ms); enable calls until driving: {result.get('first_enables')} at the "
          f"start, {result.get('enables')} after the restart, after {len(result['refusals'])} refused while the "
          f"killed controller was still in the graph: {result['refusals'][:1]}")
    assert result["latched_zero"] and result["enable"] and result["driving_again"], {k: v for k, v in result.items() if k != "new"}
    assert all(m.startswith("enable refused: 2 publishers on /fivebar/effort_command") for m in result["refusals"])
    assert codes == [0] * len(codes)
    # the time to zero on the bridge's own clock, from its log (the first timeout after the
    # enable that drove): the last command's age at the sample that zeroed and at the sample
    # before.  The watcher's figure above is printed, not judged: it is an upper bound only if
    # the watcher received the killed controller's last commands, and on a loaded machine its
    # subscription drops some (measured 262 ms from the watcher against 20.2 ms from the bridge)
    log = output(bridge, 2_000_000).splitlines()
    driving_from = [i for i, line in enumerate(log) if "enable: enabled" in line][result["first_enables"] - 1]
    event = next((line for line in log[driving_from:] if "timeout: no fresh command" in line), None)
    if event is None:
        # CI, 2026-12-22: no timeout event in the bridge's log after the enable that drove
        # (its events are queued for the log, 200 at most); then the watcher's own figure is
        # judged, when it saw the samples between the last command and the zero
        print("--- bridge:\n" + "\n".join(log[driving_from:])[-3000:])
        assert not result.get("watcher_missed") and result["zero_after_ns"] <= (timeout_s * 1e3 + 2.1) * 1e6, \
            f"no timeout event in the bridge's log, and the watcher saw the zero {result['zero_after_ns'] / 1e6:.1f} ms late"
        return
    ages = re.search(r"the last one ([\d.]+) ms before this sample(?:, ([\d.]+) ms at the previous sample)?", event)
    print(f"the bridge: {event.strip()}")
    assert ages, event
    # no age at the previous sample: that sample came before the last command itself, so the
    # loop did not tick from then to the zero (a stop, judged below as one)
    at_zero_ms = float(ages[1])
    before_ms = float(ages[2]) if ages[2] is not None else None
    # it zeroed at the first sample past the timeout: the sample before was within it
    assert before_ms is None or before_ms <= timeout_s * 1e3 + 0.05, event
    gap_ms = at_zero_ms - (before_ms if before_ms is not None else 0.0)
    if before_ms is None or gap_ms > 2.0:
        # the bridge's loop was stopped between those two samples (it ticks every 1 ms when it
        # runs): the zero came at its first sample after the stop, which is all the bridge can
        # do; the DAQ's own watchdog is what covers a stopped bridge (test_device.py)
        pytest.skip(f"the bridge's loop was stopped for {gap_ms:.1f} ms or more right after the last "
                    f"command ({event.strip()}): it zeroed at its first sample after the stop; the time to zero is "
                    "not judged on this machine now")
    # timeout + one cycle, + up to one more for a sample that started late (not a stop)
    assert at_zero_ms <= timeout_s * 1e3 + 2.1, event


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


# ------------------------------------------- the loop opens: start-up, pauses, signals
class Probe:
    """The test's own node in the stack's domain: records every sample of joint_states,
    pose and controller_state it receives, the trajectory's and the bridge's states and
    /diagnostics, and calls the bridge's services.  Its executor spins in the main thread
    (:meth:`run`), the scenario in a worker thread."""

    def __init__(self, domain, reliable, robot="fivebar"):
        import rclpy
        from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus
        from rclpy.node import Node
        from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
        from sensor_msgs.msg import JointState
        from std_msgs.msg import Float64MultiArray, String
        from std_srvs.srv import Trigger

        from ros_plumbing import bridge_state, trajectory_state
        from ros_plumbing.cdr import JointStateReader, parse_float64_multiarray
        from ros_plumbing.node_main import make_executor

        self.rclpy = rclpy
        rclpy.init(domain_id=domain)
        self.node = Node("probe", namespace=f"/{robot}")
        self.model = load_description(robot).model
        self.lock = threading.Lock()
        self.js = []            # (stamp, q, effort, arrival: monotonic s)
        self.cstate = {}        # stamp -> controller_state words after the stamp
        self.pose = {}          # stamp -> pose payload
        self.traj = []          # (monotonic s, TrajectoryState)
        self.bridge = []        # (monotonic s, BridgeState)
        self.diag = []          # (header stamp ns, status name, level, message)
        self.goal_status = []   # goal_status documents (dicts), in order
        qos = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=20000, reliability=ReliabilityPolicy.RELIABLE
                         if reliable else ReliabilityPolicy.BEST_EFFORT)
        reader = JointStateReader(self.model.joint_names)

        def words(raw):
            data = parse_float64_multiarray(raw)[1]
            return int(data[0]) * 1_000_000_000 + int(data[1]), np.array(data[2:])

        def on_js(raw):
            stamp, q, _, effort = reader.read(raw)
            self._add(self.js, (stamp, q.copy(), effort.copy(), time.monotonic()))

        def on_cstate(raw):
            stamp, d = words(raw)
            with self.lock:
                self.cstate[stamp] = d

        def on_pose(raw):
            stamp, d = words(raw)
            with self.lock:
                self.pose[stamp] = d

        def on_diag(msg):
            stamp = msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec
            for st in msg.status:
                level = st.level[0] if isinstance(st.level, bytes) else int(st.level)
                self._add(self.diag, (stamp, st.name, level, st.message))

        self.node.create_subscription(JointState, "joint_states", on_js, qos, raw=True)
        self.node.create_subscription(Float64MultiArray, "controller_state", on_cstate, qos, raw=True)
        self.node.create_subscription(Float64MultiArray, "pose", on_pose, qos, raw=True)
        self.node.create_subscription(DiagnosticStatus, trajectory_state.TOPIC, lambda m: self._add(
            self.traj, (time.monotonic(), trajectory_state.decode(m)[0])), bridge_state.qos())
        self.node.create_subscription(DiagnosticStatus, bridge_state.TOPIC, lambda m: self._add(
            self.bridge, (time.monotonic(), bridge_state.decode(m)[0])), bridge_state.qos())
        self.node.create_subscription(DiagnosticArray, "/diagnostics", on_diag, 100)
        self.node.create_subscription(String, "goal_status", lambda m: self._add(
            self.goal_status, json.loads(m.data)), bridge_state.qos())
        self.goal_pub = self.node.create_publisher(Float64MultiArray, "goal", 10)
        from geometry_msgs.msg import PoseStamped
        self.goal_pose_pub = self.node.create_publisher(PoseStamped, "goal_pose", 10)
        self.Float64MultiArray = Float64MultiArray
        self.Trigger = Trigger
        self.clients = {s: self.node.create_client(Trigger, s) for s in ("enable", "estop", "hold")}
        self.executor = make_executor()
        self.executor.add_node(self.node)

    def _add(self, lst, item):
        with self.lock:
            lst.append(item)

    def run(self, scenario, *args):
        """scenario(*args) in a worker thread while this executor spins; re-raises its error."""
        from rclpy.task import Future
        done, result = Future(), {}

        def worker():
            try:
                result["value"] = scenario(*args)
            except BaseException as exc:      # reported in the main thread
                result["error"] = exc
            finally:
                done.set_result(True)

        threading.Thread(target=worker, daemon=True).start()
        while not done.done():
            self.executor.spin_until_future_complete(done, timeout_sec=0.1)
        if "error" in result:
            raise result["error"]
        return result.get("value")

    def close(self):
        self.node.destroy_node()
        self.rclpy.try_shutdown()

    def call(self, service, timeout=10.0):
        """A Trigger service of the bridge; its success flag (None: no answer)."""
        return wait_for(self.clients[service].call_async(self.Trigger.Request()), timeout)

    def wait(self, condition, timeout, what):
        """Poll ``condition()`` (under the lock) until true; its value, or AssertionError."""
        t0 = time.monotonic()
        while time.monotonic() - t0 < timeout:
            with self.lock:
                v = condition()
            if v:
                return v
            time.sleep(0.02)
        raise AssertionError(f"{what}: not within {timeout} s")

    def trajectory(self):
        return self.traj[-1][1] if self.traj else None

    def send_goal(self, values, status, timeout=30.0, publisher=None):
        """Publish ``values`` (a list: on goal; else the message, on ``publisher``); the
        first goal_status after it with ``status``, and the index to look from."""
        pub = publisher or self.goal_pub
        self.wait(lambda: pub.get_subscription_count() > 0, timeout, f"the trajectory's {pub.topic} subscription")
        with self.lock:
            mark = len(self.goal_status)
        pub.publish(self.Float64MultiArray(data=[float(v) for v in values]) if publisher is None else values)
        return self.goal_event(mark, status, timeout), mark

    def goal_event(self, mark, status, timeout=30.0):
        """The first goal_status document from index ``mark`` on with ``status``."""
        return self.wait(lambda: next((d for d in self.goal_status[mark:] if d["status"] == status), None),
                         timeout, f"goal_status {status}")

    def set_parameters(self, node, values: dict, timeout=30.0):
        """What ``ros2 param set`` does for several parameters at once: the node's
        set_parameters_atomically service; its SetParametersResult."""
        from rcl_interfaces.srv import SetParametersAtomically
        from rclpy.parameter import Parameter
        client = self.node.create_client(SetParametersAtomically, f"{node}/set_parameters_atomically")
        self.wait(lambda: client.service_is_ready(), timeout, f"{node}/set_parameters_atomically")
        req = SetParametersAtomically.Request(parameters=[Parameter(k, value=v).to_parameter_msg()
                                                          for k, v in values.items()])
        fut = client.call_async(req)
        self.wait(fut.done, timeout, f"the answer of {node}/set_parameters_atomically")
        return fut.result().result

    def get_parameters(self, node, *names, timeout=30.0) -> dict:
        """What ``ros2 param get`` shows: the values by name (arrays as lists)."""
        from rcl_interfaces.srv import GetParameters
        from rclpy.parameter import parameter_value_to_python
        client = self.node.create_client(GetParameters, f"{node}/get_parameters")
        self.wait(lambda: client.service_is_ready(), timeout, f"{node}/get_parameters")
        fut = client.call_async(GetParameters.Request(names=list(names)))
        self.wait(fut.done, timeout, f"the answer of {node}/get_parameters")
        values = [parameter_value_to_python(v) for v in fut.result().values]
        return {k: v if isinstance(v, (str, bool, int, float)) or v is None else list(v) for k, v in zip(names, values)}

    def newest_pose(self, after=-1):
        """(stamp, pose) of the newest pose sample, once there is one stamped after ``after``."""
        stamp = self.wait(lambda: self.pose and max(self.pose) > after and max(self.pose), 30, "a pose sample")
        with self.lock:
            return stamp, self.pose[stamp][:self.model.n].copy()

    def stamps(self):
        """Stamps of the controller_state samples received, in order."""
        with self.lock:
            return sorted(self.cstate)


def start_stack(tmp_path, domain, mode, names, controller="computed_torque", duration=2.0, params=None,
                robot="fivebar"):
    """The nodes ``names`` as processes of a bringup Stack (``stack.start(name)`` adds one)."""
    from stack_bringup.bringup import Stack

    p = {"controller": [f"controller:={controller}"], "trajectory": [f"trajectory.duration:={duration}"]}
    for k, v in (params or {}).items():
        p.setdefault(k, []).extend(v)
    stack = Stack(robot, mode, p, env(domain), str(tmp_path))
    for name in names:
        stack.start(name)
    _STARTED.extend(stack.procs.values())
    return stack


def wait_until_up(probe, stack, names, timeout=120):
    """Until each node in ``names`` is seen (its first message or diagnostics)."""
    robot = stack.robot
    seen = {"bridge": lambda: probe.js, "trajectory": lambda: probe.traj,
            "forward_kinematics": lambda: any(d[1] == f"{robot}/forward_kinematics" for d in probe.diag),
            "controller": lambda: any(d[1] == f"{robot}/controller" for d in probe.diag)}
    for name in names:
        probe.wait(lambda: seen[name]() or stack.dead(), timeout, f"{name} up")
        assert not stack.dead(), {n: stack.tail(n) for n in stack.dead()}


def inprocess_trajectory(duration, **over):
    from robot_models.trajectories import make_trajectory, with_duration
    desc = load_description("fivebar")
    return with_duration(make_trajectory(dict(desc.trajectory, **over), desc.model.n), duration)


_LAWS = {}


def law_at(name, pose_payload, internal, ref_chi, ref_chi_dot):
    """What the law gives at a measured state (FK's pose payload) for a reference, with
    the given internal state (integral / estimate; None: its initial one), as the
    controller node computes it."""
    from robot_models.control import Reference, make_controller

    c = _LAWS.get(name)
    if c is None:
        desc = _LAWS.setdefault("", load_description("fivebar"))
        c = _LAWS[name] = make_controller(name, desc.model, desc.gains_for(name), desc.chain.effort_limit)
    m = c.model
    n, mm = m.n, m.m
    c.reset()
    if internal is not None and name == "pid":
        c.z[:] = internal
    elif internal is not None and name == "adaptive":
        c.theta[:] = internal
    st = m.state_at(pose_payload[2 * n:2 * n + mm], pose_payload[2 * n + mm:2 * n + mm + n], chi=pose_payload[:n])
    return c.compute(st, Reference(ref_chi, ref_chi_dot, np.zeros(n)), 1e-3).tau


@pytest.mark.parametrize("mode, last", [("lockstep", "controller"), ("lockstep", "forward_kinematics"),
                                        ("realtime", "controller")])
def test_worst_start_order_holds_the_robot_until_the_loop_is_closed(tmp_path, mode, last):
    """One node started 2 s after the three others are up (and then its own start-up:
    imports, kernels; 5 s and more in all): nothing moves the robot until the bridge applies the controller's
    commands, the path starts at a sample whose command is applied, and the run then
    tracks normally - in lockstep exactly the in-process simulation."""
    domain = 60 + ["controller", "forward_kinematics"].index(last) + (2 if mode == "realtime" else 0)
    duration = 1.0
    others = [n for n in ("bridge", "trajectory", "forward_kinematics", "controller") if n != last]
    probe = Probe(domain, reliable=mode == "lockstep")
    stack = start_stack(tmp_path, domain, mode, others, duration=duration)

    def scenario():
        wait_until_up(probe, stack, others)
        time.sleep(2.0)                   # the others have waited, and wait on for its start-up
        stack.start(last)
        _STARTED.append(stack.procs[last])
        st = probe.wait(lambda: probe.trajectory() if probe.trajectory() and probe.trajectory().started
                        else None, 120, "the trajectory starting")
        t0 = st.t0_ns
        probe.wait(lambda: probe.cstate and max(probe.cstate) >= t0 + int(duration * 1e9), 120,
                   "the run completing")
        return t0

    try:
        t0 = probe.run(scenario)
    finally:
        probe.close()
        codes = stack.stop()
    # (a node that did not stop printed its threads' stacks 8 s after SIGINT: node_main.STOP_DUMP_S)
    logs = {n: stack.tail(n, 30 if codes.get(n) == 0 else 150) for n in stack.procs}
    assert set(codes.values()) == {0}, (codes, logs)
    js = sorted(probe.js, key=lambda x: x[0])
    q0 = js[0][1]
    held = [(s, q, e) for s, q, e, _ in js if s < t0 or s == 0]
    drift = max(float(np.abs(q - q0).max()) for _, q, _ in held)
    n = probe.model.n
    if mode == "lockstep":
        # the bridge held the plant at sample 0, publishing it again and again, until the
        # command of sample 0 came: the path starts there, and the run is the in-process
        # simulation's, effort for effort (the effort of joint_states(k + 1) is the one applied
        # over sample k)
        assert t0 == 0 and len(held) >= 2 and drift == 0.0 and all(np.all(e == 0) for _, _, e in held)
        desc = load_description("fivebar")
        ctrl, traj, kw = build_run(desc, "computed_torque", duration, True, 0)
        ref = run_closed_loop(desc.model, ctrl, traj, **kw).tau_applied
        applied = {s // 1_000_000 - 1: e for s, _, e, _ in js if s > 0}
        got = [k for k in range(len(ref)) if k in applied]
        assert len(got) > 0.9 * len(ref), f"only {len(got)} of {len(ref)} samples received"
        np.testing.assert_allclose(np.array([applied[k] for k in got]), ref[got], rtol=0, atol=1e-12)
    else:
        # realtime: the start pose is held (not a count moved here) until the bridge has
        # reported the loop closed, and the path starts after that
        closed = min(b.applied_ns for _, b in probe.bridge if b.closed)
        arrivals = [a for a, _ in probe.bridge]
        gap = float(np.max(np.diff(arrivals))) if len(arrivals) > 1 else float("inf")
        if t0 <= closed and gap > 0.2:
            # the bridge sends its state every 20 ms: this probe (normal priority, this process)
            # missed it for longer than the hold, so it cannot say when the loop closed
            pytest.skip(f"the probe received no bridge_state for {gap:.2f} s (it saw the loop closed "
                        f"{(closed - t0) / 1e6:.0f} ms after the path started): not judged on this VM now")
        assert t0 > closed and drift < 2e-3, (t0 - closed, drift)
        rows = [probe.cstate[s] for s in probe.stamps() if t0 <= s <= t0 + int(duration * 1e9)]
        # the probe (this test process, normal priority beside four FIFO processes) takes the
        # best-effort controller_state as the CPU lets it; the run's own figures are the
        # bringup's tests'. With less than a tenth of the run (seen once in CI: none at all)
        # the tracking is not judged here; what protects the robot was asserted above.
        if len(rows) < 0.1 * duration * 1000:
            pytest.skip(f"the probe received {len(rows)} controller_state samples of the run's "
                        f"{int(duration * 1000)}: the start was held and the loop closed first (asserted); "
                        f"tracking not judged")
        err_mm = 1e3 * np.array([np.linalg.norm(r[:n]) for r in rows])
        rms = float(np.sqrt(np.mean(err_mm ** 2)))
        ref = inprocess("fivebar", "computed_torque", duration, 1)
        st = probe.trajectory()
        # a loaded machine may open the loop (bridge timeout): then the figure is not the
        # experiment's, but the path must still never have been far from the robot
        if st.pauses == 0:
            assert rms == pytest.approx(ref["rms_error_mm"], rel=0.3)
        assert float(err_mm.max()) < 3.0, (rms, st)
    print(f"{mode}, {last} last: path started at {t0} ns, {len(held)} samples held before "
          f"(joint drift {drift:.2e} rad)")


def test_pause_and_rejoin_ask_for_no_jump_with_any_law(tmp_path):
    """Lockstep, one bridge, FK and trajectory; the seven laws in turn, each in a fresh
    controller process.  Each law resumes twice: when it replaces the previous one (the
    bridge timed out meanwhile) and after an e-stop and enable.  The first efforts after a
    resume are what the law gives at the measured state with a zero-error reference (the
    trajectory paused and rejoins from where the robot is); PID's integral and the
    adaptive estimate stand still while the bridge is e-stopped."""
    from robot_models.control import CONTROLLER_ORDER

    domain, n, ms = 64, 2, 1_000_000
    probe = Probe(domain, reliable=True)
    stack = start_stack(tmp_path, domain, "lockstep", ["bridge", "forward_kinematics", "trajectory"],
                        duration=60.0, params={"bridge": ["lockstep_timeout:=0.2"],
                                               "trajectory": ["trajectory.kappa:=100.0"]})
    found = {}

    def newest():
        return max(probe.cstate) if probe.cstate else -1

    def first_bridge_state(after, cond):
        return next((b for _, b in probe.bridge[after:] if cond(b)), None)

    last_of_previous = [-1]       # the newest sample the previous law computed

    def one_law(law):
        stack.params["controller"] = [f"controller:={law}"]
        before = last_of_previous[0]
        stack.start("controller")
        _STARTED.append(stack.procs["controller"])
        # the first law at speed on the path, the others during their rejoin
        probe.wait(lambda: newest() > before + 100 * ms and probe.trajectory().state in ("running", "rejoining")
                   and (before >= 0 or probe.trajectory().path_time > 0.4), 120, f"{law} driving")
        ev = {"swap": min(s for s in probe.stamps() if s > before) if before >= 0 else None}
        mark = len(probe.bridge)
        assert probe.call("estop")
        estop = probe.wait(lambda: first_bridge_state(mark, lambda b: b.state == "estop"), 10, "estop state")
        paused = probe.wait(lambda: next((t for _, t in probe.traj[::-1] if t.state == "paused"), None), 30,
                            f"{law}: paused on e-stop")
        probe.wait(lambda: newest() > estop.sample * ms + 150 * ms, 30, f"{law}: samples during the e-stop")
        mark = len(probe.bridge)
        assert probe.call("enable")
        en = probe.wait(lambda: first_bridge_state(mark, lambda b: b.epoch > estop.epoch), 10, "enabled")
        probe.wait(lambda: probe.trajectory().state == "rejoining" and newest() > en.accept_from_ns + 50 * ms,
                   60, f"{law}: rejoining after enable")
        ev.update(estop=estop.sample * ms, enable=en.accept_from_ns, paused_at=paused.path_time)
        proc = stack.procs["controller"]
        proc.send_signal(signal.SIGINT)
        ev["exit"] = proc.wait(20)
        time.sleep(0.3)               # its last messages through this executor
        last_of_previous[0] = newest()
        found[law] = ev

    try:
        probe.run(wait_until_up, probe, stack, ["bridge", "trajectory"])
        for law in CONTROLLER_ORDER:
            probe.run(one_law, law)
    finally:
        probe.close()
        codes = stack.stop()
    assert set(codes.values()) == {0}, codes
    cs, pose = probe.cstate, probe.pose
    traj = inprocess_trajectory(60.0, kappa=100.0)
    report, jumps = [], []
    for law, ev in found.items():
        assert ev["exit"] == 0, (law, ev)
        for what in ("swap", "enable"):
            k0 = ev[what]
            if k0 is None:
                continue
            worst, judged = 0.0, 0
            for s in range(k0, k0 + 20 * ms, ms):
                first = what == "swap" and s == k0
                if s not in cs or s not in pose or (not first and s - ms not in cs):
                    continue        # a sample the probe missed (a reliable keep-last-1 writer, CI's load)
                judged += 1
                # the internal state the law started this step with (a new process: its initial one)
                internal = None if first else cs[s - ms][5 * n:]
                internal = internal if internal is not None and internal.size else None
                p = pose[s]
                expected = law_at(law, p, internal, p[:n], p[n:2 * n])
                worst = max(worst, float(np.abs(cs[s][2 * n:3 * n] - expected).max()))
                if what == "enable":
                    # had the path clock run on through the e-stop, as it did before
                    chi, chi_dot, _ = traj.sample(ev["paused_at"] + (s - ev["estop"]) * 1e-9)
                    jumps.append(float(np.abs(law_at(law, p, internal, chi, chi_dot)).max()))
            assert judged >= 10, f"{law} {what}: only {judged} of the first 20 samples received"
            report.append((law, what, worst))
        if law in ("pid", "adaptive"):
            frozen = [cs[s][5 * n:] for s in sorted(cs) if ev["estop"] + 50 * ms <= s < ev["enable"]]
            assert len(frozen) > 50 and all(np.array_equal(f, frozen[0]) for f in frozen), law
    print("largest |effort - law at the measured state, zero-error reference| over the first 20 samples "
          f"after each resume [N*m]: {[(a, b, round(c, 4)) for a, b, c in report]}; without the pause, "
          f"at least {min(jumps):.3f}")
    # 10 % of the actuators' 1 N*m: the lag of the follow reference behind a coasting robot
    # (one sample, filtered velocity); the path clock running on through the e-stop would ask more
    assert all(c < 0.1 for _, _, c in report), report
    assert min(jumps) > 0.1


def test_a_stalled_or_killed_node_is_reported_and_the_path_waits(tmp_path):
    """Realtime.  The controller stalls for 0.3 s (SIGSTOP, what a VM pause does): the
    bridge times out, the trajectory pauses and rejoins from the measured pose, so the
    tracking error stays small.  Then the forward-kinematics node is killed: within a
    second the controller reports its pose input as ERROR and the trajectory is paused;
    then the bridge is killed: the trajectory and the controller report joint_states /
    bridge_state.  Each says it once in its log; both exit 0 on SIGINT."""
    domain = 66
    probe = Probe(domain, reliable=False)
    stack = start_stack(tmp_path, domain, "realtime", ["bridge", "forward_kinematics", "trajectory", "controller"],
                        duration=30.0)
    got = {}

    def report(name, after_ns, level, *words):
        """The first /diagnostics status of ``name`` stamped after ``after_ns`` at ``level`` or
        worse naming all ``words``; (its delay after after_ns in s, message)."""
        def find():
            for stamp, nm, lv, msg in probe.diag:
                if nm == f"fivebar/{name}" and stamp > after_ns and lv >= level and all(w in msg for w in words):
                    return (stamp - after_ns) * 1e-9, msg
        return probe.wait(find, 10, f"{name} reporting {words}")

    def scenario():
        probe.wait(lambda: probe.trajectory() and probe.trajectory().state == "running"
                   and probe.trajectory().path_time > 1.0, 120, "running at speed")
        ctrl = stack.procs["controller"]
        os.kill(ctrl.pid, signal.SIGSTOP)
        t_stop = time.time_ns()
        time.sleep(0.3)
        os.kill(ctrl.pid, signal.SIGCONT)
        probe.wait(lambda: probe.trajectory().pauses >= 1 and probe.trajectory().state == "running", 30,
                   "rejoined after the stall")
        got["stall"] = t_stop
        t_kill = time.time_ns()
        stack.procs["forward_kinematics"].kill()
        got["pose"] = report("controller", t_kill, 2, "pose", "stale")
        got["paused"] = report("trajectory", t_kill, 1, "paused", "timeout")
        t_kill = time.time_ns()
        stack.procs["bridge"].kill()
        got["joint_states"] = report("trajectory", t_kill, 2, "joint_states", "stale")
        got["bridge_state"] = report("controller", t_kill, 2, "bridge_state", "stale")

    try:
        probe.run(scenario)
    finally:
        probe.close()
        codes = stack.stop()
    assert codes["controller"] == 0 and codes["trajectory"] == 0, codes
    n = probe.model.n
    # after the stall: the path waited for the robot (without the pause it would be 12 mm ahead)
    err = [float(np.linalg.norm(d[:n])) for s, d in probe.cstate.items() if s > got["stall"]
           and s < got["stall"] + int(2e9)]
    print(f"largest tracking error in the 2 s after a 0.3 s controller stall: {1e3 * max(err):.3f} mm; "
          "reported after a kill: " + ", ".join(f"{k} {v[0] * 1e3:.0f} ms" for k, v in got.items() if k != "stall"))
    assert max(err) < 2e-3
    for what in ("pose", "paused", "joint_states", "bridge_state"):
        assert got[what][0] < 1.0, got
    ctrl_log = open(stack.logs["controller"], encoding="utf-8").read()
    assert ctrl_log.count("pose: stale") == 1 and ctrl_log.count("bridge_state: stale") == 1, ctrl_log[-2000:]


def _catches_sigterm(pid) -> bool:
    """Whether the process has a handler for SIGTERM (Python's default has none: ours, installed
    as a node's first statement, before its imports)."""
    try:
        with open(f"/proc/{pid}/status", encoding="ascii") as fh:
            caught = next(int(line.split()[1], 16) for line in fh if line.startswith("SigCgt:"))
    except (OSError, StopIteration):
        return False
    return bool(caught & (1 << (signal.SIGTERM - 1)))


@pytest.mark.parametrize("sig, when", [(signal.SIGTERM, "running"), (signal.SIGINT, "starting")])
def test_a_signal_to_the_process_group_stops_every_node_with_exit_code_0(sig, when):
    """What Ctrl-C (SIGINT) or a stop (SIGTERM) of ``ros2 launch`` does: the signal goes to
    every node of the process group at once, wherever each one is - spinning, or still in
    its imports and its kernels' compilation.  Every node exits 0, none aborts."""
    domain = 67 + (sig == signal.SIGTERM)
    mods = ("hw_bridge.bridge_node", "pose_control.forward_kinematics_node", "pose_control.trajectory_node",
            "pose_control.controller_node")
    procs = [start(mods[0], domain, "mode:=realtime", group=0)]
    procs += [start(m, domain, "mode:=realtime", group=procs[0].pid) for m in mods[1:]]
    if when == "running":
        probe = Probe(domain, reliable=False)
        try:
            probe.run(probe.wait, lambda: probe.trajectory() and probe.trajectory().state == "running", 120,
                      "the path running")
        finally:
            probe.close()
    else:
        t0 = time.monotonic()
        while not all(_catches_sigterm(p.pid) for p in procs) and time.monotonic() - t0 < 30:
            time.sleep(0.01)
        assert all(p.poll() is None for p in procs), "a node ended before the signal"
    os.killpg(procs[0].pid, sig)
    codes = []
    for p in procs:
        try:
            codes.append(p.wait(60))
        except subprocess.TimeoutExpired:
            codes.append("did not stop")
    outs = {m: output(p) for m, p in zip(mods, procs)}
    assert codes == [0, 0, 0, 0], (codes, outs)
    for m, out in outs.items():
        assert not any(w in out for w in ("Traceback", "terminate called", "Fatal Python")), (m, out)


# ------------------------------------------------------------------ goals at run time
NODES4 = ["bridge", "forward_kinematics", "trajectory", "controller"]


def holding_stack(tmp_path, domain, robot, start):
    """Lockstep stack whose path holds ``start`` (a point-to-point move onto itself), the
    probe, and a wait until the trajectory has finished that path (it holds the pose)."""
    pose = "[" + ", ".join(repr(float(v)) for v in start) + "]"
    params = {"trajectory": ["trajectory.kind:=point_to_point", f"trajectory.start:={pose}",
                             f"trajectory.goal:={pose}", "trajectory.move_time:=0.05"]}
    probe = Probe(domain, reliable=True, robot=robot)
    stack = start_stack(tmp_path, domain, "lockstep", NODES4, duration=0.05, params=params, robot=robot)
    return probe, stack


def wait_holding(probe, stack, state="finished"):
    wait_until_up(probe, stack, NODES4)
    probe.wait(lambda: probe.trajectory() and probe.trajectory().state == state, 120, f"trajectory {state}")


def run_and_stop(probe, stack, scenario):
    """The scenario with the probe spinning; then every node is stopped and must exit 0."""
    try:
        probe.run(scenario)
    finally:
        probe.close()
        codes = stack.stop()
    assert set(codes.values()) == {0}, (codes, {n: stack.tail(n, 30 if codes.get(n) == 0 else 150) for n in stack.procs})


def settled_pose(probe, samples=300):
    """The measured pose ``samples`` samples after now (sample time, not wall time)."""
    stamp, _ = probe.newest_pose()
    return probe.newest_pose(after=stamp + samples * 1_000_000)


def friction_deadband(chi, robot="fivebar") -> np.ndarray:
    """Per pose coordinate, the largest error at which computed torque (the description's
    kp) at rest still loses to the plant's Coulomb friction: (kp Ms)^-1 J_A^-T fc, fc the
    larger of the two directions' coefficients, over every combination of signs, at ``chi``."""
    import itertools
    desc = load_description(robot)
    m, kp = desc.model, np.asarray(desc.gains_for("computed_torque")["kp"], dtype=float)
    st = m.state_from_pose(np.asarray(chi, dtype=float), np.zeros(m.n))
    fc = np.maximum(m.params.fc_pos, m.params.fc_neg)
    return np.max([np.abs(np.linalg.solve(kp * st.Ms, st.J_A_inv.T @ (np.array(signs) * fc)))
                   for signs in itertools.product((-1, 1), repeat=m.n)], axis=0)


def test_goals_on_the_fivebar_are_refused_or_reached_and_hold_stops_a_moving_goal(tmp_path):
    """Lockstep five-bar holding its start (0, 0.127).  A goal of the wrong length, one
    outside the workspace and one with too short a move time are refused with the reason,
    and the robot does not move; a reachable goal is accepted, reached and held (the
    measured pose within computed torque's Coulomb-friction deadband of it); a slow goal is
    stopped half way by the hold service, where hold said it would stop; a goal paused by an e-stop rejoins its motion
    after enable and is reached."""
    domain, start = 61, (0.0, 0.127)
    probe, stack = holding_stack(tmp_path, domain, "fivebar", start)
    got = {}

    def scenario():
        wait_holding(probe, stack)
        _, before = settled_pose(probe, 10)
        got["length"], _ = probe.send_goal([0.01], "refused")
        got["outside"], _ = probe.send_goal([0.0, 0.5], "refused")
        got["short"], _ = probe.send_goal([0.03, 0.14, 0.1], "refused")
        got["nan"], _ = probe.send_goal([float("nan"), 0.14], "refused")
        _, after = settled_pose(probe)
        got["held"] = float(np.abs(after - before).max())
        got["state_after_refusals"] = probe.trajectory().state
        got["accepted"], mark = probe.send_goal([0.03, 0.14], "accepted")
        got["reached"] = probe.goal_event(mark, "reached")
        _, got["at_goal"] = settled_pose(probe)
        got["state_at_goal"] = probe.wait(lambda: probe.trajectory().state == "at_goal" and "at_goal", 10,
                                          "at_goal state")
        # a slow goal, stopped half way (after 1 s of its 2 s, at its fastest) by hold
        slow, mark = probe.send_goal([-0.01, 0.12, 2.0], "accepted")
        s0, _ = probe.newest_pose()
        probe.newest_pose(after=s0 + 1_000_000_000)
        with probe.lock:
            mark = len(probe.goal_status)
        fut = probe.clients["hold"].call_async(probe.Trigger.Request())
        probe.wait(fut.done, 10, "the hold service's answer")
        got["hold"] = fut.result()
        got["cancelled"] = probe.goal_event(mark, "cancelled")
        hold = probe.goal_event(mark, "accepted", 10)
        got["hold_reached"] = probe.goal_event(mark, "reached")
        got["hold_goal"] = hold
        _, got["stopped"] = settled_pose(probe)
        # a pause during a goal's motion (e-stop, enable): the motion rejoins and is reached
        _, mark = probe.send_goal([0.03, 0.14, 1.0], "accepted")
        s0, _ = probe.newest_pose()
        probe.newest_pose(after=s0 + 300_000_000)
        with probe.lock:
            t_mark = len(probe.traj)
        assert probe.call("estop")
        probe.wait(lambda: any(st.state == "paused" for _, st in probe.traj[t_mark:]), 10, "the goal paused")
        assert probe.call("enable")
        got["after_pause"] = probe.goal_event(mark, "reached", 60)
        # goal_status says reached before trajectory_state says at_goal (both from one call)
        probe.wait(lambda: any(st.state == "at_goal" for _, st in probe.traj[t_mark:]), 10, "at_goal after the pause")
        got["pause_states"] = [st.state for _, st in probe.traj[t_mark:]]
        _, got["at_goal_after_pause"] = settled_pose(probe)

    run_and_stop(probe, stack, scenario)
    assert "goal has 1 values: expected 2 (the pose x, y)" in got["length"]["reason"], got["length"]
    assert got["outside"]["reason"].startswith("goal: the planned motion of "), got["outside"]
    assert "fails the workspace/joint limit/singularity check at t = " in got["outside"]["reason"]
    assert got["nan"]["reason"] == "goal: x not finite" and got["nan"]["goal"] == [None, 0.14], got["nan"]
    assert "too short: " in got["short"]["reason"] and "shortest within the limits is" in got["short"]["reason"]
    # refused goals leave the robot where it was: it holds its start (at rest, no command changed)
    assert got["held"] < 1e-6 and got["state_after_refusals"] == "finished", got
    acc = got["accepted"]
    assert acc["goal"] == [0.03, 0.14] and 0 < acc["move_time"] < 2.0 and acc["goal_id"] == got["reached"]["goal_id"]
    # at rest the plant's Coulomb friction holds the robot wherever the law's pull is
    # weaker: the error left is within that deadband (0.62 mm here), and not zero
    err = np.abs(got["at_goal"] - np.array([0.03, 0.14]))
    assert np.all(err < friction_deadband([0.03, 0.14])), (err, got["at_goal"])
    ok, msg = got["hold"].success, got["hold"].message
    assert ok and msg.startswith("stopping at "), msg
    stop_at = np.array(got["hold_goal"]["goal"])
    assert got["cancelled"]["goal_id"] == got["hold_goal"]["goal_id"] - 1
    # the stop is on the way, near the middle (it brakes from the fastest point of the move),
    # and the braking takes a while: the robot was moving
    assert 0.0 < stop_at[0] < 0.02 and 0.125 < stop_at[1] < 0.135, stop_at
    assert got["hold_goal"]["move_time"] > 0.05, got["hold_goal"]
    assert np.all(np.abs(got["stopped"] - stop_at) < friction_deadband(stop_at)), (got["stopped"], stop_at)
    states = got["pause_states"]
    assert states.index("paused") < states.index("rejoining") < states.index("at_goal"), states
    assert np.all(np.abs(got["at_goal_after_pause"] - [0.03, 0.14]) < friction_deadband([0.03, 0.14]))
    print(f"goal (0.03, 0.14) planned in {acc['move_time']:.3f} s, held {1e3 * err} mm from it "
          f"(deadband {1e3 * friction_deadband([0.03, 0.14])} mm); "
          f"hold stopped at {stop_at.tolist()} in {got['hold_goal']['move_time']:.3f} s; refusals: "
          + " | ".join(got[k]["reason"] for k in ("length", "outside", "short")))


def test_a_goal_pose_reaches_the_hexapod_in_its_zyx_angles(tmp_path):
    """Lockstep Hexapod holding its home pose: a geometry_msgs/PoseStamped on goal_pose
    (position and a quaternion, as RViz sends it) becomes the pose vector (x, y, z and the
    ZYX angles lambda, mu, nu of robot_models.hexapod), is planned within motion_limits,
    reached and held within computed torque's friction deadband of it."""
    from geometry_msgs.msg import PoseStamped

    from pose_control.markers import quaternion
    from robot_models.hexapod.kinematics import _rot_zyx

    domain, home = 62, (0.0, 0.0, 0.42526299525972067, 0.0, 0.0, 0.0)
    goal = np.array([0.005, -0.004, 0.43, 0.0, 0.02, -0.01])
    probe, stack = holding_stack(tmp_path, domain, "hexapod", home)
    msg = PoseStamped()
    msg.header.frame_id = "base"
    msg.pose.position.x, msg.pose.position.y, msg.pose.position.z = goal[:3]
    o = msg.pose.orientation
    o.x, o.y, o.z, o.w = quaternion(_rot_zyx(*goal[3:]))
    got = {}

    def scenario():
        wait_holding(probe, stack)
        got["accepted"], mark = probe.send_goal(msg, "accepted", publisher=probe.goal_pose_pub)
        got["reached"] = probe.goal_event(mark, "reached", 60)
        _, got["at_goal"] = settled_pose(probe)

    run_and_stop(probe, stack, scenario)
    np.testing.assert_allclose(got["accepted"]["goal"], goal, atol=1e-12)
    err = np.abs(got["at_goal"] - goal)
    band = friction_deadband(goal, "hexapod")
    print(f"Hexapod goal planned in {got['accepted']['move_time']:.3f} s; held {err} from it (deadband {band})")
    assert np.all(err < band), (err, band)


def references(cstate: dict, n: int):
    """(stamps, chi_d, steps) of the controller_state samples received: the references in
    stamp order and, per coordinate, the largest change per sample between successive
    received samples (a sample the probe missed, rare under load, spreads its neighbours'
    change over two samples)."""
    stamps = np.array(sorted(cstate))
    chi_d = np.array([cstate[s][4 * n:5 * n] for s in stamps])
    per = np.diff(stamps)[:, None] / 1_000_000
    return stamps.tolist(), chi_d, (np.abs(np.diff(chi_d, axis=0)) / per).max(axis=0)


def test_a_live_trajectory_change_moves_to_the_new_path_and_runs_it_and_a_refused_one_changes_nothing(tmp_path):
    """Lockstep five-bar holding a goal, (0.01, 0.13), after a point-to-point path.  Changes
    of trajectory.* through set_parameters_atomically, as ``ros2 param set`` sends them: a
    circle that leaves the workspace, a radius for the point-to-point path (not one of its
    fields) and an unknown kind are refused with the reason, the parameters and the robot
    stay as they were; ``kind: circle, duration: 1`` is accepted: a planned move to the
    circle's start (within motion_limits, continuous), then the description's circle,
    reference for reference the in-process one from the sample goal_status names, tracked;
    ``ros2 param get`` shows the circle's values."""
    from robot_models.trajectories import make_trajectory

    domain, start, node = 65, (0.0, 0.127), "/fivebar/trajectory"
    desc = load_description("fivebar")
    n, lim = desc.model.n, desc.motion_limits
    probe, stack = holding_stack(tmp_path, domain, "fivebar", start)
    names = ("trajectory.kind", "trajectory.radius", "trajectory.duration", "trajectory.start",
             "trajectory.goal", "trajectory.move_time")
    got = {}

    def change(values, status):
        with probe.lock:
            mark = len(probe.goal_status)
        result = probe.set_parameters(node, values)
        return result, probe.goal_event(mark, status)

    def scenario():
        wait_holding(probe, stack)
        _, mark = probe.send_goal([0.01, 0.13], "accepted")
        probe.goal_event(mark, "reached")
        got["before"] = probe.get_parameters(node, *names)
        with probe.lock:
            got["refusals_from"] = max(probe.cstate)
        got["outside"] = change({"trajectory.kind": "circle", "trajectory.radius": 0.12,
                                 "trajectory.center": [0.12, 0.127]}, "refused")
        got["field"] = change({"trajectory.radius": 0.05}, "refused")
        got["kind"] = probe.set_parameters(node, {"trajectory.kind": "foo"})
        got["after_refusals"] = probe.get_parameters(node, *names)
        settled_pose(probe, 100)
        with probe.lock:
            got["from"] = max(probe.cstate)
            got["held"] = [d[4 * n:5 * n].tolist() for s, d in sorted(probe.cstate.items())
                           if got["refusals_from"] <= s <= got["from"]]
        got["accepted"] = change({"trajectory.kind": "circle", "trajectory.duration": 1.0}, "accepted")
        with probe.lock:
            mark = len(probe.goal_status)
        got["started"] = probe.goal_event(mark - 1, "reached", 60)
        probe.wait(lambda: probe.trajectory().state == "finished" and probe.cstate
                   and max(probe.cstate) >= got["started"]["path_start_ns"] + 1_100_000_000, 120,
                   "the circle finished")
        got["after"] = probe.get_parameters(node, *names, "trajectory.center")
        with probe.lock:
            got["cstate"] = {s: d.copy() for s, d in probe.cstate.items() if s >= got["from"]}

    run_and_stop(probe, stack, scenario)
    assert got["before"]["trajectory.kind"] == "point_to_point", got["before"]
    res, ev = got["outside"]
    assert not res.successful and res.reason == ev["reason"], (res, ev)
    assert res.reason.startswith("new path: trajectory: t = ") and ("workspace" in res.reason or "reach" in res.reason
                                                                    or "singular" in res.reason), res.reason
    res, ev = got["field"]
    assert not res.successful and "radius" in res.reason, res.reason
    assert not got["kind"].successful and "foo" in got["kind"].reason, got["kind"].reason
    assert repr(got["after_refusals"]) == repr(got["before"]), (got["after_refusals"], got["before"])   # NaN
    # the reference held the goal, exactly, from before the refusals to after them
    assert len(got["held"]) > 100 and all(c == [0.01, 0.13] for c in got["held"]), got["held"][:3]
    res, ev = got["accepted"]
    assert res.successful, res.reason
    assert ev["goal"] == [0.0, 0.127] and ev["move_time"] > 0, ev
    after = got["after"]
    assert after["trajectory.kind"] == "circle" and after["trajectory.duration"] == 1.0, after
    assert after["trajectory.radius"] == 0.04 and after["trajectory.start"] == [] and after["trajectory.center"] == []
    assert math.isnan(after["trajectory.move_time"]), after
    # the references: continuous from the held pose through the move onto the circle
    stamps, chi_d, steps = references(got["cstate"], n)
    assert np.all(steps <= lim.velocity * 1e-3 * 1.001), steps
    s0 = got["started"]["path_start_ns"]
    circle = make_trajectory(dict(desc.trajectory, duration=1.0), n)
    run = [(s, c) for s, c in zip(stamps, chi_d) if s0 <= s <= s0 + 1_000_000_000]
    assert len(run) > 0.9 * 1001, f"only {len(run)} of the circle's 1001 samples received"
    want = np.array([circle.sample((s - s0) * 1e-9)[0] for s, _ in run])
    np.testing.assert_allclose(np.array([c for _, c in run]), want, rtol=0, atol=1e-12)
    e = np.array([got["cstate"][s][:n] for s in stamps])
    move_s = (s0 - stamps[0]) * 1e-9
    print(f"refused: {got['outside'][0].reason} | {got['field'][0].reason} | {got['kind'].reason}; move to the "
          f"circle's start {ev['move_time']:.3f} s (from the change to the path {move_s:.3f} s), largest reference "
          f"step {steps * 1e3} mm, largest tracking error {np.abs(e).max(axis=0) * 1e3} mm")
    assert np.abs(e).max() < 2e-3, np.abs(e).max(axis=0)


def test_the_hexapod_takes_its_experiment_again_live_after_a_goal(tmp_path):
    """Lockstep Hexapod holding a goal off its home pose after a point-to-point path:
    ``trajectory.kind: ramped_harmonic, trajectory.duration: 2`` (the description's
    experiment, shortened) is accepted; the robot moves back to the experiment's start
    (home) and runs it, reference for reference the in-process one from the sample
    goal_status names, continuous in between, tracked within 1 mm / 1 mrad."""
    from robot_models.trajectories import make_trajectory

    domain, node = 63, "/hexapod/trajectory"
    home = (0.0, 0.0, 0.42526299525972067, 0.0, 0.0, 0.0)
    desc = load_description("hexapod")
    n, lim = desc.model.n, desc.motion_limits
    probe, stack = holding_stack(tmp_path, domain, "hexapod", home)
    got = {}

    def scenario():
        wait_holding(probe, stack)
        _, mark = probe.send_goal([0.004, -0.003, 0.43, 0.01, 0.0, -0.01], "accepted")
        probe.goal_event(mark, "reached", 60)
        with probe.lock:
            got["from"], mark = max(probe.cstate), len(probe.goal_status)
        got["result"] = probe.set_parameters(node, {"trajectory.kind": "ramped_harmonic",
                                                    "trajectory.duration": 2.0})
        got["accepted"] = probe.goal_event(mark, "accepted")
        got["started"] = probe.goal_event(mark, "reached", 60)
        end = got["started"]["path_start_ns"] + 2_000_000_000
        probe.wait(lambda: probe.cstate and max(probe.cstate) >= end, 120, "the experiment run")
        got["kind"] = probe.get_parameters(node, "trajectory.kind", "trajectory.kappa")
        with probe.lock:
            got["cstate"] = {s: d.copy() for s, d in probe.cstate.items() if got["from"] <= s <= end}

    run_and_stop(probe, stack, scenario)
    assert got["result"].successful, got["result"].reason
    assert got["accepted"]["goal"] == list(home), got["accepted"]
    assert got["kind"] == {"trajectory.kind": "ramped_harmonic", "trajectory.kappa": desc.trajectory["kappa"]}
    stamps, chi_d, steps = references(got["cstate"], n)
    path = make_trajectory(dict(desc.trajectory, duration=2.0), n)
    # per sample, no coordinate moves faster than the move's limit or the experiment's peak
    peak = np.abs(np.array([path.sample(k * 1e-3)[1] for k in range(2001)])).max(axis=0)
    assert np.all(steps <= np.maximum(lim.velocity, peak) * 1e-3 * 1.001), (steps, peak)
    s0 = got["started"]["path_start_ns"]
    run = [(s, c) for s, c in zip(stamps, chi_d) if s >= s0]
    assert len(run) > 0.9 * 2001, f"only {len(run)} of the experiment's 2001 samples received"
    np.testing.assert_allclose(np.array([c for _, c in run]),
                               np.array([path.sample((s - s0) * 1e-9)[0] for s, _ in run]), rtol=0, atol=1e-12)
    e = np.abs(np.array([got["cstate"][s][:n] for s in stamps])).max(axis=0)
    print(f"Hexapod: back to its experiment's start in {got['accepted']['move_time']:.3f} s, then the experiment; "
          f"largest reference step {steps}, largest tracking error {e}")
    assert np.all(e < 1e-3), e
