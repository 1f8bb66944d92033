"""Progress bars and summary tables (rich), always on stderr so stdout stays machine-readable."""

from __future__ import annotations

import contextlib
import sys


@contextlib.contextmanager
def progress_bar(label: str, total: int, enabled: bool = True, fields: str = ""):
    """Yields ``advance(done, **fields)``; draws nothing when disabled or not a terminal-less CI."""
    from rich.progress import (BarColumn, MofNCompleteColumn, Progress, TextColumn,
                               TimeElapsedColumn, TimeRemainingColumn)

    from swarm.kernel.terminal import console as terminal_console

    if not enabled:
        yield lambda done, **kw: None
        return
    console = terminal_console(sys.stderr)
    columns = [TextColumn("[bold]{task.description}"), BarColumn(), MofNCompleteColumn(),
               TimeElapsedColumn(), TimeRemainingColumn(), TextColumn("{task.fields[info]}")]
    with Progress(*columns, console=console, transient=False) as prog:
        task = prog.add_task(label, total=total, info=fields)

        def advance(done: int, info: str = "") -> None:
            prog.update(task, completed=done, info=info)

        yield advance


def summary_table(out: dict, stream) -> None:
    """A short human summary of a sim/run JSON result."""
    from rich.table import Table

    from swarm.kernel.terminal import console as terminal_console

    console = terminal_console(stream)
    t = Table(title=f"N={out['uavs']} runs={out['runs']} {out['estimator']}/{out['planner']} "
                    f"seed={out['seed']}")
    for col in ("step", "median err m", "p95 err m", "true RMSE m", "mean sqrt(tr P) m",
                "PCRLB m", "NEES", "within 100 m"):
        t.add_column(col, justify="right")
    per = out["per_step"]
    picks = sorted({1, *range(10, len(per) + 1, 10), len(per)})
    for k in picks:
        s = per[k - 1]
        t.add_row(str(k), f"{s['median_error_m']:.1f}", f"{s['p95_error_m']:.1f}",
                  f"{s['rmse_true_m']:.1f}", f"{s['sqrt_trace_p_m']:.1f}", f"{s['pcrlb_m']:.1f}",
                  f"{s['nees']:.2f}", f"{100 * s['frac_within_100m']:.1f}%")
    console.print(t)
    f = out["final"]
    steps = f.get("median_steps_to_100m")
    console.print(f"final: median error {f['median_error_m']:.1f} m, "
                  f"{100 * f['frac_within_100m']:.1f}% within 100 m, median steps to stay "
                  f"under 100 m: {steps if steps is not None else 'never'}; "
                  f"wall {out['wall_s']:.2f} s")
