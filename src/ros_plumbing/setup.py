from setuptools import find_packages, setup

package_name = "ros_plumbing"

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
    description="The ROS 2 plumbing every node of the pose-space control stack shares: node main loop, CDR, "
                "message layouts, realtime scheduling, parameters, diagnostics.",
    license="Apache-2.0",
    extras_require={"test": ["pytest", "hypothesis"]},
)
