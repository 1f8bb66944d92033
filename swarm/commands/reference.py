"""``swarm reference [PAGE] [--out DIR]``: the reference, made from the code, as Markdown.

Every command and option (from the argument parser), every key of the scenario (from its
typed structs, with the ranges its validation checks), of a fault schedule (from the fault
kinds' declarations), of a cluster and of a sweep file (from their declared keys), every bus
key (from ``Keys``) with its message schema, every exit status, and the plug-ins with their
parameters. The documentation site is built from these pages (``docs/hooks/reference.py``),
so removing an option or a key changes the reference with no hand edit.
"""

from __future__ import annotations

import argparse
import inspect
import json
import sys
from pathlib import Path

import msgspec

from swarm.commands.reference_files import cell, files_page


def sub_commands(parser: argparse.ArgumentParser) -> dict[str, argparse.ArgumentParser]:
    for action in parser._actions:  # argparse keeps its subcommands there (stdlib's own API)
        if isinstance(action, argparse._SubParsersAction):
            return dict(action.choices)
    return {}


def command_help(parser: argparse.ArgumentParser) -> dict[str, str]:
    for action in parser._actions:
        if isinstance(action, argparse._SubParsersAction):
            return {a.dest: a.help or "" for a in action._choices_actions}
    return {}


def option_rows(p: argparse.ArgumentParser) -> list[str]:
    rows = []
    for a in p._actions:
        if isinstance(a, argparse._HelpAction):
            continue
        name = ", ".join(f"`{s}`" for s in a.option_strings) or f"`{a.metavar or a.dest}`"
        if a.option_strings and a.nargs != 0:
            meta = a.metavar if a.metavar is not None else a.dest.upper()
            name += f" `{' '.join(meta) if isinstance(meta, tuple) else meta}`"
        default = "" if a.default in (None, False, argparse.SUPPRESS) or a.nargs == 0 \
            else f"`{a.default}`"
        choices = f" (one of {', '.join(map(str, a.choices))})" if a.choices else ""
        text = (a.help or "").replace("%(default)s", str(a.default)) + choices
        rows.append(f"| {name} | {cell(default)} | {cell(text)} |")
    return rows


def commands_page(parser: argparse.ArgumentParser) -> str:
    """Every command, its usage and its options (``parser``: swarm's, ``swarm.cli``)."""
    helps = command_help(parser)
    out = ["# Commands", "",
           "Every command of `swarm` and each of its options, as `swarm COMMAND --help` says "
           "them (this page is generated from the argument parser).", "",
           "| command | what it does |", "|---|---|"]
    subs = sub_commands(parser)
    out += [f"| [`swarm {n}`](#swarm-{n}) | {cell(helps.get(n, ''))} |" for n in subs]
    for name, p in subs.items():
        usage = " ".join(p.format_usage().split())
        out += ["", f"## swarm {name}", "", cell(helps.get(name, "")), "", "```text",
                usage.replace("usage: ", ""), "```", ""]
        rows = option_rows(p)
        if rows:
            out += ["| option | default | meaning |", "|---|---|---|", *rows]
    return "\n".join(out) + "\n"


def bus_page() -> str:
    """Every key of a run, who sends it to whom, and the schema of each message kind."""
    from swarm.kernel.keys import Keys
    from swarm.kernel.messages import KINDS, json_schema, kind_of_key, schema_name

    keys = Keys("<run>")
    out = ["# Bus keys and messages", "",
           "Every key of a run on Zenoh (from `swarm.kernel.keys.Keys`), then the JSON "
           "Schema of every message kind, as recorded in every MCAP file (schema encoding "
           "`jsonschema`, message encoding `json`).", "",
           "| key | message | who, to whom, what |", "|---|---|---|"]
    placeholders = {"uav_id": "<id>", "role": "<role>", "ident": "<id>"}
    for name, member in inspect.getmembers(Keys):
        if name.startswith("_"):
            continue
        if isinstance(member, property):
            key, doc = getattr(keys, name), member.__doc__
        elif isinstance(inspect.getattr_static(Keys, name), staticmethod):
            params = list(inspect.signature(member).parameters)
            key, doc = member(*(placeholders.get(p, f"<{p}>") for p in params)), member.__doc__
        elif inspect.isfunction(member):
            params = list(inspect.signature(member).parameters)[1:]
            key, doc = member(keys, *(placeholders.get(p, f"<{p}>") for p in params)), \
                member.__doc__
        else:
            continue
        kind = kind_of_key(key)
        msg = f"`{schema_name(kind)}`" if kind else ""
        out.append(f"| `{key}` | {msg} | {cell(doc or '')} |")
    for kind in KINDS:
        schema = json.loads(json_schema(kind))
        out += ["", f"## {schema_name(kind)}", "", cell(KINDS[kind].__doc__ or ""), "",
                "```json", json.dumps(schema, indent=1), "```"]
    return "\n".join(out + event_details()) + "\n"


def event_details() -> list[str]:
    """The ``detail`` of each event kind (``swarm.kernel.events``): one table per kind."""
    from swarm.kernel.events import DETAILS

    out = ["", "## Event details", "",
           "An `Event`'s `detail` is a JSON object whose fields its `kind` declares (fields "
           "left at their default are absent; readers ignore fields they do not know)."]
    for kind, cls in sorted(DETAILS.items()):
        out += ["", f"### `{kind}`", "", cell(first_paragraph(cls.__doc__) or ""), ""]
        if cls.__struct_fields__:
            out += ["| field | type | default |", "|---|---|---|"]
        for f in msgspec.structs.fields(cls):
            default = "required" if f.required else json.dumps(
                f.default if f.default is not msgspec.NODEFAULT else f.default_factory())
            out.append(f"| `{f.name}` | `{type_name(f.type)}` | {default} |".replace(
                " | None", " \\| None").replace("int | dict", "int \\| dict"))
    return out


def type_name(tp) -> str:
    """``int | None`` and ``list[str]`` as a reader writes them."""
    return getattr(tp, "__name__", None) if isinstance(tp, type) else \
        str(tp).replace("typing.", "")


def exit_page() -> str:
    """Every exit status a command can end with."""
    from swarm.commands.check import EXIT_UNKNOWN
    from swarm.kernel import errors

    codes = [(0, "done as asked; every promise it printed was checked (`complete`, "
                 "`identical`, `lost 0`)")]
    for name, obj in inspect.getmembers(errors, inspect.isclass):
        if issubclass(obj, errors.SwarmError) and isinstance(obj.__dict__.get("exit_code"), int):
            codes.append((obj.exit_code, f"`{name}`: {first_paragraph(obj.__doc__)}"))
    source = inspect.getsource(errors).splitlines()
    for line in source:  # module constants: EXIT_NAME = N  # what it means
        if line.startswith("EXIT_") and "#" in line:
            value = getattr(errors, line.split("=")[0].strip())
            codes.append((value, line.split("#", 1)[1].strip()))
    codes.append((EXIT_UNKNOWN, "`swarm check`, `swarm chaos`: nothing was violated, but "
                                "something could not be checked (the verdict is unknown)"))
    from swarm.kernel.stdio import EXIT_PROTOCOL

    codes.append((EXIT_PROTOCOL, "`swarm uav`/`swarm fusion` as an adapter: its program of "
                                 "another language broke the stdio protocol (the run that "
                                 "started it names the line and exits 1)"))
    codes.append((130, "interrupted (Ctrl-C); SIGTERM and SIGHUP give 128 + the signal "
                       "number; files are finished first"))
    out = ["# Exit statuses", "",
           "Every command ends with one of these, and on failure one line on stderr naming "
           "the cause (generated from `swarm.kernel.errors` and the checker).", "",
           "| status | meaning |", "|---|---|"]
    out += [f"| {code} | {cell(text)} |" for code, text in sorted(set(codes))]
    return "\n".join(out) + "\n"


def first_paragraph(doc: str | None) -> str:
    return " ".join((doc or "").strip().split("\n\n")[0].split())


def plugins_page() -> str:
    """The estimators, planners and fault kinds, with what each declares."""
    from swarm.commands.plugins import catalogue

    c = catalogue()
    out = ["# Plug-ins", "",
           "The estimators, planners and fault kinds of this installation (`swarm plugins "
           "--json`), with the parameters each declares: a scenario sets an estimator's in "
           "`[estimator.params]` and a planner's in `[planner.params]`.", ""]
    for group, title, section in (("estimators", "Estimators", "estimator.params"),
                                  ("planners", "Planners", "planner.params")):
        out += [f"## {title}", ""]
        for e in c[group]:
            out += [f"### {e['name']}", "", cell(e["doc"]), "",
                    f"`{e['source']}`" + ("; batched (many missions at once)"
                                          if e.get("batched") else "")]
            if e["params"]:
                out += ["", f"| `[{section}]` key | type | default | range | meaning |",
                        "|---|---|---|---|---|"]
                out += [f"| `{q['name']}` | {q['type']} | `{q['default']}` | {q['range']} | "
                        f"{cell(q['doc'])} |" for q in e["params"]]
            out.append("")
    out += ["## Fault kinds", "", "| kind | window | targets | needs | about |",
            "|---|---|---|---|---|"]
    out += [f"| `{k['name']}` | {k['window']} | {', '.join(k['targets'])} | {k['needs']} | "
            f"{cell(k['doc'])} |" for k in c["fault_kinds"]]
    return "\n".join(out) + "\n"


PAGES = {"commands": commands_page, "files": files_page, "bus": bus_page,
         "exit-status": exit_page, "plugins": plugins_page}


def cmd_reference(args) -> int:
    from swarm.kernel.files import write_atomic

    names = [args.page] if args.page else list(PAGES)
    pages = {name: commands_page(args.root_parser) if name == "commands" else PAGES[name]()
             for name in names}
    if args.out is None:
        for text in pages.values():
            sys.stdout.write(text)
        return 0
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    for name, text in pages.items():
        write_atomic(out / f"{name}.md", text)
    print(f"{len(names)} reference pages in {out}", file=sys.stderr)
    return 0


def add_parsers(sub) -> None:
    p = sub.add_parser("reference", help="the reference (commands, files, bus, exit statuses, "
                                         "plug-ins) as Markdown, made from the code")
    p.add_argument("page", nargs="?", choices=list(PAGES), help="one page (default: all)")
    p.add_argument("--out", metavar="DIR", help="write PAGE.md files here (default: stdout)")
    p.set_defaults(func=cmd_reference)

