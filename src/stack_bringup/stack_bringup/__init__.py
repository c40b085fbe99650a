"""stack_bringup: the top of the stack, above ``pose_control`` and ``hw_bridge``.

* ``bringup``            - ``python -m stack_bringup.bringup``: the bridge and the three
                           pose_control nodes as separate processes, a recorded run (run.mcap),
                           the report from the recording
* ``record``             - ``ros2 run stack_bringup record``: the stack's topics into an MCAP file
* ``rosbag2_mcap``       - MCAP files as rosbag2 writes them, and reading them back
* ``recorder``           - the bringup's record node and the run's progress
* ``report``             - ``python -m stack_bringup.report RUN.mcap``: metrics, summary, plots
* ``launch_description`` - the ``ros2 launch`` description the robot packages' launch files use
* ``entry_points``       - ``for_robot(name)``: the console scripts of a robot package
"""
