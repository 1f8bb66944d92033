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
    c.print(escape(f"security: {v.get('security', 'not recorded')}"))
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
    first difference (``logs.compare``): what the runs were given first (scenario, seed),
    then step by step. A step one of them lacks because that one was cut is ``unknown``:
    it cannot be compared, which is not a difference."""
    from logs.analysis import history_of
    from logs.compare import first_difference, setup_difference
    from logs.reader import read_pieces

    recs = read_pieces(list(files_a)), read_pieces(list(files_b))
    hists = history_of(recs[0]), history_of(recs[1])
    d = setup_difference(*hists, *recs)
    if d is not None:
        return d
    d = first_difference(*hists)
    which = ("first", "second")
    if d is not None and d.get("missing_in") is not None and \
            not recs[d["missing_in"]].whole_run:
        cut = recs[d["missing_in"]]
        d["unknown"] = (f"the {which[d['missing_in']]} recording is not whole "
                        f"({cut.problem}): step {d['step']} on cannot be compared")
    if d is None:  # equal as far as read: "same" only when both were read whole
        cut = next(((i, r) for i, r in enumerate(recs) if not r.whole_run), None)
        if cut is not None:
            last = max(max(h.last_estimate_per_step(), default=0) for h in hists)
            return {"step": last + 1, "key": "", "what": "", "a": None, "b": None,
                    "unknown": f"the {which[cut[0]]} recording is not whole "
                               f"({cut[1].problem}): what it lost cannot be compared"}
    return d


def cmd_check(args) -> int:
    if args.same_as:
        from logs.compare import describe

        d = same_history(args.files, args.same_as)
        unknown = d is not None and d.get("unknown")
        if args.json:
            print(json.dumps({"same": d is None, "status": "same" if d is None else
                              "unknown" if unknown else "different",
                              "first_difference": None if unknown else d,
                              "unknown": unknown or None}, default=list))
        print("same history: every step's estimate, members, fused samples and waypoints "
              "are equal" if d is None else
              f"UNKNOWN: the same up to step {d['step'] - 1} as far as read; {unknown}"
              if unknown else
              f"DIFFERENT: {describe(d)}", file=human(args))
        return 0 if d is None else EXIT_UNKNOWN if unknown else 1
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
