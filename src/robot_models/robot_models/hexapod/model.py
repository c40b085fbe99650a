"""The Hexapod robot model: :class:`Hexapod` (thesis chapter 5) on the kernels of this package."""
from __future__ import annotations

import math

import numpy as np

from ..base import ConfigError, KinematicsResult, ModelInputError, PoseState, RobotModel, as_vector
from ..friction import friction_kernel
from ..layout import CS, GS, MS
from ..projection import joint_from_pose
from .dynamics import LIN_PARAMS, N_THETA, _dynamics, accel_kernel, regressor_kernel
from .kernels import MARGIN_NAMES, pose_kernel, state_kernel, terms_kernel
from .kinematics import (_XR, _YR, _REASONS, NUMERICAL_FLOOR, OK, RAIL_LIMIT, UNREACHABLE, _constraint_jacobian, _dk_solve,
                         _euler_zyx, _ik, _leg_buffers, _leg_rates, _legs, _platform, _platform_points, _rot_zyx)
from .parameters import (I_DC, I_GRAV, I_GUESS, I_H, I_ILA, I_ILT, I_IPA, I_IPT, I_IU, I_L, I_LB, I_LCL, I_LP,
                         I_MAXIT, I_MC, I_ML, I_MP, I_PH, I_QH, I_QHI, I_QLO, I_TOL, NP, HexapodParams)


class Hexapod(RobotModel):
    """The Quanser 6-3-PUS Hexapod of thesis chapter 5 with the robot-model interface.

    ``home_q`` (m) is the home configuration (5.84); ``joint_limits`` (lower, upper),
    arrays (6,) in m, the rail travel (inverse kinematics refuses poses outside it);
    ``singularity_margin`` the smallest margin that counts as "away from
    singularities" for trajectories and diagnostics.  ``dk_tolerance`` (m of side-length
    error) and ``dk_max_iterations`` tune the Newton-Raphson direct kinematics.
    ``state_from_joints`` is warm-started from the previous solution (kept in the
    model's kernel parameters); :meth:`reset_warm_start` forgets it.
    """

    name = "hexapod"
    n = 6
    m = 9
    joint_names = ("q0", "q1", "q2", "q3", "q4", "q5")
    passive_names = ("phi1", "phi2", "phi3")
    pose_names = ("x", "y", "z", "lambda", "mu", "nu")
    joint_units = ("m",) * 6
    pose_units = ("m", "m", "m", "rad", "rad", "rad")
    effort_units = ("N",) * 6
    angular_pose_indices = (3, 4, 5)
    margin_names = MARGIN_NAMES
    reasons = _REASONS
    state_kernel = staticmethod(state_kernel)
    terms_kernel = staticmethod(terms_kernel)
    pose_kernel = staticmethod(pose_kernel)
    accel_kernel = staticmethod(accel_kernel)
    regressor_kernel = staticmethod(regressor_kernel)
    theta_names = ("platform_mass", "platform_I_transverse", "platform_I_axial", "leg_mass",
                   "leg_I_transverse", "leg_I_axial", "rail_mass", "ucross_I_axis",
                   *(f"fv{j}" for j in range(6)), *(f"fc{j}" for j in range(6)))

    def __init__(self, params: HexapodParams | None = None, home_q=(0.1765,) * 6,
                 singularity_margin: float = 0.05, joint_limits=None,
                 dk_tolerance: float = 1e-13, dk_max_iterations: int = 30):
        self.params = params or HexapodParams()
        self.params.validate()
        if not (0.0 < float(singularity_margin) < 1.0):
            raise ConfigError(f"hexapod singularity_margin: must be in (0, 1), got {singularity_margin!r}")
        self.singularity_margin = float(singularity_margin)
        if not (math.isfinite(dk_tolerance) and 0.0 < dk_tolerance < 1e-6):
            raise ConfigError(f"hexapod dk_tolerance: must be in (0, 1e-6) m, got {dk_tolerance!r}")
        if int(dk_max_iterations) < 1:
            raise ConfigError("hexapod dk_max_iterations: must be >= 1")
        self.dk_tolerance = float(dk_tolerance)
        self.dk_max_iterations = int(dk_max_iterations)
        self._fric = self.params.friction_coeffs()
        self._home = as_vector(home_q, 6, "home_q")
        self._joint_limits = None
        self._static = self._pack_static(np.full(6, -np.inf), np.full(6, np.inf), np.full(3, math.pi / 2))
        # home phi: solve the home configuration from phi = 90 deg
        phi = np.empty(3)
        code, _, _ = _dk_solve(self._home, self._static, np.full(3, math.pi / 2), phi)
        if code != OK:
            raise ConfigError(f"hexapod kinematics.home_q: {self._home.tolist()} is not an assembly: "
                              f"{_REASONS[code]}")
        self._home_phi = phi.copy()
        self.joint_limits = joint_limits
        self._aux = self.kernel_params()

    # ------------------------------------------------------------ parameters
    def _pack_static(self, lo, hi, home_phi) -> np.ndarray:
        p = self.params
        s = np.zeros(NP)
        s[I_LB], s[I_L], s[I_LP], s[I_H] = p.L_B, p.L, p.L_P, p.H_PQ
        s[I_MP], s[I_DC], s[I_IPT], s[I_IPA] = (p.platform_mass, p.platform_com_below_F,
                                                p.platform_I_transverse, p.platform_I_axial)
        s[I_ML], s[I_LCL], s[I_ILT], s[I_ILA] = p.leg_mass, p.leg_com_from_U, p.leg_I_transverse, p.leg_I_axial
        s[I_MC], s[I_IU], s[I_GRAV] = p.rail_mass, p.ucross_I_axis, p.gravity
        s[I_TOL], s[I_MAXIT] = self.dk_tolerance, self.dk_max_iterations
        s[I_QLO:I_QLO + 6] = lo
        s[I_QHI:I_QHI + 6] = hi
        s[I_QH:I_QH + 6] = self._home
        s[I_PH:I_PH + 3] = home_phi
        return s

    @property
    def joint_limits(self):
        return self._joint_limits

    @joint_limits.setter
    def joint_limits(self, limits):
        if limits is None:
            lo, hi = np.full(6, -np.inf), np.full(6, np.inf)
            self._joint_limits = None
        else:
            lo = as_vector(limits[0], 6, "joint_limits.lower")
            hi = as_vector(limits[1], 6, "joint_limits.upper")
            if np.any(lo >= hi):
                raise ConfigError("hexapod joint_limits: lower must be < upper on every rail")
            if np.any(self._home < lo) or np.any(self._home > hi):
                raise ConfigError(f"hexapod joint_limits: home {self._home.tolist()} is outside the limits")
            self._joint_limits = (lo.copy(), hi.copy())
        self._static = self._pack_static(lo, hi, getattr(self, "_home_phi", np.full(3, math.pi / 2)))
        self._aux = self.kernel_params()

    def kernel_params(self) -> np.ndarray:
        """aux = [geometry, inertia, DK settings, rail limits, home q, home phi, phi guess]."""
        return np.concatenate([self._static, self._home_phi])

    def sim_params(self, smooth: float) -> np.ndarray:
        """sim_aux = [aux, friction (6x4), smooth]."""
        return np.concatenate([self.kernel_params(), self._fric.ravel(), [float(smooth)]])

    def theta(self) -> np.ndarray:
        """Nominal parameters of :func:`regressor_kernel`, in ``theta_names`` order."""
        p = self.params
        return np.concatenate([[p.platform_mass, p.platform_I_transverse, p.platform_I_axial, p.leg_mass,
                                p.leg_I_transverse, p.leg_I_axial, p.rail_mass, p.ucross_I_axis],
                               np.asarray(p.fv_pos, dtype=float), np.asarray(p.fc_pos, dtype=float)])

    def pose_terms_with(self, state, theta):
        """(Ms, Cs, gs) with the eight inertial parameters of ``theta`` (friction ignored)."""
        theta = as_vector(theta, N_THETA, "theta")
        aux = self._aux.copy()
        aux[LIN_PARAMS] = theta[:LIN_PARAMS.shape[0]]
        buf = np.zeros_like(state.buf)
        code = terms_kernel(state.rho, state.chi, state.chi_dot, False, aux, buf)
        if code != OK:
            raise ModelInputError(f"hexapod: {_REASONS[code]}")
        lt = self.layout
        return (buf[lt[MS]:lt[MS + 1]].reshape(6, 6).copy(), buf[lt[CS]:lt[CS + 1]].reshape(6, 6).copy(),
                buf[lt[GS]:lt[GS + 1]].copy())

    def reset_warm_start(self) -> None:
        """Forget the previous direct-kinematics solution (next solve starts at home)."""
        self._aux[I_GUESS:I_GUESS + 3] = self._home_phi

    def without_friction(self) -> "Hexapod":
        """A copy of this model with zero friction (same geometry and inertia)."""
        d = self.params.as_dict()
        for k in ("fv_pos", "fv_neg", "fc_pos", "fc_neg"):
            d[k] = [0.0] * 6
        return Hexapod(HexapodParams(**d), home_q=self._home, singularity_margin=self.singularity_margin,
                       joint_limits=self._joint_limits, dk_tolerance=self.dk_tolerance,
                       dk_max_iterations=self.dk_max_iterations)

    @classmethod
    def from_config(cls, cfg: dict) -> "Hexapod":
        """Model from a robot description mapping (``robots/hexapod.yaml``).

        Reads ``geometry`` (L_B, L, H_PQ, L_P), ``inertia`` (the mass and inertia keys of
        :class:`HexapodParams`), ``model`` (friction lists, dk_tolerance,
        dk_max_iterations), ``kinematics`` (home_q, singularity_margin, joint_limits)
        and the ``transmission`` of ``actuators`` (for the reflected rotor inertia)."""
        geo = dict(cfg.get("geometry") or {})
        ine = dict(cfg.get("inertia") or {})
        mod = dict(cfg.get("model") or {})
        kin = dict(cfg.get("kinematics") or {})
        allowed_geo = {"L_B", "L", "H_PQ", "L_P"}
        bad = set(geo) - allowed_geo
        if bad:
            raise ConfigError(f"geometry: unknown keys {sorted(bad)} (expected {sorted(allowed_geo)})")
        dk = {k: mod.pop(k) for k in ("dk_tolerance", "dk_max_iterations") if k in mod}
        fric_keys = {"fv_pos", "fv_neg", "fc_pos", "fc_neg"}
        bad = set(mod) - fric_keys
        if bad:
            raise ConfigError(f"model: unknown keys {sorted(bad)} (expected {sorted(fric_keys)}, "
                              f"dk_tolerance, dk_max_iterations)")
        for k in ("transmission",):
            if k in ine:
                raise ConfigError(f"inertia.{k}: set it in actuators[].transmission")
        acts = cfg.get("actuators")
        if acts:
            tr = [a.get("transmission") for a in acts if isinstance(a, dict)]
            if len(tr) != 6 or any(not isinstance(v, (int, float)) for v in tr):
                raise ConfigError("actuators: need 6 entries with a numeric transmission")
            if max(tr) - min(tr) > 1e-9 * max(tr):
                raise ConfigError("actuators[].transmission: the model assumes the same lead on every rail")
            ine["transmission"] = float(tr[0])
        d = {**geo, **ine, **mod}
        if "L_B" in geo and "L_P" not in geo:
            d["L_P"] = 0.5 * float(geo["L_B"])
        params = HexapodParams.from_dict(d, "hexapod geometry/inertia/model")
        limits = None
        jl = kin.get("joint_limits")
        if jl is not None:
            if not isinstance(jl, dict) or "lower" not in jl or "upper" not in jl:
                raise ConfigError("kinematics.joint_limits: expected a mapping with 'lower' and 'upper'")
            limits = (jl["lower"], jl["upper"])
        bad = set(kin) - {"home_q", "singularity_margin", "joint_limits"}
        if bad:
            raise ConfigError(f"kinematics: unknown keys {sorted(bad)}")
        try:
            return cls(params, home_q=kin.get("home_q", (0.1765,) * 6),
                       singularity_margin=float(kin.get("singularity_margin", 0.05)),
                       joint_limits=limits, **dk)
        except ModelInputError as exc:
            raise ConfigError(f"kinematics: {exc}") from None

    def home(self) -> np.ndarray:
        return self._home.copy()

    @property
    def home_phi(self) -> np.ndarray:
        return self._home_phi.copy()

    # ------------------------------------------------------------ kinematics
    def forward_kinematics(self, q, mode=None, guess=None) -> KinematicsResult:
        """Direct kinematics: phi by Newton-Raphson (warm start ``guess`` = phi (3,) if
        given, else the cold strategy from home), then r_F (5.20) and ZYX angles of 0R_F
        (5.15-5.17).  ``iterations`` and ``residual`` (m) report the solve."""
        q = as_vector(q, 6, "q")
        if mode is not None:
            raise ModelInputError("hexapod forward_kinematics: mode is not supported "
                                  "(only the built assembly branch is physical)")
        g = self._home_phi if guess is None else as_vector(guess, 3, "guess")
        phi = np.empty(3)
        code, it, res = _dk_solve(q, self._static, g, phi)
        if code != OK:
            return KinematicsResult(False, f"{_REASONS[code]} at q = {np.round(q, 6).tolist()} m",
                                    iterations=int(it), residual=float(res))
        rho = np.concatenate([q, phi])
        return KinematicsResult(True, "", q=q, chi=self.pose_of(rho), rho=rho, iterations=int(it),
                                residual=float(res))

    def inverse_kinematics(self, chi, mode=None) -> KinematicsResult:
        """Closed-form inverse kinematics with reach and rail-travel checks."""
        chi = as_vector(chi, 6, "chi")
        if mode is not None:
            raise ModelInputError("hexapod inverse_kinematics: mode is not supported "
                                  "(only the built working mode is physical)")
        rho = np.empty(9)
        code, idx, val, kind = _ik(chi, self._static, rho)
        where = f"pose {np.round(chi, 6).tolist()}"
        if code == UNREACHABLE:
            if kind == 1:
                why = (f"P{idx + 1} is not above the rail {idx + 1} (height {val:.4g} m above the "
                       f"rail plane; the legs cannot point down)")
            else:
                why = (f"P{idx + 1} is {val:.4f} L from the line of rail {idx + 1}; "
                       f"a leg of length L = {self.params.L} m cannot reach it")
            return KinematicsResult(False, f"unreachable: {where}: {why}")
        if code == RAIL_LIMIT:
            lo, hi = self._joint_limits
            return KinematicsResult(
                False, f"unreachable: {where}: rail travel limit, {self.joint_names[idx]} = {val:.5f} m "
                       f"outside [{lo[idx]:.4f}, {hi[idx]:.4f}] m", rho=None)
        return KinematicsResult(True, "", q=rho[:6].copy(), chi=chi, rho=rho)

    def platform_points(self, chi) -> np.ndarray:
        """P_i (rows, m, base frame) of the platform at pose chi."""
        chi = as_vector(chi, 6, "chi")
        R = _rot_zyx(chi[3], chi[4], chi[5])
        pts = _platform_points(self.params.L_P)
        return chi[:3] - self.params.H_PQ * R[:, 2] + pts @ R.T

    def pose_of(self, rho) -> np.ndarray:
        """chi from a configuration rho (5.17, 5.20, ZYX angles); no solve."""
        rho = as_vector(rho, 9, "rho")
        P, *_ = self._legs(rho)
        R, rF = _platform(P, self.params.L_P, self.params.H_PQ)
        return np.concatenate([rF, _euler_zyx(R)])

    def rotation(self, rho) -> np.ndarray:
        """0R_F (5.15-5.17) at configuration rho."""
        P, *_ = self._legs(as_vector(rho, 9, "rho"))
        return _platform(P, self.params.L_P, self.params.H_PQ)[0]

    def body_frames(self, rho) -> list[dict]:
        """Every rigid body at configuration rho: name, mass, CoM (3,), rotation (3, 3)
        and inertia about the CoM in body axes (3, 3).  Plain numpy from the geometry,
        independent of the Jacobians (the tests differentiate it numerically)."""
        rho = as_vector(rho, 9, "rho")
        p = self.params
        P, N, T, sc, _ = self._legs(rho)
        rin = p.L_B / (2 * math.sqrt(3))
        bodies = []
        for i in range(3):
            X, Y = _XR[i], _YR[i]
            B = -rin * Y
            qbar = sc[i, 1]
            alpha = math.asin(qbar / (2 * p.L))
            Rc = np.column_stack([X, N[i], T[i]])            # R_Ti Rx(phi_i)
            for side, (j, sgn) in enumerate(((2 * i, -1.0), (2 * i + 1, 1.0))):
                D = B + sgn * rho[j] * X
                a = sgn * alpha                               # Rz(-alpha) / Rz(+alpha)
                Rz = np.array([[math.cos(a), -math.sin(a), 0], [math.sin(a), math.cos(a), 0], [0, 0, 1]])
                Rl = Rc @ Rz                                  # leg axis = column 1
                com = D + p.leg_com_from_U * Rl[:, 1]
                bodies.append(dict(name=f"leg{j}", mass=p.leg_mass, com=com, R=Rl,
                                   I=np.diag([p.leg_I_transverse, p.leg_I_axial, p.leg_I_transverse])))
                bodies.append(dict(name=f"carriage{j}", mass=p.carriage_mass + p.ucross_mass, com=D,
                                   R=np.column_stack([X, Y, [0, 0, 1]]), I=np.zeros((3, 3))))
                bodies.append(dict(name=f"ucross{j}", mass=0.0, com=D, R=Rc,
                                   I=np.diag([p.ucross_I_axis, 0.0, 0.0])))
                bodies.append(dict(name=f"rotor{j}", mass=p.rotor_inertia * p.transmission ** 2, com=D,
                                   R=np.eye(3), I=np.zeros((3, 3))))
        R, rF = _platform(P, p.L_P, p.H_PQ)
        bodies.append(dict(name="platform", mass=p.platform_mass, com=rF - p.platform_com_below_F * R[:, 2],
                           R=R, I=np.diag([p.platform_I_transverse, p.platform_I_transverse,
                                           p.platform_I_axial])))
        return bodies

    def _legs(self, rho):
        P, N, T, sc, JP = _leg_buffers()
        code = _legs(rho[:6], rho[6:], self._static, P, N, T, sc, JP)
        if code != OK:
            raise ModelInputError(f"rho = {rho.tolist()}: {_REASONS[code]}")
        return P, N, T, sc, JP

    def state_from_joints(self, q, qd, guess=None) -> PoseState:
        """PoseState from measured joints.

        ``guess`` - the previous configuration rho (9,) or just its phi (3,) - replaces
        the warm start of the Newton-Raphson direct kinematics (which otherwise starts
        from the previous solution of this model object)."""
        if guess is not None:
            g = np.asarray(guess, dtype=float)
            g = g[6:] if g.shape == (9,) else g
            self._aux[I_GUESS:I_GUESS + 3] = as_vector(g, 3, "guess")
        return super().state_from_joints(q, qd)

    # ------------------------------------------------ non-minimal model
    def constraint(self, rho) -> np.ndarray:
        """gamma(rho) (3,), m^2: |P_j - P_i|^2 - L_P^2 for (i, j) = (1,2), (2,3), (3,1)."""
        P, *_ = self._legs(as_vector(rho, 9, "rho"))
        return np.array([np.sum((P[(c + 1) % 3] - P[c]) ** 2) - self.params.L_P ** 2 for c in range(3)])

    def constraint_jacobian(self, rho) -> np.ndarray:
        """D(rho) = d gamma / d rho (3, 9)."""
        P, _, _, _, JP = self._legs(as_vector(rho, 9, "rho"))
        D = np.empty((3, 9))
        _constraint_jacobian(P, JP, D)
        return D

    def _dyn(self, rho, rho_dot):
        rho = as_vector(rho, 9, "rho")
        rho_dot = as_vector(rho_dot, 9, "rho_dot")
        P, N, T, sc, JP = self._legs(rho)
        Pd = np.empty((3, 3))
        JPd = np.empty((3, 3, 3))
        rs = np.empty((3, 4))
        _leg_rates(rho_dot, N, T, sc, JP, Pd, JPd, rs)
        return _dynamics(rho_dot, P, N, T, sc, JP, Pd, JPd, rs, self._static)

    def M(self, rho) -> np.ndarray:
        """Non-minimal inertia matrix M(rho) (9, 9)."""
        return self._dyn(rho, np.zeros(9))[0]

    def C(self, rho, rho_dot) -> np.ndarray:
        """Non-minimal Coriolis/centrifugal matrix C(rho, rho_dot) (9, 9)."""
        return self._dyn(rho, rho_dot)[1]

    def g(self, rho) -> np.ndarray:
        """Non-minimal gravity vector g(rho) (9,), N and N*m."""
        return self._dyn(rho, np.zeros(9))[2]

    def S(self, rho) -> np.ndarray:
        """S(rho) = [J_A^{-1}; J_S] (9, 6): rho_dot = S chi_dot (5.68)."""
        st = self.state_at(rho, np.zeros(6))
        self._require(st, "S")
        return st.S.copy()

    def S_dot(self, rho, chi_dot) -> np.ndarray:
        st = self.state_at(rho, chi_dot, vel_is_joint=False)
        self._require(st, "S_dot")
        return st.S_dot.copy()

    def analytic_jacobian(self, rho) -> np.ndarray:
        """J_A (6, 6): chi_dot = J_A q_dot."""
        st = self.state_at(rho, np.zeros(6))
        self._require(st, "analytic_jacobian")
        return st.J_A.copy()

    def R(self, rho) -> np.ndarray:
        """R(rho) = [I; -(d gamma/d phi)^{-1} d gamma/d q] (9, 6), eq. 5.44."""
        D = self.constraint_jacobian(rho)
        Dphi = D[:, 6:]
        if np.linalg.cond(Dphi) > 1.0 / NUMERICAL_FLOOR ** 2:
            raise ModelInputError(f"R: d gamma / d phi is singular at rho = {np.asarray(rho).tolist()}")
        return np.vstack([np.eye(6), -np.linalg.solve(Dphi, D[:, :6])])

    def _require(self, st, what):
        if not st.ok:
            raise ModelInputError(f"{what}: {st.reason}")

    def joint_space_terms(self, q, qd):
        """(Mr, Cr, gr) of the minimal joint-space model: J_A^T Ms J_A etc. (5.74)."""
        st = self.state_from_joints(q, qd)
        self._require(st, "joint_space_terms")
        return joint_from_pose(st.J_A, st.S_dot[:6], st.Ms, st.Cs, st.gs)

    # ---------------------------------------------------------------- dynamics
    def friction(self, qd, smooth: float = 0.0) -> np.ndarray:
        return friction_kernel(as_vector(qd, 6, "q_dot"), self._fric, float(smooth))

    def pose_friction(self, state, smooth: float = 0.0) -> np.ndarray:
        """fs = J_A^{-T} f(q_dot)."""
        return state.J_A_inv.T @ self.friction(state.qd, smooth)


    def potential_energy(self, q) -> float:
        """Gravitational potential energy (J) at joints q (zero at z = 0 of the base)."""
        res = self.forward_kinematics(q, guess=self._aux[I_GUESS:I_GUESS + 3].copy())
        if not res.success:
            raise ModelInputError(f"potential_energy: {res.reason}")
        return self.potential_energy_rho(res.rho)

    def potential_energy_rho(self, rho) -> float:
        p = self.params
        P, N, T, sc, _ = self._legs(as_vector(rho, 9, "rho"))
        R, rF = _platform(P, p.L_P, p.H_PQ)
        z = p.platform_mass * (rF[2] - p.platform_com_below_F * R[2, 2])
        kap = p.leg_com_from_U / p.L
        z += 2 * p.leg_mass * kap * float(np.sum(P[:, 2]))     # the U joints are at z = 0
        return float(p.gravity * z)
