"""Closed-loop simulation: the plant, the optional lab signal chain, a pose controller.

The loop runs compiled (:mod:`robot_models.simulation.engine`), its plant integrated as
:class:`robot_models.simulation.plant.Plant` is (the minimal joint-space model with
friction, RK4, zero-order hold of the effort); :func:`run_closed_loop` returns a
:class:`RunRecord`.

Hardware effects (``hardware_effects=True``), the same arithmetic as the CAN chain
(:mod:`robot_models.simulation.signal_chain`): effort limit and 14-bit DAC quantisation,
amplifier current limit, encoder quantisation and 24-bit counter wrap, velocity by
filtered differentiation, and ``delay_samples`` samples of computation delay.
"""
from __future__ import annotations

import time
from dataclasses import dataclass, field

import numpy as np

from ..base import RobotModel
from ..control import laws
from ..control.controllers import PoseController
from ..trajectories import Trajectory
from . import engine
from .signal_chain import SignalChain, filter_alpha


@dataclass
class RunRecord:
    """One closed-loop run, sampled at every control period.  Arrays are (N, n)."""

    robot: str
    controller: str
    hardware_effects: bool
    dt: float
    t: np.ndarray
    chi: np.ndarray          # pose the controller saw (from measured joints)
    chi_true: np.ndarray     # pose of the simulated mechanism
    chi_d: np.ndarray
    tau_cmd: np.ndarray      # controller output
    tau_applied: np.ndarray  # effort the actuators produced
    q: np.ndarray
    ok: bool = True
    reason: str = ""
    wall_time: float = 0.0
    control_failures: int = 0
    saturations: int = 0
    internal: dict = field(default_factory=dict)   # e.g. theta_hat over time

    @property
    def samples(self) -> int:
        return int(self.t.shape[0])


def run_closed_loop(model: RobotModel, controller: PoseController, trajectory: Trajectory,
                    duration: float, dt: float = 1e-3, q0=None, chain: SignalChain | None = None,
                    velocity_filter_hz: float = 0.0, delay_samples: int = 0,
                    coulomb_smoothing: float = 0.005, substeps: int = 2,
                    record_internal_every: int = 10, plant_model: RobotModel | None = None) -> RunRecord:
    """Simulate ``duration`` s of ``controller`` tracking ``trajectory`` on ``model``.

    ``chain`` enables the hardware effects (quantisation, limits, filtered velocity).
    ``delay_samples`` delays the applied effort by that many periods (0 or 1 typical).
    ``plant_model`` (default ``model``) is the robot that is simulated, so a model
    mismatch between controller and plant can be studied.  The loop runs compiled
    (:mod:`robot_models.simulation.engine`); the controller object's gains and state are used and
    its internal state (integral, estimate) is left where the run ended.
    """
    n = model.n
    plant_model = model if plant_model is None else plant_model
    if plant_model.n != n or plant_model.name != model.name:
        raise ValueError("plant_model must be the same robot as model")
    steps = int(round(duration / dt))
    q0 = model.home() if q0 is None else np.asarray(q0, dtype=float)
    run = engine.make_engine(model.state_kernel, model.pose_kernel, model.regressor_kernel,
                             plant_model.accel_kernel)
    controller.reset()
    N = steps + 1
    rec = {k: np.zeros((N, n)) for k in ("chi", "chi_true", "chi_d", "tau_cmd", "tau_applied", "q")}
    every = int(record_internal_every) if controller.law_id == laws.ADAPTIVE else 0
    rec_theta = np.zeros((N // every + 1 if every else 1, controller.theta.shape[0]))
    stats = np.zeros(6, dtype=np.int64)
    use_chain = chain is not None
    if use_chain:
        cp, vpc, dmin, dmax, mod = chain.cp, chain.vpc, chain.dmin, chain.dmax, chain.mod
        alpha = filter_alpha(velocity_filter_hz, dt)
    else:
        cp, vpc, dmin, dmax, mod, alpha = np.zeros((n, 6)), 1.0, -1, 1, 2, 0.0
    angular = np.zeros(n, dtype=np.bool_)
    angular[list(model.angular_pose_indices)] = True
    aux = model.kernel_params()
    sim_aux = plant_model.sim_params(coulomb_smoothing)

    def call(nsteps, theta, z_out=None):
        return run(controller.law_id, controller.K, controller.Gamma, controller.zlim, theta,
                   controller.th_min, controller.th_max, controller._limit, controller.margin_stop,
                   controller.coulomb_smoothing, angular, trajectory.kind, trajectory.params, n,
                   model.layout, aux.copy(), sim_aux.copy(), q0.astype(float), float(dt), nsteps,
                   int(substeps), use_chain, cp, vpc, dmin, dmax, mod, model.home(), alpha,
                   int(delay_samples), rec["chi"], rec["chi_true"], rec["chi_d"], rec["tau_cmd"],
                   rec["tau_applied"], rec["q"], rec_theta, every, stats)

    if getattr(run, "signatures", None) == []:      # compile outside the timed run
        call(0, controller.theta.copy())
        stats[:] = 0
    wall0 = time.perf_counter()
    z, theta = call(steps, controller.theta)
    wall = time.perf_counter() - wall0
    controller.z[:] = z
    last = int(stats[engine.LAST_STEP]) + 1
    ok, reason = True, ""
    if stats[engine.PLANT_CODE]:
        ok = False
        reason = (f"plant stopped at t = {(last - 1) * dt:.3f} s: "
                  f"{plant_model.reason_for(int(stats[engine.PLANT_CODE]))}")
    failures = int(stats[engine.CONTROL_FAILURES])
    if failures and ok:
        code = int(stats[engine.FIRST_FAIL_CODE])
        why = {laws.NONFINITE: "non-finite effort",
               laws.NEAR_SINGULAR: f"too near a singularity (margin < {controller.margin_stop})"}.get(
                   code) or model.reason_for(code)
        reason = (f"{failures} control steps failed, first at t = "
                  f"{stats[engine.FIRST_FAIL_STEP] * dt:.3f} s: {why}")
    internal = {}
    if every:
        internal["theta_hat"] = rec_theta[: (last - 1) // every + 1].copy()
    return RunRecord(
        robot=model.name, controller=controller.name, hardware_effects=use_chain, dt=dt,
        t=np.arange(last) * dt, **{key: v[:last] for key, v in rec.items()}, ok=ok, reason=reason,
        wall_time=wall, control_failures=failures, saturations=int(stats[engine.SATURATIONS]),
        internal=internal)
