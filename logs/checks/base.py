"""The checker's vocabulary: a result per invariant, and the verdict that composes them.

As Jepsen's checkers do, every invariant is one function over the run's history and returns
``ok``, ``failed`` or ``unknown``. ``unknown`` is what a check says of what it could not see
(a window the recorder was blind for, a file cut before the end, a check that raised): it is
never ``ok``. Verdicts compose: any failure fails the run; else any unknown makes the run
unknown; else it is ok.
"""

from __future__ import annotations

import traceback
from dataclasses import dataclass, field
from typing import Callable

OK, FAILED, UNKNOWN = "ok", "failed", "unknown"


@dataclass(frozen=True)
class Violation:
    check: str
    step: int | None
    key: str
    seq: int | None
    text: str

    def as_dict(self) -> dict:
        return {"check": self.check, "step": self.step, "key": self.key, "seq": self.seq,
                "text": self.text}


@dataclass
class Result:
    """What one invariant found. ``violations`` make it failed; ``unseen`` (what it could not
    check, each a sentence) make it unknown when nothing was violated."""

    name: str
    detail: str = ""
    violations: list[Violation] = field(default_factory=list)
    unseen: list[str] = field(default_factory=list)
    warning: bool = False  # an indicator (nees): reported, never a failure

    @property
    def status(self) -> str:
        if self.violations:
            return FAILED
        return UNKNOWN if self.unseen else OK

    def fail(self, step, key: str, seq, text: str) -> None:
        self.violations.append(Violation(self.name, step, key, seq, text))

    def cannot_see(self, what: str) -> None:
        self.unseen.append(what)

    def as_dict(self) -> dict:
        status = self.status
        detail = self.detail if status == OK or self.warning else (
            f"{len(self.violations)} violation(s)" if status == FAILED else
            "; ".join(self.unseen[:3]) + (f" (+{len(self.unseen) - 3} more)"
                                          if len(self.unseen) > 3 else ""))
        out = {"name": self.name, "status": status, "ok": status == OK, "detail": detail}
        if self.unseen:
            out["unseen"] = list(self.unseen)
        if self.warning:
            out["warning"] = True
        return out


Invariant = Callable[[object, Result], None]
INVARIANTS: dict[str, tuple[Invariant, bool]] = {}  # name -> (check, warning), in order


def invariant(name: str, *, warning: bool = False):
    """Register ``fn(view, result)`` as the invariant ``name``: it adds violations and what it
    could not see to ``result`` and sets its detail (``warning``: it reports, it never fails
    a run)."""
    def register(fn: Invariant) -> Invariant:
        INVARIANTS[name] = (fn, warning)
        return fn
    return register


@dataclass
class Verdict:
    results: list[Result] = field(default_factory=list)
    security: str = "not recorded"  # what the run's bus was (the recording's metadata)

    @property
    def status(self) -> str:
        statuses = {r.status for r in self.results if not r.warning}
        return FAILED if FAILED in statuses else UNKNOWN if UNKNOWN in statuses else OK

    @property
    def ok(self) -> bool:
        return self.status == OK

    @property
    def violations(self) -> list[Violation]:
        return [v for r in self.results if not r.warning for v in r.violations]

    @property
    def warnings(self) -> list[str]:
        return [r.detail for r in self.results if r.warning and r.status != OK]

    def result(self, name: str) -> Result | None:
        return next((r for r in self.results if r.name == name), None)

    def as_dict(self) -> dict:
        return {"status": self.status, "ok": self.ok, "security": self.security,
                "checks": [r.as_dict() for r in self.results],
                "violations": [v.as_dict() for v in self.violations],
                "unknown": [f"{r.name}: {u}" for r in self.results if not r.warning
                            for u in r.unseen],
                "warnings": self.warnings}


def run_checks(view, names=None) -> Verdict:
    """Every registered invariant (or those ``names``) over ``view``. A check that raises is
    unknown with its error named; the others still run."""
    verdict = Verdict()
    for name, (fn, warning) in INVARIANTS.items():
        if names is not None and name not in names:
            continue
        res = Result(name, warning=warning)
        try:
            fn(view, res)
        except Exception as exc:  # a checker that throws decides nothing: unknown, named
            where = traceback.extract_tb(exc.__traceback__)[-1]
            res.cannot_see(f"the check raised {type(exc).__name__}: {exc} "
                           f"({where.filename.rsplit('/', 1)[-1]}:{where.lineno})")
        verdict.results.append(res)
    return verdict
