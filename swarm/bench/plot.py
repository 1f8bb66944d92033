"""``swarm bench --png``: the benchmark's comparisons as one figure.

One panel per benchmark that ran: planner time per step against N (with the exhaustive grid
and the multi-start reference it is measured against), Monte Carlo time per run (plain loop
vs. batched), lockstep step time against its budget (Zenoh round trip + compute), and the
recorder/replay rates against their targets.
"""

from __future__ import annotations


def _by_name(rows):
    return {r["name"]: r for r in rows}


def _planner(ax, rows) -> bool:
    byn = _by_name(rows)
    ns = sorted(int(name.rsplit("N", 1)[1]) for name in byn
                if name.startswith("planner_fim_time_N"))
    if not ns:
        return False
    ax.plot(ns, [byn[f"planner_fim_time_N{n}"]["value"] for n in ns], "o-", label="fim")
    ex = [(n, byn[f"planner_fim_speedup_vs_exhaustive_N{n}"]["exhaustive_ms"]) for n in ns
          if f"planner_fim_speedup_vs_exhaustive_N{n}" in byn]
    ref = [(n, byn[f"planner_fim_vs_multistart_det_N{n}"]["reference_ms"]) for n in ns
           if f"planner_fim_vs_multistart_det_N{n}" in byn]
    if ex:
        ax.plot(*zip(*ex), "s--", label="exhaustive 1° grid")
    if ref:
        ax.plot(*zip(*ref), "^--", label="multi-start reference")
    ax.axhline(10.0, color="grey", lw=0.8, ls=":", label="~10 ms target (N=100)")
    ax.set(xscale="log", yscale="log", xlabel="UAVs", ylabel="ms per planning step",
           title="Planner")
    ax.legend(fontsize=7)
    return True


def _montecarlo(ax, rows) -> bool:
    r = _by_name(rows).get("montecarlo_speedup_N3")
    if r is None:
        return False
    bars = ax.bar(["plain loop", "batched, all cores"],
                  [r["loop_ms_per_run"], r["fast_ms_per_run"]], color=["grey", "tab:green"])
    ax.bar_label(bars, fmt="%.1f ms")
    ax.set(ylabel="ms per mission (N=3, 100 steps)",
           title=f"Monte Carlo: {r['ratio']:.1f}x (target {r['target'].split()[1]}x), same "
                 f"statistics: {r['same_statistics']}")
    return True


def _lockstep(ax, rows) -> bool:
    steps = [r for r in rows if r["name"].startswith("lockstep_step_time_N")]
    if not steps:
        return False
    labels = [r["name"].rsplit("_", 1)[1] for r in steps]
    x = range(len(steps))
    ax.bar([i - 0.2 for i in x], [r["value"] for r in steps], 0.4, label="step")
    ax.bar([i + 0.2 for i in x], [r["baseline"] for r in steps], 0.4,
           label="Zenoh RTT + compute")
    ax.set_xticks(list(x), labels)
    ax.set(ylabel="ms per lockstep step", title="Distributed lockstep (target <= 3x budget)")
    ax.legend(fontsize=7)
    return True


def _rates(ax, rows) -> bool:
    byn = _by_name(rows)
    picks = [(name, label, target) for name, label, target in (
        ("recorder_msgs_per_s", "recorder", 50_000),
        ("replay_max_msgs_per_s", "replay --max", 100_000)) if name in byn]
    if not picks:
        return False
    bars = ax.bar([p[1] for p in picks], [byn[p[0]]["value"] for p in picks],
                  color="tab:blue", label="measured")
    ax.bar_label(bars, fmt="%.0f")
    ax.scatter([p[1] for p in picks], [p[2] for p in picks], color="red", marker="_", s=900,
               zorder=3, label="target")
    ax.set(ylabel="messages per second", title="Recorder and replay")
    ax.legend(fontsize=7)
    return True


def plot_bench(rows, machine: dict, path: str) -> str | None:
    """Write the figure to ``path``; None when no benchmark with a plot ran."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from logs.plots import save_figure

    panels = (_planner, _montecarlo, _lockstep, _rates)
    fig, axes = plt.subplots(2, 2, figsize=(12, 8))
    drawn = [panel(ax, rows) for panel, ax in zip(panels, axes.ravel())]
    for ax, used in zip(axes.ravel(), drawn):
        ax.set_visible(used)
    if not any(drawn):
        plt.close(fig)
        return None
    fig.suptitle(f"swarm bench — {machine.get('cpus')} CPUs, Python {machine.get('python')}, "
                 f"numpy {machine.get('numpy')}")
    fig.tight_layout()
    save_figure(fig, path, dpi=110)
    return path
