"""Metrics, Markdown summary and plots of closed-loop runs.

Shared by the in-process simulator (:mod:`robot_models.simulate`) and the ROS 2
bringup (``pose_control``), so both write the same ``metrics.json`` shape::

    {"robot": "fivebar",
     "controllers": {"<name>": {"rms_error_mm": float, "max_error_mm": float,
                                "max_abs_torque_nm": [float, ...],
                                "hardware_effects": bool, ...}}}

``rms_error_mm`` is the RMS over the whole run of the norm of the *position* error
(the non-angular pose coordinates) as the controller measured it, like Table 4.3.
Runs of robots with angular pose coordinates add ``rms_orientation_error_mrad``.
"""
from __future__ import annotations

import json
import math
import os
from typing import Iterable

import numpy as np

#: thesis Table 4.3: measured RMS of the tracking-error norm on the prototype (mm)
THESIS_TABLE_4_3 = {
    "pd": {"rms_mm": 0.59486, "gains": "Kp = diag(506), Kv = diag(13)"},
    "pid": {"rms_mm": 0.57582, "gains": "Kp = diag(525), Kv = diag(13), Ki = diag(13)"},
    "pd_precompensation": {"rms_mm": 0.54592, "gains": "Kp = diag(536), Kv = diag(13)"},
    "computed_torque": {"rms_mm": 0.47472, "gains": "Kp = diag(2530), Kv = diag(73)"},
    "adaptive": {"rms_mm": 0.45505, "gains": "Lambda = diag(70), Kd = diag(5), Gamma = 1e-4 A"},
}


def split_pose_indices(model_or_angular, n):
    """(position indices, angle indices) of an n-dimensional pose with the given angular ones."""
    ang = tuple(model_or_angular)
    lin = tuple(i for i in range(n) if i not in ang)
    return lin, ang


def metrics(record, angular_indices: Iterable[int] = (), effort_units=None) -> dict:
    """Tracking and effort figures of one :class:`~robot_models.simulation.RunRecord`."""
    n = record.chi_d.shape[1]
    lin, ang = split_pose_indices(angular_indices, n)
    e = record.chi_d - record.chi
    for i in ang:
        e[:, i] = (e[:, i] + np.pi) % (2 * np.pi) - np.pi
    e_true = record.chi_d - record.chi_true
    for i in ang:
        e_true[:, i] = (e_true[:, i] + np.pi) % (2 * np.pi) - np.pi
    pos = np.linalg.norm(e[:, list(lin)], axis=1)
    pos_true = np.linalg.norm(e_true[:, list(lin)], axis=1)
    finite = np.isfinite(pos)
    out = {
        "rms_error_mm": float(1e3 * math.sqrt(np.mean(pos[finite] ** 2))) if finite.any() else float("nan"),
        "max_error_mm": float(1e3 * np.max(pos[finite])) if finite.any() else float("nan"),
        "rms_error_true_mm": float(1e3 * math.sqrt(np.nanmean(pos_true ** 2))),
        "max_abs_torque_nm": [float(v) for v in np.max(np.abs(record.tau_applied), axis=0)],
        "hardware_effects": bool(record.hardware_effects),
        "duration_s": float(record.t[-1]) if record.samples else 0.0,
        "samples": record.samples,
        "ok": bool(record.ok),
    }
    if effort_units is not None:
        out["effort_units"] = list(effort_units)
    if ang:
        o = np.linalg.norm(e[:, list(ang)], axis=1)
        out["rms_orientation_error_mrad"] = float(1e3 * math.sqrt(np.nanmean(o ** 2)))
        out["max_orientation_error_mrad"] = float(1e3 * np.nanmax(o))
    if record.reason:
        out["note"] = record.reason
    if record.control_failures:
        out["control_failures"] = int(record.control_failures)
    if record.saturations:
        out["saturated_samples"] = int(record.saturations)
    if record.wall_time > 0 and record.samples > 1:
        out["real_time_factor"] = float(record.t[-1] / record.wall_time)
    for name, vals in record.internal.items():
        if name == "theta_hat" and len(vals):
            out["theta_hat_final"] = [float(v) for v in vals[-1]]
            out["theta_hat_max_abs"] = float(np.max(np.abs(vals)))
    return out


def write_metrics(out_dir: str, robot: str, per_controller: dict, extra: dict | None = None) -> str:
    os.makedirs(out_dir, exist_ok=True)
    doc = {"robot": robot, "controllers": per_controller}
    if extra:
        doc.update(extra)
    path = os.path.join(out_dir, "metrics.json")
    with open(path, "w", encoding="utf-8") as fh:
        json.dump(doc, fh, indent=2, sort_keys=False)
        fh.write("\n")
    return path


def write_summary(out_dir: str, robot: str, per_controller: dict, title: str, notes: str = "") -> str:
    lines = [f"# {title}", ""]
    have_thesis = robot == "fivebar"
    head = "| controller | RMS ‖χ̃‖ [mm] | max ‖χ̃‖ [mm] | max abs effort | hardware effects |"
    sep = "|---|---|---|---|---|"
    if have_thesis:
        head += " thesis Table 4.3 RMS [mm] | sim / thesis |"
        sep += "---|---|"
    lines += [head, sep]
    for name, m in per_controller.items():
        effort = ", ".join(f"{v:.3f}" for v in m["max_abs_torque_nm"])
        row = (f"| {name} | {m['rms_error_mm']:.4f} | {m['max_error_mm']:.4f} | {effort} | "
               f"{'yes' if m['hardware_effects'] else 'no'} |")
        if have_thesis:
            th = THESIS_TABLE_4_3.get(name)
            if th:
                row += f" {th['rms_mm']:.5f} | {m['rms_error_mm'] / th['rms_mm']:.2f} |"
            else:
                row += " – (not run in the thesis) | – |"
        lines.append(row)
    if any("rms_orientation_error_mrad" in m for m in per_controller.values()):
        lines += ["", "| controller | RMS orientation error [mrad] | max [mrad] |", "|---|---|---|"]
        for name, m in per_controller.items():
            if "rms_orientation_error_mrad" in m:
                lines.append(f"| {name} | {m['rms_orientation_error_mrad']:.4f} | "
                             f"{m['max_orientation_error_mrad']:.4f} |")
    if have_thesis:
        order = [k for k in THESIS_TABLE_4_3 if k in per_controller]
        by_sim = sorted(order, key=lambda k: per_controller[k]["rms_error_mm"])
        by_thesis = sorted(order, key=lambda k: THESIS_TABLE_4_3[k]["rms_mm"])
        lines += ["", f"Order by RMS, simulation: {' < '.join(by_sim)}",
                  f"Order by RMS, thesis:     {' < '.join(by_thesis)}"]
    if notes:
        lines += ["", notes]
    path = os.path.join(out_dir, "summary.md")
    with open(path, "w", encoding="utf-8") as fh:
        fh.write("\n".join(lines) + "\n")
    return path
