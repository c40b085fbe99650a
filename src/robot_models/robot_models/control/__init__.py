"""Pose-space control: the compiled laws and the controller objects around them.

What is where:

* :mod:`.laws` - the compiled control laws (one implementation of each, called by the
  controller objects and by the compiled simulation engine);
* :mod:`.controllers` - the seven pose-space controllers (PD, PID, PD with
  precompensation, PD+, PD with compensation, computed torque, adaptive), the
  :class:`Reference` they track and :func:`make_controller`.
"""
from .controllers import (CONTROLLER_ORDER, PD, PID, Adaptive, ComputedTorque, ControlOutput, PDCompensation, PDPlus,
                          PDPrecompensation, PoseController, Reference, check_controller_name, gain_matrix,
                          make_controller)

__all__ = ["CONTROLLER_ORDER", "PD", "PID", "Adaptive", "ComputedTorque", "ControlOutput", "PDCompensation", "PDPlus",
           "PDPrecompensation", "PoseController", "Reference", "check_controller_name", "gain_matrix",
           "make_controller"]
