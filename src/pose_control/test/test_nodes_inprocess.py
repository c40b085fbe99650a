"""The pose_control nodes in one process, driven by a lockstep stand-in for the bridge
(the plant and signal chain of robot_models, no CAN): the ROS path must reproduce the
compiled in-process simulation sample by sample."""
import math
import threading

import numpy as np
import pytest

rclpy = pytest.importorskip("rclpy")
from rclpy.node import Node  # noqa: E402
from rclpy.parameter import Parameter  # noqa: E402
from rclpy.task import Future  # noqa: E402
from sensor_msgs.msg import JointState  # noqa: E402
from std_msgs.msg import Float64MultiArray  # noqa: E402

from pose_control.controller_node import ControllerNode  # noqa: E402
from robot_models.control import Reference  # noqa: E402
from std_srvs.srv import Trigger  # noqa: E402
from pose_control.forward_kinematics_node import ForwardKinematicsNode  # noqa: E402
from ros_plumbing.messages import effort_codec, joint_state  # noqa: E402
from ros_plumbing.node_main import NodeConfigError, make_executor, stream_qos  # noqa: E402
from ros_plumbing.parameters import refuse_live_changes  # noqa: E402
from pose_control.trajectory_node import TrajectoryNode  # noqa: E402
from ros_plumbing import bridge_state  # noqa: E402
from robot_models.description import load_description  # noqa: E402
from robot_models.simulate import build_run  # noqa: E402
from robot_models.simulation import Plant, run_closed_loop  # noqa: E402
from robot_models.simulation.live_loop import run_with_changes  # noqa: E402
from robot_models.simulation.signal_chain import EncoderDecoder, VelocityEstimator  # noqa: E402

DESC = load_description("fivebar")


class LockstepBridge(Node):
    def __init__(self):
        super().__init__("fake_bridge", namespace="/fivebar")
        qos = stream_qos(True)
        self.pub = self.create_publisher(JointState, "joint_states", qos)
        self.codec = effort_codec(DESC.model.joint_names, DESC.model.effort_units)
        self.commands = {}
        self.event = threading.Event()
        self.create_subscription(Float64MultiArray, "effort_command", self.on_cmd, qos)
        # what the nodes need to know of a bridge: it is enabled from sample 0 (ros_plumbing.bridge_state)
        self.state_pub = self.create_publisher(bridge_state.DiagnosticStatus, bridge_state.TOPIC, bridge_state.qos())
        self.create_timer(0.1, self.publish_state)
        self.publish_state()

    def publish_state(self):
        st = bridge_state.BridgeState(state="enabled", reason="enabled", accept_from_ns=0, epoch=1)
        self.state_pub.publish(bridge_state.encode(st, "fake_bridge"))

    def on_cmd(self, msg):
        stamp, tau, why = self.codec.decode(msg)
        assert stamp is not None, why
        self.commands[stamp] = tau
        self.event.set()


@pytest.fixture
def ros():
    rclpy.init()
    yield
    rclpy.try_shutdown()


def _lockstep(controller, duration, between=None, ctrl_params=(), nodes_out=None):
    """The three nodes and a lockstep stand-in for the bridge in this process: the applied
    efforts (N, n) and the controller node.  ``between(k, node)`` runs in the bridge's
    thread after the command of sample k - 1 came back and before sample k is published
    (the controller node is idle then: it waits for sample k)."""
    nodes = []
    for cls, extra in ((TrajectoryNode, {}), (ForwardKinematicsNode, {}),
                       (ControllerNode, {"controller": controller, **dict(ctrl_params)})):
        ov = [Parameter("mode", value="lockstep")] + [Parameter(k, value=v) for k, v in extra.items()]
        node = _with_overrides(cls, ov)
        nodes.append(node)
    ctrl_node = nodes[-1]
    refuse_live_changes(ctrl_node, ctrl_node.LIVE_PARAMETERS, ctrl_node.check_live_change,
                        ctrl_node.complete_live_change)          # as node_main.run does
    if nodes_out is not None:      # the trajectory node as node_main.run installs it, for ``between``
        traj_node = nodes_out["trajectory"] = nodes[0]
        refuse_live_changes(traj_node, (), traj_node.check_live_change, traj_node.complete_live_change,
                            traj_node.PARAMETERS)
    bridge = LockstepBridge()
    ex = make_executor()
    for n in nodes + [bridge]:
        ex.add_node(n)
    model, chain = DESC.model, DESC.chain
    kw = build_run(DESC, controller, duration, True, 0)[2]
    result = {}
    done = Future()

    def lockstep():
        """The bridge's part, in a worker thread: the executor must spin in the main thread."""
        try:
            plant = Plant(model, kw["q0"], coulomb_smoothing=kw["coulomb_smoothing"], substeps=kw["substeps"])
            dec = EncoderDecoder(chain, model.home())
            vel = VelocityEstimator(model.n, kw["dt"], kw["velocity_filter_hz"])
            applied = np.zeros(2)
            taus = []
            # sample k is repeated until its command comes back (discovery at k = 0)
            for k in range(int(round(duration / kw["dt"])) + 1):
                if between is not None:
                    between(k, ctrl_node)
                q = dec.update(chain.joint_to_counts(plant.q, model.home()))
                qd = vel.update(q)
                stamp = k * 1_000_000
                for _ in range(200 if k == 0 else 20):
                    bridge.event.clear()
                    bridge.pub.publish(joint_state(stamp, model.joint_names, q, qd, applied))
                    if bridge.event.wait(0.05 if k == 0 else 0.5) and stamp in bridge.commands:
                        break
                assert stamp in bridge.commands, f"no command for sample {k}"
                codes, _ = chain.command_effort(bridge.commands[stamp])
                applied, _ = chain.dac_to_effort(codes)
                taus.append(applied)
                plant.step(applied, kw["dt"])
            result["taus"] = np.array(taus)
        except BaseException as exc:     # reported in the main thread
            result["error"] = exc
        finally:
            done.set_result(True)

    worker = threading.Thread(target=lockstep, daemon=True)
    worker.start()
    ex.spin_until_future_complete(done, timeout_sec=120)
    worker.join(5)
    for n in nodes[:-1] + [bridge]:
        n.destroy_node()
    if "error" in result:
        ctrl_node.destroy_node()
        raise result["error"]
    return result["taus"], ctrl_node


@pytest.mark.parametrize("controller", ["computed_torque", "adaptive", "pd_precompensation"])
def test_ros_nodes_reproduce_the_inprocess_simulation(ros, controller):
    duration = 0.3
    taus, node = _lockstep(controller, duration)
    node.destroy_node()
    ctrl, traj, kw = build_run(DESC, controller, duration, True, 0)
    ref = run_closed_loop(DESC.model, ctrl, traj, **kw)
    np.testing.assert_allclose(taus, ref.tau_applied, rtol=0, atol=1e-12)


def _gains(node):
    return {k: node.get_parameter_or(k).value for k in node.LIVE_PARAMETERS}


def test_a_gain_change_and_a_law_switch_take_effect_at_the_next_sample(ros):
    """gains.kp of computed_torque set before sample 100, the law switched to pid (an atomic
    change with its kp) before sample 200: the node's efforts are the in-process loop's
    with the same changes at the same samples (robot_models.simulation.live_loop), and not
    the loop's with the change one sample earlier or later."""
    duration = 0.3
    kp = [1500.0, 1800.0]
    pid = dict(DESC.gains_for("pid"), kp=[600.0, 600.0])
    seen = {}

    def between(k, node):
        if k == 100:
            assert node.set_parameters([Parameter("gains.kp", value=kp)])[0].successful
            seen["pending"] = (node.ctrl.gains["kp"], node.get_parameter("gains.kp").value)
        elif k == 200:
            res = node.set_parameters_atomically([Parameter("controller", value="pid"),
                                                  Parameter("gains.kp", value=[600.0, 600.0])])
            assert res.successful, res.reason
        elif k == 150:
            seen["at_150"] = node.last_parameter_change

    taus, node = _lockstep("computed_torque", duration, between)
    try:
        # accepted: the parameter shows it at once, the law in use is still the old one
        assert seen["pending"][0] == [2530, 2530] and list(seen["pending"][1]) == kp
        assert seen["at_150"].endswith("at the sample stamped 100000000 ns"), seen["at_150"]
        assert seen["at_150"].startswith("gains.kp: [2530.0, 2530.0] -> [1500.0, 1800.0]")
        assert node.ctrl.name == "pid" and node.counts["parameter_changes_applied"] == 2
        values = _gains(node)
        assert values["controller"] == "pid" and list(values["gains.kp"]) == [600.0, 600.0]
        assert list(values["gains.ki"]) == [13.0, 13.0] and list(values["gains.integral_limit"]) == [0.02, 0.02]
        assert node.internal_names == ["integral[0]", "integral[1]"] and len(node.state_payload) == 12
    finally:
        node.destroy_node()
    ct = dict(DESC.gains_for("computed_torque"), kp=kp)

    def loop(k1, k2):
        ctrl, traj, kw = build_run(DESC, "computed_torque", duration, True, 0)
        return run_with_changes(DESC, ctrl, traj, kw, {k1: ("computed_torque", ct), k2: ("pid", pid)})["tau_applied"]

    np.testing.assert_allclose(taus, loop(100, 200), rtol=0, atol=1e-12)
    for k1, k2 in ((99, 200), (101, 200), (100, 199), (100, 201)):
        assert np.abs(taus - loop(k1, k2)).max() > 1e-9, (k1, k2)


def test_a_refused_change_leaves_the_law_and_the_parameters_as_they_were(ros):
    node = _with_overrides(ControllerNode, [Parameter("controller", value="pid"), Parameter("mode", value="lockstep")])
    try:
        refuse_live_changes(node, node.LIVE_PARAMETERS, node.check_live_change, node.complete_live_change)
        ctrl, K, gains, values = node.ctrl, node.ctrl.K.copy(), dict(node.ctrl.gains), _gains(node)
        for change, reason in (
                ([Parameter("gains.kp", value=[-1.0, 5.0])], "gains.kp: must be positive definite (smallest "
                                                             "eigenvalue -1)"),
                ([Parameter("gains.kv", value=[-13.0])], "gains.kv: must be positive definite (smallest "
                                                          "eigenvalue -13)"),
                ([Parameter("gains.ki", value=[1.0, 2.0, 3.0])], "gains.ki: expected a scalar, 2 diagonal "
                                                                "entries or a 2x2 matrix, got shape (3,)"),
                ([Parameter("gains.kp", value=[float("nan"), 5.0])], "gains.kp: contains NaN or Inf"),
                ([Parameter("controller", value="pdx")], "controller: unknown controller 'pdx'; choose one of "
                                                          "['pd', 'pid', 'pd_precompensation', 'computed_torque', "
                                                          "'adaptive', 'pd_plus', 'pd_compensation']"),
                ([Parameter("gains.lambda", value=[70.0, 70.0])], "gains.lambda: pid has no gain lambda (its "
                                                                  "gains: kp, kv, ki, integral_limit)"),
                ([Parameter("gains.integral_limit", value=[0.0, 1.0])], "gains.integral_limit: expected 2 finite "
                                                                        "numbers > 0, got [0.0, 1.0]"),
                # atomic: a valid kp with an invalid kv is refused as a whole
                ([Parameter("gains.kp", value=[600.0, 600.0]), Parameter("gains.kv", value=[0.0, 1.0])],
                 "gains.kv: must be positive definite (smallest eigenvalue 0)"),
                # a start-up-only parameter in the change: the existing refusal
                ([Parameter("gains.kp", value=[600.0, 600.0]), Parameter("dt", value=0.002)],
                 "parameter dt is read at start-up only: restart the node to change it")):
            res = node.set_parameters_atomically(change)
            assert not res.successful and res.reason == reason, (change, res.reason)
            assert node.live.pending is None and node.ctrl is ctrl and node.ctrl.gains == gains
            assert np.array_equal(node.ctrl.K, K) and _gains(node) == values
        assert node.counts["parameter_changes_refused"] == 8 and node.counts["parameter_changes_applied"] == 0
        assert node.get_parameter("dt").value == 0.001
    finally:
        node.destroy_node()


def test_the_effort_limit_is_switched_at_the_next_sample_and_the_law_goes_on(ros):
    """apply_effort_limit is live: the law in use is rebuilt with (or without) the actuators'
    saturation, taken over at the next sample with its internal state (PID's integral)."""
    node = _with_overrides(ControllerNode, [Parameter("controller", value="pid"), Parameter("mode", value="lockstep")])
    try:
        refuse_live_changes(node, node.LIVE_PARAMETERS, node.check_live_change, node.complete_live_change)
        limit = DESC.chain.effort_limit
        assert np.array_equal(node.ctrl.effort_limit, limit)
        node.ctrl.z[:] = [1e-3, -2e-3]                 # an integral the switch must keep
        res = node.set_parameters([Parameter("apply_effort_limit", value=False)])[0]
        assert res.successful, res.reason
        assert np.array_equal(node.ctrl.effort_limit, limit) and node.live.pending is not None   # at the next sample
        node._apply_pending(5_000_000)
        assert node.ctrl.effort_limit is None and node.ctrl.name == "pid"
        assert node.ctrl.z.tolist() == [1e-3, -2e-3]
        assert node.last_parameter_change == "apply_effort_limit: True -> False at the sample stamped 5000000 ns"
        # a later law switch keeps the choice; switching it back on restores the saturation
        assert node.set_parameters([Parameter("controller", value="pd")])[0].successful
        node._apply_pending(6_000_000)
        assert node.ctrl.name == "pd" and node.ctrl.effort_limit is None
        assert node.set_parameters([Parameter("apply_effort_limit", value=True)])[0].successful
        node._apply_pending(7_000_000)
        assert np.array_equal(node.ctrl.effort_limit, limit)
        assert node.counts["parameter_changes_applied"] == 3
    finally:
        node.destroy_node()


def _with_overrides(cls, overrides):
    """Instantiate a node class with parameter overrides (rclpy's Node kwargs)."""
    orig = Node.__init__

    def init(self, name, **kw):
        kw.setdefault("parameter_overrides", overrides)
        kw.setdefault("namespace", "/fivebar")
        orig(self, name, **kw)

    Node.__init__ = init
    try:
        return cls()
    finally:
        Node.__init__ = orig


def test_bad_parameters_name_the_parameter(ros):
    with pytest.raises(NodeConfigError, match="parameter controller: 'pdx'"):
        _with_overrides(ControllerNode, [Parameter("controller", value="pdx")])
    with pytest.raises(NodeConfigError, match="gains of pd: controllers.pd.kp.*positive definite"):
        _with_overrides(ControllerNode, [Parameter("controller", value="pd"),
                                         Parameter("gains.kp", value=[-1.0, 5.0])])
    with pytest.raises(NodeConfigError, match="parameter robot: robot: unknown robot 'nosuch'"):
        _with_overrides(ForwardKinematicsNode, [Parameter("robot", value="nosuch")])
    with pytest.raises(NodeConfigError, match="parameter mode"):
        _with_overrides(ForwardKinematicsNode, [Parameter("mode", value="fast")])
    with pytest.raises(NodeConfigError, match="trajectory: .*(unreachable|singularity|limits)"):
        _with_overrides(TrajectoryNode, [Parameter("trajectory.radius", value=0.12),
                                         Parameter("trajectory.center", value=[0.12, 0.127])])
    # a kind without its fields: named, not Python's "__init__() missing 2 required positional arguments"
    with pytest.raises(NodeConfigError, match=r"^trajectory: trajectory \(point_to_point\): missing trajectory\.start, "
                       r"trajectory\.move_time; point_to_point takes start, goal, move_time \(optional: duration\)$"):
        _with_overrides(TrajectoryNode, [Parameter("trajectory.kind", value="point_to_point"),
                                         Parameter("trajectory.goal", value=[0.0, 0.15])])
    # another kind than the description's (a circle): its radius, omega, kappa are not defaults
    # of a point_to_point, whose own fields are enough
    pose = [0.0, 0.127]                                    # the five-bar's start (test_stack's goals)
    node = _with_overrides(TrajectoryNode, [Parameter("trajectory.kind", value="point_to_point"),
                                            Parameter("trajectory.start", value=pose),
                                            Parameter("trajectory.goal", value=pose),
                                            Parameter("trajectory.move_time", value=0.05)])
    try:
        assert type(node.traj).__name__ == "PointToPoint"
        assert math.isnan(node.get_parameter("trajectory.radius").value)
    finally:
        node.destroy_node()


@pytest.mark.parametrize("robot", ["fivebar", "hexapod"])
def test_a_path_change_is_checked_as_a_whole_and_a_new_kind_brings_its_defaults(ros, robot):
    """trajectory.* live (the node as node_main.run installs it): a new kind is completed
    with its start-up defaults (the description's for its own kind, else NaN / empty); a
    path without its fields, an unknown kind and any change before the path has started
    are refused with the reason, counted, and no parameter changes."""
    node = _with_overrides(lambda: TrajectoryNode(robot), [Parameter("robot", value=robot)])
    refuse_live_changes(node, (), node.check_live_change, node.complete_live_change, node.PARAMETERS)
    described = load_description(robot).trajectory
    names = [f"trajectory.{k}" for k in ("kind", "radius", "duration", "move_time", "start", "goal")]
    try:
        before = [node.get_parameter_or(k).value for k in names]
        pose = node.start_chi.tolist()
        done = {p.name: p.value for p in node.complete_live_change(
            [Parameter("trajectory.kind", value="point_to_point"), Parameter("trajectory.start", value=pose)])}
        assert done["trajectory.start"] == pose and list(done["trajectory.goal"]) == []
        assert all(math.isnan(done[f"trajectory.{k}"]) for k in ("radius", "omega", "kappa", "duration"))
        # back to the description's kind: its scalars again
        node_kind = described["kind"]
        if node.get_parameter("trajectory.kind").value == node_kind:
            same = node.complete_live_change([Parameter("trajectory.kind", value=node_kind)])
            assert [(p.name, p.value) for p in same] == [("trajectory.kind", node_kind)]
        results = {
            "unknown": node.set_parameters_atomically([Parameter("trajectory.kind", value="foo")]),
            "early": node.set_parameters_atomically([Parameter("trajectory.duration", value=5.0)]),
            "early_kind": node.set_parameters_atomically([Parameter("trajectory.kind", value="point_to_point"),
                                                          Parameter("trajectory.goal", value=pose)]),
            # not finite: the schema's start-up check, before anything else
            "nan": node.set_parameters_atomically([Parameter("trajectory.start", value=[math.nan] * len(pose))]),
            "inf": node.set_parameters_atomically([Parameter("trajectory.duration", value=math.inf)]),
        }
        assert not any(r.successful for r in results.values()), results
        assert results["unknown"].reason.startswith("parameter trajectory.kind: 'foo' is not one of ")
        assert results["nan"].reason.startswith("parameter trajectory.start: must be finite numbers, got [nan"), results
        assert results["inf"].reason == "parameter trajectory.duration: must be finite, got inf", results["inf"]
        for k in ("early", "early_kind"):
            assert results[k].reason.startswith("new path refused while waiting: no joint_states yet"), results[k]
        assert [node.get_parameter_or(k).value for k in names] == before
        assert node.goal_counts["refused"] == 2 and node.goal_counts["accepted"] == 0    # foo: the schema refuses it
        assert node.phase == "waiting" and node.path_changes == 0
    finally:
        node.destroy_node()


def test_a_path_change_while_the_path_runs_is_checked_then_moves_to_the_new_path(ros):
    """The five-bar's nodes in lockstep on the description's circle: while it runs, a
    point-to-point without its fields and a circle that leaves the workspace are refused
    with the reason (the parameters unchanged, the circle runs on); a complete one is
    accepted, the move to its start is a "new path" goal, and the point-to-point path
    runs from the sample at which the move ends (it finishes at its goal)."""
    nodes, got = {}, {}
    p2p = [Parameter("trajectory.kind", value="point_to_point"), Parameter("trajectory.start", value=[0.01, 0.13]),
           Parameter("trajectory.goal", value=[0.02, 0.135]), Parameter("trajectory.move_time", value=0.3)]

    def between(k, ctrl):
        node = nodes["trajectory"]
        if k == 200:
            got["fields"] = node.set_parameters_atomically(p2p[:1] + p2p[2:3])
            got["outside"] = node.set_parameters_atomically([Parameter("trajectory.radius", value=0.12),
                                                             Parameter("trajectory.center", value=[0.12, 0.127])])
            got["length"] = node.set_parameters_atomically([Parameter("trajectory.start", value=[0.0, 0.127, 0.1])])
            got["kind_after_refusals"] = node.get_parameter("trajectory.kind").value
        elif k == 300:
            got["phase_before"] = node._state().state
            got["accepted"] = node.set_parameters_atomically(p2p)
            got["goal"] = dict(node.goal)
    taus, ctrl = _lockstep("computed_torque", 1.5, between, nodes_out=nodes)
    node = nodes["trajectory"]
    try:
        assert not got["fields"].successful and got["fields"].reason == (
            "new path: trajectory: trajectory (point_to_point): missing trajectory.start, trajectory.move_time; "
            "point_to_point takes start, goal, move_time (optional: duration)"), got["fields"].reason
        assert not got["outside"].successful and got["outside"].reason.startswith(
            "new path: trajectory: t = "), got["outside"].reason
        assert not got["length"].successful and got["length"].reason == (
            "new path: trajectory: trajectory.start/center: need two vectors of the same length >= 2")
        assert got["kind_after_refusals"] == "circle" and got["phase_before"] == "running"
        assert got["accepted"].successful, got["accepted"].reason
        assert got["goal"]["kind"] == "new path" and got["goal"]["goal"] == [0.01, 0.13], got["goal"]
        move_ns = int(round(got["goal"]["move_time"] * 1e9))
        assert node.path_kind == "point_to_point" and node.path_changes == 1 and node.goal is None
        # the path started when the move was over: at the sample the move began (300) + its length
        assert node.t_origin_ns == 300 * 1_000_000 + move_ns, (node.t_origin_ns, move_ns)
        assert node.goal_counts == {"accepted": 1, "refused": 3, "reached": 1, "cancelled": 0}
        assert node.get_parameter("trajectory.move_time").value == 0.3
        assert math.isnan(node.get_parameter("trajectory.radius").value)
        assert node.traj.sample(10.0)[0].tolist() == [0.02, 0.135] and np.all(np.isfinite(taus))
    finally:
        ctrl.destroy_node()          # _lockstep destroyed the others


@pytest.mark.parametrize("mode, given, expected", [("realtime", None, 40), ("lockstep", None, 0),
                                                   ("realtime", 0, 0), ("lockstep", 30, 30)])
def test_realtime_priority_defaults_to_fifo_40_in_realtime_only(ros, mode, given, expected):
    """The sensor -> command path runs at SCHED_FIFO 40 in realtime unless told otherwise;
    lockstep has no deadlines and keeps normal scheduling (node_main.run applies it)."""
    from ros_plumbing.parameters import PIPELINE_PRIORITY

    assert PIPELINE_PRIORITY == 40
    for cls in (TrajectoryNode, ForwardKinematicsNode, ControllerNode):
        ov = [Parameter("mode", value=mode)] + ([] if given is None else [Parameter("realtime_priority", value=given)])
        node = _with_overrides(cls, ov)
        try:
            assert node.realtime_priority == expected, cls.__name__
        finally:
            node.destroy_node()


def test_the_hexapod_controller_takes_live_gains_and_a_law_switch(ros):
    """The same node on the 6-DOF Hexapod: a scalar gain, a wrong length, a switch (its
    gains of 6), applied at a sample boundary (what step() calls first)."""
    node = _with_overrides(ControllerNode, [Parameter("robot", value="hexapod"), Parameter("mode", value="lockstep")])
    try:
        refuse_live_changes(node, node.LIVE_PARAMETERS, node.check_live_change, node.complete_live_change)
        assert list(node.get_parameter("gains.kp").value) == [2500.0]
        res = node.set_parameters([Parameter("gains.kp", value=[1.0, 2.0])])[0]
        assert not res.successful
        assert res.reason == "gains.kp: expected a scalar, 6 diagonal entries or a 6x6 matrix, got shape (2,)"
        assert node.set_parameters([Parameter("gains.kp", value=[3000.0])])[0].successful
        assert node.ctrl.gains["kp"] == 2500.0 and node.live.pending.gains["kp"] == 3000.0
        assert node.set_parameters([Parameter("controller", value="pid")])[0].successful
        node._apply_pending(5_000_000)
        assert node.ctrl.name == "pid" and node.live.pending is None
        assert list(node.get_parameter("gains.ki").value) == [1050000.0, 1050000.0, 6800000.0, 120000.0,
                                                              220000.0, 220000.0]
        assert np.array_equal(np.diag(node.ctrl.K[2]), node.get_parameter("gains.ki").value)
        assert len(node.state_payload) == 5 * 6 + 6 and node.counts["parameter_changes_applied"] == 2
        assert node.last_parameter_change.endswith("at the sample stamped 5000000 ns")
        # the reset service resets the law now in use
        st = node.model.state_from_joints(node.model.home(), np.zeros(6))
        node.ctrl.adapt = True
        node.ctrl.compute(st, Reference(st.chi + 1e-4, np.zeros(6), np.zeros(6)), 1e-3)
        assert np.any(node.ctrl.z != 0)
        res = node.on_reset(Trigger.Request(), Trigger.Response())
        assert res.success and res.message == "pid: internal state reset" and not np.any(node.ctrl.z)
    finally:
        node.destroy_node()
