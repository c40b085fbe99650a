from setuptools import find_packages, setup

package_name = "hw_bridge"

setup(
    name=package_name,
    version="0.1.0",
    packages=find_packages(exclude=["test"]),
    data_files=[
        ("share/ament_index/resource_index/packages", [f"resource/{package_name}"]),
        (f"share/{package_name}", ["package.xml", f"{package_name}/hw_bridge.dbc"]),
    ],
    package_data={package_name: ["hw_bridge.dbc"]},
    install_requires=["setuptools"],
    zip_safe=False,
    maintainer="Pose-control maintainers",
    maintainer_email="maintainers@parallel-robots.example.org",
    description="Bridge between the ROS 2 control stack and the robot's DAQ and servo amplifiers over CAN (python-can), with an emulated DAQ + amplifiers + robot as the sim backend.",
    license="Apache-2.0",
    extras_require={"test": ["pytest", "pytest-timeout", "hypothesis"]},
    entry_points={"console_scripts": [
        "bridge = hw_bridge.bridge_node:main",
        "sim_device = hw_bridge.device_main:main",
    ]},
)
