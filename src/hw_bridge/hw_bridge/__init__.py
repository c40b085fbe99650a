"""hw_bridge: the CAN bridge between the ROS 2 control stack and the DAQ (docs/PROTOCOL.md).

* ``hw_bridge.dbc``  - the one definition of every frame (package data)
* ``protocol``       - the DBC loaded with cantools, precompiled codecs, axis layouts, bus load
* ``transport``      - any python-can interface behind one thread-safe wrapper
* ``scalar_chain``   - the signal chain's per-sample arithmetic on Python numbers (the hot path)
* ``simlink``        - the in-process link between the bridge and the emulator (``sim.inline``)
* ``device``         - the emulated DAQ + amplifiers + robot (the ``sim`` backend)
* ``bridge``         - the ROS-free bridge core: states, command checks, the two timing modes
* ``bridge_node``    - the rclpy node (``ros2 run hw_bridge bridge``)
* ``device_main``    - the emulator as its own process (``ros2 run hw_bridge sim_device``)
* ``testing``        - stand-ins for tests and benchmarks

Below it: ``robot_models`` (the maths) and ``ros_plumbing`` (node main loop, CDR,
message layouts, scheduling, parameters).  Nothing here imports ``pose_control``.
"""
