"""The 2-DOF arm's robot model: :class:`Serial2R`."""
from __future__ import annotations

import math

import numpy as np

from ...base import ConfigError, KinematicsResult, ModelInputError, as_vector
from ...projection import project
from ..closed_chain import ClosedChain
from ..common import NUMERICAL_FLOOR, OK, _SerialBase, _check_signs, _kin_float
from .dynamics import _s2_MCg, s2_accel_kernel, s2_regressor_kernel
from .kernels import _s2_fill, s2_pose_kernel, s2_state_kernel, s2_terms_kernel
from .kinematics import REASONS, _s2_ik, _s2_jac
from .parameters import Serial2RParams


class Serial2R(_SerialBase):
    """The 2-DOF arm of Campos-Caldera et al. (2017) in a vertical plane (motor angles, motor torques).

    ``working_mode = (elbow,)`` selects the inverse-kinematics branch (elbow =
    sign(sin q2)); ``singularity_margin`` is the smallest |sin q2| that counts as
    away from the elbow singularity (arm stretched at the workspace boundary, or
    folded).
    """

    name = "serial2r"
    n = 2
    m = 2
    joint_names = ("shoulder", "elbow")
    passive_names = ()
    pose_names = ("x", "y")
    joint_units = ("rad", "rad")
    pose_units = ("m", "m")
    effort_units = ("N*m", "N*m")
    margin_names = ("sin_q2",)
    theta_names = ("a1", "a2", "b", "g1", "g2", "fv1", "fv2", "fc1", "fc2")
    reasons = REASONS
    all_modes = ((1,), (-1,))
    _mode_names = ("elbow",)
    state_kernel = staticmethod(s2_state_kernel)
    terms_kernel = staticmethod(s2_terms_kernel)
    pose_kernel = staticmethod(s2_pose_kernel)
    accel_kernel = staticmethod(s2_accel_kernel)
    regressor_kernel = staticmethod(s2_regressor_kernel)
    _fill = staticmethod(_s2_fill)
    _MCg = staticmethod(_s2_MCg)

    #: P = d theta / d q: absolute link angles from motor angles, theta = P q
    P = np.array([[1.0, 0.0], [1.0, 1.0]])

    def __init__(self, params: Serial2RParams | None = None, working_mode=(-1,),
                 singularity_margin: float = 0.2, home_q=(1.2100202043556711, -1.8988356252166603),
                 tool_length: float = 0.10):
        self.params = params or Serial2RParams()
        self.params.validate()
        self.working_mode = _check_signs(working_mode, 1, "serial2r working_mode (elbow,)")
        if not (0.0 < float(singularity_margin) < 1.0):
            raise ConfigError(f"serial2r kinematics.singularity_margin: must be in (0, 1), "
                              f"got {singularity_margin!r}")
        self.singularity_margin = float(singularity_margin)
        if isinstance(tool_length, bool) or not isinstance(tool_length, (int, float)) \
                or not math.isfinite(tool_length) or tool_length <= 0:
            raise ConfigError(f"serial2r kinematics.tool_length: must be a finite number > 0, got {tool_length!r}")
        self.tool_length = float(tool_length)
        self._th = self.params.theta_dynamic()
        self._fric = self.params.friction_coeffs()
        self._home = as_vector(home_q, 2, "home_q")
        self._aux = self.kernel_params()

    def kernel_params(self) -> np.ndarray:
        """[elbow, l1, l2, a1, a2, b, g1, g2]."""
        return np.concatenate([[float(self.working_mode[0]), self.params.l1, self.params.l2], self._th])

    def sim_params(self, smooth: float) -> np.ndarray:
        """[l1, l2, a1, a2, b, g1, g2, friction (2x4), smooth]."""
        return np.concatenate([[self.params.l1, self.params.l2], self._th, self._fric.ravel(),
                               [float(smooth)]])

    def _jac(self, q, qd):
        return _s2_jac(q, qd, self.params.l1, self.params.l2)

    @classmethod
    def from_config(cls, cfg: dict) -> "Serial2R":
        kin = dict(cfg.get("kinematics") or {})
        known = {"working_mode", "home_q", "singularity_margin", "joint_limits", "tool_length"}
        unknown = set(kin) - known
        if unknown:
            raise ConfigError(f"serial2r kinematics: unknown keys {sorted(unknown)} (expected {sorted(known)})")
        try:
            return cls(Serial2RParams.from_dict(cfg.get("model")),
                       working_mode=kin.get("working_mode", (-1,)),
                       singularity_margin=_kin_float(kin, "singularity_margin", 0.2, "serial2r"),
                       home_q=kin.get("home_q", (1.2100202043556711, -1.8988356252166603)),
                       tool_length=kin.get("tool_length", 0.10))
        except ModelInputError as exc:
            raise ConfigError(f"serial2r kinematics: {exc}") from None

    def theta(self) -> np.ndarray:
        p = self.params
        return np.concatenate([self._th, [p.fv_pos[0], p.fv_pos[1], p.fc_pos[0], p.fc_pos[1]]])

    def pose_terms_with(self, state, theta):
        """(Ms, Cs, gs) at ``state`` with parameters theta[:5] = [a1, a2, b, g1, g2]."""
        theta = as_vector(theta, 9, "theta")
        M, C, g = _s2_MCg(state.rho, state.rho_dot, theta[:5])
        return project(state.S, state.S_dot, M, C, g)

    # ------------------------------------------------------------- kinematics
    def mode_of(self, q) -> tuple[int]:
        """Elbow mode (sign of sin q2; +1 at exactly sin q2 = 0)."""
        q = as_vector(q, 2, "q")
        return (1 if math.sin(q[1]) >= 0 else -1,)

    def forward_kinematics(self, q, mode=None, guess=None) -> KinematicsResult:
        """Direct kinematics (eqs. 1-2): chi = l1 e(theta1) + l2 e(theta2)."""
        q = as_vector(q, 2, "q")
        chi = self._jac(q, np.zeros(2))[0]
        return KinematicsResult(True, "", q=q, chi=chi, rho=q.copy(), mode=self.mode_of(q))

    def inverse_kinematics(self, chi, mode=None) -> KinematicsResult:
        """Closed-form inverse (eqs. 3-14 corrected) in elbow mode ``mode`` = (elbow,)."""
        chi = as_vector(chi, 2, "chi")
        (e,) = self._mode(mode)
        p = self.params
        code, q1, q2 = _s2_ik(chi[0], chi[1], float(e), p.l1, p.l2)
        if code != OK:
            C = math.hypot(chi[0], chi[1])
            return KinematicsResult(False, f"unreachable: pose ({chi[0]:.6g}, {chi[1]:.6g}) m is at distance "
                                           f"{C:.6g} m from the shoulder; the arm reaches "
                                           f"[{abs(p.l1 - p.l2):.6g}, {p.l1 + p.l2:.6g}] m"
                                           + (" (and the direction is undefined on the shoulder axis)"
                                              if C < NUMERICAL_FLOOR else ""), mode=(e,))
        q = np.array([q1, q2])
        return KinematicsResult(True, "", q=q, chi=chi, rho=q.copy(), mode=(e,))

    # ------------------------------------------------ the paper's absolute angles
    def absolute_angles(self, q) -> np.ndarray:
        """theta = (theta1, theta2) of eqs. 1-2 from the motor angles q."""
        return self.P @ as_vector(q, 2, "q")

    def motor_angles(self, theta) -> np.ndarray:
        """q = (theta1, theta2 - theta1) from absolute link angles."""
        th = as_vector(theta, 2, "theta")
        return np.array([th[0], th[1] - th[0]])

    def jacobian_absolute(self, theta) -> np.ndarray:
        """d chi / d theta of eqs. 15-16."""
        t = as_vector(theta, 2, "theta")
        l1, l2 = self.params.l1, self.params.l2
        return np.array([[-l1 * math.sin(t[0]), -l2 * math.sin(t[1])],
                         [l1 * math.cos(t[0]), l2 * math.cos(t[1])]])

    def M_absolute(self, theta) -> np.ndarray:
        """Eq. 27 corrected: off-diagonal m2 l1 lc2 cos(theta1 - theta2) (the paper drops
        m2 and doubles it)."""
        t = as_vector(theta, 2, "theta")
        a1, a2, b = self._th[0], self._th[1], self._th[2]
        c = math.cos(t[0] - t[1])
        return np.array([[a1, b * c], [b * c, a2]])

    def C_absolute(self, theta, theta_dot) -> np.ndarray:
        """Eq. 28 corrected (coefficient m2 l1 lc2, not 2 l1 lc2)."""
        t = as_vector(theta, 2, "theta")
        td = as_vector(theta_dot, 2, "theta_dot")
        h = self._th[2] * math.sin(t[0] - t[1])
        return np.array([[0.0, h * td[1]], [-h * td[0], 0.0]])

    def g_absolute(self, theta) -> np.ndarray:
        """Eq. 29: ((m1 lc1 + m2 l1) g cos theta1, m2 lc2 g cos theta2)."""
        t = as_vector(theta, 2, "theta")
        return np.array([self._th[3] * math.cos(t[0]), self._th[4] * math.cos(t[1])])

    def generalized_forces_absolute(self, theta, theta_dot, theta_ddot) -> np.ndarray:
        """The paper's "tau" of eqs. 24-25 (corrected): Q = M_abs theta_dd + C_abs theta_d +
        g_abs.  These are generalized forces of the absolute angles, not motor torques;
        :meth:`motor_torques` converts (friction not included)."""
        td = as_vector(theta_dot, 2, "theta_dot")
        return (self.M_absolute(theta) @ as_vector(theta_ddot, 2, "theta_ddot")
                + self.C_absolute(theta, td) @ td + self.g_absolute(theta))

    @staticmethod
    def generalized_forces(tau) -> np.ndarray:
        """Q = (tau1 - tau2, tau2): the elbow motor acts on link 2 and reacts on link 1
        (virtual work tau1 dq1 + tau2 d(theta2 - theta1) = Q1 dtheta1 + Q2 dtheta2)."""
        t = as_vector(tau, 2, "tau")
        return np.array([t[0] - t[1], t[1]])

    @staticmethod
    def motor_torques(Q) -> np.ndarray:
        """tau = (Q1 + Q2, Q2), the inverse of :meth:`generalized_forces`."""
        Q = as_vector(Q, 2, "Q")
        return np.array([Q[0] + Q[1], Q[1]])

    # -------------------------------------------- closed phase: slider-crank 17-19
    def slider_crank_position(self, theta1, height: float = 0.0, branch: int = 1) -> float:
        """Eq. 17 generalised to a slide line y = height: the x of the wrist when the wrist
        slides on that line, C = l1 cos theta1 + branch sqrt(l2^2 - (height - l1 sin theta1)^2).

        height = 0 is the paper's eq. 17 (the line through the shoulder); branch = +1 is
        its printed sign (the wrist ahead of the elbow).  Raises ModelInputError when link 2
        cannot reach the line."""
        th1 = float(as_vector(theta1, 1, "theta1")[0])
        if branch not in (-1, 1):
            raise ModelInputError(f"branch: must be +1 or -1, got {branch!r}")
        l1, l2 = self.params.l1, self.params.l2
        dy = float(height) - l1 * math.sin(th1)
        if abs(dy) > l2:
            raise ModelInputError(f"slider_crank_position: link 2 cannot reach the line y = {height:.6g} m "
                                  f"from theta1 = {th1:.6g} rad (|dy| = {abs(dy):.6g} m > l2)")
        return l1 * math.cos(th1) + branch * math.sqrt(l2 * l2 - dy * dy)

    def slider_crank_inverse(self, C: float, mode=None) -> KinematicsResult:
        """Eqs. 18-19: joint angles with the wrist at (C, 0) on the slide line.

        theta1 = elbow_sign * acos((C^2 + l1^2 - l2^2) / (2 C l1)) and theta2 = -elbow_sign *
        acos((C^2 + l2^2 - l1^2) / (2 C l2)) (the paper prints the magnitudes of the two
        triangle angles; with elbow = -1, the elbow above the line, theta1 > 0 and link 2
        points down, theta2 < 0).  Returned as motor angles q."""
        C = float(as_vector(C, 1, "C")[0])
        (e,) = self._mode(mode)
        l1, l2 = self.params.l1, self.params.l2
        if not (abs(l1 - l2) <= abs(C) <= l1 + l2) or C <= 0:
            return KinematicsResult(False, f"unreachable: slider position C = {C:.6g} m outside "
                                           f"({abs(l1 - l2):.6g}, {l1 + l2:.6g}] m", mode=(e,))
        up = -e
        th1 = up * math.acos(min(1.0, (C * C + l1 * l1 - l2 * l2) / (2 * C * l1)))
        th2 = -up * math.acos(min(1.0, (C * C + l2 * l2 - l1 * l1) / (2 * C * l2)))
        q = self.motor_angles([th1, th2])
        return KinematicsResult(True, "", q=q, chi=np.array([C, 0.0]), rho=q.copy(), mode=(e,))

    # ------------------------------------------------------------------ energy
    def potential_energy(self, q) -> float:
        """U = g [(m1 lc1 + m2 l1) sin theta1 + m2 lc2 sin theta2] (eq. 23, zero at y = 0)."""
        th = self.absolute_angles(q)
        return float(self._th[3] * math.sin(th[0]) + self._th[4] * math.sin(th[1]))

    def kinetic_energy_links(self, q, qd) -> float:
        """Kinetic energy summed link by link from the CoM velocities (eq. 22).

        Independent of M(q): the oracle the tests compare 1/2 q_d^T M q_d to."""
        p = self.params
        th = self.absolute_angles(q)
        thd = self.P @ as_vector(qd, 2, "q_dot")
        e = lambda a: np.array([-math.sin(a), math.cos(a)])   # noqa: E731
        v1 = p.lc1 * thd[0] * e(th[0])
        v2 = p.l1 * thd[0] * e(th[0]) + p.lc2 * thd[1] * e(th[1])
        return float(0.5 * p.m1 * v1 @ v1 + 0.5 * p.I1 * thd[0] ** 2
                     + 0.5 * p.m2 * v2 @ v2 + 0.5 * p.I2 * thd[1] ** 2)

    def closed_chain(self, contact, tool_length: float | None = None) -> "ClosedChain":
        """The closed phase with the tool tip held at ``contact`` (see :class:`ClosedChain`)."""
        return ClosedChain(self, contact, self.tool_length if tool_length is None else tool_length)
