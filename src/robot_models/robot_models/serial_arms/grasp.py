"""Grasp task simulation of the 2-DOF arm: open phase, switch, closed phase."""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from ..base import ModelInputError, as_vector
from ..control.controllers import ComputedTorque, Reference
from ..integrators import rk4_stepper
from ..trajectories import PointToPoint
from .closed_chain import ClosedChain
from .serial2r import Serial2R

#: the grasp simulation stops when |sin(theta3 - theta2)| of the closed chain drops below this
DEAD_POINT_MARGIN = 0.05


@dataclass
class GraspTask:
    """A grasp: move (open phase), grip the object, tilt the tool about it (closed phase).

    Open phase: rest-to-rest quintic of the wrist from the home pose to the point
    ``tool_length`` above ``contact`` in ``open_time``, then ``settle_time`` at rest.
    At the switch the tool hangs vertically with its tip on the object (the contact
    point is taken as the tip position at that instant) and the chain closes (plastic
    impact of the small residual velocity).  Closed phase: alpha = theta1 follows a
    quintic in ``closed_time`` to the value at which the tool angle is
    ``tool_angle_goal`` (rad, absolute), then ``hold_time`` at rest, while the tool
    presses on the surface with ``normal_force`` N (None: minimum-norm torques).
    Control: computed torque, pose space in the open phase (:mod:`controllers`) and on
    alpha in the closed phase, both with natural frequency ``omega`` (rad/s), critically
    damped.  All times in s.
    """

    contact: tuple = (0.55, 0.0)
    open_time: float = 2.0
    settle_time: float = 0.5
    closed_time: float = 2.0
    hold_time: float = 0.5
    tool_angle_goal: float = -math.pi / 2 + 0.5
    normal_force: float | None = 0.0
    omega: float = 30.0
    dt: float = 1e-3
    substeps: int = 2


@dataclass
class GraspRecord:
    t: np.ndarray            # (N,) s
    tau: np.ndarray          # (N, 2) motor torques applied, N*m
    phase: np.ndarray        # (N,) 0 open, 1 closed
    chi: np.ndarray          # (N, 2) wrist position, m
    q: np.ndarray            # (N, 2) motor angles
    tool_angle: np.ndarray   # (N,) theta3 in the closed phase (nan in the open phase)
    lam: np.ndarray          # (N, 2) contact reaction on the tool (closed phase), N
    phi_norm: np.ndarray     # (N,) |phi(q')| constraint residual (closed phase), m
    error: np.ndarray        # (N,) tracking error: |chi_d - chi| (open, m) or |alpha_d - alpha| (closed, rad)
    switch_time: float
    normal_force: float | None
    impact_dv: float         # |change of alpha_dot| at the switch, rad/s
    contact: np.ndarray      # actual contact point (tip at the switch), m

    def summary(self) -> dict:
        """Peak and RMS motor torques per phase and the closed/open ratios."""
        out = {}
        for ph, name in ((0, "open"), (1, "closed")):
            sel = self.phase == ph
            tau = self.tau[sel]
            out[name] = {"peak_abs_nm": [float(v) for v in np.max(np.abs(tau), axis=0)],
                         "rms_nm": [float(v) for v in np.sqrt(np.mean(tau ** 2, axis=0))]}
        out["ratio_peak_closed_over_open"] = [c / o if o > 0 else float("inf") for c, o in
                                              zip(out["closed"]["peak_abs_nm"], out["open"]["peak_abs_nm"])]
        out["ratio_rms_closed_over_open"] = [c / o if o > 0 else float("inf") for c, o in
                                             zip(out["closed"]["rms_nm"], out["open"]["rms_nm"])]
        sel = self.phase == 1
        out["max_constraint_residual_m"] = float(np.max(self.phi_norm[sel]))
        out["normal_force_n"] = self.normal_force
        out["contact_normal_force_range_n"] = [float(self.lam[sel, 1].min()), float(self.lam[sel, 1].max())]
        out["impact_dv_rad_s"] = self.impact_dv
        out["max_error_open_m"] = float(np.max(self.error[self.phase == 0]))
        out["max_error_closed_rad"] = float(np.max(self.error[sel]))
        return out


def _quintic(t, T, a, b):
    u = min(max(t / T, 0.0), 1.0)
    d = b - a
    return (a + d * (10 * u ** 3 - 15 * u ** 4 + 6 * u ** 5), d * (30 * u ** 2 - 60 * u ** 3 + 30 * u ** 4) / T,
            d * (60 * u - 180 * u ** 2 + 120 * u ** 3) / T ** 2)


def simulate_grasp(model: Serial2R, task: GraspTask | None = None, q0=None) -> GraspRecord:
    """Simulate :class:`GraspTask` on ``model``: open phase, switch, closed phase.

    Open phase plant: the 2-DOF arm (``model.accel_kernel``, RK4); closed phase plant:
    the reduced closed-chain model integrated in q' (3) and alpha_dot (q'_dot = R u), so
    |phi(q')| measures the drift of the constrained integration (recorded)."""
    task = task or GraspTask()
    dt, sub = float(task.dt), int(task.substeps)
    l3 = model.tool_length
    contact = as_vector(task.contact, 2, "contact")
    q = model.home() if q0 is None else as_vector(q0, 2, "q0")
    qd = np.zeros(2)
    start = model.forward_kinematics(q).chi
    wrist_goal = contact + np.array([0.0, l3])
    ik = model.inverse_kinematics(wrist_goal)
    if not ik:
        raise ModelInputError(f"grasp: {ik.reason}")
    w = float(task.omega)
    ctrl = ComputedTorque(model, {"kp": w * w, "kv": 2 * w})
    traj = PointToPoint(start, wrist_goal, task.open_time, task.open_time + task.settle_time)
    step = rk4_stepper(model.accel_kernel)
    sim_aux = model.sim_params(0.0)
    n_open = int(round((task.open_time + task.settle_time) / dt))
    n_closed = int(round((task.closed_time + task.hold_time) / dt))
    N = n_open + n_closed
    rec = dict(tau=np.zeros((N, 2)), chi=np.zeros((N, 2)), q=np.zeros((N, 2)), th3=np.full(N, np.nan),
               lam=np.zeros((N, 2)), phi=np.zeros(N), err=np.zeros(N))
    for k in range(n_open):
        t = k * dt
        st = model.state_from_joints(q, qd)
        ref = Reference(*traj.sample(t))
        out = ctrl.compute(st, ref, dt)
        if not out.ok:
            raise ModelInputError(f"grasp open phase at t = {t:.3f} s: {out.reason}")
        rec["tau"][k] = out.tau
        rec["chi"][k] = st.chi
        rec["q"][k] = q
        rec["err"][k] = float(np.linalg.norm(out.error))
        code, q, qd = step(q, qd, out.tau, sim_aux, dt, sub)
        if code != 0:
            raise ModelInputError(f"grasp open phase: plant stopped at t = {t:.3f} s: {model.reason_for(code)}")
    # ---- switch: the tool hangs vertically and its tip grips the object there
    th = model.absolute_angles(q)
    wrist = model.forward_kinematics(q).chi
    actual_contact = wrist + np.array([0.0, -l3])
    cc = ClosedChain(model, actual_contact, l3)
    qp = np.array([th[0], th[1], -math.pi / 2])
    thd = model.P @ qd
    R = cc.R(qp)
    Mp, _, _ = cc.full_terms(qp, np.zeros(3))
    # plastic impact: alpha_dot+ = (R^T M' R)^{-1} R^T M' q'_dot-  (tool massless: theta3_dot irrelevant)
    qpd_minus = np.array([thd[0], thd[1], 0.0])
    u = float(R @ Mp @ qpd_minus) / float(R @ Mp @ R)
    impact_dv = abs(u - thd[0])
    goal_wrist = actual_contact - l3 * np.array([math.cos(task.tool_angle_goal), math.sin(task.tool_angle_goal)])
    gik = model.inverse_kinematics(goal_wrist)
    if not gik:
        raise ModelInputError(f"grasp: tool angle goal {task.tool_angle_goal:.4f} rad: {gik.reason}")
    a0, a1 = qp[0], gik.q[0]
    for j in range(n_closed):
        k = n_open + j
        t = j * dt
        ad, add_d, addd = _quintic(t, task.closed_time, a0, a1)
        e, ed = ad - qp[0], add_d - u
        acc = addd + w * w * e + 2 * w * ed
        tau, lam = cc.distribute(qp, u, acc, task.normal_force)
        rec["tau"][k] = tau
        rec["lam"][k] = lam
        rec["q"][k] = model.motor_angles(qp[:2])
        rec["chi"][k] = model.forward_kinematics(rec["q"][k]).chi
        rec["th3"][k] = qp[2]
        rec["phi"][k] = float(np.linalg.norm(cc.constraint(qp)))
        rec["err"][k] = abs(e)
        if cc.margin(qp) < DEAD_POINT_MARGIN:
            raise ModelInputError(f"grasp closed phase at t = {t:.3f} s: the four-bar is near a dead point "
                                  f"(|sin(theta3 - theta2)| = {cc.margin(qp):.3g}), where alpha = theta1 "
                                  f"stops being a coordinate; choose a smaller tool_angle_goal")
        qp, u = cc.step(qp, u, tau, dt, sub)
    t_all = np.arange(N) * dt
    phase = np.r_[np.zeros(n_open, dtype=int), np.ones(n_closed, dtype=int)]
    return GraspRecord(t=t_all, tau=rec["tau"], phase=phase, chi=rec["chi"], q=rec["q"], tool_angle=rec["th3"],
                       lam=rec["lam"], phi_norm=rec["phi"], error=rec["err"], switch_time=n_open * dt,
                       normal_force=task.normal_force, impact_dv=float(impact_dv), contact=actual_contact)
