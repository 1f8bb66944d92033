"""``swarm check``: a checker that knows only the recording (``logs.checks``: one function
per invariant, each ok, failed or unknown), or two recordings compared step by step."""

from __future__ import annotations

import json

from swarm.commands.options import human

# -- swarm check -------------------------------------------------------------------------------
EXIT_UNKNOWN = 3  # nothing was violated, but something could not be checked


def check_files(files) -> dict:
    """The verdict of a recording (its pieces joined) as the --json object."""
    from logs.checks import check
    from logs.reader import read_pieces

    return check(read_pieces(list(files))).as_dict()


def verdict_exit(status: str) -> int:
    return {"ok": 0, "failed": 1}.get(status, EXIT_UNKNOWN)


def print_verdict(v: dict, stream, title: str) -> None:
    from rich.markup import escape
    from rich.table import Table

    from swarm.kernel.terminal import console

    c = console(stream, width=130)
    t = Table(title=escape(title))
    for col in ("check", "verdict", "detail"):
        t.add_column(col)
    for ch in v["checks"]:
        word = {"ok": "ok", "failed": "FAILED", "unknown": "UNKNOWN"}[ch["status"]]
        if ch.get("warning") and ch["status"] != "ok":
            word = "WARNING"
        t.add_row(ch["name"], word, escape(ch["detail"]))
    c.print(t)
    for x in v["violations"][:50]:
        c.print(escape(f"VIOLATION {x['check']} step {x['step']} {x['key']} seq {x['seq']}: "
                       f"{x['text']}"))
    if len(v["violations"]) > 50:
        c.print(f"... and {len(v['violations']) - 50} more (--json lists them all)")
    for u in v["unknown"][:20]:
        c.print(escape(f"UNKNOWN {u}"))
    c.print({"ok": "OK: every invariant holds",
             "failed": f"FAILED: {len(v['violations'])} violation(s)",
             "unknown": f"UNKNOWN: nothing violated, but {len(v['unknown'])} thing(s) could "
                        "not be checked"}[v["status"]] +
            (f"; {len(v['warnings'])} warning(s)" if v["warnings"] else ""))


def same_history(files_a, files_b) -> dict | None:
    """None when two recordings (each its pieces) decided the same at every step; else the
    first difference (``logs.compare``)."""
    from logs.analysis import history_of
    from logs.compare import first_difference
    from logs.reader import read_pieces

    return first_difference(history_of(read_pieces(list(files_a))),
                            history_of(read_pieces(list(files_b))))


def cmd_check(args) -> int:
    if args.same_as:
        from logs.compare import describe

        d = same_history(args.files, args.same_as)
        if args.json:
            print(json.dumps({"same": d is None, "first_difference": d}, default=list))
        print("same history: every step's estimate, members, fused samples and waypoints "
              "are equal" if d is None else f"DIFFERENT: {describe(d)}", file=human(args))
        return 0 if d is None else 1
    v = check_files(args.files)
    if args.json:
        print(json.dumps(v))
    print_verdict(v, human(args), " + ".join(args.files))
    return verdict_exit(v["status"])


def add_parsers(sub) -> None:
    p = sub.add_parser("check", help="check a recording's invariants (exit 1 naming every "
                                     "violation)")
    p.add_argument("files", nargs="+", metavar="FILE.mcap",
                   help="a recording, or the pieces of one run")
    p.add_argument("--same-as", action="append", metavar="OTHER.mcap",
                   help="compare with another recording of the same seed and schedule "
                        "instead (repeat for its pieces): exit 0 when every step decided the "
                        "same, 1 naming the first step and key that differ")
    p.add_argument("--json", action="store_true", help="one JSON object on stdout")
    p.set_defaults(func=cmd_check)
