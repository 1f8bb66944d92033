"""Scenario: every parameter of a mission, with the paper's values as defaults.

A scenario is loaded from TOML (every key optional), then command-line overrides are applied.
Validation is strict: an unknown key, a wrong type or an impossible value raises
``ScenarioError`` with one line naming the field, which the CLI turns into exit code 2.

Rule for more UAVs than the listed starts (the paper's three unless ``starts_m`` is set): UAV
4, 5, ... start on a lattice the distance limits hold with a step of flight to spare at both
ends (``swarm.kernel.lattice``): spacing ``max(1000 m, r_min + 2 v T + 100 m)`` (shrunk
towards ``r_min + 2 v T + 100 m`` if that is what fits), a near-square block unless
``lattice_columns`` is set, beside the listed starts (its first column a spacing east of the
easternmost), rows centred on them, the whole swarm at most ``r_max - (2 v T + 100 m)``
across. A swarm no such lattice fits is refused, in one line naming r_max_m (or
lattice_columns) and the value it needs.
Every UAV starts heading towards the centre of the search area.
"""

from __future__ import annotations

import math
from pathlib import Path

import msgspec

from swarm.kernel import lattice, toml_files


class ScenarioError(ValueError):
    """A scenario value is invalid; the message is one line naming the field."""


PAPER_STARTS = ((2000.0, 3000.0), (1000.0, 4000.0), (1000.0, 2000.0))


def _require(ok: bool, field: str, what: str) -> None:
    if not ok:
        raise ValueError(f"{field} {what}")


def _finite(*values: float) -> bool:
    return all(isinstance(v, (int, float)) and math.isfinite(v) for v in values)


def _in_range(value: float, lo: float, hi: float, field: str, why: str) -> None:
    """A physical range check; the message says the range and why it is the range."""
    _require(_finite(value) and lo <= value <= hi, field,
             f"must be in [{lo:g}, {hi:g}] ({why}), got {value!r}")


POSITION_LIMIT_M = 1e7  # 10 000 km: beyond this a coordinate is garbage (also the gate's limit)


class Channel(msgspec.Struct, forbid_unknown_fields=True, frozen=True):
    """Log-distance path loss with log-normal shadowing (paper eq. 1-3)."""

    pt_dbm: float = 30.0  # not given in the paper: 1 W, a handheld radio's order of magnitude
    pl0_db: float = 12.1
    d0_m: float = 10.0
    path_loss_exponent: float = 3.0
    sigma_db: float = 3.0

    def __post_init__(self) -> None:
        _in_range(self.pt_dbm, -100.0, 100.0, "pt_dbm", "dBm: 0.1 pW to 10 MW")
        _in_range(self.pl0_db, -50.0, 200.0, "pl0_db", "dB of path loss at d0")
        _in_range(self.d0_m, 0.01, 1000.0, "d0_m", "the model's reference distance in metres")
        _in_range(self.path_loss_exponent, 1.0, 10.0, "path_loss_exponent",
                  "free space is 2, dense urban up to 6")
        _in_range(self.sigma_db, 0.01, 50.0, "sigma_db", "shadowing std in dB")


class Area(msgspec.Struct, forbid_unknown_fields=True, frozen=True):
    """The search disc: the source and the EKF's initial guess are uniform in it."""

    radius_m: float = 7000.0
    center_m: tuple[float, float] = (0.0, 0.0)

    def __post_init__(self) -> None:
        _in_range(self.radius_m, 1.0, 1e6, "radius_m", "metres: up to 1000 km")
        for v in self.center_m:
            _in_range(v, -POSITION_LIMIT_M, POSITION_LIMIT_M, "center_m",
                      "metres from the origin")


class Uavs(msgspec.Struct, forbid_unknown_fields=True, frozen=True):
    """The swarm: how many UAVs, where they start, how they fly (paper eq. 11-12) and the
    distances they keep."""

    count: int = 3
    starts_m: tuple[tuple[float, float], ...] = PAPER_STARTS
    speed_mps: float = 41.667  # 150 km/h
    period_s: float = 10.0  # T
    max_turn_deg: float = 40.0  # per step
    r_min_m: float = 100.0
    # the whole swarm starts at most r_max_m - (2 v T + 100 m) across (see lattice_columns)
    r_max_m: float = 20000.0
    # UAVs past the listed starts to a lattice row; unset: ceil(sqrt(k)) for k of them, a
    # near-square block (a row of 10 made 1000 UAVs a 100 km strip, beyond any r_max)
    lattice_columns: int | None = None

    def __post_init__(self) -> None:
        _require(1 <= self.count <= 10000, "count", "must be between 1 and 10000")
        _require(self.lattice_columns is None or 1 <= self.lattice_columns <= 1000,
                 "lattice_columns", "must be between 1 and 1000")
        for p in self.starts_m:
            for v in p:
                _in_range(v, -POSITION_LIMIT_M, POSITION_LIMIT_M, "starts_m",
                          "metres from the origin")
        _in_range(self.speed_mps, 0.1, 1000.0, "speed_mps", "m/s: a UAV, not a rocket")
        _in_range(self.period_s, 0.01, 3600.0, "period_s", "seconds between samples")
        _require(self.step_m <= 1e5, "speed_mps * period_s",
                 f"must be at most 100 km per step, got {self.step_m:g} m")
        _require(_finite(self.max_turn_deg) and 0 < self.max_turn_deg <= 180,
                 "max_turn_deg", "must be in (0, 180]")
        _in_range(self.r_min_m, 0.0, POSITION_LIMIT_M, "r_min_m", "metres")
        _in_range(self.r_max_m, 1.0, 2 * POSITION_LIMIT_M, "r_max_m", "metres")
        _require(self.r_min_m <= self.r_max_m, "r_min_m", "must be <= r_max_m")
        too_wide = lattice.problem(self)  # the UAVs past the listed starts: no lattice fits
        if too_wide:
            raise ValueError(too_wide)

    @property
    def step_m(self) -> float:
        """Distance flown per period, v*T (paper eq. 12a)."""
        return self.speed_mps * self.period_s


class Run(msgspec.Struct, forbid_unknown_fields=True, frozen=True):
    """The mission: its seed (the source, the noise, the EKF's guess) and its length."""

    seed: int = 0
    steps: int = 60

    def __post_init__(self) -> None:
        _require(0 <= self.seed < 2**63, "seed", "must be in [0, 2^63)")
        _require(1 <= self.steps <= 100000, "steps", "must be between 1 and 100000")


KNOWN, UNKNOWN = "known", "unknown"
PluginValue = bool | int | float | str  # a plug-in parameter's value in a scenario file


class EstimatorModel(msgspec.Struct, forbid_unknown_fields=True, frozen=True):
    """What the estimator knows of the channel: ``[channel]`` is its model; a parameter it
    does not know is estimated (its posterior is reported with every estimate) under a flat
    prior on its range."""

    pt: str = KNOWN  # "known" | "unknown": the source's transmit power
    pt_range_dbm: tuple[float, float] = (-20.0, 80.0)  # 10 uW to 100 kW: a wide flat prior
    exponent: str = KNOWN  # "known" | "unknown": the path-loss exponent lambda
    exponent_range: tuple[float, float] = (2.0, 4.5)
    # the estimator plug-in's own parameters (its Params: ``swarm plugins`` lists them),
    # checked against the plug-in the run uses
    params: dict[str, PluginValue] = msgspec.field(default_factory=dict)

    def __post_init__(self) -> None:
        for name in ("pt", "exponent"):
            _require(getattr(self, name) in (KNOWN, UNKNOWN), name,
                     f"must be \"known\" or \"unknown\", got {getattr(self, name)!r}")
        lo, hi = self.pt_range_dbm
        _in_range(lo, -100.0, 100.0, "pt_range_dbm", "dBm")
        _in_range(hi, -100.0, 100.0, "pt_range_dbm", "dBm")
        _require(hi - lo >= 1.0, "pt_range_dbm", f"must be [lo, hi] with hi >= lo + 1 dB, got "
                                                 f"[{lo:g}, {hi:g}]")
        lo, hi = self.exponent_range
        _in_range(lo, 1.0, 10.0, "exponent_range", "path-loss exponents")
        _in_range(hi, 1.0, 10.0, "exponent_range", "path-loss exponents")
        _require(hi - lo >= 0.1, "exponent_range", f"must be [lo, hi] with hi >= lo + 0.1, "
                                                   f"got [{lo:g}, {hi:g}]")

    @property
    def pt_unknown(self) -> bool:
        return self.pt == UNKNOWN

    @property
    def exponent_unknown(self) -> bool:
        return self.exponent == UNKNOWN

    @property
    def nuisance(self) -> tuple[str, ...]:
        """The channel parameters the estimator does not know, in state order."""
        return (("pt_dbm",) if self.pt_unknown else ()) + (
            ("path_loss_exponent",) if self.exponent_unknown else ())


class PlannerModel(msgspec.Struct, forbid_unknown_fields=True, frozen=True):
    """What the scenario asks of the planner plug-in: its parameters (its Params: ``swarm
    plugins`` lists them), checked against the planner the run uses."""

    params: dict[str, PluginValue] = msgspec.field(default_factory=dict)


class TruthChannel(msgspec.Struct, forbid_unknown_fields=True, frozen=True, omit_defaults=True):
    """The channel the sensors measure with, where it differs from ``[channel]`` (the
    estimator's model); an absent key is the same as there."""

    pt_dbm: float | None = None
    path_loss_exponent: float | None = None
    sigma_db: float | None = None
    pl0_db: float | None = None


class Programs(msgspec.Struct, forbid_unknown_fields=True, frozen=True, omit_defaults=True):
    """``[exec]``: UAVs or the fusion as programs of another language, as ``swarm run
    --uav-exec`` / ``--fusion-exec`` (which win): the stdio protocol v1, or, for a command
    starting ``native:``, a program that joins the bus itself (its spec in $SWARM_SPEC)."""

    uav: str | None = None  # every UAV (but those of by_id)
    fusion: str | None = None
    by_id: dict[str, str] = msgspec.field(default_factory=dict)  # [exec.by_id] 3 = "CMD"

    def entries(self) -> dict[str, str]:
        """As ``swarm.runtime.run_specs.parse_programs`` takes them: uav, fusion, uav/J."""
        out = {k: v for k, v in (("uav", self.uav), ("fusion", self.fusion)) if v}
        out.update({f"uav/{j}": v for j, v in self.by_id.items()})
        return out


class Scenario(msgspec.Struct, forbid_unknown_fields=True, frozen=True):
    channel: Channel = msgspec.field(default_factory=Channel)
    area: Area = msgspec.field(default_factory=Area)
    uavs: Uavs = msgspec.field(default_factory=Uavs)
    run: Run = msgspec.field(default_factory=Run)
    estimator: EstimatorModel = msgspec.field(default_factory=EstimatorModel)
    planner: PlannerModel = msgspec.field(default_factory=PlannerModel)
    truth: TruthChannel = msgspec.field(default_factory=TruthChannel)
    exec: Programs = msgspec.field(default_factory=Programs)

    def __post_init__(self) -> None:
        try:
            truth = self.sensor_channel
        except ValueError as exc:
            raise ValueError(f"truth: {exc}") from None
        m = self.estimator
        for unknown, name, field, (lo, hi), unit in (
                (m.pt_unknown, "pt_dbm", "pt_range_dbm", m.pt_range_dbm, " dBm"),
                (m.exponent_unknown, "path_loss_exponent", "exponent_range", m.exponent_range,
                 "")):
            value = getattr(truth, name)
            # a flat prior that excludes the truth cannot contain it after any data: the
            # estimate ends far off while claiming metres
            _require(not unknown or lo <= value <= hi, f"estimator.{field}",
                     f"[{lo:g}, {hi:g}]{unit} excludes the true {name} {value:g}{unit} "
                     "([truth] or [channel]): the prior must contain it")

    @property
    def sensor_channel(self) -> Channel:
        """The channel the UAVs' sensors measure with: ``[channel]`` with ``[truth]`` on top
        (the estimator never sees this one unless it is the same)."""
        over = {k: v for k, v in msgspec.structs.asdict(self.truth).items() if v is not None}
        if not over:
            return self.channel
        return msgspec.structs.replace(self.channel, **over)

    @property
    def mismatched(self) -> bool:
        """The sensors' channel differs from what the estimator assumes (beyond what it
        estimates)."""
        known = {"sigma_db", "pl0_db", "d0_m"} | ({"pt_dbm"} if not self.estimator.pt_unknown
                                                 else set()) | (
            {"path_loss_exponent"} if not self.estimator.exponent_unknown else set())
        a, b = self.channel, self.sensor_channel
        return any(getattr(a, k) != getattr(b, k) for k in known)

    def start_positions(self) -> dict[int, tuple[float, float]]:
        """Start of every UAV id 1..count (the rule for extra UAVs is in the module doc)."""
        return {j: start_position(self, j) for j in range(1, self.uavs.count + 1)}

    def start_heading(self, position: tuple[float, float]) -> float:
        """Initial heading (rad): towards the centre of the search area."""
        cx, cy = self.area.center_m
        return math.atan2(cy - position[1], cx - position[0])

    def to_dict(self) -> dict:
        return msgspec.to_builtins(self)


def start_position(scenario: Scenario, uav_id: int) -> tuple[float, float]:
    """Start of UAV ``uav_id`` (1-based): the listed starts first, then the lattice rule."""
    starts = scenario.uavs.starts_m
    if uav_id <= len(starts):
        return tuple(float(v) for v in starts[uav_id - 1])
    return lattice.start(scenario.uavs, uav_id, tuple(scenario.area.center_m))


def _error_line(exc: msgspec.ValidationError, source: str) -> str:
    text = str(exc)
    # msgspec says "... - at `$.uavs`"; turn it into "uavs.count must ..." style.
    if " - at `$" in text:
        msg, path = text.rsplit(" - at `$", 1)
        path = path.rstrip("`").lstrip(".")
        return f"{source}: {path + ': ' if path else ''}{msg}"
    return f"{source}: {text}"


def from_dict(data: dict, source: str = "scenario") -> Scenario:
    try:
        return msgspec.convert(data, Scenario)
    except msgspec.ValidationError as exc:
        raise ScenarioError(_error_line(exc, source)) from None
    except (RecursionError, OverflowError, TypeError) as exc:  # absurd nesting or numbers
        raise ScenarioError(f"{source}: not a scenario ({type(exc).__name__})") from None


def from_toml(text: str, source: str = "scenario") -> Scenario:
    """A scenario from TOML text (``source`` names it in error messages)."""
    return from_dict(toml_files.parse(text, source, ScenarioError), source)


def load(path: str | Path | None = None) -> Scenario:
    """Load a TOML scenario (``None``: the paper's defaults)."""
    if path is None:
        return Scenario()
    return from_toml(toml_files.read_text(path, "scenario file", ScenarioError), str(Path(path)))


def with_overrides(scenario: Scenario, *, uavs: int | None = None, seed: int | None = None,
                   steps: int | None = None) -> Scenario:
    """Apply command-line overrides (they win over the file), re-validating."""
    data = scenario.to_dict()
    if uavs is not None:
        data["uavs"]["count"] = uavs
    if seed is not None:
        data["run"]["seed"] = seed
    if steps is not None:
        data["run"]["steps"] = steps
    return from_dict(data, "options")


def to_toml(scenario: Scenario) -> str:
    """Write a scenario back as TOML (for recordings and `swarm run` child processes)."""
    lines = []
    for section, values in scenario.to_dict().items():
        lines.append(f"[{section}]")
        for key, value in values.items():
            if value is not None:
                lines.append(f"{key} = {toml_files.literal(value)}")
        lines.append("")
    return "\n".join(lines)
