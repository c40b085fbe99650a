"""The pose_control nodes in one process, driven by a lockstep stand-in for the bridge
(the plant and signal chain of robot_models, no CAN): the ROS path must reproduce the
compiled in-process simulation sample by sample."""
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
from pose_control.forward_kinematics_node import ForwardKinematicsNode  # noqa: E402
from ros_plumbing.messages import effort_codec, joint_state  # noqa: E402
from ros_plumbing.node_main import NodeConfigError, make_executor, stream_qos  # noqa: E402
from pose_control.trajectory_node import TrajectoryNode  # noqa: E402
from ros_plumbing import bridge_state  # noqa: E402
from robot_models.description import load_description  # noqa: E402
from robot_models.simulate import build_run  # noqa: E402
from robot_models.simulation import Plant, run_closed_loop  # noqa: E402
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


@pytest.mark.parametrize("controller", ["computed_torque", "adaptive", "pd_precompensation"])
def test_ros_nodes_reproduce_the_inprocess_simulation(ros, controller):
    duration = 0.3
    nodes = []
    for cls, extra in ((TrajectoryNode, {}), (ForwardKinematicsNode, {}), (ControllerNode, {"controller": controller})):
        ov = [Parameter("mode", value="lockstep")] + [Parameter(k, value=v) for k, v in extra.items()]
        node = _with_overrides(cls, ov)
        nodes.append(node)
    bridge = LockstepBridge()
    ex = make_executor()
    for n in nodes + [bridge]:
        ex.add_node(n)
    model, chain = DESC.model, DESC.chain
    ctrl, traj, kw = build_run(DESC, controller, duration, True, 0)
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
    for n in nodes + [bridge]:
        n.destroy_node()
    if "error" in result:
        raise result["error"]
    ref = run_closed_loop(model, ctrl, traj, **kw)
    np.testing.assert_allclose(result["taus"], ref.tau_applied, rtol=0, atol=1e-12)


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
