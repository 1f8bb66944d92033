"""The reference's page of file keys: scenario, fault schedule, cluster and sweep files.

A scenario's keys come from its typed structs (``swarm.kernel.scenario``): name, type and
default from the struct, the meaning from the comment on the field's line, and the range from
the checks its ``__post_init__`` makes (read from the source: the same lines that refuse a bad
value). A schedule's keys come from the fault kinds' declarations, a cluster's and a sweep's
from their declared keys (``swarm.kernel.filekeys``).
"""

from __future__ import annotations

import ast
import inspect
import io
import textwrap
import tokenize

import msgspec


def cell(text) -> str:
    return " ".join(str(text).split()).replace("|", "\\|")


def field_comments(cls) -> dict[str, str]:
    """{field: the comment on its line, or the comment lines right above it} of a class's
    source ({} for a class made at run time, which has none)."""
    try:
        src = textwrap.dedent(inspect.getsource(cls))
    except (OSError, TypeError):
        return {}
    comments, alone = {}, {}  # line -> comment; comment lines with nothing else on them
    for t in tokenize.generate_tokens(io.StringIO(src).readline):
        if t.type == tokenize.COMMENT:
            text = t.string.lstrip("# ").strip()
            (alone if t.line.strip().startswith("#") else comments)[t.start[0]] = text
    out = {}
    for node in ast.parse(src).body[0].body:
        if isinstance(node, ast.AnnAssign) and isinstance(node.target, ast.Name):
            above, line = [], node.lineno - 1
            while line in alone:  # a comment block right above the field
                above.insert(0, alone[line])
                line -= 1
            out[node.target.id] = " ".join(above + [comments.get(node.lineno, "")]).strip()
    return out


def message_text(node) -> str:
    """The words of a message argument (an f-string's values as "...")."""
    if isinstance(node, ast.Constant):
        return str(node.value)
    if isinstance(node, ast.JoinedStr):
        return "".join(str(v.value) if isinstance(v, ast.Constant) else "…" for v in node.values)
    return ""


def checked_rules(cls, module) -> dict[str, list[str]]:
    """{field: rules} from the ``_in_range`` and ``_require`` calls of ``__post_init__``."""
    post = cls.__dict__.get("__post_init__")
    if post is None:
        return {}
    rules: dict[str, list[str]] = {}
    try:
        tree = ast.parse(textwrap.dedent(inspect.getsource(post)))
    except (OSError, TypeError):
        return {}
    for node in ast.walk(tree):
        if not (isinstance(node, ast.Call) and isinstance(node.func, ast.Name)):
            continue
        args = node.args
        if node.func.id == "_in_range" and len(args) == 5:
            lo, hi = (eval(compile(ast.Expression(a), "<range>", "eval"), vars(module))
                      for a in args[1:3])  # a constant or a module constant of the scenario
            rule = f"[{lo:g}, {hi:g}] ({message_text(args[4])})"
            rules.setdefault(message_text(args[3]), []).append(rule)
        elif node.func.id == "_require" and len(args) == 3:
            rule = message_text(args[2]).split(", got")[0]  # (the value it was given)
            rules.setdefault(message_text(args[1]), []).append(rule)
    return {k: list(dict.fromkeys(v)) for k, v in rules.items()}


def type_text(t) -> str:
    text = getattr(t, "__name__", None) if isinstance(t, type) else None
    return text or str(t).replace("typing.", "")


def default_text(f, section: str = "") -> str:
    """The default as a TOML value (what a file would say); an unset key of [truth] is the
    same as in [channel], another one's meaning says what unset means."""
    from swarm.kernel.toml_files import literal

    if f.default is not msgspec.NODEFAULT:
        if f.default is not None:
            return f"`{literal(f.default)}`"
        return "(unset: as [channel])" if section == "truth" else "(unset)"
    if f.default_factory is not msgspec.NODEFAULT:
        return f"`{literal(f.default_factory())}`"
    return "required"


def scenario_section(scenario_cls=None) -> list[str]:
    from swarm.kernel import scenario as module

    scenario_cls = scenario_cls or module.Scenario
    out = ["## Scenario files", "",
           "`swarm run|sim --scenario FILE.toml`: every key is optional (the paper's values "
           "are the defaults); an unknown key, a wrong type or a value out of range is refused "
           "with one line naming it (exit 2).", ""]
    for sec in msgspec.structs.fields(scenario_cls):
        cls = sec.type
        doc = " ".join((cls.__doc__ or "").split())
        comments = field_comments(cls)
        rules = checked_rules(cls, module)
        out += [f"### [{sec.name}]", "", doc, "", "| key | type | default | range, rule | "
                "meaning |", "|---|---|---|---|---|"]
        for f in msgspec.structs.fields(cls):
            out.append(f"| `{f.name}` | `{cell(type_text(f.type))}` | {cell(default_text(f, sec.name))} | "
                       f"{cell('; '.join(rules.get(f.name, [])))} | "
                       f"{cell(comments.get(f.name, ''))} |")
        other = [r for k, v in rules.items() if k not in cls.__struct_fields__ for r in v]
        if other:
            out += ["", "Also checked: " + "; ".join(f"`{k}` {r}" if k else r
                                                   for k, v in rules.items()
                                                   if k not in cls.__struct_fields__ for r in v)]
        out.append("")
    return out


def schedule_section() -> list[str]:
    from swarm.runtime.faults import kinds as registry

    from swarm.runtime.faults.schedule import ENTRY_KEYS

    out = ["## Fault schedules", "",
           "`swarm run --faults FILE.toml`: one `[[fault]]` table per fault. Every fault has "
           "`kind` and `target`, starts at `step` (lockstep) or `at_s` (real time) and, when "
           "its kind has a window, ends at `until_step` or after `for_s` seconds.", ""]
    out += declared_table("### [[fault]]", ENTRY_KEYS)
    out += ["### Each kind's own keys", "",
            "| kind | key | type, range | required | meaning |", "|---|---|---|---|---|"]
    for kind in registry.load().values():
        if not kind.params:
            out.append(f"| `{kind.name}` | | | | {cell(kind.doc)} (no keys of its own) |")
        for q in kind.params:
            out.append(f"| `{kind.name}` | `{q.name}` | {cell(q.describe())} | "
                       f"{'yes' if q.required else 'no'} | {cell(q.doc)} |")
    return out + [""]


def declared_table(title: str, keys: dict) -> list[str]:
    out = [title, "", "| key | type | default | range | meaning |", "|---|---|---|---|---|"]
    for name, k in keys.items():
        default = "required" if k.required else ("(none)" if k.default is None
                                                 else f"`{k.default}`")
        out.append(f"| `{name}` | {k.type} | {cell(default)} | {k.range_text()} | "
                   f"{cell(k.doc)} |")
    return out + [""]


def files_page(scenario_cls=None) -> str:
    from swarm.runtime.cluster import BUS_KEYS, HOST_KEYS, SSH_KEYS
    from swarm.sim.sweep import PLAIN_KEYS, SWEEP_KEYS

    out = ["# File keys", "",
           "Every key of the files the tool reads, with its type, default and range "
           "(generated from the structs and declarations that validate them).", ""]
    out += scenario_section(scenario_cls)
    out += schedule_section()
    out += ["## Cluster files", "", "`swarm run --hosts CLUSTER.toml`: optional `[ssh]` and "
            "`[bus]` tables and one `[[host]]` table per machine.", ""]
    out += declared_table("### [ssh]", SSH_KEYS)
    out += declared_table("### [bus]", BUS_KEYS)
    out += declared_table("### [[host]]", HOST_KEYS)
    out += ["## Sweep files", "", "`swarm sweep FILE.toml`: `[sweep]` sets the runs, `[grid]` "
            "lists values per key; every combination is a cell.", ""]
    out += declared_table("### [sweep]", SWEEP_KEYS)
    out += ["### [grid]", "", "A list of values for any of: "
            + ", ".join(f"`{k}` ({t.__name__})" for k, t in PLAIN_KEYS.items())
            + ", or a scenario key as `section.key` (e.g. `channel.sigma_db`).", ""]
    return "\n".join(out) + "\n"
