"""What ``swarm chaos`` prints of its runs: the table, and how to run each failing seed
again."""

from __future__ import annotations


def print_reproductions(rows, stream) -> None:
    for r in rows:
        if r["status"] == "failed":
            v = r["violations"][0]
            print(f"seed {r['seed']} FAILED ({v['check']}: {v['text'][:160]}); reproduce with: "
                  f"{r['reproduce']}", file=stream)
            shrunk = r.get("shrunk")
            if shrunk and "error" not in shrunk:
                print(f"  shrunk in {shrunk['runs']} runs to {len(shrunk['faults'])} fault(s) "
                      f"in {shrunk['steps']} steps: {shrunk['faults'] or 'it needs none'}",
                      file=stream)
            elif shrunk:
                print(f"  not shrunk: {shrunk['error']}", file=stream)
        elif r["status"] == "unknown":
            print(f"seed {r['seed']} UNKNOWN ({r['unknown'][0][:160]}); reproduce with: "
                  f"{r['reproduce']}", file=stream)


def print_chaos_table(rows, stream) -> None:
    from rich.table import Table

    from swarm.runtime.faults import kinds as registry
    from swarm.kernel.terminal import console

    t = Table(title="swarm chaos")
    replay = any("replay" in r for r in rows)
    for col in ("run", "seed", "faults", "kinds", "verdict", "lost", "recovery s (max)") + (
            ("run again",) if replay else ()):
        t.add_column(col)
    for i, r in enumerate(rows):
        rec = r.get("recovery_s") or []
        t.add_row(str(i), str(r["seed"]), str(r["faults"]), ",".join(
                      k + ("*" if not registry.get(k).reproducible else "") for k in r["kinds"]),
                  {"ok": "ok", "failed": f"FAILED ({len(r['violations'])})",
                   "unknown": f"UNKNOWN ({len(r.get('unknown', []))})"}[r["status"]],
                  str(r["lost"]), f"{max(rec):.2f}" if rec else "-",
                  *((r.get("replay", "-"),) if replay else ()))
    c = console(stream, width=130)
    c.print(t)
    if any(not registry.get(k).reproducible for r in rows for k in r["kinds"]):
        from swarm.runtime.fault_setup import reproducible_message_kinds

        *most, last = reproducible_message_kinds() or [""]
        c.print("* a packet-level kind: which packets it hits depends on packet timing, so "
                f"a run again of that seed may differ ({', '.join(most)}"
                f"{' and ' if most else ''}{last} are their reproducible counterparts)")
