from setuptools import find_packages, setup

package_name = "pose_control"

setup(
    name=package_name,
    version="0.1.0",
    packages=find_packages(exclude=["test"]),
    data_files=[
        ("share/ament_index/resource_index/packages", [f"resource/{package_name}"]),
        (f"share/{package_name}", ["package.xml"]),
    ],
    install_requires=["setuptools"],
    zip_safe=False,
    maintainer="Pose-control maintainers",
    maintainer_email="maintainers@parallel-robots.example.org",
    description="Robot-agnostic rclpy nodes of the pose-space control stack: trajectory, forward_kinematics, controller.",
    license="Apache-2.0",
    extras_require={"test": ["pytest"]},
    entry_points={"console_scripts": [
        "trajectory = pose_control.trajectory_node:main",
        "forward_kinematics = pose_control.forward_kinematics_node:main",
        "controller = pose_control.controller_node:main",
    ]},
)
