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
clears the integral / adaptive estimate of the law in use.

``controller``, ``gains.*`` and ``apply_effort_limit`` are live (:data:`LIVE_PARAMETERS`; the others are read at
start-up only, ros_plumbing.parameters): a change, one parameter or several in one
``set_parameters_atomically``, is completed (a new law brings the description's gains
of that law for every ``gains.*`` the change does not give; an empty ``gains.*`` is the
description's value; the gains a law does not have become empty), then validated as a
whole by building the new law exactly as at start-up; an error refuses it with the
reason naming the parameter (``gains.kp: must be positive definite ...``) and nothing
changes.  An accepted change waits for the next sample: the law object is swapped at
the start of the next step, on the executor thread that runs the steps (never inside
one), with the internal state of robot_models.control.live (a switched-to law starts
from its initial state: PID's integral zero, the adaptive estimate at theta0; new gains
of the same law keep it).  It is logged (old -> new, the sample stamp it took effect
at), counted in /diagnostics (``parameter_changes_applied`` / ``_refused``,
``last_parameter_change``: "gains.kp at the sample stamped <ns> ns") and the
controller_state layout follows the law's internal state.
"""
from __future__ import annotations

if __name__ == "__main__":     # a process of its own: a stop signal from now on ends it cleanly
    from ros_plumbing import stop_signals
    stop_signals.install()

import time
from array import array

import numpy as np
from rclpy.node import Node
from rclpy.parameter import Parameter
from std_msgs.msg import Float64MultiArray
from std_srvs.srv import Trigger

from robot_models.base import ConfigError
from robot_models.control import CONTROLLER_ORDER, Reference, check_controller_name, make_controller
from robot_models.control.controllers import CONTROLLERS
from robot_models.control.live import LiveLaw

from ros_plumbing import diagnostics as diag
from ros_plumbing import parameters as params
from ros_plumbing.inputs import BridgeLink, InputWatch, check_all, with_inputs
from ros_plumbing.messages import controller_state_codec, desired_codec, effort_codec, pose_codec
from ros_plumbing.stats import RollingStats, SampleAges
from ros_plumbing.node_main import NodeConfigError, run, stream_qos
from ros_plumbing.schema import Param, live_names

GAIN_KEYS = ("kp", "kv", "ki", "integral_limit", "lambda", "kd", "gamma", "theta0")


def _array(value) -> list[float]:
    """A gains.* parameter value as a list (unset: empty)."""
    return [float(x) for x in (value if value is not None else [])]


def gain_parameter(key: str, value) -> Parameter:
    """The parameter ``gains.<key>`` showing ``value`` (None: empty)."""
    return Parameter(f"gains.{key}", Parameter.Type.DOUBLE_ARRAY,
                     [] if value is None else [float(x) for x in np.atleast_1d(value)])


def gain_reason(name: str, exc: ConfigError) -> str:
    """A law's ConfigError as the parameter it is about: "controllers.pd.kp: ..." is
    "gains.kp: ...", "controllers.pd: ..." is "gains of pd: ..."."""
    msg = str(exc)
    if msg.startswith(f"controllers.{name}."):
        return "gains." + msg[len(f"controllers.{name}."):]
    if msg.startswith(f"controllers.{name}: "):
        return f"gains of {name}: " + msg[len(f"controllers.{name}: "):]
    return msg


#: the controller's parameters (ros_plumbing.schema): the shared ones, the law and one
#: ``gains.<key>`` per key of GAIN_KEYS (generated: every gain any law takes; the robot
#: description gives the defaults, the law in use says which it has), live, then the
#: start-up-only ones
PARAMETERS = params.PIPELINE + (
    Param("controller", "computed_torque", "Pose-space control law.", choices=CONTROLLER_ORDER, live=True),
    *(params.description_array(f"gains.{key}", f"Gain {key} of the law (diagonal or scalar); settable while "
                               "running.", live=True) for key in GAIN_KEYS),
    Param("apply_effort_limit", True, "Saturate the effort to the actuators' effort_limit (flagged and "
          "counted); the bridge limits it again. Settable while running.", live=True),
    Param("dt", 0.001, "Nominal sample period (s), used when two consecutive stamps do not give it.",
          lo=1e-5, hi=0.1),
    params.INPUT_TIMEOUT)


#: controller_state's history for a reliable reader that falls behind (samples: 3 s at 1 kHz)
STATE_HISTORY = 3000

class ControllerNode(Node):
    PARAMETERS = PARAMETERS
    #: applied while running (the others: ros_plumbing.parameters.start_up_only_reason)
    LIVE_PARAMETERS = live_names(PARAMETERS)

    def __init__(self, default_robot: str = "fivebar"):
        super().__init__("controller")
        values, reliable = params.declare_pipeline(self, default_robot, PARAMETERS)
        self.model = m = self.desc.model
        self.scheduling = "normal"
        name = values["controller"]
        unset = [k for k in GAIN_KEYS if not values[f"gains.{k}"]]
        gains = self._law_gains(name, {})
        limit = values["apply_effort_limit"]
        self.dt_nominal = values["dt"]
        self.input_timeout = values["input_timeout"]
        effort_limit = self._effort_limit(limit)
        try:
            self.live = LiveLaw(make_controller(name, m, gains, effort_limit), effort_limit)
        except ConfigError as exc:
            raise NodeConfigError(f"gains of {name}: {exc}") from None
        # an empty gains.* shows the value the law uses (ros2 param get), where the law has that gain,
        # and is empty where it has none (as after a switch of the law)
        self.set_parameters([gain_parameter(k, self.ctrl.gains.get(k)) for k in unset])
        self.pose_codec = pose_codec(m)
        self.desired_codec = desired_codec(m.pose_names, m.pose_units)
        self.effort_codec = effort_codec(m.joint_names, m.effort_units)
        self._state_layout()
        self.pose = None          # (stamp, payload)
        self.desired = {}         # stamp -> payload, the last few references
        self.last_stamp = None
        self.last_command = None
        self.counts = {"commands": 0, "refused": 0, "rejected_inputs": 0, "unmatched": 0, "saturated": 0,
                       "frozen_steps": 0, "parameter_changes_applied": 0, "parameter_changes_refused": 0}
        self.last_parameter_change = ""
        self.frozen_why = "no bridge_state received yet"     # why the law does not adapt ('' adapting)
        self.last_reason = ""
        self.compute_us = RollingStats()
        self.ages = SampleAges("pose_in", "desired_in", "command_out")
        self.throttle = diag.Throttle()
        qos = stream_qos(reliable)
        self.cmd_pub = self.create_publisher(Float64MultiArray, "effort_command", qos)
        # monitoring stream, off the control path: reliable and queued so recorders miss nothing,
        # a reader that falls up to STATE_HISTORY samples behind included (the bringup on a busy
        # host fell seconds behind: docs/PERFORMANCE.md, "The bringup's own process")
        self.state_pub = self.create_publisher(Float64MultiArray, "controller_state", STATE_HISTORY)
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

    @property
    def ctrl(self):
        """The law in use (swapped only at a sample boundary: :meth:`step`)."""
        return self.live.ctrl

    def _state_layout(self):
        """controller_state's labels and buffer for the law in use (its internal state)."""
        m = self.model
        internal = self.ctrl.internal_state()
        self.internal_names = [f"{k}[{i}]" for k, v in internal.items() for i in range(len(v))]
        if self.ctrl.name == "adaptive":
            self.internal_names = [f"theta_hat_{t}" for t in m.theta_names]
        self.state_codec = controller_state_codec(m, self.internal_names)
        self.state_payload = np.zeros(5 * m.n + len(self.internal_names))

    def _warm_up(self, ctrl=None):
        """Run the law once at home so that JIT compilation happens before its first sample."""
        ctrl = self.ctrl if ctrl is None else ctrl
        m = self.model
        home = m.state_from_joints(m.home(), np.zeros(m.n))
        ctrl.adapt = False           # until the bridge is known to apply the commands
        if home.ok:
            st = m.state_at(home.rho.copy(), np.zeros(m.n), chi=home.chi.copy())
            z = np.zeros(m.n)
            ctrl.compute(st, Reference(home.chi.copy(), z, z), self.dt_nominal)
        ctrl.reset()

    # ------------------------------------------------------- live parameters
    def _effort_limit(self, apply: bool):
        """The saturation of the law's output: the actuators' effort_limit, or None."""
        return self.desc.chain.effort_limit if (apply and self.desc.chain is not None) else None

    def _law_gains(self, name: str, given: dict) -> dict:
        """The gains of law ``name``: the description's, overridden by every non-empty
        gains.* (``given``: the values of a change, else the parameters')."""
        gains = self.desc.gains_for(name) if name in self.desc.gains else {}
        for key in GAIN_KEYS:
            p = f"gains.{key}"
            v = _array(given[p] if p in given else self.get_parameter_or(p).value)
            if v:
                gains[key] = v[0] if len(v) == 1 else v
        return gains

    def complete_live_change(self, changes):
        """rclpy's pre-set callback (ros_plumbing.parameters.refuse_live_changes): a new law
        brings the description's value of every gains.* the change does not give (empty
        where the description has none), an empty gains.* becomes the description's value,
        so that the parameters show the gains in use."""
        given = {p.name: p for p in changes}
        name = given["controller"].value if "controller" in given else self.get_parameter("controller").value
        if name not in CONTROLLER_ORDER or not all(isinstance(p.value, (list, tuple, array, type(None)))
                                                   for p in changes if p.name.startswith("gains.")):
            return changes           # refused as it is: check_live_change or rclpy's type check names it
        switching = name != self.get_parameter("controller").value
        base = self.desc.gains.get(name, {})
        done = []
        for p in changes:
            key = p.name[len("gains."):] if p.name.startswith("gains.") else None
            done.append(gain_parameter(key, base.get(key)) if key and not _array(p.value) else p)
        if switching:
            done += [gain_parameter(k, base.get(k)) for k in GAIN_KEYS if f"gains.{k}" not in given]
        return done

    def check_live_change(self, changes) -> str:
        """rclpy's set callback (refuse_live_changes): build the law of the changed
        parameters as at start-up; '' and the law waits for the next sample, else the
        reason (counted; the parameters keep their values)."""
        given = {p.name: p.value for p in changes}
        name = given.get("controller", self.get_parameter("controller").value)
        try:
            check_controller_name(name)
            gains = self._law_gains(name, given)
            taken = CONTROLLERS[name].required_gains + CONTROLLERS[name].optional_gains
            for key in GAIN_KEYS:
                if key in gains and key not in taken:
                    raise ConfigError(f"gains.{key}: {name} has no gain {key} (its gains: {', '.join(taken)})")
            limit = given.get("apply_effort_limit", self.get_parameter("apply_effort_limit").value)
            new = self.live.prepare(name, gains, self._effort_limit(limit))
            if not np.all(np.isfinite(new.K)):
                raise ConfigError(f"gains of {name}: a derived gain is not finite")
            self._warm_up(new)
        except ConfigError as exc:
            self.counts["parameter_changes_refused"] += 1
            reason = gain_reason(name, exc)
            self.get_logger().warning(f"parameter change refused: {reason}")
            return reason
        old = {p.name: self.get_parameter_or(p.name).value for p in changes}
        what = ", ".join(f"{k}: {_show(old[k])} -> {_show(v)}" for k, v in given.items() if _show(old[k]) != _show(v))
        self.live.request(new, what or "no change of value")
        return ""

    def _apply_pending(self, stamp: int) -> None:
        """At a sample boundary (the start of a step): the accepted change takes over."""
        swapped = self.live.swap()
        if swapped is None:
            return
        old, what = swapped
        self.counts["parameter_changes_applied"] += len(what)
        self._state_layout()
        self.last_parameter_change = f"{'; '.join(what)} at the sample stamped {stamp} ns"
        self.get_logger().info(f"parameter change in use from the sample stamped {stamp} ns: {'; '.join(what)}"
                               f" ({old.name} -> {self.ctrl.name}, gains {self.ctrl.gains})")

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
        if self.live.pending is not None:
            self._apply_pending(ps)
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
        values["last_parameter_change"] = self.last_parameter_change or "none"
        values["scheduling"] = self.scheduling
        st = diag.status(f"{self.get_namespace().strip('/')}/controller", self.model.name, level, msg, values)
        self.diag_pub.publish(diag.diagnostics_msg(self, [st]))


def _show(value) -> str:
    """A parameter value for the log: a gain as its list, a name or a switch as it is."""
    if value is None:
        return "[]"
    if isinstance(value, (str, bool)):
        return str(value)
    return str([float(x) for x in value])


def main(args=None, default_robot: str = "fivebar") -> int:
    return run(lambda: ControllerNode(default_robot), args)


if __name__ == "__main__":
    import sys
    sys.exit(main())
