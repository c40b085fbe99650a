"""The robot drawn as a ``visualization_msgs/MarkerArray`` on ``markers``, for RViz and
Foxglove without robot_state_publisher.

One marker per visual of the robot's kinematic tree (:mod:`pose_control.robot_view`, the
same shapes as the URDF: cylinders for the links, spheres for joints and the end
effector, boxes, the Hexapod's platform disc), posed by the tree's forward kinematics of
the latest ``configuration``, all in the tree's base frame (``frame_id`` = ``base_link``
unless set).  Published from a timer at ``markers_rate`` (<= 60 Hz), off the 1 kHz path:
the forward-kinematics node only hands the latest configuration over
(:meth:`MarkerPublisher.update`), the timer does the work.  The message is built once; each
tick rewrites the poses and the stamp (the configuration's sample stamp).
"""
from __future__ import annotations

import math

from geometry_msgs.msg import Vector3
from rclpy.qos import HistoryPolicy, QoSProfile, ReliabilityPolicy
from std_msgs.msg import ColorRGBA
from visualization_msgs.msg import Marker, MarkerArray

from ros_plumbing.messages import ns_to_stamp

from .robot_view import COLORS, RobotView

MAX_RATE_HZ = 60.0
_SHAPES = {"cylinder": Marker.CYLINDER, "box": Marker.CUBE, "sphere": Marker.SPHERE}


def quaternion(R) -> tuple[float, float, float, float]:
    """(x, y, z, w) of a rotation matrix (nested lists or an array; Shepperd's method, w >= 0)."""
    R = [list(row) for row in R]
    m00, m11, m22 = R[0][0], R[1][1], R[2][2]
    tr = m00 + m11 + m22
    if tr > 0:
        s = 2.0 * math.sqrt(1.0 + tr)
        q = ((R[2][1] - R[1][2]) / s, (R[0][2] - R[2][0]) / s, (R[1][0] - R[0][1]) / s, 0.25 * s)
    elif m00 > m11 and m00 > m22:
        s = 2.0 * math.sqrt(1.0 + m00 - m11 - m22)
        q = (0.25 * s, (R[0][1] + R[1][0]) / s, (R[0][2] + R[2][0]) / s, (R[2][1] - R[1][2]) / s)
    elif m11 > m22:
        s = 2.0 * math.sqrt(1.0 + m11 - m00 - m22)
        q = ((R[0][1] + R[1][0]) / s, 0.25 * s, (R[1][2] + R[2][1]) / s, (R[0][2] - R[2][0]) / s)
    else:
        s = 2.0 * math.sqrt(1.0 + m22 - m00 - m11)
        q = ((R[0][2] + R[2][0]) / s, (R[1][2] + R[2][1]) / s, 0.25 * s, (R[1][0] - R[0][1]) / s)
    return q if q[3] >= 0 else tuple(-x for x in q)


def scale_of(shape: str, size) -> tuple[float, float, float]:
    """A Marker's scale for a URDF primitive: diameters and the cylinder's length."""
    if shape == "cylinder":
        return (2 * size[0], 2 * size[0], size[1])
    if shape == "sphere":
        return (2 * size[0],) * 3
    return tuple(size)


class MarkerPublisher:
    """``markers`` of ``node`` at ``rate`` Hz (0: off) from the configurations given to
    :meth:`update`."""

    def __init__(self, node, view: RobotView, rate: float, frame_id: str = ""):
        self.view = view
        self.frame_id = frame_id or view.base
        self.latest = None                      # (stamp_ns, values)
        self.published = 0
        self.pub = None
        if rate <= 0:
            return
        rate = min(float(rate), MAX_RATE_HZ)
        self.pub = node.create_publisher(MarkerArray, "markers", QoSProfile(
            history=HistoryPolicy.KEEP_LAST, depth=1, reliability=ReliabilityPolicy.RELIABLE))
        self.msg = MarkerArray()
        ns = view.name
        visuals = [v for vis in view.links.values() for v in vis]
        for i, v in enumerate(visuals):
            mk = Marker(ns=ns, id=i, type=_SHAPES[v.shape], action=Marker.ADD)
            mk.header.frame_id = self.frame_id
            mk.scale = Vector3(**dict(zip("xyz", map(float, scale_of(v.shape, v.size)))))
            mk.color = ColorRGBA(**dict(zip("rgba", map(float, COLORS[v.color]))))
            mk.frame_locked = False
            self.msg.markers.append(mk)
        self.timer = node.create_timer(1.0 / rate, self.publish)

    def update(self, stamp_ns: int, values) -> None:
        """The latest configuration (all of ``view.configuration_names``); nothing else happens here."""
        self.latest = (stamp_ns, values)

    def publish(self) -> None:
        if self.latest is None or self.pub is None:
            return
        stamp_ns, values = self.latest
        stamp = ns_to_stamp(stamp_ns)
        poses = self.view.visual_poses(self.view.frames(values))
        for mk, (_, T) in zip(self.msg.markers, poses):
            mk.header.stamp = stamp
            p, o = mk.pose.position, mk.pose.orientation
            p.x, p.y, p.z = T[:3, 3].tolist()
            o.x, o.y, o.z, o.w = quaternion(T[:3, :3].tolist())
        self.pub.publish(self.msg)
        self.published += 1
