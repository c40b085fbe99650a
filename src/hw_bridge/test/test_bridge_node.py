"""The bridge node in-process: the ROS contract (topics, stamps, QoS, services,
diagnostics), lockstep through DDS, parameter validation, the hardware backend
against an emulated DAQ on a virtual bus."""
import threading
import time

import numpy as np
import pytest

rclpy = pytest.importorskip("rclpy")
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus  # noqa: E402
from rclpy.node import Node  # noqa: E402
from rclpy.parameter import Parameter  # noqa: E402
from sensor_msgs.msg import JointState  # noqa: E402
from std_msgs.msg import Float64MultiArray  # noqa: E402
from std_srvs.srv import Trigger  # noqa: E402

import can  # noqa: E402
from ros_plumbing import bridge_state  # noqa: E402
from ros_plumbing.messages import effort_codec, stamp_to_ns  # noqa: E402
from ros_plumbing.node_main import NodeConfigError, make_executor, stream_qos  # noqa: E402
from robot_models.simulation.signal_chain import EncoderDecoder, VelocityEstimator  # noqa: E402
from robot_models.simulation import Plant  # noqa: E402

from hw_bridge import protocol as P  # noqa: E402
from hw_bridge.bridge_node import BridgeNode  # noqa: E402
from hw_bridge.device import device_from_description  # noqa: E402
from hw_bridge.testing import command_sets, drain  # noqa: E402
from hw_bridge.transport import open_bus  # noqa: E402

pytestmark = pytest.mark.ros
DT = 1e-3
_ns = iter(range(1000))


@pytest.fixture(scope="module", autouse=True)
def ros():
    rclpy.init()
    yield
    rclpy.try_shutdown()


class Spin:
    """Spin nodes on an EventsExecutor in a background thread (sliced, so it stops)."""

    def __init__(self, *nodes):
        self.nodes = list(nodes)
        self.ex = make_executor()
        for n in nodes:
            self.ex.add_node(n)
        self.stop = rclpy.task.Future()
        self.thread = threading.Thread(target=self._run, daemon=True)
        self.thread.start()

    def _run(self):
        while not self.stop.done():
            self.ex.spin_until_future_complete(self.stop, timeout_sec=0.05)

    def close(self):
        self.stop.set_result(True)
        self.thread.join(5)
        for n in self.nodes:
            if hasattr(n, "on_shutdown"):
                n.on_shutdown()
            self.ex.remove_node(n)
            n.destroy_node()


def wait_for(cond, timeout=30.0):
    t = time.monotonic()
    while time.monotonic() - t < timeout:
        if cond():
            return True
        time.sleep(0.01)
    return False


def bridge(**params):
    ns = f"/t{next(_ns)}"
    overrides = [Parameter(k.replace("__", "."), value=v) for k, v in params.items()]
    return BridgeNode(namespace=ns, parameter_overrides=overrides), ns


class Controller(Node):
    """Stands in for the controller: answers every joint_states(k) with effort(k)."""

    def __init__(self, ns, names, units, effort_of, reliable):
        super().__init__("test_controller", namespace=ns)
        self.codec = effort_codec(names, units)
        self.effort_of = effort_of
        self.received = []
        self.sent = []
        self.pub = self.create_publisher(Float64MultiArray, "effort_command", stream_qos(reliable))
        self.create_subscription(JointState, "joint_states", self._on_js, stream_qos(reliable))
        self.diag = []
        self.create_subscription(DiagnosticArray, "/diagnostics", self.diag.append, 10)
        self.link = []                   # bridge_state as received (decoded)
        self.create_subscription(DiagnosticStatus, bridge_state.TOPIC,
                                 lambda m: self.link.append(bridge_state.decode(m)[0]), bridge_state.qos())

    def _on_js(self, msg):
        self.received.append(msg)
        stamp = stamp_to_ns(msg.header.stamp)
        effort = self.effort_of(stamp, msg)
        if effort is not None:
            self.sent.append(np.asarray(effort, dtype=float).copy())
            self.pub.publish(self.codec.encode(stamp, effort))

    def call(self, name, timeout=10.0):
        cli = self.create_client(Trigger, name)
        assert cli.wait_for_service(timeout_sec=timeout)
        fut = cli.call_async(Trigger.Request())
        assert wait_for(fut.done, timeout)
        return fut.result()

    def last_diag(self, node_name):
        for arr in reversed(self.diag):
            for st in arr.status:
                if node_name in st.name:
                    return st, {kv.key: kv.value for kv in st.values}
        return None, {}


def profile(stamp_ns):
    """An open-loop effort profile that moves the joints by hundreds of counts and stays
    below the bridge's protection limits (velocity 4 rad/s: this reaches ~2)."""
    t = stamp_ns * 1e-9
    return np.array([0.06 * np.sin(2 * np.pi * 2 * t) + 0.02, -0.045 * np.cos(2 * np.pi * 3 * t)])


def test_lockstep_through_dds_reproduces_the_reference_exactly(fivebar):
    node, ns = bridge(mode="lockstep")
    assert node.reliable
    steps = 250
    ctl = Controller(ns, fivebar.model.joint_names, fivebar.model.effort_units,
                     lambda stamp, msg: profile(stamp) if stamp < steps * 1_000_000 else None, True)
    spin = Spin(node, ctl)
    try:
        assert wait_for(lambda: len({stamp_to_ns(m.header.stamp) for m in ctl.received}) >= steps, 90)
    finally:
        spin.close()
    by_stamp = {}
    for m in ctl.received:
        by_stamp.setdefault(stamp_to_ns(m.header.stamp), m)     # sample 0 is re-published until a command came
    msgs = [by_stamp[k * 1_000_000] for k in range(steps)]
    assert list(msgs[0].name) == list(fivebar.model.joint_names)
    sim = fivebar.simulation
    chain, home = fivebar.chain, fivebar.model.home()
    plant = Plant(fivebar.model, fivebar.initial_q, coulomb_smoothing=sim["coulomb_smoothing"],
                  substeps=sim["substeps"])
    dec, vel = EncoderDecoder(chain, home), VelocityEstimator(2, DT, fivebar.velocity_filter_hz)
    applied = np.zeros(2)
    lo, hi = fivebar.joint_limits
    for k, m in enumerate(msgs):
        qm = dec.update(chain.joint_to_counts(plant.q, home))
        vm = vel.update(qm)
        assert list(m.position) == qm.tolist() and list(m.velocity) == vm.tolist()
        assert list(m.effort) == applied.tolist()
        assert np.all(qm > lo) and np.all(qm < hi)              # no joint-limit clamping involved
        codes, _ = chain.command_effort(profile(k * 1_000_000))
        applied, _ = chain.dac_to_effort(codes)
        plant.step(applied, DT)


@pytest.mark.parametrize("inline", [True, False], ids=["inline_link", "virtual_bus"])
def test_realtime_node_services_diagnostics_and_rejections(fivebar, inline):
    node, ns = bridge(command_timeout=0.5, diagnostics_rate=20.0, feedback_loss_limit=100000,
                      sim__watchdog_timeout=5.0, sim__inline=inline)
    assert (node.sim_link is not None) == inline
    assert not node.reliable and node.core.cfg.auto_enable          # sim: enabled by default
    target = fivebar.model.home() + np.array([0.05, -0.05])

    def hold(stamp, msg):                                           # a weak PD about a point near home
        return 0.8 * (target - np.array(msg.position)) - 0.02 * np.array(msg.velocity)

    ctl = Controller(ns, fivebar.model.joint_names, fivebar.model.effort_units, hold, False)
    spin = Spin(node, ctl)
    name = node.get_fully_qualified_name()
    try:
        assert wait_for(lambda: node.core.snapshot()["counters"]["commands_applied"] > 50, 60)
        m = ctl.received[-1]
        assert len(m.position) == 2 and stamp_to_ns(m.header.stamp) % 1_000_000 == node.core.stamp0_ns % 1_000_000
        # joint_states.effort is what the amplifiers applied: a commanded effort through the chain
        # (the received samples first: each was produced by a command already sent; the other way
        # round, commands sent and applied while the set is computed, ~40 ms here, are missing)
        chain = fivebar.chain
        recent = [tuple(x.effort) for x in ctl.received[-50:]]
        applied = {tuple(chain.dac_to_effort(chain.command_effort(e)[0])[0].tolist()) for e in list(ctl.sent)}
        assert all(e in applied or not any(e) for e in recent) and any(any(e) for e in recent)
        # bad commands over ROS are rejected and counted
        codec = effort_codec(fivebar.model.joint_names, fivebar.model.effort_units)
        bad = codec.encode(stamp_to_ns(m.header.stamp), np.array([np.nan, 0.0]))
        short = Float64MultiArray(data=[0.0, 0.0, 1.0], layout=codec.layout)
        # (one at a time: with keep-last depth 1 a second message may replace the first)
        assert wait_for(lambda: ctl.pub.publish(bad) or node.core.snapshot()["rejected"]["nonfinite"] >= 1, 10)
        assert wait_for(lambda: ctl.pub.publish(short) or node.core.snapshot()["rejected"]["length"] >= 1, 10)
        assert wait_for(lambda: ctl.last_diag(name)[1].get("rejected_nonfinite", "0") != "0", 10)
        # bytes that are no Float64MultiArray: rclpy's deserializer has the last word; rejected
        layout_rejections = node.core.snapshot()["rejected"]["layout"]
        node._on_command_raw(b"\x00\x01\x00\x00\xff\xff\xff\x7f")
        assert node.core.snapshot()["rejected"]["layout"] == layout_rejections + 1
        st, values = ctl.last_diag(name)
        assert st.level == DiagnosticStatus.OK and values["state"] == "enabled"
        for key in ("loop_period_p50_us", "loop_period_p99_us", "loop_period_max_us", "missed_deadlines",
                    "command_age_p99_us", "timeouts", "commands_rejected", "can_frames_sent",
                    "can_frames_received", "can_bus_load_percent", "device_state"):
            assert key in values, key
        # e-stop over the service: latched, WARN, the DAQ at 0 V
        r = ctl.call(f"{ns}/estop")
        assert r.success
        assert wait_for(lambda: node.device.state == P.DEV_ESTOP, 10)
        assert wait_for(lambda: ctl.last_diag(name)[0] is not None
                        and ctl.last_diag(name)[0].level == DiagnosticStatus.WARN, 10)
        time.sleep(0.1)
        assert node.core.state_name == "estop" and not node.device.effort.any()
        r = ctl.call(f"{ns}/enable")
        assert r.success and "was estop" in r.message
        assert wait_for(lambda: node.device.effort.any(), 10)
        # a frame nobody should send: fault, ERROR diagnostics, zero output; nothing crashes
        with node.open_sim_bus() as intruder:
            intruder.send(can.Message(arbitration_id=0x321, data=b"\x00", is_extended_id=False))
        assert wait_for(lambda: node.core.state_name == "fault", 10)
        assert wait_for(lambda: ctl.last_diag(name)[0].level == DiagnosticStatus.ERROR, 10)
        assert wait_for(lambda: not node.device.effort.any(), 10)
        assert ctl.call(f"{ns}/enable").success
        assert wait_for(lambda: node.device.effort.any(), 10)
    finally:
        spin.close()


def test_hardware_backend_against_an_emulated_daq_on_a_virtual_bus(fivebar, channel):
    # the DAQ's watchdog and the bridge's feedback-loss fault have their own tests: here they
    # are set so that a loaded test machine (the DAQ's thread starved for 10 ms, the bridge's
    # for 100 ms) cannot end the run before what it checks (enable, bridge_state, timeout)
    dev = device_from_description(fivebar, open_bus("virtual", channel), watchdog_timeout=30.0).start()
    sniffer = open_bus("virtual", channel)
    node, ns = bridge(backend="hardware", can__interface="virtual", can__channel=channel,
                      feedback_loss_limit=100000)
    ctl = Controller(ns, fivebar.model.joint_names, fivebar.model.effort_units,
                     lambda stamp, msg: np.array([0.02, 0.02]), False)
    spin = Spin(node, ctl)
    try:
        assert node.core.state_name == "disabled"              # hardware: no auto-enable
        assert wait_for(lambda: len(ctl.received) > 20, 30)
        assert node.core.snapshot()["counters"]["commands_applied"] == 0 and not dev.effort.any()
        # bridge_state: the other nodes see a disabled bridge that applies nothing
        assert wait_for(lambda: ctl.link and ctl.link[-1].state == "disabled", 10), ctl.link[-1:]
        assert not ctl.link[-1].closed and ctl.link[-1].epoch == 0 and ctl.link[-1].applied_ns == -1
        assert ctl.call(f"{ns}/enable").success
        assert wait_for(lambda: dev.effort.any(), 10)
        # ... then, within 20 ms of the first applied command, a closed loop in a new epoch
        assert wait_for(lambda: ctl.link[-1].closed, 10)
        s = ctl.link[-1]
        assert s.epoch == 1 and s.applied_ns >= s.accept_from_ns and s.commands_applied > 0
        # the controller stops: the loop opens (timeout), and the topic says so
        ctl.effort_of = lambda stamp, msg: None
        assert wait_for(lambda: ctl.link[-1].state == "timeout" and not ctl.link[-1].closed, 10)
        drain(sniffer)
    finally:
        spin.close()                                           # on_shutdown: zero output and disable
    frames = drain(sniffer, 0.3)
    assert command_sets(frames, 2)[-1][1] == [0, 0]
    ctl_frames = [P.CONTROL.decode_dict(m.data) for m in frames if m.arbitration_id == P.CONTROL.frame_id]
    assert ctl_frames[-1]["enable"] == 0
    assert node.core.transport.closed
    assert wait_for(lambda: dev.state == P.DEV_DISABLED, 10) and not dev.effort.any()
    dev.stop()
    sniffer.shutdown()


@pytest.mark.parametrize("params, name", [
    ({"backend": "simulated"}, "backend"),
    ({"mode": "fast"}, "mode"),
    ({"command_timeout": 0.0}, "command_timeout"),
    ({"robot": "no_such_robot"}, "robot"),
    ({"calibration__counts_per_rev": [8192]}, "calibration.counts_per_rev"),
    ({"calibration__counts_per_rev": [8192.0, 8192.0]}, "calibration.counts_per_rev"),
    ({"calibration__encoder_sign": [1, 2]}, "calibration.encoder_sign"),
    ({"effort_limits": [-1.0, 1.0]}, "effort_limits"),
    ({"joint_limits__lower": [2.0, 0.0]}, "joint_limits.lower"),
    ({"calibration__encoder_offset": [0, 1 << 24]}, "calibration.encoder_offset"),
    ({"can__options": "garbage"}, "can.options"),
    ({"can__bitrate": 5}, "can.bitrate"),
    ({"can__data_bitrate": 600_000}, "can.data_bitrate"),
    ({"backend": "hardware", "can__interface": "no_such_interface"}, "can.interface"),
    ({"realtime_priority": 50, "executor_priority": 50}, "executor_priority"),
    ({"executor_priority": 100}, "executor_priority"),
    ({"realtime_priority": 0, "executor_priority": 45}, "executor_priority"),
])
def test_bad_parameters_stop_the_node_naming_the_parameter(params, name):
    with pytest.raises(NodeConfigError, match=name.replace(".", r"\.")):
        bridge(**params)
