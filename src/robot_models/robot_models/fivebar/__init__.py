"""Planar five-bar (RRRRR) parallel robot, chapter 4 and appendix C.1 of
I. Medina López, "Modelado y Control de Robots Paralelos en Espacio de Postura", M.Sc.
thesis, Tecnológico Nacional de México / Instituto Tecnológico de La Laguna, Torreón,
2018 (advisors R. E. Campa Cocom, A. I. Soto Marrufo), cited as the thesis (Medina López
2018).

What is where:

* :mod:`.parameters` - :class:`FiveBarParams`, Tables 4.1 and 4.2;
* :mod:`.kinematics` - geometry, working and assembly modes, singularities (the
  derivation notes), the kernel status codes and the direct/inverse kinematics kernels;
* :mod:`.dynamics` - M and C of the non-minimal model (4.38), the joint-space plant
  (4.45 with friction) and the regressor of the linear parametrization (4.6.5);
* :mod:`.kernels` - the state kernels of the layout contract (every term of a sample
  written into the state buffer, :mod:`robot_models.layout`);
* :mod:`.model` - :class:`FiveBar`, the robot-model interface.
"""
from .model import FiveBar
from .parameters import FiveBarParams

__all__ = ["FiveBar", "FiveBarParams"]
