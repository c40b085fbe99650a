import os
import subprocess
import sys

from setuptools import find_packages, setup
from setuptools.command.develop import develop
from setuptools.command.install import install

package_name = "stack_bringup"
HERE = os.path.dirname(os.path.abspath(__file__))


def warm_kernels():
    """After installing: compile the nodes' numba kernels into the installed packages'
    caches (stack_bringup.warm), so that a node's first start after a fresh build loads
    them instead of compiling for 10-75 s.  STACK_BRINGUP_WARM=0 skips it,
    STACK_BRINGUP_WARM=fivebar warms only that robot (comma-separated list); a failure
    only costs that time later, so it is reported and the build goes on."""
    which = os.environ.get("STACK_BRINGUP_WARM", "")
    if which == "0":
        print("stack_bringup: STACK_BRINGUP_WARM=0, the nodes compile their kernels at their first start")
        return
    env = dict(os.environ)
    env["PYTHONPATH"] = os.pathsep.join([HERE] + [p for p in env.get("PYTHONPATH", "").split(os.pathsep) if p])
    robots = [arg for r in which.split(",") if r.strip() for arg in ("--robot", r.strip())]
    code = subprocess.call([sys.executable, "-m", "stack_bringup.warm", *robots], env=env)
    if code != 0:
        print(f"stack_bringup: warming the kernels failed (exit code {code})", file=sys.stderr)


class InstallAndWarm(install):
    def run(self):
        super().run()
        warm_kernels()


class DevelopAndWarm(develop):
    def run(self):
        super().run()
        warm_kernels()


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
    cmdclass={"install": InstallAndWarm, "develop": DevelopAndWarm},
    entry_points={"console_scripts": [
        "bringup = stack_bringup.bringup:main",
        "warm = stack_bringup.warm:main",
        "record = stack_bringup.record:main",
        "report = stack_bringup.report:main",
    ]},
)
