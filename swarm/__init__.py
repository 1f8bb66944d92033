"""UAV swarm simulator for passive RSS localisation, on Eclipse Zenoh, recorded to MCAP.

Layers (enforced by tests/test_layers.py):
- ``swarm.kernel``: scenario, channel model, messages, bus helpers, errors; imports nothing
  else of the project;
- ``agents`` and ``fusion``: the UAV agent and the estimators/planners/fusion service, on the
  kernel; ``logs`` (recorder, reader, analysis, reports) on the kernel and ``fusion``;
  ``swarm.sim`` (the mission in one process) on the kernel, ``agents`` and ``fusion``;
- ``swarm.runtime``: processes of a run (launcher, supervisor, router, security);
- ``swarm.commands`` and ``swarm.cli``: the command line, on top of everything.
"""

__version__ = "0.1.0"
