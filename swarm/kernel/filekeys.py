"""A key of a TOML file the tool reads (cluster, sweep), declared once: its type, default,
range and meaning. The file's validation reads the declaration, and so does the reference
(``swarm reference files``), so the two cannot drift apart.
"""

from __future__ import annotations

from dataclasses import dataclass

REQUIRED = object()  # the default of a key that must be given


@dataclass(frozen=True)
class FileKey:
    type: str  # as the reference says it: "integer", "string", "list of strings", ...
    doc: str
    default: object = REQUIRED
    lo: float | None = None  # a number's range, where it has one
    hi: float | None = None

    @property
    def required(self) -> bool:
        return self.default is REQUIRED

    def range_text(self) -> str:
        if self.lo is None and self.hi is None:
            return ""
        if self.hi is None:
            return f">= {self.lo:g}"
        return f"[{self.lo:g}, {self.hi:g}]"
