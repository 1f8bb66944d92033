"""Parameter sweeps (``swarm sweep FILE.toml``): the paper's comparisons as one command, on a
Dask cluster.

```toml
[sweep]
runs = 200          # per cell
steps = 60
seed = 0
# scenario = "base.toml"   (the cells' starting point; default: the paper's)
[grid]
uavs = [1, 2, 3, 5]
planner = ["fim", "straight"]
"channel.sigma_db" = [3.0, 6.0]
```

A cell is one point of the grid's cartesian product. Its numbers are exactly those of
``swarm sim --runs R --seed S --steps K`` with its settings: the same missions (run r has
seed S + r), the same engine, statistics over the runs in seed order. Tasks are chunks of a
cell's runs (the batched Monte Carlo path where it applies), computed in the worker's own
process (no Zenoh, no child processes: Dask workers are daemonic). A cell's result is keyed
by a hash of its settings, runs, seed, steps and the code that computes it.
"""

from __future__ import annotations

import hashlib
import itertools
import json
import math
from dataclasses import dataclass, field
from pathlib import Path

from swarm.kernel import toml_files
from swarm.kernel.errors import UsageError
from swarm.kernel.filekeys import FileKey

SWEEP_KEYS = {  # [sweep]
    "runs": FileKey("integer", "Monte Carlo runs of every cell", 200, lo=1, hi=1_000_000),
    "steps": FileKey("integer", "steps of every run", 60, lo=1, hi=100000),
    "seed": FileKey("integer", "the first run's seed (run r has seed + r, in every cell)", 0,
                    lo=0),
    "scenario": FileKey("string", "a scenario file, relative to the sweep file: every cell's "
                                  "starting point (default: the paper's)", None),
}
PY_TYPES = {"integer": int, "string": str}
PLAIN_KEYS = {"uavs": int, "planner": str, "estimator": str}  # [grid], besides scenario fields
ROOT = Path(__file__).resolve().parents[2]
NUMERICS = ("swarm/kernel", "swarm/sim", "agents", "fusion")  # what a cell's numbers depend on


@dataclass
class Cell:
    settings: dict  # the swept values, e.g. {"uavs": 2, "planner": "fim"}
    scenario: object
    estimator: str
    planner: str
    runs: int
    seed: int
    key: str = ""  # the hash its result is stored under
    summary: dict | None = None  # the sim JSON, once computed (or read back)
    reused: bool = False

    @property
    def seeds(self) -> list[int]:
        return [self.seed + r for r in range(self.runs)]

    @property
    def label(self) -> str:
        return ", ".join(f"{k}={v}" for k, v in self.settings.items())


@dataclass
class Sweep:
    runs: int
    steps: int
    seed: int
    grid: dict
    cells: list[Cell] = field(default_factory=list)
    source: str = ""


def _fail(source: str, key: str, what: str):
    raise UsageError(f"{source}: {key}: {what}")


def _typed(v, t) -> bool:
    if t is int:
        return isinstance(v, int) and not isinstance(v, bool)
    if t is float:
        return isinstance(v, (int, float)) and not isinstance(v, bool)
    return isinstance(v, t)


def scenario_fields() -> dict[str, type]:
    """``section.field`` -> type, for every scenario field a grid may sweep."""
    import msgspec

    from swarm.kernel.scenario import Scenario

    out = {}
    for section in msgspec.structs.fields(Scenario):
        for f in msgspec.structs.fields(section.type):
            out[f"{section.name}.{f.name}"] = f.type
    return out


MAX_CELLS = 10_000  # a bigger grid is a mistake more often than a plan: refused, counted


def parse(data: dict, source: str = "sweep", base_dir: Path | None = None) -> Sweep:
    """A validated sweep (every error one line naming the key, exit 2)."""
    from swarm.kernel.scenario import load

    if not isinstance(data, dict):
        raise UsageError(f"{source}: not a sweep file")
    for key in data:
        if key not in ("sweep", "grid"):
            _fail(source, key, "unknown key (a sweep file has [sweep] and [grid])")
    params = parse_params(data.get("sweep", {}), source)
    runs, steps, seed = (params.get(k, SWEEP_KEYS[k].default) for k in ("runs", "steps", "seed"))
    base = load((base_dir or Path(".")) / params["scenario"]) if "scenario" in params else None
    grid = parse_grid(data.get("grid", {}), source)
    cells = math.prod(len(v) for v in grid.values())
    if cells > MAX_CELLS:
        _fail(source, "grid", f"has {cells} cells ({cells * runs} runs): more than "
                              f"{MAX_CELLS}; split the sweep")
    sweep = Sweep(runs, steps, seed, grid, source=source)
    keys = list(grid)
    for combo in itertools.product(*(grid[k] for k in keys)):
        sweep.cells.append(make_cell(dict(zip(keys, combo)), base, runs, steps, seed, source))
    version = code_version()
    for cell in sweep.cells:
        cell.key = cell_key(cell, version)
    return sweep


def parse_params(params, source: str) -> dict:
    """The ``[sweep]`` table, checked key by key."""
    if not isinstance(params, dict):
        _fail(source, "sweep", "must be a table")
    for key, v in params.items():
        if key not in SWEEP_KEYS:
            _fail(source, f"sweep.{key}", f"unknown key (one of {', '.join(SWEEP_KEYS)})")
        want = PY_TYPES[SWEEP_KEYS[key].type]
        if not _typed(v, want):
            _fail(source, f"sweep.{key}", f"must be {want.__name__}, got {v!r}")
    for key, declared in SWEEP_KEYS.items():
        v = params.get(key, declared.default)
        if declared.lo is not None and declared.hi is not None and \
                not declared.lo <= v <= declared.hi:
            _fail(source, f"sweep.{key}", f"must be in [{declared.lo}, {declared.hi}], got {v}")
        if declared.lo is not None and declared.hi is None and v < declared.lo:
            _fail(source, f"sweep.{key}", f"must be >= {declared.lo}, got {v}")
    return params


def parse_grid(grid, source: str) -> dict:
    """The ``[grid]`` table: known keys, each a non-empty list of distinct typed values."""
    if not isinstance(grid, dict) or not grid:
        _fail(source, "grid", "must be a table with at least one key")
    fields = scenario_fields()
    for key, values in grid.items():
        if key not in PLAIN_KEYS and key not in fields:
            _fail(source, f"grid.{key}", "unknown key (uavs, planner, estimator, or a "
                                         "scenario field like channel.sigma_db)")
        if not isinstance(values, list) or not values:
            _fail(source, f"grid.{key}", "must be a non-empty list of values")
        want = PLAIN_KEYS.get(key, fields.get(key))
        check = float if want is float else want
        for v in values:
            if check in (int, float, str) and not _typed(v, check):
                _fail(source, f"grid.{key}", f"values must be {check.__name__}, got {v!r}")
        if len(set(map(json.dumps, values))) != len(values):
            _fail(source, f"grid.{key}", "has a value twice")
    return grid


def make_cell(settings: dict, base, runs: int, steps: int, seed: int, source: str) -> Cell:
    """One grid cell's scenario, checked like a scenario file, and its plug-ins, checked
    against it."""
    from fusion.estimators.base import unsupported
    from fusion.registry import load_estimator, load_planner
    from swarm.kernel.scenario import ScenarioError, from_dict, with_overrides

    d = (base.to_dict() if base is not None else from_dict({}).to_dict())
    for k, v in settings.items():
        if "." in k:
            section, name = k.split(".", 1)
            d[section][name] = v
    try:
        sc = with_overrides(from_dict(d, source), uavs=settings.get("uavs"), seed=seed,
                            steps=steps)
    except ScenarioError as exc:
        raise UsageError(f"{source}: grid cell {settings}: {exc}") from None
    estimator = settings.get("estimator", "grid")
    planner = settings.get("planner", "fim")
    e = load_estimator(estimator)
    missing = unsupported(e, sc)
    if missing:
        _fail(source, "grid.estimator", f"{estimator} cannot estimate an unknown "
                                        f"{', '.join(missing)} (a cell's [estimator])")
    p = load_planner(planner)
    if p.max_uavs is not None and sc.uavs.count > p.max_uavs:
        _fail(source, "grid.planner", f"{planner} plans for at most {p.max_uavs} UAVs, "
                                      f"a cell has {sc.uavs.count}")
    try:
        e.params_of(sc)
        p.params_of(sc)
    except UsageError as exc:
        raise UsageError(f"{source}: grid cell {settings}: {exc}") from None
    return Cell(settings, sc, estimator, planner, runs, seed)


def load_file(path) -> Sweep:
    p = Path(path)
    data = toml_files.parse(toml_files.read_text(p, "sweep file", UsageError), str(p), UsageError)
    return parse(data, str(p), base_dir=p.parent)


def code_version() -> str:
    """A hash of the source a cell's numbers depend on (not a version string someone may
    forget to bump)."""
    h = hashlib.sha256()
    for part in NUMERICS:
        for f in sorted((ROOT / part).rglob("*.py")):
            h.update(str(f.relative_to(ROOT)).encode())
            h.update(f.read_bytes())
    return h.hexdigest()[:16]


def cell_key(cell: Cell, version: str) -> str:
    ident = {"scenario": cell.scenario.to_dict(), "estimator": cell.estimator,
             "planner": cell.planner, "runs": cell.runs, "seed": cell.seed, "code": version}
    return hashlib.sha256(json.dumps(ident, sort_keys=True).encode()).hexdigest()[:20]


def chunks(cell: Cell, workers: int) -> list[list[int]]:
    """The cell's seeds in tasks: a batch per worker for the batched path (its speed comes
    from batch size), smaller pieces otherwise (for balance)."""
    from swarm.sim.batch import batch_supported

    seeds = cell.seeds
    if batch_supported(cell.scenario, cell.estimator, cell.planner):
        size = max(1, min(256, math.ceil(len(seeds) / workers)))
    else:
        size = max(1, math.ceil(len(seeds) / (4 * workers)))
    return [seeds[i:i + size] for i in range(0, len(seeds), size)]


def run_chunk(scenario, estimator: str, planner: str, seeds: list[int]):
    """On a worker: the missions of ``seeds``, in this process (as ``swarm sim`` runs them)."""
    from swarm.sim.batch import batch_supported, run_missions
    from swarm.sim.mission import run_mission

    if batch_supported(scenario, estimator, planner):
        return run_missions(scenario, seeds)
    return [run_mission(scenario, estimator, planner, s, keep_positions=False) for s in seeds]


def cell_summary(cell: Cell, results, wall_s: float) -> dict:
    """The sim JSON of a cell: ``swarm sim``'s summary over its runs in seed order."""
    from swarm.sim.montecarlo import summary

    results = sorted(results, key=lambda r: r.seed)
    return summary(cell.scenario, cell.estimator, cell.planner, results, wall_s)
