"""The colcon layout: `colcon build` of the workspace installs every documented
`ros2 run` executable under install/<pkg>/lib/<pkg>/, the ament index marks every
package, and each node executable starts from the install and exits 0 on SIGINT.

The build also warms the numba kernels into the install tree (stack_bringup's setup.py
runs stack_bringup.warm; here for the five-bar only, STACK_BRINGUP_WARM=fivebar, to keep
the build short): a node started from the fresh install compiles nothing - it loads
every kernel from the install's cache (the bridge's plant integrator, a closure numba
cannot cache, excepted) - and nothing compiles after its start-up."""
import json
import os
import signal
import subprocess
import time

import pytest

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
def install(colcon_install):
    return colcon_install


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


def _start_then_sigint(cmd, env, log):
    """Run an installed executable until the end of its start-up (node_main logs "started
    in"; at most 120 s), one second more, then SIGINT: (alive then, exit code, output)."""
    with open(log, "w") as fh:
        proc = subprocess.Popen(cmd, env=env, stdout=fh, stderr=subprocess.STDOUT, text=True)
        t_end = time.monotonic() + 120
        while proc.poll() is None and "started in" not in log.read_text() and time.monotonic() < t_end:
            time.sleep(0.1)
        time.sleep(1.0)
        alive = proc.poll() is None
        proc.send_signal(signal.SIGINT)
        try:
            code = proc.wait(timeout=20)
        except subprocess.TimeoutExpired:
            proc.kill()
            code = proc.wait()
    return alive, code, log.read_text()


@pytest.mark.parametrize("exe", NODES)
def test_node_executables_start_from_the_install_without_compiling_and_stop_cleanly(install, exe, tmp_path,
                                                                                     bench_startup):
    path = install / "fivebar_control" / "lib" / "fivebar_control" / exe
    alive, code, out = _start_then_sigint([str(path), "--ros-args", "-r", "__ns:=/colcon_test"],
                                          bench_startup.install_env(install, 150 + os.getpid() % 10),
                                          tmp_path / f"{exe}.log")
    assert alive, f"{exe} exited early:\n{out[-2000:]}"
    assert code == 0, f"{exe} exit code {code}:\n{out[-2000:]}"
    stats = json.loads(next(line for line in out.splitlines() if line.startswith("process-stats: "))[15:])
    print(f"{exe}: started in {stats['start_up_s']} s from the fresh install, compiled {stats['jit_compiled']}")
    uncacheable = [n for n in stats["jit_compiled"] if not n.startswith("robot_models.integrators.rk4_system.")]
    assert uncacheable == [], f"{exe} compiled kernels at start-up that the build should have cached"
    assert stats["jit_compilations_after_start"] == 0, stats


def test_record_from_the_install_writes_a_bag_on_sigint(install, tmp_path, bench_startup):
    """`ros2 run stack_bringup record` from the install: the message definitions are found
    with the install's environment (AMENT_PREFIX_PATH of this workspace only), and SIGINT
    closes the file."""
    from mcap.reader import make_reader

    out = tmp_path / "empty.mcap"
    alive, code, log = _start_then_sigint([str(install / "stack_bringup" / "lib" / "stack_bringup" / "record"),
                                           "--ros-args", "-r", "__ns:=/colcon_test", "-p", f"output:={out}"],
                                          bench_startup.install_env(install, 160 + os.getpid() % 10),
                                          tmp_path / "record.log")
    assert alive and code == 0, log[-2000:]
    with open(out, "rb") as fh:
        summary = make_reader(fh).get_summary()
    topics = {c.topic for c in summary.channels.values()}
    assert {"/colcon_test/joint_states", "/colcon_test/controller_state", "/diagnostics"} <= topics
    assert all(s.data and s.encoding == "ros2msg" for s in summary.schemas.values())
