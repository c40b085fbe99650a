"""PNG plots of closed-loop runs (matplotlib, imported when called): path, error norm, efforts."""
from __future__ import annotations

import os

import numpy as np

from .summary import split_pose_indices


def write_plots(out_dir: str, records: dict, pose_names, effort_units, angular_indices=()) -> list[str]:
    """Figures like thesis 4.9-4.15 (path, error norm, efforts).  Returns the files."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    os.makedirs(out_dir, exist_ok=True)
    files = []
    n = len(pose_names)
    lin, ang = split_pose_indices(angular_indices, n)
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
