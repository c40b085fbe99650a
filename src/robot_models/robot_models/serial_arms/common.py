"""What the two serial arms share: status codes, configuration helpers, damped least
squares and ``_SerialBase`` (rho = q, mode handling, the Python-side API)."""
from __future__ import annotations

import math

import numpy as np

from ..base import ConfigError, KinematicsResult, ModelInputError, PoseState, RobotModel, as_vector
from ..friction import friction_kernel
from ..util import wrap_angle as _wrap

# status codes of the kernels
OK = 0
SINGULAR = 1        # a singularity measure below the numerical floor
UNREACHABLE = 2     # IK: pose outside the workspace

#: below this the kernels refuse to divide (a value, not an exception)
NUMERICAL_FLOOR = 1e-9


# ------------------------------------------------------------------ helpers


def _kin_float(kin: dict, key: str, default: float, owner: str) -> float:
    v = kin.get(key, default)
    if isinstance(v, bool) or not isinstance(v, (int, float)):
        raise ConfigError(f"{owner} kinematics.{key}: must be a number, got {v!r}")
    return float(v)


def _check_signs(mode, count: int, what: str) -> tuple:
    try:
        vals = tuple(int(v) for v in mode)
        exact = all(float(v) == int(v) for v in mode)
    except (TypeError, ValueError):
        raise ModelInputError(f"{what}: expected {count} signs (+1 or -1), got {mode!r}") from None
    if len(vals) != count or not exact or any(v not in (-1, 1) for v in vals):
        raise ModelInputError(f"{what}: expected {count} signs (+1 or -1), got {mode!r}")
    return vals


def damped_least_squares(fk, jac, chi, q0, damping: float = 0.05, threshold: float = 0.1,
                         tol: float = 1e-12, max_iter: int = 100, max_step: float = 0.5) -> KinematicsResult:
    """Numerical inverse kinematics by damped least squares (the paper's conclusion).

    Iterates ``dq = J^T (J J^T + lambda^2 I)^{-1} (chi - fk(q))`` from ``q0`` with the
    numerically filtered damping of Chiaverini/Nakamura: ``lambda^2 = 0`` while the
    smallest singular value of J is above ``threshold`` (plain Newton steps, quadratic
    convergence) and ``lambda^2 = damping^2 (1 - (sigma_min / threshold)^2)`` near a
    singularity, so the step stays bounded there.  A step longer than ``max_step`` (rad)
    is scaled down.  Returns a :class:`KinematicsResult` with ``iterations`` and
    ``residual`` (|chi - fk(q)| in m); ``success`` is False, with a reason, when the
    residual is still above ``tol`` after ``max_iter`` iterations (typically a pose
    outside the workspace: the iteration then ends at the nearest reachable point).
    """
    q = np.array(q0, dtype=float)
    n = q.shape[0]
    res = math.inf
    for it in range(max_iter + 1):
        e = chi - fk(q)
        res = float(np.linalg.norm(e))
        if res <= tol:
            return KinematicsResult(True, "", q=np.array([_wrap(v) for v in q]), chi=chi.copy(),
                                    rho=np.array([_wrap(v) for v in q]), iterations=it, residual=res)
        if it == max_iter:
            break
        J = jac(q)
        smin = float(np.linalg.svd(J, compute_uv=False)[-1])
        lam2 = 0.0 if smin >= threshold else damping ** 2 * (1.0 - (smin / threshold) ** 2)
        dq = J.T @ np.linalg.solve(J @ J.T + lam2 * np.eye(n), e)
        step = float(np.linalg.norm(dq))
        if step > max_step:
            dq *= max_step / step
        q = q + dq
    return KinematicsResult(False, f"did not converge: residual {res:.3g} m after {max_iter} iterations "
                                   f"(tolerance {tol:.1g} m); the pose is probably outside the workspace",
                            q=np.array([_wrap(v) for v in q]), iterations=max_iter, residual=res)


class _SerialBase(RobotModel):
    """What the two arms share: rho = q, mode handling, the Python-side API."""

    _off: np.ndarray
    _mode_names: tuple[str, ...] = ()

    def _mode(self, mode):
        return self.working_mode if mode is None else _check_signs(mode, len(self._mode_names),
                                                                   f"{self.name} working_mode "
                                                                   f"{self._mode_names}")

    def home(self) -> np.ndarray:
        return self._home.copy()

    def _aux_with_mode(self, mode) -> np.ndarray:
        aux = self._aux.copy()
        aux[:len(self._mode_names)] = self._mode(mode)
        return aux

    def state_from_pose(self, chi, chi_dot, mode=None) -> PoseState:
        """PoseState at pose chi (inverse kinematics in working mode ``mode``)."""
        if mode is None:
            return super().state_from_pose(chi, chi_dot)
        buf = np.empty(self.layout[-1])
        code = self.pose_kernel(as_vector(chi, self.n, "chi"), as_vector(chi_dot, self.n, "chi_dot"),
                                self._aux_with_mode(mode), buf)
        return PoseState(code, self.reason_for(code, buf), buf, self.layout_tuple, self.n, self.m,
                         self.margin_names)

    def pose_of(self, rho) -> np.ndarray:
        """chi of configuration rho = q (the direct kinematics)."""
        return self.forward_kinematics(rho).chi

    def _ok_state(self, q, qd, what):
        st = self.state_from_joints(q, qd)
        if not st.ok:
            raise ModelInputError(f"{what} at q = {np.asarray(q).tolist()}: {st.reason}")
        return st

    # ------------------------------------------------------------ kinematics
    def inverse_kinematics_all(self, chi) -> list[KinematicsResult]:
        """Every branch of the closed-form inverse, one per working mode."""
        return [self.inverse_kinematics(chi, mode=m) for m in self.all_modes]

    def analytic_jacobian(self, q) -> np.ndarray:
        """J_A(q) = d chi / d q (n, n)."""
        return self._jac(as_vector(q, self.n, "q"), np.zeros(self.n))[1]

    def jacobian_dot(self, q, qd) -> np.ndarray:
        """J_A_dot(q, q_dot) = d/dt J_A (n, n)."""
        return self._jac(as_vector(q, self.n, "q"), as_vector(qd, self.n, "q_dot"))[2]

    def S(self, q) -> np.ndarray:
        """S = J_A^{-1} (n, n), raises ModelInputError at a singular q."""
        return self._ok_state(q, np.zeros(self.n), "S").S.copy()

    def S_dot(self, q, qd) -> np.ndarray:
        """S_dot = d/dt J_A^{-1} = -J_A^{-1} J_A_dot J_A^{-1} (n, n)."""
        return self._ok_state(q, qd, "S_dot").S_dot.copy()

    def forward_velocity(self, q, qd) -> np.ndarray:
        """chi_dot = J_A q_dot (eqs. 15-16 for the 2R arm)."""
        return self.analytic_jacobian(q) @ as_vector(qd, self.n, "q_dot")

    def forward_acceleration(self, q, qd, qdd) -> np.ndarray:
        """chi_ddot = J_A q_ddot + J_A_dot q_dot."""
        q = as_vector(q, self.n, "q")
        qd = as_vector(qd, self.n, "q_dot")
        _, J, Jd = self._jac(q, qd)
        return J @ as_vector(qdd, self.n, "q_ddot") + Jd @ qd

    def inverse_velocity(self, q, chi_dot) -> np.ndarray:
        """q_dot = J_A^{-1} chi_dot; raises ModelInputError naming the margin if singular."""
        return self.S(q) @ as_vector(chi_dot, self.n, "chi_dot")

    def inverse_acceleration(self, q, qd, chi_ddot) -> np.ndarray:
        """q_ddot = J_A^{-1} (chi_ddot - J_A_dot q_dot) (Campos-Caldera et al. 2017, after eq. 16)."""
        q = as_vector(q, self.n, "q")
        qd = as_vector(qd, self.n, "q_dot")
        return self.S(q) @ (as_vector(chi_ddot, self.n, "chi_ddot") - self._jac(q, qd)[2] @ qd)

    def inverse_kinematics_numeric(self, chi, q0=None, **options) -> KinematicsResult:
        """Damped-least-squares inverse from ``q0`` (default home), see
        :func:`damped_least_squares` for the options and what is reported."""
        chi = as_vector(chi, self.n, "chi")
        q0 = self.home() if q0 is None else as_vector(q0, self.n, "q0")
        res = damped_least_squares(lambda q: self._jac(q, np.zeros(self.n))[0],
                                   lambda q: self._jac(q, np.zeros(self.n))[1], chi, q0, **options)
        if res.success:
            res = KinematicsResult(True, "", q=res.q, chi=res.chi, rho=res.rho, mode=self.mode_of(res.q),
                                   iterations=res.iterations, residual=res.residual)
        return res

    # --------------------------------------------------------------- dynamics
    def M(self, q) -> np.ndarray:
        """Joint-space inertia matrix M(q) (n, n), in the model's joints."""
        return self._MCg(as_vector(q, self.n, "q"), np.zeros(self.n), self._th)[0]

    def C(self, q, qd) -> np.ndarray:
        """Coriolis/centrifugal matrix C(q, q_dot) (Christoffel symbols, M_dot - 2C skew)."""
        return self._MCg(as_vector(q, self.n, "q"), as_vector(qd, self.n, "q_dot"), self._th)[1]

    def g(self, q) -> np.ndarray:
        """Gravity torques g(q) = dU/dq (n,)."""
        return self._MCg(as_vector(q, self.n, "q"), np.zeros(self.n), self._th)[2]

    def inverse_dynamics(self, q, qd, qdd) -> np.ndarray:
        """Motor efforts tau = M q_dd + C q_d + g + f(q_d) (n,) [N*m]."""
        q = as_vector(q, self.n, "q")
        qd = as_vector(qd, self.n, "q_dot")
        M, C, g = self._MCg(q, qd, self._th)
        return M @ as_vector(qdd, self.n, "q_ddot") + C @ qd + g + self.friction(qd)

    def joint_space_terms(self, q, qd):
        """(M, C, g) of the joint-space model (R = I for a serial arm)."""
        q = as_vector(q, self.n, "q")
        return self._MCg(q, as_vector(qd, self.n, "q_dot"), self._th)

    def friction(self, qd, smooth: float = 0.0) -> np.ndarray:
        return friction_kernel(as_vector(qd, self.n, "q_dot"), self._fric, float(smooth))

    def pose_friction(self, state, smooth: float = 0.0) -> np.ndarray:
        """fs = J_A^{-T} f(q_dot)."""
        return state.J_A_inv.T @ self.friction(state.qd, smooth)

    def energy(self, q, qd) -> float:
        """Total mechanical energy T + U (J), from the link-by-link oracle."""
        return self.kinetic_energy_links(q, qd) + self.potential_energy(q)
