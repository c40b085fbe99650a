"""Parameters of the 2-DOF arm: :class:`Serial2RParams`."""
from __future__ import annotations

from dataclasses import asdict, dataclass, field

import numpy as np

from ...base import ConfigError
from ...friction import friction_coeffs
from ...util import check_params, params_from_dict


@dataclass
class Serial2RParams:
    """Parameters of the 2-DOF arm (Campos-Caldera et al. 2017, section "Simulación y Animación").

    Lengths m, masses kg, inertias kg*m^2 about each link's centre of mass, gravity m/s^2.
    ``lc_i`` is the distance of link i's centre of mass from its proximal joint.  The
    paper gives m1, m2, l1, l2 and sets I_izz = 0; it does not give lc_i.  ASSUMPTION:
    lc_i = l_i / 2 (symmetric links); see docs/SERIAL_ARMS.md.  Friction (motor joints,
    N*m*s/rad and N*m for positive/negative velocity) is not in the paper: zero.
    """

    l1: float = 0.40
    l2: float = 0.40
    lc1: float = 0.20
    lc2: float = 0.20
    m1: float = 3.03
    m2: float = 6.20
    I1: float = 0.0
    I2: float = 0.0
    gravity: float = 9.81
    fv_pos: list = field(default_factory=lambda: [0.0, 0.0])
    fv_neg: list = field(default_factory=lambda: [0.0, 0.0])
    fc_pos: list = field(default_factory=lambda: [0.0, 0.0])
    fc_neg: list = field(default_factory=lambda: [0.0, 0.0])

    @classmethod
    def from_dict(cls, d: dict | None) -> "Serial2RParams":
        return params_from_dict(cls, d, "serial2r model")

    def validate(self, where: str = "serial2r model") -> None:
        check_params(self, where, joints=2, positive=("l1", "l2", "m2"))
        if self.m1 * self.lc1 ** 2 + self.I1 <= 0 and self.I2 <= 0:
            raise ConfigError(f"{where}: m1 lc1^2 + I1 and I2 are both zero, the inertia matrix is "
                              "singular at sin(q2) = 0; give link 1 or link 2 some inertia")

    def theta_dynamic(self) -> np.ndarray:
        """[a1, a2, b, g1, g2]: the parameters M, C, g are linear in.

        a1 = m1 lc1^2 + m2 l1^2 + I1, a2 = m2 lc2^2 + I2, b = m2 l1 lc2,
        g1 = (m1 lc1 + m2 l1) g, g2 = m2 lc2 g.
        """
        a1 = self.m1 * self.lc1 ** 2 + self.m2 * self.l1 ** 2 + self.I1
        a2 = self.m2 * self.lc2 ** 2 + self.I2
        b = self.m2 * self.l1 * self.lc2
        g1 = (self.m1 * self.lc1 + self.m2 * self.l1) * self.gravity
        g2 = self.m2 * self.lc2 * self.gravity
        return np.array([a1, a2, b, g1, g2])

    def friction_coeffs(self) -> np.ndarray:
        return friction_coeffs(self.fv_pos, self.fv_neg, self.fc_pos, self.fc_neg)

    def as_dict(self) -> dict:
        return asdict(self)
