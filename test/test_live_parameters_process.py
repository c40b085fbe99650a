"""Live gains and law switches on the running stack in lockstep (bridge with its sim
backend, forward kinematics, trajectory and controller as processes): what ``ros2 param
set`` does (the controller's SetParameters service), what /diagnostics and ``ros2 param
get`` then say, and that the run is the in-process loop's with the same changes at the
same samples (robot_models.simulation.live_loop), effort for effort."""
import time

import numpy as np
import pytest

from robot_models.description import load_description
from robot_models.simulate import build_run
from robot_models.simulation import run_closed_loop
from robot_models.simulation.live_loop import run_with_changes

def _test_stack():
    """test_stack.py as a module (the tests run with --import-mode=importlib): its Probe and
    stack helpers, and its fixture that kills what a test left running."""
    import importlib.util
    from pathlib import Path
    spec = importlib.util.spec_from_file_location("test_stack_helpers", Path(__file__).with_name("test_stack.py"))
    mod = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(mod)
    return mod


_ts = _test_stack()
Probe, start_stack, wait_until_up = _ts.Probe, _ts.start_stack, _ts.wait_until_up
_no_process_outlives_its_test = _ts._no_process_outlives_its_test

pytestmark = pytest.mark.slow
MS = 1_000_000


class ParamProbe(Probe):
    """The stack's Probe, with the controller's parameter services and its /diagnostics values."""

    def __init__(self, domain):
        super().__init__(domain, reliable=True)
        from diagnostic_msgs.msg import DiagnosticArray
        from rcl_interfaces.srv import GetParameters, SetParameters, SetParametersAtomically

        self.values = []      # key-values of each /diagnostics status of the controller
        self.node.create_subscription(DiagnosticArray, "/diagnostics", self._on_values, 100)
        c = "/fivebar/controller"
        self.srv = {"set": (SetParameters, self.node.create_client(SetParameters, f"{c}/set_parameters")),
                    "atomic": (SetParametersAtomically, self.node.create_client(
                        SetParametersAtomically, f"{c}/set_parameters_atomically")),
                    "get": (GetParameters, self.node.create_client(GetParameters, f"{c}/get_parameters"))}

    def _on_values(self, msg):
        for st in msg.status:
            if st.name == "fivebar/controller":
                self._add(self.values, {kv.key: kv.value for kv in st.values})

    def _call(self, which, request):
        srv, client = self.srv[which]
        assert client.wait_for_service(timeout_sec=60.0), which
        fut = client.call_async(request)
        t0 = time.monotonic()
        while not fut.done() and time.monotonic() - t0 < 30.0:
            time.sleep(0.02)
        assert fut.done(), f"{which}: no answer"
        return fut.result()

    def set(self, name, value):
        from rclpy.parameter import Parameter
        req = self.srv["set"][0].Request(parameters=[Parameter(name, value=value).to_parameter_msg()])
        return self._call("set", req).results[0]

    def get(self, *names):
        from rclpy.parameter import parameter_value_to_python
        res = self._call("get", self.srv["get"][0].Request(names=list(names)))
        return [v if isinstance(v, str) else list(v) for v in map(parameter_value_to_python, res.values)]

    def change_applied(self, count):
        """The controller's /diagnostics once it reports ``count`` applied changes."""
        return self.wait(lambda: next((v for v in self.values[::-1]
                                       if int(v.get("parameter_changes_applied", 0)) >= count), None),
                         60, f"{count} parameter changes applied")


def _sample_of(last_change: str) -> int:
    """The sample index of "<what> at the sample stamped <ns> ns" (lockstep: k ms)."""
    stamp = int(last_change.rsplit("at the sample stamped ", 1)[1].split()[0])
    assert stamp % MS == 0, last_change
    return stamp // MS


def test_lockstep_live_gains_refusal_and_law_switch_equal_the_inprocess_loop(tmp_path):
    """(a) gains.kp of computed_torque set over SetParameters: applied at a sample that
    /diagnostics names, GetParameters shows it; (b) a negative kp: refused with the reason,
    GetParameters shows the old value, the tracking does not notice; (c) controller to pid
    and back (each law with its description's gains): the bridge never faults, the pose error
    stays within 1.1 x the worst of the two laws run alone over the whole path (as in
    robot_models/test/test_live_law.py: a switched-to law starts as at t = 0, from a
    non-zero error of at most the previous law's, 10 % for that); (d) the run's applied efforts
    are the in-process loop's with the same changes at the same samples (so the refused
    change changed nothing)."""
    # the path lasts longer than the test needs (however fast lockstep runs, every change
    # lands on it); the comparison ends 0.3 s after the last change
    domain, path_s, n = 71, 60.0, 2
    probe = ParamProbe(domain)
    names = ["bridge", "forward_kinematics", "trajectory", "controller"]
    stack = start_stack(tmp_path, domain, "lockstep", names, duration=path_s)
    got = {}

    def newest():
        return max(probe.cstate) if probe.cstate else -1

    def scenario():
        wait_until_up(probe, stack, names)
        probe.wait(lambda: newest() >= 200 * MS, 120, "the run at 0.2 s")
        # (a) a gain
        res = probe.set("gains.kp", [2000.0, 2000.0])
        assert res.successful, res.reason
        v = probe.change_applied(1)
        got["a"] = v["last_parameter_change"]
        assert probe.get("gains.kp", "controller") == [[2000.0, 2000.0], "computed_torque"]
        # (b) a refused one: the reason, the old values
        k_b = newest()
        res = probe.set("gains.kp", [-5.0, 2000.0])
        assert not res.successful and res.reason == "gains.kp: must be positive definite (smallest eigenvalue -5)"
        assert probe.get("gains.kp", "controller") == [[2000.0, 2000.0], "computed_torque"]
        probe.wait(lambda: any(int(x["parameter_changes_refused"]) == 1 for x in probe.values[-3:]), 30,
                   "the refusal counted")
        got["b"] = k_b // MS
        # (c) the law: pid, then back
        probe.wait(lambda: newest() >= k_b + 200 * MS, 60, "0.2 s after the refusal")
        assert probe.set("controller", "pid").successful
        got["pid"] = probe.change_applied(2)["last_parameter_change"]
        assert probe.get("controller", "gains.kp", "gains.ki") == ["pid", [525.0, 525.0], [13.0, 13.0]]
        probe.wait(lambda: newest() >= _sample_of(got["pid"]) * MS + 400 * MS, 60, "0.4 s of pid")
        assert probe.set("controller", "computed_torque").successful
        got["ct"] = probe.change_applied(3)["last_parameter_change"]
        assert probe.get("controller", "gains.kp", "gains.ki") == ["computed_torque", [2530.0, 2530.0], []]
        probe.wait(lambda: newest() >= (_sample_of(got["ct"]) + 300) * MS, 60, "0.3 s after the switch back")
        got["values"] = probe.values[-1]

    try:
        probe.run(scenario)
    finally:
        probe.close()
        codes = stack.stop()
    assert set(codes.values()) == {0}, (codes, {k: stack.tail(k, 30) for k in stack.procs})
    assert not any(b.state == "fault" for _, b in probe.bridge), [b for _, b in probe.bridge if b.state == "fault"]
    assert got["a"].startswith("gains.kp: [2530.0, 2530.0] -> [2000.0, 2000.0] at the sample stamped"), got["a"]
    assert got["pid"].startswith("controller: computed_torque -> pid, gains.kp: [2000.0, 2000.0] -> [525.0, 525.0]")
    assert got["ct"].startswith("controller: pid -> computed_torque, gains.kp: [525.0, 525.0] -> [2530.0, 2530.0]")
    assert got["values"]["parameter_changes_applied"] == "3" and got["values"]["parameter_changes_refused"] == "1"
    k_a, k_pid, k_ct = (_sample_of(got[x]) for x in ("a", "pid", "ct"))
    assert 200 <= k_a < got["b"] < k_pid < k_ct - 400

    # (d) the in-process loop with the same changes at the same samples, effort for effort
    desc = load_description("fivebar")
    ct = desc.gains_for("computed_torque")
    horizon = (k_ct + 300) * 1e-3
    ctrl, traj, kw = _over(desc, "computed_torque", path_s, horizon)
    ref = run_with_changes(desc, ctrl, traj, kw, {k_a: ("computed_torque", dict(ct, kp=[2000.0, 2000.0])),
                                                  k_pid: ("pid", desc.gains_for("pid")),
                                                  k_ct: ("computed_torque", ct)})
    applied = {s // MS - 1: e for s, _, e, _ in probe.js if s > 0}        # joint_states(k + 1): over k
    ks = [k for k in range(len(ref["tau_applied"])) if k in applied]
    assert len(ks) > 0.9 * len(ref["tau_applied"]), f"only {len(ks)} samples received"
    np.testing.assert_allclose(np.array([applied[k] for k in ks]), ref["tau_applied"][ks], rtol=0, atol=1e-12)
    # the tracking, from the controller's own controller_state
    err = {s // MS: 1e3 * float(np.linalg.norm(r[:n])) for s, r in probe.cstate.items() if s <= horizon * 1e9}
    bound = 1.1 * max(_worst_alone(desc, law, path_s, path_s) for law in ("computed_torque", "pid"))
    around = {what: max(err[k] for k in range(k0 - 50, k0 + 200) if k in err)
              for what, k0 in (("gain", k_a), ("refusal", got["b"]), ("pid", k_pid), ("back", k_ct))}
    worst = max(err.values())
    jumps = {what: float(np.abs(ref["tau_cmd"][k0] - ref["tau_cmd"][k0 - 1]).max())
             for what, k0 in (("gain", k_a), ("pid", k_pid), ("back", k_ct))}
    print(f"changes at samples {k_a} (kp), {got['b']} (refused), {k_pid} (pid), {k_ct} (back); largest pose "
          f"error -50..+200 samples around each [mm]: {around}; whole run {worst:.4f} mm (bound {bound:.4f}); "
          f"effort jump at each change [N*m]: {jumps}")
    assert worst <= bound, (worst, bound)


def _over(desc, law, path_s, horizon):
    """build_run's (law, trajectory, loop arguments) for the stack's path of ``path_s``
    seconds, simulated for its first ``horizon`` seconds."""
    ctrl, traj, kw = build_run(desc, law, path_s, True, 0)
    kw["duration"] = horizon
    return ctrl, traj, kw


def _worst_alone(desc, law, path_s, horizon):
    """The largest pose error [mm] of ``law`` alone over the first ``horizon`` s of the path."""
    ctrl, traj, kw = _over(desc, law, path_s, horizon)
    rec = run_closed_loop(desc.model, ctrl, traj, **kw)
    return float(1e3 * np.linalg.norm(rec.chi_d - rec.chi, axis=1).max())
