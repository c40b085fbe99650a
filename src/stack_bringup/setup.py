from setuptools import find_packages, setup

package_name = "stack_bringup"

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
    description="Bringup of the pose-space control stack: the nodes as separate processes, the MCAP "
                "recorder, the report of a recording, the launch description.",
    license="Apache-2.0",
    extras_require={"test": ["pytest"]},
    entry_points={"console_scripts": [
        "bringup = stack_bringup.bringup:main",
        "record = stack_bringup.record:main",
        "report = stack_bringup.report:main",
    ]},
)
