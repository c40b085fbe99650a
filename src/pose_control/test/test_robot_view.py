"""The robots' URDF files against the project's kinematics, read with an independent library
(yourdfpy): along each robot's thesis trajectory, with rho as the forward-kinematics node
computes it, every cut loop closes and the end-effector frame is chi.  The committed files
are the generator's output."""
from pathlib import Path

import numpy as np
import pytest

from robot_models.description import load_description
from robot_models.trajectories import make_trajectory

from pose_control.robot_view import rot_x, rot_y, rot_z, view_for

yourdfpy = pytest.importorskip("yourdfpy")
ROOT = Path(__file__).resolve().parents[3]
FILES = {"fivebar": ROOT / "src/fivebar_control/urdf/fivebar.urdf",
         "hexapod": ROOT / "src/hexapod_control/urdf/hexapod.urdf"}


def states_along_the_trajectory(desc, count):
    """(rho, chi, rho_dot, chi_dot) of the model along its trajectory: q, q_dot from the inverse
    kinematics of chi_d, chi_dot_d, then the state as the forward-kinematics node computes it
    from them."""
    m = desc.model
    traj = make_trajectory(desc.trajectory, m.n)
    out, rho = [], None
    for t in np.linspace(0.0, traj.duration, count):
        chi_d, chi_dot_d, _ = traj.sample(t)
        ref = m.state_from_pose(chi_d, chi_dot_d)             # inverse kinematics, positions and rates
        assert ref.ok, ref.reason
        st = m.state_from_joints(ref.rho[:m.n], ref.rho_dot[:m.n], guess=rho)
        assert st.ok, st.reason
        rho = st.rho.copy()
        out.append((st.rho.copy(), st.chi.copy(), st.rho_dot.copy(), st.chi_dot.copy()))
    return out


@pytest.mark.parametrize("robot", sorted(FILES))
def test_committed_urdf_is_the_generators_output(robot):
    expected = view_for(load_description(robot)).urdf()
    assert FILES[robot].read_text() == expected, (
        f"{FILES[robot]} is out of date: python -m pose_control.robot_view --robot {robot} --out {FILES[robot]}")


@pytest.mark.parametrize("robot", sorted(FILES))
def test_urdf_loops_close_and_the_end_effector_is_chi(robot):
    desc = load_description(robot)
    m = desc.model
    view = view_for(desc)
    urdf = yourdfpy.URDF.load(str(FILES[robot]), load_meshes=False, build_collision_scene_graph=False)
    # the URDF's free joints are the configuration topic's joints: rho, then the extra ones
    assert set(urdf.actuated_joint_names) == set(view.configuration_names)
    assert view.configuration_names[:m.m] == tuple(m.joint_names) + tuple(m.passive_names)
    assert len(view.cut_loops) == {"fivebar": 1, "hexapod": 5}[robot]
    worst = {"cut": 0.0, "position": 0.0, "rotation": 0.0, "own": 0.0}
    for rho, chi, rho_dot, chi_dot in states_along_the_trajectory(desc, 60):
        extra, _ = view.extra(rho, chi, rho_dot, chi_dot)
        values = dict(zip(view.configuration_names, np.concatenate([rho, extra])))
        urdf.update_cfg(values)
        for a, b, _ in view.cut_loops:
            worst["cut"] = max(worst["cut"], np.linalg.norm(urdf.get_transform(a)[:3, 3] - urdf.get_transform(b)[:3, 3]))
        T = urdf.get_transform(view.end_effector)
        if robot == "fivebar":
            worst["position"] = max(worst["position"], np.linalg.norm(T[:3, 3] - [chi[0], chi[1], 0.0]))
        else:
            R = rot_z(chi[3]) @ rot_y(chi[4]) @ rot_x(chi[5])
            worst["position"] = max(worst["position"], np.linalg.norm(T[:3, 3] - chi[:3]))
            worst["rotation"] = max(worst["rotation"], np.abs(T[:3, :3] - R).max())
        # the tree's own forward kinematics (the markers') is the URDF's
        worst["own"] = max(worst["own"], np.abs(view.frames(values)[view.end_effector] - T).max())
    print(robot, worst)
    assert worst["cut"] < 1e-9 and worst["position"] < 1e-9 and worst["rotation"] < 1e-9 and worst["own"] < 1e-9


def test_hexapod_extra_joint_rates_are_the_derivatives_of_their_values():
    desc = load_description("hexapod")
    view = view_for(desc)
    states = states_along_the_trajectory(desc, 400)
    traj_dt = make_trajectory(desc.trajectory, 6).duration / 399
    values = np.array([view.extra(*s)[0] for s in states])
    rates = np.array([view.extra(*s)[1] for s in states])
    central = (values[2:] - values[:-2]) / (2 * traj_dt)
    scale = np.abs(rates).max(axis=0) + 1e-6
    assert np.all(np.abs(central - rates[1:-1]).max(axis=0) < 0.02 * scale)
    # and not trivially zero: the legs and the S joint move along the trajectory
    assert np.all(np.abs(rates).max(axis=0) > 1e-3)


def test_hexapod_markers_are_the_platform_at_chi():
    """The markers' poses, from the tree, for one configuration (no spinning needed)."""
    import rclpy

    from pose_control.markers import MarkerPublisher, quaternion

    desc = load_description("hexapod")
    view = view_for(desc)
    rho, chi, rho_dot, chi_dot = states_along_the_trajectory(desc, 7)[3]
    extra, _ = view.extra(rho, chi, rho_dot, chi_dot)
    ctx = rclpy.Context()
    rclpy.init(context=ctx)
    try:
        node = rclpy.create_node("markers_probe", context=ctx)
        mp = MarkerPublisher(node, view, 20.0)
        mp.update(123_000_000, np.concatenate([rho, extra]))
        mp.publish()
        markers = mp.msg.markers
        node.destroy_node()
    finally:
        rclpy.shutdown(context=ctx)
    assert len(markers) == sum(len(v) for v in view.links.values()) and mp.published == 1
    R = rot_z(chi[3]) @ rot_y(chi[4]) @ rot_x(chi[5])
    # the platform's sphere marks F = chi's position; the disc is 5 mm under it, along z_F
    spheres = [mk for mk in markers if mk.type == mk.SPHERE and mk.color.r > 0.8]
    assert any(np.allclose([mk.pose.position.x, mk.pose.position.y, mk.pose.position.z], chi[:3], atol=1e-9)
               for mk in spheres)
    disc = next(mk for mk in markers if mk.type == mk.CYLINDER and mk.scale.z == pytest.approx(0.01))
    assert np.allclose([disc.pose.position.x, disc.pose.position.y, disc.pose.position.z],
                       chi[:3] - 0.005 * R[:, 2], atol=1e-9)
    q = disc.pose.orientation
    assert np.allclose([q.x, q.y, q.z, q.w], quaternion(R), atol=1e-9)
    for mk in markers:
        p, o = mk.pose.position, mk.pose.orientation
        assert np.all(np.isfinite([p.x, p.y, p.z])) and abs(o.x ** 2 + o.y ** 2 + o.z ** 2 + o.w ** 2 - 1) < 1e-12
        assert mk.header.frame_id == "base_link" and mk.header.stamp.nanosec == 123_000_000
