"""The five-bar robot model: :class:`FiveBar` (thesis chapter 4) on the kernels of this package."""
from __future__ import annotations

import math

import numpy as np

from ..base import ConfigError, KinematicsResult, ModelInputError, PoseState, RobotModel, as_vector
from ..friction import friction_kernel
from ..projection import project
from .dynamics import _MC, _joint_accel, regressor_kernel
from .kernels import _fill, pose_kernel, state_kernel
from .kinematics import _REASONS, OK, SINGULAR, _dk_point, _ik_leg, _passive
from .parameters import FiveBarParams


class FiveBar(RobotModel):
    """The five-bar of thesis chapter 4 with the robot-model interface.

    ``working_mode`` (eps1, eps2) is used by inverse kinematics (the desired motion),
    ``assembly_mode`` (sigma) by direct kinematics (the measured motion).
    ``singularity_margin`` is the smallest |sin beta_i| and |sin(theta2 - theta1)| that
    counts as "away from singularities" for trajectories and diagnostics.
    """

    name = "fivebar"
    n = 2
    m = 4
    joint_names = ("q1", "q2")
    passive_names = ("beta1", "beta2")
    pose_names = ("x", "y")
    joint_units = ("rad", "rad")
    pose_units = ("m", "m")
    effort_units = ("N*m", "N*m")
    theta_names = ("delta1", "delta2", "zeta1", "zeta2", "xi1", "xi2", "fv1", "fv2", "fc1", "fc2")
    margin_names = ("sin_beta1", "sin_beta2", "sin_theta21")
    reasons = _REASONS
    state_kernel = staticmethod(state_kernel)
    pose_kernel = staticmethod(pose_kernel)
    terms_kernel = staticmethod(_fill)
    accel_kernel = staticmethod(_joint_accel)
    regressor_kernel = staticmethod(regressor_kernel)

    def __init__(self, params: FiveBarParams | None = None, working_mode=(-1, -1),
                 assembly_mode: int = 1, singularity_margin: float = 0.1,
                 home_q=(0.0, math.pi / 2), singularity_stop: float = 0.02):
        self.params = params or FiveBarParams()
        self.params.validate()
        self.working_mode = self._check_working_mode(working_mode)
        self.assembly_mode = self._check_assembly_mode(assembly_mode)
        if not (0.0 < float(singularity_margin) < 1.0):
            raise ConfigError(f"fivebar singularity_margin: must be in (0, 1), got {singularity_margin!r}")
        self.singularity_margin = float(singularity_margin)
        if not (0.0 <= float(singularity_stop) < self.singularity_margin):
            raise ConfigError(f"fivebar singularity_stop: must be in [0, singularity_margin), "
                              f"got {singularity_stop!r}")
        self.singularity_stop = float(singularity_stop)
        self._g = self.params.geometry()
        self._th = self.params.theta_dynamic()
        self._fric = self.params.friction_coeffs()
        self._home = as_vector(home_q, 2, "home_q")
        self._aux = self.kernel_params()

    def kernel_params(self) -> np.ndarray:
        """[sigma, eps1, eps2, l0..l4, delta1, delta2, zeta1, zeta2, xi1, xi2]."""
        return np.concatenate([[float(self.assembly_mode)], np.array(self.working_mode, dtype=float),
                               self._g, self._th])

    def sim_params(self, smooth: float) -> np.ndarray:
        """[sigma, l0..l4, delta.., friction (2x4), smooth] for the plant kernel."""
        return np.concatenate([[float(self.assembly_mode)], self._g, self._th,
                               self._fric.ravel(), [float(smooth)]])

    # ------------------------------------------------------------ configuration
    @classmethod
    def from_config(cls, cfg: dict) -> "FiveBar":
        kin = dict(cfg.get("kinematics", {}))
        return cls(FiveBarParams.from_dict(cfg.get("model")),
                   working_mode=tuple(kin.get("working_mode", (-1, -1))),
                   assembly_mode=int(kin.get("assembly_mode", 1)),
                   singularity_margin=float(kin.get("singularity_margin", 0.1)),
                   home_q=kin.get("home_q", (0.0, math.pi / 2)),
                   singularity_stop=float(kin.get("singularity_stop", 0.02)))

    @staticmethod
    def _check_working_mode(mode):
        try:
            e1, e2 = (int(v) for v in mode)
        except (TypeError, ValueError):
            raise ModelInputError(f"working_mode: expected (eps1, eps2) with eps = +-1, got {mode!r}") from None
        if e1 not in (-1, 1) or e2 not in (-1, 1):
            raise ModelInputError(f"working_mode: eps must be +1 or -1, got {mode!r}")
        return (e1, e2)

    @staticmethod
    def _check_assembly_mode(mode):
        if mode not in (-1, 1):
            raise ModelInputError(f"assembly_mode: must be +1 or -1, got {mode!r}")
        return int(mode)

    def home(self) -> np.ndarray:
        return self._home.copy()

    def theta(self) -> np.ndarray:
        p = self.params
        return np.concatenate([self._th, [p.fv_pos[0], p.fv_pos[1], p.fc_pos[0], p.fc_pos[1]]])

    # -------------------------------------------------------------- kinematics
    def forward_kinematics(self, q, mode=None, guess=None) -> KinematicsResult:
        """Direct kinematics (4.2.2) in assembly mode ``mode`` (default: the model's)."""
        q = as_vector(q, 2, "q")
        sigma = self.assembly_mode if mode is None else self._check_assembly_mode(mode)
        code, x, y = _dk_point(q[0], q[1], float(sigma), self._g)
        if code != OK:
            return KinematicsResult(False, _REASONS[code], mode=(sigma,))
        b1, b2 = _passive(q[0], q[1], x, y, self._g)
        return KinematicsResult(True, "", q=q, chi=np.array([x, y]),
                                rho=np.array([q[0], q[1], b1, b2]), mode=(sigma,))

    def forward_kinematics_all(self, q) -> list[KinematicsResult]:
        """Both assembly modes (sigma = +1, -1)."""
        return [self.forward_kinematics(q, mode=s) for s in (1, -1)]

    def inverse_kinematics(self, chi, mode=None) -> KinematicsResult:
        """Inverse kinematics (4.9-4.13) in working mode ``mode`` = (eps1, eps2)."""
        chi = as_vector(chi, 2, "chi")
        e1, e2 = self.working_mode if mode is None else self._check_working_mode(mode)
        g = self._g
        c1, q1, _ = _ik_leg(chi[0], chi[1], float(e1), g[1], g[2], -g[0])
        c2, q2, _ = _ik_leg(chi[0], chi[1], float(e2), g[3], g[4], g[0])
        if c1 != OK or c2 != OK:
            legs = [str(i + 1) for i, c in enumerate((c1, c2)) if c != OK]
            return KinematicsResult(
                False, f"unreachable: pose ({chi[0]:.6g}, {chi[1]:.6g}) m is outside the reach of leg "
                       f"{' and '.join(legs)}", mode=(e1, e2))
        b1, b2 = _passive(q1, q2, chi[0], chi[1], g)
        return KinematicsResult(True, "", q=np.array([q1, q2]), chi=chi,
                                rho=np.array([q1, q2, b1, b2]), mode=(e1, e2))

    def inverse_kinematics_all(self, chi) -> list[KinematicsResult]:
        """The four working modes (eps1, eps2) in {+-1}^2."""
        return [self.inverse_kinematics(chi, mode=(a, b)) for a in (1, -1) for b in (1, -1)]

    def passive_angles(self, q, chi) -> np.ndarray:
        """beta = (beta1, beta2) from q and chi, eqs. 4.12-4.13."""
        q = as_vector(q, 2, "q")
        chi = as_vector(chi, 2, "chi")
        return np.array(_passive(q[0], q[1], chi[0], chi[1], self._g))

    def modes_of(self, rho) -> tuple[tuple[int, int], int]:
        """(working mode eps, assembly mode sigma) of configuration rho."""
        rho = as_vector(rho, 4, "rho")
        eps = tuple(int(-np.sign(np.sin(b))) or 1 for b in rho[2:])
        g = self._g
        b1 = np.array([g[1] * np.cos(rho[0]) - g[0], g[1] * np.sin(rho[0])])
        b2 = np.array([g[3] * np.cos(rho[1]) + g[0], g[3] * np.sin(rho[1])])
        p = b1 + g[2] * np.array([np.cos(rho[0] + rho[2]), np.sin(rho[0] + rho[2])])
        d, e = b2 - b1, p - b1
        return eps, int(np.sign(d[0] * e[1] - d[1] * e[0])) or 1

    def state_from_joints(self, q, qd, guess=None):
        """PoseState from measured joints.

        With ``guess`` (the previous configuration rho) the assembly mode is kept
        continuous: near a type-2 singularity, where the two direct-kinematics
        solutions meet, the one closer to ``guess`` is taken (and becomes the model's
        assembly mode)."""
        st = super().state_from_joints(q, qd)
        if guess is None or st.margins.get("sin_theta21", 1.0) >= self.singularity_margin:
            return st
        guess = as_vector(guess, 4, "guess")
        other_aux = self._aux.copy()
        other_aux[0] = -other_aux[0]
        buf = np.empty(self.layout[-1])
        code = state_kernel(self._input(q, 2, "q"), self._input(qd, 2, "q_dot"), other_aux, buf)
        if code not in (OK, SINGULAR):
            return st
        other = PoseState(code, self.reason_for(code, buf), buf, self.layout_tuple, 2, 4, self.margin_names)
        d_this = np.abs(np.sin(0.5 * (st.rho - guess))).max() if st.code in (OK, SINGULAR) else np.inf
        d_other = np.abs(np.sin(0.5 * (other.rho - guess))).max()
        if d_other < d_this:
            self.assembly_mode = -self.assembly_mode
            self._aux[0] = float(self.assembly_mode)
            return other
        return st

    def state_from_pose(self, chi, chi_dot, mode=None):
        if mode is None:
            return super().state_from_pose(chi, chi_dot)
        aux = self._aux.copy()
        aux[1:3] = self._check_working_mode(mode)
        buf = np.empty(self.layout[-1])
        code = pose_kernel(as_vector(chi, 2, "chi"), as_vector(chi_dot, 2, "chi_dot"), aux, buf)
        return PoseState(code, self.reason_for(code, buf), buf, self.layout, 2, 4, self.margin_names)

    # --------------------------------------------------- non-minimal model (4.38)
    def constraint(self, rho) -> np.ndarray:
        """gamma(rho) (4.34-4.35), zero on the mechanism."""
        q1, q2, b1, b2 = as_vector(rho, 4, "rho")
        l0, l1, l2, l3, l4 = self._g
        return np.array([
            l1 * np.cos(q1) + l2 * np.cos(q1 + b1) - l3 * np.cos(q2) - l4 * np.cos(q2 + b2) - 2 * l0,
            l1 * np.sin(q1) + l2 * np.sin(q1 + b1) - l3 * np.sin(q2) - l4 * np.sin(q2 + b2)])

    def constraint_jacobian(self, rho) -> np.ndarray:
        """D(rho) = d gamma / d rho, (2, 4), eqs. 4.36-4.37."""
        q1, q2, b1, b2 = as_vector(rho, 4, "rho")
        _, l1, l2, l3, l4 = self._g
        t1, t2 = q1 + b1, q2 + b2
        return np.array([
            [-(l1 * np.sin(q1) + l2 * np.sin(t1)), l3 * np.sin(q2) + l4 * np.sin(t2), -l2 * np.sin(t1), l4 * np.sin(t2)],
            [l1 * np.cos(q1) + l2 * np.cos(t1), -(l3 * np.cos(q2) + l4 * np.cos(t2)), l2 * np.cos(t1), -l4 * np.cos(t2)]])

    def pose_of(self, rho) -> np.ndarray:
        """chi from rho by leg 1 (4.30-4.31)."""
        rho = as_vector(rho, 4, "rho")
        l0, l1, l2 = self._g[0], self._g[1], self._g[2]
        return np.array([l1 * np.cos(rho[0]) - l0 + l2 * np.cos(rho[0] + rho[2]),
                         l1 * np.sin(rho[0]) + l2 * np.sin(rho[0] + rho[2])])

    def M(self, rho) -> np.ndarray:
        """Non-minimal inertia matrix M(rho) (4, 4), rho = (q1, q2, beta1, beta2)."""
        return _MC(as_vector(rho, 4, "rho"), np.zeros(4), self._th)[0]

    def C(self, rho, rho_dot) -> np.ndarray:
        """Non-minimal Coriolis matrix C(rho, rho_dot) (4, 4) of 4.38."""
        return _MC(as_vector(rho, 4, "rho"), as_vector(rho_dot, 4, "rho_dot"), self._th)[1]

    def g(self, rho) -> np.ndarray:
        """Gravity vector: zero, the mechanism moves in a horizontal plane (4.27)."""
        as_vector(rho, 4, "rho")
        return np.zeros(4)

    def S(self, rho) -> np.ndarray:
        """S(rho) (4, 2): rho_dot = S chi_dot (appendix C.1)."""
        return self.state_at(rho, np.zeros(2)).S.copy()

    def S_dot(self, rho, chi_dot) -> np.ndarray:
        return self.state_at(rho, chi_dot, vel_is_joint=False).S_dot.copy()

    def R(self, rho) -> np.ndarray:
        """R(rho) = [I; J_R] (4.42) (4, 2): rho_dot = R q_dot."""
        st = self.state_at(rho, np.zeros(2))
        return st.S @ st.J_A

    def R_dot(self, rho, q_dot) -> np.ndarray:
        """Time derivative of R along q_dot: R_dot = S_dot J_A + S J_A_dot."""
        st = self.state_at(rho, q_dot)
        JAd = -st.J_A @ st.S_dot[:2] @ st.J_A
        return st.S_dot @ st.J_A + st.S @ JAd

    def analytic_jacobian(self, rho) -> np.ndarray:
        return self.state_at(rho, np.zeros(2)).J_A.copy()

    def joint_space_terms(self, q, qd):
        """(Mr, Cr, gr) of the minimal joint-space model (4.45): Mr = R^T M R etc."""
        st = self.state_from_joints(q, qd)
        if not st.ok:
            raise ModelInputError(f"joint_space_terms: {st.reason}")
        R, Rd = self.R(st.rho), self.R_dot(st.rho, st.qd)
        M, C = self.M(st.rho), self.C(st.rho, st.rho_dot)
        return R.T @ M @ R, R.T @ M @ Rd + R.T @ C @ R, R.T @ self.g(st.rho)

    # -------------------------------------------------------------- dynamics
    def friction(self, qd, smooth: float = 0.0) -> np.ndarray:
        return friction_kernel(as_vector(qd, 2, "q_dot"), self._fric, float(smooth))

    def pose_friction(self, state, smooth: float = 0.0) -> np.ndarray:
        """fs = J_A^{-T} f(q_dot) (4.66)."""
        return state.J_A_inv.T @ self.friction(state.qd, smooth)

    def pose_terms_with(self, state, theta):
        """(Ms, Cs, gs) at ``state`` with dynamic parameters theta[:6] (4.6.5)."""
        theta = as_vector(theta, 10, "theta")
        M, C = _MC(state.rho, state.rho_dot, theta[:6])
        Ms, Cs, gs = project(state.S, state.S_dot, M, C, np.zeros(4))
        return Ms, Cs, gs
