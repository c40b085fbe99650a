"""The colcon layout: `colcon build` of the workspace installs every documented
`ros2 run` executable under install/<pkg>/lib/<pkg>/, the ament index marks every
package, and each node executable starts from the install and exits 0 on SIGINT."""
import glob
import os
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
PACKAGES = ["robot_models", "ros_plumbing", "pose_control", "hw_bridge", "stack_bringup", "fivebar_control",
            "hexapod_control"]
# the executables the README documents, per package
EXECUTABLES = {
    "robot_models": ["simulate"],
    "pose_control": ["trajectory", "forward_kinematics", "controller"],
    "stack_bringup": ["bringup", "record", "report"],
    "hw_bridge": ["bridge", "sim_device"],
    "fivebar_control": ["trajectory", "forward_kinematics", "controller", "bridge", "sim_device", "bringup"],
    "hexapod_control": ["trajectory", "forward_kinematics", "controller", "bridge", "sim_device", "bringup"],
}
NODES = ["trajectory", "forward_kinematics", "controller", "bridge"]

pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def install(tmp_path_factory):
    colcon = shutil.which("colcon") or str(Path(sys.executable).parent / "colcon")
    if not os.path.exists(colcon):
        pytest.fail("colcon is not installed (requirements.txt installs colcon-common-extensions)")
    base = tmp_path_factory.mktemp("ws")
    env = dict(os.environ)
    env["PATH"] = f"{Path(sys.executable).parent}:{env['PATH']}"
    proc = subprocess.run([colcon, "--log-base", str(base / "log"), "build", "--base-paths", str(ROOT / "src"),
                           "--build-base", str(base / "build"), "--install-base", str(base / "install")],
                          cwd=base, capture_output=True, text=True, timeout=600, env=env)
    assert proc.returncode == 0, proc.stdout[-3000:] + proc.stderr[-3000:]
    return base / "install"


def test_every_package_is_in_the_ament_index(install):
    for pkg in PACKAGES:
        marker = install / pkg / "share" / "ament_index" / "resource_index" / "packages" / pkg
        assert marker.is_file(), f"{pkg} is not marked in the ament index (built as plain Python?)"
        assert (install / pkg / "share" / pkg / "package.xml").is_file()


def test_documented_executables_exist(install):
    for pkg, exes in EXECUTABLES.items():
        for exe in exes:
            path = install / pkg / "lib" / pkg / exe
            assert path.is_file() and os.access(path, os.X_OK), f"missing ros2 run {pkg} {exe}"
    for pkg in ("fivebar_control", "hexapod_control"):
        assert (install / pkg / "share" / pkg / "launch" / "sim.launch.py").is_file()
        assert (install / pkg / "share" / pkg / "launch" / "hardware.launch.py").is_file()
        assert (install / pkg / "share" / pkg / "launch" / "view.launch.py").is_file()
        robot = pkg.split("_")[0]
        assert (install / pkg / "share" / pkg / "urdf" / f"{robot}.urdf").is_file()
        assert (install / pkg / "share" / pkg / "rviz" / f"{robot}.rviz").is_file()
        assert list((install / pkg / "share" / pkg / "config").glob("*.yaml"))
    assert list((install / "robot_models").rglob("robots/fivebar.yaml"))


def _install_env(install):
    env = dict(os.environ)
    env.pop("PYTHONPATH", None)
    sites = glob.glob(str(install / "*" / "lib" / "python3*" / "site-packages"))
    env["PYTHONPATH"] = ":".join(sites)
    env["AMENT_PREFIX_PATH"] = ":".join(str(install / p) for p in PACKAGES)
    env["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    env["ROS_DOMAIN_ID"] = str(150 + os.getpid() % 50)
    return env


def _run_then_sigint(cmd, env, seconds=6.0):
    """(alive after ``seconds``, exit code after SIGINT, output) of an executable."""
    proc = subprocess.Popen(cmd, env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    time.sleep(seconds)
    alive = proc.poll() is None
    proc.send_signal(signal.SIGINT)
    try:
        out, _ = proc.communicate(timeout=20)
    except subprocess.TimeoutExpired:
        proc.kill()
        out, _ = proc.communicate()
    return alive, proc.returncode, out


@pytest.mark.parametrize("exe", NODES)
def test_node_executables_start_from_the_install_and_stop_cleanly(install, exe):
    path = install / "fivebar_control" / "lib" / "fivebar_control" / exe
    alive, code, out = _run_then_sigint([str(path), "--ros-args", "-r", "__ns:=/colcon_test"], _install_env(install))
    assert alive, f"{exe} exited early:\n{out[-2000:]}"
    assert code == 0, f"{exe} exit code {code}:\n{out[-2000:]}"


def test_record_from_the_install_writes_a_bag_on_sigint(install, tmp_path):
    """`ros2 run stack_bringup record` from the install: the message definitions are found
    with the install's environment (AMENT_PREFIX_PATH of this workspace only), and SIGINT
    closes the file."""
    from mcap.reader import make_reader

    out = tmp_path / "empty.mcap"
    alive, code, log = _run_then_sigint([str(install / "stack_bringup" / "lib" / "stack_bringup" / "record"),
                                         "--ros-args", "-r", "__ns:=/colcon_test", "-p", f"output:={out}"],
                                        _install_env(install))
    assert alive and code == 0, log[-2000:]
    with open(out, "rb") as fh:
        summary = make_reader(fh).get_summary()
    topics = {c.topic for c in summary.channels.values()}
    assert {"/colcon_test/joint_states", "/colcon_test/controller_state", "/diagnostics"} <= topics
    assert all(s.data and s.encoding == "ros2msg" for s in summary.schemas.values())
