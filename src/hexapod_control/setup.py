import os
from glob import glob

from setuptools import find_packages, setup

package_name = "hexapod_control"

setup(
    name=package_name,
    version="0.1.0",
    packages=find_packages(exclude=["test"]),
    data_files=[
        ("share/ament_index/resource_index/packages", [f"resource/{package_name}"]),
        (f"share/{package_name}", ["package.xml"]),
        (os.path.join("share", package_name, "config"), glob("config/*.yaml")),
        (os.path.join("share", package_name, "launch"), glob("launch/*.launch.py")),
        (os.path.join("share", package_name, "urdf"), glob("urdf/*.urdf")),
        (os.path.join("share", package_name, "rviz"), glob("rviz/*.rviz")),
    ],
    install_requires=["setuptools"],
    zip_safe=False,
    maintainer="Pose-control maintainers",
    maintainer_email="maintainers@parallel-robots.example.org",
    description="Bringup of the Quanser 6-3-PUS Hexapod: configuration, launch files and ros2 run entry points.",
    license="Apache-2.0",
    extras_require={"test": ["pytest"]},
    entry_points={"console_scripts": [
        f"{exe} = {package_name}:{exe}" for exe in
        ("trajectory", "forward_kinematics", "controller", "bridge", "sim_device", "bringup")
    ]},
)
