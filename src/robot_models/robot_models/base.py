"""The robot-model interface every robot in this package implements.

Notation follows chapters 2 and 3 of I. Medina López, "Modelado y Control de Robots
Paralelos en Espacio de Postura", M.Sc. thesis, Tecnológico Nacional de México /
Instituto Tecnológico de La Laguna, Torreón, 2018 (advisors R. E. Campa Cocom,
A. I. Soto Marrufo), the thesis (Medina López 2018) below:

* ``q``   (n,)   active joints (rad for revolute, m for prismatic)
* ``rho`` (m,)   non-minimal generalized coordinates, ``rho = [q; phi]``
* ``chi`` (n,)   pose (operational) coordinates of the end effector / platform
* ``S``   (m, n) ``rho_dot = S(rho) chi_dot``  (appendix C, eq. C.17)
* ``R``   (m, n) ``rho_dot = R(rho) q_dot``    (eq. C.9)
* ``J_A`` (n, n) analytic Jacobian, ``chi_dot = J_A q_dot``

Minimal pose-space model (eq. 2.31 with friction 4.66)::

    Ms(rho) chi_ddot + Cs(rho, rho_dot) chi_dot + gs(rho) + fs = J_A^{-T} tau_q

with ``Ms = S^T M S``, ``Cs = S^T (M S_dot + C S)``, ``gs = S^T g``.

Numerical failures (unreachable pose, singular configuration) are reported as
values (``success``/``ok`` and a ``reason``), never as NaN and never as an exception
raised from deep inside numpy.  Malformed *input* (wrong shape, NaN) raises
:class:`ModelInputError`, whose message names the argument.
"""
from __future__ import annotations

from abc import ABC, abstractmethod
from dataclasses import dataclass

import numpy as np


#: kernel status for a non-finite input (the Python layer then names the argument)
BAD_INPUT = 99


class ModelInputError(ValueError):
    """An argument has the wrong shape, is not finite, or is out of its domain."""


class ConfigError(ValueError):
    """A configuration value is missing or invalid; the message names the key."""


def as_vector(value, n: int, name: str) -> np.ndarray:
    """Return ``value`` as a finite float64 vector of length ``n`` or raise.

    Raises :class:`ModelInputError` naming ``name`` on a wrong shape or a
    non-finite entry.
    """
    try:
        arr = np.asarray(value, dtype=np.float64)
    except (TypeError, ValueError) as exc:
        raise ModelInputError(f"{name}: not a numeric vector ({exc})") from None
    if arr.ndim == 0 and n == 1:
        arr = arr.reshape(1)
    if arr.shape != (n,):
        raise ModelInputError(f"{name}: expected shape ({n},), got {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ModelInputError(f"{name}: contains NaN or Inf: {arr.tolist()}")
    return arr


def as_matrix(value, shape: tuple[int, int], name: str) -> np.ndarray:
    arr = np.asarray(value, dtype=np.float64)
    if arr.shape != shape:
        raise ModelInputError(f"{name}: expected shape {shape}, got {arr.shape}")
    if not np.all(np.isfinite(arr)):
        raise ModelInputError(f"{name}: contains NaN or Inf")
    return arr


@dataclass(frozen=True)
class KinematicsResult:
    """Result of a direct or inverse kinematics computation.

    ``q`` and ``chi`` are the joint and pose vectors, ``rho`` the full configuration
    (active and passive joints).  When ``success`` is False the arrays are None and
    ``reason`` says why (e.g. ``"unreachable: ..."``).  ``mode`` is the working mode
    (inverse kinematics) or assembly mode (direct kinematics) of the solution.
    ``iterations`` and ``residual`` are filled by numerical solvers.
    """

    success: bool
    reason: str = ""
    q: np.ndarray | None = None
    chi: np.ndarray | None = None
    rho: np.ndarray | None = None
    mode: tuple = ()
    iterations: int = 0
    residual: float = 0.0

    def __bool__(self) -> bool:  # so `if result:` reads naturally
        return self.success


def _view(i, shape):
    def get(self):
        o = self._off
        v = self.buf[o[i]:o[i + 1]]
        return v.reshape(shape(self)) if shape else v
    return property(get)


class PoseState:
    """Everything a pose-space controller needs about one sample.

    Shapes: ``q, qd, chi, chi_dot, gs: (n,)``; ``rho, rho_dot: (m,)``;
    ``J_A, J_A_inv, Ms, Cs: (n, n)``; ``S, S_dot: (m, n)``.  The arrays are views of
    one flat buffer ``buf`` laid out as :mod:`robot_models.layout` says (the buffer is
    what the compiled control laws read; the views are made on access).  ``margins``
    maps the names of the singularity measures to their values (1 far from singular,
    0 singular); ``ok`` is False when the configuration is singular or unreachable,
    and then ``reason`` says why and the matrices must not be used.
    """

    __slots__ = ("ok", "code", "reason", "buf", "n", "m", "_off", "_margin_names")

    def __init__(self, code: int, reason: str, buf: np.ndarray, off, n: int, m: int,
                 margin_names: tuple[str, ...]):
        self.code = int(code)
        self.ok = self.code == 0
        self.reason = reason
        self.buf = buf
        self.n = n
        self.m = m
        self._off = off if type(off) is tuple else tuple(int(v) for v in off)
        self._margin_names = margin_names

    q = _view(0, None)
    qd = _view(1, None)
    rho = _view(2, None)
    rho_dot = _view(3, None)
    chi = _view(4, None)
    chi_dot = _view(5, None)
    J_A = _view(6, lambda s: (s.n, s.n))
    J_A_inv = _view(7, lambda s: (s.n, s.n))
    S = _view(8, lambda s: (s.m, s.n))
    S_dot = _view(9, lambda s: (s.m, s.n))
    Ms = _view(10, lambda s: (s.n, s.n))
    Cs = _view(11, lambda s: (s.n, s.n))
    gs = _view(12, None)
    margin_values = _view(13, None)

    @property
    def margins(self) -> dict:
        return dict(zip(self._margin_names, self.margin_values.tolist()))

    @property
    def min_margin(self) -> float:
        v = self.margin_values
        return float(v.min()) if v.size else 1.0

    def __repr__(self) -> str:
        return (f"PoseState(ok={self.ok}, reason={self.reason!r}, q={self.q.tolist()}, "
                f"chi={self.chi.tolist()}, margins={self.margins})")


class RobotModel(ABC):
    """Abstract robot model: kinematics, velocity kinematics and dynamics.

    Subclasses set the class attributes and implement the abstract methods.  All
    quantities are SI (m, rad, kg, N, N*m).
    """

    name: str = ""
    #: number of actuated joints = pose dimension (minimal coordinates)
    n: int = 0
    #: number of non-minimal coordinates rho
    m: int = 0
    joint_names: tuple[str, ...] = ()
    passive_names: tuple[str, ...] = ()
    pose_names: tuple[str, ...] = ()
    #: 'rad' or 'm' per joint, and per pose coordinate
    joint_units: tuple[str, ...] = ()
    pose_units: tuple[str, ...] = ()
    #: 'N*m' or 'N' per joint
    effort_units: tuple[str, ...] = ()
    #: indices of pose coordinates that are angles (wrapped in pose errors)
    angular_pose_indices: tuple[int, ...] = ()
    #: (lower, upper) joint limits, arrays (n,), or None; set from the description
    joint_limits: tuple | None = None
    #: smallest singularity measure that counts as "away from singularities"
    #: (trajectories are checked against it; diagnostics warn below it)
    singularity_margin: float = 0.1
    #: below this measure controllers refuse to compute an effort (zero output)
    singularity_stop: float = 0.02

    #: names of the singularity measures written into the state buffer
    margin_names: tuple[str, ...] = ()
    #: status code -> explanation, for the codes the kernels return
    reasons: dict = {}
    #: compiled kernels (see robot_models.layout); set by each robot class
    state_kernel = None
    pose_kernel = None
    terms_kernel = None
    accel_kernel = None
    regressor_kernel = None

    @property
    def layout(self) -> np.ndarray:
        """Offsets of the state buffer (int64 array, for the compiled kernels)."""
        off = self.__dict__.get("_layout")
        if off is None:
            from .layout import make_offsets
            off = make_offsets(self.n, self.m, len(self.margin_names))
            self.__dict__["_layout"] = off
            self.__dict__["_layout_t"] = tuple(int(v) for v in off)
        return off

    @property
    def layout_tuple(self) -> tuple:
        self.layout
        return self.__dict__["_layout_t"]

    @abstractmethod
    def kernel_params(self) -> np.ndarray:
        """The ``aux`` vector passed to state_kernel / pose_kernel / regressor_kernel."""

    @abstractmethod
    def sim_params(self, smooth: float) -> np.ndarray:
        """The ``sim_aux`` vector of accel_kernel (plant), Coulomb smoothing ``smooth``."""

    def reason_for(self, code: int, buf: np.ndarray | None = None) -> str:
        if code == 0:
            return ""
        text = self.reasons.get(int(code), f"model failure (status {code})")
        if code == BAD_INPUT:
            return text
        if buf is not None and self.margin_names and "singular" in text:
            off = self.layout
            marg = buf[off[13]:off[14]]
            i = int(np.argmin(marg))
            text = f"{text}: {self.margin_names[i]} = {marg[i]:.3g}"
        return text

    def _input(self, x, n, name):
        if type(x) is np.ndarray and x.dtype == np.float64 and x.shape == (n,):
            return x                      # the kernels check finiteness (BAD_INPUT)
        return as_vector(x, n, name)

    def _state(self, kernel, a, b, names) -> "PoseState":
        lt = self.layout_tuple
        buf = np.empty(lt[-1])
        code = kernel(a, b, self._aux, buf)
        if code == BAD_INPUT:
            as_vector(a, self.n, names[0])
            as_vector(b, self.n, names[1])
        return PoseState(code, self.reason_for(code, buf) if code else "", buf, lt, self.n, self.m,
                         self.margin_names)

    def state_from_joints(self, q, qd, guess=None) -> "PoseState":
        """PoseState from measured joints (direct kinematics + model terms)."""
        return self._state(self.state_kernel, self._input(q, self.n, "q"),
                           self._input(qd, self.n, "q_dot"), ("q", "q_dot"))

    def state_from_pose(self, chi, chi_dot, mode=None) -> "PoseState":
        """PoseState at a pose (inverse kinematics + model terms), e.g. the desired one.

        ``mode`` other than None is handled by subclasses that support it."""
        if mode is not None:
            raise NotImplementedError(f"{self.name}: state_from_pose(mode=...) not supported")
        return self._state(self.pose_kernel, self._input(chi, self.n, "chi"),
                           self._input(chi_dot, self.n, "chi_dot"), ("chi", "chi_dot"))

    def state_at(self, rho, vel, vel_is_joint: bool = True, chi=None) -> "PoseState":
        """PoseState at a known configuration ``rho`` (m,) without solving kinematics.

        ``vel`` is q_dot (``vel_is_joint``) or chi_dot; ``chi`` defaults to
        :meth:`pose_of` (rho).  This is what the controller node uses: the FK node
        publishes rho, chi and chi_dot."""
        rho = as_vector(rho, self.m, "rho")
        vel = as_vector(vel, self.n, "q_dot" if vel_is_joint else "chi_dot")
        chi = self.pose_of(rho) if chi is None else as_vector(chi, self.n, "chi")
        lt = self.layout_tuple
        buf = np.empty(lt[-1])
        code = self.terms_kernel(rho, chi, vel, bool(vel_is_joint), self._aux, buf)
        return PoseState(code, self.reason_for(code, buf) if code else "", buf, lt, self.n, self.m,
                         self.margin_names)

    def pose_of(self, rho) -> np.ndarray:
        """Pose chi of configuration rho (no solve needed once rho is known)."""
        raise NotImplementedError(f"{self.name}: pose_of")

    def regressor(self, state: "PoseState", chi_dot_r, chi_ddot_r, coulomb_eps: float = 0.0) -> np.ndarray:
        """Y (n, p) with Ms chi_dd_r + Cs chi_dot_r + fs = Y theta (thesis 4.6.5)."""
        if self.regressor_kernel is None:
            raise NotImplementedError(f"{self.name}: no linear parametrization")
        return self.regressor_kernel(state.buf, self.layout, as_vector(chi_dot_r, self.n, "chi_dot_r"),
                                     as_vector(chi_ddot_r, self.n, "chi_ddot_r"), self._aux,
                                     float(coulomb_eps))

    def joint_acceleration(self, q, qd, tau, smooth: float = 0.0) -> np.ndarray:
        """Forward dynamics of the minimal joint-space model with friction (n,)."""
        q = as_vector(q, self.n, "q")
        qd = as_vector(qd, self.n, "q_dot")
        tau = as_vector(tau, self.n, "tau")
        code, qdd = self.accel_kernel(q, qd, tau, self.sim_params(smooth))
        if code != 0:
            raise ModelInputError(f"joint_acceleration at q={q.tolist()}: {self.reason_for(code)}")
        return qdd

    # ----------------------------------------------------------------- kinematics
    @abstractmethod
    def forward_kinematics(self, q, mode=None, guess=None) -> KinematicsResult:
        """Pose chi and configuration rho from active joints q (direct kinematics)."""

    @abstractmethod
    def inverse_kinematics(self, chi, mode=None) -> KinematicsResult:
        """Active joints q and configuration rho from pose chi."""


    # ------------------------------------------------------------------- dynamics
    @abstractmethod
    def friction(self, qd, smooth: float = 0.0) -> np.ndarray:
        """Joint friction f(q_dot) (n,), eq. 4.49; ``smooth`` > 0 replaces sign by tanh(v/smooth)."""


    # -------------------------------------------------- linear parametrization
    def theta(self) -> np.ndarray:
        """Nominal dynamic parameter vector of the linear parametrization."""
        raise NotImplementedError(f"{self.name}: no linear parametrization")

    theta_names: tuple[str, ...] = ()


    def pose_terms_with(self, state: PoseState, theta) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
        """(Ms, Cs, gs) evaluated with parameter vector ``theta`` at ``state``."""
        raise NotImplementedError(f"{self.name}: no linear parametrization")

    # ----------------------------------------------------------------- helpers
    def pose_error(self, chi_d, chi) -> np.ndarray:
        """chi_d - chi with angular components wrapped to (-pi, pi]."""
        e = np.asarray(chi_d, dtype=float) - np.asarray(chi, dtype=float)
        for i in self.angular_pose_indices:
            e[i] = (e[i] + np.pi) % (2.0 * np.pi) - np.pi
        return e

    def home(self) -> np.ndarray:
        """Home joint vector."""
        raise NotImplementedError

    def kinetic_energy(self, q, qd) -> float:
        st = self.state_from_joints(q, qd)
        return float(0.5 * st.chi_dot @ st.Ms @ st.chi_dot)

    def potential_energy(self, q) -> float:
        return 0.0
