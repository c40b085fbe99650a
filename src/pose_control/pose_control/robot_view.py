"""What a robot looks like: one kinematic tree per robot, built from its description, that
gives both its URDF (robot_state_publisher + RViz) and the markers the forward-kinematics
node publishes (:mod:`pose_control.markers`).  ROS-free (numpy and the robot model only).

A parallel robot's closed chains are cut open, the usual way: the tree is spanning, and
each closed loop is cut at one joint, whose two sides are two frames of the tree that
coincide on the real mechanism (:attr:`RobotView.cut_loops`).

* five-bar: the two legs from the motors A1, A2; the loop cut at the revolute joint at the
  end effector P, between link2 (frame ``end_effector``) and link4 (frame ``link4_tip``);
* Hexapod: rail -> carriage (prismatic ``q0``..``q5``) -> U joint (tilt ``phi1``..``phi3``
  about the rail, the second carriage of a rail mimicking it; swing of the leg in its
  triangle, ``leg0_swing``, ``leg2_swing``, ``leg4_swing``, the second leg mimicking it with
  the opposite sign) -> leg; the platform hangs from leg 0 through its S joint (``s1_x``,
  ``s1_y``, ``s1_z``); the five other S joints are the cuts (``leg{j}_tip`` against
  ``platform_s{i}``).

The joints of the tree that are not mimic or fixed are :attr:`RobotView.configuration_names`:
the model's ``joint_names + passive_names`` (rho), and for the Hexapod the six angles above,
which rho does not contain and the tree needs (:meth:`RobotView.extra`).  The
forward-kinematics node publishes all of them on ``configuration``.

Regenerate the URDF files installed with the robot packages (a test checks they are up to
date)::

    python -m pose_control.robot_view --robot fivebar --out src/fivebar_control/urdf/fivebar.urdf
    python -m pose_control.robot_view --robot hexapod --out src/hexapod_control/urdf/hexapod.urdf
"""
from __future__ import annotations

import argparse
import math
import sys
from dataclasses import dataclass, field

import numpy as np

#: name -> rgba
COLORS = {"base": (0.35, 0.35, 0.4, 1.0), "link": (0.85, 0.45, 0.1, 1.0), "link2": (0.2, 0.5, 0.85, 1.0),
          "joint": (0.15, 0.15, 0.15, 1.0), "effector": (0.85, 0.1, 0.1, 1.0), "platform": (0.6, 0.6, 0.65, 0.9)}


@dataclass
class Visual:
    """A primitive in its link's frame: ``cylinder`` (radius, length; along its z),
    ``box`` (x, y, z), ``sphere`` (radius,)."""
    shape: str
    size: tuple
    xyz: tuple = (0.0, 0.0, 0.0)
    rpy: tuple = (0.0, 0.0, 0.0)
    color: str = "link"


@dataclass
class Joint:
    name: str
    type: str                       # revolute | continuous | prismatic | fixed
    parent: str
    child: str
    xyz: tuple = (0.0, 0.0, 0.0)
    rpy: tuple = (0.0, 0.0, 0.0)
    axis: tuple = (0.0, 0.0, 1.0)
    limit: tuple | None = None      # (lower, upper) of revolute / prismatic joints
    mimic: tuple | None = None      # (joint, multiplier)


@dataclass
class RobotView:
    name: str
    base: str
    end_effector: str
    links: dict                      # name -> list[Visual]
    joints: list                     # in tree order (parents first)
    cut_loops: list                  # (frame, frame, what the cut joint is)
    configuration_names: tuple
    extra: object = field(repr=False, default=None)   # (rho, chi, rho_dot, chi_dot) -> (values, rates)

    # ------------------------------------------------------------------ poses
    def frames(self, values) -> dict[str, np.ndarray]:
        """4x4 pose (in the base frame) of every link for joint values (a mapping name ->
        value, or a sequence in :attr:`configuration_names` order)."""
        if not isinstance(values, dict):
            values = dict(zip(self.configuration_names, values))
        out = {self.base: np.eye(4)}
        vals = dict(values)
        for j, origin in zip(self.joints, self._origins()):
            q = 0.0
            if j.mimic is not None:
                q = vals[j.mimic[0]] * j.mimic[1]
            elif j.type != "fixed":
                q = vals[j.name]
            vals[j.name] = q
            T = out[j.parent] @ origin
            out[j.child] = T if j.type == "fixed" else T @ _motion(j, q)
        return out

    def visual_poses(self, frames: dict) -> list[tuple[Visual, np.ndarray]]:
        """(visual, its 4x4 pose) of every visual, for the frames of :meth:`frames`."""
        return [(v, frames[link] @ origin) for link, v, origin in self._visual_origins()]

    def _origins(self) -> list[np.ndarray]:
        """The joints' fixed transforms, computed once (the markers pose the tree at 20 Hz)."""
        cached = self.__dict__.get("_joint_origins")
        if cached is None:
            cached = self._joint_origins = [_origin(j.xyz, j.rpy) for j in self.joints]
        return cached

    def _visual_origins(self) -> list[tuple[str, Visual, np.ndarray]]:
        cached = self.__dict__.get("_vis_origins")
        if cached is None:
            cached = self._vis_origins = [(link, v, _origin(v.xyz, v.rpy)) for link, vis in self.links.items()
                                          for v in vis]
        return cached

    # ------------------------------------------------------------------- URDF
    def urdf(self) -> str:
        f = _fmt
        lines = ['<?xml version="1.0"?>',
                 f"<!-- {self.name}: generated by pose_control.robot_view from the robot description",
                 f"     (robot_models/robots/{self.name}.yaml); do not edit, regenerate (see that module).",
                 "     Closed loops, each cut at one joint (the two frames coincide on the mechanism):"]
        lines += [f"       {a} = {b}: {what}" for a, b, what in self.cut_loops]
        lines += [f"     Joint values: the configuration topic of the forward_kinematics node ({len(self.configuration_names)}"
                  " joints). -->", f'<robot name="{self.name}">']
        for name, rgba in COLORS.items():
            lines.append(f'  <material name="{name}"><color rgba="{f(rgba)}"/></material>')
        for link, visuals in self.links.items():
            if not visuals:
                lines.append(f'  <link name="{link}"/>')
                continue
            lines.append(f'  <link name="{link}">')
            for v in visuals:
                if v.shape == "cylinder":
                    geom = f'<cylinder radius="{f(v.size[0])}" length="{f(v.size[1])}"/>'
                elif v.shape == "box":
                    geom = f'<box size="{f(v.size)}"/>'
                else:
                    geom = f'<sphere radius="{f(v.size[0])}"/>'
                lines += ["    <visual>", f'      <origin xyz="{f(v.xyz)}" rpy="{f(v.rpy)}"/>',
                          f"      <geometry>{geom}</geometry>", f'      <material name="{v.color}"/>', "    </visual>"]
            lines.append("  </link>")
        for j in self.joints:
            lines.append(f'  <joint name="{j.name}" type="{j.type}">')
            lines.append(f'    <parent link="{j.parent}"/><child link="{j.child}"/>')
            lines.append(f'    <origin xyz="{f(j.xyz)}" rpy="{f(j.rpy)}"/>')
            if j.type != "fixed":
                lines.append(f'    <axis xyz="{f(j.axis)}"/>')
            if j.limit is not None:
                lines.append(f'    <limit lower="{f(j.limit[0])}" upper="{f(j.limit[1])}" effort="0" velocity="0"/>')
            if j.mimic is not None:
                lines.append(f'    <mimic joint="{j.mimic[0]}" multiplier="{f(j.mimic[1])}" offset="0"/>')
            lines.append("  </joint>")
        lines.append("</robot>")
        return "\n".join(lines) + "\n"


# ------------------------------------------------------------------- helpers
def _fmt(v) -> str:
    if isinstance(v, (tuple, list, np.ndarray)):
        return " ".join(_fmt(x) for x in v)
    x = float(v)
    # 12 significant digits: the file does not depend on the last bits of the arithmetic
    return "0" if abs(x) < 1e-15 else f"{x:.12g}"


def rot_x(a):
    c, s = math.cos(a), math.sin(a)
    return np.array([[1.0, 0, 0], [0, c, -s], [0, s, c]])


def rot_y(a):
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, 0, s], [0, 1.0, 0], [-s, 0, c]])


def rot_z(a):
    c, s = math.cos(a), math.sin(a)
    return np.array([[c, -s, 0], [s, c, 0], [0, 0, 1.0]])


def rpy_matrix(rpy) -> np.ndarray:
    """URDF's rpy: fixed-axis roll about x, then pitch about y, then yaw about z."""
    return rot_z(rpy[2]) @ rot_y(rpy[1]) @ rot_x(rpy[0])


def matrix_rpy(R) -> tuple:
    pitch = math.atan2(-R[2, 0], math.hypot(R[0, 0], R[1, 0]))
    return (math.atan2(R[2, 1], R[2, 2]), pitch, math.atan2(R[1, 0], R[0, 0]))


def _origin(xyz, rpy) -> np.ndarray:
    T = np.eye(4)
    T[:3, :3] = rpy_matrix(rpy)
    T[:3, 3] = xyz
    return T


_AXES = {(1.0, 0.0, 0.0): (1, 2), (0.0, 1.0, 0.0): (2, 0), (0.0, 0.0, 1.0): (0, 1)}


def _motion(j: Joint, q: float) -> np.ndarray:
    T = np.eye(4)
    axis = np.asarray(j.axis, dtype=float)
    plane = _AXES.get(tuple(float(a) for a in j.axis))
    if j.type in ("revolute", "continuous") and plane is not None:
        a, b = plane                         # rotation about a coordinate axis: the plane it turns
        c, s = math.cos(q), math.sin(q)
        T[a, a], T[a, b], T[b, a], T[b, b] = c, -s, s, c
    elif j.type in ("revolute", "continuous"):
        x, y, z = axis
        c, s, C = math.cos(q), math.sin(q), 1.0 - math.cos(q)
        T[:3, :3] = [[c + x * x * C, x * y * C - z * s, x * z * C + y * s],
                     [y * x * C + z * s, c + y * y * C, y * z * C - x * s],
                     [z * x * C - y * s, z * y * C + x * s, c + z * z * C]]
    elif j.type == "prismatic":
        T[:3, 3] = axis * q
    return T


def _segment(a, b, radius, color="link") -> Visual:
    """A cylinder from point a to point b (link coordinates)."""
    a, b = np.asarray(a, float), np.asarray(b, float)
    d = b - a
    length = float(np.linalg.norm(d))
    z = d / length
    # rotation taking the cylinder's z axis to d: yaw about z, then pitch about y
    pitch = math.atan2(math.hypot(z[0], z[1]), z[2])
    yaw = math.atan2(z[1], z[0])
    return Visual("cylinder", (radius, length), tuple((a + b) / 2), (0.0, pitch, yaw), color)


def _zyx(chi_angles) -> np.ndarray:
    lam, mu, nu = chi_angles
    return rot_z(lam) @ rot_y(mu) @ rot_x(nu)


# -------------------------------------------------------------------- robots
def _fivebar(desc) -> RobotView:
    m = desc.model
    p = m.params
    l0, l1, l2, l3, l4 = p.l0, p.l1, p.l2, p.l3, p.l4
    lo, hi = desc.joint_limits if desc.joint_limits is not None else ((-math.pi,) * 2, (math.pi,) * 2)
    r = 0.006
    links = {
        "base_link": [Visual("box", (2 * l0 + 0.04, 0.03, 0.01), (0.0, 0.0, -0.012), color="base"),
                      Visual("cylinder", (0.012, 0.012), (-l0, 0.0, -0.006), color="joint"),
                      Visual("cylinder", (0.012, 0.012), (l0, 0.0, -0.006), color="joint")],
        "link1": [_segment((0, 0, 0), (l1, 0, 0), r)], "link2": [_segment((0, 0, 0.008), (l2, 0, 0.008), r, "link2")],
        "end_effector": [Visual("sphere", (0.009,), color="effector")],
        "link3": [_segment((0, 0, 0), (l3, 0, 0), r)], "link4": [_segment((0, 0, 0.016), (l4, 0, 0.016), r, "link2")],
        "link4_tip": [],
    }
    joints = [
        Joint("q1", "revolute", "base_link", "link1", (-l0, 0.0, 0.0), limit=(float(lo[0]), float(hi[0]))),
        Joint("beta1", "continuous", "link1", "link2", (l1, 0.0, 0.0)),
        Joint("end_effector_joint", "fixed", "link2", "end_effector", (l2, 0.0, 0.0)),
        Joint("q2", "revolute", "base_link", "link3", (l0, 0.0, 0.0), limit=(float(lo[1]), float(hi[1]))),
        Joint("beta2", "continuous", "link3", "link4", (l3, 0.0, 0.0)),
        Joint("link4_tip_joint", "fixed", "link4", "link4_tip", (l4, 0.0, 0.0)),
    ]
    names = tuple(m.joint_names) + tuple(m.passive_names)
    return RobotView("fivebar", "base_link", "end_effector", links, joints,
                     [("end_effector", "link4_tip", "the revolute joint at the end effector P (link2 - link4)")],
                     names, extra=lambda rho, chi, rho_dot, chi_dot: (np.zeros(0), np.zeros(0)))


class _HexapodExtra:
    """The Hexapod's visualisation joints from (rho, chi) and their rates from (rho_dot, chi_dot):
    the swing of legs 0, 2, 4 in their triangles (minus asin(qbar_i / 2L), the U joint's
    second axis) and the S joint of leg 0 (x-y-z angles of the platform against the leg)."""

    def __init__(self, L, R_rail1, R0):
        self.L, self.R_rail1, self.R0 = float(L), R_rail1, R0
        self.x1 = R_rail1[:, 0]

    def __call__(self, rho, chi, rho_dot, chi_dot):
        L = self.L
        q, phi = np.asarray(rho[:6]), np.asarray(rho[6:9])
        qd, phid = np.asarray(rho_dot[:6]), np.asarray(rho_dot[6:9])
        qbar = q[0::2] + q[1::2]
        s = qbar / (2 * L)
        swing = -np.arcsin(s)
        swing_rate = -(qd[0::2] + qd[1::2]) / (2 * L * np.sqrt(1.0 - s * s))
        # leg 0 and the platform
        Rc = self.R_rail1 @ rot_x(phi[0])
        Rl = Rc @ rot_z(swing[0])
        lam, mu, nu = chi[3:6]
        Rp = _zyx(chi[3:6])
        A = (Rl @ self.R0).T @ Rp                     # = Rx(a) Ry(b) Rz(c)
        b = math.asin(max(-1.0, min(1.0, A[0, 2])))
        a = math.atan2(-A[1, 2], A[2, 2])
        c = math.atan2(-A[0, 1], A[0, 0])
        # angular velocities (base frame): the platform's from the ZYX rates, the leg's from
        # the tilt about the rail and the swing about the triangle's normal
        ld, md, nd = chi_dot[3:6]
        w_p = ld * np.array([0, 0, 1.0]) + md * (rot_z(lam) @ [0, 1.0, 0]) + nd * (rot_z(lam) @ rot_y(mu) @ [1.0, 0, 0])
        w_l = phid[0] * self.x1 + swing_rate[0] * Rc[:, 2]
        w = (Rl @ self.R0).T @ (w_p - w_l)            # relative, in the S joint's base axes
        M = np.column_stack([[1.0, 0, 0], rot_x(a) @ [0, 1.0, 0], rot_x(a) @ rot_y(b) @ [0, 0, 1.0]])
        rates = np.linalg.solve(M, w)
        return (np.array([swing[0], swing[1], swing[2], a, b, c]),
                np.array([swing_rate[0], swing_rate[1], swing_rate[2], *rates]))


def _hexapod(desc) -> RobotView:
    m = desc.model
    p = m.params
    L = p.L
    home = m.forward_kinematics(m.home())
    if not home.success:
        raise ValueError(f"hexapod home: {home.reason}")
    rho0 = home.rho
    chi0 = m.pose_of(rho0)
    bodies = {b["name"]: b for b in m.body_frames(rho0)}
    R_F, r_F = _zyx(chi0[3:6]), chi0[:3]
    P_F = (m.platform_points(chi0) - r_F) @ R_F                  # rows: P_i in platform axes
    lo, hi = desc.joint_limits if desc.joint_limits is not None else ((0.0,) * 6, (2 * L,) * 6)
    links = {"base_link": []}
    joints = []
    for i in range(3):
        a, b = bodies[f"carriage{2 * i}"], bodies[f"carriage{2 * i + 1}"]
        R_T = a["R"]
        B = 0.5 * (a["com"] + b["com"])                          # the rail's mid point (equal q at home)
        X = R_T[:, 0]
        links["base_link"].append(_segment(B - 0.5 * p.L_B * X, B + 0.5 * p.L_B * X, 0.008, "base"))
        yaw = math.atan2(R_T[1, 0], R_T[0, 0])
        for j, sgn in ((2 * i, -1.0), (2 * i + 1, 1.0)):
            links[f"carriage{j}"] = [Visual("box", (0.05, 0.04, 0.03), (0.0, 0.0, -0.015), color="joint")]
            links[f"ucross{j}"] = [Visual("sphere", (0.012,), color="joint")]
            links[f"leg{j}"] = [_segment((0, 0, 0), (0, L, 0), 0.006, "link" if sgn < 0 else "link2")]
            links[f"leg{j}_tip"] = []
            joints.append(Joint(f"q{j}", "prismatic", "base_link", f"carriage{j}", tuple(B), (0.0, 0.0, yaw),
                                (sgn, 0.0, 0.0), limit=(float(lo[j]), float(hi[j]))))
            tilt = Joint(f"phi{i + 1}", "continuous", f"carriage{j}", f"ucross{j}", axis=(1.0, 0.0, 0.0))
            swing = Joint(f"leg{j}_swing", "continuous", f"ucross{j}", f"leg{j}", axis=(0.0, 0.0, 1.0))
            if sgn > 0:       # the second carriage of the rail: the same tilt, the mirrored swing
                tilt.name, tilt.mimic = f"ucross{j}_phi{i + 1}", (f"phi{i + 1}", 1.0)
                swing.mimic = (f"leg{j - 1}_swing", -1.0)
            joints += [tilt, swing, Joint(f"leg{j}_tip_joint", "fixed", f"leg{j}", f"leg{j}_tip", (0.0, L, 0.0))]
    # the platform on leg 0's S joint.  Its fixed mount turns the joint's axes 0.5 rad about y
    # away from the platform's at home: the angles are then (0, 0.5, 0) there, far from the
    # x-y-z angles' singularity (y = +-90 deg), and so is the mount's own rpy
    R_leg0 = bodies["leg0"]["R"]
    R0 = R_leg0.T @ R_F @ rot_y(-_S_MOUNT_Y)
    joints += [Joint("s1_mount", "fixed", "leg0_tip", "s1_base", rpy=matrix_rpy(R0)),
               Joint("s1_x", "continuous", "s1_base", "s1_link_x", axis=(1.0, 0.0, 0.0)),
               Joint("s1_y", "continuous", "s1_link_x", "s1_link_y", axis=(0.0, 1.0, 0.0)),
               Joint("s1_z", "continuous", "s1_link_y", "s1_link", axis=(0.0, 0.0, 1.0)),
               Joint("platform_joint", "fixed", "s1_link", "platform", tuple(-P_F[0]))]
    for link in ("s1_base", "s1_link_x", "s1_link_y", "s1_link"):
        links[link] = []
    radius = p.L_P / math.sqrt(3.0)
    links["platform"] = [Visual("cylinder", (radius + 0.03, 0.01), (0.0, 0.0, -0.005), color="platform"),
                         Visual("sphere", (0.012,), color="effector")]
    for i in range(3):
        links["platform"].append(_segment(P_F[i], (P_F[i][0], P_F[i][1], -0.01), 0.006, "platform"))
        links[f"platform_s{i + 1}"] = [Visual("sphere", (0.012,), color="joint")]
        joints.append(Joint(f"platform_s{i + 1}_joint", "fixed", "platform", f"platform_s{i + 1}", tuple(P_F[i])))
    cuts = [(f"leg{j}_tip", f"platform_s{j // 2 + 1}", f"the S joint of leg {j} at P{j // 2 + 1}") for j in range(1, 6)]
    extra = ("leg0_swing", "leg2_swing", "leg4_swing", "s1_x", "s1_y", "s1_z")
    names = tuple(m.joint_names) + tuple(m.passive_names) + extra
    return RobotView("hexapod", "base_link", "platform", links, joints, cuts, names,
                     extra=_HexapodExtra(L, bodies["carriage0"]["R"], R0))


BUILDERS = {"fivebar": _fivebar, "hexapod": _hexapod}
#: the S joint's y angle at the Hexapod's home (see _hexapod)
_S_MOUNT_Y = 0.5


def view_for(desc) -> RobotView:
    """The kinematic tree of a robot description (``robot_models.description``)."""
    try:
        return BUILDERS[desc.name](desc)
    except KeyError:
        raise ValueError(f"no robot view for {desc.name!r} (known: {sorted(BUILDERS)})") from None


def main(argv=None) -> int:
    from robot_models.description import load_description

    ap = argparse.ArgumentParser(prog="robot_view", description="Write a robot's URDF (see the module docstring).")
    ap.add_argument("--robot", required=True, choices=sorted(BUILDERS))
    ap.add_argument("--out", default="-", help="file to write ('-': standard output)")
    args = ap.parse_args(argv)
    text = view_for(load_description(args.robot)).urdf()
    if args.out == "-":
        sys.stdout.write(text)
    else:
        with open(args.out, "w", encoding="utf-8") as fh:
            fh.write(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
