"""Teachbot-01, the 3-DOF anthropomorphic arm of Ramírez Arias & Rubiano Fonseca (2012).

Teachbot coordinates
--------------------
q = (theta1, theta2, theta3) are the DH joint variables of Table 1 (theta3 is relative
to link 2, as DH angles are), chi = (x, y, z) the wrist point P in m.  Modes
``(shoulder, elbow)``: shoulder = sign(r) with r = a2 cos theta2 + a3 cos(theta2 +
theta3) the horizontal reach (+1: the arm leans towards P, -1: over the back),

What is where: :mod:`.parameters` (:class:`TeachbotParams`), :mod:`.kinematics`
(pose and Jacobians of the DH model, the closed-form inverse), :mod:`.dynamics` (M, C,
g and the plant), :mod:`.kernels` (the layout-contract state kernels), :mod:`.model`
(:class:`Teachbot`).
"""
from .model import Teachbot
from .parameters import TeachbotParams

__all__ = ["Teachbot", "TeachbotParams"]
