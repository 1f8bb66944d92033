"""The fault kinds, by name: every module of this package registers one (``@register``), and
so does every module named in ``$SWARM_FAULT_KINDS`` (comma-separated, importable from
``sys.path``: a kind of one's own, without forking; child processes inherit it).

``KINDS`` is in ``rank`` order, the order chaos draws from (so a seed draws the same
schedule as long as the kinds are the same). Code outside this package asks about kinds here
(``get``, ``kinds_with``, ``kinds_where``), never by name.
"""

from __future__ import annotations

import importlib
import os
import pkgutil

from swarm.kernel.errors import UsageError
from swarm.runtime.faults.kinds.base import FaultKind

ENV = "SWARM_FAULT_KINDS"
KINDS: dict[str, FaultKind] = {}


def register(cls: type[FaultKind]) -> type[FaultKind]:
    """Class decorator: make ``cls`` the kind called ``cls.name``."""
    KINDS[cls.name] = cls()
    ordered = sorted(KINDS.values(), key=lambda k: (k.rank, k.name))
    KINDS.clear()
    KINDS.update((k.name, k) for k in ordered)
    return cls


def get(name: str) -> FaultKind:
    load()
    return KINDS[name]


def names() -> list[str]:
    load()
    return list(KINDS)


def kinds_where(test) -> list[str]:
    """The names of the kinds for which ``test(kind)`` holds, in ``rank`` order."""
    return [k.name for k in load().values() if test(k)]


def kinds_with(capability: str) -> list[str]:
    """The names of the kinds whose ``capability`` (an attribute of ``FaultKind``: ``cluster``,
    ``needs_netem``, ...) is set, in ``rank`` order."""
    return kinds_where(lambda k: getattr(k, capability))


def any_with(capability: str, kinds) -> bool:
    """Whether one of the kinds named in ``kinds`` has ``capability``."""
    return any(getattr(get(k), capability) for k in kinds)


_loaded = False


def load() -> dict[str, FaultKind]:
    """Import every kind module once: this package's, then ``$SWARM_FAULT_KINDS``'s."""
    global _loaded
    if not _loaded:
        _loaded = True
        skip = {"base", "process", "network", "message"}  # what kinds share, not kinds
        for m in pkgutil.iter_modules(__path__):
            if m.name not in skip:
                importlib.import_module(f"{__name__}.{m.name}")
        for name in filter(None, (x.strip() for x in os.environ.get(ENV, "").split(","))):
            try:
                importlib.import_module(name)
            except Exception as exc:  # its own failure, named
                raise UsageError(f"${ENV}: cannot load fault kinds from {name!r}: "
                                 f"{type(exc).__name__}: {exc}") from None
    return KINDS
