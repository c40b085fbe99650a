"""Closed-loop simulation: tracking figures, the compiled engine against a plain
Python loop over the public API, integrator convergence, and the CLI."""
import json
import subprocess
import sys

import numpy as np
import pytest

from robot_models.control import Reference, make_controller
from robot_models.description import load_description
from robot_models.fivebar import FiveBar, FiveBarParams
from robot_models.reports import metrics
from robot_models.simulate import build_run
from robot_models.simulation import Plant, run_closed_loop
from robot_models.simulation.signal_chain import EncoderDecoder, VelocityEstimator

DESC = load_description("fivebar")
NOFRICTION = {"fv_pos": [0, 0], "fv_neg": [0, 0], "fc_pos": [0, 0], "fc_neg": [0, 0]}


def test_computed_torque_with_the_exact_model_tracks_to_a_micrometre():
    exact = load_description("fivebar", {"model": NOFRICTION})
    ctrl, traj, kw = build_run(exact, "computed_torque", 19.0, hardware_effects=False, delay_samples=0)
    rec = run_closed_loop(exact.model, ctrl, traj, **kw)
    assert rec.ok and rec.control_failures == 0
    err = np.linalg.norm(rec.chi_d - rec.chi, axis=1)
    after = rec.t >= 2.0                       # after the start transient
    assert err[after].max() < 1e-6
    assert err.max() < 1e-5


def test_adaptive_estimate_bounded_and_better_than_pd():
    res = {}
    for name in ("pd", "adaptive"):
        ctrl, traj, kw = build_run(DESC, name, 19.0, hardware_effects=True, delay_samples=1)
        res[name] = rec = run_closed_loop(DESC.model, ctrl, traj, **kw)
        assert rec.ok and rec.control_failures == 0
    th = res["adaptive"].internal["theta_hat"]
    assert th.shape[1] == 10 and np.all(np.isfinite(th))
    assert np.abs(th).max() < 10 * np.abs(DESC.model.theta()).max()
    m_pd = metrics(res["pd"])
    m_ad = metrics(res["adaptive"])
    assert m_ad["rms_error_mm"] < m_pd["rms_error_mm"]


def python_reference_loop(desc, name, duration, delay):
    """The closed loop written with the public Python API (what the ROS nodes use)."""
    model, chain = desc.model, desc.chain
    ctrl, traj, kw = build_run(desc, name, duration, True, delay)
    plant = Plant(model, kw["q0"], coulomb_smoothing=kw["coulomb_smoothing"], substeps=kw["substeps"])
    dec = EncoderDecoder(chain, model.home())
    vel = VelocityEstimator(model.n, kw["dt"], kw["velocity_filter_hz"])
    pending = [np.zeros(model.n)] * delay
    chis, taus = [], []
    for k in range(int(round(duration / kw["dt"])) + 1):
        q = dec.update(chain.joint_to_counts(plant.q, model.home()))
        st = model.state_from_joints(q, vel.update(q))
        out = ctrl.compute(st, Reference(*traj.sample(k * kw["dt"])), kw["dt"])
        tau = out.tau if out.ok else np.zeros(model.n)
        codes, _ = chain.command_effort(tau)
        applied, _ = chain.dac_to_effort(codes)
        pending.append(applied)
        applied = pending.pop(0)
        chis.append(st.chi.copy())
        taus.append(applied)
        plant.step(applied, kw["dt"])
    return np.array(chis), np.array(taus)


@pytest.mark.parametrize("name", ["pid", "pd_precompensation", "computed_torque", "adaptive"])
def test_engine_equals_the_python_api_loop(name):
    ctrl, traj, kw = build_run(DESC, name, 0.4, True, 1)
    rec = run_closed_loop(DESC.model, ctrl, traj, **kw)
    chi, tau = python_reference_loop(DESC, name, 0.4, 1)
    np.testing.assert_allclose(rec.chi, chi, rtol=0, atol=1e-15)
    np.testing.assert_allclose(rec.tau_applied, tau, rtol=0, atol=1e-15)


def test_integration_converges_with_the_sub_step():
    rms = {}
    for sub in (2, 8):
        ctrl, traj, kw = build_run(DESC, "pd", 6.0, False, 0)
        kw["substeps"] = sub
        rms[sub] = metrics(run_closed_loop(DESC.model, ctrl, traj, **kw))["rms_error_mm"]
    assert abs(rms[2] - rms[8]) / rms[8] < 0.01


def test_hardware_effects_quantise_what_the_controller_sees():
    ctrl, traj, kw = build_run(DESC, "computed_torque", 1.0, True, 1)
    rec = run_closed_loop(DESC.model, ctrl, traj, **kw)
    res = 1.0 / np.abs(DESC.chain.counts_per_unit)
    q_meas_err = np.abs(rec.chi - rec.chi_true)
    # pose error from one encoder count on each joint, mapped through |J_A| (~0.127 m)
    assert 0 < q_meas_err.max() < 2 * 0.2 * res.max()
    steps = DESC.chain.effort_resolution()
    np.testing.assert_allclose(np.round(rec.tau_applied / steps) * steps, rec.tau_applied, atol=1e-12)


def test_plant_error_is_reported_not_raised():
    weak = FiveBar(FiveBarParams(**NOFRICTION))
    ctrl = make_controller("pd", weak, {"kp": 1e-9, "kv": 1e-9})
    from robot_models.trajectories import PointToPoint
    traj = PointToPoint([0.0, 0.127], [0.0, 0.127], 1.0, 5.0)
    rec = run_closed_loop(weak, ctrl, traj, 5.0, q0=[0.05, 1.5])
    rec2 = run_closed_loop(weak, ctrl, traj, 5.0, q0=[0.05, 1.5])
    np.testing.assert_array_equal(rec.chi, rec2.chi)            # deterministic
    assert rec.ok


def test_cli_writes_metrics_summary_and_plots(tmp_path):
    out = tmp_path / "res"
    proc = subprocess.run([sys.executable, "-m", "robot_models.simulate", "--robot", "fivebar", "--controller",
                           "all", "--duration", "0.5", "--hardware-effects", "--out", str(out)],
                          capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr
    doc = json.loads((out / "metrics.json").read_text())
    assert doc["robot"] == "fivebar"
    assert set(doc["controllers"]) == {"pd", "pid", "pd_precompensation", "computed_torque", "adaptive",
                                       "pd_plus", "pd_compensation"}
    for m in doc["controllers"].values():
        assert isinstance(m["rms_error_mm"], float) and isinstance(m["max_error_mm"], float)
        assert len(m["max_abs_torque_nm"]) == 2 and m["hardware_effects"] is True
    summary = (out / "summary.md").read_text()
    assert "thesis Table 4.3" in summary and "0.59486" in summary
    table = [ln for ln in summary.splitlines() if ln.startswith("|")][:9]   # header, rule, 7 rows
    assert len(table) == 9 and len({ln.count("|") for ln in table}) == 1, table   # well-formed Markdown
    for f in ("path.png", "error_norm.png", "efforts_pd.png", "efforts_adaptive.png"):
        assert (out / f).stat().st_size > 1000


def test_cli_rejects_bad_arguments(tmp_path):
    proc = subprocess.run([sys.executable, "-m", "robot_models.simulate", "--controller", "pdx", "--out",
                           str(tmp_path)], capture_output=True, text=True, timeout=120)
    assert proc.returncode == 2 and "unknown controller 'pdx'" in proc.stderr
    proc = subprocess.run([sys.executable, "-m", "robot_models.simulate", "--robot", "nosuch", "--out",
                           str(tmp_path)], capture_output=True, text=True, timeout=120)
    assert proc.returncode == 2 and "unknown robot 'nosuch'" in proc.stderr


def test_the_adaptive_law_keeps_the_fivebar_for_five_minutes_with_hardware_effects():
    """Quantisation, the velocity filter and one sample of delay make an unbounded estimate
    drift (1x to 4.5x nominal in 100 s, then 8-27 mm errors and saturated efforts: a
    realtime soak ended at the bridge's protection); the description projects it onto
    [0, 3 x nominal], and five minutes stay within 1.1 mm with the estimate in that box."""
    import numpy as np

    from robot_models.description import load_description
    from robot_models.simulate import simulate_one

    desc = load_description("fivebar")
    rec, m = simulate_one(desc, "adaptive", 300.0, True, 1)
    err = np.linalg.norm(rec.chi_d - rec.chi, axis=1) * 1e3
    assert err.max() < 1.1, err.max()
    assert err[-60000:].max() < 1.0                      # the last minute as good as the first
    th = np.asarray(rec.internal["theta_hat"])
    box = np.asarray(desc.gains["adaptive"]["theta_max"])
    assert np.all(th >= 0.0) and np.all(th <= box + 1e-12)
