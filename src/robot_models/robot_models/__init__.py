"""ROS-free models of the lab's robots: kinematics, dynamics, pose-space control, simulation.

What is where:

* one subpackage per robot - :mod:`.fivebar`, :mod:`.hexapod`, :mod:`.serial_arms`
  (``serial2r`` and ``teachbot``), each with its parameters, kinematics, dynamics,
  compiled state kernels and model class;
* :mod:`.control` - the compiled control laws and the pose-space controllers;
* :mod:`.simulation` - the plant, the compiled closed loop and the lab's signal chain;
* :mod:`.reports` - metrics, summaries and plots of runs;
* shared model infrastructure at the top level: :mod:`.base` (the robot-model
  interface), :mod:`.description` (robot YAML files in ``robots/`` and the registry of
  model classes), :mod:`.layout` (the state buffer of the kernels), :mod:`.projection`
  (projection and small linear algebra), :mod:`.friction`, :mod:`.integrators` (RK4),
  :mod:`.trajectories`, :mod:`.util` and :mod:`._jit`;
* :mod:`.simulate` - the in-process simulation CLI, ``python -m robot_models.simulate``.
"""
