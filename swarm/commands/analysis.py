"""``swarm export`` (a recording as tables) and ``swarm sweep`` (parameter sweeps on Dask)."""

from __future__ import annotations

import json
import os
import time
from pathlib import Path

from swarm.commands.options import human, int_at_least
from swarm.kernel.errors import RecordingError, UsageError


# -- swarm export ------------------------------------------------------------------------------
def cmd_export(args) -> int:
    from logs.tables import load

    tables = load(list(args.files))
    rec = tables.recording  # read now: a bad file is an error before anything is written
    if tables.history.run_id is None or not tables.history.entries:
        raise RecordingError(f"{args.files[0]}: not a swarm recording (no message of a "
                             "swarm/<run>/... key): nothing to export")
    if args.format == "rosbag2":
        return export_bag(args, tables)
    written = tables.export(Path(args.out), args.format, overwrite=args.overwrite)
    stream = human(args)
    counts = {p.stem: len(getattr(tables, p.stem)) for p in written}
    for p in written:
        print(f"wrote {p} ({counts[p.stem]} rows)", file=stream)
    note_if_cut(args, rec, stream)
    if args.json:
        print(json.dumps({"tables": {p.stem: str(p) for p in written}, "rows": counts,
                          "complete": rec.complete}))
    return 0


def note_if_cut(args, rec, stream) -> None:
    """A cut or damaged recording is exported as far as it was read, and says so."""
    if not rec.complete:
        from logs.info import describe, state_line

        print(f"note: {args.files[0]}: {state_line(describe(rec))}; exported what was read",
              file=stream)


def export_bag(args, tables) -> int:
    """``--format rosbag2``: the run as one ROS 2 bag (logs/rosbag2.py) in --out."""
    from logs.rosbag2 import write_bag
    from swarm import __version__

    rec, h = tables.recording, tables.history
    custom = {"swarm.sources": " ".join(Path(f).name for f in args.files),
              "swarm.version": __version__}
    bag = write_bag(h, Path(args.out), overwrite=args.overwrite, custom=custom)
    stream = human(args)
    print(f"wrote {bag.path} ({bag.messages} messages on {len(bag.topics)} topics)",
          file=stream)
    for topic, n in sorted(bag.topics.items()):
        print(f"  {topic}  {bag.types[topic]}  {n}", file=stream)
    if bag.left or h.problems:
        names = {"control": "controls", "alive": "liveliness changes"}
        parts = [f"{n} {names.get(k, k)}" for k, n in sorted(bag.left.items())]
        parts += [f"{len(h.problems)} problems"] if h.problems else []
        print(f"not in the bag (no ROS type; --format parquet has them): {', '.join(parts)}",
              file=stream)
    note_if_cut(args, rec, stream)
    if args.json:
        print(json.dumps({"bag": str(bag.path), "topics": bag.topics,
                          "messages": bag.messages, "left_out": bag.left,
                          "complete": rec.complete}))
    return 0


# -- swarm sweep -------------------------------------------------------------------------------
class Cluster:
    """The Dask cluster a sweep runs on: an embedded LocalCluster (a worker process per
    core, one thread each, BLAS pinned to one thread), or an existing scheduler."""

    def __init__(self, scheduler: str | None, workers: int | None):
        import logging

        from distributed import Client, LocalCluster

        self.local = None
        if scheduler:
            try:
                self.client = Client(scheduler, timeout="10s")
            except (OSError, TimeoutError, ValueError, TypeError) as exc:  # ValueError: not an address
                raise UsageError(f"--scheduler {scheduler}: cannot reach it ({exc})") from None
        else:
            n = workers or os.cpu_count() or 1
            single = {"OMP_NUM_THREADS": "1", "OPENBLAS_NUM_THREADS": "1",
                      "MKL_NUM_THREADS": "1"}
            import dask

            dask.config.set({"distributed.nanny.pre-spawn-environ": single,
                             "distributed.worker.daemon": True})
            self.local = LocalCluster(n_workers=n, threads_per_worker=1, processes=True,
                                      dashboard_address=None, silence_logs=logging.ERROR)
            self.client = Client(self.local)
        self.workers = max(1, sum(w.get("nthreads", 1) for w in
                                  self.client.scheduler_info()["workers"].values()))

    def close(self) -> None:
        self.client.close()
        if self.local is not None:
            self.local.close()


def run_cells(cells, cluster: Cluster, progress) -> None:
    """Compute ``cells`` (their chunks as Dask tasks); each cell's summary is written as soon
    as its last chunk is in."""
    from distributed import as_completed

    from swarm.sim.sweep import cell_summary, chunks, run_chunk

    futures = {}
    pending = {}
    t0 = {}
    for i, cell in enumerate(cells):
        parts = chunks(cell, cluster.workers)
        pending[i] = {"left": len(parts), "results": []}
        t0[i] = time.perf_counter()
        for seeds in parts:
            f = cluster.client.submit(run_chunk, cell.scenario, cell.estimator, cell.planner,
                                      seeds, pure=False, retries=3)
            futures[f] = (i, len(seeds))
    done_runs = 0
    for f in as_completed(list(futures)):
        i, n = futures[f]
        results = f.result()  # a task that failed three times (on three workers) is the error
        slot = pending[i]
        slot["results"] += results
        slot["left"] -= 1
        done_runs += n
        progress(done_runs)
        if slot["left"] == 0:
            cells[i].summary = cell_summary(cells[i], slot["results"],
                                            time.perf_counter() - t0[i])
            yield cells[i]


def write_outputs(sweep, out: Path) -> dict:
    """results.parquet (a row per cell and step), summary.json, the plots."""
    import pandas as pd

    from swarm.kernel.files import write_atomic

    rows = []
    for c in sweep.cells:
        for s in c.summary["per_step"]:
            rows.append({**{k.replace(".", "_"): v for k, v in c.settings.items()},
                         "cell": c.key, "estimator": c.estimator, "planner": c.planner,
                         "uavs": c.scenario.uavs.count, **s})
    df = pd.DataFrame(rows)
    tmp = out / ".results.parquet.tmp"
    df.to_parquet(tmp, engine="pyarrow", index=False)
    tmp.replace(out / "results.parquet")
    summary = {"sweep": {"runs": sweep.runs, "steps": sweep.steps, "seed": sweep.seed,
                         "grid": sweep.grid},
               "cells": [{"settings": c.settings, "cell": c.key, "reused": c.reused,
                          "final": c.summary["final"], "wall_s": c.summary["wall_s"]}
                         for c in sweep.cells]}
    write_atomic(out / "summary.json", json.dumps(summary, indent=1))
    summary["figures"] = [str(p) for p in plot_sweep(sweep, out)]
    return summary


def plot_sweep(sweep, out: Path) -> list[Path]:
    from logs.plots import pyplot, save_figure

    plt = pyplot()
    fig, ax = plt.subplots(figsize=(10, 6))
    for c in sweep.cells:
        per = c.summary["per_step"]
        ax.plot([p["step"] for p in per], [100 * p["frac_within_100m"] for p in per],
                label=c.label, lw=1.4)
    ax.set_xlabel("step")
    ax.set_ylabel("% of runs within 100 m")
    ax.set_title(f"{sweep.source}: {sweep.runs} runs per cell")
    ax.grid(True, alpha=0.3)
    ax.legend(fontsize=7, ncol=2)
    within = out / "within_100m.png"
    save_figure(fig, within)
    keys = list(sweep.grid)
    fig, axes = plt.subplots(1, len(keys), figsize=(5 * len(keys), 4.2), squeeze=False)
    for ax, key in zip(axes[0], keys):
        others = [k for k in keys if k != key]
        groups: dict[str, list] = {}
        for c in sweep.cells:
            label = ", ".join(f"{k}={c.settings[k]}" for k in others) or "all"
            steps = c.summary["final"]["median_steps_to_100m"]
            groups.setdefault(label, []).append((c.settings[key], steps))
        for label, pts in groups.items():
            xs = [str(x) for x, _ in pts]
            ys = [y if y is not None else float("nan") for _, y in pts]
            ax.plot(xs, ys, "o-", label=label)
        ax.set_xlabel(key)
        ax.set_ylabel("median steps to stay under 100 m")
        ax.grid(True, alpha=0.3)
        ax.legend(fontsize=7)
    steps_png = out / "steps_to_100m.png"
    fig.tight_layout()
    save_figure(fig, steps_png)
    return [within, steps_png]


def cmd_sweep(args) -> int:
    from swarm.commands.progress import progress_bar
    from swarm.kernel.files import write_atomic
    from swarm.sim.sweep import load_file

    if args.workers and args.workers > (os.cpu_count() or 1):
        raise UsageError(f"--workers {args.workers}: this machine has {os.cpu_count()} cores")
    sweep = load_file(args.file)
    out = Path(args.out)
    cells_dir = out / "cells"
    cells_dir.mkdir(parents=True, exist_ok=True)
    stream = human(args)
    todo = []
    for c in sweep.cells:
        f = cells_dir / f"{c.key}.json"
        if f.exists():
            try:
                c.summary = json.loads(f.read_text())["summary"]
                c.reused = True
                continue
            except (ValueError, KeyError):
                pass  # a damaged cell file: computed again
        todo.append(c)
    total = sum(c.runs for c in todo)
    print(f"swarm sweep: {len(sweep.cells)} cells x {sweep.runs} runs, {sweep.steps} steps; "
          f"{len(sweep.cells) - len(todo)} already computed in {cells_dir}, computing "
          f"{len(todo)} ({total} runs)", file=stream, flush=True)
    t = time.perf_counter()
    if todo:
        cluster = Cluster(args.scheduler, args.workers)
        try:
            print(f"on {'the scheduler ' + args.scheduler if args.scheduler else 'a local cluster'}"
                  f" with {cluster.workers} worker threads", file=stream, flush=True)
            with progress_bar("sweep", total=total, enabled=not args.quiet) as advance:
                for cell in run_cells(todo, cluster, advance):
                    write_atomic(cells_dir / f"{cell.key}.json", json.dumps(
                        {"settings": cell.settings, "summary": cell.summary}))
        finally:
            cluster.close()
    summary = write_outputs(sweep, out)
    summary["wall_s"] = time.perf_counter() - t
    summary["computed"] = len(todo)
    if args.json:
        print(json.dumps(summary))
    print_table(sweep, stream)
    print(f"wrote {out / 'results.parquet'}, {out / 'summary.json'}, "
          f"{', '.join(summary['figures'])}", file=stream)
    return 0


def print_table(sweep, stream) -> None:
    from rich.table import Table

    from swarm.kernel.terminal import console

    t = Table(title=f"sweep: {sweep.runs} runs per cell")
    keys = list(sweep.grid)
    for col in (*keys, "within 100 m @end", "median err m", "median steps to 100 m", ""):
        t.add_column(col)
    for c in sweep.cells:
        f = c.summary["final"]
        steps = f["median_steps_to_100m"]
        t.add_row(*(str(c.settings[k]) for k in keys), f"{100 * f['frac_within_100m']:.1f}%",
                  f"{f['median_error_m']:.1f}", str(steps if steps is not None else "never"),
                  "reused" if c.reused else "")
    console(stream, width=140).print(t)


def add_parsers(sub) -> None:
    p = sub.add_parser("export", help="a recording as tables (parquet or csv, one per kind) or "
                                      "as a ROS 2 bag (rosbag2)")
    p.add_argument("files", nargs="+", metavar="FILE.mcap", help="a recording, or its pieces")
    p.add_argument("--format", choices=("parquet", "csv", "rosbag2"), default="parquet",
                   help="rosbag2: a ROS 2 bag (MCAP storage, CDR) in the folder DIR")
    p.add_argument("--out", required=True, metavar="DIR")
    p.add_argument("--overwrite", action="store_true",
                   help="replace existing tables in DIR (rosbag2: the bag DIR)")
    p.add_argument("--json", action="store_true", help="one JSON object on stdout")
    p.set_defaults(func=cmd_export)

    p = sub.add_parser("sweep", help="a parameter sweep (a grid of sims) on a Dask cluster")
    p.add_argument("file", metavar="FILE.toml")
    p.add_argument("--scheduler", metavar="tcp://HOST:8786",
                   help="an existing Dask scheduler (default: a local cluster)")
    p.add_argument("--workers", type=int_at_least(1, 256), metavar="W",
                   help="local cluster workers (default: one per core)")
    p.add_argument("--out", default="runs/sweep", metavar="DIR")
    p.add_argument("--json", action="store_true", help="summary on stdout")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=cmd_sweep)
