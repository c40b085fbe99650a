"""The simulated robot: :class:`Plant`, the minimal joint-space model integrated in time.

The minimal joint-space model with friction (thesis 4.45 plus 4.49) integrated with
classical RK4 at ``substeps`` fixed sub-steps per control period (default 2, i.e.
0.5 ms), with zero-order hold of the effort over the period.  Coulomb friction is
smoothed, sign(v) -> tanh(v / coulomb_smoothing), so that a fixed step can cross
v = 0 (default 0.005 rad/s; ``tests`` check the result converges as the step shrinks).
"""
from __future__ import annotations

import numpy as np

from ..base import RobotModel
from ..integrators import rk4_stepper


class PlantError(RuntimeError):
    """The simulated mechanism reached a configuration the model cannot continue from."""


class Plant:
    """The simulated robot: state (q, q_dot), advanced by :meth:`step` under constant effort."""

    def __init__(self, model: RobotModel, q0, qd0=None, coulomb_smoothing: float = 0.005,
                 substeps: int = 2):
        if substeps < 1:
            raise ValueError("substeps must be >= 1")
        self.model = model
        self.substeps = int(substeps)
        self.coulomb_smoothing = float(coulomb_smoothing)
        self._aux = model.sim_params(self.coulomb_smoothing)
        self._step = rk4_stepper(model.accel_kernel)
        self.reset(q0, qd0)

    def reset(self, q0, qd0=None):
        self.q = np.array(q0, dtype=float)
        self.qd = np.zeros(self.model.n) if qd0 is None else np.array(qd0, dtype=float)

    def step(self, tau, dt: float) -> None:
        code, q, qd = self._step(self.q, self.qd, np.asarray(tau, dtype=float), self._aux, float(dt),
                                 self.substeps)
        if code != 0:
            raise PlantError(f"plant stopped at q = {self.q.tolist()}: kernel status {code}")
        self.q, self.qd = q, qd
