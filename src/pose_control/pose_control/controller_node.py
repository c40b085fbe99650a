"""Pose-space controller node.

Computes the effort for sample k when it holds both ``pose`` and ``desired`` stamped
t_k (they travel in parallel from the same joint_states sample), and publishes
``effort_command`` stamped t_k and ``controller_state``.  It sends nothing while an
input is missing, malformed, mismatched or while the law refuses (singular state,
unreachable desired pose) — the bridge's watchdog then zeroes the output — and says
why in the log (throttled) and on /diagnostics.

It follows ``bridge_state`` (ros_plumbing.inputs.BridgeLink): no command before the
bridge's state is known (so the first command does not depend on which message came
first), and while the bridge does not apply the commands of a sample (not enabled,
enabled after that sample, or its state stale for ``input_timeout``) the law runs
frozen (``PoseController.adapt`` False): the integral / adaptive estimate stay as they
are, and the commands it still sends (what lets a timed-out bridge resume) wind
nothing up.  Each change is logged once; /diagnostics names it, and the age of every
input (pose, desired, bridge_state), ERROR for an input that stopped.

Parameters: ``controller`` (the law), ``gains.*`` overriding the robot description's
gains (empty = the description's; the node then sets it to the value the law uses, so
that ``ros2 param get`` shows it), ``apply_effort_limit`` (saturate to the actuators'
limits, flagged in controller_state and counted).  Service ``reset`` (std_srvs/Trigger)
clears the integral / adaptive estimate.
"""
from __future__ import annotations

if __name__ == "__main__":     # a process of its own: a stop signal from now on ends it cleanly
    from ros_plumbing import stop_signals
    stop_signals.install()

import time

import numpy as np
from rclpy.node import Node
from rclpy.parameter import Parameter
from std_msgs.msg import Float64MultiArray
from std_srvs.srv import Trigger

from robot_models.base import ConfigError
from robot_models.control import CONTROLLER_ORDER, Reference, make_controller

from ros_plumbing import diagnostics as diag
from ros_plumbing import parameters as params
from ros_plumbing.inputs import BridgeLink, InputWatch, check_all, with_inputs
from ros_plumbing.messages import controller_state_codec, desired_codec, effort_codec, pose_codec
from ros_plumbing.stats import RollingStats, SampleAges
from ros_plumbing.node_main import NodeConfigError, run, stream_qos

GAIN_KEYS = ("kp", "kv", "ki", "integral_limit", "lambda", "kd", "gamma", "theta0")


class ControllerNode(Node):
    def __init__(self, default_robot: str = "fivebar"):
        super().__init__("controller")
        self.desc = params.declare_robot(self, default_robot)
        self.model = m = self.desc.model
        self.mode, reliable = params.declare_mode(self)
        self.realtime_priority = params.declare_realtime_priority(self, self.mode)
        self.scheduling = "normal"
        name = params.declare(self, "controller", "computed_torque", "Pose-space control law.",
                              choices=CONTROLLER_ORDER)
        gains = self.desc.gains_for(name) if name in self.desc.gains else {}
        unset = []
        for key in GAIN_KEYS:
            v = params.declare_array(self, f"gains.{key}", f"Gain {key} of the law (diagonal or scalar).")
            if v:
                gains[key] = v[0] if len(v) == 1 else v
            else:
                unset.append(key)
        limit = params.declare(self, "apply_effort_limit", True, "Saturate the effort to the actuators' "
                               "effort_limit (flagged and counted); the bridge limits it again.")
        self.dt_nominal = params.declare(self, "dt", 0.001, "Nominal sample period (s), used when two "
                                         "consecutive stamps do not give it.", lo=1e-5, hi=0.1)
        self.input_timeout = params.declare_input_timeout(self)
        try:
            self.ctrl = make_controller(name, m, gains, self.desc.chain.effort_limit
                                        if (limit and self.desc.chain is not None) else None)
        except ConfigError as exc:
            raise NodeConfigError(f"gains of {name}: {exc}") from None
        # an empty gains.* shows the value the law uses (ros2 param get), where the law has that gain
        self.set_parameters([Parameter(f"gains.{k}", value=[float(x) for x in np.atleast_1d(self.ctrl.gains[k])])
                             for k in unset if k in self.ctrl.gains])
        internal = self.ctrl.internal_state()
        self.internal_names = [f"{k}[{i}]" for k, v in internal.items() for i in range(len(v))]
        if name == "adaptive":
            self.internal_names = [f"theta_hat_{t}" for t in m.theta_names]
        self.pose_codec = pose_codec(m)
        self.desired_codec = desired_codec(m.pose_names, m.pose_units)
        self.effort_codec = effort_codec(m.joint_names, m.effort_units)
        self.state_codec = controller_state_codec(m, self.internal_names)
        n = m.n
        self.state_payload = np.zeros(5 * n + len(self.internal_names))
        self.pose = None          # (stamp, payload)
        self.desired = {}         # stamp -> payload, the last few references
        self.last_stamp = None
        self.last_command = None
        self.counts = {"commands": 0, "refused": 0, "rejected_inputs": 0, "unmatched": 0, "saturated": 0,
                       "frozen_steps": 0}
        self.frozen_why = "no bridge_state received yet"     # why the law does not adapt ('' adapting)
        self.last_reason = ""
        self.compute_us = RollingStats()
        self.ages = SampleAges("pose_in", "desired_in", "command_out")
        self.throttle = diag.Throttle()
        qos = stream_qos(reliable)
        self.cmd_pub = self.create_publisher(Float64MultiArray, "effort_command", qos)
        # monitoring stream, off the control path: reliable and queued so recorders miss nothing
        self.state_pub = self.create_publisher(Float64MultiArray, "controller_state", 200)
        # raw subscriptions: the bytes are read in place (ros_plumbing.cdr)
        self.create_subscription(Float64MultiArray, "pose", self.on_pose, qos, raw=True)
        self.create_subscription(Float64MultiArray, "desired", self.on_desired, stream_qos(reliable, depth=4),
                                 raw=True)
        self.create_service(Trigger, "~/reset", self.on_reset)
        log = self.get_logger()
        self.watches = [InputWatch("pose", self.input_timeout, log), InputWatch("desired", self.input_timeout, log)]
        self.pose_watch, self.desired_watch = self.watches
        self.link = BridgeLink(self, self.input_timeout, on_change=self._on_bridge_state)
        self.watches.append(self.link.watch)
        self.diag_pub = self.create_publisher(diag.DiagnosticArray, "/diagnostics", 10)
        self.create_timer(0.5, self.publish_diagnostics)
        self.create_timer(0.1, self._check_inputs)
        self._warm_up()
        self.get_logger().info(f"{name} controller for {m.name}, gains {self.ctrl.gains}")

    def _warm_up(self):
        """Run the law once at home so that JIT compilation happens before the first sample."""
        m = self.model
        home = m.state_from_joints(m.home(), np.zeros(m.n))
        if home.ok:
            st = m.state_at(home.rho.copy(), np.zeros(m.n), chi=home.chi.copy())
            z = np.zeros(m.n)
            self.ctrl.compute(st, Reference(home.chi.copy(), z, z), self.dt_nominal)
        self.ctrl.reset()
        self.ctrl.adapt = False      # until the bridge is known to apply the commands

    # ------------------------------------------------------------------ inputs
    def on_pose(self, raw):
        stamp, payload, why = self.pose_codec.decode_raw(raw)
        if stamp is None:
            return self._reject(f"pose rejected: {why}")
        self.pose_watch.seen()
        self.ages.offset_ns = self.link.monotonic_offset_ns
        self.ages.mark("pose_in", stamp)
        self.pose = (stamp, payload)
        self.step()

    def on_desired(self, raw):
        stamp, payload, why = self.desired_codec.decode_raw(raw)
        if stamp is None:
            return self._reject(f"desired rejected: {why}")
        self.desired_watch.seen()
        self.ages.mark("desired_in", stamp)      # negative: references arrive a period ahead
        self.desired[stamp] = payload
        if len(self.desired) > 8:
            del self.desired[min(self.desired)]
        if self.pose is not None and self.pose[0] == stamp:
            self.step()              # the pose of this sample came first and waited for it

    def _on_bridge_state(self, previous, current):
        if self.pose is not None and self.pose[0] != self.last_stamp:
            self.step()              # a sample that waited for the bridge's state

    def _check_inputs(self):
        if check_all(self.watches):
            self.publish_diagnostics()

    def _reject(self, reason):
        self.counts["rejected_inputs"] += 1
        self._say(reason)

    def _say(self, reason):
        self.last_reason = reason
        if self.throttle(reason[:24]):
            self.get_logger().warning(reason)

    # -------------------------------------------------------------------- step
    def step(self):
        if self.pose is None:
            return
        ps, pp = self.pose
        dp = self.desired.get(ps)
        if dp is None:
            if self.desired and max(self.desired) > ps:
                self.counts["unmatched"] += 1
                self._say(f"no desired pose for sample {ps} ns (have {sorted(self.desired)[-1]})")
            return
        if ps == self.last_stamp:
            # the same sample again (a lockstep bridge repeating it): repeat the command, no new step
            if self.last_command is not None:
                self.cmd_pub.publish(self.last_command)
            return
        if self.link.state is None:
            self._say(f"no command for sample {ps} ns: no bridge_state received yet")
            return
        t0 = time.perf_counter_ns()
        engaged, why = self.link.engaged(ps)
        if not engaged or not self.ctrl.adapt:
            self._freeze(why)
        n, mm = self.model.n, self.model.m
        dt = self.dt_nominal
        if self.last_stamp is not None and 0 < ps - self.last_stamp <= 10 * int(self.dt_nominal * 1e9):
            dt = (ps - self.last_stamp) * 1e-9
        self.last_stamp = ps
        # the model at the measured configuration and joint velocity (rho_dot[:n] = q_dot)
        st = self.model.state_at(pp[2 * n:2 * n + mm], pp[2 * n + mm:2 * n + mm + n], chi=pp[:n])
        out = self.ctrl.compute(st, Reference.from_buffer(dp), dt)
        if not out.ok:
            self.counts["refused"] += 1
            self.last_command = None
            self._say(f"no command for sample {ps}: {out.reason}")
            return
        cmd = self.effort_codec.serialized(ps, out.tau)
        self.cmd_pub.publish(cmd)
        self.ages.mark("command_out", ps)
        self.last_command = cmd
        self.counts["commands"] += 1
        if not engaged:
            self.counts["frozen_steps"] += 1
        if out.saturated.any():
            self.counts["saturated"] += 1
        sp = self.state_payload
        sp[:n] = out.error
        sp[n:2 * n] = out.error_dot
        sp[2 * n:3 * n] = out.tau
        sp[3 * n:4 * n] = pp[:n]
        sp[4 * n:5 * n] = dp[:n]
        internal = self.ctrl.internal_state()
        if internal:
            sp[5 * n:] = np.concatenate(list(internal.values()))
        self.state_pub.publish(self.state_codec.serialized(ps, sp))
        self.compute_us.add((time.perf_counter_ns() - t0) / 1e3)

    def _freeze(self, why: str):
        """The law adapts iff the bridge applies the commands (why == ''); said once per change."""
        adapt = not why
        self.frozen_why = why
        if adapt == self.ctrl.adapt:
            return
        self.ctrl.adapt = adapt
        if adapt:
            self.get_logger().info("the bridge applies the commands: the law adapts")
        else:
            self.get_logger().warning(f"the bridge does not apply the commands ({why}): internal state frozen")

    def on_reset(self, request, response):
        self.ctrl.reset()
        response.success = True
        response.message = f"{self.ctrl.name}: internal state reset"
        return response

    def publish_diagnostics(self):
        level, msg = diag.OK, "ok"
        if self.counts["refused"] or self.counts["rejected_inputs"]:
            level, msg = diag.WARN, self.last_reason
        if self.counts["commands"] == 0:
            level, msg = diag.WARN, self.last_reason or "no inputs yet (pose, desired)"
        elif self.frozen_why:
            level, msg = diag.WARN, f"internal state frozen: {self.frozen_why}"
        level, msg, ages = with_inputs(level, msg, self.watches)
        values = dict(self.counts)
        values.update(ages)
        values["adapting"] = not self.frozen_why
        values["compute_us"] = self.compute_us.summary()
        values.update(self.ages.summary())
        values["controller"] = self.ctrl.name
        values["scheduling"] = self.scheduling
        st = diag.status(f"{self.get_namespace().strip('/')}/controller", self.model.name, level, msg, values)
        self.diag_pub.publish(diag.diagnostics_msg(self, [st]))


def main(args=None, default_robot: str = "fivebar") -> int:
    return run(lambda: ControllerNode(default_robot), args)


if __name__ == "__main__":
    import sys
    sys.exit(main())
