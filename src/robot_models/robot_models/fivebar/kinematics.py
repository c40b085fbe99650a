"""Kinematics of the five-bar (thesis chapter 4 and appendix C.1): geometry, modes, kernels.

Geometry (figure 4.3): motors at A1 = (-l0, 0) and A2 = (+l0, 0) of the base frame
Sigma_0 (origin midway between them, so ``l0`` is *half* the base length).  Leg 1 is
link l1 (angle q1 from X0) then l2 (angle beta1 relative to l1), leg 2 is l3 (q2) then
l4 (beta2); they meet at the end effector P = chi = (x, y).  All angles in rad, lengths
in m.  With theta_i = q_i + beta_i the absolute angle of the distal link::

    B1 = A1 + l1 e(q1),  B2 = A2 + l3 e(q2),  P = B1 + l2 e(theta1) = B2 + l4 e(theta2)

where e(a) = (cos a, sin a) and e_perp(a) = (-sin a, cos a).

Modes
-----
* Working mode (inverse kinematics) ``eps = (eps1, eps2)``, each +-1 as in eqs.
  4.9-4.10.  Geometrically eps_i = -sign(sin beta_i); the thesis's home configuration
  q = (0, 90 deg), beta = (90, 90 deg) is eps = (-1, -1).
* Assembly mode (direct kinematics) ``sigma`` = sign((B2 - B1) x (P - B1)): P to the
  left (+1) or right (-1) of the line B1 -> B2.  Home is sigma = +1.  The thesis
  writes DK as a quadratic in y_m (4.14-4.18), which divides by a'_2 - a'_1 and fails
  when B1 and B2 have the same x; we intersect the two circles directly instead.

Singularities: type 1 (serial) when sin beta_i -> 0 (J_A^{-1}, S blow up); type 2
(parallel) when the distal links are collinear, sin(theta2 - theta1) -> 0 (J_A blows
up).  The margins reported are ``|sin beta1|, |sin beta2|, |sin(theta2 - theta1)|``.

Derivation notes (checked by the tests against finite differences and energy)
---------------------------------------------------------------------------
Projecting P_dot = l1 q1_d e_perp(q1) + l2 theta1_d e_perp(theta1) on e(theta1) gives
``q1_d = e(theta1).P_dot / (l1 sin beta1)``, the first row of J_A^{-1} (4.60); on
e(q1) gives ``beta1_d = -(l1 e(q1) + l2 e(theta1)).P_dot / (l1 l2 sin beta1)``, the row
of J_S.  Inverting J_A^{-1}::

    J_A = 1/sin(theta2 - theta1) [[ l1 s_b1 sin th2, -l3 s_b2 sin th1],
                                  [-l1 s_b1 cos th2,  l3 s_b2 cos th1]]

The thesis's printed (4.59) has the signs of the diagonal entries flipped (it is
not the inverse of its own 4.60); we use the inverse of 4.60.
"""
from __future__ import annotations

import math

from .._jit import njit
from ..base import BAD_INPUT
from ..util import wrap_angle as _wrap

# status codes of the kernels
OK = 0
COINCIDENT = 1      # B1 == B2: the circles are concentric
NO_ASSEMBLY = 2     # circles do not meet: q is not a configuration of the mechanism
SINGULAR = 3        # a singularity measure below the numerical floor
UNREACHABLE = 4     # IK: pose outside the workspace
_REASONS = {
    BAD_INPUT: "input contains NaN or Inf",
    COINCIDENT: "no assembly: elbows B1 and B2 coincide",
    NO_ASSEMBLY: "no assembly: the distal links cannot meet (|B1B2| outside [|l2-l4|, l2+l4])",
    SINGULAR: "singular configuration",
    UNREACHABLE: "unreachable pose",
}
#: below this the kernels refuse to divide (a value, not an exception)
NUMERICAL_FLOOR = 1e-9


@njit(cache=True)
def _dk_point(q1, q2, sigma, g):
    """End-effector position for assembly mode sigma. Returns (code, x, y)."""
    l0, l1, l2, l3, l4 = g[0], g[1], g[2], g[3], g[4]
    b1x = l1 * math.cos(q1) - l0
    b1y = l1 * math.sin(q1)
    b2x = l3 * math.cos(q2) + l0
    b2y = l3 * math.sin(q2)
    dx = b2x - b1x
    dy = b2y - b1y
    d2 = dx * dx + dy * dy
    d = math.sqrt(d2)
    if d < NUMERICAL_FLOOR:
        return COINCIDENT, 0.0, 0.0
    a = (l2 * l2 - l4 * l4 + d2) / (2.0 * d)
    h2 = l2 * l2 - a * a
    if h2 < 0.0:
        return NO_ASSEMBLY, 0.0, 0.0
    h = math.sqrt(h2)
    ux = dx / d
    uy = dy / d
    return OK, b1x + a * ux - sigma * h * uy, b1y + a * uy + sigma * h * ux


@njit(cache=True)
def _passive(q1, q2, x, y, g):
    """beta from q and chi, eqs. 4.12 and 4.13 (wrapped to (-pi, pi])."""
    l0, l1, l3 = g[0], g[1], g[3]
    th1 = math.atan2(y - l1 * math.sin(q1), x - l1 * math.cos(q1) + l0)
    th2 = math.atan2(y - l3 * math.sin(q2), x - l3 * math.cos(q2) - l0)
    return _wrap(th1 - q1), _wrap(th2 - q2)


@njit(cache=True)
def _ik_leg(x, y, eps, la, lb, xa):
    """One leg of eqs. 4.7-4.11: a cos q + b sin q = c.  xa = x of the motor axis."""
    a = 2.0 * la * (x - xa)
    b = 2.0 * y * la
    c = la * la + (x - xa) ** 2 + y * y - lb * lb
    r2 = a * a + b * b
    disc = r2 - c * c
    if r2 < NUMERICAL_FLOOR ** 2 or disc < 0.0:
        return UNREACHABLE, 0.0, disc
    root = math.sqrt(disc)
    s = (b * c + eps * a * root) / r2
    co = (a * c - eps * b * root) / r2
    return OK, math.atan2(s, co), disc
