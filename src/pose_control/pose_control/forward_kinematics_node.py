"""Forward-kinematics node: joint_states -> pose (chi, chi_dot, rho, rho_dot) and configuration.

For every sample it solves the direct kinematics (keeping the assembly mode / the
numerical branch continuous by starting from the previous configuration), computes
chi_dot = J_A q_dot, and publishes ``pose`` (Float64MultiArray: chi, chi_dot, rho,
rho_dot, stamped with the sample) and ``configuration`` (JointState of the active and passive
joints, and of the extra joints the robot's URDF needs, for visualisation: robot_state_publisher
reads it), and at ``markers_rate`` the robot as a MarkerArray on ``markers`` (pose_control.markers).  A sample it cannot solve (no assembly, singular) is not
published, so nothing downstream acts on it; the reason goes to the log (throttled)
and to /diagnostics, with the singularity margins.  ``joint_states`` not received for
``input_timeout`` is reported (ERROR in /diagnostics with its age, once in the log).
"""
from __future__ import annotations

if __name__ == "__main__":     # a process of its own: a stop signal from now on ends it cleanly
    from ros_plumbing import stop_signals
    stop_signals.install()

import time

import numpy as np
from rclpy.node import Node
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray

from ros_plumbing import diagnostics as diag
from ros_plumbing import parameters as params
from ros_plumbing.inputs import BridgeLink, InputWatch, check_all, with_inputs
from ros_plumbing.messages import JointStateInput, joint_state, pose_codec
from ros_plumbing.stats import RollingStats, SampleAges
from ros_plumbing.node_main import run, served_qos, stream_qos
from ros_plumbing.schema import Param

from .markers import MAX_RATE_HZ, MarkerPublisher
from .robot_view import view_for


#: forward kinematics' parameters (ros_plumbing.schema)
PARAMETERS = params.PIPELINE + (
    Param("configuration_divider", 10, "Publish `configuration` (for visualisation) every this many samples "
          "(10: 100 Hz at 1 kHz); `pose` is published every sample.", lo=1, hi=1000),
    params.INPUT_TIMEOUT,
    Param("markers_rate", 20.0, "Rate of the MarkerArray on `markers` [Hz], from a timer with the latest "
          "configuration (0: off).", lo=0.0, hi=MAX_RATE_HZ),
    Param("markers_frame", "", "frame_id of the markers (empty: the URDF's base link, base_link)."))


class ForwardKinematicsNode(Node):
    PARAMETERS = PARAMETERS

    def __init__(self, default_robot: str = "fivebar"):
        super().__init__("forward_kinematics")
        values, reliable = params.declare_pipeline(self, default_robot, PARAMETERS)
        self.model = m = self.desc.model
        self.scheduling = "normal"
        self.config_divider = values["configuration_divider"]
        self.input_timeout = values["input_timeout"]
        self.codec = pose_codec(m)
        self.config_msg = None
        self.payload = np.zeros(2 * m.n + 2 * m.m)
        self.previous_rho = None
        self.published = 0
        self.failed = 0
        self.rejected = 0
        self.last_reason = ""
        self.min_margins = {}
        self.compute_us = RollingStats()
        self.ages = SampleAges("joint_states_in", "pose_out")
        self.throttle = diag.Throttle()
        qos = stream_qos(reliable)
        self.pose_pub = self.create_publisher(Float64MultiArray, "pose", qos)
        # reliable: robot_state_publisher and default-QoS subscribers are served too
        self.config_pub = self.create_publisher(JointState, "configuration", served_qos())
        self.js_in = JointStateInput(m.joint_names)
        # raw: the bytes are read in place (ros_plumbing.cdr), rclpy's message objects cost ~10x
        self.sub = self.create_subscription(JointState, "joint_states", self.on_joint_states, qos, raw=True)
        self.js_watch = InputWatch("joint_states", self.input_timeout, self.get_logger())
        # only for the bridge's clock offset (the per-hop latency budget), not a watched input
        self.link = BridgeLink(self, self.input_timeout)
        self.diag_pub = self.create_publisher(diag.DiagnosticArray, "/diagnostics", 10)
        self.create_timer(0.5, self.publish_diagnostics)
        self.create_timer(0.1, self._check_inputs)
        self._visualisation(values["markers_rate"], values["markers_frame"])
        # compile / load the kernels now, not on the first live sample
        m.state_from_joints(m.home(), np.zeros(m.n))

    def on_joint_states(self, raw: bytes):
        t0 = time.perf_counter_ns()
        stamp, q, qd, why = self.js_in.read(raw)
        self.js_watch.seen()
        self.ages.offset_ns = self.link.monotonic_offset_ns
        if stamp is not None:
            self.ages.mark("joint_states_in", stamp)
        if q is None:
            self.rejected += 1
            self._warn(f"joint_states rejected: {why}")
            return
        st = self.model.state_from_joints(q, qd, guess=self.previous_rho)
        if not st.ok:
            self.failed += 1
            self._warn(f"sample not published: {st.reason}")
            return
        self.previous_rho = st.rho.copy()
        n, mm = self.model.n, self.model.m
        p = self.payload
        p[:n] = st.chi
        p[n:2 * n] = st.chi_dot
        p[2 * n:2 * n + mm] = st.rho
        p[2 * n + mm:] = st.rho_dot
        self.pose_pub.publish(self.codec.serialized(stamp, p))
        self.ages.mark("pose_out", stamp)
        if self.published % self.config_divider == 0:
            self._publish_configuration(stamp, st)
        self.published += 1
        for k, v in st.margins.items():
            if v < self.min_margins.get(k, np.inf):
                self.min_margins[k] = v
        self.compute_us.add((time.perf_counter_ns() - t0) / 1e3)

    def _check_inputs(self):
        if check_all([self.js_watch]):
            self.publish_diagnostics()

    # ------------------------------------------------------ visualisation
    def _visualisation(self, rate: float, frame: str):
        """configuration's joints (the URDF's) and the markers (pose_control.robot_view, .markers)."""
        try:
            self.view = view_for(self.desc)
        except ValueError:                       # a robot without a URDF: rho only, no markers
            self.view = None
        m = self.model
        self.names = list(self.view.configuration_names if self.view else (*m.joint_names, *m.passive_names))
        self.markers = MarkerPublisher(self, self.view, rate if self.view else 0.0, frame)

    def _publish_configuration(self, stamp, st):
        pos, vel = st.rho, st.rho_dot
        if self.view is not None and len(self.names) > len(pos):
            extra, rates = self.view.extra(st.rho, st.chi, st.rho_dot, st.chi_dot)
            pos, vel = np.concatenate([pos, extra]), np.concatenate([vel, rates])
        self.config_msg = joint_state(stamp, self.names, pos, vel, [], self.config_msg)
        self.config_pub.publish(self.config_msg)
        if self.markers.pub is not None:
            self.markers.update(stamp, np.array(pos))      # a copy: the timer reads it later

    def _warn(self, reason):
        self.last_reason = reason
        if self.throttle(reason[:24]):
            self.get_logger().warning(reason)

    def publish_diagnostics(self):
        level, msg = diag.OK, "ok"
        margin = min(self.min_margins.values()) if self.min_margins else 1.0
        if self.failed:
            level, msg = diag.ERROR, self.last_reason
        elif margin < self.model.singularity_margin:
            level, msg = diag.WARN, f"near a singularity: smallest measure {margin:.3f}"
        level, msg, ages = with_inputs(level, msg, [self.js_watch])
        values = {"published": self.published, "failed": self.failed, "rejected": self.rejected,
                  "compute_us": self.compute_us.summary(), **ages, **self.ages.summary()}
        values.update({f"min_{k}": v for k, v in self.min_margins.items()})
        values["scheduling"] = self.scheduling
        self.min_margins = {}
        st = diag.status(f"{self.get_namespace().strip('/')}/forward_kinematics", self.model.name, level, msg,
                           values)
        self.diag_pub.publish(diag.diagnostics_msg(self, [st]))


def main(args=None, default_robot: str = "fivebar") -> int:
    return run(lambda: ForwardKinematicsNode(default_robot), args)


if __name__ == "__main__":
    import sys
    sys.exit(main())
