"""Figures of simulated runs (PNG): the paper's Fig. 3, our error-vs-claim figure, and the
plots of a ``swarm sim --save`` result. Recordings are drawn by ``logs.run_report``."""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np

from logs.plots import draw_trajectories, error_curves, pyplot, save_figure
from swarm.kernel.errors import UsageError


def paper_figure(results: list[dict], path: Path) -> Path:
    """Fig. 3: (a-c) waypoints of 1, 2, 3 UAVs, (d) RMSE = sqrt(trace P) and the true error."""
    plt = pyplot()
    fig, axes = plt.subplots(2, 2, figsize=(11, 10))
    for ax, res, tag in zip(axes.ravel()[:3], results, "abc"):
        plural = "s" if res["uavs"] > 1 else ""
        draw_trajectories(ax, res["trace"], res.get("truth"),
                           f"({tag}) waypoints of {res['uavs']} UAV{plural}")
    ax = axes.ravel()[3]
    for res in results:
        err, claim = error_curves(res["trace"], res.get("truth"))
        steps = np.arange(1, len(claim) + 1)
        line, = ax.semilogy(steps, claim, lw=1.5, label=f"N={res['uavs']} sqrt(trace P)")
        if err is not None:
            ax.semilogy(steps, np.maximum(err, 1e-3), "--", color=line.get_color(), lw=1,
                        label=f"N={res['uavs']} true error")
    ax.set_title("(d) RMSE (filter's claim) and true error")
    ax.set_xlabel("step k")
    ax.set_ylabel("m")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    save_figure(fig, path, dpi=110)
    return path


def claim_figure(summaries: list[dict], path: Path) -> Path:
    """Per planner: true error (median, RMSE) vs. the filter's claim vs. the PCRLB."""
    plt = pyplot()
    n = len(summaries)
    cols = min(n, 2)
    rows = math.ceil(n / cols)
    fig, axes = plt.subplots(rows, cols, figsize=(6 * cols, 4.2 * rows), squeeze=False)
    for ax, s in zip(axes.ravel(), summaries):
        per = s["per_step"]
        k = [p["step"] for p in per]
        ax.semilogy(k, [p["median_error_m"] for p in per], label="median true error")
        ax.semilogy(k, [p["rmse_true_m"] for p in per], label="true RMSE")
        ax.semilogy(k, [p["sqrt_trace_p_m"] for p in per], "--", label="mean sqrt(trace P)")
        ax.semilogy(k, [p["pcrlb_m"] for p in per], ":", color="k", label="PCRLB")
        ax2 = ax.twinx()
        ax2.plot(k, [100 * p["frac_within_100m"] for p in per], color="tab:green", alpha=0.35)
        ax2.set_ylim(0, 101)
        ax2.set_ylabel("% within 100 m", color="tab:green")
        ax.set_title(f"{s['planner']} / {s['estimator']}, N={s['uavs']}, {s['runs']} runs")
        ax.set_xlabel("step k")
        ax.set_ylabel("m")
        ax.grid(True, which="both", alpha=0.3)
        ax.legend(fontsize=8, loc="upper right")
    for ax in axes.ravel()[n:]:
        ax.axis("off")
    fig.tight_layout()
    save_figure(fig, path, dpi=110)
    return path


def report_sim_result(path: Path, out: Path) -> list[Path]:
    """Figures of a ``swarm sim --save`` result: trajectories and errors (with a trace),
    the per-step statistics."""
    try:
        data = json.loads(path.read_text())
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise UsageError(f"{path}: not a swarm sim result: {exc}") from None
    if not isinstance(data, dict) or "per_step" not in data:
        raise UsageError(f"{path}: not a swarm sim result (no per_step)")
    made = []
    if data.get("trace"):
        plt = pyplot()
        fig, (a, b) = plt.subplots(1, 2, figsize=(12, 5.5))
        draw_trajectories(a, data["trace"], data.get("truth"),
                           f"N={data['uavs']} {data['estimator']}/{data['planner']}")
        err, claim = error_curves(data["trace"], data.get("truth"))
        k = np.arange(1, len(claim) + 1)
        b.semilogy(k, claim, label="sqrt(trace P)")
        if err is not None:
            b.semilogy(k, np.maximum(err, 1e-3), label="true error")
        b.semilogy(k, [p["pcrlb_m"] for p in data["per_step"]], ":", color="k", label="PCRLB")
        b.set_xlabel("step k")
        b.set_ylabel("m")
        b.grid(True, which="both", alpha=0.3)
        b.legend()
        fig.tight_layout()
        p = out / f"{path.stem}_run.png"
        save_figure(fig, p, dpi=110)
        made.append(p)
    made.append(claim_figure([data], out / f"{path.stem}_errors.png"))
    return made
