"""Drawing helpers shared by the reports (matplotlib, Agg backend: no screen needed)."""

from __future__ import annotations

import numpy as np


def pyplot():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def draw_trajectories(ax, trace: list[dict], truth, title: str) -> None:
    ids = sorted({j for rec in trace for j in rec["uavs"]}, key=int)
    for j in ids:
        pts = np.array([rec["uavs"][j] for rec in trace if j in rec["uavs"]]) / 1000.0
        line, = ax.plot(pts[:, 0], pts[:, 1], ".-", ms=3, lw=1, label=f"UAV {j}")
        ax.plot(pts[0, 0], pts[0, 1], "o", color=line.get_color(), ms=6)
    est = np.array([rec["estimate"] for rec in trace]) / 1000.0
    ax.plot(est[:, 0], est[:, 1], ":", color="grey", lw=1, label="estimate track")
    ax.plot(est[-1, 0], est[-1, 1], "x", color="k", ms=9, mew=2, label="final estimate")
    if truth is not None:
        ax.plot(truth[0] / 1000.0, truth[1] / 1000.0, "*", color="red", ms=14, label="source")
    ax.set_title(title)
    ax.set_xlabel("x [km]")
    ax.set_ylabel("y [km]")
    ax.set_aspect("equal", adjustable="datalim")
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=7, loc="best")


def error_curves(trace, truth):
    est = np.array([rec["estimate"] for rec in trace])
    P = np.array([rec["P"] for rec in trace])
    err = np.linalg.norm(est - np.asarray(truth)[None, :], axis=1) if truth is not None else None
    return err, np.sqrt(np.trace(P, axis1=1, axis2=2))


NUISANCE_LABELS = {"pt_dbm": ("transmit power Pt", "dBm"),
                   "path_loss_exponent": ("path-loss exponent λ", "")}


def draw_nuisance(axes, trace: list[dict], true_values: dict) -> bool:
    """The posterior mean ± 2 sd of each estimated channel parameter against step, beside its
    true value (the sensors'); False when nothing was estimated."""
    names = sorted({n for r in trace for n in r.get("nuisance", {})})
    if not names:
        return False
    for ax, name in zip(axes, names):
        pts = [(r["step"], *r["nuisance"][name]) for r in trace if name in r.get("nuisance", {})]
        k = np.array([p[0] for p in pts])
        m = np.array([p[1] for p in pts])
        sd = np.array([p[2] for p in pts])
        label, unit = NUISANCE_LABELS.get(name, (name, ""))
        ax.plot(k, m, label="posterior mean")
        ax.fill_between(k, m - 2 * sd, m + 2 * sd, alpha=0.25, label="± 2 sd")
        if name in true_values:
            ax.axhline(true_values[name], color="red", ls="--", label="true (the sensors')")
        ax.set_xlabel("step k")
        ax.set_ylabel(f"{label} [{unit}]" if unit else label)
        ax.set_title(f"{label}: estimated")
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize=8)
    for ax in axes[len(names):]:
        ax.axis("off")
    return True


def save_figure(fig, path, dpi: int = 110) -> None:
    """Write a figure whole or not at all (a full disk must not leave half a PNG), and
    close it."""
    from pathlib import Path

    from swarm.kernel.files import temporary_beside

    path = Path(path)
    tmp = temporary_beside(path)
    try:
        fig.savefig(tmp, dpi=dpi, format=path.suffix.lstrip(".") or "png")
        tmp.replace(path)
    finally:
        tmp.unlink(missing_ok=True)
        import matplotlib.pyplot as plt

        plt.close(fig)

