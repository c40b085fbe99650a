"""ros_plumbing: what every node of the stack shares, below ``pose_control`` and ``hw_bridge``.

* ``node_main``   - ``run(node_factory)``: executor choice, QoS of the 1 kHz streams,
                    SIGINT/SIGTERM -> clean stop, exit codes (2: bad configuration)
* ``parameters``  - parameter declaration with descriptions, ranges and choices;
                    the robot, mode and realtime_priority parameters
* ``diagnostics`` - ``/diagnostics`` statuses, throttled logging
* ``stats``       - rolling timing statistics (ROS-free)
* ``messages``    - the Float64MultiArray layouts and JointState helpers, input checks
* ``cdr``         - reading and writing the 1 kHz messages as CDR bytes
* ``rt``          - SCHED_FIFO scheduling of threads and processes (ROS-free)
* ``bridge_state``- the layout of the bridge's ``bridge_state`` topic (encode / decode)

Depends only on rclpy, the message packages and ``robot_models``.
"""
