"""The Teachbot's robot model: :class:`Teachbot`."""
from __future__ import annotations

import math

import numpy as np

from ...base import ConfigError, KinematicsResult, ModelInputError, as_vector
from ..common import NUMERICAL_FLOOR, OK, _SerialBase, _check_signs, _kin_float
from .dynamics import _tb_MCg, tb_accel_kernel
from .kernels import _tb_fill, tb_pose_kernel, tb_state_kernel, tb_terms_kernel
from .kinematics import REASONS, _tb_ik, _tb_jac
from .parameters import TeachbotParams


class Teachbot(_SerialBase):
    """Teachbot-01 of Ramírez Arias & Rubiano Fonseca (2012) (3-DOF anthropomorphic arm), chi = (x, y, z) in m.

    ``working_mode = (shoulder, elbow)`` selects the inverse-kinematics branch;
    ``singularity_margin`` is the smallest |sin theta3| and reach r / (a2 + a3) that
    counts as away from singularities.  Dynamics use the estimated masses of
    :class:`TeachbotParams`; there is no linear parametrization (no adaptive law).
    """

    name = "teachbot"
    n = 3
    m = 3
    joint_names = ("theta1", "theta2", "theta3")
    passive_names = ()
    pose_names = ("x", "y", "z")
    joint_units = ("rad", "rad", "rad")
    pose_units = ("m", "m", "m")
    effort_units = ("N*m", "N*m", "N*m")
    margin_names = ("sin_theta3", "reach")
    reasons = REASONS
    all_modes = ((1, 1), (1, -1), (-1, 1), (-1, -1))
    _mode_names = ("shoulder", "elbow")
    state_kernel = staticmethod(tb_state_kernel)
    terms_kernel = staticmethod(tb_terms_kernel)
    pose_kernel = staticmethod(tb_pose_kernel)
    accel_kernel = staticmethod(tb_accel_kernel)
    regressor_kernel = None
    _fill = staticmethod(_tb_fill)

    def __init__(self, params: TeachbotParams | None = None, working_mode=(1, -1),
                 singularity_margin: float = 0.15, home_q=(0.0, math.pi / 4, -math.pi / 2)):
        self.params = params or TeachbotParams()
        self.params.validate()
        self.working_mode = _check_signs(working_mode, 2, "teachbot working_mode (shoulder, elbow)")
        if not (0.0 < float(singularity_margin) < 1.0):
            raise ConfigError(f"teachbot kinematics.singularity_margin: must be in (0, 1), "
                              f"got {singularity_margin!r}")
        self.singularity_margin = float(singularity_margin)
        p = self.params
        self._th = p.dynamic()
        self._fric = p.friction_coeffs()
        self._home = as_vector(home_q, 3, "home_q")
        self._aux = self.kernel_params()

    def _MCg(self, q, qd, th):
        return _tb_MCg(q, qd, self.params.a2, th)

    def kernel_params(self) -> np.ndarray:
        """[shoulder, elbow, d1, a2, a3, I1, m2, lc2, Ixx2, Iyy2, Izz2, m3, lc3, Ixx3, Iyy3, Izz3, g]."""
        p = self.params
        return np.concatenate([np.array(self.working_mode, dtype=float), [p.d1, p.a2, p.a3], p.dynamic()])

    def sim_params(self, smooth: float) -> np.ndarray:
        """[a2, I1, ..., g, friction (3x4), smooth]."""
        return np.concatenate([[self.params.a2], self._th, self._fric.ravel(), [float(smooth)]])

    def _jac(self, q, qd):
        p = self.params
        return _tb_jac(q, qd, p.d1, p.a2, p.a3)

    @classmethod
    def from_config(cls, cfg: dict) -> "Teachbot":
        kin = dict(cfg.get("kinematics") or {})
        known = {"working_mode", "home_q", "singularity_margin", "joint_limits"}
        unknown = set(kin) - known
        if unknown:
            raise ConfigError(f"teachbot kinematics: unknown keys {sorted(unknown)} (expected {sorted(known)})")
        try:
            return cls(TeachbotParams.from_dict(cfg.get("model")),
                       working_mode=kin.get("working_mode", (1, -1)),
                       singularity_margin=_kin_float(kin, "singularity_margin", 0.15, "teachbot"),
                       home_q=kin.get("home_q", (0.0, math.pi / 4, -math.pi / 2)))
        except ModelInputError as exc:
            raise ConfigError(f"teachbot kinematics: {exc}") from None

    def mode_of(self, q) -> tuple[int, int]:
        """(shoulder, elbow) of configuration q."""
        q = as_vector(q, 3, "q")
        p = self.params
        r = p.a2 * math.cos(q[1]) + p.a3 * math.cos(q[1] + q[2])
        return (1 if r >= 0 else -1, 1 if math.sin(q[2]) >= 0 else -1)

    def dh_table(self) -> list[tuple[float, float, float, float]]:
        """Table 1 as (theta offset, d, a, alpha) per joint, SI units."""
        p = self.params
        return [(0.0, p.d1, 0.0, math.pi / 2), (0.0, 0.0, p.a2, 0.0), (0.0, 0.0, p.a3, 0.0)]

    def dh_transforms(self, q) -> list[np.ndarray]:
        """The homogeneous matrices ^{i-1}A_i of eq. 3 (4x4 each), eqs. 4-6."""
        q = as_vector(q, 3, "q")
        out = []
        for qi, (_, d, a, al) in zip(q, self.dh_table()):
            ct, st, ca, sa = math.cos(qi), math.sin(qi), math.cos(al), math.sin(al)
            out.append(np.array([[ct, -ca * st, sa * st, a * ct], [st, ca * ct, -sa * ct, a * st],
                                 [0.0, sa, ca, d], [0.0, 0.0, 0.0, 1.0]]))
        return out

    def forward_kinematics(self, q, mode=None, guess=None) -> KinematicsResult:
        """Direct kinematics, eqs. 9-11 (the position of T = 0A1 1A2 2A3, eq. 13)."""
        q = as_vector(q, 3, "q")
        chi = self._jac(q, np.zeros(3))[0]
        return KinematicsResult(True, "", q=q, chi=chi, rho=q.copy(), mode=self.mode_of(q))

    def inverse_kinematics(self, chi, mode=None, theta1_on_axis: float = 0.0) -> KinematicsResult:
        """Closed-form inverse in working mode ``mode`` = (shoulder, elbow).

        On the base axis (Px = Py = 0) theta1 is arbitrary; ``theta1_on_axis`` is used and
        ``reason`` says so (success stays True, the pose is reachable)."""
        chi = as_vector(chi, 3, "chi")
        s, e = self._mode(mode)
        p = self.params
        code, t1, t2, t3 = _tb_ik(chi[0], chi[1], chi[2], float(s), float(e), p.d1, p.a2, p.a3,
                                  float(theta1_on_axis))
        if code != OK:
            rho = math.sqrt(chi[0] ** 2 + chi[1] ** 2 + (chi[2] - p.d1) ** 2)
            return KinematicsResult(False, f"unreachable: point ({chi[0]:.6g}, {chi[1]:.6g}, {chi[2]:.6g}) m "
                                           f"is {rho:.6g} m from the shoulder (0, 0, {p.d1:.6g}); the arm "
                                           f"reaches [{abs(p.a2 - p.a3):.6g}, {p.a2 + p.a3:.6g}] m",
                                    mode=(s, e))
        note = ""
        if math.hypot(chi[0], chi[1]) < NUMERICAL_FLOOR * (p.a2 + p.a3):
            note = f"on the base axis: theta1 is arbitrary, {theta1_on_axis:.6g} rad used"
        q = np.array([t1, t2, t3])
        return KinematicsResult(True, note, q=q, chi=chi, rho=q.copy(), mode=(s, e))

    def potential_energy(self, q) -> float:
        """U = g [(m2 lc2 + m3 a2) sin theta2 + m3 lc3 sin(theta2 + theta3)] (+ const)."""
        q = as_vector(q, 3, "q")
        p = self.params
        return float(p.gravity * ((p.m2 * p.lc2 + p.m3 * p.a2) * math.sin(q[1])
                                  + p.m3 * p.lc3 * math.sin(q[1] + q[2])))

    def kinetic_energy_links(self, q, qd) -> float:
        """Kinetic energy from each link's CoM velocity and angular velocity in space
        (built from the DH frames, independent of M(q))."""
        q = as_vector(q, 3, "q")
        qd = as_vector(qd, 3, "q_dot")
        p = self.params
        A = self.dh_transforms(q)
        T1 = A[0]
        T2 = T1 @ A[1]
        T3 = T2 @ A[2]
        z0 = np.array([0.0, 0.0, 1.0])
        z1 = T1[:3, 2]
        z2 = T2[:3, 2]
        o1, o2 = T1[:3, 3], T2[:3, 3]
        w1 = qd[0] * z0
        w2 = w1 + qd[1] * z1
        w3 = w2 + qd[2] * z2
        pc2 = o1 + p.lc2 * T2[:3, 0]
        pc3 = o2 + p.lc3 * T3[:3, 0]
        v2 = np.cross(w1, o1) + np.cross(w2, pc2 - o1)        # o1 is on the base axis: v(o1) = 0
        v3 = np.cross(w2, o2 - o1) + np.cross(w3, pc3 - o2)
        I2 = T2[:3, :3] @ np.diag([p.Ixx2, p.Iyy2, p.Izz2]) @ T2[:3, :3].T
        I3 = T3[:3, :3] @ np.diag([p.Ixx3, p.Iyy3, p.Izz3]) @ T3[:3, :3].T
        return float(0.5 * p.I1 * qd[0] ** 2 + 0.5 * p.m2 * v2 @ v2 + 0.5 * w2 @ I2 @ w2
                     + 0.5 * p.m3 * v3 @ v3 + 0.5 * w3 @ I3 @ w3)
