"""Parameters of the Teachbot: :class:`TeachbotParams`."""
from __future__ import annotations

from dataclasses import asdict, dataclass, field

import numpy as np

from ...friction import friction_coeffs
from ...util import check_params, params_from_dict


@dataclass
class TeachbotParams:
    """DH parameters of Table 1 (m) and dynamic parameters.

    The paper gives only the geometry (d1 = 0.28616, a2 = 0.30226, a3 = 0.285 m; reach
    d1 + a2 + a3 = 0.873 m as the paper states).  Every dynamic value is an ASSUMPTION
    (estimated, the robot's YAML says how): ``I1`` inertia of link 1 about the vertical
    axis (its CoM on that axis); links 2 and 3 with mass m_i, CoM at lc_i along the link
    from its proximal joint, principal inertias (Ixx_i along the link, Iyy_i in the arm
    plane, Izz_i about the joint axis) about the CoM in the DH frame axes.
    """

    d1: float = 0.28616
    a2: float = 0.30226
    a3: float = 0.285
    I1: float = 4.0e-3
    m2: float = 0.40
    lc2: float = 0.15113
    Ixx2: float = 1.0e-4
    Iyy2: float = 3.05e-3
    Izz2: float = 3.05e-3
    m3: float = 0.30
    lc3: float = 0.17
    Ixx3: float = 1.0e-4
    Iyy3: float = 2.03e-3
    Izz3: float = 2.03e-3
    gravity: float = 9.81
    fv_pos: list = field(default_factory=lambda: [0.0, 0.0, 0.0])
    fv_neg: list = field(default_factory=lambda: [0.0, 0.0, 0.0])
    fc_pos: list = field(default_factory=lambda: [0.0, 0.0, 0.0])
    fc_neg: list = field(default_factory=lambda: [0.0, 0.0, 0.0])

    @classmethod
    def from_dict(cls, d: dict | None) -> "TeachbotParams":
        return params_from_dict(cls, d, "teachbot model")

    def validate(self, where: str = "teachbot model") -> None:
        check_params(self, where, joints=3, positive=("a2", "a3", "I1", "Izz2", "Izz3"))

    def dynamic(self) -> np.ndarray:
        """[I1, m2, lc2, Ixx2, Iyy2, Izz2, m3, lc3, Ixx3, Iyy3, Izz3, g] (kernel order)."""
        return np.array([self.I1, self.m2, self.lc2, self.Ixx2, self.Iyy2, self.Izz2, self.m3, self.lc3,
                         self.Ixx3, self.Iyy3, self.Izz3, self.gravity])

    def friction_coeffs(self) -> np.ndarray:
        return friction_coeffs(self.fv_pos, self.fv_neg, self.fc_pos, self.fc_neg)

    def as_dict(self) -> dict:
        return asdict(self)
