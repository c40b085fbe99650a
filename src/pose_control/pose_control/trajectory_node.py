"""Trajectory node: publishes chi_d, chi_dot_d, chi_ddot_d for every sample of the bridge.

Driven by ``joint_states``: when the sample stamped t_k arrives it publishes
``desired`` for the *next* sample, t_k + dt (and for t_k itself if that was not
published already, e.g. after a skipped sample), with the trajectory evaluated at
t - t_0, where t_0 is the stamp of the first sample on which the robot was found at
the trajectory's start pose (within ``max_start_error``).  The reference of a sample
is therefore at the controller before the sample's pose, and realtime and lockstep
runs use exactly the same reference.

The trajectory comes from the robot description (thesis experiment by default) and
``trajectory.*`` parameters override it; it is checked against the robot's workspace,
joint limits and singularity margin at start-up and the node refuses to start (exit
code 2, a message naming the problem) if it leaves them.
"""
from __future__ import annotations

if __name__ == "__main__":     # a process of its own: a stop signal from now on ends it cleanly
    from ros_plumbing import stop_signals
    stop_signals.install()

import math

import numpy as np
from rclpy.node import Node
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64MultiArray

from robot_models.base import ConfigError
from robot_models.trajectories import TrajectoryError, make_trajectory

from ros_plumbing import diagnostics as diag
from ros_plumbing import parameters as params
from ros_plumbing.messages import JointStateInput, desired_codec
from ros_plumbing.node_main import NodeConfigError, run, stream_qos

SCALAR_KEYS = ("radius", "omega", "kappa", "duration", "move_time")
ARRAY_KEYS = ("start", "center", "goal", "chi0", "A", "B", "C")


class TrajectoryNode(Node):
    def __init__(self, default_robot: str = "fivebar"):
        super().__init__("trajectory")
        self.desc = params.declare_robot(self, default_robot)
        self.model = m = self.desc.model
        self.mode, reliable = params.declare_mode(self)
        self.realtime_priority = params.declare_realtime_priority(self)
        self.scheduling = "normal"
        spec = dict(self.desc.trajectory)
        kind = params.declare(self, "trajectory.kind", spec.get("kind", "circle"),
                              "Trajectory kind (robot_models.trajectories.make_trajectory).",
                              choices=("circle", "ramped_harmonic", "point_to_point"))
        if kind != spec.get("kind"):
            spec = {"kind": kind}
        for key in SCALAR_KEYS:
            v = params.declare(self, f"trajectory.{key}", float(spec.get(key, math.nan)),
                               f"Trajectory {key} (SI units). NaN: not used / from the description.",
                               allow_nan=True)
            if not math.isnan(v):
                spec[key] = v
        for key in ARRAY_KEYS:
            v = params.declare_array(self, f"trajectory.{key}", f"Trajectory {key} (pose vector, SI units).")
            if v:
                spec[key] = v
        for key in list(spec):
            if key not in ("kind",) + SCALAR_KEYS + ARRAY_KEYS:
                raise NodeConfigError(f"robot description trajectory.{key}: not a trajectory parameter")
        self.max_start_error = params.declare(
            self, "max_start_error", 0.005, "Largest distance (m, or rad for angles) between the measured "
            "pose and the trajectory's start for the motion to begin.", lo=0.0, hi=1.0)
        try:
            self.traj = make_trajectory(spec, m.n)
            report = self.traj.validate(m)
        except (ConfigError, TrajectoryError) as exc:
            raise NodeConfigError(f"trajectory: {exc}") from None
        self.get_logger().info(
            f"{kind} trajectory of {self.traj.duration:.3f} s checked against {m.name}: smallest singularity "
            f"measure {report['min_margin']:.3f} at t = {report['min_margin_time']:.3f} s")
        self.codec = desired_codec(m.pose_names, m.pose_units)
        self.buf = np.zeros(3 * m.n)
        self.t0_ns = None
        self.last_published = None
        self.dt_ns = int(round(1e9 * params.declare(self, "dt", 0.001, "Sample period of the bridge (s).",
                                                    lo=1e-5, hi=0.1)))
        self.published = 0
        self.rejected = 0
        self.last_reason = ""
        self.throttle = diag.Throttle()
        self.pub = self.create_publisher(Float64MultiArray, "desired", stream_qos(reliable, depth=4))
        self.js_in = JointStateInput(m.joint_names)
        self.sub = self.create_subscription(JointState, "joint_states", self.on_joint_states, stream_qos(reliable),
                                            raw=True)
        self.diag_pub = self.create_publisher(diag.DiagnosticArray, "/diagnostics", 10)
        self.create_timer(0.5, self.publish_diagnostics)
        self.start_chi = self.traj.sample(0.0)[0]

    def on_joint_states(self, raw: bytes):
        stamp, q, _, why = self.js_in.read(raw)
        if stamp is None:
            self._reject(f"joint_states rejected: {why}")
            return
        if self.t0_ns is None:
            if q is None:
                self._reject(f"joint_states rejected: {why}")
                return
            fk = self.model.forward_kinematics(q)
            if not fk.success:
                self._reject(f"waiting: direct kinematics failed at q = {q.tolist()}: {fk.reason}")
                return
            err = float(np.abs(self.model.pose_error(self.start_chi, fk.chi)).max())
            if err > self.max_start_error:
                self._reject(f"waiting: the robot is {err:.4g} away from the trajectory start "
                             f"{self.start_chi.tolist()} (max_start_error {self.max_start_error})")
                return
            self.t0_ns = stamp
            self.get_logger().info(f"trajectory started at stamp {stamp} ns")
        if stamp < self.t0_ns:
            return
        if self.last_published is None or self.last_published < stamp:
            self._publish(stamp)
        self._publish(stamp + self.dt_ns)

    def _publish(self, stamp):
        self.traj.sample_flat((stamp - self.t0_ns) * 1e-9, self.buf)
        self.pub.publish(self.codec.serialized(stamp, self.buf))
        self.last_published = stamp
        self.published += 1

    def _reject(self, reason: str):
        self.rejected += 1
        self.last_reason = reason
        if self.throttle(reason[:20]):
            self.get_logger().warning(reason)

    def publish_diagnostics(self):
        t = 0.0 if self.t0_ns is None else (self.last_published - self.t0_ns) * 1e-9
        started = self.t0_ns is not None
        level = diag.OK if started else diag.WARN
        msg = "running" if started else (self.last_reason or "waiting for joint_states")
        st = diag.status(f"{self.get_namespace().strip('/')}/trajectory", self.model.name, level, msg, {
            "published": self.published, "rejected": self.rejected, "approx_time_s": t,
            "duration_s": self.traj.duration, "finished": started and t >= self.traj.duration,
            "scheduling": self.scheduling})
        self.diag_pub.publish(diag.diagnostics_msg(self, [st]))


def main(args=None, default_robot: str = "fivebar") -> int:
    return run(lambda: TrajectoryNode(default_robot), args)


if __name__ == "__main__":
    import sys
    sys.exit(main())
