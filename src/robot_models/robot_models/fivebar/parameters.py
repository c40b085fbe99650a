"""Parameters of the five-bar: :class:`FiveBarParams` (thesis Tables 4.1 and 4.2)."""
from __future__ import annotations

from dataclasses import asdict, dataclass, field

import numpy as np

from ..friction import friction_coeffs
from ..util import check_params, params_from_dict


@dataclass
class FiveBarParams:
    """Kinematic and dynamic parameters; defaults are thesis Tables 4.1 and 4.2.

    Lengths m, masses kg, inertias kg*m^2 about each link's centre of mass.
    ``lc_i`` is measured from the link's proximal joint along the link.
    Friction (active joints only, passive joints frictionless as in 4.5.2):
    N*m*s/rad and N*m, for positive and negative velocity.
    """

    l0: float = 0.127
    l1: float = 0.127
    l2: float = 0.127
    l3: float = 0.127
    l4: float = 0.127
    lc1: float = 0.047
    lc2: float = 0.069
    lc3: float = 0.045
    lc4: float = 0.062
    m1: float = 0.12600
    m2: float = 0.08535
    m3: float = 0.12100
    m4: float = 0.06300
    I1: float = 0.00170
    I2: float = 0.00001
    I3: float = 0.00140
    I4: float = 0.00001
    fv_pos: list = field(default_factory=lambda: [0.010100, 0.004518])
    fv_neg: list = field(default_factory=lambda: [0.010330, 0.004730])
    fc_pos: list = field(default_factory=lambda: [0.028130, 0.030300])
    fc_neg: list = field(default_factory=lambda: [0.032860, 0.033100])

    @classmethod
    def from_dict(cls, d: dict | None) -> "FiveBarParams":
        return params_from_dict(cls, d, "fivebar model")

    def validate(self, where: str = "fivebar model") -> None:
        check_params(self, where, joints=2, positive=("l0", "l1", "l2", "l3", "l4"))

    def geometry(self) -> np.ndarray:
        return np.array([self.l0, self.l1, self.l2, self.l3, self.l4])

    def theta_dynamic(self) -> np.ndarray:
        """[delta1, delta2, zeta1, zeta2, xi1, xi2] of thesis 4.6.5."""
        d1 = self.m1 * self.lc1**2 + self.m2 * self.lc2**2 + self.m2 * self.l1**2 + self.I1 + self.I2
        d2 = self.m3 * self.lc3**2 + self.m4 * self.lc4**2 + self.m4 * self.l3**2 + self.I3 + self.I4
        z1 = self.m2 * self.lc2**2 + self.I2
        z2 = self.m4 * self.lc4**2 + self.I4
        x1 = self.m2 * self.l1 * self.lc2
        x2 = self.m4 * self.l3 * self.lc4
        return np.array([d1, d2, z1, z2, x1, x2])

    def friction_coeffs(self) -> np.ndarray:
        return friction_coeffs(self.fv_pos, self.fv_neg, self.fc_pos, self.fc_neg)

    def as_dict(self) -> dict:
        return asdict(self)
