"""Trajectory node: publishes chi_d, chi_dot_d, chi_ddot_d for every sample of the bridge.

Driven by ``joint_states``: when the sample stamped t_k arrives it publishes
``desired`` for the *next* sample, t_k + dt (and for t_k itself if that was not
published already, e.g. after a skipped sample), so the reference of a sample is at
the controller before the sample's pose.  When the bridge publishes the same sample
again (lockstep: it waits for that sample's command), the references of that sample
and the next are published again, so a controller that subscribed late still gets
them.

It runs the path only while the loop is closed (docs/INTERFACES.md, "Start-up
handshake" and "When the loop opens"), following ``bridge_state``:

* ``waiting``   until the robot is at the trajectory's start pose (``max_start_error``);
* ``holding``   the start pose (zero velocity and acceleration) until the bridge applies
  the controller's commands: realtime, ``bridge_state.closed`` for ``start_samples``
  samples of one enable epoch; lockstep, the bridge enabled for that sample (it holds
  the plant at a sample until its command came). The path starts at that sample
  (``t0``), so its first reference is the one the bridge applies first;
* ``running``   the path at t - t_0 (the same references in realtime and lockstep);
* ``paused``    when the bridge stops applying the commands (timeout, e-stop, fault,
  disabled, a new enable, its state stale for ``input_timeout``, or a gap of more than
  that, or a step back, in the stamps of ``joint_states``: a new bridge): the path clock
  stands, and the reference follows the measured pose and velocity (zero
  acceleration), so that whatever the controller computes is what its law gives at the
  state the robot is in (zero error);
* ``rejoining`` once the loop is closed again: a quintic (pose, velocity and
  acceleration continuous) from the measured pose and velocity back onto the path at
  the time it was paused, at least ``resume_time`` long and no faster than
  ``resume_speed``; then ``running`` again.  Resuming never asks for a jump.

Goals at run time (docs/INTERFACES.md, "Goals"): a pose on ``goal`` (Float64MultiArray,
the pose vector, optionally one more value: the move time in s) or ``goal_pose``
(geometry_msgs/PoseStamped), or the ``hold`` service (std_srvs/Trigger: stop at the
reference in force), is accepted only while the path runs (or has finished) or a goal is
held, the loop closed.  The motion is planned from the reference in force (its pose,
velocity and acceleration: pose_control.replan.plan_goal / plan_stop) to rest within the
description's ``motion_limits``, validated sample by sample with the path's own start-up
check, and only then replaces the path (which does not resume) or the previous goal (which
is ``cancelled``); a refused goal changes nothing.  The states:

* ``goal``      the motion to the goal (the path clock runs on it);
* ``at_goal``   the goal pose held at rest, until the next goal.

A pause during a goal's motion is a pause of that motion: its clock stands, and the
rejoin goes back onto it where it was paused, as for the path.  Every goal's fate
(accepted, refused, reached, cancelled) is logged, counted in /diagnostics and published
on ``goal_status`` (std_msgs/String, one JSON object, latched).

The state goes to ``trajectory_state`` (ros_plumbing.trajectory_state, latched) on
every change and to /diagnostics, with the age of each input.

The trajectory comes from the robot description (thesis experiment by default) and
``trajectory.*`` parameters override it; it is checked against the robot's workspace,
joint limits and singularity margin at start-up and the node refuses to start (exit
code 2, a message naming the problem) if it leaves them.  The ``trajectory.*`` are live
(:meth:`TrajectoryNode.check_live_change`): the path they describe after a change is
checked the same way, and must start at rest; then a goal to its start ("new path") is
planned and validated as above, and the path runs from the sample at which that move
ends.  A change is accepted when a goal would be, else refused with the reason (nothing
changes); a goal during the move replaces it.
"""
from __future__ import annotations

if __name__ == "__main__":     # a process of its own: a stop signal from now on ends it cleanly
    from ros_plumbing import stop_signals
    stop_signals.install()

import json
import math
import time

import numpy as np
from diagnostic_msgs.msg import DiagnosticStatus
from rclpy.node import Node
from rclpy.parameter import Parameter
from sensor_msgs.msg import JointState
from geometry_msgs.msg import PoseStamped
from std_msgs.msg import Float64MultiArray, String
from std_srvs.srv import Trigger

from robot_models.base import ConfigError
from robot_models.trajectories import TrajectoryError, make_trajectory

from ros_plumbing import bridge_state, trajectory_state
from ros_plumbing import diagnostics as diag
from ros_plumbing import parameters as params
from ros_plumbing.inputs import BridgeLink, InputWatch, check_all, with_inputs
from ros_plumbing.messages import JointStateInput, desired_codec
from ros_plumbing.node_main import NodeConfigError, run, stream_qos
from ros_plumbing.schema import Param, declare_parameters
from ros_plumbing.stats import SampleAges

from .replan import MotionLimits, PlanError, Rejoin, plan_goal, plan_stop

WAITING, HOLDING, RUNNING, PAUSED, REJOINING = "waiting", "holding", "running", "paused", "rejoining"
GOAL, AT_GOAL = "goal", "at_goal"
SCALAR_KEYS = ("radius", "omega", "kappa", "duration", "move_time")
ARRAY_KEYS = ("start", "center", "goal", "chi0", "A", "B", "C")


KINDS = ("circle", "ramped_harmonic", "point_to_point")
#: the parameters that describe the path: ``trajectory.kind`` and one ``trajectory.<key>``
#: per key of SCALAR_KEYS and ARRAY_KEYS
PATH_PARAMETERS = tuple(f"trajectory.{key}" for key in ("kind",) + SCALAR_KEYS + ARRAY_KEYS)
#: the trajectory node's own parameters (ros_plumbing.schema), after params.PIPELINE: the
#: path's (generated; the robot description gives the defaults of kind and the scalars),
#: live (a change starts the path it describes: TrajectoryNode.check_live_change), then
#: the start-up only ones
OWN_PARAMETERS = (
    Param("trajectory.kind", "circle", "Trajectory kind (robot_models.trajectories.make_trajectory); default: "
          "the robot description's. Settable while running: the robot moves to the start of the path the "
          "trajectory.* parameters describe, then runs it (a new kind resets the other trajectory.* it does "
          "not name to that kind's defaults).", choices=KINDS, live=True),
    *(Param(f"trajectory.{key}", math.nan, f"Trajectory {key} (SI units). NaN: not used / from the description. "
            "Settable while running (as trajectory.kind).", allow_nan=True, live=True) for key in SCALAR_KEYS),
    *(params.description_array(f"trajectory.{key}", f"Trajectory {key} (pose vector, SI units). Settable while "
                               "running (as trajectory.kind).", live=True)
      for key in ARRAY_KEYS),
    Param("max_start_error", 0.005, "Largest distance (m, or rad for angles) between the measured pose and the "
          "trajectory's start for the motion to begin.", lo=0.0, hi=1.0),
    Param("start_samples", 20, "realtime: the path starts once the bridge has applied the controller's commands "
          "(bridge_state closed) for this many samples of one enable epoch; the start pose is held until then. "
          "lockstep: not used (the bridge holds the plant at a sample until its command came).", lo=1, hi=100000),
    Param("resume_time", 0.5, "Shortest duration [s] of the move from the measured pose back onto the path after "
          "a pause.", lo=0.01, hi=60.0),
    Param("resume_speed", 0.05, "Largest speed of that move per coordinate [m/s or rad/s], unless the path is "
          "faster where it joins it; the move is made longer to keep it.", lo=1e-4, hi=10.0),
    params.INPUT_TIMEOUT,
    Param("dt", 0.001, "Sample period of the bridge (s).", lo=1e-5, hi=0.1))
PARAMETERS = params.PIPELINE + OWN_PARAMETERS


class TrajectoryNode(Node):
    PARAMETERS = PARAMETERS

    def __init__(self, default_robot: str = "fivebar"):
        super().__init__("trajectory")
        _, reliable = params.declare_pipeline(self, default_robot, params.PIPELINE)
        self.model = m = self.desc.model
        self.scheduling = "normal"
        described = self.desc.trajectory
        for key in described:
            if key not in ("kind",) + SCALAR_KEYS + ARRAY_KEYS:
                raise NodeConfigError(f"robot description trajectory.{key}: not a trajectory parameter")
        # the kind first: the description's scalars are the defaults only for its own kind
        # (another kind starts from nothing: the circle's radius is not a point_to_point field)
        kind = declare_parameters(self, OWN_PARAMETERS[:1], {"trajectory.kind": described.get("kind", "circle")})[
            "trajectory.kind"]
        values = declare_parameters(self, OWN_PARAMETERS[1:], {p.name: p.value for p in self._kind_defaults(kind)
                                                               if p.name[len("trajectory."):] in SCALAR_KEYS})
        spec = trajectory_spec(dict(values, **{"trajectory.kind": kind}), described)
        self.max_start_error = values["max_start_error"]
        self.start_samples = values["start_samples"]
        self.resume_time = values["resume_time"]
        self.resume_speed = values["resume_speed"]
        self.input_timeout = values["input_timeout"]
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
        self.dt_ns = int(round(1e9 * values["dt"]))
        n = m.n
        self.path = self.traj                   # the path; self.traj: the motion in force (path or goal)
        self.path_kind = kind
        self.path_changes = 0                   # paths started by a change of trajectory.*
        lim = self.desc.motion_limits
        self.limits = None if lim is None else MotionLimits(lim.velocity, lim.acceleration, m.pose_names,
                                                            m.pose_units, self.dt_ns * 1e-9)
        self.goal = None                        # the goal in force: its goal_status fields, "move"
        self.goal_count = 0
        self.goal_counts = {"accepted": 0, "refused": 0, "reached": 0, "cancelled": 0}
        self.last_goal_refusal = ""
        self.unit = m.pose_units[0] if len(set(m.pose_units)) == 1 else "m or rad"    # of a pose distance
        self.start_chi = self.traj.sample(0.0)[0].copy()
        if self.limits is not None:           # import and warm the planner and the check now, not at a goal
            rest = np.concatenate((self.start_chi, np.zeros(2 * n)))
            plan_goal(rest, self.start_chi, self.limits).validate(m)
        self.hold = np.zeros(3 * n)             # the start pose at rest
        self.hold[:n] = self.start_chi
        self.follow = np.zeros(3 * n)           # paused: the measured pose and velocity
        self.zero_n = np.zeros(n)
        # the run
        self.phase = WAITING
        self.reason = "no joint_states yet"
        self.t0_ns = -1                         # stamp of the sample at which the path started
        self.t_origin_ns = 0                    # running: path time of stamp s is s - t_origin
        self.path_ns = 0                        # paused: path time to rejoin at
        self.rejoin: Rejoin | None = None
        self.rejoin_start_ns = self.rejoin_end_ns = 0
        self.run_epoch = -1
        self.closed_epoch, self.closed_count = -1, 0
        self.pauses = 0
        self.stood_ns = 0
        self.pause_from_ns = 0
        self.last_stamp = None
        self.last_path_ns = 0
        self.sent: dict[int, np.ndarray] = {}   # stamp -> reference published (the last few)
        self.pending = None                     # lockstep: (stamp, q) waiting for bridge_state
        self.prev_rho = None
        self.published = 0
        self.rejected = 0
        self.last_reason = ""
        self.throttle = diag.Throttle()
        self.ages = SampleAges("joint_states_in")
        self.pub = self.create_publisher(Float64MultiArray, "desired", stream_qos(reliable, depth=4))
        self.state_pub = self.create_publisher(DiagnosticStatus, trajectory_state.TOPIC, bridge_state.qos())
        self.js_in = JointStateInput(m.joint_names)
        self.js_watch = InputWatch("joint_states", self.input_timeout, self.get_logger())
        self.link = BridgeLink(self, self.input_timeout, on_change=self._on_bridge_state)
        self.sub = self.create_subscription(JointState, "joint_states", self.on_joint_states, stream_qos(reliable),
                                            raw=True)
        self.goal_status_pub = self.create_publisher(String, "goal_status", bridge_state.qos())
        self.create_subscription(Float64MultiArray, "goal", self.on_goal, 10)
        self.create_subscription(PoseStamped, "goal_pose", self.on_goal_pose, 10)
        self.create_service(Trigger, "hold", self.on_hold)
        self.pose_told = False
        self.diag_pub = self.create_publisher(diag.DiagnosticArray, "/diagnostics", 10)
        self.create_timer(0.5, self.publish_diagnostics)
        self.create_timer(0.1, self._check_inputs)
        self._set_phase(WAITING, "no joint_states yet")
        m.state_from_joints(m.home(), self.zero_n)     # compile / load the kernels now

    # ------------------------------------------------------------------ inputs
    def on_joint_states(self, raw: bytes):
        stamp, q, qd, why = self.js_in.read(raw)
        if stamp is None:
            self._reject(f"joint_states rejected: {why}")
            return
        self.js_watch.seen()
        self.ages.offset_ns = self.link.monotonic_offset_ns
        self.ages.mark("joint_states_in", stamp)
        if stamp == self.last_stamp and stamp in self.sent:
            # the bridge publishes this sample again: it waits for its command (lockstep)
            for s in (stamp, stamp + self.dt_ns):
                if s in self.sent:
                    self._send(s, self.sent[s])
            return
        if self.last_stamp is not None and self.phase in (RUNNING, REJOINING):
            if stamp < self.last_stamp:
                self._pause(stamp, "joint_states went back in time (a new bridge)")
            elif stamp - self.last_stamp > self.input_timeout * 1e9:
                # the robot was not followed meanwhile (the bridge stopped, or a new one)
                self._pause(stamp, f"no joint_states for {(stamp - self.last_stamp) / 1e6:.0f} ms")
        if self.last_stamp is not None and stamp < self.last_stamp:
            self.sent.clear()
        self.last_stamp = stamp
        self.pending = None
        self._step(stamp, q, qd)

    def _on_bridge_state(self, previous, current):
        if self.pending is not None:          # lockstep: the sample that waited for the bridge's state
            stamp, q, qd = self.pending
            self.pending = None
            self._step(stamp, q, qd)

    def _check_inputs(self):
        if check_all([self.js_watch, self.link.watch]):
            self.publish_diagnostics()

    # ------------------------------------------------------------- the phases
    def _step(self, stamp: int, q, qd):
        phase = self.phase
        if phase in (WAITING, HOLDING):
            self._before_start(stamp, q, qd)
            return
        if phase in (RUNNING, REJOINING):
            ok, why = self._engaged(stamp)
            if ok:
                if phase == REJOINING and stamp >= self.rejoin_end_ns:
                    self.stood_ns += stamp - self.pause_from_ns
                    self._set_phase(RUNNING, f"back on the path at {self._path_s(stamp):.3f} s")
                if self.goal is not None and "reached_at" not in self.goal and self._path_s(stamp) >= self.traj.T:
                    self._goal_reached(stamp, q, qd)
                self._publish_ahead(stamp)
                return
            self._pause(stamp, why)
        # paused: the reference is the measured pose and velocity
        st = self._measure(q, qd)
        if st is None:
            return
        n = self.model.n
        self.follow[:n] = st.chi
        self.follow[n:2 * n] = st.chi_dot
        ok, why = self._engaged(stamp, resuming=True)
        if ok:
            self._plan_rejoin(stamp)
        else:
            self.reason = why
        self._publish_ahead(stamp)

    def _before_start(self, stamp: int, q, qd):
        if self.phase == WAITING:
            st = self._measure(q, qd)
            if st is None:
                return
            err = float(np.abs(self.model.pose_error(self.start_chi, st.chi)).max())
            if err > self.max_start_error:
                self._reject(f"waiting: the robot is {err:.4g} away from the trajectory start "
                             f"{self.start_chi.tolist()} (max_start_error {self.max_start_error})")
                return
            self._set_phase(HOLDING, "holding the start pose until the bridge applies the controller's "
                                     "commands")
        s = self.link.state
        if self.mode == "lockstep":
            if s is None:
                # the bridge waits for this sample's command: decide once its state is known,
                # so that the start sample does not depend on which message came first
                self.pending = (stamp, q, qd)
                self.reason = "waiting for bridge_state"
                return
            start, why = self.link.engaged(stamp)
        else:
            if s is not None and s.closed and self.link.fresh():
                if s.epoch != self.closed_epoch:
                    self.closed_epoch, self.closed_count = s.epoch, 0
                self.closed_count += 1
            else:
                self.closed_count = 0
            start = self.closed_count >= self.start_samples
            why = (f"loop closed for {self.closed_count} of {self.start_samples} samples" if self.closed_count
                   else f"bridge not applying the commands ({s.state}: {s.reason})" if s is not None
                   else "no bridge_state received yet")
        if start:
            self.t0_ns = self.t_origin_ns = stamp
            self.run_epoch = s.epoch
            self.get_logger().info(f"trajectory started at stamp {stamp} ns (bridge epoch {s.epoch})")
            self._set_phase(RUNNING, "the loop is closed")
        else:
            self.reason = why
        self._publish_ahead(stamp)

    def _engaged(self, stamp: int, resuming: bool = False) -> tuple[bool, str]:
        ok, why = self.link.engaged(stamp)
        s = self.link.state
        if not ok:
            return False, why
        if resuming:
            if self.mode != "lockstep" and not s.closed:
                return False, "bridge enabled, waiting for it to apply the commands"
            return True, ""
        if s.epoch != self.run_epoch:
            return False, f"bridge enabled again (epoch {s.epoch}): the loop was open"
        return True, ""

    def _pause(self, stamp: int, why: str):
        if self.phase == RUNNING:
            self.path_ns = self.last_path_ns
            self.pause_from_ns = stamp
        self.pauses += 1
        self.get_logger().warning(f"paused at path time {self.path_ns * 1e-9:.3f} s: {why}")
        self._set_phase(PAUSED, why)

    def _plan_rejoin(self, stamp: int):
        n = self.model.n
        start = self.follow.copy()                   # the measured pose and velocity
        chi = start[:n]
        end = self.traj.sample_flat(self.path_ns * 1e-9).copy()
        end[:n] = chi + self.model.pose_error(end[:n], chi)     # angles: the short way round
        move = Rejoin.plan(start, end, self.resume_time, self.resume_speed)
        T_ns = int(math.ceil(move.T * 1e9 / self.dt_ns)) * self.dt_ns
        self.rejoin = Rejoin(start[:n], start[n:2 * n], start[2 * n:], end[:n], end[n:2 * n], end[2 * n:],
                             T_ns * 1e-9)
        self.rejoin_start_ns = stamp
        self.rejoin_end_ns = stamp + T_ns
        self.t_origin_ns = self.rejoin_end_ns - self.path_ns
        self.run_epoch = self.link.state.epoch
        dist = float(np.abs(end[:n] - chi).max())
        self.get_logger().info(f"rejoining the path at {self.path_ns * 1e-9:.3f} s from the measured pose "
                               f"({dist * 1e3:.2f} mm/mrad away) in {T_ns * 1e-9:.3f} s")
        self._set_phase(REJOINING, f"back onto the path at {self.path_ns * 1e-9:.3f} s in {T_ns * 1e-9:.3f} s")

    # ------------------------------------------------------------ references
    def _reference(self, stamp: int) -> np.ndarray:
        phase = self.phase
        if phase in (WAITING, HOLDING):
            return self.hold
        if phase == PAUSED:
            return self.follow
        if phase == REJOINING and stamp < self.rejoin_end_ns:
            return self.rejoin.sample_flat((stamp - self.rejoin_start_ns) * 1e-9, self.buf)
        path = stamp - self.t_origin_ns
        self.last_path_ns = path
        return self.traj.sample_flat(path * 1e-9, self.buf)

    def _publish_ahead(self, stamp: int):
        if stamp not in self.sent:
            self._publish(stamp)
        self._publish(stamp + self.dt_ns)

    def _publish(self, stamp: int):
        ref = self._reference(stamp)
        self.sent[stamp] = ref.copy()
        if len(self.sent) > 4:
            del self.sent[min(self.sent)]
        self._send(stamp, ref)

    def _send(self, stamp: int, ref):
        self.pub.publish(self.codec.serialized(stamp, ref))
        self.published += 1

    # ----------------------------------------------------------------- helpers
    def _measure(self, q, qd):
        """The measured state (pose, pose velocity: direct kinematics continuing the branch), or None."""
        if q is None:
            return None
        st = self.model.state_from_joints(q, qd, guess=self.prev_rho)
        if not st.ok:
            self._reject(f"direct kinematics failed at q = {q.tolist()}: {st.reason}")
            return None
        self.prev_rho = st.rho.copy()
        return st

    def _path_s(self, stamp: int) -> float:
        return (stamp - self.t_origin_ns) * 1e-9

    def _set_phase(self, phase: str, reason: str):
        self.phase = phase
        self.reason = reason
        self.state_pub.publish(trajectory_state.encode(self._state(), self._diag_name()))

    def _state(self) -> trajectory_state.TrajectoryState:
        path = self.last_path_ns if self.phase in (RUNNING, REJOINING) else self.path_ns
        phase = self.phase
        if phase == RUNNING and self.goal is not None:
            phase = AT_GOAL if "reached_at" in self.goal else GOAL
        elif phase == RUNNING and path * 1e-9 >= self.traj.duration:
            phase = "finished"
        return trajectory_state.TrajectoryState(
            state=phase, reason=self.reason, t0_ns=self.t0_ns, path_time=path * 1e-9 if self.t0_ns >= 0 else 0.0,
            pauses=self.pauses, stood_s=self.stood_ns * 1e-9, epoch=max(self.run_epoch, 0))

    def _reject(self, reason: str):
        self.rejected += 1
        self.last_reason = self.reason = reason
        if self.throttle(reason[:20]):
            self.get_logger().warning(reason)

    # --------------------------------------------- the path's parameters, live
    def _kind_defaults(self, kind: str) -> list[Parameter]:
        """The path's parameters other than the kind at their start-up defaults for
        ``kind``: the description's scalars if it is the description's kind, else NaN;
        the arrays empty (the description's, for its kind)."""
        described = self.desc.trajectory if kind == self.desc.trajectory.get("kind") else {}
        return ([Parameter(f"trajectory.{k}", Parameter.Type.DOUBLE, float(described.get(k, math.nan)))
                 for k in SCALAR_KEYS] +
                [Parameter(f"trajectory.{k}", Parameter.Type.DOUBLE_ARRAY, []) for k in ARRAY_KEYS])

    def complete_live_change(self, changes):
        """rclpy's pre-set callback (ros_plumbing.parameters.refuse_live_changes): a new
        trajectory.kind brings its defaults for every trajectory.* the change does not
        give, as at start-up, so that the parameters show the path that runs."""
        given = {p.name for p in changes}
        kind = next((p.value for p in changes if p.name == "trajectory.kind"), None)
        if kind is None or kind == self.get_parameter("trajectory.kind").value:
            return changes
        return list(changes) + [p for p in self._kind_defaults(kind) if p.name not in given]

    def check_live_change(self, changes) -> str:
        """rclpy's set callback (refuse_live_changes): the path the trajectory.* values
        describe after the change, built and checked as at start-up; if it starts at rest,
        a move from the reference in force to its start is planned and validated as a goal
        (``new path``), and the path starts when the move is over.  '' once the move runs;
        else the reason (logged, counted, on goal_status; nothing changes)."""
        values = {name: self.get_parameter_or(name).value for name in PATH_PARAMETERS}
        values.update({p.name: p.value for p in changes})
        kind = values["trajectory.kind"]
        goal = {"goal": None, "move_time": None}
        why = self._not_now("new path")            # before the path's check, which takes a while
        if why:
            return self._refuse(goal, why)[1]
        try:
            path = make_trajectory(trajectory_spec(values, self.desc.trajectory), self.model.n)
            report = path.validate(self.model)
        except (ConfigError, TrajectoryError) as exc:
            return self._refuse(goal, f"new path: trajectory: {exc}")[1]
        chi0, v0, a0 = (np.array(x, dtype=float) for x in path.sample(0.0))
        goal["goal"] = chi0.tolist()
        if np.abs(v0).max() > 1e-9 or np.abs(a0).max() > 1e-9:
            return self._refuse(goal, f"new path: the {kind} path does not start at rest (velocity "
                                      f"{v0.tolist()}, acceleration {a0.tolist()}): it cannot be joined")[1]
        goal.update(path=path, path_kind=kind, path_margin=report["min_margin"])
        ok, why = self._accept("new path", goal, lambda start: plan_goal(start, chi0, self.limits))
        return "" if ok else why

    def _start_path(self, stamp: int):
        """The move to a new path's start is over (at rest at its start): the path runs
        from this sample."""
        goal = self.goal
        self.goal = None
        self.path = self.traj = goal["path"]
        self.path_kind = goal["path_kind"]
        self.path_changes += 1
        self.t_origin_ns = stamp
        self.last_path_ns = 0
        goal["path_start_ns"] = stamp
        self._goal_event("reached", goal, f"the {self.path_kind} path of {self.path.duration:.3f} s starts at the "
                                          f"sample stamped {stamp} ns (smallest singularity measure "
                                          f"{goal['path_margin']:.3f})")
        self._set_phase(RUNNING, f"the {self.path_kind} path, from the sample stamped {stamp} ns")

    # -------------------------------------------------------------------- goals
    def on_goal(self, msg: Float64MultiArray):
        n = self.model.n
        data = list(msg.data)[msg.layout.data_offset:]
        goal = {"goal": data[:n], "move_time": data[n] if len(data) == n + 1 else None}
        if len(data) not in (n, n + 1):
            return self._refuse(goal, f"goal has {len(data)} values: expected {n} (the pose "
                                      f"{', '.join(self.model.pose_names)}) or {n + 1} (the pose and the move time)")
        bad = [name for name, v in zip(self.model.pose_names + ("move_time",), data) if not math.isfinite(v)]
        if bad:
            return self._refuse(goal, f"goal: {', '.join(bad)} not finite")
        if goal["move_time"] is not None and goal["move_time"] <= 0:
            return self._refuse(goal, f"goal: move time {goal['move_time']:g} s must be > 0 "
                                      "(leave it out for the shortest move within the limits)")
        chi = np.array(goal["goal"])
        angular = list(self.model.angular_pose_indices)

        def plan(start):
            end = chi.copy()          # angles: the short way round from the reference
            end[angular] = start[angular] + self.model.pose_error(chi, start[:n])[angular]
            return plan_goal(start, end, self.limits, goal["move_time"])
        self._accept("goal", goal, plan)

    def on_goal_pose(self, msg: PoseStamped):
        p, o = msg.pose.position, msg.pose.orientation
        if self.model.n == 2:
            if not self.pose_told:
                self.pose_told = True
                self.get_logger().info("goal_pose: the five-bar's pose is (x, y): z and the orientation "
                                       "are ignored")
            chi = [p.x, p.y]
        else:
            norm = math.sqrt(o.x ** 2 + o.y ** 2 + o.z ** 2 + o.w ** 2)
            if not (abs(norm - 1.0) < 1e-3):
                self._refuse({"goal": None, "move_time": None}, f"goal_pose: the orientation is not a unit "
                             f"quaternion (norm {norm:.6g})")
                return
            chi = [p.x, p.y, p.z, *euler_zyx_of_quaternion(o.x, o.y, o.z, o.w)]
        self.on_goal(Float64MultiArray(data=chi))

    def on_hold(self, request, response):
        ok, why = self._accept("hold", {"goal": None, "move_time": None},
                               lambda start: plan_stop(start, self.limits))
        response.success, response.message = ok, why
        return response

    def _not_now(self, kind: str) -> str:
        """Why a move (``kind``: goal, hold, new path) cannot start now, or ''."""
        if self.limits is None:
            return f"{kind}: the robot description has no motion_limits"
        start_stamp = None if self.last_stamp is None else self.last_stamp + self.dt_ns
        engaged, why = (False, "") if start_stamp is None else self._engaged(self.last_stamp)
        if self.phase != RUNNING or not engaged or start_stamp not in self.sent:
            return (f"{kind} refused while {self._state().state}"
                    f"{f' ({why})' if why else f': {self.reason}' if self.reason else ''}: "
                    "goals are accepted while the path runs or has finished, or a goal is held, the loop closed")
        return ""

    def _accept(self, kind: str, goal: dict, plan) -> tuple[bool, str]:
        """Plan (``plan(start)`` from the reference in force), validate and start a move."""
        why = self._not_now(kind)
        if why:
            return self._refuse(goal, why)
        start_stamp = self.last_stamp + self.dt_ns
        start = self.sent[start_stamp]
        try:
            move = plan(start)
            report = move.validate(self.model)
        except PlanError as exc:
            return self._refuse(goal, f"{kind}: {exc}")
        except TrajectoryError as exc:
            where = "" if exc.chi is None else (
                f"; the end {np.array2string(move.end[:self.model.n], precision=4)} is "
                f"{float(np.abs(self.model.pose_error(move.end[:self.model.n], exc.chi)).max()):.4g} "
                f"{self.unit} beyond that sample")
            return self._refuse(goal, f"{kind}: the planned motion of {move.T:.3f} s fails the workspace/joint "
                                      f"limit/singularity check at {exc}{where}")
        if self.goal is not None and "reached_at" not in self.goal:
            self._goal_event("cancelled", self.goal, f"replaced by {kind} {self.goal_count + 1}")
        self.goal_count += 1
        end = move.end[:self.model.n]
        goal = dict(goal, goal=end.tolist(), move_time=move.T, goal_id=self.goal_count, kind=kind)
        self.goal = goal
        self.traj = move
        self.t_origin_ns = start_stamp
        self.last_path_ns = 0
        why = (f"{kind} {self.goal_count} to {np.array2string(end, precision=5)} in {move.T:.3f} s "
               f"(smallest singularity measure {report['min_margin']:.3f})")
        self._goal_event("accepted", goal, why)
        self._set_phase(RUNNING, why)
        return True, f"{'stopping at' if kind == 'hold' else 'moving to'} {end.tolist()} in {move.T:.3f} s"

    def _goal_reached(self, stamp: int, q, qd):
        if "path" in self.goal:
            return self._start_path(stamp)
        self.goal["reached_at"] = stamp
        st = self._measure(q, qd)
        err = ("" if st is None else
               f"; measured {float(np.abs(self.model.pose_error(self.traj.end[:self.model.n], st.chi)).max()):.3g} "
               f"{self.unit} away")
        self._goal_event("reached", self.goal, f"the motion is over, holding the goal{err}")
        self._set_phase(RUNNING, f"holding {self.goal['kind']} {self.goal['goal_id']}")

    def _refuse(self, goal: dict, reason: str) -> tuple[bool, str]:
        self.last_goal_refusal = reason
        self._goal_event("refused", dict(goal, goal_id=None), reason)
        return False, reason

    def _goal_event(self, status: str, goal: dict, reason: str):
        self.goal_counts[status] += 1
        def finite(v):                    # a refused NaN is null in the JSON (NaN is not JSON)
            return v if v is None or math.isfinite(v) else None
        doc = {"goal_id": goal.get("goal_id"), "status": status, "reason": reason,
               "goal": None if goal.get("goal") is None else [finite(v) for v in goal["goal"]],
               "move_time": finite(goal.get("move_time"))}
        if "path_start_ns" in goal:       # a new path's start: the sample it starts at
            doc["path_start_ns"] = goal["path_start_ns"]
        line = f"goal{'' if doc['goal_id'] is None else ' ' + str(doc['goal_id'])} {status}: {reason}"
        if status == "refused":       # rclpy: one severity per call site
            self.get_logger().warning(line)
        else:
            self.get_logger().info(line)
        self.goal_status_pub.publish(String(data=json.dumps(doc)))

    def _diag_name(self) -> str:
        return f"{self.get_namespace().strip('/')}/trajectory"

    def publish_diagnostics(self):
        st = self._state()
        self.state_pub.publish(trajectory_state.encode(st, self._diag_name()))
        level = diag.OK if st.state in trajectory_state.ENGAGED else diag.WARN
        level, msg, ages = with_inputs(level, f"{st.state}: {st.reason}", [self.js_watch, self.link.watch])
        values = {"state": st.state, "published": self.published, "rejected": self.rejected,
                  "approx_time_s": st.path_time, "duration_s": self.traj.duration,
                  "finished": st.state == "finished", "t0_ns": st.t0_ns, "pauses": st.pauses,
                  "stood_s": st.stood_s, "scheduling": self.scheduling,
                  **{f"goals_{k}": v for k, v in self.goal_counts.items()},
                  "last_goal_refusal": self.last_goal_refusal, "path_kind": self.path_kind,
                  "path_changes": self.path_changes}
        values.update(ages)
        values.update(self.ages.summary())
        status = diag.status(self._diag_name(), self.model.name, level, msg, values)
        self.diag_pub.publish(diag.diagnostics_msg(self, [status]))


def trajectory_spec(values: dict, described: dict) -> dict:
    """The path the ``trajectory.*`` values (by parameter name) describe, at start-up and
    live alike: the robot description's ``described`` for its own kind, else the kind
    alone; then every scalar that is not NaN and every array that is not empty."""
    kind = values["trajectory.kind"]
    spec = dict(described) if kind == described.get("kind") else {"kind": kind}
    for key in SCALAR_KEYS:
        v = values.get(f"trajectory.{key}")
        if v is not None and not math.isnan(v):
            spec[key] = float(v)
    for key in ARRAY_KEYS:
        v = values.get(f"trajectory.{key}")
        if v is not None and len(v):
            spec[key] = [float(x) for x in v]
    return spec


def euler_zyx_of_quaternion(x: float, y: float, z: float, w: float) -> tuple[float, float, float]:
    """(lambda, mu, nu) of the Hexapod's ZYX angles (R = Rz(lambda) Ry(mu) Rx(nu),
    robot_models.hexapod.kinematics) of the unit quaternion (x, y, z, w)."""
    r00, r10 = 1 - 2 * (y * y + z * z), 2 * (x * y + w * z)
    r20, r21, r22 = 2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)
    return (math.atan2(r10, r00), math.atan2(-r20, math.hypot(r00, r10)), math.atan2(r21, r22))


def main(args=None, default_robot: str = "fivebar") -> int:
    return run(lambda: TrajectoryNode(default_robot), args)


if __name__ == "__main__":
    import sys
    sys.exit(main())
