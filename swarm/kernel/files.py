"""Files written whole or not at all: a full disk or a crash must not leave half a file where
a reader expects a finished one."""

from __future__ import annotations

import os
from pathlib import Path


def temporary_beside(path: Path) -> Path:
    """A hidden temporary name in the same directory (a rename there is atomic)."""
    return path.with_name(f".{path.name}.{os.getpid()}.tmp")


def write_atomic(path, data: bytes | str) -> Path:
    path = Path(path)
    tmp = temporary_beside(path)
    try:
        if isinstance(data, str):
            tmp.write_text(data)
        else:
            tmp.write_bytes(data)
        tmp.replace(path)
    finally:
        tmp.unlink(missing_ok=True)
    return path
