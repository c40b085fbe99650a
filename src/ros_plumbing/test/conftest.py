"""Fixtures of the ros_plumbing tests."""
import pytest


@pytest.fixture
def node():
    """An rclpy node in /fivebar, in a context of its own test (rclpy imported only here:
    the ROS-free tests of this folder run without it)."""
    import rclpy
    from rclpy.node import Node
    rclpy.init()
    n = Node("plumbing_test", namespace="/fivebar")
    yield n
    n.destroy_node()
    rclpy.try_shutdown()
