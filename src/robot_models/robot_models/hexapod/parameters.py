"""Parameters of the Hexapod: :class:`HexapodParams` and the kernels' parameter vector.

The compiled kernels read the model from one float64 vector ``aux``; the ``I_*``
constants below are the indices of its entries.
"""
from __future__ import annotations

import math
from dataclasses import asdict, dataclass, field

import numpy as np

from ..base import ConfigError
from ..friction import friction_coeffs
from ..util import check_params, params_from_dict

# ----------------------------------------------------------- parameter vector
# aux = [P[0:NP], phi_guess(3)];  sim_aux = [aux, friction (6x4), smooth]
I_LB, I_L, I_LP, I_H = 0, 1, 2, 3
I_MP, I_DC, I_IPT, I_IPA = 4, 5, 6, 7
I_ML, I_LCL, I_ILT, I_ILA = 8, 9, 10, 11
I_MC, I_IU, I_GRAV = 12, 13, 14
I_TOL, I_MAXIT = 15, 16
I_QLO, I_QHI, I_QH, I_PH = 17, 23, 29, 35
NP = 38
I_GUESS = NP
AUX_SIZE = NP + 3
I_FRIC = AUX_SIZE
I_SMOOTH = AUX_SIZE + 24
SIM_SIZE = AUX_SIZE + 25


@dataclass
class HexapodParams:
    """Geometry (m), inertia (kg, kg*m^2), friction (per rail) of the Hexapod.

    Geometry: thesis 5.4.2 (L_B, L, H_PQ measured on the robot, L_P = L_B/2).
    Everything else is an estimate (see ``robots/hexapod.yaml``, every value is marked
    ASSUMPTION there).  ``carriage_mass`` is the translating mass per rail without the
    rotor; ``rotor_inertia`` (motor rotor + screw, kg*m^2) is reflected through
    ``transmission`` (motor rad per m, 2 pi / lead) as rotor_inertia * transmission^2.
    Friction: N*s/m and N, for positive and negative velocity, one entry per rail.
    """

    L_B: float = 0.866
    L: float = 0.378
    H_PQ: float = 0.091
    L_P: float = 0.433
    platform_mass: float = 3.67
    platform_com_below_F: float = 0.0133
    platform_I_transverse: float = 0.055
    platform_I_axial: float = 0.108
    leg_mass: float = 0.446
    leg_com_from_U: float = 0.185
    leg_I_transverse: float = 0.0079
    leg_I_axial: float = 1.6e-5
    carriage_mass: float = 0.35
    ucross_mass: float = 0.04
    ucross_I_axis: float = 1.0e-5
    rotor_inertia: float = 3.0e-5
    transmission: float = 2.0 * math.pi / 0.01
    gravity: float = 9.81
    fv_pos: list = field(default_factory=lambda: [25.0] * 6)
    fv_neg: list = field(default_factory=lambda: [25.0] * 6)
    fc_pos: list = field(default_factory=lambda: [8.0] * 6)
    fc_neg: list = field(default_factory=lambda: [8.0] * 6)

    _POSITIVE = ("L_B", "L", "H_PQ", "L_P", "platform_mass", "leg_mass", "transmission")

    @classmethod
    def from_dict(cls, d: dict | None, where: str = "hexapod") -> "HexapodParams":
        return params_from_dict(cls, d, where)

    def validate(self, where: str = "hexapod") -> None:
        check_params(self, where, joints=6, positive=self._POSITIVE)
        if self.L_P >= self.L_B:
            raise ConfigError(f"{where}.L_P: the platform triangle must be smaller than the base (L_P < L_B)")
        if not (0.0 <= self.leg_com_from_U <= self.L):
            raise ConfigError(f"{where}.leg_com_from_U: must lie on the leg, in [0, L]")

    def friction_coeffs(self) -> np.ndarray:
        return friction_coeffs(self.fv_pos, self.fv_neg, self.fc_pos, self.fc_neg)

    @property
    def rail_mass(self) -> float:
        """Apparent translating mass per rail: carriage + U cross + reflected rotor."""
        return self.carriage_mass + self.ucross_mass + self.rotor_inertia * self.transmission ** 2

    def as_dict(self) -> dict:
        return asdict(self)
