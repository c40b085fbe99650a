"""The 2-DOF serial arm of Campos-Caldera et al. (2017) in a vertical plane.

Serial2R coordinates
--------------------
The paper uses *absolute* link angles theta = (theta1, theta2), both measured from the
horizontal X0 axis (eqs. 1-2).  The motors sit at the shoulder and at the elbow, so the
encoders measure the *relative* (motor) angles and the amplifiers apply the motor
torques.  The model's active joints are therefore the motor angles::

    q = (q1, q2) = (theta1, theta2 - theta1)        theta = P q,  P = [[1, 0], [1, 1]]

and ``effort`` is the motor torque tau.  By virtual work, tau . dq = Q . dtheta with
dtheta = P dq, so the paper's generalized forces are ``Q = P^{-T} tau = (tau1 - tau2,
tau2)`` and ``tau = P^T Q = (Q1 + Q2, Q2)`` (:meth:`Serial2R.generalized_forces`,
:meth:`Serial2R.motor_torques`).  The absolute formulation of the paper (eqs. 24-29,
corrected) stays available: :meth:`Serial2R.M_absolute`, ``C_absolute``,
``g_absolute``, ``generalized_forces_absolute``, ``jacobian_absolute``.

Gravity acts along -Y0 (the arm moves in a vertical plane).  Working (elbow) mode
``elbow`` = sign(sin q2); elbow = -1 puts the elbow above the line from the shoulder to

What is where: :mod:`.parameters` (:class:`Serial2RParams`), :mod:`.kinematics`
(Jacobians and Chace's inverse kinematics), :mod:`.dynamics` (M, C, g, the plant and
the regressor), :mod:`.kernels` (the layout-contract state kernels), :mod:`.model`
(:class:`Serial2R`).  Its closed phase is :mod:`robot_models.serial_arms.closed_chain`.
"""
from .model import Serial2R
from .parameters import Serial2RParams

__all__ = ["Serial2R", "Serial2RParams"]
