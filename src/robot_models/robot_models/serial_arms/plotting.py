"""Plot of grasp runs (matplotlib, imported when called)."""
from __future__ import annotations


def plot_grasp(records: dict, path: str) -> str:
    """Motor torques of both phases for several grasp runs (label -> GraspRecord) into a PNG."""
    import matplotlib
    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(3, 1, figsize=(9, 9), sharex=True)
    styles = ["-", "--", ":", "-."]
    for i, (label, r) in enumerate(records.items()):
        ls = styles[i % len(styles)]
        axes[0].plot(r.t, r.tau[:, 0], ls, lw=1.0, label=label)
        axes[1].plot(r.t, r.tau[:, 1], ls, lw=1.0, label=label)
        sel = r.phase == 1
        axes[2].plot(r.t[sel], r.lam[sel, 1], ls, lw=1.0, label=label)
    first = next(iter(records.values()))
    for ax in axes:
        ax.axvline(first.switch_time, color="k", lw=0.8, alpha=0.6)
        ax.grid(True, alpha=0.3)
    axes[0].set_ylabel("τ1 shoulder [N·m]")
    axes[1].set_ylabel("τ2 elbow [N·m]")
    axes[2].set_ylabel("surface force on tool, normal [N]")
    axes[2].set_xlabel("t [s]  (open phase | closed phase)")
    axes[0].legend(fontsize=8)
    axes[0].set_title("Serial2R grasp task: motor torques in the open and the closed phase")
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
