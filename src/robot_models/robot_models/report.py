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


def _split(model_or_angular, n):
    ang = tuple(model_or_angular)
    lin = tuple(i for i in range(n) if i not in ang)
    return lin, ang


def metrics(record, angular_indices: Iterable[int] = (), effort_units=None) -> dict:
    """Tracking and effort figures of one :class:`~robot_models.simulation.RunRecord`."""
    n = record.chi_d.shape[1]
    lin, ang = _split(angular_indices, n)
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


def write_plots(out_dir: str, records: dict, pose_names, effort_units, angular_indices=()) -> list[str]:
    """Figures like thesis 4.9-4.15 (path, error norm, efforts).  Returns the files."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    os.makedirs(out_dir, exist_ok=True)
    files = []
    n = len(pose_names)
    lin, ang = _split(angular_indices, n)
    i0, i1 = lin[0], lin[1]

    fig, ax = plt.subplots(figsize=(6, 6))
    first = next(iter(records.values()))
    ax.plot(1e3 * first.chi_d[:, i0], 1e3 * first.chi_d[:, i1], "k--", lw=1.5, label="desired")
    for name, r in records.items():
        ax.plot(1e3 * r.chi[:, i0], 1e3 * r.chi[:, i1], lw=0.9, label=name)
    ax.set_xlabel(f"{pose_names[i0]} [mm]")
    ax.set_ylabel(f"{pose_names[i1]} [mm]")
    ax.set_aspect("equal", adjustable="datalim")
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=8)
    ax.set_title("End-effector path (cf. thesis fig. 4.9, 4.10)")
    fig.tight_layout()
    files.append(os.path.join(out_dir, "path.png"))
    fig.savefig(files[-1], dpi=110)
    plt.close(fig)

    fig, ax = plt.subplots(figsize=(8, 4))
    for name, r in records.items():
        e = r.chi_d[:, list(lin)] - r.chi[:, list(lin)]
        ax.plot(r.t, 1e3 * np.linalg.norm(e, axis=1), lw=0.8, label=name)
    ax.set_xlabel("t [s]")
    ax.set_ylabel("‖position error‖ [mm]")
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=8)
    ax.set_title("Tracking-error norm (cf. thesis fig. 4.11, 4.12)")
    fig.tight_layout()
    files.append(os.path.join(out_dir, "error_norm.png"))
    fig.savefig(files[-1], dpi=110)
    plt.close(fig)

    if ang:
        fig, ax = plt.subplots(figsize=(8, 4))
        for name, r in records.items():
            e = r.chi_d[:, list(ang)] - r.chi[:, list(ang)]
            e = (e + np.pi) % (2 * np.pi) - np.pi
            ax.plot(r.t, 1e3 * np.linalg.norm(e, axis=1), lw=0.8, label=name)
        ax.set_xlabel("t [s]")
        ax.set_ylabel("‖orientation error‖ [mrad]")
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize=8)
        fig.tight_layout()
        files.append(os.path.join(out_dir, "orientation_error_norm.png"))
        fig.savefig(files[-1], dpi=110)
        plt.close(fig)

        # each angle against time, desired dashed (cf. thesis fig. 5.5)
        fig, axes = plt.subplots(len(ang), 1, figsize=(8, 2.2 * len(ang)), sharex=True, squeeze=False)
        for ax, i in zip(axes[:, 0], ang):
            ax.plot(first.t, 1e3 * first.chi_d[:, i], "k--", lw=1.2, label="desired")
            for name, r in records.items():
                ax.plot(r.t, 1e3 * r.chi[:, i], lw=0.8, label=name)
            ax.set_ylabel(f"{pose_names[i]} [mrad]")
            ax.grid(True, alpha=0.3)
        axes[0, 0].legend(fontsize=7, ncol=4)
        axes[-1, 0].set_xlabel("t [s]")
        fig.tight_layout()
        files.append(os.path.join(out_dir, "angles.png"))
        fig.savefig(files[-1], dpi=110)
        plt.close(fig)

    if len(lin) >= 3:
        # spatial path of the end effector (cf. thesis fig. 5.4)
        i2 = lin[2]
        fig = plt.figure(figsize=(6, 5.5))
        ax = fig.add_subplot(projection="3d")
        ax.plot(1e3 * first.chi_d[:, i0], 1e3 * first.chi_d[:, i1], 1e3 * first.chi_d[:, i2], "k--", lw=1.2,
                label="desired")
        for name, r in records.items():
            ax.plot(1e3 * r.chi[:, i0], 1e3 * r.chi[:, i1], 1e3 * r.chi[:, i2], lw=0.8, label=name)
        ax.set_xlabel(f"{pose_names[i0]} [mm]")
        ax.set_ylabel(f"{pose_names[i1]} [mm]")
        ax.set_zlabel(f"{pose_names[i2]} [mm]")
        ax.legend(fontsize=7)
        fig.tight_layout()
        files.append(os.path.join(out_dir, "path_3d.png"))
        fig.savefig(files[-1], dpi=110)
        plt.close(fig)

    for name, r in records.items():
        fig, ax = plt.subplots(figsize=(8, 3.5))
        for j in range(r.tau_applied.shape[1]):
            ax.plot(r.t, r.tau_applied[:, j], lw=0.8, label=f"τ{j + 1} [{effort_units[j]}]")
        ax.set_xlabel("t [s]")
        ax.set_ylabel("applied effort")
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize=8, ncol=min(6, r.tau_applied.shape[1]))
        ax.set_title(f"Efforts, {name} (cf. thesis fig. 4.13-4.15)")
        fig.tight_layout()
        files.append(os.path.join(out_dir, f"efforts_{name}.png"))
        fig.savefig(files[-1], dpi=110)
        plt.close(fig)
    return files
