"""The bridge node: ``ros2 run hw_bridge bridge --ros-args -p robot:=fivebar -p backend:=sim``.

A thin rclpy shell around :class:`hw_bridge.bridge.BridgeCore` (docs/INTERFACES.md,
docs/PROTOCOL.md):

* publishes ``joint_states`` (``sensor_msgs/JointState``, stamp ``t_k``) from the
  bridge's loop thread, 1 kHz;
* subscribes ``effort_command`` (``Float64MultiArray``, stamp in ``data[0:2]``) and
  hands each command to the core, which checks it and sends it on arrival;
* watches who publishes ``effort_command``: with more than one publisher the enable
  is refused naming them, and a second one appearing while enabled faults the bridge
  (one controller drives the robot);
* protects the mechanism (the description's ``protection`` section, through
  :class:`hw_bridge.protection.MechanismGuard`, checked by the core every sample);
* publishes ``/diagnostics`` at ``diagnostics_rate`` Hz;
* offers the ``enable`` and ``estop`` services (``std_srvs/Trigger``).

``backend:=sim`` starts the emulated DAQ + amplifiers + robot
(:mod:`hw_bridge.device`) in-process on a private ``virtual`` CAN channel;
``backend:=hardware`` opens ``can.interface``/``can.channel`` (any python-can
interface) and talks to whatever DAQ answers there - the lab's hardware, or
``sim_device`` on the same bus.  Every parameter is read-only, declared with a
description and range; a bad value stops the node at start-up (exit code 2) with
a message naming the parameter.
"""
from __future__ import annotations

if __name__ == "__main__":     # a process of its own: a stop signal from now on ends it cleanly
    from ros_plumbing import stop_signals
    stop_signals.install()

import collections
import dataclasses
import time
import itertools
import os
import struct
import sys

import numpy as np
import rclpy
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rclpy.event_handler import SubscriptionEventCallbacks
from rclpy.exceptions import ParameterUninitializedException
from rclpy.node import Node
from rclpy.parameter import Parameter
from rclpy.qos import QoSProfile
from rclpy.serialization import deserialize_message
from std_msgs.msg import Float64MultiArray
from sensor_msgs.msg import JointState
from std_srvs.srv import Trigger

from robot_models.base import ConfigError
from robot_models.description import load_description
from robot_models.simulation.signal_chain import SignalChain
from ros_plumbing import bridge_state
from ros_plumbing import diagnostics as diag
from ros_plumbing.stats import SampleAges
from ros_plumbing.cdr import JointStateWriter, locate_float64_multiarray
from ros_plumbing.messages import STAMP_WORDS, Rejection, check_stamp, check_words, effort_codec, joint_state
from ros_plumbing.node_main import (LOCKSTEP_HISTORY, NodeConfigError, freeze_start_up_objects, run, served_qos,
                                   stream_qos)
from ros_plumbing import parameters as params
from ros_plumbing.schema import Param, declare_parameters, rejects
from ros_plumbing.rt import raise_other_threads
from ros_plumbing.stalls import flat as stall_values
from .bridge import FAULT, ESTOP, TIMEOUT, BridgeConfig, BridgeConfigError, BridgeCore
from .device import DEFAULT_PEAK_TIME, DEFAULT_WATCHDOG, device_from_description
from .protection import MechanismGuard
from .simlink import SimLink
from .transport import Transport, TransportError, open_bus, parse_options

_SIM_CHANNELS = itertools.count()
_T = Parameter.Type
#: the interlock the node sets in the core while effort_command has more than one publisher
PUBLISHERS_INTERLOCK = "effort_command publishers"
#: the graph is asked for the publishers' names at least this often [s] (and at once when
#: the number of matched publishers changes)
PUBLISHER_RECHECK = 1.0
#: realtime auto-enable: once ``auto_enable_readers`` readers of joint_states matched (and
#: 0.3 s more), or, that parameter 0, once their number has not changed for MATCH_SETTLE_S
#: (readers matched up to 1.7 s apart here); at the latest AUTO_ENABLE_MAX_WAIT s after start.  The DDS matching of a
#: reader of another process stalled this whole process for 0.33 s (in 12 of ~60 start-ups
#: here), over the DAQ's 100 ms watchdog: it must happen while the DAQ is disabled.
MATCH_SETTLE_S = 2.0
AUTO_ENABLE_MAX_WAIT = 15.0


#: the bridge's parameters (ros_plumbing.schema), every one read-only: the shared ones
#: (robot: a name or a YAML path here, no robot_description) with the bridge's meaning
PARAMETERS = tuple(p.but(read_only=True) for p in (
    params.ROBOT.but(description="Robot description: a name in robot_models/robots or a YAML path"),
    Param("backend", "sim", "sim: emulated DAQ + amplifiers + robot on an in-process "
          "virtual CAN bus; hardware: the DAQ on can.interface/can.channel",
          choices=("sim", "hardware")),
    params.MODE.but(description="realtime: the bridge's 1 kHz thread owns the clock; lockstep "
                                "(emulated DAQ only): the plant advances when the command of each sample arrived"),
    Param("auto_enable", _T.BOOL, "Enable at start-up (default: true for sim, "
          "false for hardware, where the enable service must be called)"),
    Param("command_timeout", 0.02, "realtime: no fresh effort_command for this "
          "long [s] -> zero output (state timeout)", lo=0.001, hi=10.0),
    Param("lockstep_timeout", 1.0, "lockstep: wait this long [s] for the command "
          "of a sample, then apply zero for it", lo=0.001, hi=3600.0),
    Param("timeout_latch", False, "After a timeout, resume only after the enable "
          "service (false: resume with the next fresh command)"),
    Param("feedback_loss_limit", _T.INTEGER, "This many samples in a row without "
          "feedback from the DAQ -> fault (default: 10 for hardware, 100 for sim, "
          "where a busy PC is no hazard)", lo=1, hi=100000),
    params.QOS_RELIABLE.but(description="Reliable QoS for the effort_command subscription "
                                        "(default: best effort in realtime, reliable in lockstep; joint_states "
                                        "is published reliable, which serves both kinds of subscriber)"),
    Param("diagnostics_rate", 2.0, "/diagnostics publication rate [Hz]", lo=0.1, hi=50.0),
    params.REALTIME_PRIORITY.but(description=(
        "SCHED_FIFO priority of the 1 kHz loop thread (and of the emulator's with sim.inline:=false), as "
        "ros2_control does; needs CAP_SYS_NICE or an rtprio limit, else a warning and normal scheduling. 0: "
        "normal scheduling. Default: 50; for sim 0 in lockstep (no deadlines) and with sim.inline:=false (two "
        "FIFO threads starved the other nodes of a 2-core PC: docs/PERFORMANCE.md)")),
    Param("executor_priority", _T.INTEGER, "SCHED_FIFO priority of the bridge process's "
          "other threads (the executor that takes effort_command, the DDS threads), set "
          "below realtime_priority so that a command callback holding the Python GIL is "
          "not preempted by other processes while the loop waits for the GIL. 0: normal. "
          "Default: realtime_priority - 5 (0 when that is 0)", lo=0, hi=99),
    Param("velocity_filter_hz", _T.DOUBLE, "Cut-off of the velocity low-pass [Hz], 0 = plain "
          "difference (default: the robot description's)", lo=0.0, hi=1e5),
    Param("joint_limits.lower", _T.DOUBLE_ARRAY, "Lower joint limits [rad|m] (default: description)"),
    Param("joint_limits.upper", _T.DOUBLE_ARRAY, "Upper joint limits [rad|m] (default: description)"),
    Param("effort_limits", _T.DOUBLE_ARRAY, "Software effort limits [N*m|N]: commands are saturated "
          "to these (default: actuators[].effort_limit)"),
    Param("protection.velocity_limit", _T.DOUBLE_ARRAY, "Joint velocity beyond which the bridge "
          "brakes and faults [rad/s|m/s] (default: the description's protection.velocity_limit)"),
    Param("protection.position_margin", _T.DOUBLE_ARRAY, "The predicted stop must stay this far "
          "inside the joint limits [rad|m] (default: the description's protection.position_margin)"),
    Param("protection.singularity_guard", _T.DOUBLE, "Smallest singularity measure "
          "allowed at the predicted stop (default: the description's "
          "protection.singularity_guard)", lo=0.0, hi=0.99),
    Param("calibration.counts_per_rev", _T.INTEGER_ARRAY, "Encoder counts per motor revolution "
          "after quadrature x4 (default: description)"),
    Param("calibration.encoder_sign", _T.INTEGER_ARRAY, "+1/-1 per axis (default: description)"),
    Param("calibration.transmission", _T.DOUBLE_ARRAY, "Motor rad per joint rad|m (default: description)"),
    Param("calibration.torque_constant", _T.DOUBLE_ARRAY, "Motor torque constants [N*m/A] (default: "
          "description)"),
    Param("calibration.amplifier_gain", _T.DOUBLE_ARRAY, "Amplifier gains [A/V] (default: description)"),
    Param("calibration.encoder_offset", _T.INTEGER_ARRAY, "Counter reading at calibration.home "
          "[counts] (default: 0)"),
    Param("calibration.home", _T.DOUBLE_ARRAY, "Joint position at which the counters read "
          "calibration.encoder_offset (default: the model's home)"),
    Param("can.interface", "socketcan", "python-can interface of the hardware backend "
          "(socketcan, pcan, kvaser, slcan, virtual, ...)"),
    Param("can.channel", "can0", "CAN channel of the hardware backend (can0, vcan0, "
          "PCAN_USBBUS1, ...)"),
    Param("can.bitrate", 1_000_000, "Nominal bit rate [bit/s] (SocketCAN: set with ip link; "
          "used for the bus-load figure)", lo=10_000, hi=1_000_000),
    Param("can.fd", False, "Use the CAN FD layout (one command and one feedback frame per sample)"),
    Param("can.data_bitrate", 2_000_000, "CAN FD data-phase bit rate [bit/s]",
          lo=500_000, hi=12_000_000),
    Param("can.options", "", "Extra python-can bus arguments, 'key=value,key=value'",
          validator=rejects(parse_options, ValueError)),
    Param("can.ignore_unknown_ids", False, "Count frames with unknown ids instead "
          "of faulting (a bus shared with other nodes)"),
    Param("can.startup_timeout", 1.0, "Wait this long [s] for the DAQ's status "
          "at start-up, else fault", lo=0.0, hi=60.0),
    Param("sim.watchdog_timeout", DEFAULT_WATCHDOG, "sim: the emulated DAQ's own "
          "watchdog [s]", lo=0.002, hi=60.0),
    Param("sim.peak_time", DEFAULT_PEAK_TIME, "sim: seconds at peak current before "
          "the amplifier folds back to continuous current (0: no fold-back)",
          lo=0.0, hi=600.0),
    Param("sim.initial_q", _T.DOUBLE_ARRAY, "sim: initial joint position (default: description)"),
    Param("sim.holding_brake", True, "sim: the emulated robot is held at rest while its "
          "amplifiers are not enabled and until the first command after enable (so a "
          "robot under gravity does not fall while the stack starts). ASSUMPTION of the "
          "emulation; false: it moves from the start"),
    Param("sim.inline", True, "sim: the emulated DAQ answers each frame in the thread "
          "that sends it, over an in-process link (hw_bridge.simlink: no emulator "
          "thread, no hand-offs); false: the emulator on its own thread behind "
          "python-can's virtual bus"),
    Param("auto_enable_readers", 0, "realtime auto_enable: wait until this many subscribers of joint_states "
          "matched (the stack's nodes; the bringup and the launch files set it) before enabling, because the "
          "DDS matching of a reader stalled the bridge process for 0.33 s; 0: until their number has not "
          f"changed for {MATCH_SETTLE_S:g} s (at most {AUTO_ENABLE_MAX_WAIT:g} s)", lo=0, hi=1000),
))


class BridgeNode(Node):
    """hw_bridge: CAN bridge between the control stack and the DAQ (see module docstring)."""
    PARAMETERS = PARAMETERS

    def __init__(self, node_name: str = "hw_bridge", default_robot: str = "fivebar", own_process: bool = False,
                 **kwargs):
        self._default_robot = default_robot
        self._own_process = bool(own_process)
        super().__init__(node_name, **kwargs)
        self.device = None
        self.core = None
        self.sim_channel = None
        self.sim_link = None
        self._transports = []
        try:
            self._build()
        except BaseException:
            self._cleanup()
            raise

    # ============================================================ parameters
    def _get(self, name):
        try:
            return self.get_parameter(name).value
        except ParameterUninitializedException:
            return None

    def _array(self, name, n, where, *, integer=False, positive=False, signs=False, lo=None, hi=None):
        value = self._get(name)
        if value is None:
            return None
        arr = list(value)
        if len(arr) != n:
            raise NodeConfigError(f"{name}: expected {n} values (one per joint {', '.join(where)}), got {len(arr)}")
        a = np.asarray(arr, dtype=np.int64 if integer else float)
        if not integer and not np.all(np.isfinite(a)):
            raise NodeConfigError(f"{name}: values must be finite, got {arr}")
        if positive and np.any(a <= 0):
            raise NodeConfigError(f"{name}: values must be > 0, got {arr}")
        if signs and np.any(np.abs(a) != 1):
            raise NodeConfigError(f"{name}: values must be +1 or -1, got {arr}")
        if lo is not None and (np.any(a < lo) or np.any(a > hi)):
            raise NodeConfigError(f"{name}: values must be in [{lo}, {hi}], got {arr}")
        return a

    def _build(self):
        v = declare_parameters(self, PARAMETERS, {"robot": self._default_robot})
        robot, backend, mode, auto_enable = v["robot"], v["backend"], v["mode"], v["auto_enable"]
        command_timeout, lockstep_timeout = v["command_timeout"], v["lockstep_timeout"]
        timeout_latch = v["timeout_latch"]
        loss_limit, qos_reliable, diag_rate = v["feedback_loss_limit"], v["qos_reliable"], v["diagnostics_rate"]
        prio, exec_prio, vf = v["realtime_priority"], v["executor_priority"], v["velocity_filter_hz"]
        guard_param = v["protection.singularity_guard"]
        interface, channel, bitrate, fd = v["can.interface"], v["can.channel"], v["can.bitrate"], v["can.fd"]
        data_bitrate, options, ignore_unknown = v["can.data_bitrate"], v["can.options"], v["can.ignore_unknown_ids"]
        startup_timeout, sim_watchdog = v["can.startup_timeout"], v["sim.watchdog_timeout"]
        sim_peak_time = v["sim.peak_time"]
        sim_brake, sim_inline = v["sim.holding_brake"], v["sim.inline"]
        if bitrate > 0 and data_bitrate < bitrate:
            raise NodeConfigError(f"can.data_bitrate: {data_bitrate} is below can.bitrate {bitrate}")
        opts = parse_options(options)          # valid: _options_problem
        try:
            desc = load_description(robot)
        except (ConfigError, OSError) as exc:
            raise NodeConfigError(f"robot: {exc}") from None
        if desc.chain is None:
            raise NodeConfigError(f"robot: {robot!r} has no actuators/daq section (needed by the bridge)")
        model = desc.model
        n = model.n
        names = tuple(model.joint_names)
        self.description = desc
        self.joint_names = names
        self.lockstep = mode == "lockstep"
        self.backend = backend

        chain = self._calibrated_chain(desc.chain, names)
        home = self._array("calibration.home", n, names)
        home = model.home() if home is None else home
        offset = self._array("calibration.encoder_offset", n, names, integer=True, lo=0, hi=desc.chain.mod - 1)
        lower = self._array("joint_limits.lower", n, names)
        upper = self._array("joint_limits.upper", n, names)
        limits = desc.joint_limits
        if lower is not None or upper is not None:
            if limits is None and (lower is None or upper is None):
                raise NodeConfigError("joint_limits.lower/upper: the description has no limits; give both")
            lower = limits[0] if lower is None else lower
            upper = limits[1] if upper is None else upper
            if np.any(lower >= upper):
                raise NodeConfigError(f"joint_limits.lower: must be < joint_limits.upper, got {lower.tolist()} "
                                      f"and {upper.tolist()}")
            limits = (lower, upper)
        if desc.protection is None:
            raise NodeConfigError(f"robot: {robot!r} has no protection section (the bridge enforces the "
                                  "mechanism's limits from it)")
        overrides = {k: self._array(f"protection.{k}", n, names, positive=k == "velocity_limit", lo=0.0,
                                    hi=np.inf) for k in ("velocity_limit", "position_margin")}
        overrides = {k: v for k, v in overrides.items() if v is not None}
        if guard_param is not None:
            overrides["singularity_guard"] = float(guard_param) if guard_param > 0 else None
        protection = dataclasses.replace(desc.protection, **overrides)
        try:
            guard = MechanismGuard(model, protection, chain, limits, 1e-3)
        except ValueError as exc:
            raise NodeConfigError(str(exc)) from None
        q0 = self._array("sim.initial_q", n, names)
        if auto_enable is None:
            auto_enable = backend == "sim"
        if prio is None:
            prio = 0 if backend == "sim" and (self.lockstep or not sim_inline) else 50
        if exec_prio is None:
            exec_prio = max(prio - 5, 0) if prio > 0 else 0
        if exec_prio > 0 and exec_prio >= prio:
            raise NodeConfigError(f"executor_priority: must be below realtime_priority ({prio}) so that the "
                                  f"loop thread preempts the executor, got {exec_prio}")
        if loss_limit is None:
            loss_limit = 100 if backend == "sim" else 10
        self.reliable = (self.lockstep if qos_reliable is None else bool(qos_reliable))
        cfg = BridgeConfig(chain=chain, home=home, joint_names=names, dt=1e-3, lockstep=self.lockstep, fd=fd,
                           velocity_filter_hz=desc.velocity_filter_hz if vf is None else float(vf),
                           joint_limits=limits, encoder_offset=offset, command_timeout=command_timeout,
                           lockstep_timeout=lockstep_timeout, timeout_latch=timeout_latch,
                           feedback_loss_limit=loss_limit, ignore_unknown_ids=ignore_unknown,
                           auto_enable=auto_enable, startup_timeout=startup_timeout, realtime_priority=prio,
                           guard=guard)
        try:
            cfg.validate()
        except BridgeConfigError as exc:
            raise NodeConfigError(str(exc)) from None

        # ----------------------------------------------------------- the bus
        try:
            if backend == "sim" and sim_inline:
                ch = self.sim_channel = f"hw_bridge-sim-{os.getpid()}-{next(_SIM_CHANNELS)}"
                link = self.sim_link = SimLink(ch, fd)
                dev_bus = Transport(link.daq_bus, fd=fd, bitrate=bitrate, data_bitrate=data_bitrate,
                                    name=f"sim:{ch}")
                self._transports.append(dev_bus)
                self.device = device_from_description(desc, dev_bus, initial_q=q0, watchdog_timeout=sim_watchdog,
                                                      peak_time=sim_peak_time, fd=fd,
                                                      holding_brake=sim_brake)
                self.device.serve_inline(link)
                bus = Transport(link.bridge_bus, fd=fd, bitrate=bitrate, data_bitrate=data_bitrate,
                                name=f"sim:{ch}")
                self.hardware_id = f"sim (in-process link {ch})"
            elif backend == "sim":
                ch = self.sim_channel = f"hw_bridge-sim-{os.getpid()}-{next(_SIM_CHANNELS)}"
                dev_bus = open_bus("virtual", ch, bitrate, fd, data_bitrate, name=f"sim:{ch}")
                self._transports.append(dev_bus)
                self.device = device_from_description(desc, dev_bus, initial_q=q0, watchdog_timeout=sim_watchdog,
                                                      peak_time=sim_peak_time, fd=fd,
                                                      holding_brake=sim_brake)
                self.device.start(priority=prio)
                bus = open_bus("virtual", ch, bitrate, fd, data_bitrate, name=f"sim:{ch}")
                self.hardware_id = f"sim (virtual CAN {ch})"
            else:
                bus = open_bus(interface, channel, bitrate, fd, data_bitrate, opts)
                self.hardware_id = f"{interface}:{channel}"
        except TransportError as exc:
            raise NodeConfigError(f"can.interface/can.channel: {exc}") from None
        self._transports.append(bus)

        # -------------------------------------------------------- ROS side
        qos = stream_qos(self.reliable)
        self._codec = effort_codec(names, model.effort_units)
        # reliable: best-effort and reliable subscribers are both served (ros_plumbing.node_main.served_qos)
        self._js_pub = self.create_publisher(JointState, "joint_states",
                                             served_qos(LOCKSTEP_HISTORY if self.lockstep else 0))
        # the 1 kHz messages in their serialized form (ros_plumbing.cdr), where the
        # middleware's encoding is the one the writer checked; message objects otherwise
        self._js_writer = JointStateWriter(names)
        self._js_msg = None
        if not self._js_writer.usable:
            self.get_logger().info(f"joint_states: publishing message objects ({self._js_writer.why_not})")
        self._diag_pub = self.create_publisher(DiagnosticArray, "/diagnostics", QoSProfile(depth=10))
        self._n_words = STAMP_WORDS + n
        self._words = struct.Struct(f"<{self._n_words}d")
        # a publisher matched or lost: look at once who publishes (_check_publishers)
        self._cmd_publishers = (1, "")            # (count, names) last seen
        self._publishers_checked = -1e9
        events = SubscriptionEventCallbacks(matched=lambda info: self._check_publishers(force=True))
        self._sub = self.create_subscription(Float64MultiArray, "effort_command", self._on_command_raw, qos,
                                             raw=True, event_callbacks=events)
        self._srv_enable = self.create_service(Trigger, "enable", self._on_enable)
        self._srv_estop = self.create_service(Trigger, "estop", self._on_estop)
        self._diag_timer = self.create_timer(1.0 / diag_rate, self._publish_diagnostics)
        # state changes are queued by the loop thread and logged from the executor: an rclpy
        # log call costs 0.25 ms (16 ms the first time), too much inside the 1 kHz loop
        self._events = collections.deque(maxlen=200)
        self._event_timer = self.create_timer(0.1, self._log_events)
        # bridge_state: published at once on a change of state (from the thread that
        # changed it: the EventsExecutor has no guard conditions), within 20 ms when the
        # loop closes or opens without a change of state, else at 10 Hz
        self._state_pub = self.create_publisher(DiagnosticStatus, bridge_state.TOPIC, bridge_state.qos())
        self._state_last = (None, 0.0)
        self._state_timer = self.create_timer(0.02, self._publish_link_state)
        self._pub_timer = self.create_timer(0.1, self._check_publishers)
        self.get_logger().info(
            f"{robot} ({n} axes) via {self.hardware_id}, {mode}, {'CAN FD' if fd else 'classic CAN'} layout, "
            f"QoS {'reliable' if self.reliable else 'best effort'}, auto_enable {auto_enable}")
        stamp0 = 0 if self.lockstep else self.get_clock().now().nanoseconds
        self.ages = SampleAges("joint_states_out")     # the per-hop budget's first point
        self.core = BridgeCore(cfg, bus, on_sample=self._publish_sample, stamp0_ns=stamp0,
                               on_event=self._on_core_event)
        # executor_priority for every thread of this process, when the process is the
        # bridge's (main(); not a test's): after the DDS threads exist and before the loop
        # thread starts, so that no thread of this process that may hold the GIL runs with
        # normal priority once the loop runs (it inherits FIFO and raises itself above it).
        # The executor's threads, created later by this thread, inherit the policy too.
        self.executor_scheduling = "normal (not applied: the node is not its process's main)"
        if self._own_process:
            self.executor_scheduling = raise_other_threads(exec_prio)
            if self.executor_scheduling.startswith("normal (") or "failed" in self.executor_scheduling:
                self.get_logger().warning(f"executor_priority: {self.executor_scheduling}; expect more "
                                          "missed deadlines on a busy machine")
            # no full collection of the start-up objects once the loop runs (130-600 ms on a
            # busy VM: over the DAQ's 100 ms watchdog): collected and frozen now
            freeze_start_up_objects(collect=True)
        self._settle = None
        self._readers_expected = v["auto_enable_readers"]
        if auto_enable and not self.lockstep:
            self.core.hold_auto_enable("the readers of joint_states are still matching (DDS discovery)")
            self._settle = {"count": -1, "since": time.monotonic(), "t0": time.monotonic()}
            self._settle_timer = self.create_timer(0.05, self._settle_auto_enable)
        self.core.start()

    def open_sim_bus(self) -> Transport:
        """``backend:=sim``: another node on the bus between the bridge and the emulator
        (it sees their frames and may send its own); the caller shuts it down."""
        if self.sim_link is not None:
            return Transport(self.sim_link.open_node(), fd=self.sim_link.fd, name=f"sim:{self.sim_channel}")
        if self.sim_channel is None:
            raise RuntimeError("open_sim_bus: the hardware backend has no simulated bus")
        return open_bus("virtual", self.sim_channel, fd=self.core.cfg.fd)

    def _calibrated_chain(self, chain: SignalChain, names) -> SignalChain:
        n = chain.n
        overrides = {
            "encoder_counts_per_rev": self._array("calibration.counts_per_rev", n, names, integer=True, positive=True),
            "encoder_sign": self._array("calibration.encoder_sign", n, names, integer=True, signs=True),
            "transmission": self._array("calibration.transmission", n, names, positive=True),
            "torque_constant": self._array("calibration.torque_constant", n, names, positive=True),
            "amplifier_gain": self._array("calibration.amplifier_gain", n, names, positive=True),
            "effort_limit": self._array("effort_limits", n, names, positive=True),
        }
        specs = []
        for i, spec in enumerate(chain.actuators):
            changes = {}
            for field_name, arr in overrides.items():
                if arr is not None:
                    v = arr[i]
                    changes[field_name] = int(v) if field_name in ("encoder_counts_per_rev", "encoder_sign") \
                        else float(v)
            specs.append(dataclasses.replace(spec, **changes) if changes else spec)
        new = SignalChain(specs, chain.daq)
        over = new.effort_limit > new.peak_effort
        if np.any(over):
            self.get_logger().warning(
                f"effort_limits: above what the amplifiers can deliver at peak current on "
                f"{[names[i] for i in np.flatnonzero(over)]} ({new.peak_effort[over].tolist()})")
        return new

    # ============================================================ callbacks
    def _publish_sample(self, s) -> None:
        try:
            if self._js_writer.usable:
                self._js_pub.publish(self._js_writer.fill(s.stamp_ns, s.position_list, s.velocity_list, s.effort_list))
            else:
                self._js_msg = joint_state(s.stamp_ns, self.joint_names, s.position, s.velocity, s.effort,
                                           msg=self._js_msg)
                self._js_pub.publish(self._js_msg)
            self.ages.offset_ns = self.core.monotonic_offset_ns
            self.ages.mark("joint_states_out", s.stamp_ns)
        except Exception as exc:  # noqa: BLE001 - e.g. the context shutting down under the loop thread
            if rclpy.ok():
                self.get_logger().error(f"joint_states publish failed: {exc}", throttle_duration_sec=1.0)

    def _on_command_raw(self, raw: bytes) -> None:
        """effort_command as received (serialized): the common little-endian form is read
        in place (ros_plumbing.cdr); anything else goes through rclpy's deserializer."""
        found = locate_float64_multiarray(raw)
        if found is None:
            try:
                msg = deserialize_message(raw, Float64MultiArray)
            except Exception as exc:  # noqa: BLE001 - bytes rclpy cannot read either
                self._command_rejected(Rejection("layout", f"layout: message cannot be deserialized ({exc})"))
                return
            self._on_command(msg)
            return
        data_offset, count, off = found
        why = check_words(data_offset, count, self._n_words)
        if why is None:
            words = self._words.unpack_from(raw, off)
            why = check_stamp(words[0], words[1])
        if why is not None:
            self._command_rejected(why)
            return
        # NaN/Inf in the payload: the core rejects and counts it (nonfinite)
        self._submit(int(words[0]) * 1_000_000_000 + int(words[1]), words[STAMP_WORDS:])

    def _on_command(self, msg: Float64MultiArray) -> None:
        stamp, payload, reason = self._codec.decode(msg)
        if stamp is None:
            self._command_rejected(reason)
            return
        self._submit(stamp, payload)

    def _command_rejected(self, why: Rejection) -> None:
        self.core.reject(why.kind, why.text)
        self.get_logger().warning(f"effort_command rejected: {why.text}", throttle_duration_sec=1.0)

    def _submit(self, stamp: int, payload) -> None:
        why = self.core.submit(stamp, payload)
        if why:
            self.get_logger().warning(f"effort_command: {why}", throttle_duration_sec=1.0)

    def _on_enable(self, request, response):
        response.success, response.message = self.core.enable()
        self.get_logger().info(f"enable: {response.message}")
        return response

    def _on_estop(self, request, response):
        response.success, response.message = self.core.estop()
        self.get_logger().warning(f"estop: {response.message}")
        return response

    def _on_core_event(self, level, text) -> None:
        """From the loop thread (or a service): queue the log line, publish the state now
        (a state change is rare: its 0.1 ms here cost nothing on the 1 kHz path)."""
        self._events.append((level, text))
        try:
            self._publish_link_state()
        except Exception:  # noqa: BLE001 - e.g. the context shutting down under the loop thread
            pass

    def _check_publishers(self, force: bool = False) -> None:
        """More than one publisher on effort_command: the core's interlock (no enable; a
        fault if enabled), logged as an ERROR naming them.  The number of matched
        publishers (cheap) every 0.1 s and on every matched/unmatched event, their
        names from the ROS graph when it changes or every PUBLISHER_RECHECK s.
        Subscribers (the recorder, ``ros2 topic echo``) are not publishers."""
        if self.core is None or not rclpy.ok():
            return
        matched = self._sub.get_publisher_count()
        now = time.monotonic()
        if not force and matched == self._cmd_publishers[0] and now - self._publishers_checked < PUBLISHER_RECHECK:
            return
        self._publishers_checked = now
        infos = self.get_publishers_info_by_topic(self._sub.topic_name)
        names = [f"{i.node_namespace.rstrip('/')}/{i.node_name}" for i in infos]
        unknown = [i for i, nm in enumerate(names) if "_NODE_NAME_UNKNOWN_" in nm]
        for i in unknown:                      # discovered, its node not yet: ask again at the next tick
            names[i] = "a node not yet named in the ROS graph"
            self._publishers_checked = -1e9
        if len(set(names)) < len(names):       # the same node name twice: tell them apart by GID
            names = [f"{nm} (gid {bytes(i.endpoint_gid).hex()})" for nm, i in zip(names, infos)]
        count = max(matched, len(infos))
        text = ", ".join(sorted(names)) + ("" if count <= len(infos) else
                                            f" and {count - len(infos)} not yet in the ROS graph")
        if (count, text) == self._cmd_publishers:
            return
        self._cmd_publishers = (count, text)
        log = self.get_logger()
        if count > 1:
            reason = (f"{count} publishers on {self._sub.topic_name}: {text}; one controller must drive the "
                      "bridge (stop the others)")
            log.error(reason)
            self.core.set_interlock(PUBLISHERS_INTERLOCK, reason)
        else:
            log.info(f"{self._sub.topic_name}: {count} publisher{'' if count == 1 else 's'}"
                     f"{': ' + text if text else ''}")
            self.core.set_interlock(PUBLISHERS_INTERLOCK, "")

    def _settle_auto_enable(self) -> None:
        """Release the realtime auto-enable once the readers of joint_states stopped
        changing for MATCH_SETTLE_S (at least one), or after AUTO_ENABLE_MAX_WAIT."""
        st = self._settle
        if st is None:
            return
        now = time.monotonic()
        count = self._js_pub.get_subscription_count()
        commanders = self._sub.get_publisher_count()
        if (count, commanders) != (st["count"], st.get("commanders")):
            st["count"], st["commanders"], st["since"] = count, commanders, now
        if commanders == 0:
            # no controller yet: its publisher's matching froze the bridge too (a controller
            # started last, the bridge enabled: the DAQ's watchdog tripped), and enabling
            # without one only times out; wait for it, however long
            self.core.hold_auto_enable("no publisher of effort_command yet (the controller)")
            return
        self.core.hold_auto_enable("the readers of joint_states are still matching (DDS discovery)")
        want = self._readers_expected
        settled = (count >= want and now - st["since"] >= 0.3) if want else (count > 0 and now - st["since"] >= MATCH_SETTLE_S)
        if settled or now - st["t0"] >= AUTO_ENABLE_MAX_WAIT:
            self._settle = None
            self._settle_timer.cancel()
            self.core.hold_auto_enable("")
            self._events.append((20, f"auto_enable: {count} reader(s) of joint_states matched, "
                                     f"{'settled' if settled else 'not settled'} after {now - st['t0']:.1f} s"))

    def _publish_link_state(self) -> None:
        if self.core is None or not rclpy.ok():
            return
        s = bridge_state.BridgeState(**self.core.link_state())
        now = self.get_clock().now().nanoseconds * 1e-9
        key = (s.state, s.reason, s.applying, s.epoch)
        if key == self._state_last[0] and now - self._state_last[1] < 0.1:
            return
        self._state_last = (key, now)
        self._state_pub.publish(bridge_state.encode(s, self.get_fully_qualified_name(), self.hardware_id))

    def _log_events(self):
        log = self.get_logger()
        while self._events:
            level, text = self._events.popleft()
            if level >= 40:
                log.error(text)
            elif level >= 30:
                log.warning(text)
            else:
                log.info(text)

    def _publish_diagnostics(self) -> None:
        snap = self.core.snapshot()
        st = DiagnosticStatus()
        st.name = f"{self.get_fully_qualified_name()}: CAN bridge"
        st.hardware_id = self.hardware_id
        state = self.core.state
        st.level = (DiagnosticStatus.ERROR if state == FAULT else
                    DiagnosticStatus.WARN if state in (ESTOP, TIMEOUT) else DiagnosticStatus.OK)
        st.message = f"{snap['state']}: {snap['reason']}"
        also = [c for c in snap["fault_causes"] if c != snap["reason"]]
        if also:
            st.message += "; and also: " + "; ".join(also)
        values = diagnostic_values(snap) + [(k, diag.fmt(v)) for k, v in self.ages.summary().items()] + [
                                            ("executor_scheduling", getattr(self, "executor_scheduling", "not set")),
                                            ("effort_command_publishers", "{}: {}".format(*self._cmd_publishers))]
        st.values = [KeyValue(key=k, value=v) for k, v in values]
        arr = DiagnosticArray()
        arr.header.stamp = self.get_clock().now().to_msg()
        arr.status = [st]
        self._diag_pub.publish(arr)

    # ============================================================ shutdown
    def on_shutdown(self) -> None:
        """Zero output, disable, stop the loop and the emulator, close the bus (node_main.run)."""
        self._cleanup()

    def _cleanup(self) -> None:
        if self.core is not None:
            self.core.shutdown()
            if getattr(self, "_events", None):
                self._log_events()
        if self.device is not None:
            self.device.stop()
        for t in self._transports:
            t.shutdown()


def diagnostic_values(snap: dict) -> list[tuple[str, str]]:
    """Flatten a core snapshot into (key, value) strings for DiagnosticStatus.values."""
    out = [("state", snap["state"]), ("mode", snap["mode"]), ("sample", str(snap["sample"])),
           ("scheduling", snap["scheduling"])]
    for name in ("loop_period_us", "tick_lateness_us", "loop_work_us", "loop_cpu_us", "command_age_us"):
        s = snap[name]
        for q in ("p50", "p99", "max"):
            out.append((f"{name[:-3]}_{q}_us", f"{s[q]:.1f}"))
    age = snap["last_command_age_ms"]
    out.append(("last_command_age_ms", "none" if age is None else f"{age:.1f}"))
    for k, v in snap["counters"].items():
        out.append((k, str(v)))
    for k, v in snap["rejected"].items():
        out.append((f"rejected_{k}", str(v)))
    can = snap["can"]
    for k in ("frames_sent", "frames_received", "send_errors", "recv_errors", "error_frames", "own_echoes", "echo",
              "foreign_commander", "foreign_last"):
        out.append((f"can_{k}", str(can[k])))
    out.append(("fault_causes", "; ".join(snap["fault_causes"])))
    out.append(("can_bus_load_percent", f"{100.0 * can['bus_load']:.1f}"))
    out.append(("can_bus_state", can["bus_state"]))
    out.append(("can_layout", can["layout"]))
    dev = snap["device"]
    out.append(("device_state", dev.get("state", "unknown")))
    for k in ("emulated", "watchdog_trips", "rx_errors", "ilim_mask"):
        if k in dev:
            out.append((f"device_{k}", str(dev[k])))
    out.append(("device_last_error", dev.get("last_error", "")))
    prot = snap.get("protection")
    if prot is not None:
        out.append(("protection_violation", prot["violation"]))
        out.append(("protection_brake", prot["brake"] or "off"))
        if prot["min_margin"] is not None:
            out.append(("protection_min_margin", f"{prot['min_margin']:.4g}"))
        out.append(("protection_max_speed_ratio", f"{prot['max_speed_ratio']:.3g}"))
        out.append(("protection_max_stop_distance", f"{prot['max_stop_distance']:.4g}"))
        for q in ("p50", "p99", "max"):
            out.append((f"protection_check_{q}_us", f"{prot['cost_us'][q]:.1f}"))
    out.append(("interlocks", "; ".join(snap.get("interlocks", {}).values())))
    return out + stall_values(snap["stalls"])


def main(args=None, default_robot: str = "fivebar") -> int:
    return run(lambda: BridgeNode(default_robot=default_robot, own_process=True), args)


if __name__ == "__main__":
    sys.exit(main())
