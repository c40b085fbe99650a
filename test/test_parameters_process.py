"""Parameters as a user meets them: the launch files' arguments, a trajectory kind without
its fields, and ``ros2 param set`` on a running node.

* The launch description (stack_bringup.launch_description) evaluated as ``ros2 launch``
  does, with stand-ins for launch / launch_ros (not on PyPI): the controller's parameter
  files, in the order launch_ros passes them, give the law of the ``controller:=``
  argument (rcl's own resolution in this process; the controller node as a process
  for the five-bar, its log and its ``controller`` parameter).
* ``trajectory.kind:=point_to_point`` without start / move_time: exit code 2 and a
  message naming the node and the missing fields.
* A running controller takes changes of its gains and law (the SetParameters service,
  as ``ros2 param set`` calls it) and refuses a bad one with the reason; it and forward
  kinematics refuse every change of a start-up-only parameter with the reason, and keep
  their values.

The children inherit ROS_DOMAIN_ID and ROS_AUTOMATIC_DISCOVERY_RANGE=LOCALHOST (root conftest.py).
"""
import os
import signal
import subprocess
import sys
import tempfile
import time
import types
from pathlib import Path
from unittest import mock

import pytest
import yaml

rclpy = pytest.importorskip("rclpy")
from rcl_interfaces.srv import GetParameters, SetParameters  # noqa: E402
from rclpy.executors import SingleThreadedExecutor  # noqa: E402
from rclpy.parameter import Parameter, parameter_value_to_python  # noqa: E402

from ros_plumbing.parameters import start_up_only_reason  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
ROBOTS = {"fivebar": "fivebar_control", "hexapod": "hexapod_control"}


# ------------------------------------------------------------ the launch description
class _LaunchConfiguration:
    def __init__(self, name):
        self.name = name


class _Entity:
    def __init__(self, *args, **kwargs):
        self.args, self.kwargs = args, kwargs


def evaluate_launch(robot: str, arguments: dict, tmp: Path) -> dict:
    """``ros2 launch <robot>_control sim.launch.py <arguments>`` as far as the nodes' command
    lines go: {executable: [ros args]}.  launch_ros passes a node's ``parameters`` in order,
    a file as ``--params-file`` and a dict as a file of its own under ``/**`` (so a
    node-specific entry of the package YAML wins over a launch argument)."""
    launch = types.SimpleNamespace(LaunchDescription=lambda entities: entities)
    actions = types.SimpleNamespace(DeclareLaunchArgument=_Entity)
    subst = types.SimpleNamespace(LaunchConfiguration=_LaunchConfiguration)
    ros_actions = types.SimpleNamespace(Node=_Entity)
    fake = {"launch": launch, "launch.actions": actions, "launch.substitutions": subst,
            "launch_ros": types.SimpleNamespace(actions=ros_actions), "launch_ros.actions": ros_actions}
    from stack_bringup.launch_description import stack_launch_description
    package_yaml = ROOT / "src" / ROBOTS[robot] / "config" / f"{robot}.yaml"
    with mock.patch.dict(sys.modules, fake):
        entities = stack_launch_description(robot, ROBOTS[robot], "sim", str(package_yaml))
    values = {e.args[0]: e.kwargs["default_value"] for e in entities if "default_value" in e.kwargs}
    unknown = set(arguments) - set(values)
    assert not unknown, f"not launch arguments: {unknown}"
    values.update(arguments)

    def resolve(v):
        return values[v.name] if isinstance(v, _LaunchConfiguration) else v

    nodes = {}
    for e in entities:
        if "executable" not in e.kwargs:
            continue
        ros_args = ["-r", f"__ns:=/{e.kwargs['namespace']}"]
        for i, p in enumerate(e.kwargs["parameters"]):
            p = resolve(p)
            if isinstance(p, dict):
                path = tmp / f"{e.kwargs['executable']}_{i}.yaml"
                path.write_text(yaml.safe_dump({"/**": {"ros__parameters": {k: resolve(v) for k, v in p.items()}}}))
                p = str(path)
            ros_args += ["--params-file", p]
        nodes[e.kwargs["executable"]] = ros_args
    return nodes


def effective(ros_args, namespace, name, parameter, default):
    """The value a node ``namespace/name`` started with ``ros_args`` gets for ``parameter``
    (declared with ``default``): rcl's resolution of the parameter files, in this process."""
    ctx = rclpy.Context()
    rclpy.init(args=["--ros-args", *ros_args], context=ctx)
    try:
        node = rclpy.create_node(name, namespace=namespace, context=ctx)
        try:
            return node.declare_parameter(parameter, default).value
        finally:
            node.destroy_node()
    finally:
        rclpy.shutdown(context=ctx)


@pytest.mark.parametrize("robot", sorted(ROBOTS))
def test_the_launch_argument_chooses_the_controller(tmp_path, robot):
    for arguments, law in (({"controller": "adaptive"}, "adaptive"), ({"controller": "pid"}, "pid"),
                           ({}, "computed_torque")):
        nodes = evaluate_launch(robot, arguments, tmp_path)
        assert effective(nodes["controller"], f"/{robot}", "controller", "controller", "computed_torque") == law
    # mode:= too reaches every node, and the package YAML's node entries set nothing a launch argument sets
    nodes = evaluate_launch(robot, {"mode": "lockstep"}, tmp_path)
    for exe in ("controller", "forward_kinematics", "trajectory", "bridge"):
        node_name = "hw_bridge" if exe == "bridge" else exe
        assert effective(nodes[exe], f"/{robot}", node_name, "mode", "realtime") == "lockstep", exe
    doc = yaml.safe_load((ROOT / "src" / ROBOTS[robot] / "config" / f"{robot}.yaml").read_text())
    for key, entry in doc.items():
        if key != "/**":
            assert not {"controller", "mode", "robot", "backend"} & set(entry["ros__parameters"]), key


# ------------------------------------------------------------------- node processes
@pytest.fixture
def start():
    """start(module, *ros_args): the node as a process, its output in a file; whatever is
    still running at the end of the test is killed (nothing publishes into the next one)."""
    procs = []

    def _start(module, *ros_args):
        log = tempfile.TemporaryFile()
        proc = subprocess.Popen([sys.executable, "-m", module, "--ros-args", *ros_args],
                                env=dict(os.environ, PYTHONUNBUFFERED="1"), stdout=log, stderr=subprocess.STDOUT)
        proc.log = log
        procs.append(proc)
        return proc

    yield _start
    for p in procs:
        if p.poll() is None:
            p.kill()
        p.wait()


def output(proc) -> str:
    proc.log.seek(0)
    return proc.log.read().decode(errors="replace")


def stop(proc) -> int:
    if proc.poll() is None:
        proc.send_signal(signal.SIGINT)
    return proc.wait(30)


class ParamClient:
    """What ``ros2 param get|set`` does: the node's GetParameters / SetParameters services."""

    def __init__(self):
        self.ctx = rclpy.Context()
        rclpy.init(context=self.ctx)
        self.node = rclpy.create_node("param_client", context=self.ctx)
        self.executor = SingleThreadedExecutor(context=self.ctx)
        self.executor.add_node(self.node)

    def close(self):
        self.executor.shutdown()
        self.node.destroy_node()
        rclpy.shutdown(context=self.ctx)

    def _call(self, node, srv, name, request, timeout=120.0):
        client = self.node.create_client(srv, f"{node}/{name}")
        try:
            assert client.wait_for_service(timeout_sec=timeout), f"{node}/{name} not offered"
            fut = client.call_async(request)
            self.executor.spin_until_future_complete(fut, timeout_sec=10.0)
            assert fut.done(), f"{node}/{name}: no answer"
            return fut.result()
        finally:
            self.node.destroy_client(client)

    def get(self, node, *names):
        res = self._call(node, GetParameters, "get_parameters", GetParameters.Request(names=list(names)))
        values = [parameter_value_to_python(v) for v in res.values]
        return [v if isinstance(v, (str, bool, int, float)) or v is None else list(v) for v in values]

    def set(self, node, name, value):
        req = SetParameters.Request(parameters=[Parameter(name, value=value).to_parameter_msg()])
        return self._call(node, SetParameters, "set_parameters", req).results[0]


@pytest.fixture
def client():
    c = ParamClient()
    yield c
    c.close()


def wait_for_line(proc, text, timeout=180.0) -> str:
    t0 = time.monotonic()
    while time.monotonic() - t0 < timeout:
        out = output(proc)
        if text in out:
            return out
        assert proc.poll() is None, f"exited with {proc.returncode}:\n{out[-3000:]}"
        time.sleep(0.2)
    raise AssertionError(f"no {text!r} within {timeout} s:\n{output(proc)[-3000:]}")


@pytest.mark.slow
def test_the_launched_controller_runs_the_law_of_the_launch_argument(tmp_path, client, start):
    nodes = evaluate_launch("fivebar", {"controller": "adaptive", "mode": "lockstep"}, tmp_path)
    ctrl = start("pose_control.controller_node", *nodes["controller"])
    wait_for_line(ctrl, "adaptive controller for fivebar")
    assert client.get("/fivebar/controller", "controller") == ["adaptive"]
    assert stop(ctrl) == 0


@pytest.mark.slow
def test_a_trajectory_kind_without_its_fields_is_a_configuration_error(start):
    traj = start("pose_control.trajectory_node", "-r", "__ns:=/fivebar", "-p", "trajectory.kind:=point_to_point",
                 "-p", "trajectory.goal:=[0.0, 0.15]")
    assert traj.wait(120) == 2
    out = output(traj)
    assert ("[/fivebar/trajectory] configuration error: trajectory: trajectory (point_to_point): missing "
            "trajectory.start, trajectory.move_time; point_to_point takes start, goal, move_time (optional: "
            "duration)") in out, out
    assert "Traceback" not in out and "<lambda>" not in out and "TypeError" not in out


@pytest.mark.slow
def test_a_running_node_takes_live_gains_and_refuses_the_other_changes_with_the_reason(client, start):
    ctrl = start("pose_control.controller_node", "-r", "__ns:=/fivebar", "-p", "mode:=lockstep")
    fk = start("pose_control.forward_kinematics_node", "-r", "__ns:=/fivebar", "-p", "mode:=lockstep")
    wait_for_line(ctrl, "computed_torque controller for fivebar")
    c = "/fivebar/controller"
    # an empty gains.kp shows the gain the law uses (the description's), a gain it does not have is empty
    assert client.get(c, "gains.kp", "gains.ki", "controller") == [[2530.0, 2530.0], [], "computed_torque"]
    # live: gains and the law (applied at the next sample; the loop's tests: test_live_parameters_process.py)
    res = client.set(c, "gains.kp", [1000.0, 1000.0])
    assert res.successful, res
    assert client.get(c, "gains.kp") == [[1000.0, 1000.0]]
    res = client.set(c, "gains.kp", [-1000.0, 1000.0])
    assert not res.successful and res.reason == "gains.kp: must be positive definite (smallest eigenvalue -1000)", res
    res = client.set(c, "controller", "pid")
    assert res.successful, res
    # the law brings its own gains (the description's)
    assert client.get(c, "controller", "gains.kp", "gains.ki") == ["pid", [525.0, 525.0], [13.0, 13.0]]
    # the effort-limit switch is live too
    res = client.set(c, "apply_effort_limit", False)
    assert res.successful, res
    # start-up only: refused with the reason
    res = client.set(c, "dt", 0.002)
    assert not res.successful and res.reason == start_up_only_reason("dt"), res
    res = client.set(c, "mode", "realtime")                        # read-only: rclpy's own refusal
    assert not res.successful and res.reason == "Trying to set a read-only parameter: mode.", res
    assert client.get(c, "gains.kp", "controller", "mode", "apply_effort_limit", "dt") == [
        [525.0, 525.0], "pid", "lockstep", False, 0.001]
    res = client.set("/fivebar/forward_kinematics", "input_timeout", 2.0)
    assert not res.successful and res.reason == start_up_only_reason("input_timeout"), res
    assert client.get("/fivebar/forward_kinematics", "input_timeout") == [0.5]
    out = output(ctrl)
    assert "computed_torque controller for fivebar" in out
    assert "parameter change refused: gains.kp: must be positive definite" in out, out
    assert stop(ctrl) == 0 and stop(fk) == 0
