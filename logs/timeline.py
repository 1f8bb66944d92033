"""The timeline of a run with faults (PNG), as Jepsen draws a nemesis: a lane per process
(alive, paused, cut, dead), every fault window as a shaded band across the lanes, and below,
on the same step axis, the true error and the filter's claim, with joins, leaves and
rejections as marks. Everything comes from the recording (``History``)."""

from __future__ import annotations

from collections import defaultdict
from dataclasses import dataclass, replace
from pathlib import Path

import numpy as np

from logs.fault_traits import lane_of
from logs.history import History
from logs.plots import pyplot, save_figure
from swarm.kernel.events import detail_of

STATE_COLORS = {"alive": "#4caf50", "paused": "#ffb300", "cut": "#e53935", "dead": "#424242",
                "degraded": "#fb8c00"}
MARK_COLOR = "tab:purple"  # a fault without a window (an injection): a line, not a band
MARKS = {"join": ("^", "tab:green"), "leave": ("v", "tab:red"), "reject": ("x", "tab:purple"),
         "late": (".", "tab:orange"), "infeasible": ("d", "tab:brown")}


def step_axis(h: History):
    """log time (ns) -> fractional step, from the first estimate of every step."""
    first = {}
    for e in h.estimates():
        first.setdefault(e.msg.step, e.log_time)
    steps = sorted(first)
    if len(steps) < 2:
        return lambda t: np.zeros_like(np.asarray(t, float)) + (steps[0] if steps else 0)
    times = np.array([first[k] for k in steps], float)
    ks = np.array(steps, float)
    return lambda t: np.interp(np.asarray(t, float), times, ks)


@dataclass(frozen=True)
class Window:
    """One fault as the recording has it: from its ``fault`` event to its ``heal``."""

    index: int
    kind: str
    targets: list
    t_fault: int
    t_heal: int | None  # None: still open at the end of the recording
    text: str
    lane: str | None  # dead, paused, cut, degraded; None: a mark, not a state
    color: str


def fault_windows(h: History) -> list[Window]:
    """The faults done to a run, from its recorded ``fault`` and ``heal`` events."""
    opened, out = {}, []
    for e in h.of_kind("event"):
        ev = e.msg
        d = detail_of(ev) if ev.sender == "launcher" else None
        i = getattr(d, "index", None)
        if i is None:
            continue
        if ev.kind == "fault" and i not in opened:
            kind = d.action or "?"
            lane = lane_of(d)
            opened[i] = Window(i, kind, d.targets or [], e.log_time, None,
                               ev.text, lane if lane in STATE_COLORS else None,
                               d.color or MARK_COLOR)
        elif ev.kind == "heal" and i in opened:
            out.append(replace(opened.pop(i), t_heal=e.log_time))
    for w in opened.values():  # a mark is a moment; anything else still open ran to the end
        out.append(replace(w, t_heal=w.t_fault) if w.lane is None else w)
    return sorted(out, key=lambda w: w.index)


def lanes(h: History, windows, end_time: int):
    """process -> [(t_from, t_to, state)]: liveliness for alive/dead, faults on top."""
    spans = defaultdict(list)
    up = {}
    for e in h.of_kind("alive"):
        role = e.topic.split("/alive/", 1)[1]
        name = "fusion" if role.startswith("fusion/") else (
            "recorder" if role.startswith("recorder/") else role)
        if not (name.startswith("uav/") or name in ("fusion", "recorder")):
            continue
        if e.msg.alive:
            up.setdefault(name, e.log_time)
        elif name in up:
            spans[name].append((up.pop(name), e.log_time, "alive"))
    for name, t in up.items():
        spans[name].append((t, end_time, "alive"))
    for w in windows:
        if w.lane is None:  # injections are marks, not states
            continue
        for t in w.targets:
            spans[t].append((w.t_fault, w.t_heal if w.t_heal is not None else end_time,
                             w.lane))
    return spans


def draw_timeline(rec, path: Path, truth=None) -> Path | None:
    """The timeline PNG of a recording with faults; None when nothing was done to it."""
    h = History.of(rec)
    windows = fault_windows(h)
    if not windows:
        return None
    to_step = step_axis(h)
    end_time = max(m.log_time for m in rec.messages)
    spans = lanes(h, windows, end_time)
    names = sorted((n for n in spans if n.startswith("uav/")), key=lambda n: int(n[4:]))
    names = [n for n in ("recorder", "fusion") if n in spans] + names
    plt = pyplot()
    fig, (top, bottom) = plt.subplots(2, 1, figsize=(12, 3 + 0.45 * len(names) + 3),
                                      sharex=True, gridspec_kw={"height_ratios": [
                                          max(len(names), 2), 3]})
    for y, name in enumerate(names):
        for t0, t1, state in sorted(spans[name], key=lambda s: s[2] != "alive"):
            a, b = to_step([t0, t1])
            top.broken_barh([(a, max(b - a, 0.15))], (y - 0.35, 0.7),
                            color=STATE_COLORS[state], alpha=0.9 if state != "alive" else 0.5)
    for w in windows:
        a = float(to_step(w.t_fault))
        b = float(to_step(w.t_heal if w.t_heal is not None else end_time))
        for ax in (top, bottom):
            if w.lane is None:
                ax.axvline(a, color=w.color, lw=1.2, alpha=0.7)
            else:
                ax.axvspan(a, max(b, a + 0.15), color=w.color, alpha=0.12)
        top.text(a, len(names) - 0.4, f"{w.index}:{w.kind}", fontsize=7, va="bottom")
    top.set_yticks(range(len(names)), names)
    top.set_ylim(-0.7, len(names) + 0.3)
    handles = [plt.Rectangle((0, 0), 1, 1, color=c) for c in STATE_COLORS.values()]
    top.legend(handles, list(STATE_COLORS), ncol=5, fontsize=7, loc="upper right")
    top.set_title(f"{Path(rec.path).stem}: processes and fault windows")
    ests = h.last_estimate_per_step()
    ks = np.array(list(ests), float)
    claim = np.array([np.sqrt(max(np.trace(np.array(e.P)), 0.0)) for e in ests.values()])
    bottom.semilogy(ks, np.maximum(claim, 1e-3), label="sqrt(trace P) (claim)")
    t = h.truth()
    if t is not None:
        err = np.array([np.linalg.norm(np.array(e.estimate) - np.array(t.source))
                        for e in ests.values()])
        bottom.semilogy(ks, np.maximum(err, 1e-3), label="true error")
    ymin = bottom.get_ylim()[0]
    for ev_entry in h.of_kind("event"):
        ev = ev_entry.msg
        if ev.kind in MARKS and ev.sender in ("fusion",):
            marker, color = MARKS[ev.kind]
            bottom.plot(float(to_step(ev_entry.log_time)), ymin * 1.3, marker, color=color,
                        ms=6, label=ev.kind)
    h_, l_ = bottom.get_legend_handles_labels()
    unique = dict(zip(l_, h_))
    bottom.legend(unique.values(), unique.keys(), fontsize=7, ncol=4, loc="upper right")
    bottom.set_xlabel("step")
    bottom.set_ylabel("m")
    bottom.grid(True, which="both", alpha=0.3)
    fig.tight_layout()
    save_figure(fig, path, dpi=100)
    return path
