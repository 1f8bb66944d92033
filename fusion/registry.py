"""Estimators and planners by name: the plug-in registry.

A name is either one registered under the entry-point groups ``uav_swarm_rss.estimators`` /
``uav_swarm_rss.planners`` (the built-in ones are registered there by pyproject.toml, exactly
like a third-party package would register its own), or ``module:Name`` for a class (or, for a
planner, a plain function ``plan(request) -> headings``) importable from ``sys.path``. So a
researcher adds an estimator or planner without forking:

    # my_planners.py
    from fusion.planners.base import Planner
    class ZigZag(Planner):
        def plan(self, request): ...

    swarm sim --planner my_planners:ZigZag      (or register it as an entry point)

An unknown or broken name is a ``UsageError`` (exit 2, one line) before anything starts.
"""

from __future__ import annotations

import importlib
import tomllib
from importlib.metadata import entry_points
from pathlib import Path

from fusion.estimators.base import Estimator
from fusion.planners.base import Planner
from swarm.kernel.errors import UsageError

PLANNER_GROUP = "uav_swarm_rss.planners"
ESTIMATOR_GROUP = "uav_swarm_rss.estimators"

SOURCE_TREE = Path(__file__).resolve().parents[1] / "pyproject.toml"


def registered(group: str) -> dict[str, str]:
    """{name: "module:attr"} of a group's entry points: the installed distribution's, or,
    in a source tree never installed, pyproject.toml's own table (written once, there)."""
    found = {ep.name: ep.value for ep in entry_points(group=group)}
    if found or not SOURCE_TREE.is_file():
        return found
    with SOURCE_TREE.open("rb") as f:
        return dict(tomllib.load(f).get("project", {}).get("entry-points", {}).get(group, {}))


def _import(target: str, what: str, name: str):
    module, _, attr = target.partition(":")
    try:
        obj = importlib.import_module(module)
        for part in attr.split("."):
            obj = getattr(obj, part)
    except Exception as exc:  # ImportError, AttributeError, or the plug-in's own failure
        raise UsageError(f"{what} {name!r}: cannot load {target}: "
                         f"{type(exc).__name__}: {exc}") from None
    return obj


def _resolve(group: str, what: str, name: str):
    table = registered(group)
    if not table:
        raise UsageError(f"no {what} is registered ({group}): the package's metadata is "
                         "missing; install it (pip install -e .)")
    if name in table:
        return _import(table[name], what, name)
    if ":" in name:
        return _import(name, what, name)
    raise UsageError(f"unknown {what} {name!r} (choose from {', '.join(sorted(table))}, "
                     f"or give module:Name)")


class FunctionPlanner(Planner):
    """A plain function ``plan(request) -> headings`` as a Planner."""

    function = None

    def plan(self, request):
        return type(self).function(request)


def load_planner(name: str) -> type[Planner]:
    """The Planner class called ``name``."""
    obj = _resolve(PLANNER_GROUP, "planner", name)
    if isinstance(obj, type) and issubclass(obj, Planner):
        return obj
    if callable(obj) and not isinstance(obj, type):
        return type(f"FunctionPlanner_{getattr(obj, '__name__', 'plan')}", (FunctionPlanner,),
                    {"function": staticmethod(obj), "name": name})
    raise UsageError(f"planner {name!r}: {obj!r} is neither a Planner subclass nor a function")


def load_estimator(name: str) -> type[Estimator]:
    """The Estimator class called ``name``."""
    obj = _resolve(ESTIMATOR_GROUP, "estimator", name)
    if isinstance(obj, type) and issubclass(obj, Estimator):
        return obj
    raise UsageError(f"estimator {name!r}: {obj!r} is not an Estimator subclass")


def make_estimator(name: str, scenario, seed: int) -> Estimator:
    return built(lambda: load_estimator(name).from_scenario(scenario, seed), "estimator", name)


def make_planner(name: str, scenario, seed: int) -> Planner:
    return built(lambda: load_planner(name)(scenario, seed), "planner", name)


def built(make, what: str, name: str):
    """A plug-in's instance; one that leaves out a method the engine calls (an abstract
    one of its base) is refused in one line, before anything starts."""
    try:
        return make()
    except TypeError as exc:
        if "abstract" not in str(exc):
            raise
        raise UsageError(f"{what} {name!r} cannot be used: {exc}") from None
