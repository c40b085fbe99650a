"""Flat state buffer shared by every robot's compiled kernels.

A robot model's kernels write one sample's kinematic and dynamic terms into a
float64 vector with this layout (row-major matrices)::

    q[n] qd[n] rho[m] rho_dot[m] chi[n] chi_dot[n] J_A[n*n] J_A_inv[n*n]
    S[m*n] S_dot[m*n] Ms[n*n] Cs[n*n] gs[n] margins[k]

so that the control-law kernels (:mod:`robot_models.control.laws`) and the compiled
simulation engine (:mod:`robot_models.simulation.engine`) read them without any Python object
in between.  ``offsets`` is the int64 array of the start of each field, in the order
of :data:`FIELDS`, plus the total size at the end.

Kernel contract of a robot model (module-level compiled functions)::

    state_kernel(q, qd, aux, out) -> int          # from measured joints
    pose_kernel(chi, chi_dot, aux, out) -> int    # from a pose (inverse kinematics)
    terms_kernel(rho, chi, vel, vel_is_joint, aux, out) -> int
                                                  # at a known configuration rho and pose chi,
                                                  # vel = q_dot or chi_dot (no kinematics solved)
    accel_kernel(q, qd, tau, sim_aux) -> (int, q_ddot)
    regressor_kernel(buf, off, chid_r, chidd_r, aux, coulomb_eps) -> Y (n, p)

A return code of 0 means success; any other value is a model-specific failure
whose text the model's ``REASONS`` mapping gives.  ``aux`` / ``sim_aux`` are float64
parameter vectors the model packs (they may hold a warm-start guess that the
kernel updates in place).
"""
from __future__ import annotations

import numpy as np

from ._jit import njit

FIELDS = ("q", "qd", "rho", "rho_dot", "chi", "chi_dot", "J_A", "J_A_inv", "S", "S_dot",
          "Ms", "Cs", "gs", "margins")

# indices into the offsets array (constants usable inside compiled code)
Q, QD, RHO, RHOD, CHI, CHID, JA, JAI, SS, SD, MS, CS, GS, MARG, SIZE = range(15)


def field_sizes(n: int, m: int, k: int) -> list[int]:
    return [n, n, m, m, n, n, n * n, n * n, m * n, m * n, n * n, n * n, n, k]


def make_offsets(n: int, m: int, k: int) -> np.ndarray:
    sizes = field_sizes(n, m, k)
    off = np.zeros(len(sizes) + 1, dtype=np.int64)
    off[1:] = np.cumsum(sizes)
    return off


@njit(cache=True)
def vec(buf, off, f, length):
    """View of field ``f`` (an index above) of ``length`` entries."""
    return buf[off[f]:off[f] + length]


@njit(cache=True)
def mat(buf, off, f, rows, cols):
    return buf[off[f]:off[f] + rows * cols].reshape((rows, cols))
