# ROS 2 parameters of the five-bar stack (ros2 launch fivebar_control sim.launch.py).
# The robot itself (geometry, inertia, friction, actuators, gains of every law, the
# thesis trajectory) is described once in robot_models/robots/fivebar.yaml; these are
# only the nodes' settings.  Any gain can be overridden here, e.g. gains.kp: [600., 600.].
/**:
  ros__parameters:
    robot: fivebar
    mode: realtime              # realtime | lockstep (sim backend only)

/fivebar/controller:
  ros__parameters:
    # no 'controller' here: a node-specific entry would win over the launch argument
    # controller:=... (written for /**); the launch argument's default, computed_torque,
    # and the node's own default decide
    apply_effort_limit: true

/fivebar/trajectory:
  ros__parameters:
    # goals at run time (topic goal, service hold): their speed and acceleration limits are
    # motion_limits of the robot description, robot_models/robots/fivebar.yaml
    max_start_error: 0.005      # m
