"""Pose-space (operational-space) motion controllers, thesis sections 3.3 and 4.6.

Every law computes a pose-space generalized force F and applies it through the
analytic Jacobian, ``tau_q = J_A^T(q) F`` (3.18-3.24).  Errors are
``e = chi_d - chi`` (angles wrapped) and ``e_dot = chi_dot_d - chi_dot``.

Where the thesis's chapter-4 text disagrees with its own chapter-3 equations (the errata
are listed in docs/MODEL.md), the laws here follow the equations that the stability proofs in the
literature (Kelly, Santibanez & Loria) are about:

* PD with precompensation evaluates the model on the *desired* motion, eq. 3.20:
  ``F = Kp e + Kv e_dot + Ms(rho_d) chi_dd_d + Cs(rho_d, rho_dot_d) chi_dot_d + gs(rho_d)``
  (4.6.3 prints Ms(rho), Cs(rho, rho_dot), which would make it PD+).
* Computed torque uses ``Cs chi_dot`` (measured velocity), eqs. 3.24 and 5.81
  (4.6.4 prints Cs chi_dot_d, which does not cancel the Coriolis term).
* The adaptive law is Slotine-Li with sliding variable ``s = e_dot + Lambda e``
  (4.6.5 prints "s = chi_dot + Lambda e", a typo: its own K_d s = K_d e_dot +
  K_d Lambda e) and the regressor at the reference motion
  ``chi_dot_r = chi_dot_d + Lambda e``, ``chi_dd_r = chi_dd_d + Lambda e_dot``.

Gains are symmetric positive definite matrices; a scalar means ``k I`` and a list
the diagonal.  Units: for PD-type laws Kp [N/m | N*m/rad], Kv [N*s/m | N*m*s/rad];
for computed torque Kp [1/s^2], Kv [1/s] (they multiply Ms).
"""
from __future__ import annotations

import math
from abc import ABC, abstractmethod

import numpy as np

from . import laws
from ..base import ConfigError, PoseState, RobotModel


class Reference:
    """Desired pose, velocity and acceleration at one sample, each (n,).

    Stored as one flat vector ``buf = [chi, chi_dot, chi_ddot]`` (what the compiled
    laws read); the three fields are views of it.
    """

    __slots__ = ("buf", "n")

    def __init__(self, chi, chi_dot, chi_ddot):
        self.buf = np.concatenate((chi, chi_dot, chi_ddot)).astype(np.float64, copy=False)
        self.n = self.buf.shape[0] // 3

    @classmethod
    def from_buffer(cls, buf: np.ndarray) -> "Reference":
        obj = cls.__new__(cls)
        obj.buf = buf
        obj.n = buf.shape[0] // 3
        return obj

    @property
    def chi(self):
        return self.buf[:self.n]

    @property
    def chi_dot(self):
        return self.buf[self.n:2 * self.n]

    @property
    def chi_ddot(self):
        return self.buf[2 * self.n:]


class ControlOutput:
    """Result of one control step.

    ``tau`` (n,) joint efforts [N*m | N], finite, already saturated to the
    controller's effort limit when one is set (``saturated`` marks those axes);
    ``force`` the pose-space force F before J_A^T; ``error``/``error_dot`` e and e_dot.
    When ``ok`` is False, ``tau`` is zero and must not be sent; ``reason`` says why.
    """

    __slots__ = ("ok", "reason", "tau", "error", "error_dot", "force", "saturated")

    def __init__(self, ok, reason, tau, error, error_dot, force, saturated):
        self.ok = ok
        self.reason = reason
        self.tau = tau
        self.error = error
        self.error_dot = error_dot
        self.force = force
        self.saturated = saturated


def gain_matrix(value, n: int, where: str) -> np.ndarray:
    """A symmetric positive definite (n, n) gain from a scalar, a diagonal or a matrix."""
    try:
        arr = np.asarray(value, dtype=float)
    except (TypeError, ValueError):
        raise ConfigError(f"{where}: not numeric: {value!r}") from None
    if arr.ndim == 0:
        arr = arr * np.eye(n)
    elif arr.shape == (n,):
        arr = np.diag(arr)
    elif arr.shape != (n, n):
        raise ConfigError(f"{where}: expected a scalar, {n} diagonal entries or a {n}x{n} matrix, "
                          f"got shape {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ConfigError(f"{where}: contains NaN or Inf")
    if not np.allclose(arr, arr.T, rtol=1e-12, atol=1e-12 * max(1.0, float(np.abs(arr).max()))):
        raise ConfigError(f"{where}: must be symmetric")
    eig = np.linalg.eigvalsh(arr)
    if eig.min() <= 0:
        raise ConfigError(f"{where}: must be positive definite (smallest eigenvalue {eig.min():.6g})")
    return arr


def _positive_vector(value, n: int, where: str) -> np.ndarray:
    arr = np.asarray(value, dtype=float)
    if arr.ndim == 0:
        arr = np.full(n, float(arr))
    if arr.shape != (n,) or not np.all(np.isfinite(arr)) or np.any(arr <= 0):
        raise ConfigError(f"{where}: expected {n} finite numbers > 0, got {value!r}")
    return arr


class PoseController(ABC):
    """Base class: gain parsing and the call into the compiled law.

    ``effort_limit`` (n,) optional: the output is saturated to +-limit and the
    saturated axes flagged (PID anti-windup uses this).
    """

    name = ""
    law_id = -1
    required_gains: tuple[str, ...] = ()
    optional_gains: tuple[str, ...] = ()
    p = 0                    # number of adapted parameters
    #: False freezes the internal state: the law still computes its effort from the
    #: integral / estimate as they are, but :meth:`compute` leaves them unchanged (the
    #: nodes clear it while the bridge does not apply their commands, so nothing winds up)
    adapt = True

    def __init__(self, model: RobotModel, gains: dict | None = None, effort_limit=None):
        self.model = model
        n = self.n = model.n
        gains = dict(gains or {})
        where = f"controllers.{self.name}"
        missing = [k for k in self.required_gains if k not in gains]
        if missing:
            raise ConfigError(f"{where}: missing gains {missing}")
        unknown = set(gains) - set(self.required_gains) - set(self.optional_gains)
        if unknown:
            raise ConfigError(f"{where}: unknown keys {sorted(unknown)} "
                              f"(expected {list(self.required_gains + self.optional_gains)})")
        self.gains = gains
        self.effort_limit = None if effort_limit is None else _positive_vector(
            effort_limit, n, f"{where}.effort_limit")
        self._limit = np.zeros(n) if self.effort_limit is None else self.effort_limit.copy()
        #: below this singularity measure the controller refuses to compute (model attribute)
        self.margin_stop = float(model.singularity_stop)
        # packed arrays for the compiled law (laws.control_step)
        self.K = np.zeros((5, n, n))
        self.Gamma = np.zeros((1, 1))
        self.zlim = np.full(n, np.inf)
        self.theta0 = np.zeros(1)
        self.th_min = np.zeros(1)
        self.th_max = np.zeros(1)
        self.coulomb_smoothing = 0.0
        self._angular = np.zeros(n, dtype=np.bool_)
        self._angular[list(model.angular_pose_indices)] = True
        self._configure(gains, where)
        self._err = np.zeros(2 * n)
        self._rm = np.zeros(3 * n)
        self._noY = np.zeros((n, max(self.p, 1)))
        self.reset()

    @abstractmethod
    def _configure(self, gains: dict, where: str) -> None:
        """Parse and validate the gains into the packed arrays."""

    def reset(self) -> None:
        """Forget all internal state (integral, adaptive estimate)."""
        self.z = np.zeros(self.n)
        self.theta = self.theta0.copy()

    def internal_state(self) -> dict[str, np.ndarray]:
        """Named internal state for monitoring (e.g. the integral, theta_hat)."""
        return {}

    def _fail(self, reason: str) -> ControlOutput:
        z = np.zeros(self.n)
        return ControlOutput(False, reason, z, self._err[:self.n].copy(), self._err[self.n:].copy(),
                             z.copy(), np.zeros(self.n, dtype=bool))

    @staticmethod
    def _bad_reference(ref: Reference) -> str:
        """Why the reference is unusable ('' if finite); checked only once a step failed."""
        for name, v in (("chi_d", ref.chi), ("chi_dot_d", ref.chi_dot), ("chi_ddot_d", ref.chi_ddot)):
            if not np.all(np.isfinite(v)):
                return f"reference {name} contains NaN or Inf: {np.asarray(v).tolist()}"
        return ""

    def compute(self, state: PoseState, ref: Reference, dt: float) -> ControlOutput:
        """One control step at sample period ``dt`` (s), which integrators use; the
        integral / estimate advance unless :attr:`adapt` is False."""
        n = self.n
        off = self.model.layout
        if not state.ok:
            self._err[:] = 0.0
            return self._fail(f"measured state unusable: {state.reason}")
        if not (dt > 0.0 and math.isfinite(dt)):
            self._err[:] = 0.0
            return self._fail(f"sample period dt must be finite and > 0, got {dt!r}")
        err = self._err
        laws.pose_errors(state.buf, off, n, ref.buf, self._angular, err)
        dbuf = state.buf
        Y = self._noY
        if self.law_id == laws.PD_PRECOMPENSATION:
            why = self._bad_reference(ref)      # before the model, which would raise on it
            if why:
                return self._fail(why)
            d = self.model.state_from_pose(ref.chi, ref.chi_dot)
            if not d.ok:
                return self._fail(f"desired pose unusable: {d.reason}")
            dbuf = d.buf
        elif self.law_id == laws.ADAPTIVE:
            laws.reference_motion(ref.buf, err, self.K[3], n, self._rm)
            Y = self.model.regressor_kernel(state.buf, off, self._rm[:n], self._rm[n:2 * n],
                                            self.model._aux, self.coulomb_smoothing)
        out = np.empty(3 * n)
        z, theta = (self.z, self.theta) if self.adapt else (self.z.copy(), self.theta.copy())
        code = laws.control_step(self.law_id, state.buf, off, n, dbuf, Y, ref.buf, err, self.K,
                                 self.Gamma, z, self.zlim, theta, self.th_min, self.th_max,
                                 self._rm, self._limit, self.margin_stop, float(dt), out)
        if code == laws.NEAR_SINGULAR:
            st = state.margins
            worst = min(st, key=st.get)
            return self._fail(f"too near a singularity: {worst} = {st[worst]:.3g} < {self.margin_stop:.3g}")
        if code != 0:
            return self._fail(self._bad_reference(ref)
                              or "non-finite effort computed (model evaluated too near a singularity)")
        return ControlOutput(True, "", out[:n], err[:n].copy(), err[n:].copy(), out[n:2 * n],
                             out[2 * n:] > 0.5)


class PD(PoseController):
    """PD, eq. 3.18: F = Kp e + Kv e_dot."""

    name = "pd"
    law_id = laws.PD
    required_gains = ("kp", "kv")

    def _configure(self, gains, where):
        self.K[0] = gain_matrix(gains["kp"], self.n, f"{where}.kp")
        self.K[1] = gain_matrix(gains["kv"], self.n, f"{where}.kv")

    @property
    def Kp(self):
        return self.K[0]

    @property
    def Kv(self):
        return self.K[1]


class PID(PD):
    """PID, eq. 3.19, with anti-windup.

    The integral of e is clamped to +-``integral_limit`` (per axis, pose unit times s)
    and frozen while any axis of the output is saturated (conditional integration),
    so a saturated actuator does not wind it up.
    """

    name = "pid"
    law_id = laws.PID
    required_gains = ("kp", "kv", "ki")
    optional_gains = ("integral_limit",)

    def _configure(self, gains, where):
        super()._configure(gains, where)
        self.K[2] = gain_matrix(gains["ki"], self.n, f"{where}.ki")
        self.zlim = _positive_vector(gains.get("integral_limit", np.inf), self.n, f"{where}.integral_limit")

    @property
    def integral(self):
        return self.z

    def internal_state(self):
        return {"integral": self.z.copy()}


class PDPrecompensation(PD):
    """PD with precompensation, eq. 3.20 (model on the desired motion rho_d)."""

    name = "pd_precompensation"
    law_id = laws.PD_PRECOMPENSATION


class PDPlus(PD):
    """PD+, eq. 3.21: F = Kp e + Kv e_dot + Ms chi_dd_d + Cs chi_dot_d + gs (measured rho)."""

    name = "pd_plus"
    law_id = laws.PD_PLUS


class PDCompensation(PD):
    """PD with compensation, eqs. 3.22-3.23, Lambda = Kv^{-1} Kp."""

    name = "pd_compensation"
    law_id = laws.PD_COMPENSATION

    def _configure(self, gains, where):
        super()._configure(gains, where)
        self.K[3] = np.linalg.solve(self.K[1], self.K[0])

    @property
    def Lam(self):
        return self.K[3]


class ComputedTorque(PD):
    """Computed torque, eqs. 3.24 / 5.81: F = Ms (chi_dd_d + Kv e_dot + Kp e) + Cs chi_dot + gs."""

    name = "computed_torque"
    law_id = laws.COMPUTED_TORQUE


class Adaptive(PoseController):
    """Slotine-Li adaptive law in pose space (thesis 4.6.5, corrected as above).

    ``F = Y(rho, rho_dot, chi_dot_r, chi_dd_r) theta_hat + Kd s``,
    ``theta_hat_dot = Gamma Y^T s`` (explicit Euler at the sample period).

    Gains: ``lambda`` (SPD), ``kd`` (SPD), ``gamma`` (SPD, p x p or p diagonal).
    Options: ``theta0`` initial estimate (default: the model's nominal theta),
    ``theta_min``/``theta_max`` a box the estimate is projected onto (default:
    theta >= 0, all the parameters of 4.6.5 are physically non-negative),
    ``coulomb_smoothing`` (velocity scale of tanh in the Coulomb regressor, 0 = sign).
    The estimate is state: read it with ``theta_hat``, reset it with ``reset()``.
    """

    name = "adaptive"
    law_id = laws.ADAPTIVE
    required_gains = ("lambda", "kd", "gamma")
    optional_gains = ("theta0", "theta_min", "theta_max", "coulomb_smoothing")

    def _configure(self, gains, where):
        model = self.model
        if model.regressor_kernel is None:
            raise ConfigError(f"{where}: robot {model.name!r} has no linear parametrization")
        theta = np.asarray(model.theta(), dtype=float)
        p = self.p = theta.shape[0]
        self.K[3] = gain_matrix(gains["lambda"], self.n, f"{where}.lambda")
        self.K[4] = gain_matrix(gains["kd"], self.n, f"{where}.kd")
        self.Gamma = gain_matrix(gains["gamma"], p, f"{where}.gamma")
        theta0 = np.asarray(gains.get("theta0", theta), dtype=float)
        if theta0.shape != (p,) or not np.all(np.isfinite(theta0)):
            raise ConfigError(f"{where}.theta0: expected {p} finite numbers")
        self.theta0 = theta0.copy()
        self.th_min = np.broadcast_to(np.asarray(gains.get("theta_min", 0.0), dtype=float), (p,)).copy()
        self.th_max = np.broadcast_to(np.asarray(gains.get("theta_max", np.inf), dtype=float), (p,)).copy()
        if (np.any(self.th_min > self.th_max) or np.any(theta0 < self.th_min)
                or np.any(theta0 > self.th_max)):
            raise ConfigError(f"{where}: need theta_min <= theta0 <= theta_max")
        self.coulomb_smoothing = float(gains.get("coulomb_smoothing", 0.0))
        if not math.isfinite(self.coulomb_smoothing) or self.coulomb_smoothing < 0:
            raise ConfigError(f"{where}.coulomb_smoothing: must be >= 0")

    @property
    def theta_hat(self):
        return self.theta

    @property
    def Lam(self):
        return self.K[3]

    @property
    def Kd(self):
        return self.K[4]

    def internal_state(self):
        return {"theta_hat": self.theta.copy()}


CONTROLLERS: dict[str, type[PoseController]] = {
    c.name: c for c in (PD, PID, PDPrecompensation, PDPlus, PDCompensation, ComputedTorque, Adaptive)}

#: the order of thesis Table 4.3, then the two laws the thesis describes but did not run
CONTROLLER_ORDER = ("pd", "pid", "pd_precompensation", "computed_torque", "adaptive",
                    "pd_plus", "pd_compensation")


def check_controller_name(name: str) -> str:
    """``name`` if it is a controller, else ConfigError listing the valid names."""
    if name not in CONTROLLERS:
        raise ConfigError(f"controller: unknown controller {name!r}; choose one of {list(CONTROLLER_ORDER)}")
    return name


def make_controller(name: str, model: RobotModel, gains: dict | None = None,
                    effort_limit=None) -> PoseController:
    """Controller by name; unknown names raise ConfigError listing the valid ones."""
    return CONTROLLERS[check_controller_name(name)](model, gains, effort_limit)
