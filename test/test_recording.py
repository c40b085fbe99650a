"""Recordings of the stack, read with independent libraries: the ``mcap`` reader and
``mcap_ros2``'s decoder (not this project's CDR code).

* a lockstep run of the bringup leaves ``run.mcap`` with every sample of every 1 kHz
  topic, each equal to what the nodes computed, and the report of that file is the
  bringup's report;
* the ``record`` executable closes its file on SIGTERM, and a kill -9 leaves every
  complete chunk readable;
* in realtime, a subscriber with default QoS (reliable) in another process gets
  joint_states, configuration and the forward-kinematics node's markers, which draw the
  configuration that was published.
"""
import json
import os
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np
import pytest
import yaml

pytest.importorskip("rclpy")
from mcap.reader import make_reader  # noqa: E402
from mcap_ros2.decoder import DecoderFactory  # noqa: E402

from robot_models.description import load_description  # noqa: E402

pytestmark = pytest.mark.slow
ROOT = Path(__file__).resolve().parents[1]
STREAMS = ("joint_states", "desired", "pose", "effort_command", "controller_state")
#: above this share of the CPU taken by the hypervisor a realtime rate says nothing (test_stack.py)
STEAL_LIMIT_PERCENT = 3.0


def env(domain):
    return {**os.environ, "ROS_AUTOMATIC_DISCOVERY_RANGE": "LOCALHOST", "ROS_DOMAIN_ID": str(domain),
            "PYTHONUNBUFFERED": "1"}


#: what the bringup says when the realtime loop did not hold on this shared VM (test_stack.py)
STARVED = ("no feedback from the DAQ for", "the loop opened", "applied a fresh command in only",
           "the bridge applied no command for", "DAQ error: watchdog")


def bringup(out, domain, mode, duration, *extra, loop_may_open=False):
    """The bringup's run; exit 0 asked, or (``loop_may_open``: a test about something else
    than the stack's timing) exit 1 for a realtime loop that did not hold, said so."""
    cmd = [sys.executable, "-m", "stack_bringup.bringup", "--robot", "fivebar", "--controller", "computed_torque",
           "--mode", mode, "--duration", str(duration), "--out", str(out), "--no-plots", *extra]
    proc = subprocess.run(cmd, env=env(domain), capture_output=True, text=True, timeout=600)
    doc = json.loads((out / "metrics.json").read_text())
    if loop_may_open and proc.returncode == 1 and any(why in (doc.get("error") or "") for why in STARVED):
        print(f"the realtime loop did not hold on this machine now: {doc['error'][:300]}")
        return doc
    assert proc.returncode == 0, (proc.stdout[-2000:], proc.stderr[-3000:], doc.get("error"), doc.get("logs"))
    return doc


def decoded(path):
    """{topic: [(log_time, publish_time, decoded message)]} in file order, decoded by mcap_ros2."""
    out = {}
    with open(path, "rb") as fh:
        reader = make_reader(fh, decoder_factories=[DecoderFactory()])
        for schema, channel, message, msg in reader.iter_decoded_messages(log_time_order=False):
            out.setdefault(channel.topic, []).append((message.log_time, message.publish_time, msg))
    return out


def stamp_of(msg):
    if hasattr(msg, "header"):
        return msg.header.stamp.sec * 1_000_000_000 + msg.header.stamp.nanosec
    return int(msg.data[0]) * 1_000_000_000 + int(msg.data[1])


def payload(msg):
    """What a message says apart from its stamp (to compare a re-published message)."""
    if hasattr(msg, "header"):
        return (list(msg.position), list(msg.velocity), list(msg.effort))
    return list(msg.data)


def by_sample(entries, t0, n_samples, every=1, dt_ns=1_000_000):
    """{k: message} of samples 0..n-1 after checking the stamps: every ``every``-th sample
    present, strictly increasing in the file.  The bridge re-publishes sample 0 until the
    first command arrives (INTERFACES.md, lockstep), and the trajectory answers each with
    the references of that sample and the next, so the stamps may begin with repeats of
    the first two, which must repeat the same message."""
    stamps = [stamp_of(m) for _, _, m in entries]
    assert [p for _, p, _ in entries] == stamps                  # publish_time = the sample stamp
    head = {stamps[0], stamps[0] + dt_ns * every}
    first = 0
    seen = {}
    while first < len(stamps) and stamps[first] in head:
        msg = entries[first][2]
        if stamps[first] in seen:
            assert payload(seen[stamps[first]]) == payload(msg), f"sample {stamps[first]} re-published changed"
        seen[stamps[first]] = msg
        first += 1
    rest = sorted(seen) + stamps[first:]
    assert np.all(np.diff(rest) > 0), "stamps not strictly increasing"
    got = {(s - t0) // 1_000_000: m for s, (_, _, m) in zip(stamps[first:], entries[first:])}
    got.update({(s - t0) // 1_000_000: m for s, m in seen.items()})
    wanted = set(range(0, n_samples, every))
    assert wanted <= set(got), f"missing samples {sorted(wanted - set(got))[:10]}"
    return got


def test_lockstep_run_is_recorded_completely_and_reported_from_the_file(tmp_path):
    duration = 1.0
    out = tmp_path / "run"
    doc = bringup(out, 60, "lockstep", duration)
    assert doc["controllers"]["computed_torque"]["missing_samples"] == 0
    assert doc["control"]["record_source"] == {"file": "run.mcap", "live_missing_samples": 0}
    path = out / "run.mcap"
    with open(path, "rb") as fh:
        reader = make_reader(fh)
        assert reader.get_header().profile == "ros2"
        summary = reader.get_summary()
    channels = {c.topic: c for c in summary.channels.values()}
    for name in (*STREAMS, "configuration", "bridge_state"):
        ch = channels[f"/fivebar/{name}"]
        assert ch.message_encoding == "cdr" and summary.schemas[ch.schema_id].encoding == "ros2msg"
        qos = yaml.safe_load(ch.metadata["offered_qos_profiles"])
        assert qos and all(q["reliability"] == "reliable" for q in qos)      # lockstep: reliable
        assert ch.metadata["topic_type_hash"].startswith("RIHS01_")
    assert "/diagnostics" in channels

    topics = decoded(path)
    model = load_description("fivebar").model
    chain = load_description("fivebar").chain
    n = model.n
    N = int(round(duration / 1e-3)) + 1
    t0 = stamp_of(topics["/fivebar/controller_state"][0][2])
    assert t0 == 0                                                    # lockstep: t_k = k dt
    s = {name: by_sample(topics[f"/fivebar/{name}"], t0, N) for name in STREAMS}
    # configuration: every 10th sample the forward kinematics processed (a repeated sample 0
    # counts, so the grid may start one sample late)
    cfg_entries = topics["/fivebar/configuration"]
    cfg_stamps = np.unique([stamp_of(m) for _, _, m in cfg_entries])
    assert cfg_stamps[0] == t0 and len(cfg_stamps) >= N // 10
    assert np.all(np.diff(cfg_stamps[1:]) == 10_000_000)
    cfg = {(stamp_of(m) - t0) // 1_000_000: m for _, _, m in cfg_entries}
    for k in range(N):
        state = np.array(s["controller_state"][k].data[2:])
        tau = state[2 * n:3 * n]
        assert np.array_equal(np.array(s["effort_command"][k].data[2:]), tau)        # what the controller sent
        assert np.array_equal(np.array(s["pose"][k].data[2:2 + n]), state[3 * n:4 * n])  # chi it used
        assert np.array_equal(np.array(s["desired"][k].data[2:2 + n]), state[4 * n:5 * n])  # chi_d it used
        if k + 1 < N:
            # joint_states(k+1).effort is what the amplifiers applied over [t_k, t_k+1): the
            # command of sample k through the limits, DAC and amplifier arithmetic
            applied = chain.dac_to_effort(chain.command_effort(tau)[0])[0]
            assert np.allclose(s["joint_states"][k + 1].effort, applied, rtol=0, atol=1e-12)
        js = s["joint_states"][k]
        assert list(js.name) == list(model.joint_names)
        if k in cfg:
            assert list(cfg[k].name) == list(model.joint_names) + list(model.passive_names)
            assert np.array_equal(np.array(cfg[k].position[:n]), np.array(js.position))
    # log_time is the receive time (system clock), publish_time the sample stamp
    first_log = min(t for v in topics.values() for t, _, _ in v)
    assert abs(first_log * 1e-9 - time.time()) < 3600

    # the report of the file is the bringup's report
    again = tmp_path / "again"
    proc = subprocess.run([sys.executable, "-m", "stack_bringup.report", str(path), "--out", str(again),
                           "--no-plots"], env=env(60), capture_output=True, text=True, timeout=300)
    assert proc.returncode == 0, proc.stderr[-3000:]
    # the tracking figures of the file's report are the bringup's (which also judges the run
    # live from bridge_state, so its metrics.json has more than a recording's report)
    live = json.loads((out / "metrics.json").read_text())["controllers"]["computed_torque"]
    from_file = json.loads((again / "metrics.json").read_text())["controllers"]["computed_torque"]
    for key in ("rms_error_mm", "max_error_mm", "max_abs_torque_nm", "samples", "missing_samples"):
        assert from_file[key] == live[key], key


def _start(module, domain, *params):
    cmd = [sys.executable, "-m", module, "--ros-args", "-r", "__ns:=/fivebar", "-p", "robot:=fivebar", *params]
    log = tempfile.TemporaryFile()
    proc = subprocess.Popen(cmd, env=env(domain), stdout=log, stderr=subprocess.STDOUT)
    proc.log = log
    return proc


def _output(proc):
    proc.log.seek(0)
    return proc.log.read().decode(errors="replace")[-3000:]


def test_record_closes_the_file_on_sigterm_and_a_kill_leaves_its_complete_chunks(tmp_path):
    """The record executable against a realtime bridge (1 kHz joint_states): SIGTERM ->
    exit 0 and a file with summary and indexes; SIGKILL -> every complete chunk readable,
    at most the chunk in progress lost."""
    from stack_bringup.rosbag2_mcap import read_bag

    domain = 61
    chunk = 16 * 1024
    closed, killed = tmp_path / "closed.mcap", tmp_path / "killed.mcap"
    recs = [_start("stack_bringup.record", domain, "-p", f"output:={p}", "-p", f"chunk_size:={chunk}",
                   "-p", "flush_period:=0.0", "-p", "mode:=realtime") for p in (closed, killed)]
    # a topic that is not one of the stack's: subscribed once it appears, with its publishers' QoS
    recs.append(_start("stack_bringup.record", domain, "-p", f"output:={tmp_path / 'rosout.mcap'}",
                       "-p", 'topics:=["/rosout"]'))
    bridge = _start("hw_bridge.bridge_node", domain, "-p", "mode:=realtime")
    procs = [*recs, bridge]
    try:
        t_end = time.time() + 90
        while time.time() < t_end and not (killed.exists() and killed.stat().st_size > 6 * chunk):
            assert all(p.poll() is None for p in procs), [_output(p) for p in procs]
            time.sleep(0.2)
        assert killed.stat().st_size > 6 * chunk, _output(recs[1])
        recs[1].send_signal(signal.SIGKILL)
        recs[0].send_signal(signal.SIGTERM)
        recs[2].send_signal(signal.SIGINT)
        assert recs[1].wait(20) == -signal.SIGKILL
        assert recs[0].wait(30) == 0, _output(recs[0])
        assert recs[2].wait(30) == 0, _output(recs[2])
    finally:
        for p in procs:
            if p.poll() is None:
                p.send_signal(signal.SIGINT)
        for p in procs:
            try:
                p.wait(20)
            except subprocess.TimeoutExpired:
                p.kill()

    # closed: a summary with statistics that agree with the messages in it
    with open(closed, "rb") as fh:
        reader = make_reader(fh, decoder_factories=[DecoderFactory()])
        stats = reader.get_summary().statistics
        msgs = list(reader.iter_decoded_messages(log_time_order=False))
        names = {m.name for m in reader.iter_metadata()}
    assert stats.message_count == len(msgs) > 100 and "rosbag2" in names
    js = [m for m in msgs if m.channel.topic == "/fivebar/joint_states"]
    assert js and np.all(np.diff([stamp_of(m.decoded_message) for m in js]) > 0)
    assert any(m.channel.topic == "/fivebar/bridge_state" for m in msgs)       # transient local: the current state

    # the discovered topic: rcl_interfaces/Log, reliable and transient local as /rosout is offered
    with open(tmp_path / "rosout.mcap", "rb") as fh:
        reader = make_reader(fh, decoder_factories=[DecoderFactory()])
        (ch,) = reader.get_summary().channels.values()
        logs = [m.decoded_message for m in reader.iter_decoded_messages()]
    assert ch.topic == "/rosout" and reader.get_summary().schemas[ch.schema_id].name == "rcl_interfaces/msg/Log"
    assert yaml.safe_load(ch.metadata["offered_qos_profiles"])[0]["durability"] == "transient_local"
    assert any("hw_bridge" in log.name for log in logs)

    # killed: no footer; read linearly, every complete chunk, the tail cut mid-chunk at most
    with open(killed, "rb") as fh:
        with pytest.raises(Exception):
            make_reader(fh).get_summary()
    rec = read_bag(str(killed))
    assert not rec.complete
    from mcap.records import Chunk, Message
    from mcap.stream_reader import StreamReader
    chunks, messages, end = 0, 0, 0
    with open(killed, "rb") as fh:
        try:
            for record in StreamReader(fh, emit_chunks=True).records:
                if isinstance(record, Chunk):
                    chunks += 1
                    end = fh.tell()
                elif isinstance(record, Message):
                    messages += 1
        except Exception:  # noqa: BLE001 - the truncated tail
            pass
    recorded = list(rec.messages())
    assert chunks >= 5 and len(recorded) > 100
    # all that is lost is less than one chunk (+ its message index records)
    assert killed.stat().st_size - end < 2 * chunk
    # and what was read decodes with the independent decoder, in order
    stamps = []
    with open(killed, "rb") as fh:
        from mcap.reader import NonSeekingReader
        try:
            for _, channel, message, msg in NonSeekingReader(fh, decoder_factories=[DecoderFactory()]) \
                    .iter_decoded_messages(log_time_order=False):
                if channel.topic == "/fivebar/joint_states":
                    stamps.append(stamp_of(msg))
        except Exception:  # noqa: BLE001
            pass
    assert len(stamps) > 100 and np.all(np.diff(stamps) > 0)
    assert len(stamps) == sum(1 for t, *_ in recorded if t == "/fivebar/joint_states")


_COUNTER = r"""
import json, signal, sys, time
import rclpy
from rclpy.qos import QoSProfile
from sensor_msgs.msg import JointState
from visualization_msgs.msg import MarkerArray
from ros_plumbing.cdr import header_stamp_ns
from ros_plumbing.node_main import make_executor
rclpy.init()
node = rclpy.create_node("default_qos_subscriber", namespace="/fivebar")
got = {"joint_states": [], "configuration": [], "markers": [], "marker_times": []}
qos = QoSProfile(depth=10)         # rclpy's default: reliable, volatile, keep last 10
node.create_subscription(JointState, "joint_states", lambda raw: got["joint_states"].append(header_stamp_ns(raw)),
                         qos, raw=True)
node.create_subscription(JointState, "configuration", lambda m: got["configuration"].append(
    (m.header.stamp.sec * 10**9 + m.header.stamp.nanosec, list(m.name), list(m.position))), qos)

def on_markers(arr):
    got["marker_times"].append(time.monotonic())
    mk = arr.markers
    got["markers"].append([(m.header.stamp.sec * 10**9 + m.header.stamp.nanosec, m.header.frame_id, m.type,
                            [m.pose.position.x, m.pose.position.y, m.pose.position.z],
                            [m.pose.orientation.x, m.pose.orientation.y, m.pose.orientation.z, m.pose.orientation.w],
                            [m.scale.x, m.scale.y, m.scale.z], [m.color.r, m.color.g, m.color.b]) for m in mk])

node.create_subscription(MarkerArray, "markers", on_markers, qos)
ex = make_executor()
ex.add_node(node)
stop = rclpy.task.Future()
signal.signal(signal.SIGINT, lambda *_: stop.done() or stop.set_result(True))
while not stop.done():
    ex.spin_until_future_complete(stop, timeout_sec=0.1)
print(json.dumps(got))
"""


def test_default_qos_subscriber_gets_joint_states_and_configuration_in_realtime(tmp_path):
    """Realtime run of the stack: a subscriber with rclpy's default QoS (reliable) in another
    process receives both streams; the rate (messages per second of the bridge's clock) is
    judged only when the hypervisor left the VM alone during the run."""
    from ros_plumbing.rt import cpu_jiffies, steal_percent

    domain = 62
    counter = subprocess.Popen([sys.executable, "-c", _COUNTER], env=env(domain), stdout=subprocess.PIPE,
                               stderr=subprocess.PIPE, text=True)
    try:
        j0 = cpu_jiffies()
        # about what a subscriber outside the stack receives, not about the stack's timing: it
        # asks the bringup only for the share of samples it judges (test_stack.py does the same)
        doc = bringup(tmp_path / "rt", domain, "realtime", 3.0,
                      "--min-applied-percent", "50", "--max-missing-percent", "50", loop_may_open=True)
        steal = steal_percent(j0, cpu_jiffies())
    finally:
        counter.send_signal(signal.SIGINT)             # it prints what it received and exits
    out, err = counter.communicate(timeout=120)
    assert counter.returncode == 0, err[-3000:]
    got = json.loads(out)
    stamps = {"joint_states": got["joint_states"], "configuration": [c[0] for c in got["configuration"]]}
    rates = {}
    for topic, values in stamps.items():
        assert len(values) > 0, f"the default-QoS subscriber got no {topic}"
        v = np.unique(values)
        rates[topic] = (len(v) - 1) / max((v[-1] - v[0]) * 1e-9, 1e-9)
    times = got["marker_times"]
    assert len(times) > 1, "no markers"
    rates["markers"] = (len(times) - 1) / max(times[-1] - times[0], 1e-9)
    print(f"default-QoS subscriber: joint_states {rates['joint_states']:.0f} Hz, configuration "
          f"{rates['configuration']:.0f} Hz, markers {rates['markers']:.1f} Hz ({len(stamps['joint_states'])} / "
          f"{len(stamps['configuration'])} / {len(times)} messages); hypervisor steal {steal} %")
    # the run was recorded in realtime too (best-effort subscriptions to the reliable streams)
    counts = doc["ros"]["recording"]["messages"]
    assert counts.get("/fivebar/joint_states", 0) > 0 and counts.get("/fivebar/configuration", 0) > 0
    check_markers(got["markers"], got["configuration"])
    if steal >= STEAL_LIMIT_PERCENT:
        pytest.skip(f"hypervisor steal {steal} % during the run: rates not judged")
    if not doc["ok"]:
        pytest.skip(f"the realtime loop did not hold on this machine now ({doc['error'][:200]}): rates not judged")
    assert rates["joint_states"] >= 500
    assert rates["configuration"] >= 30
    assert 10.0 <= rates["markers"] <= 25.0          # markers_rate 20 Hz (the default)


def check_markers(arrays, configurations):
    """Each MarkerArray is the robot at a configuration that was published: the end effector
    (red sphere) at the model's chi of that rho, the links as long as the description says,
    every pose finite and every quaternion a unit one, all in base_link."""
    desc = load_description("fivebar")
    m, p = desc.model, desc.model.params
    by_stamp = {c[0]: c for c in configurations}
    checked = 0
    for arr in arrays:
        stamp = arr[0][0]
        assert all(mk[0] == stamp and mk[1] == "base_link" for mk in arr)
        for _, _, _, pos, quat, scale, _ in arr:
            assert np.all(np.isfinite(pos)) and abs(np.dot(quat, quat) - 1.0) < 1e-9 and min(scale) > 0
        if stamp not in by_stamp:
            continue                 # a configuration the subscriber did not keep (reliable depth 10)
        _, names, position = by_stamp[stamp]
        assert names == list(m.joint_names) + list(m.passive_names)
        rho = np.array(position)
        chi = m.pose_of(rho)
        effector = [mk for mk in arr if mk[2] == 2 and mk[6][0] > 0.8]                  # SPHERE, red
        assert len(effector) == 1 and np.allclose(effector[0][3], [chi[0], chi[1], 0.0], atol=1e-9)
        lengths = sorted(mk[5][2] for mk in arr if mk[2] == 3 and mk[5][2] > 0.05)    # CYLINDERs: links
        assert np.allclose(lengths, sorted([p.l1, p.l2, p.l3, p.l4]))
        link1 = [mk for mk in arr if mk[2] == 3 and abs(mk[3][2]) < 1e-12 and abs(mk[5][2] - p.l1) < 1e-12]
        centre = np.array([-p.l0, 0.0, 0.0]) + 0.5 * p.l1 * np.array([np.cos(rho[0]), np.sin(rho[0]), 0.0])
        assert any(np.allclose(mk[3], centre, atol=1e-9) for mk in link1)
        checked += 1
    assert checked > 0, "no MarkerArray matched a received configuration"
