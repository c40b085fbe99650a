# ROS 2 parameters of the Hexapod stack (ros2 launch hexapod_control sim.launch.py).
# The robot itself (geometry, inertia, friction, actuators, gains of every law, the
# thesis trajectory) is described once in robot_models/robots/hexapod.yaml; these are
# only the nodes' settings.  Any gain can be overridden here, e.g. gains.kp: [600., 600.].
/**:
  ros__parameters:
    robot: hexapod
    mode: realtime              # realtime | lockstep (sim backend only)

/hexapod/controller:
  ros__parameters:
    controller: computed_torque # pd pid pd_precompensation pd_plus pd_compensation computed_torque adaptive
    apply_effort_limit: true

/hexapod/trajectory:
  ros__parameters:
    max_start_error: 0.005      # m or rad
