"""The report of a recorded run of the stack: ``metrics.json``, ``summary.md`` and the plots.

    python -m stack_bringup.report RUN.mcap --out DIR [--no-plots]

reads a recording (``run.mcap`` of the bringup, or any recording of the stack's topics made
with ``ros2 run stack_bringup record``) and writes what the bringup writes: the tracking
figures of :func:`robot_models.reports.metrics` from ``controller_state``, the last
``/diagnostics`` of every node of the robot, and, where the bringup recorded them, the
exit codes and CPU use of its processes.  The bringup itself writes its report with
:func:`write_report` from the file it recorded, so the two are the same computation.

Samples are indexed by their stamp, ``k = (t_k - t_0) / dt`` with ``t_0`` the stamp of the
first ``controller_state``, so a lost or repeated message cannot shift the record; the
samples missing from ``[0, duration]`` are counted (``missing_samples``).  The run's robot,
controller, mode and duration come from the recording's run information where the bringup
wrote it; otherwise from the topic names and the controller's diagnostics, the duration
from the recorded stamps.
"""
from __future__ import annotations

import argparse
import json
import os
import sys
from array import array

import numpy as np

from robot_models.description import load_description
from robot_models.reports import metrics, write_metrics, write_plots, write_summary

from ros_plumbing.cdr import parse_float64_multiarray
from ros_plumbing.messages import STAMP_WORDS

from .rosbag2_mcap import BagError, Recording, read_bag

DT = 1e-3


def run_record(model, stamps, rows, duration: float, chain=None, dt: float = DT, t0: int | None = None):
    """(RunRecord, missing samples, samples received) from the ``controller_state`` messages
    of a run, in the order they arrived: ``stamps`` (ns) and ``rows`` (the data after the
    stamp words: e, e_dot, tau, chi, chi_d, then the law's internal state).

    A repeated sample replaces the earlier one (:func:`record_of`).  The law's internal
    state (e.g. the adaptive estimate) is kept every 10th sample."""
    n = model.n
    dt_ns = int(round(dt * 1e9))
    N = int(round(duration / dt)) + 1
    c = np.full((N, 5 * n), np.nan)
    internal = []
    received = 0
    if t0 is None:
        t0 = stamps[0] if len(stamps) else 0
    for stamp, row in zip(stamps, rows):
        k = (stamp - t0) // dt_ns
        if not 0 <= k < N:
            continue
        c[k] = row[:5 * n]
        if len(row) > 5 * n and k % 10 == 0:
            internal.append(np.asarray(row[5 * n:]))
        received += 1
    rec, missing = record_of(model, c, internal, chain, dt_ns)
    return rec, missing, received


def record_of(model, c, internal, chain=None, dt_ns: int = int(round(DT * 1e9))):
    """(RunRecord, missing samples) of ``c``: one row per sample of the experiment (e,
    e_dot, tau, chi, chi_d of ``controller_state``; NaN where none was received) and the
    law's internal state of every 10th sample.  The applied effort is the commanded one
    through the signal chain's limit, DAC and amplifier arithmetic (what the bridge
    reports in joint_states.effort too); samples without a command count as zero."""
    from robot_models.simulation import RunRecord

    n = model.n
    N = len(c)
    missing = int(np.isnan(c[:, 0]).sum())
    tau_cmd = np.nan_to_num(c[:, 2 * n:3 * n])
    tau_applied = tau_cmd.copy()
    if chain is not None:
        for k in range(N):
            tau_applied[k] = chain.dac_to_effort(chain.command_effort(tau_cmd[k])[0])[0]
    rec = RunRecord(robot=model.name, controller="", hardware_effects=True, dt=dt_ns * 1e-9,
                    t=np.arange(N) * dt_ns * 1e-9, chi=c[:, 3 * n:4 * n], chi_true=c[:, 3 * n:4 * n],
                    chi_d=c[:, 4 * n:5 * n], tau_cmd=c[:, 2 * n:3 * n], tau_applied=tau_applied,
                    q=np.full((N, n), np.nan))
    if len(internal) and len({len(r) for r in internal}) == 1:     # one law (no live switch)
        rec.internal["theta_hat"] = np.array(internal)
    return rec, missing


def _path_start(raw) -> int | None:
    """``t0_ns`` of a serialized trajectory_state, when the path has started (else None)."""
    from diagnostic_msgs.msg import DiagnosticStatus
    from rclpy.serialization import deserialize_message

    from ros_plumbing import trajectory_state
    try:
        st, _ = trajectory_state.decode(deserialize_message(raw, DiagnosticStatus))
    except Exception:  # noqa: BLE001 - one malformed message does not spoil the report
        return None
    return st.t0_ns if st is not None and st.started else None


def _robot_of(recording: Recording) -> str:
    for topic in recording.types:
        if topic.endswith("/controller_state"):
            return topic[:-len("/controller_state")].strip("/")
    raise BagError(f"{recording.path}: no controller_state topic recorded")


def _latest_diagnostics(raws, out: dict | None = None) -> dict[str, dict]:
    """The last values of each DiagnosticStatus in the ``/diagnostics`` messages (into ``out``)."""
    from diagnostic_msgs.msg import DiagnosticArray
    from rclpy.serialization import deserialize_message

    out = {} if out is None else out
    for raw in raws:
        try:
            msg = deserialize_message(raw, DiagnosticArray)
        except Exception:  # noqa: BLE001 - one malformed message does not spoil the report
            continue
        for st in msg.status:
            out[st.name] = {kv.key: kv.value for kv in st.values}
            out[st.name]["_message"] = st.message
    return out


def analyse(recording: Recording) -> dict:
    """Everything the report needs from a recording (see the module docstring)."""
    info = recording.run_info()
    robot = info.get("robot") or _robot_of(recording)
    desc = load_description(robot)
    n = desc.model.n
    state_topic = f"/{robot}/controller_state"
    traj_topic = f"/{robot}/trajectory_state"
    t0 = None                  # the experiment's first sample: where the trajectory started its path
    # the file is streamed and each controller_state kept in flat arrays (8 bytes a number):
    # an hour of run is 3.6 million of them
    stamps, head, tail, tail_len = array("q"), array("d"), array("d"), array("q")
    arrivals, diagnostics, counts = [0, 0], {}, {}
    for topic, log_time, publish_time, data in recording.messages():
        counts[topic] = counts.get(topic, 0) + 1
        if topic == state_topic:
            parsed = parse_float64_multiarray(data)
            if parsed is None or len(parsed[1]) < STAMP_WORDS + 5 * n:
                continue
            words = parsed[1]
            stamps.append(int(words[0]) * 1_000_000_000 + int(words[1]))
            head.frombytes(np.ascontiguousarray(words[STAMP_WORDS:STAMP_WORDS + 5 * n], dtype=float).tobytes())
            extra = words[STAMP_WORDS + 5 * n:]
            tail.frombytes(np.ascontiguousarray(extra, dtype=float).tobytes())
            tail_len.append(len(extra))
            if len(stamps) == 1:
                arrivals[0] = log_time
            arrivals[1] = log_time
        elif topic == "/diagnostics":
            _latest_diagnostics((data,), diagnostics)
        elif topic == traj_topic and t0 is None:
            t0 = _path_start(data)
    stamps = np.frombuffer(stamps, dtype=np.int64) if stamps else np.zeros(0, dtype=np.int64)
    rows = _rows(head, tail, tail_len, 5 * n)
    prefix = f"{robot}/"
    diag = {}
    for name, values in diagnostics.items():
        key = name.lstrip("/")
        if key.startswith(prefix):
            diag[key[len(prefix):].split(":")[0]] = values
    controller = info.get("controller") or diag.get("controller", {}).get("controller", "unknown")
    if "duration" in info:
        duration = float(info["duration"])
    else:
        duration = (stamps[-1] - stamps[0]) * 1e-9 if stamps else 0.0
    rec, missing, received = run_record(desc.model, stamps, rows, duration, desc.chain, t0=t0)
    span = (arrivals[1] - arrivals[0]) * 1e-9 if len(stamps) > 1 else 0.0
    return {"robot": robot, "desc": desc, "controller": controller, "info": info, "record": rec,
            "missing": missing, "received": received, "diagnostics": diag, "counts": counts,
            "samples_per_second": round(len(stamps) / max(span, 1e-9), 1) if len(stamps) else 0.0}


def _rows(head: array, tail: array, tail_len: array, width: int):
    """The rows of :func:`run_record` (``width`` words, then the law's internal state) from
    the flat arrays :func:`analyse` keeps, one at a time."""
    h = np.frombuffer(head, dtype=float).reshape(-1, width) if head else np.zeros((0, width))
    t = np.frombuffer(tail, dtype=float) if tail else np.zeros(0)
    ends = np.cumsum(np.frombuffer(tail_len, dtype=np.int64)) if tail_len else np.zeros(0, int)
    start = 0
    for i in range(len(h)):
        end = int(ends[i])
        yield np.concatenate((h[i], t[start:end])) if end > start else h[i]
        start = end


def write_report(recording: Recording, out: str, plots: bool = True) -> dict:
    """Write metrics.json, summary.md and the plots of ``recording`` into ``out``; returns the
    metrics document."""
    a = analyse(recording)
    robot, controller, rec, desc = a["robot"], a["controller"], a["record"], a["desc"]
    info, result = a["info"], recording.outcome()
    rec.controller = controller
    if controller != "adaptive":
        rec.internal.pop("theta_hat", None)
    status = result.get("status", "ok" if a["received"] else "failed")
    why = result.get("why", "" if a["received"] else "no controller_state recorded")
    rec.ok = status == "ok"
    rec.reason = why
    m = metrics(rec, desc.model.angular_pose_indices, desc.model.effort_units)
    m["missing_samples"] = a["missing"]
    mode, backend = info.get("mode", "unknown"), info.get("backend", "unknown")
    ros = {"mode": mode, "backend": backend}
    if "wall_time_s" in result:
        ros["wall_time_s"] = float(result["wall_time_s"])
    ros["samples_per_second"] = a["samples_per_second"]
    for key in ("exit_codes", "cpu_percent", "cpu_percent_running"):
        if key in result:
            ros[key] = json.loads(result[key])
    ros["diagnostics"] = a["diagnostics"]
    ros["recording"] = {"file": os.path.basename(recording.path), "complete": recording.complete,
                        "messages": a["counts"]}
    source = info.get("source", "stack_bringup.report")
    doc_extra = {"source": f"{source} (report of the recording {os.path.basename(recording.path)})", "ros": ros}
    if status != "ok":
        doc_extra["error"] = why
        if "logs" in result:
            doc_extra["logs"] = json.loads(result["logs"])
    os.makedirs(out, exist_ok=True)
    write_metrics(out, robot, {controller: m}, doc_extra)
    notes = f"{a['received']} samples recorded, {a['missing']} missing."
    if "log_files" in result:
        notes += f" Process logs: {result['log_files']}."
    write_summary(out, robot, {controller: m}, f"{robot}: ROS 2 stack, {controller}, {mode} mode, {backend} backend",
                  notes=notes)
    if plots and a["received"]:
        write_plots(out, {controller: rec}, desc.model.pose_names, desc.model.effort_units,
                    desc.model.angular_pose_indices)
    return {"robot": robot, "controllers": {controller: m}, **doc_extra}


def main(argv=None) -> int:
    ap = argparse.ArgumentParser(prog="report", description=__doc__,
                                 formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("recording", help="an MCAP recording (run.mcap of the bringup, or of `record`)")
    ap.add_argument("--out", default=None, help="output directory (default: the recording's directory)")
    ap.add_argument("--no-plots", action="store_true")
    args = ap.parse_args(argv)
    try:
        recording = read_bag(args.recording)
        out = args.out or os.path.dirname(os.path.abspath(args.recording))
        doc = write_report(recording, out, plots=not args.no_plots)
    except (BagError, OSError, ValueError) as exc:
        print(f"error: {exc}", file=sys.stderr)
        return 2
    m = next(iter(doc["controllers"].values()))
    print(json.dumps({"out": out, "rms_error_mm": m["rms_error_mm"], "max_error_mm": m["max_error_mm"],
                      "missing_samples": m["missing_samples"], "complete": recording.complete,
                      "error": doc.get("error")}))
    return 0 if "error" not in doc else 1


if __name__ == "__main__":
    sys.exit(main())
