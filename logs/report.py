"""Reports: the paper's Fig. 3, our error-vs-claim figure, and plots of recorded runs (PNG).

``swarm report --paper`` runs the missions itself; ``swarm report FILE`` draws from a
``swarm sim --save`` result (.json) or a recording (.mcap).
"""

from __future__ import annotations

import json
import math
import sys
from pathlib import Path

import numpy as np

from swarm.errors import UsageError


def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _draw_trajectories(ax, trace: list[dict], truth, title: str) -> None:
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


def _error_curves(trace, truth):
    est = np.array([rec["estimate"] for rec in trace])
    P = np.array([rec["P"] for rec in trace])
    err = np.linalg.norm(est - np.asarray(truth)[None, :], axis=1) if truth is not None else None
    return err, np.sqrt(np.trace(P, axis1=1, axis2=2))


def paper_figure(results: list[dict], path: Path) -> Path:
    """Fig. 3: (a-c) waypoints of 1, 2, 3 UAVs, (d) RMSE = sqrt(trace P) and the true error."""
    plt = _plt()
    fig, axes = plt.subplots(2, 2, figsize=(11, 10))
    for ax, res, tag in zip(axes.ravel()[:3], results, "abc"):
        plural = "s" if res["uavs"] > 1 else ""
        _draw_trajectories(ax, res["trace"], res.get("truth"),
                           f"({tag}) waypoints of {res['uavs']} UAV{plural}")
    ax = axes.ravel()[3]
    for res in results:
        err, claim = _error_curves(res["trace"], res.get("truth"))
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
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def claim_figure(summaries: list[dict], path: Path) -> Path:
    """Per planner: true error (median, RMSE) vs. the filter's claim vs. the PCRLB."""
    plt = _plt()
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
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path


def _paper(args) -> int:
    from swarm.cli import load_scenario
    from swarm.mission import monte_carlo, run_mission, summary
    from swarm.progress import progress_bar
    from swarm.scenario import with_overrides

    sc = load_scenario(args)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    singles = []
    for n in (1, 2, 3):
        scn = with_overrides(sc, uavs=n)
        r = run_mission(scn, args.estimator, args.planner)
        singles.append({"uavs": n, "truth": r.truth.tolist(), "trace": r.trace()})
    fig3 = paper_figure(singles, out / "fig3_paper.png")
    summaries = []
    planners = ("fim", "straight", "circle", "random")
    with progress_bar("Monte Carlo per planner", total=len(planners) * args.runs) as advance:
        for i, planner in enumerate(planners):
            res = monte_carlo(sc, args.estimator, planner, args.runs,
                              progress=lambda d, i=i: advance(i * args.runs + d, planner))
            summaries.append(summary(sc, args.estimator, planner, res, 0.0))
    fig_claim = claim_figure(summaries, out / "error_vs_claim.png")
    stream = sys.stderr if args.json else sys.stdout
    for s in summaries:
        f = s["final"]
        print(f"{s['planner']:>8}: final median error {f['median_error_m']:.1f} m, "
              f"{100 * f['frac_within_100m']:.1f}% within 100 m, median steps to 100 m "
              f"{f['median_steps_to_100m']}", file=stream)
    print(f"wrote {fig3} and {fig_claim}", file=stream)
    if args.json:
        print(json.dumps({"figures": [str(fig3), str(fig_claim)], "summaries": summaries}))
    return 0


def _from_json(path: Path, out: Path) -> list[Path]:
    try:
        data = json.loads(path.read_text())
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise UsageError(f"{path}: not a swarm sim result: {exc}") from None
    if not isinstance(data, dict) or "per_step" not in data:
        raise UsageError(f"{path}: not a swarm sim result (no per_step)")
    made = []
    if data.get("trace"):
        plt = _plt()
        fig, (a, b) = plt.subplots(1, 2, figsize=(12, 5.5))
        _draw_trajectories(a, data["trace"], data.get("truth"),
                           f"N={data['uavs']} {data['estimator']}/{data['planner']}")
        err, claim = _error_curves(data["trace"], data.get("truth"))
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
        fig.savefig(p, dpi=110)
        plt.close(fig)
        made.append(p)
    made.append(claim_figure([data], out / f"{path.stem}_errors.png"))
    return made


def report_main(args) -> int:
    if args.paper:
        return _paper(args)
    if not args.files:
        raise UsageError("give FILE(s) to report on, or --paper")
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    made = []
    for name in args.files:
        path = Path(name)
        if not path.exists():
            raise UsageError(f"{path}: no such file")
        if path.suffix == ".mcap":
            from logs.run_report import report_recording

            made += report_recording(path, out, json_mode=args.json)
        else:
            made += _from_json(path, out)
    stream = sys.stderr if args.json else sys.stdout
    for p in made:
        print(f"wrote {p}", file=stream)
    if args.json:
        print(json.dumps({"figures": [str(p) for p in made]}))
    return 0
