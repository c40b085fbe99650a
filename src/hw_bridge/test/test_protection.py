"""The bridge protects the mechanism by itself (hw_bridge.protection through BridgeCore),
and ``enable`` tells the truth.  ROS-free: the core and the emulated DAQ on the inline
link of ``backend:=sim``, in lockstep (deterministic: the same numbers every run).

Each adversarial controller below is run twice against the emulated robot: without
the protection it drives the mechanism out of its workspace (the emulator reports
plant_failure, a joint leaves its limits, or a singularity measure falls far below the
guard) - so the case is a real hazard - and with it the bridge faults naming the limit,
brakes, and the emulator never sees any of that.
"""
import dataclasses
import time

import numpy as np
import pytest

from robot_models.description import load_description
from robot_models.base import ConfigError

from hw_bridge import protocol as P
from hw_bridge.bridge import BridgeConfig, BridgeCore
from hw_bridge.protection import MechanismGuard
from hw_bridge.testing import run_lockstep
from hw_bridge.transport import open_bus

DT = 1e-3
STEPS = 1500
SLOW_DAQ = {"watchdog_timeout": 30.0}


def guard_for(desc, **changes):
    spec = dataclasses.replace(desc.protection, **changes)
    return MechanismGuard(desc.model, spec, desc.chain, desc.joint_limits, DT)


def min_margin(model, q):
    """The smallest singularity measure at q, -1 where q is no assembly."""
    st = model.state_from_joints(q, np.zeros(model.n))
    return st.min_margin if st.code in (0, 3) else -1.0


# ------------------------------------------------------------------ adversaries
def full_effort(signs):
    """1e9 on every joint (saturated to the effort limit by the bridge): as fast as possible."""
    return lambda desc: lambda k, s: 1e9 * np.asarray(signs, dtype=float)


def velocity_servo(desc, v_des):
    """Full effort until the joints move at v_des (a fraction of the velocity limit), so
    that no velocity limit trips: the mechanism reaches the limit under test at speed."""
    lim, vlim = desc.chain.effort_limit, desc.protection.velocity_limit
    return lambda v: np.clip(5.0 * (np.asarray(v_des) - np.asarray(v)) / vlim, -1.0, 1.0) * lim


def toward_singularity(desc):
    """At 0.7 x the velocity limit down the gradient of the smallest singularity measure."""
    model, vlim = desc.model, desc.protection.velocity_limit

    def effort(k, s):
        q = s.position
        m0 = min_margin(model, q)
        g = np.array([(min_margin(model, q + 1e-5 * e) - m0) / 1e-5 for e in np.eye(model.n)])
        direction = -g / np.max(np.abs(g) / vlim)
        return velocity_servo(desc, 0.7 * direction)(s.velocity)
    return effort


def along(signs):
    """At 0.7 x the velocity limit along a fixed direction (+1/-1/0 per joint)."""
    def make(desc):
        servo = velocity_servo(desc, 0.7 * desc.protection.velocity_limit * np.asarray(signs, dtype=float))
        return lambda k, s: servo(s.velocity)
    return make


CASES = [
    # robot, adversary, what the bridge's fault must name
    ("fivebar", full_effort([1, 1]), "joint q2 velocity"),
    ("fivebar", full_effort([1, -1]), "velocity"),
    ("fivebar", toward_singularity, "fivebar singularity measure sin_beta2"),
    ("fivebar", along([1, 0]), "fivebar singularity measure sin_beta1"),
    ("fivebar", along([-1, 0]), "no assembly"),
    ("fivebar", along([0, 1]), "joint q2 would stop at"),
    ("fivebar", along([0, -1]), "joint q2 would stop at"),
    ("hexapod", full_effort([1] * 6), "velocity"),
    ("hexapod", along([1] * 6), "hexapod predicted stop"),          # legs stretched: no assembly
    ("hexapod", along([1, 0, 0, 0, 0, 0]), "joint q0 would stop at"),   # gravity pulls on beyond
    ("hexapod", along([1, -1] * 3), "would stop at"),
]
IDS = ["fivebar-1e9", "fivebar-1e9-opposite", "fivebar-singularity", "fivebar-q1-up", "fivebar-q1-down",
       "fivebar-q2-up", "fivebar-q2-down", "hexapod-1e9", "hexapod-legs-stretched", "hexapod-q0-up",
       "hexapod-alternate"]


def run_adversary(make_pair, robot, desc, effort_of, guard):
    """(core, device, samples, true q per sample): lockstep, STEPS samples."""
    held = {}

    def factory(**kw):
        out = make_pair(**kw)
        held["dev"] = out[1]
        return out

    true_q = []

    def control(k, s):
        true_q.append(held["dev"].plant.q.copy())
        return effort_of(k, s)

    core, dev, _, samples = run_lockstep(factory, STEPS, control, robot=robot, link="inline", guard=guard,
                                         joint_limits=desc.joint_limits, device_kw=SLOW_DAQ,
                                         lockstep_timeout=0.05)
    return core, dev, samples, np.array(true_q)


def plant_failed(core, dev):
    return dev.state == P.DEV_FAULT or "plant_failure" in core.last_device_error


@pytest.mark.parametrize("robot, adversary, names", CASES, ids=IDS)
def test_an_adversarial_controller_never_breaks_the_mechanism(make_pair, robot, adversary, names):
    desc = load_description(robot)
    model, lo, hi = desc.model, *desc.joint_limits
    guard_value = desc.protection.singularity_guard

    def out_of_workspace(q):
        return bool(np.any(q < lo) or np.any(q > hi)
                    or min(min_margin(model, x) for x in q[::3]) < 0.5 * guard_value)

    # without the protection: a real hazard
    core, dev, _, q = run_adversary(make_pair, robot, desc, adversary(desc), None)
    assert plant_failed(core, dev) or out_of_workspace(q), "the adversary is harmless: the test proves nothing"
    # with it: the bridge faults naming the limit, brakes, and the mechanism stays inside
    core, dev, samples, q = run_adversary(make_pair, robot, desc, adversary(desc), guard_for(desc))
    snap = core.snapshot()
    assert not plant_failed(core, dev), (dev.last_error, snap["reason"])
    assert not out_of_workspace(q), (q.min(axis=0), q.max(axis=0))
    assert snap["state"] == "fault" and snap["reason"].startswith("protection: ") and names in snap["reason"], \
        snap["reason"]
    c = snap["counters"]
    assert c["protection_trips"] == 1 and c["faults"] == 1 and c["brake_samples"] > 0
    assert c["commands_ignored_state"] > 0                     # the adversary went on: nothing it sent applied
    # braked to rest: the five-bar then at zero output with the DAQ's e-stop latched; the
    # Hexapod (gravity) held by the brake (protection.hold)
    assert all(abs(v) < r for v, r in zip(samples[-1].velocity, desc.protection.rest_velocity))
    if desc.protection.hold:
        assert "holding" in snap["reason"] and dev.state == P.DEV_ENABLED
    else:
        assert "braked to rest" in snap["reason"] and dev.state == P.DEV_ESTOP
        assert not any(samples[-1].effort)


def test_the_brake_opposes_the_motion_from_fresh_feedback(make_pair, fivebar):
    """While braking, every applied effort is the damping brake of the previous sample's
    velocity (-D v, saturated), not the controller's command."""
    guard = guard_for(fivebar)
    core, dev, samples, _ = run_adversary(make_pair, "fivebar", fivebar, full_effort([1, 1])(fivebar), guard)
    trip = next(i for i, s in enumerate(samples) if s.k > 0 and any(
        abs(v) > lim for v, lim in zip(s.velocity, fivebar.protection.velocity_limit)))
    chain = fivebar.chain
    braking = samples[trip + 1:trip + 20]
    for prev, s in zip(samples[trip:], braking):
        expect = chain.dac_to_effort(chain.command_effort(guard.brake_effort(prev.velocity))[0])[0]
        np.testing.assert_allclose(s.effort, expect, rtol=0, atol=1e-12)
        assert all(e * v <= 0 for e, v in zip(s.effort, prev.velocity))


def test_a_zero_brake_faults_with_zero_output_at_once(make_pair, fivebar):
    """protection.brake: zero - the fault and zero output at the trip (the prediction
    then assumes the mechanism coasts for brake_time: it trips earlier than the damping
    brake would, here on the predicted stop)."""
    guard = guard_for(fivebar, brake="zero", brake_damping=None)
    core, dev, samples, q = run_adversary(make_pair, "fivebar", fivebar, full_effort([1, 1])(fivebar), guard)
    snap = core.snapshot()
    assert snap["reason"].startswith("protection: joint q2 would stop at") and snap["reason"].endswith("zero output")
    assert snap["counters"]["brake_samples"] == 0 and dev.state == P.DEV_ESTOP
    after = [s for s in samples if s.device_state == P.DEV_ESTOP]
    assert after and not any(any(s.effort) for s in after)


# ------------------------------------------------------------------ enable tells the truth
def test_enable_is_refused_while_the_daq_reports_plant_failure(make_pair, fivebar):
    """The user's finding: no protection, a 1e9 command, the emulated plant fails; enable
    answered success.  Now it answers the DAQ's error."""
    core, dev, _, _ = run_adversary(make_pair, "fivebar", fivebar, full_effort([1, 1])(fivebar), None)
    assert plant_failed(core, dev) and core.state_name == "fault"
    ok, why = core.enable()                               # (the loop is stopped: enable reads the bus)
    assert not ok and "plant_failure" in why, why
    assert core.state_name == "fault" and core.snapshot()["counters"]["enables_refused"] == 1


def test_enable_succeeds_only_once_the_daq_is_enabled(make_pair, fivebar):
    core, dev, _ = make_pair(robot="fivebar", link="inline", guard=guard_for(fivebar), device_kw=SLOW_DAQ)
    assert core.state_name == "disabled" and dev.state == P.DEV_DISABLED
    for _ in range(200):                                  # the loop has published a checked sample
        if core.snapshot()["protection"]["checks"] > 0:
            break
        time.sleep(0.01)
    ok, why = core.enable()
    assert ok and why == "enabled (was disabled)" and dev.state == P.DEV_ENABLED


def test_enable_is_refused_without_an_answer_from_the_daq(make_pair, channel):
    """Hardware backend, nobody on the bus: no DEVICE_STATUS at start, enable refused; a
    DAQ that answered at start and then fell silent: no answer to the enable, refused."""
    from hw_bridge.testing import hexapod_like_chain
    cfg = BridgeConfig(chain=hexapod_like_chain(6), home=np.zeros(6), joint_names=tuple("abcdef"),
                       startup_timeout=0.05, feedback_timeout=0.002, enable_timeout=0.1)
    core = BridgeCore(cfg, open_bus("virtual", f"{channel}-nobody"))
    core.start(run_loop=False)
    ok, why = core.enable()
    assert not ok and "has not answered" in why, why
    core.shutdown()

    core, dev, sniffer = make_pair(robot=6, run_loop=False, device_kw=SLOW_DAQ, enable_timeout=0.1)
    dev.stop(shutdown_transport=False)
    ok, why = core.enable()
    assert not ok and "no answer from the DAQ" in why, why
    assert core.state_name == "disabled"


@pytest.mark.parametrize("q0, names", [
    ([1.0, 2.99], "joint q2 at 2.99 rad, inside the margin 0.02 of its limit 3"),
    ([0.91, 2.5], "fivebar singularity measure sin_beta1 0.03"),          # 0.032 below its guard 0.05
], ids=["joint-limit-margin", "singularity-guard"])
def test_enable_is_refused_while_a_limit_is_violated(make_pair, fivebar, q0, names):
    """The emulated five-bar starts (at rest) where a limit is violated: auto_enable is
    refused, enable too, both naming the limit; nothing reaches the amplifiers."""
    core, dev, _ = make_pair(robot="fivebar", link="inline", guard=guard_for(fivebar), auto_enable=True,
                             device_kw=dict(SLOW_DAQ, initial_q=np.array(q0)))
    for _ in range(300):
        if "auto_enable refused" in core.reason:
            break
        time.sleep(0.01)
    assert core.state_name == "disabled" and names in core.reason, core.reason
    ok, why = core.enable()
    assert not ok and why.startswith(f"enable refused: protection: {names}"), why
    assert dev.state != P.DEV_ENABLED and core.snapshot()["counters"]["enables_refused"] == 2


def test_enable_is_refused_while_braking_and_after_an_interlock(make_pair, fivebar):
    answers = []
    holder = {}

    def control(k, s):
        core = holder.get("core")
        if core is not None and core.state_name == "fault" and not answers:
            answers.append(core.enable())                  # from the loop thread: refused at once
        return np.full(2, 1e9)

    def factory(**kw):
        out = make_pair(**kw)
        holder["core"] = out[0]
        return out

    core, dev, _, _ = run_lockstep(factory, 400, control, robot="fivebar", link="inline",
                                   guard=guard_for(fivebar), device_kw=SLOW_DAQ)
    assert answers and not answers[0][0] and "braking after" in answers[0][1], answers
    # faulted already (the protection's trip): an interlock set now is one more cause, named in
    # fault_causes and by the refused enable, while the reason stays the first cause
    tripped = core.reason
    core.set_interlock("effort_command publishers", "2 publishers on /x/effort_command: /x/a, ?")
    core.set_interlock("effort_command publishers", "2 publishers on /x/effort_command: /x/a, /x/b")
    snap = core.snapshot()
    assert core.state_name == "fault" and core.reason == tripped, core.reason
    assert snap["fault_causes"][-1] == "2 publishers on /x/effort_command: /x/a, /x/b", snap["fault_causes"]
    assert snap["counters"]["interlock_faults"] == 0 and snap["counters"]["faults"] == 1
    ok, why = core.enable()
    assert not ok and "/x/a, /x/b" in why, why
    core.set_interlock("effort_command publishers", "")
    # at rest again (the brake ended): enable works; an interlock then faults it and blocks enable
    assert core.enable()[0]
    core.set_interlock("effort_command publishers", "2 publishers on /x/effort_command: /x/a, /x/b")
    assert core.state_name == "fault" and "/x/a, /x/b" in core.reason
    assert core.snapshot()["counters"]["interlock_faults"] == 1
    ok, why = core.enable()
    assert not ok and "/x/a, /x/b" in why
    core.set_interlock("effort_command publishers", "")
    assert core.enable()[0]


# ------------------------------------------------------------------ the description
def test_protection_section_errors_name_the_key():
    with pytest.raises(ConfigError, match="protection.velocity_limit"):
        load_description("fivebar", {"protection": {"velocity_limit": [1.0]}})
    with pytest.raises(ConfigError, match="protection.velocity_limit"):
        load_description("fivebar", {"protection": {"velocity_limit": [0.0, 1.0]}})
    with pytest.raises(ConfigError, match="protection.singularity_guard"):
        load_description("fivebar", {"protection": {"singularity_guard": 1.5}})
    with pytest.raises(ConfigError, match="protection.brake"):
        load_description("fivebar", {"protection": {"brake": "magnetic"}})
    with pytest.raises(ConfigError, match=r"protection: unknown keys \['speed'\]"):
        load_description("fivebar", {"protection": {"speed": 1}})
    with pytest.raises(ConfigError, match="protection.hold"):
        load_description("fivebar", {"protection": {"brake": "zero", "hold": True}})
    for robot in ("fivebar", "hexapod", "serial2r", "teachbot"):
        p = load_description(robot).protection
        assert p is not None and np.all(p.velocity_limit > 0)


def test_the_guard_at_rest_at_home_sees_nothing_and_reports_its_figures(fivebar):
    guard = guard_for(fivebar)
    q = fivebar.model.home()
    for k in range(5):
        assert guard.check(k, q.tolist(), [0.0, 0.0]) == ""
    summary = guard.summary()
    assert summary["checks"] == 5 and summary["cost_us"]["count"] == 5 and summary["min_margin"] > 0.9
    assert summary["max_speed_ratio"] == 0.0 and summary["max_stop_distance"] == 0.0
