"""Quanser 6-3-PUS "Hexapod" parallel robot, chapter 5 and appendix B of
I. Medina López, "Modelado y Control de Robots Paralelos en Espacio de Postura", M.Sc.
thesis, Tecnológico Nacional de México / Instituto Tecnológico de La Laguna, Torreón,
2018 (advisors R. E. Campa Cocom, A. I. Soto Marrufo), cited as the thesis (Medina López
2018).

What is where:

* :mod:`.parameters` - :class:`HexapodParams` and the layout of the kernels'
  parameter vector ``aux`` (the ``I_*`` indices);
* :mod:`.kinematics` - coordinates, geometry, the kernel status codes, the leg and
  platform kernels, Newton-Raphson direct and closed-form inverse kinematics;
* :mod:`.dynamics` - the non-minimal M, C, g as a sum over rigid bodies, the
  regressor of the linear parametrization and the joint-space plant;
* :mod:`.kernels` - the state kernels of the layout contract (S, S_dot, J_A, margins
  and the projected dynamics written into the state buffer);
* :mod:`.model` - :class:`Hexapod`, the robot-model interface.

The thesis's appendix-B route to J_A (J_i, J_x, J_y, J_z) and the rigid-body poses the
tests differentiate are reference implementations for the tests only
(``src/robot_models/test/hexapod_reference.py``).
"""
from .model import Hexapod
from .parameters import HexapodParams

__all__ = ["Hexapod", "HexapodParams"]
