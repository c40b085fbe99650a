from setuptools import find_packages, setup

package_name = "robot_models"

setup(
    name=package_name,
    version="0.1.0",
    packages=find_packages(exclude=["test"]),
    package_data={package_name: ["robots/*.yaml"]},
    data_files=[
        ("share/ament_index/resource_index/packages", [f"resource/{package_name}"]),
        (f"share/{package_name}", ["package.xml"]),
    ],
    install_requires=["setuptools"],
    zip_safe=False,
    maintainer="Pose-control maintainers",
    maintainer_email="maintainers@parallel-robots.example.org",
    description="ROS-free models of the lab's robots: kinematics, dynamics, pose-space control, simulation.",
    license="Apache-2.0",
    extras_require={"test": ["pytest", "hypothesis", "roboticstoolbox-python"]},
    entry_points={"console_scripts": [
        "simulate = robot_models.simulate:main",
    ]},
)
