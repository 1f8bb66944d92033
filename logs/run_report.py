"""Report of a recorded run: trajectories, true error vs. the filter's claim, members, events."""

from __future__ import annotations

import sys
from collections import Counter
from pathlib import Path

import numpy as np

from logs.analysis import events_of, history_of, loss_report, result_of, scenario_of, trace_of
from logs.info import describe, state_line
from logs.reader import read_recording
from swarm.kernel.errors import RecordingError


def text_summary(rec, res) -> str:
    loss = loss_report(rec)
    lost = f"lost (sent vs recorded, per sender's own count): {loss['lost']}"
    if rec.damaged:
        known = rec.lost_in_damage
        lost += (f", and {known} messages in damaged parts of the file" if known is not None
                 else ", and an unknown number in damaged parts of the file")
    lines = [f"recording {rec.path}: {len(rec.messages)} messages, "
             f"{state_line(describe(rec))}", lost]
    skipped = history_of(rec).problems
    if skipped:
        lines.append(f"not part of the run's history: {len(skipped)} messages "
                     f"(first: {skipped[0]})")
    if res is not None:
        k = len(res.errors)
        lines.append(f"steps {k}; final error {res.errors[-1]:.1f} m, sqrt(trace P) "
                     f"{res.sqrt_trace_p[-1]:.1f} m, NEES {res.nees[-1]:.2f}")
        from fusion.metrics import steps_to_converge

        first = steps_to_converge(res.errors)
        lines.append(f"error stays under 100 m from step {first:.0f}" if np.isfinite(first)
                     else "error never stays under 100 m")
    kinds = Counter(e["kind"] for e in events_of(rec))
    lines.append("events: " + ", ".join(f"{k} {v}" for k, v in sorted(kinds.items())))
    return "\n".join(lines)


def report_recording(source, out: Path, json_mode: bool = False) -> list[Path]:
    """Figures and text summary of a recording (a path or a Recording already read)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from logs.plots import draw_trajectories, save_figure
    from swarm.kernel.files import write_atomic

    rec = source if hasattr(source, "messages") else read_recording(source)
    path = Path(rec.path)
    res = result_of(rec)
    trace = trace_of(rec)
    if not trace:
        raise RecordingError(f"{path}: no fused estimates to report on")
    truth = res.truth if res is not None else None
    estimated = any(r.get("nuisance") for r in trace)
    fig, axes = plt.subplots(3 if estimated else 2, 2, figsize=(13, 15 if estimated else 10))
    draw_trajectories(axes[0, 0], trace, truth, f"{path.stem}: trajectories")
    draw_error_vs_claim(axes[0, 1], trace, res)
    draw_membership(axes[1, 0], [e.msg for e in history_of(rec).estimates()])
    draw_events(axes[1, 1], [e for e in events_of(rec) if e["kind"] not in ("loiter",)])
    if estimated:
        from logs.plots import draw_nuisance

        sc = scenario_of(rec)
        true = {} if sc is None else {n: getattr(sc.sensor_channel, n)
                                      for n in ("pt_dbm", "path_loss_exponent")}
        draw_nuisance(list(axes[2]), trace, true)
    fig.tight_layout()
    png = out / f"{path.stem}.png"
    save_figure(fig, png, dpi=100)
    made = [png]
    from logs.timeline import draw_timeline

    timeline = draw_timeline(rec, out / f"{path.stem}_timeline.png")
    if timeline is not None:
        made.append(timeline)
    txt = out / f"{path.stem}_summary.txt"
    summary = text_summary(rec, res)
    write_atomic(txt, summary + "\n")
    if not json_mode:
        print(summary, file=sys.stdout)
    return made + [txt]


def draw_error_vs_claim(ax, trace: list, res) -> None:
    """The filter's sqrt(trace P) against the true error and the PCRLB (with a truth)."""
    k = [r["step"] for r in trace]
    claim = [float(np.sqrt(max(np.trace(np.array(r["P"])), 0.0))) for r in trace]
    ax.semilogy(k, claim, label="sqrt(trace P) (filter's claim)")
    if res is not None:
        ax.semilogy(k, np.maximum(res.errors, 1e-3), label="true error (recorded truth)")
        ax.semilogy(k, np.sqrt(res.pcrlb_trace), ":", color="k", label="PCRLB")
    ax.axhline(100.0, color="grey", lw=0.8, ls="--")
    ax.set_xlabel("step k")
    ax.set_ylabel("m")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend()
    ax.set_title("error vs. claim")


def draw_membership(ax, est: list) -> None:
    """Members (from liveliness) and samples fused, per step."""
    ax.step([e.step for e in est], [len(e.members) for e in est], where="post",
            label="members (liveliness)")
    ax.step([e.step for e in est], [len(e.fused) for e in est], where="post",
            label="samples fused")
    ax.set_xlabel("step k")
    ax.set_ylabel("UAVs")
    ax.grid(True, alpha=0.3)
    ax.legend()
    ax.set_title("membership")


def draw_events(ax, evs: list) -> None:
    """One row of ticks per event kind, at the steps it happened."""
    kinds = sorted({e["kind"] for e in evs})
    for i, kind in enumerate(kinds):
        steps = [e["step"] for e in evs if e["kind"] == kind]
        ax.plot(steps, [i] * len(steps), "|", ms=14, mew=2, label=f"{kind} ({len(steps)})")
    ax.set_yticks(range(len(kinds)), kinds)
    ax.set_xlabel("step k")
    ax.set_title("events")
    ax.grid(True, alpha=0.3)
