"""The lab's two serial arms with the robot-model interface.

* :class:`Serial2R` - the 2-DOF arm of C. Campos-Caldera, C. Campos-Caldera, A. Haynes and
  J. E. Alderete-Alderete, "Modelo matemático completo para Robots Seriales", Revista de
  Ingeniería Tecnológica 1(3):18-26, 2017 (Campos-Caldera et al. 2017), in a vertical
  plane, with its closed kinematic phase (:class:`ClosedChain`, the tool holding an
  object against a surface) and a grasp-task simulation that switches from the open to
  the closed phase (:func:`simulate_grasp`).
* :class:`Teachbot` - the 3-DOF anthropomorphic Teachbot-01 of J. L. Ramírez Arias and
  A. Rubiano Fonseca, "Modelamiento matemático de la cinemática directa e inversa de un
  robot manipulador de tres grados de libertad", Revista Ingeniería Solidaria
  8(15):46-52, 2012 (Ramírez Arias & Rubiano Fonseca 2012): DH model of Table 1,
  closed-form inverse kinematics with all four branches, damped-least-squares numerical
  inverse, and dynamics from *estimated* masses (the paper gives none; the YAML marks
  every value ASSUMPTION).

Both are serial, so the non-minimal coordinates are the joints themselves: rho = q,
m = n, S = J_A^{-1}, S_dot = d/dt J_A^{-1} = -J_A^{-1} J_A_dot J_A^{-1}, and M, C, g are
the joint-space Lagrangian terms.  The pose-space terms are Ms = S^T M S,
Cs = S^T (M S_dot + C S), gs = S^T g (:func:`robot_models.projection.project`).
Derivations and the errata of both papers are in ``docs/SERIAL_ARMS.md``.

What is where:

* :mod:`.common` - the status codes, the configuration helpers, damped least squares
  and ``_SerialBase``, the Python-side API both arms share;
* :mod:`.serial2r` and :mod:`.teachbot` - one subpackage per arm, each with
  ``parameters``, ``kinematics``, ``dynamics``, ``kernels`` (the layout-contract state
  kernels) and ``model``;
* :mod:`.closed_chain` - the closed phase of the 2-DOF arm (:class:`ClosedChain`);
* :mod:`.grasp` - the grasp task simulation (:class:`GraspTask`, :func:`simulate_grasp`);
* :mod:`.plotting` - the grasp plot (:func:`plot_grasp`, matplotlib).
"""
from .closed_chain import ClosedChain
from .common import damped_least_squares
from .grasp import GraspRecord, GraspTask, simulate_grasp
from .plotting import plot_grasp
from .serial2r import Serial2R, Serial2RParams
from .teachbot import Teachbot, TeachbotParams

__all__ = ["ClosedChain", "GraspRecord", "GraspTask", "Serial2R", "Serial2RParams", "Teachbot", "TeachbotParams",
           "damped_least_squares", "plot_grasp", "simulate_grasp"]
