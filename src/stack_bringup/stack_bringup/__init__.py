"""stack_bringup: the top of the stack, above ``pose_control`` and ``hw_bridge``.

* ``bringup``            - ``python -m stack_bringup.bringup``: the bridge and the three
                           pose_control nodes as separate processes, a recorded run, the report
* ``recorder``           - the in-process subscriber that records a run for the report
* ``launch_description`` - the ``ros2 launch`` description the robot packages' launch files use
* ``entry_points``       - ``for_robot(name)``: the console scripts of a robot package
"""
