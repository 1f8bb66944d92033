"""``swarm plugins [--json]``: the estimators, planners and fault kinds this installation
can use, by name, with what each declares (what a scenario or schedule may ask of it)."""

from __future__ import annotations

import json

from swarm.commands.options import human


def first_line(doc: str | None) -> str:
    """A docstring's first paragraph, on one line."""
    para = (doc or "").strip().split("\n\n")[0]
    return " ".join(line.strip() for line in para.splitlines())


def catalogue() -> dict:
    """{"estimators": [...], "planners": [...], "fault_kinds": [...]}, each entry a name, its
    source, its first doc line and what it declares."""
    from fusion.params import describe
    from fusion.registry import (ESTIMATOR_GROUP, PLANNER_GROUP, load_estimator, load_planner,
                                 registered)
    from swarm.runtime.faults import kinds as registry

    out = {"estimators": [], "planners": [], "fault_kinds": []}
    for name, target in sorted(registered(ESTIMATOR_GROUP).items()):
        cls = load_estimator(name)
        out["estimators"].append({"name": name, "source": target, "doc": first_line(cls.__doc__),
                                  "estimates": sorted(cls.estimates),
                                  "batched": bool(vars(cls).get("batched", False)),
                                  "params": describe(cls.Params)})
    for name, target in sorted(registered(PLANNER_GROUP).items()):
        cls = load_planner(name)
        out["planners"].append({"name": name, "source": target, "doc": first_line(cls.__doc__),
                                "max_uavs": cls.max_uavs, "uses_truth": cls.uses_truth,
                                "batched": bool(vars(cls).get("batched", False)),
                                "params": describe(cls.Params)})
    for kind in registry.load().values():
        out["fault_kinds"].append({
            "name": kind.name, "doc": kind.doc, "window": kind.window,
            "targets": list(kind.targets), "reproducible": kind.reproducible,
            "needs": ("real time" if kind.realtime_only else "lockstep" if kind.lockstep_only
                      else "either"), "network": kind.network,
            "params": [{"name": q.name, "type": q.type, "required": q.required,
                        "default": q.default, "range": q.describe() if q.type != "choice"
                        else list(q.choices), "doc": q.doc} for q in kind.params]})
    return out


def param_text(params: list[dict]) -> str:
    """``name = default (range)``, one per line ("-": none)."""
    return "\n".join(f"{q['name']} = {q['default']} {q['range']}".rstrip()
                     for q in params) or "-"


def cmd_plugins(args) -> int:
    from rich.markup import escape
    from rich.table import Table

    from swarm.kernel.terminal import console

    c = catalogue()
    if args.json:
        print(json.dumps(c))
    out = console(human(args), width=130)
    t = Table(title="estimators (--estimator NAME, or module:Class)")
    for col in ("name", "estimates unknown", escape("[estimator.params]"), "source", "about"):
        t.add_column(col)
    for e in c["estimators"]:
        t.add_row(e["name"], ", ".join(e["estimates"]) or "-", param_text(e["params"]),
                  e["source"], escape(e["doc"]))
    out.print(t)
    t = Table(title="planners (--planner NAME, or module:Class)")
    for col in ("name", "max UAVs", escape("[planner.params]"), "source", "about"):
        t.add_column(col)
    for p in c["planners"]:
        t.add_row(p["name"] + (" (uses the truth)" if p["uses_truth"] else ""),
                  str(p["max_uavs"] or "any"), param_text(p["params"]), p["source"],
                  escape(p["doc"]))
    out.print(t)
    t = Table(title="fault kinds (swarm run --faults; more from $SWARM_FAULT_KINDS)")
    for col in ("kind", "window", "targets", "fields", "reproducible", "about"):
        t.add_column(col)
    for k in c["fault_kinds"]:
        fields = ", ".join(q["name"] + ("" if q["required"] else "?") for q in k["params"])
        t.add_row(k["name"], k["window"], ",".join(k["targets"]), fields or "-",
                  "yes" if k["reproducible"] else "no (packet timing)", escape(k["doc"]))
    out.print(t)
    return 0


def add_parsers(sub) -> None:
    p = sub.add_parser("plugins", help="the estimators, planners and fault kinds this "
                                       "installation can use, and what each declares")
    p.add_argument("--json", action="store_true", help="one JSON object on stdout")
    p.set_defaults(func=cmd_plugins)
