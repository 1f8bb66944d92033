"""The tuning knobs a plug-in declares: one typed struct (``Params``) per estimator or planner,
each field with its default, range and meaning (``msgspec.Meta``), set from the scenario's
``[estimator.params]`` and ``[planner.params]`` tables and checked like every other key (an
unknown key, a wrong type or a value out of range: one line naming it, exit 2).

``swarm plugins`` and the reference list them from the same declaration.
"""

from __future__ import annotations

import msgspec

from swarm.kernel.errors import UsageError


class NoParams(msgspec.Struct, forbid_unknown_fields=True, frozen=True):
    """No parameters."""


def read_params(cls, table: dict, section: str):
    """``cls.Params`` from a scenario's ``[<section>.params]`` table (defaults for the rest)."""
    try:
        return msgspec.convert(table or {}, cls.Params)
    except msgspec.ValidationError as exc:
        text, where = str(exc), f"{section}.params"
        if " - at `$" in text:  # "Expected `int` <= 8 - at `$.refine`": name the key first
            text, path = text.rsplit(" - at `$", 1)
            where += "." + path.rstrip("`").lstrip(".")
        name = getattr(cls, "name", cls.__name__)
        raise UsageError(f"scenario: {where}: {text} ({name}'s parameters: "
                         f"{', '.join(cls.Params.__struct_fields__) or 'none'})") from None

def describe(params_cls) -> list[dict]:
    """Every parameter of a ``Params`` struct: name, type, default, range, doc."""
    schema = msgspec.json.schema(params_cls)
    body = schema.get("$defs", {}).get(params_cls.__name__, schema)
    out = []
    for name, prop in body.get("properties", {}).items():
        lo, hi = prop.get("minimum"), prop.get("maximum")
        rng = (f"[{lo:g}, {hi:g}]" if lo is not None and hi is not None else
               f">= {lo:g}" if lo is not None else f"<= {hi:g}" if hi is not None else "")
        out.append({"name": name, "type": prop.get("type", "any"),
                    "default": prop.get("default"), "range": rng,
                    "doc": prop.get("description", "")})
    return out
