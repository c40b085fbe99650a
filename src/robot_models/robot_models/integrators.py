"""Classical fixed-step RK4 with zero-order-hold input: the one integrator of every plant.

:func:`rk4_system` compiles a stepper for a system in a coordinate ``x`` and a rate
``v`` (an array or a scalar), given ``deriv(x, v, u, aux) -> (code, v_dot, x_dot)``;
:func:`rk4_stepper` is the one for a robot's joint-space dynamics, x = q, v = q_dot,
x_dot = q_dot and v_dot from the model's ``accel_kernel(q, qd, tau, sim_aux) ->
(code, q_ddot)``.  The closed chain of the 2-DOF arm uses :func:`rk4_system` with
x = q' and v = alpha_dot (q'_dot = R(q') alpha_dot).

A stepper is ``step(x, v, u, aux, dt, substeps) -> (code, x, v)``: ``substeps`` RK4
steps of dt / substeps with ``u`` held; a non-zero code from any stage stops the step
and returns the state at its start.  Steppers are compiled once per kernel.
"""
from __future__ import annotations

from ._jit import njit

_STEPPERS: dict = {}


def rk4_system(deriv):
    """Compiled RK4 stepper for ``deriv(x, v, u, aux) -> (code, v_dot, x_dot)``."""
    key = ("system", id(deriv))
    if key in _STEPPERS:
        return _STEPPERS[key]

    @njit
    def rk4(x, v, u, aux, dt, substeps):
        h = dt / substeps
        for _ in range(substeps):
            c1, a1, w1 = deriv(x, v, u, aux)
            c2, a2, w2 = deriv(x + 0.5 * h * w1, v + 0.5 * h * a1, u, aux)
            c3, a3, w3 = deriv(x + 0.5 * h * w2, v + 0.5 * h * a2, u, aux)
            c4, a4, w4 = deriv(x + h * w3, v + h * a3, u, aux)
            code = c1 | c2 | c3 | c4
            if code != 0:
                return code, x, v
            x = x + (h / 6.0) * (w1 + 2.0 * w2 + 2.0 * w3 + w4)
            v = v + (h / 6.0) * (a1 + 2.0 * a2 + 2.0 * a3 + a4)
        return 0, x, v

    _STEPPERS[key] = rk4
    return rk4


def rk4_stepper(accel_k):
    """Compiled RK4 stepper ``step(q, qd, tau, sim_aux, dt, substeps) -> (code, q, qd)`` of
    the joint-space dynamics ``accel_k(q, qd, tau, sim_aux) -> (code, q_ddot)``."""
    key = ("joint", id(accel_k))
    if key in _STEPPERS:
        return _STEPPERS[key]

    @njit
    def joint_rates(q, qd, tau, sim_aux):
        code, qdd = accel_k(q, qd, tau, sim_aux)
        return code, qdd, qd

    _STEPPERS[key] = rk4_system(joint_rates)
    return _STEPPERS[key]
