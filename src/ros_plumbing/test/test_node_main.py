"""node_main.run as a process: a node that does not end after SIGINT says where it is stuck."""
import os
import signal
import subprocess
import sys
import textwrap
import time

import pytest

NODE = textwrap.dedent('''
    from ros_plumbing import stop_signals
    stop_signals.install()
    import sys, time
    from rclpy.node import Node
    from ros_plumbing import node_main
    node_main.STOP_DUMP_S = 1.0
    HANG = float(sys.argv[1])

    class Stuck(Node):
        def __init__(self):
            super().__init__("stuck")
            self.create_timer(0.05, lambda: print("spinning", flush=True))

        def on_shutdown(self):
            time.sleep(HANG)            # a stop that hangs for HANG s

    sys.exit(node_main.run(Stuck))
''')


def run_and_interrupt(tmp_path, hang_s):
    script = tmp_path / "stuck_node.py"
    script.write_text(NODE)
    proc = subprocess.Popen([sys.executable, str(script), str(hang_s)], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, env=dict(os.environ))
    try:
        line = ""
        t0 = time.time()
        while "spinning" not in line and time.time() - t0 < 60:
            line = proc.stdout.readline()
        assert "spinning" in line, proc.stderr.read()
        proc.send_signal(signal.SIGINT)
        _, err = proc.communicate(timeout=60)
    finally:
        if proc.poll() is None:
            proc.kill()
    return proc.returncode, err


def test_a_node_still_stopping_after_stop_dump_s_prints_its_threads_stacks(tmp_path):
    code, err = run_and_interrupt(tmp_path, 3.0)
    assert code == 0, err
    assert "most recent call first" in err and "in on_shutdown" in err, err[-3000:]
    assert "process-stats: " in err


def test_a_node_that_stops_in_time_prints_no_stacks(tmp_path):
    code, err = run_and_interrupt(tmp_path, 0.0)
    assert code == 0, err
    assert "most recent call first" not in err and "process-stats: " in err, err[-3000:]


HUNG = textwrap.dedent('''
    from ros_plumbing import stop_signals
    stop_signals.install()
    import sys, time
    from rclpy.node import Node
    from ros_plumbing import node_main
    node_main.DESTROY_TIMEOUT_S = 1.0

    class HangsInDestroy(Node):
        def __init__(self):
            super().__init__("hangs")
            self.create_timer(0.05, lambda: print("spinning", flush=True))

        def on_shutdown(self):
            print("on_shutdown ran", file=sys.stderr, flush=True)

        def destroy_node(self):
            # rclpy's destroy_when_not_in_use that never returns: with the GIL released
            # (time.sleep) or kept (a C call through PyDLL, as rclpy's binding does)
            if sys.argv[1] == "gil":
                import ctypes
                ctypes.PyDLL(None).sleep(60)
            time.sleep(60)

    sys.exit(node_main.run(HangsInDestroy))
''')


@pytest.mark.parametrize("gil", ["released", "gil"])
def test_a_destroy_node_that_never_returns_ends_the_process_after_on_shutdown(tmp_path, gil):
    """A destroy_node that hangs ends with exit code 0 after on_shutdown: said so by the
    Python watchdog, or, when the hung call keeps the GIL (nothing in Python runs again),
    by faulthandler's stacks and then the exit timer (ros_plumbing.exit_timer)."""
    script = tmp_path / "hangs_node.py"
    script.write_text(HUNG)
    proc = subprocess.Popen([sys.executable, str(script), gil], stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                            text=True, env=dict(os.environ))
    try:
        line, t0 = "", time.time()
        while "spinning" not in line and time.time() - t0 < 60:
            line = proc.stdout.readline()
        proc.send_signal(signal.SIGINT)
        t_sig = time.time()
        _, err = proc.communicate(timeout=30)
        took = time.time() - t_sig
    finally:
        if proc.poll() is None:
            proc.kill()
    assert proc.returncode == 0, err
    assert "on_shutdown ran" in err and took < 30, err[-3000:]
    if gil == "gil":
        assert "Timeout (0:00:01.500000)!" in err and "in destroy_node" in err, err[-3000:]
        assert "process-stats: " not in err, err[-3000:]       # no Python ran after the hang
    else:
        assert "destroy_node did not return within 1.0 s" in err and "process-stats: " in err, err[-3000:]


EXIT = textwrap.dedent('''
    import ctypes, sys, threading, time
    from ros_plumbing.exit_timer import ExitTimer
    timer = ExitTimer(0.3, int(sys.argv[1]))
    if sys.argv[2] == "cancel":
        timer.cancel()
        time.sleep(1.0)
        print("still running", flush=True)
        sys.exit(7)
    threading.Thread(target=lambda: print("a Python thread ran", flush=True)).start()
    ctypes.PyDLL(None).sleep(60)       # keeps the GIL: no Python runs from here on
    print("woke", flush=True)
''')


@pytest.mark.parametrize("code, then", [(0, "hang"), (3, "hang"), (0, "cancel")])
def test_the_exit_timer_ends_a_process_whose_python_cannot_run(tmp_path, code, then):
    script = tmp_path / "exit_timer.py"
    script.write_text(EXIT)
    proc = subprocess.run([sys.executable, str(script), str(code), then], capture_output=True, text=True, timeout=50,
                          env=dict(os.environ))
    if then == "cancel":
        assert proc.returncode == 7 and "still running" in proc.stdout, (proc.returncode, proc.stdout, proc.stderr)
    else:
        assert proc.returncode == code and "woke" not in proc.stdout, (proc.returncode, proc.stdout, proc.stderr)
