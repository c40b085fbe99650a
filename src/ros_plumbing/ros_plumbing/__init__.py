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
* ``trajectory_state`` - the layout of the trajectory's ``trajectory_state`` topic
* ``inputs``      - how old each input of a node is (stale inputs, logged once), and
                    whether the bridge applies the commands of a sample (``BridgeLink``)
* ``stop_signals``- SIGINT/SIGTERM as a stop request, installed before a node's imports

Depends only on rclpy, the message packages and ``robot_models``.
"""
