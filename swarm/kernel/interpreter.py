"""How the project starts a Python child of its own: ``python_module(name)`` is the argv that
runs module ``name`` (``python -m name``) in this interpreter, with the working directory kept
off the import path.

Why: ``python -m`` puts the working directory first on ``sys.path``, and an editable install
is found through a meta-path finder that comes after it, so a folder named ``swarm/``,
``agents/``, ``fusion/`` or ``logs/`` where the user stands is imported instead of the
project (as a namespace package: "cannot import name '__version__' from 'swarm'"). Python
3.11's ``-P`` leaves it out; on 3.10 a one-line bootstrap drops it before running the module.
"""

from __future__ import annotations

import sys

_BOOTSTRAP = ("import runpy, sys; del sys.path[0]; "
              "runpy.run_module({name!r}, run_name='__main__', alter_sys=True)")


def python_module(name: str, executable: str | None = None) -> list[str]:
    """The argv of ``python -m name`` without the working directory on its import path."""
    python = executable or sys.executable
    if sys.version_info >= (3, 11):
        return [python, "-P", "-m", name]
    return [python, "-c", _BOOTSTRAP.format(name=name)]


def swarm_command(executable: str | None = None) -> list[str]:
    """The argv prefix of the ``swarm`` command in this interpreter (``python -P -m
    swarm.cli``): what a child of a run is started with, here or on a host."""
    return python_module("swarm.cli", executable)
